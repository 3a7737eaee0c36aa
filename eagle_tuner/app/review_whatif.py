"""The Review tab's what-if: this tab's design flown by the simulator on a recording's references,
as the panel shows it (overlay columns on the recording's samples, a metrics table with units).

`run(track, flight, preset) -> PageWhatIf` calls eagle_tuner.review's what-if on the flight (or the
whole recording) and keeps what the page needs; the simulation itself is eagle_tuner.review's. On
a flight the metrics are over its airborne part and the log's frame changes are undone first
(review.report.flight_what_if, as `eagle-tuner review` does). `trim_markdown(log, params)` is the
flight's constant tracking bias and hover trim (review.trim) as the page shows them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from ..core import quaternion as quat
from .review_data import Track

if TYPE_CHECKING:
    from ..core.design import Design
    from ..core.params import Parameters
    from ..core.presets import Preset
    from ..review.flight import FlightLog
    from ..review.whatif import Tracking

__all__ = ["PageWhatIf", "run", "metrics_table", "trim_markdown"]


@dataclass(frozen=True, eq=False)
class PageWhatIf:
    """The what-if as the page shows it (review.whatif.WhatIf is the simulated flight it comes from).

    t (M,) s on the recording's clock; rpy_deg, w (rad/s), u (-) (M, 3) of the simulated response;
    recorded and simulated: eagle_tuner.review Tracking (per-axis metrics); summary and table: markdown."""

    t: np.ndarray
    rpy_deg: np.ndarray
    w: np.ndarray
    u: np.ndarray
    recorded: Any
    simulated: Any
    summary: str
    table: str

    def on_samples(self, t: np.ndarray) -> dict[str, np.ndarray]:
        """The response at the recording's sample times t (N,), NaN outside the simulated span."""
        t = np.asarray(t, dtype=float)
        out = {}
        inside = (t >= self.t[0]) & (t <= self.t[-1])
        for k in ("rpy_deg", "w", "u"):
            v = getattr(self, k)
            a = np.full((t.size, 3), np.nan)
            for j in range(3):
                a[inside, j] = np.interp(t[inside], self.t, v[:, j])
            out[k] = a
        return out


#: (Tracking field, label with unit, scale, format) in table order (eagle_tuner.review.whatif).
ROWS = (
    ("rms_err_deg", "RMS tracking error (deg)", 1.0, "{:.2f}"),
    ("peak_err_deg", "peak tracking error (deg)", 1.0, "{:.2f}"),
    ("rms_u", "RMS input u (-)", 1.0, "{:.4f}"),
    ("saturated_share", "saturated samples (%)", 100.0, "{:.1f}"),
)


def metrics_table(recorded: Tracking, simulated: Tracking) -> str:
    """Markdown: one row per metric, recorded / what-if per axis (roll, pitch, yaw); recorded and
    simulated are eagle_tuner.review Tracking objects (per-axis arrays)."""
    lines = ["| recorded / **what-if** | roll | pitch | yaw |", "|---|---|---|---|"]
    for key, label, scale, fmt in ROWS:
        r = np.asarray(getattr(recorded, key), dtype=float) * scale
        s = np.asarray(getattr(simulated, key), dtype=float) * scale
        cells = [f"{fmt.format(a)} / **{fmt.format(b)}**" for a, b in zip(r, s)]
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def run(
    track: Track, flight: int | None, preset: Preset, design: Design, label: str | None = None
) -> PageWhatIf:
    """The what-if of `design` (the tab's current one, on `preset`'s parameters) on flight `flight`
    of `track` (None: the whole recording); ValueError (FlightError) if the data cannot be flown.
    `label` names the design in the summary (the tab's provenance: "eagle-2018 (modified)" for a
    modified one); default the preset's name."""
    # lazy: review.whatif costs ~0.6 s after the app's first tab (-X importtime, 2026-12-15), paid
    # by the first what-if, not by every page (this module loads with the Review panel)
    from ..review.report import flight_what_if
    from ..review.whatif import what_if

    log: Any = track.source
    if log is None:
        raise ValueError(f"what-if of {track.name}: no flight data behind it (a non-finite sample?)")
    span = "the whole recording"
    recorded = simulated = None
    if flight is not None:
        a, b = track.flights[flight]  # the page's list: indices into the same samples
        log = log.slice(a, b)
        span = f"flight {flight + 1}"
        run_ = flight_what_if(log, preset.params, design)
        r, recorded, simulated = run_.wi, run_.recorded, run_.simulated
        span += f" (metrics airborne, {run_.start_s:.1f}-{run_.end_s:.1f} s" + (
            f"; {run_.frame_jumps} frame change(s) of the log undone)" if run_.frame_jumps else ")"
        )
    else:
        r = what_if(log, preset.params, design)
        recorded, simulated = r.recorded, r.simulated
    verdict = (
        "stable"
        if r.verdict == "stable"
        else f"**{r.verdict}** at t = {r.diverged_at_s:.2f} s"
        if r.diverged_at_s is not None
        else f"**{r.verdict}**"
    )
    summary = (
        f"what-if on {span} ({r.t[-1] - r.t[0]:.1f} s, {r.t.size} samples at {design.fs:g} Hz): "
        f"this tab's design ({label or preset.meta.name or 'unsaved'}), same start attitude and reference "
        f"sequence; {verdict}. Dotted in the charts."
    )
    return PageWhatIf(
        t=np.asarray(r.t, dtype=float),
        rpy_deg=np.degrees(quat.to_rpy(np.asarray(r.q))),
        w=np.asarray(r.omega, dtype=float),
        u=np.asarray(r.u, dtype=float),
        recorded=recorded,
        simulated=simulated,
        summary=summary,
        table=metrics_table(recorded, simulated),
    )


def trim_markdown(log: FlightLog, params: Parameters) -> str:
    """Markdown: the flight's constant tracking bias per axis (mean error, deg, 95 % interval) apart
    from the RMS of what remains, and the hover trim (n_hat offsets in % of the hover speed, per
    axis and per motor; the motor commands where logged). `log` is one flight (a FlightLog)."""
    # lazy: review.trim loads with the review package's what-if (sim): the first flight shown pays it
    from ..review.trim import MOTORS, airborne, bias, trim

    b = bias(log)
    tr = trim(log, params)
    a, z = airborne(log)
    lines = [
        f"**Bias and trim** (airborne {float(log.t[a]):.1f}-{float(log.t[z - 1]):.1f} s)",
        "",
        "| | roll | pitch | yaw |",
        "|---|---|---|---|",
        "| tracking bias, mean error (deg) | "
        + " | ".join(f"{m:+.2f} [{lo:+.2f}, {hi:+.2f}]" for m, lo, hi in zip(b.mean, b.lo, b.hi))
        + " |",
        "| RMS of the rest (deg) | " + " | ".join(f"{x:.2f}" for x in b.rms_rest) + " |",
        "| RMS of the error (deg) | " + " | ".join(f"{x:.2f}" for x in b.rms) + " |",
    ]
    if tr.refused:
        lines.append("")
        lines.append(f"trim: cannot, because {tr.refused}")
        return "\n".join(lines)
    lines.append(
        "| trim: n_hat in hover (rps, % of hover speed) | "
        + " | ".join(f"{n:+.2f} ({p:+.1f} %)" for n, p in zip(tr.n_hat, tr.n_hat_pct))
        + " |"
    )
    lines.append("")
    lines.append(
        f"motor imbalance in hover ({tr.duration_s:.0f} s; % of the hover speed {tr.n_h:.1f} rps): "
        + ", ".join(f"{m} {p:+.1f} %" for m, p in zip(MOTORS, tr.per_motor_pct))
    )
    if tr.motors_pct is not None:
        lines.append("")
        lines.append(
            "motor commands in hover (% of their mean): "
            + ", ".join(f"{m} {p:+.1f} %" for m, p in zip(MOTORS, tr.motors_pct))
        )
    if tr.ref_deg is not None:
        lines.append("")
        lines.append(
            f"the reference held at roll {tr.ref_deg[0]:+.1f}, pitch {tr.ref_deg[1]:+.1f} deg (the pilot's trim)"
        )
    return "\n".join(lines)
