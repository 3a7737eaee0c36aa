"""The auto-tune cost: how far a candidate's step responses are from the specification.

For axis j and constrained metric i with limit L_ij (spec.py), the ratio is

    r_ij = m_ij / L_ij,   with m = rise time, overshoot, settling time, peak |u_j| / u_max_j,

taken as the worst case (largest) over the plants of the batch (robust mode; one plant otherwise)
and over the spec's cases that step axis j (spec.py: the axis alone, the three together). An
undefined metric counts as twice the simulated duration (90 % never reached, never settled), a
diverged run as r = 100. With the margin mu of the spec the search aims at r <= 1 - mu:

    cost = sum_ij max(0, r_ij / (1 - mu) - 1)^2          (0 exactly when every limit holds with margin)

so cost = 0 is the stopping target, and a spec that cannot be met still has a best compromise (the
smallest summed squared relative violation). peak_u is the input the vehicle sends, which its u_max
clamp holds at or below 1 x u_max: a peak_u limit of 1 or more always holds and the search's cost
leaves it out; for a tighter one the cost takes the larger of the sent peak and the loop's demand
at the step (-K e(0), `Evaluation.demand`), so a candidate clamped at u_max still says how far it
asks beyond (cost 0 then means no demand beyond peak_u (1 - margin) either), while *met* is judged
on what is sent, as every table shows it. A constraint *binds* when r_ij >= 1 - 2 mu (within
2 mu of its limit, default 10 %) or is violated (r_ij > 1); the spec is *met* when every r_ij <= 1.
"""

from __future__ import annotations

import numpy as np

from ..sim.metrics import M_OVERSHOOT, M_PEAK_U, M_RISE, M_SETTLING
from .evaluate import Evaluation
from .spec import AXES, METRICS, Spec

__all__ = ["ratios", "case_ratios", "clamped", "cost", "binding", "DIVERGED_RATIO"]

DIVERGED_RATIO = 100.0
_COLS = {"rise": M_RISE, "overshoot": M_OVERSHOOT, "settling": M_SETTLING, "peak_u": M_PEAK_U}
METRIC_NAMES = tuple(METRICS)


def measured(ev: Evaluation, u_max: np.ndarray, duration: np.ndarray, *, demand: bool = False) -> np.ndarray:
    """(P, M, C, 3, 4) metric values in the order of spec.METRICS, undefined ones replaced (module
    doc); NaN where a case does not step the axis. demand: peak_u is at least the loop's demand
    at the step (the search's shaping, module doc)."""
    m = ev.metrics
    out = np.empty(m.shape[:4] + (4,))
    for i, name in enumerate(METRIC_NAMES):
        v = m[..., _COLS[name]].copy()
        if name == "peak_u":
            if demand and ev.demand is not None:
                v = np.maximum(v, ev.demand[:, None])
            v = v / u_max
        elif name == "overshoot":
            v = np.where(np.isnan(v), 0.0, v)
        else:
            v = np.where(np.isnan(v), 2.0 * duration, v)
        out[..., i] = v
    out[:, :, ~ev.measured] = np.nan
    return out


def clamped(spec: Spec) -> np.ndarray:
    """(3, 4) bool: the limits the vehicle's u_max clamp holds by itself (peak_u >= 1, module doc)."""
    out = np.zeros((3, 4), dtype=bool)
    i = METRIC_NAMES.index("peak_u")
    for j, a in enumerate(spec.axes):
        out[j, i] = a.peak_u is not None and a.peak_u >= 1.0
    return out


def _worst(r: np.ndarray, v: np.ndarray, axis: int) -> tuple[np.ndarray, np.ndarray]:
    """The largest ratio along `axis` (NaN ignored; all NaN stays NaN) and the value it came from."""
    score = np.where(np.isnan(r), -np.inf, r)
    idx = np.expand_dims(np.argmax(score, axis=axis), axis)
    wr = np.take_along_axis(r, idx, axis=axis).squeeze(axis)
    wv = np.take_along_axis(v, idx, axis=axis).squeeze(axis)
    return wr, wv


def case_ratios(
    ev: Evaluation, spec: Spec, u_max: np.ndarray, *, demand: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    """(ratios (P, C, 3, 4), values (P, C, 3, 4)) worst over the plants, per case; NaN ratio =
    unconstrained, or the case does not step the axis. demand: as `measured` (the search's cost)."""
    dur = np.array([spec.sim_duration(j) for j in range(3)])
    vals = measured(ev, u_max, dur, demand=demand)  # (P, M, C, 3, 4)
    limits = np.array(
        [[np.nan if a.limits()[k] is None else a.limits()[k] for k in METRIC_NAMES] for a in spec.axes]
    )  # (3, 4)
    if demand:
        # The search's cost: a peak_u limit of 1 or more always holds (the clamp), so it is not
        # searched for; a tighter one is judged on the loop's demand too (module doc).
        limits = np.where(clamped(spec), np.nan, limits)
    r = vals / limits
    bad = ev.diverged[..., None, None] | ~np.isfinite(vals)
    on = np.isfinite(limits) & ev.measured[:, :, None]  # (C, 3, 4)
    r = np.where(bad & on, DIVERGED_RATIO, r)
    r = np.where(on, r, np.nan)
    return _worst(r, vals, axis=1)


def ratios(
    ev: Evaluation, spec: Spec, u_max: np.ndarray, *, demand: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    """(ratios (P, 3, 4), worst values (P, 3, 4)) over the plants and the cases; NaN = unconstrained."""
    r, v = case_ratios(ev, spec, u_max, demand=demand)
    return _worst(r, v, axis=1)


def cost(r: np.ndarray, margin: float) -> np.ndarray:
    """(P,) summed squared relative violations of ratios r (P, 3, 4) against 1 - margin."""
    x = np.minimum(np.nan_to_num(r, nan=0.0), DIVERGED_RATIO) / (1.0 - margin) - 1.0
    return np.sum(np.maximum(x, 0.0) ** 2, axis=(1, 2))


def binding(r: np.ndarray, margin: float) -> list[str]:
    """Names "axis.metric" of the constraints of one candidate's ratios (3, 4) that bind (module doc)."""
    out = []
    for j, axis in enumerate(AXES):
        for i, name in enumerate(METRIC_NAMES):
            if np.isfinite(r[j, i]) and r[j, i] >= 1.0 - 2.0 * max(margin, 0.025):
                out.append(f"{axis}.{name}")
    return out
