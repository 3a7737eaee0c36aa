"""What a model fit returns: `Estimate` (a value and its 95 % interval), the held-out `Prediction`
and the whole `FitResult`, shared by the fits (fit/estimate.py, fit/decimated.py), their judge
(fit/identify.py) and the report (fit/report.py); ``fit.estimate`` re-exports them.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..core.params import Parameters
from .data import Flight
from .predictor import Validation

__all__ = ["AXES", "Estimate", "Prediction", "FitResult"]

AXES = ("x", "y", "z")


@dataclass(frozen=True)
class Estimate:
    """A value with its 95 % confidence interval and jackknife standard error; `why` says, when not
    empty, why the data do not identify it (fit.identify: no bounded interval, a value that is not
    physically possible, halves of the log that disagree); the value is then least squares' only."""

    value: float
    lo: float
    hi: float
    se: float
    unit: str = ""
    why: str = ""

    @property
    def identified(self) -> bool:
        """The data bound it and it is physically possible (a bounded interval, no reason against)."""
        return not self.why and math.isfinite(self.lo) and math.isfinite(self.hi)

    @property
    def rel_halfwidth(self) -> float:
        return 0.5 * (self.hi - self.lo) / abs(self.value) if self.value else math.inf

    def refused(self, why: str) -> Estimate:
        """This estimate marked not identifiable, for `why` (the interval dropped)."""
        return Estimate(self.value, -math.inf, math.inf, math.nan, self.unit, why)

    def as_dict(self) -> dict:
        """JSON-ready; an interval that does not exist (not identifiable, unbounded) is None, and a
        value that is not identified is None too (its least-squares number as "least_squares")."""
        f = lambda v: float(v) if math.isfinite(v) else None  # noqa: E731
        out = {"value": f(self.value), "ci95": [f(self.lo), f(self.hi)], "se": f(self.se), "unit": self.unit}
        if not self.identified:
            out.update(value=None, least_squares=f(self.value), ci95=[None, None], se=None)
        out["identified"] = self.identified
        out["why"] = self.why
        return out


@dataclass(frozen=True)
class Prediction:
    """h-step-ahead prediction RMS errors of w per axis (rad/s) on held-out data, and the traces."""

    horizon_s: float
    rms_fit: np.ndarray
    rms_preset: np.ndarray
    rms_hold: np.ndarray
    t: np.ndarray  #: times of the predicted samples
    measured: np.ndarray  #: (n, 3)
    fit: np.ndarray
    preset: np.ndarray

    @property
    def improvement(self) -> np.ndarray:
        """1 - rms_fit / rms_preset per axis (positive: the fit predicts better than the preset)."""
        return 1.0 - self.rms_fit / self.rms_preset


@dataclass(frozen=True, eq=False)
class FitResult:
    tau: Estimate
    Gamma_n: tuple[Estimate, Estimate, Estimate]
    Gamma_u: tuple[Estimate, Estimate, Estimate]
    inertia: tuple[Estimate, Estimate, Estimate]  #: I_xx, I_yy, I_zz implied (module doc)
    Izz_from_k4: Estimate | None
    prediction: Prediction
    residual_std: np.ndarray  #: per axis, of the window equation (rad/s)
    params: Parameters  #: the preset's parameters the fit started from
    model: str
    delay_samples: int  #: input delay found (or given), control samples
    samples: int
    train_samples: int
    test_samples: int
    windows: int
    window_s: float
    flight: Flight
    #: constant disturbance per axis (rad/s^2), fitted on decimated flights; None when not fitted
    disturbance: tuple[Estimate, Estimate, Estimate] | None = None
    #: what the checks found, each with its reason (model mismatch, what could not be identified)
    notes: tuple[str, ...] = ()
    tau_identified: bool = True
    decimated: bool = False  #: fitted on records of a decimated log (fit.decimated)
    checks: dict = dataclasses.field(default_factory=dict)  #: the numbers behind the notes
    k1_mismatch: bool = False  #: n_hat disagrees with the preset's k1 (module doc): inertias unreliable
    #: the rate predictor judged held out (fit.predictor.validate), when the caller ran it
    predictor: Validation | None = None

    def as_dict(self) -> dict:
        p = self.prediction
        return {
            "tau": self.tau.as_dict(),
            "model": self.model,
            "delay_samples": self.delay_samples,
            "Gamma_n": {a: e.as_dict() for a, e in zip(AXES, self.Gamma_n)},
            "Gamma_u": {a: e.as_dict() for a, e in zip(AXES, self.Gamma_u)},
            "inertia": {f"I{a}{a}": e.as_dict() for a, e in zip(AXES, self.inertia)},
            "Izz_from_k4": None if self.Izz_from_k4 is None else self.Izz_from_k4.as_dict(),
            "prediction": {
                "horizon_s": p.horizon_s,
                "rms_fit": p.rms_fit.tolist(),
                "rms_preset": p.rms_preset.tolist(),
                "rms_hold": p.rms_hold.tolist(),
                "unit": "rad/s",
            },
            "preset_values": {
                "tau": self.params.motor.tau,
                "Gamma_n": self.params.derived.Gamma_n.tolist(),
                "Gamma_u": self.params.derived.Gamma_u.tolist(),
                "inertia": self.params.derived.inertia.tolist(),
            },
            "samples": self.samples,
            "train_samples": self.train_samples,
            "test_samples": self.test_samples,
            "windows": self.windows,
            "window_s": self.window_s,
            "vehicle": self.flight.vehicle,
            "source": self.flight.source,
            "fs": self.flight.fs,
            "disturbance": None
            if self.disturbance is None
            else {a: e.as_dict() for a, e in zip(AXES, self.disturbance)},
            "notes": list(self.notes),
            "tau_identified": self.tau_identified,
            "decimated": self.decimated,
            "k1_mismatch": self.k1_mismatch,
            "checks": _finite(self.checks),
            "predictor": None if self.predictor is None else self.predictor.as_dict(),
        }


def _finite(obj: Any) -> Any:
    """JSON-ready copy with NaN/inf as None (intervals that do not exist)."""
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v) for v in obj]
    if isinstance(obj, (float, np.floating)):
        return float(obj) if math.isfinite(obj) else None
    if isinstance(obj, np.integer):
        return int(obj)
    return obj
