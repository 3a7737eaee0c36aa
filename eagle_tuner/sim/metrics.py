"""Step-response metrics per axis, with their units in the field names.

The response of an axis is its Z-Y-X Euler angle (deg, core.quaternion.to_rpy) against the
reference's. The event is the last change of that axis's reference (t = 0 if it never changes, so
an initial tilt is a "step" from the tilt to zero); y0 is the angle then, r1 the final reference and
step = r1 - y0. Over the samples from the event on:

- rise_s: time from 10 % to 90 % of the way from y0 to r1 (first crossings)              [s]
- overshoot_pct: largest excursion beyond r1 as a percentage of |step|                  [%]
- settling_s: time from the event until |y - r1| stays within 2 % of |step|             [s]
- sse_deg: steady-state error r1 - y, mean over the last 10 % of the samples            [deg]
- peak_err_deg: largest |r - y| (also defined for a kick with no step)                  [deg]
- peak_u: largest |u| of the axis over the run (fraction of full throttle)             [1]
- saturated: the axis's input was limited at least once                                 [bool]

rise_s, overshoot_pct and settling_s are None when not defined: |step| < 1e-3 deg (nothing to
respond to), 90 % never reached (rise_s), still outside the band at the end (settling_s).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from . import kernel
from .scenario import AXES

__all__ = ["AxisMetrics", "Metrics", "METRIC_FIELDS", "METRIC_UNITS", "compute_metrics", "from_array"]

METRIC_FIELDS = ("rise_s", "overshoot_pct", "settling_s", "sse_deg", "peak_err_deg", "peak_u", "saturated")
METRIC_UNITS = {
    "rise_s": "s",
    "overshoot_pct": "%",
    "settling_s": "s",
    "sse_deg": "deg",
    "peak_err_deg": "deg",
    "peak_u": "1 (throttle)",
    "saturated": "bool",
}


@dataclass(frozen=True)
class AxisMetrics:
    rise_s: float | None
    overshoot_pct: float | None
    settling_s: float | None
    sse_deg: float
    peak_err_deg: float
    peak_u: float
    saturated: bool


@dataclass(frozen=True)
class Metrics:
    """Per-axis metrics (roll, pitch, yaw); `saturated` and `peak_u` over all axes."""

    roll: AxisMetrics
    pitch: AxisMetrics
    yaw: AxisMetrics

    @property
    def axes(self) -> tuple[AxisMetrics, AxisMetrics, AxisMetrics]:
        return (self.roll, self.pitch, self.yaw)

    @property
    def saturated(self) -> bool:
        return any(a.saturated for a in self.axes)

    @property
    def peak_u(self) -> float:
        return max(a.peak_u for a in self.axes)

    def as_dict(self) -> dict:
        return {name: asdict(a) for name, a in zip(AXES, self.axes)}


def _opt(v: float) -> float | None:
    return None if math.isnan(v) else float(v)


def from_array(m: np.ndarray) -> Metrics:
    """Metrics from the kernel's (3, 7) array (NaN -> None for the undefined ones)."""
    axes = [
        AxisMetrics(_opt(r[0]), _opt(r[1]), _opt(r[2]), float(r[3]), float(r[4]), float(r[5]), bool(r[6]))
        for r in m
    ]
    return Metrics(*axes)


def metric_array(
    q: np.ndarray, q_ref: np.ndarray, u: np.ndarray, sat_bits: np.ndarray, Ts: float
) -> np.ndarray:
    """The (3, 7) array of the module doc, from rows of q, q_ref (wxyz), u and saturation bits.

    Angles by kernel.rpy_deg, the formulas of core.quaternion.to_rpy, compiled (numpy costs 0.2 ms).
    """
    out = np.empty((3, kernel.N_METRICS))
    kernel.run_metrics(
        np.ascontiguousarray(q, dtype=float),
        np.ascontiguousarray(q_ref, dtype=float),
        np.ascontiguousarray(u, dtype=float),
        np.ascontiguousarray(sat_bits, dtype=np.uint8),
        float(Ts),
        out,
    )
    return out


def compute_metrics(q, q_ref, u, sat_bits, Ts) -> Metrics:
    return from_array(metric_array(q, q_ref, u, sat_bits, Ts))
