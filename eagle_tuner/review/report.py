"""The review of a recorded flight: what `eagle-tuner review` prints and the Review tab can show.

`review_log(log, preset)` gives one JSON-ready dict (finite numbers only; None where a number does
not exist):

- the log's summary and flights (each with its airborne part: review.flight);
- `fit`: the model fitted on the log (review.fitting: the decimated fit for a firmware log), each
  parameter with its interval only where the data identify it, else None and the reason
  (fit.identify), and its notes; or `fit_error`, the reason there is none;
- `prediction`: the rate predictor judged held out on the log's airborne records (fit.predictor:
  the first 75 % trained, the rest tested) at 0.03, 0.1 and 0.25 s (and the review's horizon):
  RMS per axis for "persistence" (rates stay as they are), the preset's model and the fitted
  predictor (persistence where it does not earn its place); never in-sample figures;
- per flight: `bias` (the constant tracking error per axis and the RMS of what remains), `trim`
  (the hover n_hat offsets as a motor imbalance in % of the hover speed: review.trim), `what_if`
  (the preset's design flown by the nonlinear simulator on the flight's references, whole flight:
  review.whatif) and `airborne` (recorded against what-if tracking metrics over the airborne part:
  the ground spin-up has no counterpart in a simulation that starts flying at once); both None,
  with the reason in `what_if_error`, for a flight the simulator cannot fly (longer than
  `whatif.MAX_SPAN_S`), whose bias and trim are still reviewed;
- with `step`: per flight `step`, the attitude step response estimated from the flight with its
  95 % band, beside the step the preset's design predicts (review.step), or per axis the reason
  the flight cannot support it;
- with `disturbance`: the constant body torque estimated together with the plant it is added to
  (review.trim: the what-if then has the recorded bias), and each flight's what-if with it
  (`with_disturbance`).

Before the what-if the log's frame changes are undone (review.flight.without_frame_jumps: eagle3's
yaw offset of 17 deg would otherwise be a reference step the real vehicle never flew).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import numpy.typing as npt

from ..core.design import Design
from ..core.gainset import Controller
from ..core.params import Parameters
from ..core.presets import Preset
from ..fit import FitError, FitResult
from ..fit.decimated import RateModel, predict_rates
from ..fit.predictor import HORIZONS_S
from ..fit.report import prediction_lines
from ..sim import SimOptions
from .fitting import fit_log, is_decimated, predict_log
from .flight import FlightError, FlightLog, without_frame_jumps
from .step import flight_step, format_step, from_dict, with_prediction
from .trim import airborne, bias, bias_of_errors, closed_loop_gain, disturbance_torque, trim
from .whatif import AXES, WhatIf, recorded_saturation, tracking, tracking_error_deg, what_if

__all__ = ["review_log", "prediction", "format_review", "finite", "flight_what_if", "AirborneWhatIf"]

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
    """In-sample check of physics models (not what the review shows): RMS (rad/s, per axis) of the
    open-loop `horizon_s`-ahead rate prediction of each model and of "rates stay as they are", over
    the whole flight. The review's figures are held out (`review_log`'s `prediction`)."""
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


class AirborneWhatIf:
    """One flight's what-if with its airborne comparison: `wi` (review.whatif.WhatIf, the whole
    flight), `recorded` / `simulated` (Tracking over the airborne part), `sim_bias_deg` (3,) the
    what-if's mean error there, `start_s` / `end_s` the airborne part, `frame_jumps` undone."""

    def __init__(self, flight: FlightLog, wi: WhatIf, jumps: int, u_max: npt.ArrayLike) -> None:
        a, b = airborne(flight)
        self.wi = wi
        self.frame_jumps = jumps
        self.start_s, self.end_s = float(flight.t[a]), float(flight.t[b - 1])
        sat = recorded_saturation(flight, np.asarray(u_max))
        self.recorded = tracking(flight.q_ref[a:b], flight.q[a:b], flight.u[a:b], sat[a:b], flight.t[a:b])
        k = (wi.t >= self.start_s) & (wi.t <= self.end_s)
        self.simulated = tracking(wi.q_ref[k], wi.q[k], wi.u[k], wi.saturated[k], wi.t[k])
        e = tracking_error_deg(wi.q_ref[k], wi.q[k])
        self.sim_bias = bias_of_errors(wi.t[k], e)

    def as_dict(self) -> dict:
        """JSON-ready: the airborne part and both Tracking tables."""
        return {
            "start_s": self.start_s,
            "end_s": self.end_s,
            "recorded": self.recorded.as_dict(),
            "simulated": self.simulated.as_dict(),
            "simulated_bias_deg": [float(x) for x in self.sim_bias.mean],
            "frame_jumps_undone": self.frame_jumps,
            "verdict": self.wi.verdict,
        }


def flight_what_if(
    flight: FlightLog,
    params: Parameters,
    design: Design | Controller,
    *,
    options: SimOptions | None = None,
    disturbance_Nm: npt.ArrayLike | None = None,
) -> AirborneWhatIf:
    """review.whatif.what_if of one flight with its frame changes undone, compared over its airborne
    part (module doc).

    Parameters
    ----------
    flight : FlightLog
        One flight (`log.flight(i)`).
    params : Parameters
        The plant simulated.
    design : Design or Controller
        The gains flown.
    options : SimOptions, optional
        The simulator's options (review.whatif's defaults when None).
    disturbance_Nm : array_like (3,), optional
        Constant body torque added to the plant, N m.

    Returns
    -------
    AirborneWhatIf
        The what-if and the airborne comparison.
    """
    fl, jumps = without_frame_jumps(flight)
    wi = what_if(fl, params, design, options=options, disturbance_Nm=disturbance_Nm)
    return AirborneWhatIf(fl, wi, jumps, design.u_max)  # a Design's or a Controller's limits


def _disturbance(
    preset: Preset,
    design: Design | Controller,
    options: SimOptions | None,
    flights: Sequence[FlightLog],
    runs: Sequence[AirborneWhatIf],
) -> tuple[np.ndarray | None, dict]:
    """(torque (3,) N m or None, the review's dict): the constant body torque that gives the preset's
    plant, flown by `design`, the recorded tracking bias, the flights weighted by their airborne
    records (module doc); refused where the design leaves no steady error per torque."""
    G = closed_loop_gain(preset.params, design, options)
    if not (np.all(np.diag(G) > 0) and np.linalg.cond(G) < 1e6):
        return None, {
            "torque_Nm": None,
            "refused": "the design leaves no steady tracking error per N m of torque (G = "
            f"{np.round(G, 3).tolist()} deg/N m): a constant disturbance cannot be told from the bias",
        }
    weights = np.array([r.recorded.samples for r in runs], dtype=float)
    rec = np.array([bias(fl).mean for fl in flights])
    sim = np.array([r.sim_bias.mean for r in runs])
    diff = (weights[:, None] * (rec - sim)).sum(axis=0) / max(weights.sum(), 1.0)
    torque = disturbance_torque(diff, np.zeros(3), G)
    return torque, {
        "torque_Nm": torque.tolist(),
        "per_flight_Nm": [disturbance_torque(rec[i], sim[i], G).tolist() for i in range(len(runs))],
        "gain_deg_per_Nm": G.tolist(),
        "method": (
            "the constant body torque that gives the preset's plant, flown by the preset's design, "
            "the recorded tracking bias (airborne, weighted by records over the flights reviewed)"
        ),
        "refused": None,
    }


def _fit_dict(result: FitResult) -> dict:
    return {
        "Gamma_n": {a: e.as_dict() for a, e in zip(BODY, result.Gamma_n)},
        "Gamma_u": {a: e.as_dict() for a, e in zip(BODY, result.Gamma_u)},
        "inertia": {f"I{a}{a}": e.as_dict() for a, e in zip(BODY, result.inertia)},
        "disturbance": None
        if result.disturbance is None
        else {a: e.as_dict() for a, e in zip(BODY, result.disturbance)},
        "tau": result.tau.as_dict(),
        "tau_identified": result.tau_identified,
        "decimated": result.decimated,
        "notes": list(result.notes),
    }


def _horizons(horizon_s: float) -> tuple[float, ...]:
    hs = list(HORIZONS_S)
    if all(abs(h - horizon_s) > 1e-9 for h in hs):
        hs.append(horizon_s)
    return tuple(sorted(hs))


def review_log(
    log: FlightLog,
    preset: Preset,
    *,
    flight: int | None = None,
    horizon_s: float = DEFAULT_HORIZON_S,
    options: SimOptions | None = None,
    fit: bool = True,
    disturbance: bool = False,
    step: bool = False,
) -> dict:
    """The review of the module doc. flight: one flight number (0-based) or all; fit: fit a model
    and judge the rate predictor on the log (its flights); disturbance: estimate the constant
    disturbance torque with the preset's plant and fly each what-if with it too; step: estimate
    each flight's attitude step response (review.step)."""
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
        "prediction": None,
        "prediction_error": None if fit else "not run (--no-fit)",
        "disturbance": None,
        "flights": [],
    }
    result = None
    if fit and log.flights:
        try:
            result = fit_log(log, preset.params, horizons_s=())
        except FitError as e:
            out["fit_error"] = str(e)
        if result is not None:
            out["fit"] = _fit_dict(result)
        try:
            val = predict_log(log, preset.params, result, _horizons(horizon_s))
            out["prediction"] = val.as_dict()
            out["prediction_error"] = val.refused
        except FitError as e:
            out["prediction_error"] = str(e)
    elif fit:
        out["fit_error"] = out["prediction_error"] = "no flight in the log"
    runs: list[AirborneWhatIf | None] = []
    errors: list[str | None] = []
    for fl in flights:
        try:
            runs.append(flight_what_if(fl, preset.params, design, options=options))
            errors.append(None)
        except FlightError as e:  # a flight the simulator cannot fly: said, the rest still reviewed
            runs.append(None)
            errors.append(str(e))
    flown = [(fl, r) for fl, r in zip(flights, runs) if r is not None]
    torque = None
    if disturbance and flown:
        torque, out["disturbance"] = _disturbance(
            preset, design, options, [fl for fl, _ in flown], [r for _, r in flown]
        )
    out["what_if_disturbance_Nm"] = None if torque is None else torque.tolist()
    for span, fl, run, why in zip(spans, flights, runs, errors):
        entry = {
            "flight": span.as_dict(),
            "bias": bias(fl).as_dict(),
            "trim": trim(fl, preset.params).as_dict(),
            "what_if": None if run is None else run.wi.as_dict(),
            "what_if_error": why,
            "airborne": None if run is None else run.as_dict(),
            "with_disturbance": None,
            "step": None,
        }
        if step:
            entry["step"] = with_prediction(flight_step(fl), preset.params, design).as_dict()
        if torque is not None and run is not None:
            entry["with_disturbance"] = flight_what_if(
                fl, preset.params, design, options=options, disturbance_Nm=torque
            ).as_dict()
        out["flights"].append(entry)
    return finite(out)


def _f(x: float | None, fmt: str) -> str:
    return "-" if x is None else format(x, fmt)


def _signed(x: float | None, fmt: str = "+.2f") -> str:
    return "-" if x is None else format(x, fmt)


def format_prediction(p: dict | None, error: str | None) -> list[str]:
    """The held-out prediction table's lines (fit.report.prediction_lines of review_log's dict)."""
    return prediction_lines(p, error)


def _param_line(name: str, e: dict, unit: str) -> str:
    if e.get("identified"):
        lo, hi = e["ci95"]
        return f"{name} {e['value']:.4g} [{lo:.4g}, {hi:.4g}] {unit}"
    return f"{name}: not identifiable from this log ({e.get('why') or 'no bounded interval'})"


def _bias_trim_lines(lines: list[str], b: dict, tr: dict) -> None:
    """One flight's tracking bias and hover trim lines (review_log's dicts)."""
    lines.append(
        "  tracking bias (mean error, airborne): "
        + ", ".join(
            f"{a} {_signed(b[a]['mean_deg'])} deg [{_signed(b[a]['ci95_deg'][0])}, {_signed(b[a]['ci95_deg'][1])}]"
            for a in AXES
        )
        + "; RMS of the rest "
        + " / ".join(_f(b[a]["rms_rest_deg"], ".2f") for a in AXES)
        + " deg"
    )
    if tr["refused"]:
        lines.append(f"  trim: cannot, because {tr['refused']}")
    else:
        pct = tr["n_hat_pct_of_hover"]
        ref = tr["reference_roll_pitch_deg"]
        lines.append(
            f"  trim in hover ({tr['duration_s']:.0f} s; the reference held at roll {ref[0]:+.1f}, pitch "
            f"{ref[1]:+.1f} deg): n_hat "
            + ", ".join(f"{a} {x:+.2f}" for a, x in zip(BODY, tr["n_hat_rps"]))
            + " rps = "
            + ", ".join(f"{x:+.1f} %" for x in pct)
            + f" of the hover speed {tr['hover_speed_rps']:.1f} rps; per motor "
            + ", ".join(f"{k} {v:+.1f} %" for k, v in tr["per_motor_pct_of_hover"].items())
        )
        if tr["motor_commands_pct_of_mean"] is not None:
            lines.append(
                "  motor commands in hover (of their mean): "
                + ", ".join(f"{k} {v:+.1f} %" for k, v in tr["motor_commands_pct_of_mean"].items())
            )


def format_review(d: dict) -> str:
    """The text of `eagle-tuner review` from review_log's dict."""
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
        known = [_param_line(f"Gamma_n,{a}", ft["Gamma_n"][a], "rad/s^2/rps") for a in BODY] + [
            _param_line("Gamma_u,z", ft["Gamma_u"]["z"], "rad/s^2")
        ]
        known += [_param_line(k, v, "kg m^2") for k, v in ft["inertia"].items()]
        ok = [x for x in known if "not identifiable" not in x]
        lines.append(
            "fitted model (all flights): "
            + (
                "; ".join(ok)
                if ok
                else "no parameter is identifiable from this log (eagle-tuner fit says why)"
            )
        )
    elif d["fit_error"]:
        lines.append(f"no fitted model: {d['fit_error']}")
    lines += format_prediction(d["prediction"], d["prediction_error"])
    dist = d.get("disturbance")
    if dist is not None and dist.get("refused"):
        lines.append(f"disturbance torque: cannot, because {dist['refused']}")
    elif dist is not None:
        lines.append(
            "disturbance torque for the preset's plant (gives its what-if the recorded bias): "
            + ", ".join(f"{a} {x:+.4f}" for a, x in zip(AXES, dist["torque_Nm"]))
            + " N m"
        )
    for fr in d["flights"]:
        f, wi, air, b, tr = fr["flight"], fr["what_if"], fr["airborne"], fr["bias"], fr["trim"]
        lines.append("")
        if wi is None or air is None:
            lines.append(
                f"flight #{f['index']}: {f['start_s']:.2f} .. {f['end_s']:.2f} s ({f['duration_s']:.1f} s, "
                f"{f['samples']} samples); what-if: cannot, because {fr.get('what_if_error')}"
            )
            _bias_trim_lines(lines, b, tr)
            if fr.get("step"):
                lines += format_step(from_dict(fr["step"]))
            continue
        lines.append(
            f"flight #{f['index']}: {f['start_s']:.2f} .. {f['end_s']:.2f} s ({f['duration_s']:.1f} s, "
            f"{f['samples']} samples); airborne {air['start_s']:.2f} .. {air['end_s']:.2f} s; what-if with "
            f"{d['preset']}: {wi['verdict']}"
            + (f" at {wi['diverged_at_s']:.2f} s" if wi["diverged_at_s"] is not None else "")
            + (
                f"; {air['frame_jumps_undone']} frame change(s) of the log undone"
                if air["frame_jumps_undone"]
                else ""
            )
        )
        _bias_trim_lines(lines, b, tr)
        wd = fr.get("with_disturbance")
        head = f"  {'':6} {'tracking error RMS / peak (deg), airborne':>44}"
        lines.append(
            head + (f" {'with disturbance':>18}" if wd else "") + f" {'RMS input':>16} {'saturated %':>12}"
        )
        lines.append(
            f"  {'axis':6} {'recorded':>22} {'what-if':>21}"
            + (f" {'what-if':>18}" if wd else "")
            + f" {'rec':>8} {'sim':>7} {'rec':>6} {'sim':>5}"
        )
        for a in AXES:
            r, m = air["recorded"][a], air["simulated"][a]
            row = (
                f"  {a:6} {_f(r['rms_err_deg'], '13.2f')} / {_f(r['peak_err_deg'], '5.1f')}"
                f"  {_f(m['rms_err_deg'], '12.2f')} / {_f(m['peak_err_deg'], '5.1f')}"
            )
            if wd:
                x = wd["simulated"][a]
                row += f"  {_f(x['rms_err_deg'], '9.2f')} / {_f(x['peak_err_deg'], '5.1f')}"
            row += (
                f"  {_f(r['rms_u'], '7.3f')} {_f(m['rms_u'], '7.3f')}"
                f"  {_f(None if r['saturated_share'] is None else 100 * r['saturated_share'], '5.1f')}"
                f"  {_f(None if m['saturated_share'] is None else 100 * m['saturated_share'], '5.1f')}"
            )
            lines.append(row)
        if fr.get("step"):
            lines += format_step(from_dict(fr["step"]))
    return "\n".join(lines)
