"""Fit a decimated flight (the original EAGLE firmware's ~34 Hz log): what such data support.

The log keeps one control sample in ~7 (records ~29 ms apart, 21-34 ms steps); the inputs between
records are unknown. Two things follow, both checked on the data and said in `FitResult.notes`:

1. The motor time constant tau (~35 ms, about one record interval) is not identifiable when the
   input decorrelates between records: the motor speed rebuilt from the recorded u (the full-rate
   fit's method) is then a guess, not a regressor. Checked per axis by the lag-1 autocorrelation of
   u at the record spacing (< `MIN_INPUT_ACF` = 0.9: aliased) and by the profile of the residual
   over tau (flat within `FLAT_PROFILE` = 2 % over [tau/3, 3 tau], or a minimum at the grid's edge).
   When tau is not identifiable it stays the preset's, with the reason.
2. What the data do support: the vehicle's own observer runs at the full rate and its motor-speed
   estimate n_hat integrates every input the log does not show. With n = n_hat (trapezoid between
   records), per axis j and a window of m records from k (m ~ `window_s`):

       w[k+m] - w[k] + int G  =  Gamma_n,j int n_hat_j + Gamma_u,j int u_j + d_j (t[k+m] - t[k])

   G the gyroscopic term on the measured rates (preset inertias); d_j a constant disturbance
   (rad/s^2: the airframe's imbalance, which the hover n_hat offsets show); Gamma_u,x = Gamma_u,y = 0
   in the seed's model (2.2f). Ordinary least squares per axis over the training windows, windows
   never crossing a flight's ends.

Intervals: delete-one-block jackknife over `blocks` contiguous blocks (t quantile), then made honest
about model mismatch (`estimate.honest_intervals`): held-out against fitted residuals, residual
whiteness (lag-1 autocorrelation and Ljung-Box of non-overlapping windows), and the estimates'
dependence on the window length (refit with windows twice as long: a model that holds gives the
same numbers). Failing checks widen the intervals and say why.

Held-out check: the last `holdout` of the windows; the `horizon_s`-ahead open-loop prediction of w
(`predict_rates`: from the measured w[k] and the vehicle's n_hat[k], driven by the recorded inputs)
for the fitted model, the preset's model (no disturbance) and "rates stay as they are"
(w[k+h] = w[k]).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from ..core.params import Parameters
from ..core.vehicle_loop import LOOP_HZ
from .data import FitError, Flight
from .estimate import (
    AXES,
    Estimate,
    FitResult,
    Prediction,
    _jackknife,
    honest_intervals,
    implied_inertia,
)
from .identify import judge
from .numeric import first_order

__all__ = ["RateModel", "fit_decimated", "predict_rates", "MIN_INPUT_ACF", "FLAT_PROFILE"]

MIN_INPUT_ACF = 0.9
FLAT_PROFILE = 0.02
_TAU_GRID = np.exp(np.linspace(math.log(0.005), math.log(0.5), 41))


@dataclass(frozen=True)
class RateModel:
    """The rate model of one axis triple (seed 2.6a, 2.9 plus a constant disturbance):

    ndot = (k1 u - n) / tau,   wdot = Gamma_n n + Gamma_u u + d - I^-1 (w x I w)
    """

    Gamma_n: np.ndarray  #: (3,) rad/s^2 per rps
    Gamma_u: np.ndarray  #: (3,) rad/s^2 per unit input
    disturbance: np.ndarray  #: (3,) rad/s^2, constant
    inertia: np.ndarray  #: (3,) kg m^2, for the gyroscopic term
    tau: float  #: motor time constant, s
    k1: float  #: motor gain, rps per unit input
    name: str = ""

    @classmethod
    def from_params(cls, params: Parameters, name: str = "preset") -> RateModel:
        """The preset's model: its Gammas, no disturbance."""
        d = params.derived
        return cls(
            np.array(d.Gamma_n),
            np.array(d.Gamma_u),
            np.zeros(3),
            np.array(d.inertia),
            params.motor.tau,
            d.k1,
            name,
        )

    @classmethod
    def from_fit(cls, result: FitResult, name: str = "fitted") -> RateModel:
        """The model of a FitResult (its disturbance when it has one, the preset's inertias and k1)."""
        d = result.params.derived
        dist = np.zeros(3) if result.disturbance is None else np.array([e.value for e in result.disturbance])
        return cls(
            np.array([e.value for e in result.Gamma_n]),
            np.array([e.value for e in result.Gamma_u]),
            dist,
            np.array(d.inertia),
            float(result.tau.value),
            d.k1,
            name,
        )


def _cumtrapz(x: np.ndarray, dt: np.ndarray, rule: str = "trapezoid") -> np.ndarray:
    """Running integral of x (N, ...) over the record steps dt (N-1,), starting at 0: trapezoid, or
    the left- / right-point sum (their spread says how much the unknown values between records matter)."""
    mid = {"trapezoid": 0.5 * (x[1:] + x[:-1]), "left": x[:-1], "right": x[1:]}[rule]
    inc = mid * (dt[:, None] if x.ndim > 1 else dt)
    return np.concatenate([np.zeros((1,) + x.shape[1:]), np.cumsum(inc, axis=0)])


class _Integrals:
    """Running integrals of one concatenation of segments (indices never cross a segment's end)."""

    def __init__(
        self,
        t: np.ndarray,
        u: np.ndarray,
        w: np.ndarray,
        n_hat: np.ndarray,
        inertia: np.ndarray,
        rule: str = "trapezoid",
    ) -> None:
        dt = np.diff(t)
        self.t = t
        self.w = w
        self.cT = np.concatenate([[0.0], np.cumsum(dt)])
        self.cU = _cumtrapz(u, dt, rule)
        self.cN = _cumtrapz(n_hat, dt, rule)
        g = np.cross(w, w * inertia) / inertia
        self.cG = _cumtrapz(g, dt)

    def windows(self, ks: np.ndarray, m: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(y (K, 3), XN (K, 3), XU (K, 3), XT (K,)) of the windows k..k+m (module doc)."""
        e = ks + m
        y = self.w[e] - self.w[ks] + self.cG[e] - self.cG[ks]
        return y, self.cN[e] - self.cN[ks], self.cU[e] - self.cU[ks], self.cT[e] - self.cT[ks]


def _starts(segments: Sequence[tuple[int, int]], m: int) -> np.ndarray:
    return np.concatenate(
        [np.arange(a, b - m) for a, b in segments if b - m > a] or [np.zeros(0, int)]
    ).astype(np.int64)


def _columns(j: int, model: str) -> tuple[int, ...]:
    """Regressors of axis j: 0 int n_hat, 1 int u, 2 time (disturbance)."""
    return (0, 1, 2) if (model == "free" or j == 2) else (0, 2)


def _solve(
    y: np.ndarray,
    XN: np.ndarray,
    XU: np.ndarray,
    XT: np.ndarray,
    model: str,
    mask: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """(coef (3 axes, 3: Gamma_n, Gamma_u, d), residuals (K, 3)) by least squares per axis."""
    coef = np.zeros((3, 3))
    res = np.zeros_like(y)
    for j in range(3):
        cols = _columns(j, model)
        X = np.column_stack([(XN[:, j], XU[:, j], XT)[c] for c in cols])
        yy = y[:, j]
        if mask is not None:
            c, *_ = np.linalg.lstsq(X[mask], yy[mask], rcond=None)
        else:
            c, *_ = np.linalg.lstsq(X, yy, rcond=None)
        coef[j, list(cols)] = c
        res[:, j] = yy - X @ c
    return coef, res


def _acf1(x: np.ndarray, segments: Sequence[tuple[int, int]]) -> np.ndarray:
    """Lag-1 autocorrelation per column of x within segments (records, not seconds)."""
    a = np.concatenate([x[s : e - 1] for s, e in segments])
    b = np.concatenate([x[s + 1 : e] for s, e in segments])
    out = np.zeros(x.shape[1])
    for j in range(x.shape[1]):
        sa, sb = a[:, j].std(), b[:, j].std()
        out[j] = float(np.corrcoef(a[:, j], b[:, j])[0, 1]) if sa > 0 and sb > 0 else 0.0
    return out


def _rebuild_n(
    t: np.ndarray, u: np.ndarray, segments: Sequence[tuple[int, int]], tau: float, k1: float
) -> np.ndarray:
    """n from the recorded u for a trial tau (the full-rate fit's method), per segment: u linear
    between records resampled on a uniform grid at the median record step, the exact ZOH filter of
    (2.6a) there, read back at the records' times (a guess between records, module doc)."""
    n = np.zeros_like(u)
    for s, e in segments:
        ts = t[s:e]
        step = float(np.median(np.diff(ts)))
        grid = np.arange(ts[0], ts[-1] + 0.5 * step, step)
        ug = np.column_stack([np.interp(grid, ts, u[s:e, j]) for j in range(3)])
        a = math.exp(-step / tau)
        ng = first_order(ug, a, (1.0 - a) * k1, k1 * ug[0])
        n[s:e] = np.column_stack([np.interp(ts, grid, ng[:, j]) for j in range(3)])
    return n


def _tau_profile(
    t: np.ndarray,
    u: np.ndarray,
    w: np.ndarray,
    params: Parameters,
    segments: Sequence[tuple[int, int]],
    m: int,
    model: str,
) -> np.ndarray:
    """Summed residual of the rebuilt-n regression (the full-rate method) over _TAU_GRID."""
    d = params.derived
    ks = _starts(segments, m)
    out = []
    for tau in _TAU_GRID:
        ints = _Integrals(t, u, w, _rebuild_n(t, u, segments, float(tau), d.k1), d.inertia)
        y, XN, XU, XT = ints.windows(ks, m)
        _, res = _solve(y, XN, XU, XT, model)
        out.append(float(np.sum(res**2)))
    return np.array(out)


def predict_rates(
    t: np.ndarray,
    u: np.ndarray,
    w: np.ndarray,
    n_hat: np.ndarray,
    model: RateModel,
    h: int,
    segments: list[tuple[int, int]] | None = None,
    start: int = 0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Open-loop prediction of the rates h records ahead from the recorded inputs.

    From every record k >= start whose k + h stays inside its segment: the motor state starts at the
    vehicle's n_hat[k] and follows ndot = (k1 u - n) / tau exactly for u linear between records; the
    rates start at the measured w[k] and integrate Gamma_n n + Gamma_u u + d minus the gyroscopic
    term (on the measured rates, trapezoid). Returns (idx = k + h, predicted w[idx] (K, 3), held w[k]
    (K, 3): the "rates stay as they are" baseline), rad/s. Vectorised over k, h steps.
    """
    segments = [(0, len(t))] if segments is None else segments
    ks = _starts([(max(s, start), e) for s, e in segments], h)
    g = np.cross(w, w * model.inertia) / model.inertia
    n = np.array(n_hat[ks], dtype=float)
    pred = np.array(w[ks], dtype=float)
    T, k1 = float(model.tau), float(model.k1)
    for i in range(h):
        a, b = ks + i, ks + i + 1
        dt = (t[b] - t[a])[:, None]
        u0, u1 = u[a], u[b]
        slope = (u1 - u0) / dt
        p0 = k1 * (u0 - slope * T)
        decay = np.exp(-dt / T)
        n_int = k1 * (u0 * dt + 0.5 * slope * dt**2) - k1 * slope * T * dt + (n - p0) * T * (1.0 - decay)
        u_int = 0.5 * (u0 + u1) * dt
        pred += (
            model.Gamma_n * n_int + model.Gamma_u * u_int + model.disturbance * dt - 0.5 * (g[a] + g[b]) * dt
        )
        n = k1 * (u1 - slope * T) + (n - p0) * decay
    return ks + h, pred, np.asarray(w[ks])


def fit_decimated(
    t: npt.ArrayLike,
    u: npt.ArrayLike,
    w: npt.ArrayLike,
    n_hat: npt.ArrayLike,
    params: Parameters,
    *,
    segments: list[tuple[int, int]] | None = None,
    q: npt.ArrayLike | None = None,
    holdout: float = 0.25,
    window_s: float = 0.1,
    horizon_s: float = 0.2,
    blocks: int = 10,
    model: str = "seed",
    vehicle: str = "",
    source: str = "",
    cross_check: bool = True,
) -> FitResult:
    """Fit Gamma_n, Gamma_u and a constant disturbance per axis to records at an irregular ~34 Hz
    (module doc); tau only when the data identify it. t (N,) s, u (N, 3), w (N, 3) rad/s,
    n_hat (N, 3) rps; segments: [(start, stop), ...] record ranges of the flights (default: all).
    cross_check: fit each half of the records too and judge the estimates (fit.identify)."""
    t = np.asarray(t, dtype=float)
    u, w, n_hat = (np.asarray(a, dtype=float) for a in (u, w, n_hat))
    N = t.size
    if model not in ("seed", "free"):
        raise FitError("model", model, "'seed' or 'free'")
    if not 0.05 <= holdout <= 0.5:
        raise FitError("holdout", holdout, "a number in [0.05, 0.5]")
    segments = [(0, N)] if segments is None else [(int(a), int(b)) for a, b in segments]
    dt = np.concatenate([np.diff(t[s:e]) for s, e in segments] or [np.zeros(0)])
    if dt.size < 20 or np.any(dt <= 0):
        raise FitError("t", f"{dt.size + len(segments)} records", "at least 20 records with increasing times")
    step = float(np.median(dt))
    m = max(1, int(round(window_s / step)))
    h = max(1, int(round(horizon_s / step)))
    ks = _starts(segments, m)
    if ks.size < 10 * blocks:
        raise FitError("flight", f"{ks.size} windows", f"at least {10 * blocks} windows of {m} records")
    split_at = ks[int(round(ks.size * (1.0 - holdout)))]
    train = ks < split_at - m  # no training window reaches into the held-out part
    test = ks >= split_at
    d = params.derived
    notes: list[str] = []
    checks: dict = {"record_step_s": step, "window_records": m, "horizon_records": h}

    # 1. is tau identifiable from these records?
    acf = _acf1(u, segments)
    checks["input_acf1"] = acf.tolist()
    why = []
    aliased = [AXES[j] for j in range(3) if acf[j] < MIN_INPUT_ACF]
    if aliased:
        why.append(
            f"the input u_{'/'.join(aliased)} decorrelates between records (lag-1 autocorrelation "
            + ", ".join(f"{acf[j]:.2f}" for j in range(3) if AXES[j] in aliased)
            + f" at {step * 1e3:.0f} ms; the loop changes it every {1e3 / LOOP_HZ:.1f} ms): the motor speed "
            "cannot be rebuilt from the recorded u"
        )
    tau0 = params.motor.tau
    if aliased:
        # tau is refused already; the residual profile over 41 trial taus (most of a decimated fit's
        # time) would only add reasons
        checks["tau_profile_change"] = None
    else:
        prof = _tau_profile(t, u, w, params, segments, m, model)
        i = int(np.argmin(prof))
        near = (_TAU_GRID >= tau0 / 3) & (_TAU_GRID <= 3 * tau0)
        flat = (
            float((prof[near].max() - prof[near].min()) / prof[near].min()) if prof[near].min() > 0 else 0.0
        )
        checks["tau_profile_change"] = flat
        checks["tau_profile_min_ms"] = float(_TAU_GRID[i] * 1e3)
        if i in (0, _TAU_GRID.size - 1):
            why.append(f"the residual is smallest at the edge of [5, 500] ms ({_TAU_GRID[i] * 1e3:.3g} ms)")
        if flat < FLAT_PROFILE:
            why.append(
                f"the residual changes by only {100 * flat:.1f} % for tau in "
                f"[{tau0 / 3 * 1e3:.0f}, {3 * tau0 * 1e3:.0f}] ms"
            )
    tau_identified = not why
    tau_why = ""
    if tau_identified:
        tau_fit = float(_TAU_GRID[int(np.argmin(prof))])
        notes.append(
            f"tau {tau_fit * 1e3:.0f} ms from the residual profile (grid), not refined: records are "
            f"{step * 1e3:.0f} ms apart"
        )
    else:
        tau_why = f"{1 / step:.0f} Hz records: " + "; ".join(why)
        notes.append(
            f"tau not identifiable from {tau_why}. Kept the preset's {tau0 * 1e3:.0f} ms; fitted "
            "Gamma_n, Gamma_u and a constant disturbance on the vehicle's own n_hat (computed at the "
            "full loop rate)"
        )
        tau_fit = tau0

    # 2. Gamma_n, Gamma_u, d on n_hat
    ints = _Integrals(t, u, w, n_hat, d.inertia)
    y, XN, XU, XT = ints.windows(ks, m)
    for j in range(3):
        if not np.std(XN[train, j]) > 0:
            raise FitError(f"n_hat[{AXES[j]}]", "constant", "varying motor-speed estimates (excitation)")
    coef, res = _solve(y, XN, XU, XT, model, train)
    checks["regressor_corr"] = [
        float(np.corrcoef(XN[train, j], XU[train, j])[0, 1]) if 1 in _columns(j, model) else 0.0
        for j in range(3)
    ]
    nt = int(np.count_nonzero(train))
    edges = np.linspace(0, nt, blocks + 1).astype(int)
    idx_train = np.flatnonzero(train)
    reps = []
    for b in range(blocks):
        mask = train.copy()
        mask[idx_train[edges[b] : edges[b + 1]]] = False
        cb, _ = _solve(y, XN, XU, XT, model, mask)
        reps.append(cb.reshape(-1))
    lo, hi, se = _jackknife(np.array(reps), coef.reshape(-1))
    lo, hi, se = lo.reshape(3, 3), hi.reshape(3, 3), se.reshape(3, 3)

    # 3. honest about mismatch: held-out vs fitted residuals, whiteness, window dependence
    m2 = 2 * m
    ks2 = _starts(segments, m2)
    y2, XN2, XU2, XT2 = ints.windows(ks2, m2)
    coef2, _ = _solve(y2, XN2, XU2, XT2, model, ks2 < split_at - m2)
    lo, hi, hn = honest_intervals(
        coef, lo, hi, res, train, test, stride=m, alternative=coef2, alt_label=f"{m2 * step:.2f} s windows"
    )
    notes += hn["notes"]
    checks.update({k: v for k, v in hn.items() if k != "notes"})
    # the unknown n_hat and u between records: left- and right-point sums instead of the trapezoid
    spread = []
    for rule in ("left", "right"):
        alt = _Integrals(t, u, w, n_hat, d.inertia, rule)
        ya, XNa, XUa, XTa = alt.windows(ks, m)
        ca, _ = _solve(ya, XNa, XUa, XTa, model, train)
        spread.append(ca)
        lo, hi = np.minimum(lo, ca), np.maximum(hi, ca)
    checks["coef_left_right"] = [c.tolist() for c in spread]
    acf_n = _acf1(n_hat, segments)
    checks["n_hat_acf1"] = acf_n.tolist()
    why_n = ["", "", ""]
    for j in range(3):
        if acf_n[j] < MIN_INPUT_ACF:
            lo[j, :2], hi[j, :2] = -math.inf, math.inf
            why_n[j] = (
                f"n_hat_{AXES[j]} decorrelates between records (lag-1 autocorrelation {acf_n[j]:.2f} < "
                f"{MIN_INPUT_ACF:g} at {step * 1e3:.0f} ms), so its integral between records is unknown and "
                "least squares is biased (left/right-point sums give "
                + "/".join(f"{c[j, 0]:.3g}" for c in spread)
                + f" against {coef[j, 0]:.3g})"
            )

    names = (("Gamma_n", "rad/s^2/rps"), ("Gamma_u", "rad/s^2"), ("disturbance", "rad/s^2"))
    est: dict[str, Any] = {
        name: tuple(
            Estimate(
                float(coef[j, c]),
                float(lo[j, c]),
                float(hi[j, c]),
                float(se[j, c]),
                unit,
                why_n[j] if c < 2 else "",
            )
            if c in _columns(j, model)
            else Estimate(0.0, 0.0, 0.0, 0.0, f"{unit} (fixed by 2.2f)")
            for j in range(3)
        )
        for c, (name, unit) in enumerate(names)
    }
    tau_est = (
        Estimate(tau_fit, math.nan, math.nan, math.nan, "s (the preset's)", tau_why)
        if not tau_identified
        else Estimate(tau_fit, math.nan, math.nan, math.nan, "s (grid value, no interval)")
    )
    # inertias implied by the Gammas (2.2c-2.2e), their interval from the Gammas' ends
    inertia, izz_k4 = implied_inertia(params, coef[:, 0], coef[:, 1], tau_fit)
    ilo, _ = implied_inertia(params, hi[:, 0], coef[:, 1], tau_fit)
    ihi, _ = implied_inertia(params, lo[:, 0], coef[:, 1], tau_fit)
    inertia_est = []
    for j in range(3):
        i_lo, i_hi = float(min(ilo[j], ihi[j])), float(max(ilo[j], ihi[j]))
        ok = coef[j, 0] != 0 and (lo[j, 0] > 0 or hi[j, 0] < 0) and math.isfinite(inertia[j])
        if j == 2 or not ok or inertia[j] <= 0:
            # Izz needs Gamma_u,z and tau too; a Gamma_n interval through 0 leaves I unbounded
            i_lo, i_hi = -math.inf, math.inf
        inertia_est.append(Estimate(float(inertia[j]), i_lo, i_hi, math.nan, "kg m^2"))
    # 4. held-out prediction against the two baselines
    fitted = RateModel(coef[:, 0], coef[:, 1], coef[:, 2], np.array(d.inertia), tau_fit, d.k1, "fitted")
    preset = RateModel.from_params(params)
    start = int(split_at)
    idx, p_fit, hold = predict_rates(t, u, w, n_hat, fitted, h, segments, start)
    _, p_pre, _ = predict_rates(t, u, w, n_hat, preset, h, segments, start)
    if idx.size < 10:
        raise FitError("flight", f"{idx.size} held-out predictions", "a longer flight")
    meas = w[idx]
    rms = lambda e: np.sqrt(np.mean(e**2, axis=0))  # noqa: E731
    pred = Prediction(
        horizon_s=float(np.median(t[idx] - t[idx - h])),
        rms_fit=rms(p_fit - meas),
        rms_preset=rms(p_pre - meas),
        rms_hold=rms(hold - meas),
        t=t[idx],
        measured=meas,
        fit=p_fit,
        preset=p_pre,
    )
    better = [AXES[j] for j in range(3) if pred.rms_fit[j] < 0.95 * pred.rms_hold[j]]
    if len(better) < 3:
        notes.append(
            "held out, the fitted physics model (open loop from the recorded inputs) predicts w no better "
            "than 'rates stay as they are' on "
            + "/".join(a for a in AXES if a not in better)
            + f" ({pred.horizon_s * 1e3:.0f} ms ahead): the inputs between records are unknown, and the "
            "model's Gamma are not identified (the rate predictor fitted at its horizon does better)"
        )
    fl = Flight(
        t=t,
        seq=np.arange(N),
        u=u,
        q=np.asarray(q, dtype=float) if q is not None else np.tile([1.0, 0, 0, 0], (N, 1)),
        w=w,
        n_hat=n_hat,
        fs=1.0 / step,
        vehicle=vehicle,
        source=source,
    )
    result = FitResult(
        tau=tau_est,
        Gamma_n=est["Gamma_n"],
        Gamma_u=est["Gamma_u"],
        inertia=tuple(inertia_est),  # type: ignore[arg-type]  # 3 entries (one per axis); tuple(list) has no length for mypy
        Izz_from_k4=None,
        prediction=pred,
        residual_std=np.std(res[train], axis=0),
        params=params,
        model=model,
        delay_samples=0,
        samples=N,
        train_samples=int(np.count_nonzero(train)),
        test_samples=int(np.count_nonzero(test)),
        windows=int(ks.size),
        window_s=m * step,
        flight=fl,
        disturbance=est["disturbance"],
        notes=tuple(notes),
        tau_identified=tau_identified,
        decimated=True,
        checks=checks,
    )
    if not cross_check:
        return result
    halves, why_none = [], ""
    try:
        for part in _halves(segments):
            halves.append(
                fit_decimated(
                    t,
                    u,
                    w,
                    n_hat,
                    params,
                    segments=part,
                    holdout=0.05,
                    window_s=window_s,
                    horizon_s=horizon_s,
                    blocks=blocks,
                    model=model,
                    cross_check=False,
                )
            )
    except FitError as e:
        halves, why_none = [], f"a half of the log is too short to fit ({e})"
    return judge(result, halves, halves_note=why_none)


def _halves(segments: list[tuple[int, int]]) -> list[list[tuple[int, int]]]:
    """The segments' records split in two at the middle record (by count, so by time)."""
    total = sum(b - a for a, b in segments)
    mid, seen = total // 2, 0
    first: list[tuple[int, int]] = []
    second: list[tuple[int, int]] = []
    for a, b in segments:
        if seen + (b - a) <= mid:
            first.append((a, b))
        elif seen >= mid:
            second.append((a, b))
        else:
            c = a + (mid - seen)
            first.append((a, c))
            second.append((c, b))
        seen += b - a
    return [first, second]
