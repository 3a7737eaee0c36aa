"""Auto-tune panel: a spec form, Start/Stop, a progress bar, a live best-so-far preview, Apply/Save.

    panel = AutotunePanel(ctx)   # the tab's PanelContext (panels/context.py), like every panel
    ...  panel.close()           # when the tab closes

It tunes the tab's current preset (`ctx.preset()`); Apply puts the weights on top of the loaded
preset (`ctx.apply_preset`: Compare and Reset still refer to the file, so the user can see and undo it); Save as
writes into the shared preset store (`ctx.store`). Self-contained: the search (eagle_tuner.autotune.autotune) runs on one daemon thread per panel; its
progress callback (about 10 per second) moves the progress bar and, at most every 0.3 s, re-simulates
the best-so-far gains' roll and yaw steps for the preview plot. Stop sets the search's stop flag; the
best found so far is kept. Callbacks from the browser run on viser's thread pool, so the panel's
state sits behind one lock, and a second Start while a search runs is ignored.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, cast

import numpy as np

from ...autotune import (
    METHODS,
    AutotuneError,
    AutotuneResult,
    AxisSpec,
    Evaluator,
    Robustness,
    Spec,
    autotune,
)
from ...autotune.search import DEFAULT_METHOD
from ...autotune.spec import METRICS
from ...core.params import INERTIA_RANGE_XY
from .._job import BackgroundJob
from ..plots import AXIS_COLOURS, series
from .context import PanelContext, PanelHooks, returns_none

if TYPE_CHECKING:
    from viser.uplot import Series

    from ...autotune.optimisers import Method
    from ...autotune.search import Progress
    from ...core.presets import Preset

__all__ = ["AutotunePanel"]

_PREVIEW_EVERY = 0.3  # s between preview re-simulations


class AutotunePanel(PanelHooks):
    def __init__(self, ctx: PanelContext, *, folder: str = "Auto-tune"):
        self.ctx = ctx
        gui = self.gui = ctx.gui
        self._get_preset: Callable[[], Any] = ctx.preset
        self._save_preset: Callable[..., object] = ctx.store.save
        self._lock = threading.Lock()
        self._job = BackgroundJob("autotune-panel", on_error=self._job_failed)
        self._stop = threading.Event()
        self._last_preview = 0.0
        self._evaluator: Evaluator | None = None
        self.result: AutotuneResult | None = None
        self.error: str | None = None
        with gui.add_folder(folder, expand_by_default=True):  # a collapsed tab looked empty
            gui.add_markdown(
                "Limits for 10 deg steps, each axis alone and the three together in the vehicle's loop "
                "(u_max, then the motors), worst case over the plants when robust."
            )
            self.rise_rp = gui.add_number("rise roll/pitch (s)", 0.2, min=0.01, max=10.0, step=0.01)
            self.rise_y = gui.add_number("rise yaw (s)", 0.5, min=0.01, max=10.0, step=0.01)
            self.settle_rp = gui.add_number("settling roll/pitch (s)", 0.4, min=0.01, max=20.0, step=0.01)
            self.settle_y = gui.add_number("settling yaw (s)", 1.0, min=0.01, max=20.0, step=0.01)
            self.overshoot = gui.add_number("overshoot (%)", 5.0, min=0.1, max=100.0, step=0.1)
            self.peak_u = gui.add_number("peak input (x u_max)", 1.0, min=0.05, max=5.0, step=0.05)
            self.step = gui.add_number("step (deg)", 10.0, min=0.5, max=45.0, step=0.5)
            self.robust = gui.add_checkbox(
                "robust (Ixx, Iyy {:g}-{:g} kg m^2)".format(*INERTIA_RANGE_XY), False
            )
            self.samples = gui.add_number("robust plants", 8, min=2, max=64, step=1)
            # Not "pycma": importing it loads scipy.stats and matplotlib (1.3-5 s), on the search
            # thread but under the import lock and the GIL, so every tab of the page would wait.
            methods = tuple(m for m in METHODS if m != "pycma")
            self.method = gui.add_dropdown("optimiser", methods, initial_value=DEFAULT_METHOD)
            self.max_time = gui.add_number("time budget (s)", 10.0, min=0.5, max=300.0, step=0.5)
            self.start_button = gui.add_button("Start auto-tune")
            self.stop_button = gui.add_button("Stop", disabled=True, color="red")
            self.progress = gui.add_progress_bar(0.0, animated=False)
            self.status = gui.add_markdown("idle")
            t = np.zeros(2)
            # x is seconds into the step: uPlot's default time axis showed it as dates ("1970").
            self.plot = gui.add_uplot(
                (t, t, t, t, t),
                _series(),
                title="best so far: roll and yaw steps (deg) against t (s)",
                aspect=2.0,
                scales={"x": {"time": False}},
                axes=({"label": "t (s)"}, {"label": "deg"}),
            )
            self.table = gui.add_markdown("")
            self.apply_button = gui.add_button("Apply best weights", disabled=True)
            self.name = gui.add_text("preset name", "autotuned")
            self.save_button = gui.add_button("Save as preset", disabled=True)
        self.start_button.on_click(returns_none(lambda _e: self.start()))
        self.stop_button.on_click(lambda _e: self.stop())
        self.apply_button.on_click(returns_none(lambda _e: self.apply()))
        self.save_button.on_click(returns_none(lambda _e: self.save()))

    # -- what the buttons do ----------------------------------------------------------------------
    def spec(self) -> tuple[Spec, Robustness | None]:
        rp = dict(
            rise=float(self.rise_rp.value),
            settling=float(self.settle_rp.value),
            overshoot=float(self.overshoot.value),
            peak_u=float(self.peak_u.value),
            step_deg=float(self.step.value),
        )
        yaw = dict(rp, rise=float(self.rise_y.value), settling=float(self.settle_y.value))
        spec = Spec(AxisSpec(axis="roll", **rp), AxisSpec(axis="pitch", **rp), AxisSpec(axis="yaw", **yaw))
        robust = Robustness(samples=int(self.samples.value)) if self.robust.value else None
        return spec, robust

    def start(self) -> bool:
        """Start a search on the panel's thread; False if one is running or the inputs are bad."""
        with self._lock:
            if self._job.running:
                return False
            try:
                spec, robust = self.spec()
                preset = self._get_preset()
                self._evaluator = Evaluator(preset, spec)
            except (AutotuneError, ValueError) as e:
                self.error = str(e)
                self.status.content = f"**cannot start:** {e}"
                return False
            self.error = None
            self.result = None
            self._stop.clear()
            self._last_preview = 0.0
            budget = float(self.max_time.value)
            method = str(self.method.value)
            self.start_button.disabled = True
            self.stop_button.disabled = False
            self.apply_button.disabled = True
            self.save_button.disabled = True
            self.progress.value = 0.0  # type: ignore[misc]  # viser 1.1.1: mypy misses its value setter
            self.status.content = "starting…"
            self._job.start(self._run, preset, spec, robust, method, budget)
            return True

    def stop(self) -> None:
        self._stop.set()

    def wait(self, timeout: float | None = None) -> bool:
        """Join the search thread (tests, shutdown); True when no search is running."""
        return self._job.wait(timeout)

    def close(self) -> None:
        self.stop()
        self.wait(5.0)

    def apply(self) -> bool:
        r = self.result
        if r is None:
            return False
        ctx = self.ctx
        ctx.apply_preset(
            ctx.preset().with_value("control.Q", r.weights.Q).with_value("control.R", r.weights.R)
        )
        self.status.content = f"applied the tuned weights ({'spec met' if r.met else 'spec NOT met'})"
        return True

    def save(self) -> object:
        r = self.result
        if r is None:
            return None
        try:
            out = self._save_preset(r.to_preset(str(self.name.value).strip() or "autotuned"))
        except ValueError as e:
            self.status.content = f"**not saved:** {e}"
            return None
        self.status.content = f"saved {out}"
        return out

    # -- the search thread --------------------------------------------------------------------------
    def _run(self, preset: Preset, spec: Spec, robust: Robustness | None, method: str, budget: float) -> None:
        try:
            r = autotune(
                preset,
                spec,
                robust=robust,
                method=cast("Method", method),  # the page's choice; autotune refuses another name
                max_time=budget,
                progress=self._progress,
                stop=self._stop,
            )
        except (AutotuneError, ValueError) as e:
            self.error = str(e)
            self.status.content = f"**failed:** {e}"
            r = None
        with self._lock:
            self.result = r
            self.start_button.disabled = False
            self.stop_button.disabled = True
            if r is not None:
                self.progress.value = 100.0  # type: ignore[misc]  # viser 1.1.1: mypy misses its value setter
                self._preview(r.K)
                self.table.content = _markdown(r)
                self.status.content = (
                    f"**{'spec met' if r.met else 'spec NOT met'}** - cost {r.cost:.3g}, "
                    f"{r.sims} simulations, {r.elapsed_s:.1f} s ({r.reason})"
                )
                self.apply_button.disabled = False
                self.save_button.disabled = False

    def _job_failed(self, e: Exception) -> None:
        """What the search raised that nobody expected: said on the page, the buttons usable again."""
        with self._lock:
            self.error = f"{type(e).__name__}: {e}"
            self.status.content = f"**failed:** {self.error}"
            self.start_button.disabled = False
            self.stop_button.disabled = True

    def _progress(self, p: Progress) -> None:
        frac = min(1.0, p.elapsed_s / p.max_time_s) if p.max_time_s else 0.0
        self.progress.value = round(100.0 * frac, 1)  # type: ignore[misc]  # viser 1.1.1: mypy misses its value setter
        self.status.content = (
            f"iteration {p.iteration}, best cost {p.best_cost:.4g}, {p.sims} simulations, {p.elapsed_s:.1f} s"
        )
        now = time.monotonic()
        if now - self._last_preview >= _PREVIEW_EVERY:
            self._last_preview = now
            self._preview(p.best_K)

    def _preview(self, K: np.ndarray) -> None:
        ev = self._evaluator
        if ev is None:
            return
        roll, yaw = ev.response(K, 0), ev.response(K, 2)
        n = min(roll["t"].size, yaw["t"].size)
        self.plot.data = (
            roll["t"][:n],
            roll["angle_deg"][:n],
            roll["ref_deg"][:n],
            yaw["angle_deg"][:n],
            yaw["ref_deg"][:n],
        )


def _series() -> tuple[Series, ...]:
    # The Tune preview's colours (app/plots.py owns the palette): roll red, yaw blue, dashed refs.
    roll, yaw = AXIS_COLOURS["roll"], AXIS_COLOURS["yaw"]
    return (
        series("t (s)", "#000"),
        series("roll", roll, width=2),
        series("roll ref", roll, dash=(6, 4), width=1),
        series("yaw", yaw, width=2),
        series("yaw ref", yaw, dash=(6, 4), width=1),
    )


def _markdown(r: AutotuneResult) -> str:
    lines = (
        [
            f"**Scenario** {r.scenario}. The Tune table flies the three together for 1.5 s with the vehicle's "
            "limits, the Vehicle tab's step one axis alone: the same numbers whenever every limit here is met.",
            "",
        ]
        if r.scenario
        else []
    )
    lines += [
        "| axis | metric | worst | alone | together | limit | ratio | |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for row in r.rows():
        mark = ("ok" if row["ok"] else "**violated**") + (", binds" if row["binding"] else "")
        cases = r.per_case(("roll", "pitch", "yaw").index(row["axis"]), list(METRICS).index(row["metric"]))
        alone = next((f"{v:.3g}" for c, v in cases.items() if c != "together"), "-")
        both = f"{cases['together']:.3g}" if "together" in cases else "-"
        lines.append(
            f"| {row['axis']} | {row['metric']} | {row['value']:.3g} {row['unit']} | {alone} | {both} | "
            f"{row['limit']:.3g} | {row['ratio']:.2f} | {mark} |"
        )
    lines.append("")
    for case, kind, detail in r.verdicts:
        if kind != "fine":
            lines += [f"⚠️ nonlinear verdict of {case}: **{kind}** - {detail}", ""]
    for d in r.diagnosis:
        lines += [f"**Why not met:** {d}", ""]
    lines.append(
        "Q = diag("
        + ", ".join(f"{v:.4g}" for v in r.weights.Q)
        + "), R = diag("
        + ", ".join(f"{v:.4g}" for v in r.weights.R)
        + ")"
    )
    return "\n".join(lines)
