"""The review of a recorded flight: what `eagle-tuner review` prints and the Review tab can show.

`review_log(log, preset)` gives one JSON-ready dict (finite numbers only; None where a number does
not exist): the log's summary and flights; a model fitted on the log (review.fitting: the
decimated fit for a firmware log) with its notes, or the reason there is none; and per flight:

- `what_if`: the recorded and the simulated tracking metrics per axis (review.whatif: the preset's
  design flown by the nonlinear simulator on the flight's own references); None, with the reason
  in `what_if_error`, for a flight the simulator cannot fly (longer than `whatif.MAX_SPAN_S`);
- `prediction`: the open-loop prediction of the rates `horizon_s` ahead from the recorded inputs
  (fit.decimated.predict_rates) against the measured rates, RMS rad/s per axis, for the preset's
  model, the fitted one and "rates stay as they are".
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ..core.presets import Preset
from ..fit import FitError, FitResult
from ..fit.decimated import RateModel, predict_rates
from ..sim import SimOptions
from .fitting import fit_log, is_decimated
from .flight import FlightError, FlightLog
from .whatif import AXES, what_if

__all__ = ["review_log", "prediction", "format_review", "finite"]

DEFAULT_HORIZON_S = 0.25
BODY = ("x", "y", "z")  #: the fit's axis names (body x, y, z = roll, pitch, yaw)


def finite(obj: Any) -> Any:
    """A JSON-ready copy: numpy to Python, NaN and inf to None (the --json promise)."""
    if isinstance(obj, dict):
        return {str(k): finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [finite(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return finite(obj.tolist())
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        return float(obj) if math.isfinite(obj) else None
    return obj


def prediction(flight: FlightLog, models: list[RateModel], horizon_s: float = DEFAULT_HORIZON_S) -> dict:
    """RMS (rad/s, per axis) of the open-loop `horizon_s`-ahead rate prediction of each model and of
    "rates stay as they are", over the whole flight (module doc)."""
    step = flight.median_step_s
    h = max(1, int(round(horizon_s / step))) if step > 0 else 1
    out: dict = {"horizon_s": None, "horizon_records": h, "unit": "rad/s", "models": {}}
    if len(flight) <= h + 1:
        out["models"] = {m.name: None for m in models}
        out["hold"] = None
        return out
    idx = hold = None
    for m in models:
        idx, pred, hold = predict_rates(flight.t, flight.u, flight.w, flight.n_hat, m, h)
        err = pred - flight.w[idx]
        out["models"][m.name] = {a: float(np.sqrt(np.mean(err[:, j] ** 2))) for j, a in enumerate(AXES)}
    if idx is not None and hold is not None:
        e = hold - flight.w[idx]
        out["hold"] = {a: float(np.sqrt(np.mean(e[:, j] ** 2))) for j, a in enumerate(AXES)}
        out["horizon_s"] = float(np.median(flight.t[idx] - flight.t[idx - h]))
        out["predictions"] = int(idx.size)
    return out


def _disturbance_Nm(result: FitResult | None, params) -> np.ndarray | None:
    if result is None or result.disturbance is None:
        return None
    return np.array([e.value for e in result.disturbance]) * np.asarray(params.derived.inertia)


def review_log(
    log: FlightLog,
    preset: Preset,
    *,
    flight: int | None = None,
    horizon_s: float = DEFAULT_HORIZON_S,
    options: SimOptions | None = None,
    fit: bool = True,
    disturbance: bool = False,
) -> dict:
    """The review of the module doc. flight: one flight number (0-based) or all; fit: fit a model on
    the log (its flights) for the prediction table; disturbance: add the fitted constant disturbance
    (as a torque, d I) to the what-if's plant (the airframe's imbalance)."""
    selected = list(range(len(log.flights))) if flight is None else [flight]
    flights = [log.flight(i) for i in selected]  # FlightError for a wrong number, before any work
    spans = [log.flights[i] for i in selected]
    design = preset.design()
    out: dict = {
        "source": log.source,
        "vehicle": log.vehicle,
        "preset": f"{preset.meta.group}/{preset.meta.name}",
        "log": log.summary(),
        "decimated": is_decimated(log),
        "fit": None,
        "fit_error": None,
        "flights": [],
    }
    models = [RateModel.from_params(preset.params, "preset")]
    result = None
    if fit:
        try:
            result = fit_log(log, preset.params)
        except FitError as e:
            out["fit_error"] = str(e)
    if result is not None:
        models.append(RateModel.from_fit(result, "fitted"))
        out["fit"] = {
            "Gamma_n": {a: e.as_dict() for a, e in zip(BODY, result.Gamma_n)},
            "Gamma_u": {a: e.as_dict() for a, e in zip(BODY, result.Gamma_u)},
            "disturbance": None
            if result.disturbance is None
            else {a: e.as_dict() for a, e in zip(BODY, result.disturbance)},
            "tau": result.tau.as_dict(),
            "tau_identified": result.tau_identified,
            "notes": list(result.notes),
            "held_out": {
                "horizon_s": result.prediction.horizon_s,
                "rms_fit": result.prediction.rms_fit.tolist(),
                "rms_preset": result.prediction.rms_preset.tolist(),
                "rms_hold": result.prediction.rms_hold.tolist(),
                "unit": "rad/s",
            },
        }
    dist = _disturbance_Nm(result, preset.params) if disturbance else None
    out["what_if_disturbance_Nm"] = None if dist is None else dist.tolist()
    for span, fl in zip(spans, flights):
        try:
            wi: dict | None = what_if(
                fl, preset.params, design, options=options, disturbance_Nm=dist
            ).as_dict()
            why = None
        except FlightError as e:  # a flight the simulator cannot fly: said, the rest still reviewed
            wi, why = None, str(e)
        out["flights"].append(
            {
                "flight": span.as_dict(),
                "what_if": wi,
                "what_if_error": why,
                "prediction": prediction(fl, models, horizon_s),
            }
        )
    return finite(out)


def _f(x, fmt: str) -> str:
    return "-" if x is None else format(x, fmt)


def _what_if_lines(lines: list[str], d: dict, f: dict, wi: dict) -> None:
    """One flight's what-if line and its table of the recorded and the simulated tracking."""
    lines.append(
        f"flight #{f['index']}: {f['start_s']:.2f} .. {f['end_s']:.2f} s ({f['duration_s']:.1f} s, "
        f"{f['samples']} samples); what-if with {d['preset']}: {wi['verdict']}"
        + (f" at {wi['diverged_at_s']:.2f} s" if wi["diverged_at_s"] is not None else "")
    )
    lines.append(f"  {'':6} {'tracking error RMS / peak (deg)':>32} {'RMS input':>16} {'saturated %':>14}")
    lines.append(f"  {'axis':6} {'recorded':>16} {'what-if':>15} {'rec':>8} {'sim':>7} {'rec':>7} {'sim':>6}")
    for a in AXES:
        r, m = wi["recorded"][a], wi["simulated"][a]
        lines.append(
            f"  {a:6} {_f(r['rms_err_deg'], '7.2f')} / {_f(r['peak_err_deg'], '5.1f')}"
            f"  {_f(m['rms_err_deg'], '6.2f')} / {_f(m['peak_err_deg'], '5.1f')}"
            f"  {_f(r['rms_u'], '7.3f')} {_f(m['rms_u'], '7.3f')}"
            f"  {_f(None if r['saturated_share'] is None else 100 * r['saturated_share'], '5.1f')}"
            f"  {_f(None if m['saturated_share'] is None else 100 * m['saturated_share'], '5.1f')}"
        )


def format_review(d: dict) -> str:
    """The text table of `eagle-tuner review` from review_log's dict."""
    s = d["log"]
    lines = [
        f"{d['source']}: vehicle {d['vehicle']}, {s['samples']} samples of {s['records']} records, "
        f"span {s['span_s']:.1f} s; preset {d['preset']}"
        + (
            "; decimated (~%.0f Hz)" % (1 / s["median_step_s"])
            if d["decimated"] and s["median_step_s"]
            else ""
        )
    ]
    for why, n in s["skipped"].items():
        lines.append(f"  skipped {n}: {why}")
    lines.append(f"{len(s['flights'])} flight(s) found:")
    for f in s["flights"]:
        lines.append(f"  #{f['index']}: {f['start_s']:.2f} .. {f['end_s']:.2f} s ({f['duration_s']:.1f} s)")
    if d["fit"] is not None:
        ft = d["fit"]
        lines.append(
            "fitted model (all flights): "
            + ", ".join(f"Gamma_n,{a} {_f(ft['Gamma_n'][a]['value'], '.3g')}" for a in ("x", "y", "z"))
            + f", Gamma_u,z {_f(ft['Gamma_u']['z']['value'], '.3g')}"
            + (
                ", d "
                + "/".join(_f(ft["disturbance"][a]["value"], ".2f") for a in ("x", "y", "z"))
                + " rad/s^2"
                if ft["disturbance"]
                else ""
            )
        )
        for n in ft["notes"]:
            lines.append(f"  note: {n}")
    elif d["fit_error"]:
        lines.append(f"no fitted model: {d['fit_error']}")
    for fr in d["flights"]:
        f, wi, pr = fr["flight"], fr["what_if"], fr["prediction"]
        lines.append("")
        if wi is None:
            lines.append(
                f"flight #{f['index']}: {f['start_s']:.2f} .. {f['end_s']:.2f} s ({f['duration_s']:.1f} s, "
                f"{f['samples']} samples); what-if: cannot, because {fr.get('what_if_error')}"
            )
        else:
            _what_if_lines(lines, d, f, wi)
        names = list(pr["models"])
        hs = pr["horizon_s"]
        lines.append(
            f"  open-loop rate prediction {_f(None if hs is None else hs * 1e3, '.0f')} ms ahead, RMS error "
            f"(rad/s): " + ", ".join(names) + ", rates stay"
        )
        for a in AXES:
            vals = [(pr["models"][n] or {}).get(a) for n in names] + [(pr.get("hold") or {}).get(a)]
            lines.append(f"  {a:6} " + "  ".join(_f(v, "8.3f") for v in vals))
    return "\n".join(lines)
