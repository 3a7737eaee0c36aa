"""Fit the motor time constant tau and Gamma_n, Gamma_u per axis to recorded telemetry.

Model (seed 2.6a, 2.9), per axis j, with u held over each sample (ZOH, as the vehicle does):

    ndot_j = k2 (k1 u_j - n_j),  k2 = 1 / tau                                         (2.6a)
    wdot_j = Gamma_n,j n_j + Gamma_u,j u_j - [I^-1 (w x I w)]_j                      (2.9)

n is not measured (n_hat comes from an observer built on the *preset's* tau), so it is rebuilt from
the recorded input for a trial tau by the exact ZOH solution of (2.6a), a = exp(-Ts / tau):

    n[k+1] = a n[k] + (1 - a) k1 u[k],
    integral of n over sample k:  N[k] = k1 u[k] Ts + (n[k] - k1 u[k]) tau (1 - a),

starting from n_hat[0]. Integrating (2.9) over a window of m samples from k makes the model linear
in the Gammas and exact for any m (no differentiated gyro noise):

    w[k+m] - w[k] + sum_l G[l] Ts  =  Gamma_n,j sum_l N_j[l]  +  Gamma_u,j sum_l u_j[l] Ts,

G the gyroscopic term (trapezoid on the measured rates, preset inertias). For each tau the three
axes are ordinary least squares; tau minimises the summed residual (variable projection: a log grid
over [5, 500] ms, then a bounded scalar search). Windows do not overlap (default m = 50 ms).
With model="seed" Gamma_u,x = Gamma_u,y = 0 as (2.2f) says; "free" fits them too.

Confidence intervals (95 %): delete-one-block jackknife over `blocks` contiguous blocks of windows,
tau re-fitted in every replicate, t quantile with blocks - 1 degrees of freedom; robust to the
correlation of neighbouring windows and to misfit. Inertias implied by inverting (2.2c)-(2.2e),
(2.7) with the preset's propeller and airframe (n_h, dT/dn = 2 C_T rho n_h D^4, dQ/dn):

    I_xx = dT/dn N_m L / (sqrt 2 Gamma_n,x),   I_yy likewise with Gamma_n,y,
    k4_z = Gamma_u,z / (k2 k1),  k3_z = Gamma_n,z + k4_z k2,  I_zz = dQ/dn N_m / k3_z,

and a second I_zz from k4_z = 2 pi N_m (I_prop + I_m) / I_zz (2.2g). Only the products Gamma k1 are
seen by the data: a wrong K_v or battery voltage in the preset shows up as a wrong Gamma_n.

A computation delay (the vehicle applies u[k - d]) is found by fitting d = 0, 1, 2 and keeping the
smallest residual; left unmodelled, one sample (4.2 ms) would be absorbed into tau.

Fit quality: the first 1 - holdout of the record is fitted; on the rest, the h-step-ahead
prediction of w (h = 0.1 s, from each measured w[k] and the recorded inputs) is compared with the
measurement for the fitted model, the preset's model and the naive w[k+h] = w[k].
"""

from __future__ import annotations

import math
from typing import Any, Literal

import numpy as np

from ..core.params import Parameters
from .data import FitError, Flight
from .identify import judge
from .numeric import chi2_sf, first_order, fminbound, t_ppf
from .result import AXES, Estimate, FitResult, Prediction

__all__ = [
    "Estimate",
    "Prediction",
    "FitResult",
    "fit",
    "implied_inertia",
    "honest_intervals",
    "K1_TOLERANCE",
]

#: |n_hat / rebuilt n - 1| beyond which the preset's k1 is said to disagree with the vehicle's.
K1_TOLERANCE = 0.03
#: Held-out over fitted residual RMS beyond which the model is said not to generalise.
HELDOUT_RATIO = 1.25

TAU_BOUNDS = (0.005, 0.5)
_MIN_U_STD = 1e-4  # below this the axis' input carries no information (a vehicle at rest)


def _motor(u: np.ndarray, tau: float, k1: float, Ts: float, n0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(n (N, 3), N (N, 3) the integral of n over each sample) for trial tau (module doc)."""
    a = math.exp(-Ts / tau)
    n = first_order(u, a, (1.0 - a) * k1, np.asarray(n0, float))
    integral = k1 * u * Ts + (n - k1 * u) * tau * (1.0 - a)
    return n, integral


def _delayed(u: np.ndarray, d: int) -> np.ndarray:
    """The input that acted over sample k when the vehicle applies u[k - d] (d samples of delay)."""
    if d == 0:
        return u
    return np.vstack([np.repeat(u[:1], d, axis=0), u[:-d]])


def _gyro(w: np.ndarray, inertia: np.ndarray) -> np.ndarray:
    """I^-1 (w x I w) per sample (N, 3)."""
    return np.cross(w, w * inertia) / inertia


class _Problem:
    """The window regression of one flight segment for trial taus (module doc)."""

    def __init__(
        self,
        fl: Flight,
        params: Parameters,
        start: int,
        stop: int,
        m: int,
        model: str,
        stride: int,
        delay: int = 0,
    ):
        d = params.derived
        self.k1, self.Ts, self.m, self.model = d.k1, 1.0 / fl.fs, m, model
        self.u = _delayed(np.asarray(fl.u), delay)[:stop]
        self.n0 = np.asarray(fl.n_hat[0])
        w = np.asarray(fl.w[:stop])
        g = _gyro(w, d.inertia)
        gi = 0.5 * (g[:-1] + g[1:]) * self.Ts
        cg = np.vstack([np.zeros(3), np.cumsum(gi, axis=0)])
        self.ks = np.arange(start, stop - m, stride)
        if self.ks.size < 10:
            raise FitError("t", f"{fl.duration:.3g} s", "a longer record (fewer than 10 fitting windows)")
        self.y = w[self.ks + m] - w[self.ks] + (cg[self.ks + m] - cg[self.ks])
        cu = np.vstack([np.zeros(3), np.cumsum(self.u * self.Ts, axis=0)])
        self.su = cu[self.ks + m] - cu[self.ks]

    def _sn(self, tau: float) -> np.ndarray:
        """The sum of N over each window (windows, 3) for trial tau."""
        _, integral = _motor(self.u, tau, self.k1, self.Ts, self.n0)
        ci = np.vstack([np.zeros(3), np.cumsum(integral, axis=0)])
        return ci[self.ks + self.m] - ci[self.ks]

    def design(self, tau: float) -> np.ndarray:
        """Regressors (windows, 3 axes, 2): sum of N and sum of u Ts per window."""
        return np.stack([self._sn(tau), self.su], axis=2)

    def solve(self, tau: float, mask: np.ndarray | None = None) -> tuple[float, np.ndarray, np.ndarray]:
        """(total RSS, Gamma_n (3,), Gamma_u (3,)) for tau over the windows in mask.

        One or two regressors per axis: the normal equations in closed form (this runs ~500 times a
        fit; numpy's lstsq per axis cost 3x more)."""
        sn, su, y = self._sn(tau), self.su, self.y
        if mask is not None:
            sn, su, y = sn[mask], su[mask], y[mask]
        dot = lambda a, b: np.einsum("kj,kj->j", a, b)  # noqa: E731
        snn, sny = dot(sn, sn), dot(sn, y)
        gn, gu = np.zeros(3), np.zeros(3)
        rss = 0.0
        for j in range(3):
            if self.model == "seed" and j < 2:
                gn[j] = sny[j] / snn[j] if snn[j] > 0 else 0.0
                r = y[:, j] - gn[j] * sn[:, j]
            else:
                suu, snu, suy = (
                    float(su[:, j] @ su[:, j]),
                    float(sn[:, j] @ su[:, j]),
                    float(su[:, j] @ y[:, j]),
                )
                det = snn[j] * suu - snu * snu
                if det > 0:
                    gn[j] = (suu * sny[j] - snu * suy) / det
                    gu[j] = (snn[j] * suy - snu * sny[j]) / det
                r = y[:, j] - gn[j] * sn[:, j] - gu[j] * su[:, j]
            rss += float(r @ r)
        return rss, gn, gu

    def best_tau(self, mask: np.ndarray | None = None, around: float | None = None) -> float:
        f = lambda lt: self.solve(math.exp(lt), mask)[0]  # noqa: E731
        lo, hi = math.log(TAU_BOUNDS[0]), math.log(TAU_BOUNDS[1])
        if around is None:
            grid = np.linspace(lo, hi, 41)
            vals = np.array([f(g) for g in grid])
            i = int(np.argmin(vals))
            if i == 0 or i == grid.size - 1:
                raise FitError(
                    "tau",
                    f"{math.exp(grid[i]) * 1e3:.3g} ms",
                    f"a minimum inside [{TAU_BOUNDS[0] * 1e3:g}, {TAU_BOUNDS[1] * 1e3:g}] ms: the input "
                    "does not excite the motor dynamics (use steps or a chirp up to ~10 Hz)",
                )
            a, b = grid[i - 1], grid[i + 1]
        else:
            a, b = math.log(around) - 0.7, math.log(around) + 0.7
        return math.exp(fminbound(f, a, b, xatol=1e-5))


def implied_inertia(
    params: Parameters, gamma_n: np.ndarray, gamma_u: np.ndarray, tau: float
) -> tuple[np.ndarray, float]:
    """(I_xx, I_yy, I_zz) from (2.2c)-(2.2e), (2.7) and I_zz from (2.2g) (module doc)."""
    a, pr, mo = params.airframe, params.propeller, params.motor
    d = params.derived
    N, D = float(a.motors), pr.diameter
    dthrust = 2.0 * pr.CT * a.rho * d.n_h * D**4
    ddrag = 2.0 * pr.CP * a.rho * d.n_h * D**5 / (2.0 * math.pi)
    k2 = 1.0 / tau
    gn = np.asarray(gamma_n, dtype=float)
    k4z = float(gamma_u[2]) / (k2 * d.k1)
    k3 = np.array([gn[0], gn[1], gn[2] + k4z * k2])
    num = np.array([dthrust * N * a.arm_length / math.sqrt(2.0)] * 2 + [ddrag * N])
    # a Gamma of exactly 0 (an axis the flight never moved) implies no finite inertia: inf, no warning
    with np.errstate(divide="ignore", invalid="ignore"):
        ixx, iyy, izz = num / k3
    izz_k4 = 2.0 * math.pi * N * (pr.inertia_value + mo.rotor_inertia_value) / k4z if k4z != 0 else math.nan
    return np.array([ixx, iyy, izz]), izz_k4


def _predict(
    fl: Flight,
    tau: float,
    gn: np.ndarray,
    gu: np.ndarray,
    inertia: np.ndarray,
    k1: float,
    start: int,
    h: int,
    delay: int = 0,
) -> tuple[np.ndarray, np.ndarray]:
    """h-step predictions of w[k+h] for k >= start from w[k] and the inputs (module doc)."""
    Ts = 1.0 / fl.fs
    u, w = _delayed(np.asarray(fl.u), delay), np.asarray(fl.w)
    _, integral = _motor(u, tau, k1, Ts, fl.n_hat[0])
    g = _gyro(w, inertia)
    inc = integral * gn + u * Ts * gu - 0.5 * (g + np.vstack([g[1:], g[-1:]])) * Ts
    ci = np.vstack([np.zeros(3), np.cumsum(inc, axis=0)])
    ks = np.arange(start, len(fl) - h)
    return ks + h, w[ks] + ci[ks + h] - ci[ks]


def _jackknife(values: np.ndarray, full: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(lo, hi, se) 95 % intervals around `full` from leave-one-block-out replicates (B, ...)."""
    B = values.shape[0]
    se = np.sqrt((B - 1) / B * np.sum((values - values.mean(axis=0)) ** 2, axis=0))
    t = t_ppf(0.975, B - 1)
    return full - t * se, full + t * se, se


def fit(
    flight: Flight,
    params: Parameters,
    *,
    holdout: float = 0.25,
    window_s: float = 0.05,
    model: Literal["seed", "free"] = "seed",
    blocks: int = 10,
    horizon_s: float = 0.1,
    burn_s: float = 0.5,
    stride: Literal["sample", "window"] = "sample",
    fs: float | None = None,
    delay: int | Literal["auto"] = "auto",
    vehicle_params: Parameters | None = None,
    cross_check: bool = True,
) -> FitResult:
    """Estimate tau, Gamma_n, Gamma_u (and the inertias they imply) from `flight` (module doc).

    cross_check: fit each half of the flight too and judge every estimate (fit.identify: bounded,
    physically possible, halves agreeing); off for the halves themselves.

    fs: the vehicle's loop rate (Hz, e.g. the preset's control.fs); a recording whose sample rate
    differs by more than 1 % is refused (decimated telemetry: the inputs between samples are unknown).
    delay: samples between a command and its effect (a computation delay); "auto" picks the one of
    0, 1, 2 with the smallest residual.
    vehicle_params: the parameters of the vehicle's model while it flew (its observer runs on them);
    default `flight.model_params` (from the recording's active set, fit.data). The k1 check names
    what differs from them instead of guessing at Kv and V_max.
    """
    if not isinstance(flight, Flight):
        raise FitError("flight", type(flight).__name__, "a fit.Flight (fit.from_arrays or fit.load_mcap)")
    if not isinstance(params, Parameters):
        raise FitError("params", type(params).__name__, "a core.params.Parameters")
    if model not in ("seed", "free"):
        raise FitError("model", model, "'seed' or 'free'")
    for name, v, lo, hi in (
        ("holdout", holdout, 0.05, 0.5),
        ("window_s", window_s, 0.0, 1.0),
        ("horizon_s", horizon_s, 0.0, 2.0),
        ("burn_s", burn_s, 0.0, 10.0),
    ):
        if (
            isinstance(v, bool)
            or not isinstance(v, (int, float))
            or not lo <= v <= hi
            or (name != "burn_s" and v == 0)
        ):
            raise FitError(name, v, f"a number in ({lo:g}, {hi:g}]")
    if isinstance(blocks, bool) or not isinstance(blocks, int) or not 3 <= blocks <= 100:
        raise FitError("blocks", blocks, "an integer in [3, 100]")
    if fs is not None and abs(flight.fs - fs) > 0.01 * fs:
        raise FitError(
            "fs",
            round(flight.fs, 3),
            f"the loop rate {fs:g} Hz: one telemetry sample per control "
            "sample (decimated or resampled telemetry hides the inputs between samples)",
        )
    fs = flight.fs
    N = len(flight)
    split = int(round(N * (1.0 - holdout)))
    burn = int(round(burn_s * fs))
    m = max(1, int(round(window_s * fs)))
    h = max(1, int(round(horizon_s * fs)))
    u_train = np.asarray(flight.u[burn:split])
    for j, ax in enumerate(AXES):
        s = float(np.std(u_train[:, j])) if u_train.size else 0.0
        if not s > _MIN_U_STD:
            raise FitError(
                f"u[{ax}]",
                f"std {s:.3g}",
                f"excitation: an input std > {_MIN_U_STD:g} on every axis "
                "(fly steps, a chirp or a multi-sine on roll, pitch and yaw)",
            )
    if N - split < h + 10:
        raise FitError(
            "t", f"{flight.duration:.3g} s", "a record long enough to hold out data for the prediction check"
        )
    if delay != "auto" and (isinstance(delay, bool) or not isinstance(delay, int) or not 0 <= delay <= 10):
        raise FitError("delay", delay, "'auto' or an integer number of samples in [0, 10]")
    best: tuple[float, int, _Problem, float] | None = None  # (rss, delay, problem, tau)
    for dl in (0, 1, 2) if delay == "auto" else (delay,):
        pr = _Problem(flight, params, burn, split, m, model, m if stride == "window" else 1, dl)
        tau_d = pr.best_tau()
        rss = pr.solve(tau_d)[0]
        if best is None or rss < best[0]:
            best = (rss, dl, pr, tau_d)
    assert best is not None  # at least one delay was tried
    _, delay_samples, prob, tau = best
    _, gn, gu = prob.solve(tau)
    inertia, izz_k4 = implied_inertia(params, gn, gu, tau)
    # jackknife over contiguous blocks of windows
    nw = prob.ks.size
    edges = np.linspace(0, nw, blocks + 1).astype(int)
    rep_rows: list[np.ndarray] = []
    for b in range(blocks):
        mask = np.ones(nw, dtype=bool)
        mask[edges[b] : edges[b + 1]] = False
        tb = prob.best_tau(mask, around=tau)
        _, gnb, gub = prob.solve(tb, mask)
        ib, izb = implied_inertia(params, gnb, gub, tb)
        rep_rows.append(np.concatenate([[tb], gnb, gub, ib, [izb]]))
    reps = np.array(rep_rows)
    full = np.concatenate([[tau], gn, gu, inertia, [izz_k4]])
    ci_lo, ci_hi, ci_se = _jackknife(reps, full)
    est = [
        Estimate(float(full[i]), float(ci_lo[i]), float(ci_hi[i]), float(ci_se[i])) for i in range(full.size)
    ]
    units = ["s"] + ["rad/s^2/rps"] * 3 + ["rad/s^2"] * 3 + ["kg m^2"] * 4
    est = [Estimate(e.value, e.lo, e.hi, e.se, u) for e, u in zip(est, units)]
    fixed = [j for j in range(3) if model == "seed" and j < 2]
    for j in fixed:
        est[4 + j] = Estimate(0.0, 0.0, 0.0, 0.0, "rad/s^2 (fixed by 2.2f)")
    vehicle = vehicle_params if vehicle_params is not None else flight.model_params
    notes, checks, k1_mismatch = _full_rate_checks(
        flight, params, prob, est, tau, gn, gu, split, m, model, delay_samples, vehicle
    )
    Xd = prob.design(tau)
    checks["regressor_corr"] = [
        float(np.corrcoef(Xd[:, j, 0], Xd[:, j, 1])[0, 1]) if not (model == "seed" and j < 2) else 0.0
        for j in range(3)
    ]
    rss_axes = []
    X = prob.design(tau)
    for j in range(3):
        r = prob.y[:, j] - X[:, j, 0] * gn[j] - X[:, j, 1] * gu[j]
        rss_axes.append(float(np.std(r)))
    # held-out prediction
    d = params.derived
    start = max(split, 0)
    idx, p_fit = _predict(flight, tau, gn, gu, d.inertia, d.k1, start, h, delay_samples)
    _, p_pre = _predict(flight, params.motor.tau, d.Gamma_n, d.Gamma_u, d.inertia, d.k1, start, h)
    meas = np.asarray(flight.w)[idx]
    hold = np.asarray(flight.w)[idx - h]
    rms = lambda e: np.sqrt(np.mean(e**2, axis=0))  # noqa: E731
    pred = Prediction(
        horizon_s=h / fs,
        rms_fit=rms(p_fit - meas),
        rms_preset=rms(p_pre - meas),
        rms_hold=rms(hold - meas),
        t=np.asarray(flight.t)[idx],
        measured=meas,
        fit=p_fit,
        preset=p_pre,
    )
    result = FitResult(
        tau=est[0],
        Gamma_n=(est[1], est[2], est[3]),
        Gamma_u=(est[4], est[5], est[6]),
        inertia=(est[7], est[8], est[9]),
        Izz_from_k4=est[10] if math.isfinite(est[10].value) else None,
        prediction=pred,
        residual_std=np.array(rss_axes),
        params=params,
        model=model,
        delay_samples=delay_samples,
        samples=N,
        train_samples=split - burn,
        test_samples=N - split,
        windows=nw,
        window_s=m / fs,
        flight=flight,
        notes=tuple(notes),
        checks=checks,
        k1_mismatch=k1_mismatch,
    )
    if not cross_check:
        return result
    halves, why_none = [], ""
    try:
        for a, b in ((0, N // 2), (N // 2, N)):
            halves.append(
                fit(
                    flight.slice(a, b),
                    params,
                    holdout=0.1,
                    window_s=window_s,
                    model=model,
                    blocks=blocks,
                    horizon_s=horizon_s,
                    burn_s=burn_s if a == 0 else 0.0,
                    stride=stride,
                    delay=delay_samples,
                    vehicle_params=vehicle_params,
                    cross_check=False,
                )
            )
    except FitError as e:
        halves, why_none = [], f"a half of the flight is too short to fit ({e})"
    return judge(result, halves, halves_note=why_none)


def _full_rate_checks(
    flight: Flight,
    params: Parameters,
    prob: _Problem,
    est: list[Estimate],
    tau: float,
    gn: np.ndarray,
    gu: np.ndarray,
    split: int,
    m: int,
    model: str,
    delay: int,
    vehicle_params: Parameters | None,
) -> tuple[list[str], dict[str, Any], bool]:
    """Honest intervals for the full-rate fit (module doc of honest_intervals, and the k1 check):
    widens `est` in place; returns (notes, checks, k1_mismatch).

    k1: the vehicle's observer n_hat is built on the k1 (Kv, V_max) its gains were designed with; the
    fit rebuilds n with the preset's k1 and tau. Their ratio s (pooled over the axes, intercepts free) is k1_vehicle /
    k1_preset: the data only see Gamma_n k1, so a preset k1 off by s makes Gamma_n off by 1/s and
    the inertias by s, with residuals as small as ever (a noise-free recording fits exactly).
    """
    notes: list[str] = []
    N = len(flight)
    res_train = prob.y - np.einsum("kjc,jc->kj", prob.design(tau), np.stack([gn, gu], axis=1))
    try:
        pt = _Problem(flight, params, split, N, m, model, 1, delay)
        res_test = pt.y - np.einsum("kjc,jc->kj", pt.design(tau), np.stack([gn, gu], axis=1))
    except FitError:
        res_test = np.zeros((0, 3))
    res = np.vstack([res_train, res_test])
    train = np.arange(res.shape[0]) < res_train.shape[0]
    coef = np.array([[est[1 + j].value, est[4 + j].value] for j in range(3)])
    lo0 = np.array([[est[1 + j].lo, est[4 + j].lo] for j in range(3)])
    hi0 = np.array([[est[1 + j].hi, est[4 + j].hi] for j in range(3)])
    lo, hi, info = honest_intervals(coef, lo0, hi0, res, train, ~train, stride=m)
    notes += info["notes"]
    checks = {k: v for k, v in info.items() if k != "notes"}
    widen = []
    for j in range(3):
        w0 = hi0[j, 0] - lo0[j, 0]
        widen.append((hi[j, 0] - lo[j, 0]) / w0 if w0 > 0 else 1.0)
        for c, i in ((0, 1 + j), (1, 4 + j)):
            e = est[i]
            est[i] = Estimate(e.value, float(lo[j, c]), float(hi[j, c]), e.se, e.unit)
    for j in range(3):  # the inertias follow their Gamma_n's widening
        _scale(est, 7 + j, widen[j])
    _scale(est, 0, max(widen))
    # k1: n_hat against n rebuilt with the preset's k1 and tau (the observer's own model, when the
    # vehicle's gains were designed from this preset; with the fitted tau a 45 ms motor under a
    # 35 ms observer alone gives 1.04)
    d = params.derived
    n_re, _ = _motor(prob.u, params.motor.tau, d.k1, prob.Ts, prob.n0)
    nh = np.asarray(flight.n_hat[: prob.u.shape[0]])
    xs, ys, per_axis = [], [], []
    for j in range(3):
        xj, yj = n_re[:, j] - n_re[:, j].mean(), nh[:, j] - nh[:, j].mean()
        xs.append(xj)
        ys.append(yj)
        per_axis.append(float(xj @ yj / (xj @ xj)) if xj @ xj > 0 else 1.0)
    x, y = np.concatenate(xs), np.concatenate(ys)
    s = float(x @ y / (x @ x)) if x @ x > 0 else 1.0
    checks["n_hat_over_rebuilt_n"] = s
    checks["n_hat_over_rebuilt_n_axes"] = per_axis
    k1_mismatch = abs(s - 1.0) > K1_TOLERANCE
    if k1_mismatch:
        note, k1_mismatch = _k1_note(params, vehicle_params, s, est)
        notes.append(note)
    if k1_mismatch:
        for j in range(3):
            e = est[1 + j]
            alt = e.value / s
            est[1 + j] = Estimate(e.value, min(e.lo, alt), max(e.hi, alt), e.se, e.unit)
            e = est[7 + j]
            alt = e.value * s
            est[7 + j] = Estimate(e.value, min(e.lo, alt), max(e.hi, alt), e.se, e.unit)
    return notes, checks, k1_mismatch


#: The parameters k1 (2.2a) is made of, with their units: what a k1 disagreement can point at.
_K1_FIELDS = (("motor.Kv", "rpm/V"), ("motor.V_max", "V"), ("motor.V_min", "V"))


def _k1_note(params: Parameters, vehicle: Parameters | None, s: float, est: list) -> tuple[str, bool]:
    """(the note on n_hat / rebuilt n = s off 1, whether k1 is to blame) (module doc of the check).

    With the parameters of the vehicle's model known (`vehicle`, from the recording's active set),
    the note names what differs: the k1 parameters when they differ between the vehicle's model and
    this preset (k1 is then to blame), else the inertias where the flight departs from the vehicle's
    model; k1 is then not to blame and the inertias are not held back for it. Unknown: the old rule.
    """
    d = params.derived
    head = (
        f"the vehicle's n_hat is {s:.3f} x the motor speed rebuilt from the recorded input with this "
        f"preset's k1 = {d.k1:.4g} rps"
    )
    if vehicle is None:
        mo = params.motor
        return (
            f"the preset's k1 disagrees with the flight: {head} (the vehicle's observer implies k1 = "
            f"{s * d.k1:.4g} rps): fit k1 too, or check Kv ({mo.Kv:g} rpm/V) and V_max ({mo.V_max:g} V). "
            "Gamma_n and the inertias are widened to cover the values with the vehicle's k1 (the "
            "recording does not say which parameters the vehicle's model had)",
            True,
        )
    kv = vehicle.derived.k1
    if not math.isclose(kv, d.k1, rel_tol=1e-9):
        diff = [
            f"{key} = {vehicle.get(key):g} {unit} there, {params.get(key):g} {unit} here"
            for key, unit in _K1_FIELDS
            if not math.isclose(float(vehicle.get(key)), float(params.get(key)), rel_tol=1e-12)
        ]
        return (
            f"the preset's k1 disagrees with the vehicle's model: {head}, and the vehicle's model (its "
            f"active set's parameters) has k1 = {kv:.4g} rps: {'; '.join(diff)}. Which is right is a "
            "question for the motor's data sheet and the battery: Gamma_n and the inertias are widened "
            "to cover both",
            True,
        )
    mo = vehicle.motor
    same = (
        f"{head}, the same k1 as the vehicle's own model (Kv {mo.Kv:g} rpm/V, V_max {mo.V_max:g} V, "
        f"V_min {mo.V_min:g} V there and here): not a k1 error, so the inertias are not held back for it"
    )
    off = []
    for j, name in enumerate(("Ixx", "Iyy", "Izz")):
        e, model_value = est[7 + j], float(getattr(vehicle.airframe, name))
        if math.isfinite(e.lo) and math.isfinite(e.hi) and not e.lo <= model_value <= e.hi:
            off.append(
                f"airframe.{name} = {model_value:.4g} kg m^2 in the vehicle's model, {e.value:.4g} "
                f"[{e.lo:.4g}, {e.hi:.4g}] in this flight"
            )
    why = (
        "the vehicle's observer runs on its model, and its model departs from this flight in "
        + "; ".join(off)
        + ": an observer on a wrong inertia explains part of the rates by motor speed"
        if off
        else "its model agrees with this flight within the intervals"
    )
    return (
        f"{same}. n_hat is the observer's estimate: {why}; it also departs from the motor speed when "
        "the inputs are small against the sensor noise (a hover) or torques the model lacks act (a "
        "kick, a disturbance)",
        False,
    )


def _scale(est: list, i: int, factor: float) -> None:
    e = est[i]
    if factor > 1.0 and math.isfinite(factor):
        est[i] = Estimate(
            e.value, e.value - factor * (e.value - e.lo), e.value + factor * (e.hi - e.value), e.se, e.unit
        )


def _ljung_box(e: np.ndarray, lags: int = 10) -> tuple[float, float]:
    """(lag-1 autocorrelation, Ljung-Box p-value over `lags` lags) of a residual series."""
    e = np.asarray(e, dtype=float) - np.mean(e)
    n = e.size
    den = float(e @ e)
    if n <= lags + 5 or den <= 0:
        return 0.0, 1.0
    r = np.array([float(e[:-k] @ e[k:]) / den for k in range(1, lags + 1)])
    q = n * (n + 2) * float(np.sum(r**2 / (n - np.arange(1, lags + 1))))
    return float(r[0]), float(chi2_sf(q, lags))


def honest_intervals(
    coef: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    res: np.ndarray,
    train: np.ndarray,
    test: np.ndarray,
    *,
    stride: int,
    alternative: np.ndarray | None = None,
    alt_label: str = "",
    names: tuple[str, ...] = ("Gamma_n", "Gamma_u", "d"),
) -> tuple[np.ndarray, np.ndarray, dict]:
    """Widen the jackknife intervals (lo, hi (3 axes, P)) of `coef` where the residuals show model
    mismatch, and say why (a wrong Kv in the preset gave a zero-width interval otherwise). res (K, 3): window residuals of the fitted model on every
    window; train/test (K,) masks. Per axis:

    - held-out residual RMS over fitted > HELDOUT_RATIO: the half-width is multiplied by the ratio;
    - residuals of windows sharing no sample (every 2 `stride`-th: neighbouring windows share an end
      point, whose noise alone gives -0.5) not white (Ljung-Box p < 0.01 over 10 lags) with lag-1
      autocorrelation rho > 0: multiplied by sqrt((1 + rho) / (1 - rho)), the
      variance inflation of an AR(1) error (the jackknife's blocks cover part of it);
    - `alternative` (same shape as coef, e.g. fitted with longer windows) outside the interval:
      the interval is widened to cover it (a model that holds gives the same numbers).

    Returns (lo, hi, info) with info["notes"] the reasons and the numbers per axis.
    """
    lo, hi = np.array(lo, dtype=float), np.array(hi, dtype=float)
    notes: list[str] = []
    ratios, rhos, pvals = [], [], []
    for j in range(3):
        r_in = float(np.sqrt(np.mean(res[train, j] ** 2))) if train.any() else 0.0
        r_out = float(np.sqrt(np.mean(res[test, j] ** 2))) if test.any() else r_in
        ratio = r_out / r_in if r_in > 0 else (1.0 if r_out == 0 else math.inf)
        rho, p = _ljung_box(res[train, j][:: 2 * stride])
        ratios.append(ratio)
        rhos.append(rho)
        pvals.append(p)
        factor = 1.0
        why = []
        if ratio > HELDOUT_RATIO and math.isfinite(ratio):
            factor = max(factor, ratio)
            why.append(f"held-out residuals {ratio:.2f} x the fitted ones")
        if p < 0.01 and rho > 0:
            f = math.sqrt((1 + min(rho, 0.98)) / (1 - min(rho, 0.98)))
            factor = max(factor, f)
            why.append(f"residuals not white (lag-1 autocorrelation {rho:.2f}, Ljung-Box p = {p:.1g})")
        if r_in == 0 or r_in < 1e-12 * max(1.0, float(np.max(np.abs(coef[j])))):
            notes.append(
                f"{AXES[j]}: the residual is zero (noise-free data): the intervals show numerical error "
                "only, not what the data cannot separate (only Gamma k1 is seen, not Gamma and k1)"
            )
        if factor > 1.0:
            c = coef[j]
            lo[j] = c - factor * (c - lo[j])
            hi[j] = c + factor * (hi[j] - c)
            notes.append(f"{AXES[j]}: {'; '.join(why)}: intervals widened x{factor:.2f} (model mismatch)")
        if alternative is not None:
            moved = []
            for c in range(coef.shape[1]):
                a = float(alternative[j, c])
                if a == coef[j, c] == 0.0:
                    continue
                if not lo[j, c] <= a <= hi[j, c]:
                    moved.append(f"{names[c]},{AXES[j]} {coef[j, c]:.4g} -> {a:.4g}")
                    lo[j, c] = min(lo[j, c], a)
                    hi[j, c] = max(hi[j, c], a)
            if moved:
                notes.append(
                    f"{AXES[j]}: the estimates depend on the window ({', '.join(moved)} with {alt_label}): "
                    "the model does not hold at this rate; intervals widened to cover both"
                )
    return lo, hi, {"notes": notes, "heldout_ratio": ratios, "residual_acf1": rhos, "ljung_box_p": pvals}
