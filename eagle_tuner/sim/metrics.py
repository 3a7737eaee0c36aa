"""Every metric of a run, defined once, with its unit in its name (the page, the CLI and auto-tune
all read these; docs/simulator.md has the same table).

Step-response metrics (`AxisMetrics`, computed in the compiled kernel, sim.kernel.axis_metrics).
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

Which response they are taken on: with measurement or process noise on, `simulate` also flies the
run's noise-free twin (same scenario, gains, options and plant, noise off) and every metric is the
twin's (SimOptions.metrics_on = "twin", the default). Noise makes the true attitude jitter by
~0.13 deg (1 sigma) on eagle-2018, so a 2 % band round a 10 deg step (0.2 deg) is left again and
again and a noisy settling time says when the last jitter happened (4.4 s where the response
settles at 0.74 s). The metrics describe the design's response; the noisy trajectory is the
flight. metrics_on = "flight" takes them on the noisy run instead (then compare settling times
noise-free only).

Saturation metrics (`AxisSaturation`, `saturation_profile`, numpy, from a run's arrays), which tell
brief saturation from tracking lost:

- share: fraction of the samples on which the axis's input was limited                  [1]
- longest_s: the longest stretch of consecutive limited samples                         [s]
- lost_at_s: tracking lost: the start of the first limited stretch during which the axis's
  |r - y| rose by more than the run's band (2 % of its largest axis step, at least
  0.05 deg) above its smallest value so far in the stretch: the limited input could not
  stop the axis moving away from (or through) its reference. None: every limited
  stretch was brief saturation, the error kept shrinking.                             [s]
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from ..core.quaternion import to_rpy
from .columns import (
    M_OVERSHOOT,
    M_PEAK_ERR,
    M_PEAK_U,
    M_RISE,
    M_SATURATED,
    M_SETTLING,
    M_SSE,
    METRIC_FIELDS,
    N_METRICS,
)
from .scenario import AXES

__all__ = [
    "AxisMetrics",
    "Metrics",
    "METRIC_FIELDS",
    "METRIC_UNITS",
    "M_RISE",
    "M_OVERSHOOT",
    "M_SETTLING",
    "M_SSE",
    "M_PEAK_ERR",
    "M_PEAK_U",
    "M_SATURATED",
    "compute_metrics",
    "from_array",
    "AxisSaturation",
    "SATURATION_FIELDS",
    "saturation_profile",
    "angle_errors_deg",
    "band_deg",
    "BAND_FRACTION",
    "MIN_BAND_DEG",
]

METRIC_UNITS = {
    "rise_s": "s",
    "overshoot_pct": "%",
    "settling_s": "s",
    "sse_deg": "deg",
    "peak_err_deg": "deg",
    "peak_u": "fraction of full throttle",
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
        """(roll, pitch, yaw) metrics."""
        return (self.roll, self.pitch, self.yaw)

    @property
    def saturated(self) -> bool:
        """Whether any axis's input was limited during the run."""
        return any(a.saturated for a in self.axes)

    @property
    def peak_u(self) -> float:
        """Largest |u| over all axes (fraction of full throttle)."""
        return max(a.peak_u for a in self.axes)

    def as_dict(self) -> dict:
        """JSON-ready metrics.

        Returns
        -------
        dict
            {axis: {field: value}}, units of METRIC_UNITS, None where undefined.
        """
        return {name: asdict(a) for name, a in zip(AXES, self.axes)}


def _opt(v: float) -> float | None:
    return None if math.isnan(v) else v


def from_array(m: np.ndarray) -> Metrics:
    """Metrics from the kernel's (3, 7) array (NaN -> None for the undefined ones).

    Parameters
    ----------
    m : ndarray (3, N_METRICS)
        Per axis (roll, pitch, yaw), in the columns of METRIC_FIELDS: rise_s (s), overshoot_pct (%), settling_s (s), sse_deg (deg),
        peak_err_deg (deg), peak_u (fraction of full throttle), saturated (0 or 1).

    Returns
    -------
    Metrics
        The same numbers per axis, None where the metric is not defined.
    """
    # tolist() first: indexing numpy scalars one by one cost 6 us of a 0.35 ms simulate. Each column
    # by its name's index (METRIC_FIELDS); AxisMetrics declares its fields in that order
    # (tests/test_sim_metrics.py checks it), positional because keywords cost 1 us more per call.
    axes = [
        AxisMetrics(
            _opt(r[M_RISE]),
            _opt(r[M_OVERSHOOT]),
            _opt(r[M_SETTLING]),
            r[M_SSE],
            r[M_PEAK_ERR],
            r[M_PEAK_U],
            bool(r[M_SATURATED]),
        )
        for r in np.asarray(m, dtype=float).tolist()
    ]
    return Metrics(*axes)


def metric_array(
    q: np.ndarray, q_ref: np.ndarray, u: np.ndarray, sat_bits: np.ndarray, Ts: float
) -> np.ndarray:
    """The (3, 7) array of the module doc, from rows of q, q_ref (wxyz), u and saturation bits.

    Angles by kernel.rpy_deg, the formulas of core.quaternion.to_rpy, compiled (numpy costs 0.2 ms).
    """
    from . import kernel  # lazy: numba + its first kernel load, ~1.2 s CPU; sim.native's users skip it

    out = np.empty((3, N_METRICS))
    kernel.run_metrics(
        np.ascontiguousarray(q, dtype=float),
        np.ascontiguousarray(q_ref, dtype=float),
        np.ascontiguousarray(u, dtype=float),
        np.ascontiguousarray(sat_bits, dtype=np.uint8),
        float(Ts),
        out,
    )
    return out


def compute_metrics(
    q: np.ndarray, q_ref: np.ndarray, u: np.ndarray, sat_bits: np.ndarray, Ts: float
) -> Metrics:
    """The step metrics of a run's rows (module doc), as the kernel computes them.

    Parameters
    ----------
    q, q_ref : array_like (N, 4)
        Attitude and reference (w, x, y, z) at each sample.
    u : array_like (N, 3)
        Inputs (fractions of full throttle).
    sat_bits : array_like (N,) of uint8
        Bit j set: axis j was limited at that sample.
    Ts : float
        Sample period (s).

    Returns
    -------
    Metrics
        Rise, settling (s), overshoot (%), steady-state and peak error (deg), peak input and
        saturation per axis; None where undefined.
    """
    return from_array(metric_array(q, q_ref, u, sat_bits, Ts))


BAND_FRACTION = 0.02  #: the settling band: 2 % of the step
MIN_BAND_DEG = 0.05  #: a band for runs without a step (kicks): below the preview's resolution
SATURATION_FIELDS = ("share", "longest_s", "lost_at_s")


@dataclass(frozen=True)
class AxisSaturation:
    """How an axis's input was limited over a run (module doc): share [1], longest_s [s], lost_at_s [s]."""

    share: float
    longest_s: float
    lost_at_s: float | None

    @property
    def brief(self) -> bool:
        """Limited at times, but tracking was never lost."""
        return self.share > 0.0 and self.lost_at_s is None


def angle_errors_deg(q: np.ndarray, q_ref: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Reference minus attitude per Z-Y-X axis, and each axis's step (module doc).

    Parameters
    ----------
    q, q_ref : ndarray (N, 4)
        Attitude and reference (w, x, y, z) at each sample.

    Returns
    -------
    errors : ndarray (N, 3)
        Reference minus attitude (deg) per roll, pitch, yaw, wrapped to [-180, 180).
    steps : ndarray (3,)
        Each axis's step r1 - y0 (deg) as the step metrics define it: its error at the axis's last
        reference change (sample 0 if it never changes).
    """
    n = len(q)
    if n == 0:
        return np.zeros((0, 3)), np.zeros(3)
    ang = np.degrees(to_rpy(np.concatenate([q_ref, q])))  # one call: ~half the cost of two
    r = ang[:n]
    e = (r - ang[n:] + 180.0) % 360.0 - 180.0
    moved = np.abs(np.diff(r, axis=0)) > 1e-6  # (N-1, 3); the same tolerance as the kernel's
    steps = np.zeros(3)
    for j in range(3):
        k = np.flatnonzero(moved[:, j])
        steps[j] = e[k[-1] + 1 if k.size else 0, j]
    return e, steps


def band_deg(steps: np.ndarray, errors: np.ndarray) -> float:
    """The run's band (deg): 2 % of its largest axis step; without a step (a kick), 2 % of the
    largest error; at least MIN_BAND_DEG.

    Parameters
    ----------
    steps : ndarray (3,)
        Each axis's step (deg), from `angle_errors_deg`.
    errors : ndarray (N, 3)
        Reference minus attitude (deg).

    Returns
    -------
    float
        The settling band (deg).
    """
    peak = float(np.max(np.abs(steps))) if len(steps) else 0.0
    if peak < 1e-3 and errors.size:
        peak = float(np.max(np.abs(errors)))
    return max(BAND_FRACTION * peak, MIN_BAND_DEG)


def _stretches(flags: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(starts, ends exclusive) of the runs of True in a 1-d bool array."""
    d = np.diff(np.concatenate([[0], flags.astype(np.int8), [0]]))
    return np.flatnonzero(d == 1), np.flatnonzero(d == -1)


def saturation_profile(
    saturated: np.ndarray, errors: np.ndarray, Ts: float, band: float
) -> tuple[AxisSaturation, AxisSaturation, AxisSaturation]:
    """Per axis: AxisSaturation of the (N, 3) limited flags and (N, 3) errors (deg) (module doc).

    A stretch's error growth is the largest rise of |e| above its running minimum from the
    stretch's first sample to the first sample after it (where the last limited input has acted):
    an error that shrinks, then grows again while the input is still limited (an overshoot the
    limited brake could not stop) counts, as does one that grows from the start.

    Parameters
    ----------
    saturated : ndarray (N, 3) of bool
        Whether each axis's input was limited at each sample.
    errors : ndarray (N, 3)
        Reference minus attitude (deg).
    Ts : float
        Sample period (s).
    band : float
        The run's band (deg), from `band_deg`.

    Returns
    -------
    (AxisSaturation, AxisSaturation, AxisSaturation)
        For roll, pitch, yaw: share of samples limited [1], longest limited stretch (s), and when
        tracking was lost while limited (s; None if never).
    """
    out = []
    n = saturated.shape[0]
    hit = np.zeros(3, dtype=bool)
    np.any(np.asarray(saturated, dtype=bool).reshape(n, 3), axis=0, out=hit)
    for j in range(3):
        flags = np.asarray(saturated[:, j], dtype=bool)
        if not hit[j]:
            out.append(AxisSaturation(0.0, 0.0, None))
            continue
        starts, ends = _stretches(flags)
        a = np.abs(errors[:, j])
        lost = None
        for k0, k1 in zip(starts, ends):
            seg = a[k0 : min(k1, n - 1) + 1]
            if np.max(seg - np.minimum.accumulate(seg)) > band:
                lost = float(k0 * Ts)
                break
        out.append(AxisSaturation(float(flags.mean()), float((ends - starts).max() * Ts), lost))
    return (out[0], out[1], out[2])
