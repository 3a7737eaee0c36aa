"""The nonlinear verdict on a run: fine / slow / saturation-limited / oscillating / diverged, with the time.

The vehicle's checks (docs/protocol.md) are linear: a stable Ad - Bd K says nothing about what the
limited inputs and the quaternion plant do with a 10 deg step. `judge` says it, from one run (the
noise-free twin when the run had noise, like the metrics; the noisy flight stopping counts too), in
this order, the first that holds:

- **diverged** at t: the simulator stopped the run (a state not finite or |w| > omega_limit), or the
  attitude error angle 2 acos |<q_ref, q>| passed LOST_DEG = 90 deg: the loop has lost the attitude
  (the linear model the gains were designed on is meaningless that far out).
- **oscillating** from t: an axis's error changed sign beyond the run's band (sim.metrics.band_deg,
  2 % of the largest step) at least twice in the second half of the run and was still beyond it
  in the last 10 % of the run; t is its first sign change beyond the band.
- **saturation-limited** at t: an axis lost tracking while its input was limited
  (sim.metrics.AxisSaturation.lost_at_s: its error grew over a limited stretch); t is when.
- **slow** at t: an axis is outside the band on the run's last sample (not settled), without
  oscillating; t = the end of the run.
- **fine**: every axis ends within the band; brief saturation (limited stretches over which the
  error kept shrinking) is reported, no warning. t = the latest settling_s of the stepped axes.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Literal

import numpy as np

from .metrics import AxisSaturation, angle_errors_deg, band_deg, saturation_profile
from .result import SimResult
from .scenario import AXES

__all__ = ["Verdict", "VerdictKind", "VERDICTS", "LOST_DEG", "judge"]

VerdictKind = Literal["fine", "slow", "saturation-limited", "oscillating", "diverged"]
VERDICTS: tuple[str, ...] = ("fine", "slow", "saturation-limited", "oscillating", "diverged")
LOST_DEG = 90.0  #: attitude error angle beyond which a run counts as diverged (deg)


@dataclass(frozen=True)
class Verdict:
    """kind; at_s (s, what the kind's rule says, None if it has no time); axis ("roll" | "pitch" |
    "yaw" | None); detail (one line for a person); band_deg (deg) the run's band; saturation, one
    AxisSaturation per axis (share [1], longest_s [s], lost_at_s [s])."""

    kind: VerdictKind
    at_s: float | None
    axis: str | None
    detail: str
    band_deg: float
    saturation: tuple[AxisSaturation, AxisSaturation, AxisSaturation]

    @property
    def fine(self) -> bool:
        """Whether the run settled without a problem."""
        return self.kind == "fine"

    @property
    def headline(self) -> str:
        """'fine', 'diverges at 0.96 s', 'oscillating from 0.31 s (roll)', ...: for a sentence."""
        t = "" if self.at_s is None else f" {self.at_s:.2f} s"
        ax = f" ({self.axis})" if self.axis else ""
        return {
            "fine": "fine" + (f", settled by{t}" if t else ""),
            "slow": f"slow: not settled by{t}{ax}",
            "saturation-limited": f"saturation-limited: tracking lost at{t}{ax}",
            "oscillating": f"oscillating from{t}{ax}",
            "diverged": f"diverges at{t}",
        }[self.kind]

    def brief_saturation(self) -> str:
        """'roll 0.6 % (8 ms), ...': share of samples limited (longest stretch) of the axes with brief
        saturation, else ''.

        Returns
        -------
        str
            Per briefly saturated axis its share (%) and longest stretch (ms), comma-separated.
        """
        parts = [
            f"{a} {100 * s.share:.1f} % ({1000 * s.longest_s:.0f} ms)"
            for a, s in zip(AXES, self.saturation)
            if s.brief
        ]
        return ", ".join(parts)

    def as_dict(self) -> dict:
        """JSON-ready verdict.

        Returns
        -------
        dict
            kind, at_s (s), axis, detail, band_deg (deg) and per axis the saturation share [1],
            longest_s (s) and lost_at_s (s).
        """
        return {
            "kind": self.kind,
            "at_s": self.at_s,
            "axis": self.axis,
            "detail": self.detail,
            "band_deg": self.band_deg,
            "saturation": {
                a: {"share": s.share, "longest_s": s.longest_s, "lost_at_s": s.lost_at_s}
                for a, s in zip(AXES, self.saturation)
            },
        }


def _sign_changes(e: np.ndarray, band: float) -> np.ndarray:
    """Indices where e changes sign between two excursions beyond +-band (hysteresis)."""
    side = np.where(e > band, 1, np.where(e < -band, -1, 0))
    k = np.flatnonzero(side)
    if k.size < 2:
        return np.zeros(0, dtype=np.int64)
    flips = np.flatnonzero(np.diff(side[k]) != 0)
    return k[flips + 1]


def judge(result: SimResult) -> Verdict:
    """The verdict on one run (module doc); uses result.twin when the run had one.

    Parameters
    ----------
    result : SimResult
        A run from `simulate`; with noise on, its noise-free twin (if any) is judged.

    Returns
    -------
    Verdict
        The kind (VERDICTS), when (s) and on which axis it applies, a one-line detail, the run's
        band (deg) and each axis's saturation (share [1], longest_s [s], lost_at_s [s]).
    """
    r = result.twin if result.twin is not None else result
    n = r.t.size
    Ts = r.Ts
    errors, steps = angle_errors_deg(r.q, r.q_ref)
    band = band_deg(steps, errors)
    sat = saturation_profile(r.saturated, errors, Ts, band)

    def verdict(kind: VerdictKind, at: float | None, axis: str | None, detail: str) -> Verdict:
        return Verdict(kind, at, axis, detail, band, sat)

    for run, what in ((result, "the run"), (r, "its noise-free twin")):  # the flight stopping counts too
        if run.verdict == "diverged":
            at = run.diverged_at_s
            return verdict(
                "diverged",
                at,
                None,
                f"the simulator stopped {what} at {at:.2f} s (a state not finite or |w| beyond omega_limit)",
            )
    dot = np.abs(np.sum(r.q * r.q_ref, axis=1))
    err = np.degrees(2.0 * np.arccos(np.minimum(1.0, dot)))
    over = np.flatnonzero(err > LOST_DEG)
    if over.size:
        k = int(over[0])
        return verdict(
            "diverged",
            float(r.t[k]),
            None,
            f"the attitude error passed {LOST_DEG:g} deg at {r.t[k]:.2f} s: the loop lost the attitude",
        )
    end = float(r.t[-1]) if n else 0.0
    tail = max(1, n // 10)
    outside = np.abs(errors) > band
    # last sample outside the band per axis (-1: never): argmax of the reversed rows
    rev = outside[::-1]
    last_out = np.where(rev.any(axis=0), n - 1 - np.argmax(rev, axis=0), -1) if n else np.full(3, -1)
    for j in (int(k) for k in np.flatnonzero(last_out >= n - tail)):  # only where the tail is still out
        flips = _sign_changes(errors[:, j], band)
        if np.count_nonzero(flips >= n // 2) >= 2:
            amp = float(np.max(np.abs(errors[n // 2 :, j])))
            return verdict(
                "oscillating",
                float(r.t[flips[0]]),
                AXES[j],
                f"{AXES[j]} still swings +-{amp:.1f} deg in the second half of the run (to {end:.2f} s)",
            )
    lost = [(s.lost_at_s, i) for i, s in enumerate(sat) if s.lost_at_s is not None]
    if lost:
        at, i = min(lost)
        s = sat[i]
        return verdict(
            "saturation-limited",
            at,
            AXES[i],
            f"{AXES[i]} input limited for up to {1000 * s.longest_s:.0f} ms ({100 * s.share:.1f} % of samples) "
            f"and its error grew at {at:.2f} s: the limits, not the design, shape the response",
        )
    unsettled = [a for a in range(3) if n and last_out[a] == n - 1]
    if unsettled:
        j = max(unsettled, key=lambda a: abs(errors[-1, a]))
        return verdict(
            "slow",
            end,
            AXES[j],
            f"{AXES[j]} still {abs(errors[-1, j]):.2f} deg from its reference at {end:.2f} s "
            f"(band {band:.2g} deg)",
        )
    settle = [m.settling_s for m in r.metrics.axes if m.settling_s is not None]
    at = max(settle) if settle else None
    v = verdict("fine", at, None, "settled" + (f" by {at:.2f} s" if at is not None else ""))
    brief = v.brief_saturation()
    return (
        v
        if not brief
        else dataclasses.replace(v, detail=v.detail + f"; brief saturation, tracking kept: {brief}")
    )
