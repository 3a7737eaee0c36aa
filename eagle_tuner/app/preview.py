"""Step-response preview of a design: fast enough to run on every slider event (a few ms).

`linear_step` runs the sampled closed loop of the design's own discrete model (Ad, Bd) with
state feedback u = sat(-K (x - x_ref)) clipped to u_max. Without noise or model mismatch the
Kalman estimate equals the state, so the observer does not enter this preview (its gain and
poles are shown beside it); the nonlinear simulator (eagle_tuner.sim) is used for the preview
when it is available, see `nonlinear_step`. Metrics follow the usual step-response definitions.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..core.params import MOTOR_MIX

__all__ = ["Preview", "AxisMetrics", "linear_step", "axis_metrics", "STEP_DEG", "DURATION"]

STEP_DEG = (10.0, 10.0, 10.0)  # roll, pitch, yaw step of the preview (degrees)
DURATION = 1.5  # s


@dataclass(frozen=True)
class AxisMetrics:
    rise: float  #: s, 10 % -> 90 % of the step (nan if never reached)
    overshoot: float  #: % of the step
    settling: float  #: s, last entry into the 2 % band (nan if never settled)
    peak_u: float  #: max |u| on this axis' input
    saturation: float  #: fraction of samples with |u| at its limit


@dataclass(frozen=True, eq=False)
class Preview:
    t: np.ndarray  #: (n,) s
    angles_deg: np.ndarray  #: (n, 3) roll, pitch, yaw
    ref_deg: np.ndarray  #: (3,)
    omega: np.ndarray  #: (n, 3) rad/s
    motor_rps: np.ndarray  #: (n, 4) motor speed deviations from hover, rps
    u: np.ndarray  #: (n, 3)
    u_max: np.ndarray  #: (3,)
    metrics: tuple[AxisMetrics, AxisMetrics, AxisMetrics]
    source: str  #: "linear" or "nonlinear"

    @property
    def saturating(self) -> bool:
        return any(m.saturation > 0.0 for m in self.metrics)


def axis_metrics(t: np.ndarray, y: np.ndarray, ref: float, u: np.ndarray, u_max: float) -> AxisMetrics:
    """Rise, overshoot, settling of y (step from 0 to ref) and the input's peak and saturation."""
    if ref == 0.0:
        return AxisMetrics(math.nan, 0.0, 0.0, float(np.max(np.abs(u))), 0.0)
    r = y / ref
    i10 = np.argmax(r >= 0.1) if np.any(r >= 0.1) else None
    i90 = np.argmax(r >= 0.9) if np.any(r >= 0.9) else None
    rise = float(t[i90] - t[i10]) if i10 is not None and i90 is not None else math.nan
    overshoot = max(0.0, float(np.max(r) - 1.0) * 100.0)
    outside = np.nonzero(np.abs(r - 1.0) > 0.02)[0]
    if outside.size == 0:
        settling = 0.0
    elif outside[-1] == r.size - 1:
        settling = math.nan
    else:
        settling = float(t[outside[-1] + 1])
    sat = float(np.mean(np.abs(u) >= u_max * (1.0 - 1e-9)))
    return AxisMetrics(rise, overshoot, settling, float(np.max(np.abs(u))), sat)


def linear_step(design, *, step_deg=STEP_DEG, duration: float = DURATION) -> Preview:
    """Closed loop of (Ad, Bd, K) with input saturation, from hover to a step in roll/pitch/yaw."""
    Ad, Bd, K, u_max = design.Ad, design.Bd, design.K, np.asarray(design.u_max)
    n = int(round(duration * design.fs)) + 1
    ref = np.radians(np.asarray(step_deg, dtype=float))
    # The reduced state carries q = sin(angle / 2) per axis; each axis alone, so exact per axis.
    x_ref = np.zeros(9)
    x_ref[:3] = np.sin(ref / 2.0)
    X = np.empty((n, 9))
    U = np.empty((n, 3))
    x = np.zeros(9)
    for k in range(n):
        u = np.clip(-K @ (x - x_ref), -u_max, u_max)
        X[k], U[k] = x, u
        x = Ad @ x + Bd @ u
    t = np.arange(n) / design.fs
    angles = np.degrees(2.0 * np.arcsin(np.clip(X[:, :3], -1.0, 1.0)))
    ref_deg = np.degrees(ref)
    metrics = tuple(axis_metrics(t, angles[:, j], ref_deg[j], U[:, j], u_max[j]) for j in range(3))
    return Preview(t=t, angles_deg=angles, ref_deg=ref_deg, omega=X[:, 3:6], motor_rps=X[:, 6:9] @ MOTOR_MIX.T,
                   u=U, u_max=u_max, metrics=metrics, source="linear")
