"""The torque kick the page gives, in the Fly tab's simulation and to a vehicle: one default, one limit.

The limit is the vehicle's: `protocol.messages.MAX_KICK_TORQUE` / `MAX_KICK_DURATION` are what every
`VehicleNode` checks a `kick` command against, and what our vehicle announces in its info
(`max_kick_torque`, `max_kick_duration`). The page reads a vehicle's announced limits (a vehicle of
another make may announce others) and falls back to the constants, so a kick the page offers is one
the vehicle accepts. Before, the page kicked with (2.4, 1.5, 0.3) N m against the vehicle's 2 N m
bound and every Vehicle-tab kick was refused.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import TYPE_CHECKING, Any

from ...core.errors import FieldError
from ...protocol.messages import MAX_KICK_DURATION, MAX_KICK_TORQUE

if TYPE_CHECKING:
    from ...protocol.messages import VehicleInfo

__all__ = ["KICK_TORQUE", "KICK_SECONDS", "KickError", "limits", "check_kick"]

#: N m about body x, y, z for KICK_SECONDS: the same impulse as the earlier (2.4, 1.5, 0.3) N m for
#: 80 ms (a 10-15 degree upset on eagle-2018), within the vehicle's 2 N m bound.
KICK_TORQUE = (1.6, 1.0, 0.2)
KICK_SECONDS = 0.12


class KickError(FieldError, ValueError):
    """A kick the vehicle would refuse: the field, the value and what is accepted."""

    after_value = " refused"


# Any here and in check_kick: whatever a page or a vehicle's info sent; float() and the checks decide.
def _positive(v: Any, default: float) -> float:
    try:
        x = float(v)
    except (TypeError, ValueError):
        return default
    return x if math.isfinite(x) and x > 0 else default


def limits(info: VehicleInfo | None = None) -> tuple[float, float]:
    """(max |torque entry| in N m, max duration in s) of a vehicle: announced in its info, else ours."""
    extra = getattr(info, "extra", None) or {}
    return (
        _positive(extra.get("max_kick_torque"), MAX_KICK_TORQUE),
        _positive(extra.get("max_kick_duration"), MAX_KICK_DURATION),
    )


def check_kick(
    torque: Iterable[Any], duration: Any, info: VehicleInfo | None = None
) -> tuple[tuple[float, float, float], float]:
    """(torque, duration) as floats if the vehicle described by `info` accepts them; KickError if not."""
    t_max, d_max = limits(info)
    try:
        tq = tuple(float(x) for x in torque)
    except (TypeError, ValueError):
        raise KickError("kick torque", torque, "3 numbers in N m") from None
    if len(tq) != 3 or not all(math.isfinite(x) for x in tq):
        raise KickError("kick torque", torque, "3 finite numbers in N m")
    if max(abs(x) for x in tq) > t_max:
        raise KickError("kick torque", list(tq), f"|entries| <= {t_max:g} N m (the vehicle's limit)")
    try:
        s = float(duration)
    except (TypeError, ValueError):
        raise KickError("kick duration", duration, "a number of seconds") from None
    if not (math.isfinite(s) and 0.0 < s <= d_max):
        raise KickError("kick duration", duration, f"a duration in (0, {d_max:g}] s (the vehicle's limit)")
    return (tq[0], tq[1], tq[2]), s
