"""Why a spec is not met: the requirement that binds, the best value the search reached for it, and why.

`Reach` is updated with every batch the search evaluates (array minima, a few microseconds):

- `best[c, j, i]`: the smallest ratio of requirement (axis j, metric i of spec.METRICS) in case c
  over every candidate (cost.py's ratios: value / limit, worst over the plants);
- `given_others[j, i]`: the smallest worst-case ratio of (j, i) among the candidates that met
  every other requirement: the best value reachable for it while the rest of the spec holds;
- `best_any[j, i]`: the smallest worst-case (over the cases) ratio of (j, i) over every candidate;
- `partners[(j, i)]`: the other requirements violated by the candidate that reached the smallest
  ratio of (j, i): what it conflicts with.

`explain(...)` then says, for each requirement violated at the reported point, its value there,
the cases it fails in, the best value reachable for it with every other limit met, and the first
reason that holds:

1. a rise time whose limit is below the fastest rise at full u_max from rest (the design's own
   linear model, the axis alone): "needs more u_max" (no gains can do better);
2. violated only with the three axes stepped together, met with the axis stepped alone at the same
   weights, and hover plus the three axes' u_max ask more than full throttle of one motor: "needs
   more u_max than the three axes share" (without that: met alone, not together);
3. met by some candidate, but only by breaking other requirements: "the weights that meet it
   break ..." (the other requirements that candidate violated, as multiples of their limits);
4. otherwise: not reached by any candidate of the search, with the best value.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

from ..core.params import MOTOR_MIX
from .cost import DIVERGED_RATIO
from .spec import AXES, METRICS, Spec

__all__ = ["Reach", "explain", "fastest_rise_s"]

_NAMES = tuple(METRICS)


class Reach:
    """What the search reached per requirement (module doc); `update` once per evaluated batch."""

    def __init__(self, n_cases: int):
        self.best = np.full((n_cases, 3, 4), np.inf)
        self.given_others = np.full((3, 4), np.inf)
        self.best_any = np.full((3, 4), np.inf)  #: smallest worst-case ratio per requirement
        self.partners: dict[tuple[int, int], tuple[tuple[str, float], ...]] = {}
        self.candidates = 0

    def update(self, r_case: np.ndarray, ok: np.ndarray) -> None:
        """Take a batch's ratios per case (P, C, 3, 4) (NaN = not constrained here); ok (P,) the
        candidates whose gains exist."""
        valid = ok[:, None, None, None] & ~np.isnan(r_case)
        self.candidates += int(ok.sum())
        if not r_case.size:
            return
        self.best = np.minimum(self.best, np.where(valid, r_case, np.inf).min(axis=0))
        r = np.where(valid, r_case, -np.inf).max(axis=1)  # (P, 3, 4) worst over the cases
        r = np.where(np.isfinite(r), r, np.inf)  # unconstrained, or no gains: never the best
        viol = np.isfinite(r) & (r > 1.0)
        nv = viol.sum(axis=(1, 2))
        others_ok = (nv[:, None, None] - viol) == 0
        cand = np.where(others_ok & np.isfinite(r), r, np.inf)
        self.given_others = np.minimum(self.given_others, cand.min(axis=0))
        idx = r.argmin(axis=0)  # (3, 4): the candidate with the smallest ratio per requirement
        for j in range(3):
            for i in range(4):
                p = int(idx[j, i])
                if not r[p, j, i] < self.best_any[j, i]:  # inf (unconstrained) never is
                    continue
                self.best_any[j, i] = r[p, j, i]
                self.partners[(j, i)] = tuple(
                    (f"{AXES[jj]} {_NAMES[ii]}", float(r[p, jj, ii]))
                    for jj in range(3)
                    for ii in range(4)
                    if (jj, ii) != (j, i) and viol[p, jj, ii]
                )


def fastest_rise_s(
    Ad: np.ndarray, Bd: np.ndarray, u_max: Sequence[float] | np.ndarray, axis: int, step_deg: float, fs: float
) -> float | None:
    """10-90 % rise of a step of `step_deg` on `axis` under full u_max from rest: the linear model
    (Ad, Bd of the design, (2.15)) with u_j = +u_max_j held, angle = 2 asin(q_j), first sample at
    or beyond each level (as sim.metrics measures it). None if 90 % is not reached within 5 s.

    No input within |u_j| <= u_max_j moves the angle faster from rest: the angle's response to u_j
    is the integral of a non-negative impulse response (motor lag, then two integrators)."""
    n = int(5.0 * fs)
    x = np.zeros(Ad.shape[0])
    u = np.zeros(Bd.shape[1])
    u[axis] = float(u_max[axis])
    target = math.radians(step_deg)
    t10 = None
    for k in range(n):
        ang = 2.0 * math.asin(max(-1.0, min(1.0, float(x[axis]))))
        if t10 is None and ang >= 0.1 * target:
            t10 = k
        if ang >= 0.9 * target:
            return None if t10 is None else (k - t10) / fs
        x = Ad @ x + Bd @ u
    return None


def _fmt(value: float, unit: str) -> str:
    return f"{value:.3g} {unit}"


def explain(
    spec: Spec,
    reach: Reach,
    case_names: tuple[str, ...],
    r_case: np.ndarray,
    *,
    Ad: np.ndarray,
    Bd: np.ndarray,
    u_max: npt.ArrayLike,
    fs: float,
    u_hover: float,
    sims: int,
) -> tuple[str, ...]:
    """One line per requirement violated at the reported point (module doc).

    r_case (C, 3, 4): the reported point's ratios per case; Ad, Bd, u_max, fs: its design; u_hover:
    the hover throttle (core.params.Derived.u_hover); sims: simulations the search ran."""
    lines = []
    worst = np.where(np.isnan(r_case), -np.inf, r_case).max(axis=0)  # (3, 4)
    u_max = np.asarray(u_max, dtype=float)
    # The motor with the least room: hover plus every axis at u_max, mixed (core.params.MOTOR_MIX)
    shared = float(u_hover + np.max(np.abs(MOTOR_MIX) @ u_max))
    for j, axis in enumerate(AXES):
        a = spec.axes[j]
        lim = a.limits()
        for i, name in enumerate(_NAMES):
            limit = lim[name]
            if limit is None or not worst[j, i] > 1.0:
                continue
            unit = METRICS[name][0]
            L = float(limit)
            what = f"{axis} {name}"
            cases = [case_names[c] for c in range(len(case_names)) if r_case[c, j, i] > 1.0]
            head = f"{what} {_fmt(worst[j, i] * L, unit)} > {_fmt(L, unit)} (in {', '.join(cases)})"
            g = reach.given_others[j, i]
            best = (
                f"best reachable with every other limit met {_fmt(g * L, unit)}"
                if math.isfinite(g) and g < DIVERGED_RATIO
                else "no candidate met every other limit"
            )
            k_alone = case_names.index(axis) if axis in case_names else None
            k_both = case_names.index("together") if "together" in case_names else None
            rise = fastest_rise_s(Ad, Bd, u_max, j, a.step_deg, fs) if name == "rise" else None
            if rise is not None and rise > L:
                why = (
                    f"{what} needs more u_max: at u_max = {u_max[j]:g} the fastest 10-90 % rise of a "
                    f"{a.step_deg:g} deg {axis} step is {rise:.3g} s (full input from rest, linear model)"
                )
            elif cases == ["together"] and k_alone is not None and k_both is not None:
                alone, both = (_fmt(r_case[k, j, i] * L, unit) for k in (k_alone, k_both))
                why = (
                    (
                        f"{what} needs more u_max than the three axes share: at these weights {axis} alone "
                        f"gives {alone}, stepped with the others {both}; hover ({u_hover:.3g}) plus roll, pitch "
                        f"and yaw at u_max ask {shared:.3g} of one motor's full throttle (1)"
                    )
                    if shared > 1.0
                    else f"{what} holds stepped alone ({alone}), not with the three together ({both})"
                )
            elif reach.best_any[j, i] <= 1.0:
                partners = reach.partners.get((j, i), ())
                names = ", ".join(f"{n} ({r:.2f} x its limit)" for n, r in partners) or "the other limits"
                why = f"the weights that meet {what} break {names}"
            else:
                b = reach.best_any[j, i]
                at_best = _fmt(b * L, unit) if math.isfinite(b) and b < DIVERGED_RATIO else "undefined"
                why = f"no candidate of {sims} simulations reached it (at best {at_best})"
            lines.append(f"{head}: {best}; {why}")
    return tuple(lines)
