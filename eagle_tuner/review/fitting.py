"""One entry for fitting a recorded flight, whatever its rate: `eagle-tuner fit`, the Fit tab and
the review call it.

- A full-rate recording (seq increasing by one within its flights: the project's telemetry) goes
  to `fit.fit` on its longest flight (fit/estimate.py, tau identified).
- A decimated one (the original firmware's ~34 Hz log, or telemetry recorded with gaps) goes to
  `fit.decimated.fit_decimated` on all its flights (tau only when identifiable; a constant
  disturbance per axis).
"""

from __future__ import annotations

import os
from typing import Literal

import numpy as np

from ..core.params import Parameters
from ..fit import FitError, FitResult, fit, from_arrays
from ..fit.data import vehicle_model
from ..fit.decimated import RateModel, fit_decimated
from .flight import FlightError, FlightLog, Source, load

__all__ = ["fit_log", "fit_file", "is_decimated", "load_for_fit", "RateModel"]


def is_decimated(log: FlightLog) -> bool:
    """True when the samples skip control samples (median seq step > 1): the inputs between unknown."""
    if len(log) < 2:
        return False
    return float(np.median(np.diff(log.seq))) > 1.5


def load_for_fit(src: Source, *, vehicle: str | None = None, prefix: str = "eagle") -> FlightLog:
    """review.load, with its FlightError as the FitError the fit's callers handle."""
    try:
        return load(src, vehicle=vehicle, prefix=prefix)
    except FlightError as e:
        raise FitError(e.field, e.value, e.expected) from None


def fit_log(
    log: FlightLog,
    params: Parameters,
    *,
    model: Literal["seed", "free"] = "seed",
    holdout: float = 0.25,
    fs: float | None = None,
) -> FitResult:
    """Fit `log` (module doc); FitError with the reason when its data cannot give a fit."""
    if not log.flights:
        raise FitError(
            "flights",
            f"none in {len(log)} samples",
            "an armed stretch of at least 1 s reaching flight throttle (a flight, not the ground)",
        )
    if is_decimated(log):
        segs = [(f.start, f.stop) for f in log.flights]
        return fit_decimated(
            log.t,
            log.u,
            log.w,
            log.n_hat,
            params,
            segments=segs,
            q=log.q,
            holdout=holdout,
            model=model,
            vehicle=log.vehicle,
            source=log.source,
        )
    longest = max(log.flights, key=lambda f: f.samples)
    fl = log.slice(longest.start, longest.stop)
    flight = from_arrays(
        fl.t, fl.u, fl.q, fl.w, fl.n_hat, seq=fl.seq, vehicle=log.vehicle, source=_source(log, longest)
    )
    # The parameters the vehicle's observer ran on, from the recording's active set (fit.data)
    vehicle = vehicle_model(fl.gainsets, fl.gains_id)[0] if fl.gains_id is not None else None
    return fit(flight, params, model=model, holdout=holdout, fs=fs, vehicle_params=vehicle)


def _source(log: FlightLog, f) -> str:
    if len(log.flights) == 1 and f.start == 0 and f.stop == len(log):
        return log.source
    return f"{log.source} (flight #{f.index}, {f.start_s:.2f} .. {f.end_s:.2f} s)"


def fit_file(
    src: Source | os.PathLike,
    params: Parameters,
    *,
    vehicle: str | None = None,
    prefix: str = "eagle",
    model: Literal["seed", "free"] = "seed",
    holdout: float = 0.25,
    fs: float | None = None,
) -> FitResult:
    """Load a .dat log or an .mcap recording (path or bytes) and fit it (module doc)."""
    return fit_log(
        load_for_fit(src, vehicle=vehicle, prefix=prefix), params, model=model, holdout=holdout, fs=fs
    )
