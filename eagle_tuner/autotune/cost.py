"""The auto-tune cost: how far a candidate's step responses are from the specification.

For axis j and constrained metric i with limit L_ij (spec.py), the ratio is

    r_ij = m_ij / L_ij,   with m = rise time, overshoot, settling time, peak |u_j| / u_max_j,

taken as the worst case (largest) over the plants of the batch (robust mode; one plant otherwise).
An undefined metric counts as twice the simulated duration (90 % never reached, never settled), a
diverged run as r = 100. With the margin mu of the spec the search aims at r <= 1 - mu:

    cost = sum_ij max(0, r_ij / (1 - mu) - 1)^2          (0 exactly when every limit holds with margin)

so cost = 0 is the stopping target, and a spec that cannot be met still has a best compromise (the
smallest summed squared relative violation). A constraint *binds* when r_ij >= 1 - 2 mu (within
2 mu of its limit, default 10 %) or is violated (r_ij > 1); the spec is *met* when every r_ij <= 1.
"""

from __future__ import annotations

import numpy as np

from ..sim.metrics import M_OVERSHOOT, M_PEAK_U, M_RISE, M_SETTLING
from .evaluate import Evaluation
from .spec import AXES, METRICS, Spec

__all__ = ["ratios", "cost", "binding", "DIVERGED_RATIO"]

DIVERGED_RATIO = 100.0
_COLS = {"rise": M_RISE, "overshoot": M_OVERSHOOT, "settling": M_SETTLING, "peak_u": M_PEAK_U}
METRIC_NAMES = tuple(METRICS)


def measured(ev: Evaluation, u_max: np.ndarray, duration: np.ndarray) -> np.ndarray:
    """(P, M, 3, 4) metric values in the order of spec.METRICS, undefined ones replaced (module doc)."""
    m = ev.metrics
    out = np.empty(m.shape[:3] + (4,))
    for i, name in enumerate(METRIC_NAMES):
        v = m[..., _COLS[name]].copy()
        if name == "peak_u":
            v = v / u_max[None, None, :]
        elif name == "overshoot":
            v = np.where(np.isnan(v), 0.0, v)
        else:
            v = np.where(np.isnan(v), 2.0 * duration[None, None, :], v)
        out[..., i] = v
    return out


def ratios(ev: Evaluation, spec: Spec, u_max: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(ratios (P, 3, 4), worst values (P, 3, 4)) over the plants; NaN ratio = unconstrained."""
    vals = measured(ev, u_max, np.array([spec.sim_duration(j) for j in range(3)]))  # (P, M, 3, 4)
    limits = np.array(
        [[np.nan if a.limits()[k] is None else a.limits()[k] for k in METRIC_NAMES] for a in spec.axes]
    )  # (3, 4)
    r = vals / limits[None, None]
    bad = ev.diverged[..., None] | ~np.isfinite(vals)
    r = np.where(bad & np.isfinite(limits)[None, None], DIVERGED_RATIO, r)
    worst_idx = np.nanargmax(np.where(np.isnan(r), -np.inf, r), axis=1)  # (P, 3, 4) plant index
    worst_r = np.take_along_axis(r, worst_idx[:, None], axis=1)[:, 0]
    worst_v = np.take_along_axis(vals, worst_idx[:, None], axis=1)[:, 0]
    worst_r = np.where(np.isfinite(limits)[None], worst_r, np.nan)
    return worst_r, worst_v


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
