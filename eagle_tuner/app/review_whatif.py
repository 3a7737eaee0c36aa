"""The Review tab's what-if: this tab's design flown by the simulator on a recording's references,
as the panel shows it (overlay columns on the recording's samples, a metrics table with units).

`run(track, flight, preset) -> WhatIf` calls eagle_tuner.review's what-if on the flight (or the
whole recording) and keeps what the page needs; the simulation itself is eagle_tuner.review's.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from .review_data import Track

__all__ = ["WhatIf", "run", "metrics_table"]


@dataclass(frozen=True, eq=False)
class WhatIf:
    """t (M,) s on the recording's clock; rpy_deg, w (rad/s), u (-) (M, 3) of the simulated response;
    recorded and simulated: per-axis metrics {name: (3,) array}; summary and table: markdown."""

    t: np.ndarray
    rpy_deg: np.ndarray
    w: np.ndarray
    u: np.ndarray
    recorded: dict
    simulated: dict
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


#: (metric key, label with unit, scale) in table order.
ROWS = (
    ("rms_error_deg", "RMS tracking error (deg)", 1.0, "{:.2f}"),
    ("peak_error_deg", "peak tracking error (deg)", 1.0, "{:.2f}"),
    ("rms_u", "RMS input u (-)", 1.0, "{:.4f}"),
    ("saturated", "saturated samples (%)", 100.0, "{:.1f}"),
)


def metrics_table(recorded: dict, simulated: dict) -> str:
    """Markdown: one row per metric, recorded / what-if per axis (roll, pitch, yaw)."""
    lines = ["| recorded / what-if | roll | pitch | yaw |", "|---|---|---|---|"]
    for key, label, scale, fmt in ROWS:
        if key not in recorded and key not in simulated:
            continue
        r = np.asarray(recorded.get(key, [np.nan] * 3), dtype=float) * scale
        s = np.asarray(simulated.get(key, [np.nan] * 3), dtype=float) * scale
        cells = [f"{fmt.format(a)} / **{fmt.format(b)}**" for a, b in zip(r, s)]
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def run(track: Track, flight: int | None, preset) -> WhatIf:
    """The what-if of `preset`'s design on flight `flight` of `track` (None: the whole recording)."""
    from .. import review

    fn = getattr(review, "what_if", None)
    if fn is None:
        raise ValueError("what-if = unavailable: expected eagle_tuner.review.what_if (not in this build)")
    log: Any = track.source
    if log is None:
        raise ValueError(f"{track.name}: no flight data behind this track")
    if flight is not None:
        a, b = track.flights[flight]  # the page's list: indices into the same samples
        log = log.slice(a, b)
    r = fn(log, preset)
    return from_result(r)


def from_result(r) -> WhatIf:
    raise NotImplementedError
