"""One entry for fitting a recorded flight, whatever its rate: `eagle-tuner fit`, the Fit tab and
the review call it.

- A full-rate recording (seq increasing by one within its flights: the project's telemetry) goes
  to `fit.fit` on its longest flight (fit/estimate.py, tau identified).
- A decimated one (the original firmware's ~34 Hz log, or telemetry recorded with gaps) goes to
  `fit.decimated.fit_decimated` on all its flights (tau only when identifiable; a constant
  disturbance per axis).

Both are judged by fit.identify (an interval only where the data bound it and the value is
physically possible, cross-checked on the halves of the log), and `fit_log` adds the rate predictor
judged held out (`predict_log`: fit.predictor.validate on the flights' airborne records, beside
"persistence", the preset's model and, where its Gamma_n are identified, the fitted one).
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Callable, Sequence
from typing import Literal

import numpy as np

from ..core import quaternion as quat
from ..core.params import Parameters
from ..fit import FitError, FitResult, fit, from_arrays
from ..fit.data import vehicle_model
from ..fit.decimated import RateModel, fit_decimated, predict_rates
from ..fit.predictor import HORIZONS_S, RateRecord, Validation, validate
from .flight import FlightError, FlightLog, FlightSpan, Source, load

__all__ = [
    "fit_log",
    "fit_file",
    "is_decimated",
    "load_for_fit",
    "RateModel",
    "rate_record",
    "predict_log",
]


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
    horizons_s: Sequence[float] = HORIZONS_S,
) -> FitResult:
    """Fit `log` (module doc) and judge the rate predictor at `horizons_s` (s; empty: none);
    FitError with the reason when its data cannot give a fit."""
    result = _fit_parameters(log, params, model=model, holdout=holdout, fs=fs)
    if not horizons_s:
        return result
    try:
        pred = predict_log(log, params, result, horizons_s, holdout=holdout)
    except FitError as e:  # records the predictor cannot use (a reference that is not a rotation...)
        pred = Validation((), log.vehicle, refused=str(e), holdout=holdout)
    return dataclasses.replace(result, predictor=pred)


def _fit_parameters(
    log: FlightLog, params: Parameters, *, model: Literal["seed", "free"], holdout: float, fs: float | None
) -> FitResult:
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


def rate_record(log: FlightLog, *, airborne: bool = True) -> RateRecord:
    """The predictor's records of `log` (fit.predictor): its flights' airborne parts (or the whole
    flights), the attitude error in rad and the measured roll and pitch."""
    spans = tuple((f.air_start, f.air_stop) if airborne else (f.start, f.stop) for f in log.flights)
    q_ref = np.asarray(log.q_ref, dtype=float)
    # the controller's error (as review.whatif.tracking_error_deg, in rad); not imported from there:
    # review.whatif loads the simulator (numba, ~0.3 s), which a fit does not need
    err = quat.rotation_vector(quat.error(q_ref / np.linalg.norm(q_ref, axis=1, keepdims=True), log.q))
    tilt = quat.to_rpy(np.asarray(log.q, dtype=float))[:, :2]
    w_hat = log.w_hat
    if w_hat is not None and not np.all(np.isfinite(w_hat)):
        w_hat = None
    return RateRecord(
        log.t,
        log.w,
        log.n_hat,
        log.u,
        err,
        tilt,
        w_hat=w_hat,
        segments=spans or ((0, len(log)),),
        name=log.vehicle,
    )


def predict_log(
    log: FlightLog,
    params: Parameters,
    result: FitResult | None = None,
    horizons_s: Sequence[float] = HORIZONS_S,
    *,
    holdout: float = 0.25,
) -> Validation:
    """The rate predictor of `log` judged held out (fit.predictor.validate), with the preset's
    model and, where `result` identifies every Gamma_n, the fitted one beside it (both open loop,
    driven by the recorded inputs: fit.decimated.predict_rates)."""
    rec = rate_record(log)
    models = {"preset's model": RateModel.from_params(params, "preset")}
    if result is not None and all(e.identified for e in result.Gamma_n):
        models["fitted model"] = RateModel.from_fit(result, "fitted")
    segs = list(rec.segments)

    def runner(m: RateModel) -> Callable[[int, int], tuple[np.ndarray, np.ndarray]]:
        return lambda h, start: predict_rates(log.t, log.u, log.w, log.n_hat, m, h, segs, start)[:2]

    return validate(rec, horizons_s, holdout=holdout, physics={k: runner(m) for k, m in models.items()})


def _source(log: FlightLog, f: FlightSpan) -> str:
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
    horizons_s: Sequence[float] = HORIZONS_S,
) -> FitResult:
    """Load a .dat log or an .mcap recording (path or bytes) and fit it (module doc)."""
    return fit_log(
        load_for_fit(src, vehicle=vehicle, prefix=prefix),
        params,
        model=model,
        holdout=holdout,
        fs=fs,
        horizons_s=horizons_s,
    )
