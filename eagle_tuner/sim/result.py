"""SimResult: the arrays of one run, its metrics and its verdict."""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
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
    twin: with noise on (and SimOptions.metrics_on "twin"), the noise-free twin run whose metrics
    `metrics` are (sim/metrics.py); None when the run is noise-free or metrics_on is "flight".

    motor_speeds and saturated are formed from the kernel's rows on first access: most callers (a
    slider's preview, auto-tune, a batch) read only q, u and the metrics, and building both arrays
    cost a quarter of the Python work around a 0.35 ms run.
    """

    t: np.ndarray
    q: np.ndarray
    omega: np.ndarray
    n: np.ndarray
    xhat: np.ndarray
    u: np.ndarray
    q_ref: np.ndarray
    saturation_bits: np.ndarray  # (N,) uint8: bit j set = axis j was limited at t_k
    metrics: Metrics
    verdict: Literal["stable", "diverged"]
    diverged_at_s: float | None
    Ts: float
    n_hover: float = field(default=0.0, repr=False)  # rps, hover speed of the plant flown
    motor_mix: np.ndarray = field(
        default_factory=lambda: np.zeros((4, 3)), repr=False
    )  # core.params.MOTOR_MIX
    twin: SimResult | None = None

    @cached_property
    def motor_speeds(self) -> np.ndarray:
        """(N, 4) rps: n_h + MOTOR_MIX @ n per row."""
        return self.n_hover + self.n @ self.motor_mix.T

    @cached_property
    def saturated(self) -> np.ndarray:
        """(N, 3) bool: axis j's input was limited at t_k."""
        return ((self.saturation_bits[:, None] >> np.arange(3, dtype=np.uint8)) & 1).astype(bool)

    @property
    def any_saturated(self) -> bool:
        """Whether any axis's input was limited at any sample."""
        return bool(self.saturation_bits.any())

    def to_dict(self, *, arrays: bool = True) -> dict:
        """JSON-ready: t, q (w,x,y,z rows), omega, n, u, xhat, q_ref, motor_speeds, metrics, verdict.

        Parameters
        ----------
        arrays : bool
            Include the per-sample arrays (t in s, omega in rad/s, n and motor_speeds in rev/s, u in
            fractions of full throttle); False: the verdict and metrics only.

        Returns
        -------
        dict
            Plain lists and numbers, with the metrics' units.
        """
        out = {
            "verdict": self.verdict,
            "diverged_at_s": self.diverged_at_s,
            "Ts_s": self.Ts,
            "metrics": self.metrics.as_dict(),
            "metric_units": dict(METRIC_UNITS),
            "metrics_on": "flight" if self.twin is None else "noise-free twin",
        }
        if arrays:
            for name in ("t", "q", "omega", "n", "u", "xhat", "q_ref", "motor_speeds"):
                out[name] = np.asarray(getattr(self, name)).tolist()
        return out
