"""Which fitted numbers the data identify: a number with a bounded interval is a claim.

`judge(result, halves)` keeps an estimate's 95 % interval only where the data bound it *and* the
value is physically possible, and otherwise marks it "not identifiable from this log" with the
reason (`Estimate.why`; the interval dropped, the least-squares value kept for the record only):

- bounded: a finite interval (the fits widen or unbound intervals where the model does not hold:
  fit.estimate.honest_intervals, fit.decimated's checks);
- the model's sign: Gamma_n,x and Gamma_n,y = k3 > 0 (2.2c, 2.2d, 2.7), Gamma_u,z = k4 k2 k1 > 0
  (2.2g, 2.7): the whole interval on that side of zero;
- inertias (inverting 2.2c-2.2e): their Gamma identified (I_zz also needs tau), the value and both
  interval ends positive, no larger than m (L + D/2)^2 (no mass farther from the axis than the
  propeller tips) and accepted by the preset's own range check (core.params: > 0, the triangle
  inequality with the preset's other two inertias);
- the disturbance d (decimated fits) only with its axis' Gamma_n: it is fitted jointly with it;
- Gamma_n,j and Gamma_u,j separately only where tau is identified: Gamma_u u acts at once and
  Gamma_n n after the motor's lag, so records that do not resolve the lag cannot tell them apart (a
  simulated flight decimated 1:7 gave Gamma_n,z -1.39 [-1.63, -0.94] and Gamma_u,z 181 [143, 212]
  for a true -1.94 and 247); and only where their regressors (the window integrals of n and u)
  are not collinear: a variance inflation 1 / (1 - r^2) above `MAX_VIF` = 10 (the textbook limit;
  |r| > 0.949) refuses both (at 34 Hz the yaw motor speed follows u_z so closely between records
  that r = 0.98-0.997; at 238 Hz with steps r = 0.93);
- the cross-check: the same fit on each half of the log (`halves`, by time); where the halves'
  intervals exclude each other the full-log interval is not reported either.

Each refused estimate carries its reason (`Estimate.why`); fit.report.table lists them.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence

from ..core.params import ParameterError, Parameters
from .result import AXES, Estimate, FitResult

__all__ = ["judge", "inertia_limit", "MAX_VIF"]

#: Largest variance inflation 1 / (1 - r^2) of the pair (int n, int u) at which both are reported.
MAX_VIF = 10.0


def inertia_limit(params: Parameters) -> float:
    """The largest physically possible principal inertia, m (L + D/2)^2, kg m^2 (module doc).

    Parameters
    ----------
    params : Parameters
        The preset (mass m, arm length L, propeller diameter D).

    Returns
    -------
    float
        kg m^2.
    """
    a = params.airframe
    return a.mass * (a.arm_length + 0.5 * params.propeller.diameter) ** 2


def _fmt(e: Estimate) -> str:
    if math.isfinite(e.lo) and math.isfinite(e.hi):
        return f"{e.value:.4g} [{e.lo:.4g}, {e.hi:.4g}]"
    return f"{e.value:.4g} (unbounded)"


def _bounded(e: Estimate) -> bool:
    return math.isfinite(e.lo) and math.isfinite(e.hi) and math.isfinite(e.value)


def _exclusive(a: Estimate, b: Estimate) -> bool:
    """Both halves bounded and their intervals disjoint."""
    return _bounded(a) and _bounded(b) and (a.hi < b.lo or b.hi < a.lo)


def _fixed(e: Estimate) -> bool:
    return "fixed by" in e.unit


def judge(result: FitResult, halves: Sequence[FitResult] = (), *, halves_note: str = "") -> FitResult:
    """`result` with every estimate judged by the rules of the module doc.

    Parameters
    ----------
    result : FitResult
        A fit (fit.fit or fit.decimated.fit_decimated).
    halves : sequence of FitResult
        The same fit on the log's first and second half (empty: no cross-check, `halves_note` says why).
    halves_note : str
        Why there is no cross-check, for the notes.

    Returns
    -------
    FitResult
        The same fit with refused estimates marked and the reasons in its notes.
    """
    params = result.params
    notes = list(result.notes)

    def mark(e: Estimate, why: str) -> Estimate:
        if e.why or _fixed(e):
            return e
        return e.refused(why)

    def split(e: Estimate, pick: Callable[..., Estimate]) -> Estimate:
        if len(halves) != 2 or e.why or _fixed(e):
            return e
        a, b = pick(halves[0]), pick(halves[1])
        if _exclusive(a, b):
            return mark(e, f"the log's halves disagree: first half {_fmt(a)}, second half {_fmt(b)}")
        return e

    gn = list(result.Gamma_n)
    gu = list(result.Gamma_u)
    corr = result.checks.get("regressor_corr") or [0.0, 0.0, 0.0]
    for j, a in enumerate(AXES):
        r = float(corr[j])
        vif = 1.0 / max(1e-12, 1.0 - r * r)
        if not _fixed(gu[j]) and not result.tau_identified:
            why = (
                f"Gamma_n,{a} and Gamma_u,{a} are told apart by the motor's lag (Gamma_u u acts at once, "
                "Gamma_n n after tau), which these records do not resolve (tau is not identifiable)"
            )
            gn[j] = mark(gn[j], why)
            gu[j] = mark(gu[j], why)
        elif not _fixed(gu[j]) and vif > MAX_VIF:
            why = (
                f"Gamma_n,{a} and Gamma_u,{a} are not separately identifiable: their regressors (the window "
                f"integrals of n_hat_{a} and u_{a}) correlate r = {r:.3f} (variance inflation {vif:.0f} > "
                f"{MAX_VIF:g})"
            )
            gn[j] = mark(gn[j], why)
            gu[j] = mark(gu[j], why)
        gn[j] = split(gn[j], lambda r, j=j: r.Gamma_n[j])
        gu[j] = split(gu[j], lambda r, j=j: r.Gamma_u[j])
        e = gn[j]
        if not e.why and not _bounded(e):
            gn[j] = mark(e, "the data do not bound it (no finite 95 % interval)")
        elif j < 2 and not e.why and not e.lo > 0:
            gn[j] = mark(
                e,
                f"its interval {_fmt(e)} reaches 0 or below; Gamma_n,{a} = k3 (2.2c, 2.7) is positive",
            )
        e = gu[j]
        if not _fixed(e) and not e.why:
            if not _bounded(e):
                gu[j] = mark(e, "the data do not bound it (no finite 95 % interval)")
            elif j == 2 and not e.lo > 0:
                gu[j] = mark(
                    e,
                    f"its interval {_fmt(e)} reaches 0 or below; Gamma_u,z = k4 k2 k1 (2.2g, 2.7) is positive",
                )
    tau = result.tau
    if result.tau_identified and _bounded(tau):
        tau = split(tau, lambda r: r.tau)
        if not tau.why and not tau.lo > 0:
            tau = mark(tau, f"its interval {_fmt(tau)} reaches 0 or below")
    tau_ok = result.tau_identified and not tau.why

    limit = inertia_limit(params)
    inertia = list(result.inertia)
    for j, a in enumerate(AXES):
        name = f"I{a}{a}"
        e = split(inertia[j], lambda r, j=j: r.inertia[j])
        if e.why:
            inertia[j] = e
            continue
        needs = [gn[j]] + ([gu[2]] if j == 2 else [])
        bad = [x for x in needs if x.why]
        if bad:
            src = f"Gamma_n,{a}" if gn[j].why else "Gamma_u,z"
            inertia[j] = mark(e, f"it follows from {src}, which is not identifiable from this log")
            continue
        if j == 2 and not tau_ok:
            inertia[j] = mark(
                e, "I_zz needs tau too (k4 = Gamma_u,z / (k2 k1), 2.2g), which is not identifiable"
            )
            continue
        if not _bounded(e):
            inertia[j] = mark(e, "the data do not bound it (no finite 95 % interval)")
            continue
        why = ""
        for end, v in (("value", e.value), ("lower end", e.lo), ("upper end", e.hi)):
            if not 0.0 < v <= limit:
                why = (
                    f"its {end} {v:.4g} kg m^2 is not physically possible (in (0, {limit:.3g}] kg m^2: "
                    f"no mass farther from the axis than the propeller tips, m (L + D/2)^2)"
                )
                break
            try:
                params.replace(f"airframe.{name}", float(v))
            except ParameterError as err:
                why = f"its {end} {v:.4g} kg m^2 fails the preset's range check ({err})"
                break
        inertia[j] = mark(e, why) if why else e
    izz_k4 = result.Izz_from_k4
    if izz_k4 is not None and (inertia[2].why or not tau_ok):
        izz_k4 = mark(izz_k4, "it needs Gamma_u,z and tau, not both identifiable")
    dist = None
    if result.disturbance is not None:
        dl = list(result.disturbance)
        for j, a in enumerate(AXES):
            e = split(dl[j], lambda r, j=j: (r.disturbance or dl)[j])
            if not e.why and gn[j].why:
                e = mark(
                    e,
                    f"fitted together with Gamma_n,{a}, which is not identifiable, so it is that wrong "
                    "model's offset (the review estimates the disturbance torque on the plant it is "
                    "added to: review --with-disturbance)",
                )
            elif not e.why and not _bounded(e):
                e = mark(e, "the data do not bound it (no finite 95 % interval)")
            dl[j] = e
        dist = (dl[0], dl[1], dl[2])
    if len(halves) != 2:
        notes.append(f"no cross-check by halves: {halves_note or 'not run'}")
    else:
        notes.append(
            "cross-checked on the log's halves by time: an interval is reported only where the halves' "
            "intervals overlap"
        )
    checks = dict(result.checks)
    checks["inertia_limit_kg_m2"] = limit
    return dataclasses.replace(
        result,
        tau=tau,
        Gamma_n=(gn[0], gn[1], gn[2]),
        Gamma_u=(gu[0], gu[1], gu[2]),
        inertia=(inertia[0], inertia[1], inertia[2]),
        Izz_from_k4=izz_k4,
        disturbance=dist,
        notes=tuple(notes),
        checks=checks,
    )
