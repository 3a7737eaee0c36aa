"""Model-fit panel: fit tau, Gamma_n, Gamma_u (and inertias) to the latest recording; offer the update.

    panel = FitPanel(ctx)   # the tab's PanelContext (panels/context.py), like every panel

"Fit latest recording" takes the newest recording of the tab's Vehicle panel
(`ctx.values.recording`), an MCAP file of the link's recorder ("Fit an
.mcap file" takes an upload from the browser instead, at most MAX_UPLOAD_BYTES), fits it in a
limited worker process (app/_job.py: a file from the browser may be a decompression bomb, and its
work must not slow the other tabs; eagle_tuner.fit takes a fraction of a second for a minute of
telemetry, the worker's start about a second), shows its progress, and shows the
estimates with their 95 % intervals, the held-out prediction figure and the proposed preset update;
"Apply proposed update" puts the updated Preset on top of the loaded one (`ctx.apply_preset`, as
auto-tune's Apply: Compare and Reset still refer to the file). Bad data (too short, no
excitation, gaps in seq, NaN) shows the FitError's one line and changes nothing.
"""

from __future__ import annotations

import os
import tempfile
import threading
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np

from ...core.vehicle_loop import LOOP_HZ
from .._job import BackgroundJob, WorkerFailed, WorkerLimits, run_in_worker
from ..text import clean
from .context import PanelContext, PanelHooks, returns_none

if TYPE_CHECKING:
    from ...core.presets import Preset
    from ...fit import FitResult
    from ...fit.report import Proposal

__all__ = ["FitPanel", "MAX_UPLOAD_BYTES", "FIT_LIMITS"]

#: Largest MCAP accepted from the browser: an hour of 238 Hz telemetry records to about 200 MB
#: uncompressed, far less with zstd; viser holds an upload in memory until it is complete.
MAX_UPLOAD_BYTES = 64 * 2**20  # the same as app/server.py's limit for every upload
#: The predictor's name for the preset's physics model (review.fitting.predict_log).
PRESET = "preset's model"
#: The fit worker's limits (app/_job.py): memory, CPU seconds, wall seconds.
FIT_LIMITS = WorkerLimits()


def _fit_file(
    path: str, preset: Preset, vehicle: str | None
) -> tuple[float, str, FitResult, Proposal, np.ndarray]:
    """The worker's job: load, fit, propose, draw (all of it in the limited process).

    The file is an .mcap recording (full rate) or a firmware .dat log (review.fitting.fit_file)."""
    # lazy: this runs in the fit worker process (app/_job.py); eagle_tuner.fit and review.fitting
    # cost ~0.65 s after the app's modules (-X importtime, 2026-12-15), which the app never pays
    from ...fit import image, proposal
    from ...review.fitting import fit_file

    r = fit_file(path, preset.params, vehicle=vehicle, fs=preset.control.fs)
    return r.flight.duration, r.flight.vehicle, r, proposal(r, preset), image(r)


class FitPanel(PanelHooks):
    def __init__(self, ctx: PanelContext, *, folder: str = "Model fit"):
        self.ctx = ctx
        gui = self.gui = ctx.gui
        self._get_preset: Callable[[], object] = ctx.preset
        self._get_path: Callable[[], object] = ctx.values.recording.get
        self._apply: Callable[[Any], object] = ctx.apply_preset
        self._lock = threading.Lock()
        self._job = BackgroundJob("fit-panel", on_error=self._job_failed)
        self._cancel = threading.Event()  # set when the tab closes: its worker is killed
        self.result: FitResult | None = None
        self.proposal: Proposal | None = None
        self.error: str | None = None
        with gui.add_folder(folder, expand_by_default=True):  # a collapsed tab looked empty
            gui.add_markdown(
                "Fit the motor time constant and Gamma_n, Gamma_u (seed 2.6a, 2.9) to a recorded "
                "flight with steps or a chirp on every axis. A number is shown with its interval only "
                "where the data identify it; a firmware log (~34 Hz) supports the trim, the bias and a "
                f"rate predictor, not tau or the inertias: record at the full {LOOP_HZ:.0f} Hz for those."
            )
            self.vehicle = gui.add_text("vehicle (if several)", "")
            self.fit_button = gui.add_button("Fit latest recording")
            self.upload = gui.add_upload_button(
                "Fit an .mcap file",
                mime_type="*/*",
                hint="a recording of `eagle-tuner telemetry --record` or the Vehicle tab",
            )
            self.status = gui.add_markdown("no fit yet")
            self.table = gui.add_markdown("")
            self.image = gui.add_image(
                np.full((60, 120, 3), 255, np.uint8), label="held-out prediction", format="png"
            )
            self.apply_button = gui.add_button("Apply proposed update", disabled=True)
        self.fit_button.on_click(returns_none(lambda _e: self.start()))
        self.upload.on_upload(
            returns_none(lambda e: self.fit_bytes(e.target.value.name, e.target.value.content))
        )
        self.apply_button.on_click(returns_none(lambda _e: self.apply()))

    def start(self, path: object = None, *, cleanup: bool = False, label: str | None = None) -> bool:
        """Fit `path` (default: get_recording_path()) on the panel's thread; False if busy or no file.
        cleanup: delete the file when done (an upload's temporary copy); label: the status line
        while it runs (default "fitting `path`…"), set before the job starts so that a job which
        ends at once (refused, or the worker slot taken) is never overwritten by it."""
        with self._lock:
            if self._job.running:
                return False
            path = self._get_path() if path is None else path
            if not path:
                self.status.content = "**no recording yet**: record telemetry first"
                return False
            self.fit_button.disabled = True
            self.apply_button.disabled = True
            self.status.content = f"fitting `{path}`…" if label is None else label
            self._job.start(
                self._run, str(path), self._get_preset(), str(self.vehicle.value).strip() or None, cleanup
            )
            return True

    def fit_bytes(self, name: str, content: bytes) -> bool:
        """Fit an uploaded recording: written to a temporary file that is deleted after the fit.
        An upload over MAX_UPLOAD_BYTES is refused with a message and changes nothing."""
        if len(content) > MAX_UPLOAD_BYTES:
            self.status.content = (
                f"**upload refused:** `{clean(name, 80)}` is {len(content) / 2**20:.1f} MiB; "
                f"expected at most {MAX_UPLOAD_BYTES // 2**20} MiB"
            )
            return False
        fd, tmp = tempfile.mkstemp(prefix="eagle-upload-", suffix=".mcap")
        with os.fdopen(fd, "wb") as f:
            f.write(content)
        if not self.start(tmp, cleanup=True, label=f"fitting uploaded `{clean(name, 80)}`…"):
            os.unlink(tmp)
            return False
        return True

    @property
    def busy(self) -> bool:
        """Whether a fit (its worker process) is running for this panel."""
        return self._job.running

    def wait(self, timeout: float | None = None) -> bool:
        return self._job.wait(timeout)

    def close(self) -> None:
        self._cancel.set()
        self.wait(10.0)

    def apply(self) -> bool:
        if self.proposal is None or not self.proposal.changes:
            return False
        self._apply(self.proposal.preset)
        self.status.content = "applied: " + ", ".join(
            f"{k} -> {v['new']:.4g}" for k, v in self.proposal.changes.items()
        )
        return True

    def _run(self, path: str, preset: Preset, vehicle: str | None, cleanup: bool) -> None:
        what = self.status.content

        def progress(seconds: float) -> None:
            self.status.content = f"{what} ({seconds:.0f} s, in a worker process)"

        try:
            duration, name, r, prop, img = run_in_worker(
                _fit_file, path, preset, vehicle, limits=FIT_LIMITS, progress=progress, cancel=self._cancel
            )
        except WorkerFailed as e:  # a FitError is the expected case; limits and anything else are shown too
            msg = clean(str(e) if e.kind in ("FitError", "") else f"{e.kind}: {e}")
            with self._lock:
                self.error, self.result, self.proposal = msg, None, None
                self.status.content = f"**cannot fit:** {msg}"
                self.table.content = ""
                self.fit_button.disabled = False
            return
        except Exception as e:  # noqa: BLE001 - e.g. the worker could not start: the tab goes on
            msg = clean(f"{type(e).__name__}: {e}")
            with self._lock:
                self.error, self.result, self.proposal = msg, None, None
                self.status.content = f"**cannot fit:** {msg}"
                self.fit_button.disabled = False
            return
        finally:
            if cleanup and os.path.exists(path):
                os.unlink(path)
        with self._lock:
            self.error, self.result, self.proposal = None, r, prop
            self.table.content = _markdown(r, prop)
            self.image.image = img
            self.status.content = (
                f"fitted {duration:.1f} s of `{clean(name, 80)}` "
                f"({r.train_samples} samples, {r.test_samples} held out)"
            )
            self.fit_button.disabled = False
            self.apply_button.disabled = not prop.changes

    def _job_failed(self, e: Exception) -> None:
        """What showing a fit raised that nobody expected: said on the page, Fit usable again."""
        msg = clean(f"{type(e).__name__}: {e}")
        with self._lock:
            self.error, self.result, self.proposal = msg, None, None
            self.status.content = f"**cannot fit:** {msg}"
            self.fit_button.disabled = False


def _markdown(r: FitResult, prop: Proposal) -> str:
    """The panel's table: a number with its interval only where the fit identifies it (fit.identify),
    "not identifiable from this log" and the reason otherwise; the held-out rate prediction beside
    persistence and the preset's model; what the log's rate can and cannot support."""
    # lazy: fit.report (and its rate statement) is loaded with the fit, in the worker and here
    # when the first result arrives, not with every page
    from ...fit.report import rate_statement

    d = r.params.derived
    rows = [("tau (ms)", r.tau, 1e3, r.params.motor.tau)]
    rows += [(f"Gamma_n,{a}", e, 1.0, d.Gamma_n[j]) for j, (a, e) in enumerate(zip("xyz", r.Gamma_n))]
    rows += [("Gamma_u,z", r.Gamma_u[2], 1.0, d.Gamma_u[2])]
    rows += [(f"I{a}{a} (kg m^2)", e, 1.0, d.inertia[j]) for j, (a, e) in enumerate(zip("xyz", r.inertia))]
    lines = ["| | fitted | 95 % interval | preset |", "|---|---|---|---|"]
    refused = []
    for name, e, s, pv in rows:
        if e.why:
            refused.append((name, e.why))
            lines.append(f"| {name} | - | not identifiable from this log | {pv * s:.4g} |")
        elif not (np.isfinite(e.lo) and np.isfinite(e.hi)):
            lines.append(f"| {name} | {e.value * s:.4g} | (no interval) | {pv * s:.4g} |")
        else:
            lines.append(f"| {name} | {e.value * s:.4g} | {e.lo * s:.4g} .. {e.hi * s:.4g} | {pv * s:.4g} |")
    for name, why in refused:
        lines.append(f"\n**{name}** not identifiable from this log: {why}")
    v = getattr(r, "predictor", None)
    if v is not None and v.refused:
        lines.append(f"\nrate prediction: cannot, because {v.refused}")
    elif v is not None:
        lines.append("")
        lines.append(
            "rate prediction **held out** (airborne records; first 75 % trained, the rest tested), RMS of w "
            "(rad/s) and x persistence:"
        )
        lines.append("")
        lines.append("| horizon | axis | persistence | preset's model | fitted predictor |")
        lines.append("|---|---|---|---|---|")
        for z in v.horizons:
            for j, a in enumerate(("roll", "pitch", "yaw")):
                pre = f"{z.rms[PRESET][j]:.3f} ({z.ratio(PRESET)[j]:.2f}x)" if PRESET in z.rms else "-"
                lines.append(
                    f"| {z.horizon_s * 1e3:.0f} ms | {a} | {z.rms['persistence'][j]:.3f} | {pre} | "
                    f"{z.rms['fitted'][j]:.3f} ({z.ratio('fitted')[j]:.2f}x, {z.chosen[j]}) |"
                )
        for n in v.notes:
            lines.append(f"\nnote: {n}")
    if not r.decimated:
        p = r.prediction
        lines.append("")
        lines.append(
            f"physics model, {p.horizon_s * 1e3:.0f} ms-ahead RMS of w held out (rad/s), fitted / preset: "
            + ", ".join(f"{a} {f:.3f} / {q:.3f}" for a, f, q in zip("xyz", p.rms_fit, p.rms_preset))
        )
    if prop.changes:
        lines.append("")
        lines.append(
            "**proposed:** "
            + ", ".join(f"{k} {v['old']:.4g} -> {v['new']:.4g}" for k, v in prop.changes.items())
        )
    for k, why in prop.kept.items():
        lines.append(f"\nkept {k}: {why}")
    for note in getattr(r, "notes", ()):
        lines.append(f"\nnote: {note}")
    lines.append(f"\n**What this log can support:** {rate_statement(r)}")
    return "\n".join(lines)
