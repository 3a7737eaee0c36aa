"""LQR weights in the units a student thinks in: Bryson's rule, Q_ii = 1/x_max^2, R_jj = 1/u_max^2.

Each entry is another view of one weight (its key in app/fields.py): the largest acceptable roll
error in degrees, body rate in deg/s, motor-speed deviation in rps, input as a fraction of the
input limit u_max. The attitude states are quaternion components, q1 = sin(roll/2) ~ roll/2 (rad),
so a max roll error theta gives q1_max = theta/2 and Q = 4/theta^2; a rate gives Q = 1/w^2 (rad/s);
an input fraction f of u_max_j gives R = 1/(f u_max_j)^2. Pure: no viser.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np

from ..core.params import ParameterError
from .fields import BY_KEY

__all__ = ["BrysonEntry", "BRYSON", "BRYSON_BY_KEY"]

_DEG = math.pi / 180.0
UMax = Sequence[float] | np.ndarray  #: the design's input limits per axis (fractions of full throttle)


@dataclass(frozen=True)
class BrysonEntry:
    key: str  #: the weight it sets (control.Q[i] / control.R[j])
    label: str  #: shown on the page, unit included
    kind: Literal["angle", "rate", "speed", "input"]

    def _unit(self, u_max: UMax) -> float:
        """The entry's unit in the state's own SI unit (what 1 typed means)."""
        i = int(self.key[-2])
        return {
            "angle": 0.5 * _DEG,  # q1 ~ theta/2 in rad
            "rate": _DEG,
            "speed": 1.0,
            "input": float(u_max[i]) if self.kind == "input" else 1.0,
        }[self.kind]

    def weight(self, x_max: float, u_max: UMax) -> float:
        """Q_ii or R_jj for a largest acceptable value x_max (in this entry's unit)."""
        return 1.0 / (x_max * self._unit(u_max)) ** 2

    def x_max(self, weight: float, u_max: UMax) -> float:
        """The largest acceptable value a weight means (inf for a zero weight)."""
        return math.inf if weight <= 0.0 else 1.0 / (math.sqrt(weight) * self._unit(u_max))

    def parse(self, text: object, u_max: UMax) -> float:
        """The weight a typed x_max sets; ParameterError naming the entry, the text and the range."""
        f = BY_KEY[self.key]
        lo, hi = self.x_max(10.0**f.hi, u_max), self.x_max(10.0**f.lo, u_max)
        expected = f"a number in [{lo:.3g}, {hi:.3g}] (= {f.key} in [{10.0**f.lo:g}, {10.0**f.hi:g}])"
        try:
            x = float(str(text).strip())
        except ValueError:
            raise ParameterError(f"{self.label} ({self.key})", text, expected) from None
        w = self.weight(x, u_max) if math.isfinite(x) and x > 0.0 else math.nan
        if not (10.0**f.lo * (1 - 1e-12) <= w <= 10.0**f.hi * (1 + 1e-12)):
            raise ParameterError(f"{self.label} ({self.key})", text, expected)
        return w


BRYSON: tuple[BrysonEntry, ...] = (
    BrysonEntry("control.Q[0]", "max roll error (deg)", "angle"),
    BrysonEntry("control.Q[1]", "max pitch error (deg)", "angle"),
    BrysonEntry("control.Q[2]", "max yaw error (deg)", "angle"),
    BrysonEntry("control.Q[3]", "max roll rate (deg/s)", "rate"),
    BrysonEntry("control.Q[4]", "max pitch rate (deg/s)", "rate"),
    BrysonEntry("control.Q[5]", "max yaw rate (deg/s)", "rate"),
    BrysonEntry("control.Q[6]", "max nx (rps)", "speed"),
    BrysonEntry("control.Q[7]", "max ny (rps)", "speed"),
    BrysonEntry("control.Q[8]", "max nz (rps)", "speed"),
    BrysonEntry("control.R[0]", "max ux (x u_max)", "input"),
    BrysonEntry("control.R[1]", "max uy (x u_max)", "input"),
    BrysonEntry("control.R[2]", "max uz (x u_max)", "input"),
)
BRYSON_BY_KEY = {b.key: b for b in BRYSON}
