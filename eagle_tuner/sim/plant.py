"""Flat float vectors the compiled kernels read: plant constants, controller numbers, option codes.

The kernels take a few contiguous float64 vectors instead of many objects, which keeps numba's
dispatch cheap (the live stepper calls a kernel once per sample) and makes a controller swap a single
reference assignment.

Plant vector (34,), from `core.params.Derived` (seed (2.2), (2.4), (2.7)) and the motor layout:
    [Gamma_n (3), Gamma_u (3), I_xx I_yy I_zz, k1, k2, n_h, u_h = n_h / k1, MOTOR_MIX 4x3 (12), 1/I_xx 1/I_yy 1/I_zz,
     the gyroscopic coefficients (I_yy - I_zz)/I_xx, (I_zz - I_xx)/I_yy, (I_xx - I_yy)/I_zz, Gamma_n / k2 (3)]
The last six are the integrator's (sim/kernel.py, step 6): -I^-1 (w x I w) = (g_x wy wz, g_y wz wx, g_z wx wy).
The mix travels with the plant (rather than as a numba global) so a cached kernel can never keep
a stale copy of `core.params.MOTOR_MIX`.
Controller vector (193,), from `core.gainset.Controller`, row-major:
    [Ad 9x9 (81), Bd 9x3 (27), K 3x9 (27), L 9x6 (54), u_max (3), per-axis flag]
The flag is 1.0 when every entry of Ad, Bd, K and L coupling two axes is exactly zero (what
core.design gives: three independent chains q_j <- w_j <- n_j <- u_j), else 0.0; the kernel then
sums only over each axis's own states, a third of the products (sim/kernel.py).
"""

from __future__ import annotations

from typing import Literal

import numpy as np

from ..core.errors import FieldError
from ..core.gainset import Controller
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

PLANT_SIZE = 34
CTRL_SIZE = 193

ObserverMode = Literal["full-state", "predictor", "current"]
SaturationMode = Literal["physical", "u_max", "both", "none"]
SATURATION_MODES: tuple[str, ...] = ("none", "u_max", "physical", "both")  # index = kernel code
_OBSERVER_CODES = {"full-state": 0, "predictor": 1, "current": 2}


class SimError(FieldError, ValueError):
    """Bad simulator input: carries the field, the value and what was expected (like core errors)."""


def pack_plant(params: Parameters) -> np.ndarray:
    """The 34 plant constants of the module doc, from `params.derived`.

    Parameters
    ----------
    params : Parameters
        The physical plant (SI units).

    Returns
    -------
    ndarray (34,)
        Gamma_n (rad/s^2 per rev/s), Gamma_u (rad/s^2 per unit input) (2.7), inertias (kg m^2),
        k1 (rev/s per unit input), k2 (1/s) (2.2), n_h (rev/s) (2.4), u_h (fraction of full
        throttle), MOTOR_MIX (4x3), the inverse inertias (1/(kg m^2)), the gyroscopic
        coefficients (1) and Gamma_n / k2 (rad/s per rev/s).
    """
    if not isinstance(params, Parameters):
        raise SimError("params", type(params).__name__, "a core.params.Parameters")
    d = params.derived
    gx, gy, gz = d.Gamma_n.tolist()
    ix, iy, iz = d.inertia.tolist()
    k2 = d.k2
    # one array from a tuple of floats: a batch packs a plant per set, and eleven slice
    # assignments cost twice as much (21 -> 9 us; the same numbers bit for bit)
    return np.array(
        (gx, gy, gz, *d.Gamma_u.tolist(), ix, iy, iz, d.k1, k2, d.n_h, d.u_hover, *_MIX)
        + (1.0 / ix, 1.0 / iy, 1.0 / iz, (iy - iz) / ix, (iz - ix) / iy, (ix - iy) / iz)
        + (gx / k2, gy / k2, gz / k2)
    )


_MIX = tuple(MOTOR_MIX.reshape(-1).tolist())


_SHAPES = (("Ad", (9, 9)), ("Bd", (9, 3)), ("K", (3, 9)), ("L", (9, 6)), ("u_max", (3,)))
# Which packed entries couple two axes: state i and measurement c belong to axis i % 3 and c % 3.
_i9, _i3, _i6 = np.arange(9) % 3, np.arange(3), np.arange(6) % 3
_CROSS_AXIS = np.flatnonzero(
    np.concatenate(
        [
            (_i9[:, None] != _i9[None, :]).ravel(),  # Ad
            (_i9[:, None] != _i3[None, :]).ravel(),  # Bd
            (_i3[:, None] != _i9[None, :]).ravel(),  # K
            (_i9[:, None] != _i6[None, :]).ravel(),  # L
        ]
    )
)


def pack_controller(controller: Controller) -> np.ndarray:
    """The 193 controller numbers of the module doc; SimError on a wrong shape or a non-finite entry.

    Parameters
    ----------
    controller : Controller
        Ad (9, 9), Bd (9, 3), K (3, 9), L (9, 6) and u_max (3,) (fractions of full throttle).

    Returns
    -------
    ndarray (193,)
        [Ad, Bd, K, L, u_max], each row-major, and the per-axis flag (module doc).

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
    return np.append(ctrl, 0.0 if ctrl[_CROSS_AXIS].any() else 1.0)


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
