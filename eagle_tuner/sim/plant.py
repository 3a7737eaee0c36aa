"""Flat float vectors the compiled kernels read: plant constants, controller numbers, option codes.

The kernels take a few contiguous float64 vectors instead of many objects, which keeps numba's
dispatch cheap (the live stepper calls a kernel once per sample) and makes a controller swap a single
reference assignment.

Plant vector (28,), from `core.params.Derived` (seed (2.2), (2.4), (2.7)) and the motor layout:
    [Gamma_n (3), Gamma_u (3), I_xx I_yy I_zz, k1, k2, n_h, u_h = n_h / k1, MOTOR_MIX 4x3 (12), 1/I_xx 1/I_yy 1/I_zz]
The mix travels with the plant (rather than as a numba global) so a cached kernel can never keep
a stale copy of `core.params.MOTOR_MIX`.
Controller vector (192,), from `core.gainset.Controller`, row-major:
    [Ad 9x9 (81), Bd 9x3 (27), K 3x9 (27), L 9x6 (54), u_max (3)]
"""

from __future__ import annotations

from typing import Literal

import numpy as np

from ..core.errors import FieldError
from ..core.params import MOTOR_MIX, Parameters

__all__ = [
    "PLANT_SIZE",
    "CTRL_SIZE",
    "pack_plant",
    "pack_controller",
    "observer_code",
    "saturation_code",
    "ObserverMode",
    "SaturationMode",
    "SATURATION_MODES",
    "SimError",
]

PLANT_SIZE = 28
CTRL_SIZE = 192

ObserverMode = Literal["full-state", "predictor", "current"]
SaturationMode = Literal["physical", "u_max", "both", "none"]
SATURATION_MODES: tuple[str, ...] = ("none", "u_max", "physical", "both")  # index = kernel code
_OBSERVER_CODES = {"full-state": 0, "predictor": 1, "current": 2}


class SimError(FieldError, ValueError):
    """Bad simulator input: carries the field, the value and what was expected (like core errors)."""


def pack_plant(params: Parameters) -> np.ndarray:
    """The 28 plant constants of the module doc, from `params.derived`.

    Parameters
    ----------
    params : Parameters
        The physical plant (SI units).

    Returns
    -------
    ndarray (28,)
        Gamma_n (rad/s^2 per rev/s), Gamma_u (rad/s^2 per unit input) (2.7), inertias (kg m^2),
        k1 (rev/s per unit input), k2 (1/s) (2.2), n_h (rev/s) (2.4), u_h (fraction of full
        throttle), MOTOR_MIX (4x3) and the inverse inertias (1/(kg m^2)).
    """
    if not isinstance(params, Parameters):
        raise SimError("params", type(params).__name__, "a core.params.Parameters")
    d = params.derived
    v = np.empty(PLANT_SIZE)
    v[0:3] = d.Gamma_n
    v[3:6] = d.Gamma_u
    v[6:9] = d.inertia
    v[9] = d.k1
    v[10] = d.k2
    v[11] = d.n_h
    v[12] = d.u_hover
    v[13:25] = MOTOR_MIX.reshape(-1)
    v[25:28] = 1.0 / d.inertia
    return v


_SHAPES = (("Ad", (9, 9)), ("Bd", (9, 3)), ("K", (3, 9)), ("L", (9, 6)), ("u_max", (3,)))


def pack_controller(controller) -> np.ndarray:
    """The 192 controller numbers of the module doc; SimError on a wrong shape or a non-finite entry.

    Parameters
    ----------
    controller : Controller
        Ad (9, 9), Bd (9, 3), K (3, 9), L (9, 6) and u_max (3,) (fractions of full throttle).

    Returns
    -------
    ndarray (192,)
        [Ad, Bd, K, L, u_max], each row-major.

    Raises
    ------
    SimError
        If a matrix has the wrong shape, an entry is not finite, or a u_max is not positive.
    """
    parts = []
    for name, shape in _SHAPES:
        try:
            a = np.asarray(getattr(controller, name), dtype=float)
        except (AttributeError, TypeError, ValueError):
            raise SimError(
                f"controller.{name}",
                getattr(controller, name, None),
                f"a {'x'.join(map(str, shape))} array (a core.gainset.Controller)",
            ) from None
        if a.shape != shape:
            raise SimError(f"controller.{name}", list(a.shape), f"shape {list(shape)}")
        parts.append(a.reshape(-1))
    ctrl = np.concatenate(parts)
    if not np.isfinite(ctrl).all():  # one check on the packed vector; name the part only on failure
        name = next(n for (n, _), a in zip(_SHAPES, parts) if not np.isfinite(a).all())
        raise SimError(f"controller.{name}", "non-finite entries", "finite numbers")
    if np.any(parts[-1] <= 0.0):
        raise SimError("controller.u_max", parts[-1].tolist(), "positive limits")
    return ctrl


def observer_code(observer: bool, form: str | None) -> int:
    """0 = full-state feedback (the true state), 1 = predictor observer, 2 = current observer.

    Parameters
    ----------
    observer : bool
        Whether the loop runs on the observer's estimate (False: on the true state).
    form : str or None
        The controller's observer form, "predictor" or "current" (read only when `observer`).

    Returns
    -------
    int
        The kernel's observer code.

    Raises
    ------
    SimError
        If `observer` and `form` is neither "predictor" nor "current".
    """
    if not observer:
        return 0
    if form not in ("predictor", "current"):
        raise SimError("controller.observer", form, "'predictor' or 'current'")
    return _OBSERVER_CODES[form]


def saturation_code(mode: str) -> int:
    """The kernel's code of a saturation mode: its index in SATURATION_MODES.

    Parameters
    ----------
    mode : {"none", "u_max", "physical", "both"}
        Where the input is limited (module doc of sim/kernel.py, step 4).

    Returns
    -------
    int
        0 none, 1 u_max, 2 physical, 3 both.

    Raises
    ------
    SimError
        If `mode` is not one of SATURATION_MODES.
    """
    if mode not in SATURATION_MODES:
        raise SimError("saturation", mode, f"one of {SATURATION_MODES}")
    return SATURATION_MODES.index(mode)
