"""SimResult: the arrays of one run, its metrics and its verdict."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from .metrics import METRIC_UNITS, Metrics

__all__ = ["SimResult"]


@dataclass(frozen=True, eq=False)
class SimResult:
    """Rows k = 0..N-1 at t_k = k Ts (fewer if the run diverged and stopped early).

    t (N,) s; q (N, 4) wxyz; omega (N, 3) rad/s; n (N, 3) rps (motor speed deviations);
    xhat (N, 9) the estimate the controller used at t_k (the true reduced state under full-state
    feedback); u (N, 3) the command after saturation; q_ref (N, 4); motor_speeds (N, 4) rps =
    n_h + MOTOR_MIX @ n; saturated (N, 3) bool per axis; metrics per axis; verdict "stable" or
    "diverged", with diverged_at_s the first time the state left the finite / |w| <= omega_limit set.
    """

    t: np.ndarray
    q: np.ndarray
    omega: np.ndarray
    n: np.ndarray
    xhat: np.ndarray
    u: np.ndarray
    q_ref: np.ndarray
    motor_speeds: np.ndarray
    saturated: np.ndarray
    metrics: Metrics
    verdict: Literal["stable", "diverged"]
    diverged_at_s: float | None
    Ts: float

    @property
    def any_saturated(self) -> bool:
        return bool(self.saturated.any())

    def to_dict(self, *, arrays: bool = True) -> dict:
        """JSON-ready: t, q (w,x,y,z rows), omega, n, u, xhat, q_ref, motor_speeds, metrics, verdict."""
        out = {
            "verdict": self.verdict,
            "diverged_at_s": self.diverged_at_s,
            "Ts_s": self.Ts,
            "metrics": self.metrics.as_dict(),
            "metric_units": dict(METRIC_UNITS),
        }
        if arrays:
            for name in ("t", "q", "omega", "n", "u", "xhat", "q_ref", "motor_speeds"):
                out[name] = np.asarray(getattr(self, name)).tolist()
        return out
