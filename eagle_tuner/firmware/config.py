"""The generated half of the firmware: ``eagle_config.h``, the flight controller's own model,
limits and power-up gain set, from a design (docs/firmware.md, "What a build contains").

The model is the flight controller's own (its airframe's parameters, linearised (2.15), (2.16) and
discretised at its loop rate): pushed sets are judged on it, never on the matrices they carry.
Numbers are written with 17 significant digits, so the double constants are the Python floats
exactly; a float build converts them once at power-up.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
import numpy.typing as npt

from .. import __version__
from ..core import gainset as gs_mod
from ..core.errors import FieldError
from ..core.params import MOTOR_MIX, Parameters

__all__ = ["FirmwareConfig", "FirmwareError", "config_header", "GYRO_MAX"]

#: Largest plausible gyro rate (rad/s); beyond it a sample counts as a sensor fault. The simulator
#: calls a loop diverged at 200 rad/s (SimOptions.omega_limit), so no flyable state is cut off.
GYRO_MAX = 200.0


class FirmwareError(FieldError, ValueError):
    """A firmware configuration that cannot be built: carries the field, the value and what was expected."""


@dataclass(frozen=True, eq=False)
class FirmwareConfig:
    """What ``eagle_config.h`` states: the controller's own model, its limits and its power-up set.

    ``initial`` is a GainSet dict (docs/protocol.md) that must pass the vehicle's own rules on
    ``model``; ``u_hover`` is the hover throttle (fraction of full throttle) the motor mix adds.
    """

    model: gs_mod.VehicleModel
    initial: Mapping[str, Any]
    u_hover: float
    k_limit: float = 1000.0
    u_limit: float = gs_mod.U_LIMIT
    model_tol: float = gs_mod.MODEL_TOL
    policy: Literal["disarmed_only", "in_flight"] = "disarmed_only"
    gyro_max: float = GYRO_MAX

    def __post_init__(self) -> None:
        if self.policy not in ("disarmed_only", "in_flight"):
            raise FirmwareError("policy", self.policy, "'disarmed_only' or 'in_flight'")
        for name in ("k_limit", "u_limit", "model_tol", "gyro_max"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
                raise FirmwareError(name, v, "a positive finite number")
        if not (isinstance(self.u_hover, float) and 0.0 < self.u_hover < 1.0):
            raise FirmwareError("u_hover", self.u_hover, "a hover throttle in (0, 1)")
        if not np.array_equal(self.model.Cd, np.hstack([np.eye(6), np.zeros((6, 3))])):
            raise FirmwareError("model.Cd", "<matrix>", "[I6 0]: y = (q1, q2, q3, wx, wy, wz)")
        try:
            self.controller()
        except gs_mod.Rejected as e:
            raise FirmwareError(
                "initial", self.initial.get("id"), f"a set the vehicle accepts ({e})"
            ) from None

    @classmethod
    def from_params(cls, params: Parameters, initial: Mapping[str, Any], **options: Any) -> FirmwareConfig:
        """The controller of an airframe with parameters ``params`` flying ``initial`` from power-up."""
        model = gs_mod.VehicleModel.from_params(params, float(initial["fs"]), source="firmware build")
        return cls(model=model, initial=initial, u_hover=float(params.derived.u_hover), **options)

    def controller(self) -> gs_mod.Controller:
        """The initial set as the vehicle's own rules accept it (raises `core.gainset.Rejected`)."""
        rules = gs_mod.VehicleRules(
            fs=self.model.fs,
            k_limit=self.k_limit,
            policy=self.policy,
            model=self.model,
            model_tol=self.model_tol,
            u_limit=self.u_limit,
        )
        return gs_mod.validate(dict(self.initial), rules)


def _num(x: float) -> str:
    r = repr(float(x))
    return r if ("e" in r or "." in r or "inf" in r or "nan" in r) else r + ".0"


def _array(ctype: str, name: str, values: npt.ArrayLike) -> str:
    flat = [_num(v) for v in np.asarray(values, dtype=float).reshape(-1)]
    rows = [", ".join(flat[i : i + 6]) for i in range(0, len(flat), 6)]
    return f"static const {ctype} {name}[{len(flat)}] = {{\n    " + ",\n    ".join(rows) + "\n};\n"


def config_header(cfg: FirmwareConfig) -> str:
    """The text of ``eagle_config.h`` (included by eagle_fc.c only).

    Parameters
    ----------
    cfg : FirmwareConfig
        The model (Ad 9x9, Bd 9x3, Cd 6x9 at fs Hz), limits and initial GainSet.

    Returns
    -------
    str
        C99 text: macros for the loop rate (Hz), bounds, policy and hover throttle, and double
        arrays of the model, the initial K, L, u_max and the motor mix.
    """
    c = cfg.controller()
    gid = str(cfg.initial["id"])
    zid = ", ".join(f"0x{b:02x}" for b in bytes.fromhex(gid))
    m = cfg.model
    obs = 1 if c.observer == "predictor" else 2
    lines = [
        f"/* eagle_config.h: generated by eagle_tuner {__version__} (eagle-tuner firmware). Do not edit.",
        f" * The flight controller's own model (id {m.id}, {m.source}) and its power-up",
        f" * GainSet {gid} ({c.observer} observer), preset {cfg.initial.get('preset', '')!s}.",
        " * Included by eagle_fc.c only. */",
        "#ifndef EAGLE_CONFIG_H",
        "#define EAGLE_CONFIG_H",
        "",
        "#include <stdint.h>",
        "",
        f"#define EAGLE_CONFIG_FS_HZ {_num(m.fs)}",
        f"#define EAGLE_CONFIG_K_LIMIT {_num(cfg.k_limit)}",
        f"#define EAGLE_CONFIG_U_LIMIT {_num(cfg.u_limit)}",
        f"#define EAGLE_CONFIG_MODEL_TOL {_num(cfg.model_tol)}",
        f"#define EAGLE_CONFIG_POLICY_IN_FLIGHT {1 if cfg.policy == 'in_flight' else 0}",
        f"#define EAGLE_CONFIG_U_HOVER {_num(cfg.u_hover)}",
        f"#define EAGLE_CONFIG_GYRO_MAX {_num(cfg.gyro_max)}",
        f"#define EAGLE_CONFIG_INITIAL_OBSERVER {obs}",
        f"#define EAGLE_CONFIG_INITIAL_ALLOW_IN_FLIGHT {1 if c.allow_in_flight else 0}",
        f'#define EAGLE_CONFIG_INITIAL_ID "{gid}"',
        "",
        f"static const uint8_t eagle_config_zid[8] = {{{zid}}};",
        "",
    ]
    out = "\n".join(lines) + "\n"
    out += _array("double", "eagle_config_Ad", m.Ad) + _array("double", "eagle_config_Bd", m.Bd)
    out += _array("double", "eagle_config_Cd", m.Cd) + "\n"
    out += _array("double", "eagle_config_K", c.K) + _array("double", "eagle_config_L", c.L)
    out += _array("double", "eagle_config_u_max", c.u_max) + "\n"
    out += "/* motors 0 front-left, 1 rear-left, 2 rear-right, 3 front-right; columns u_x, u_y, u_z */\n"
    out += _array("double", "eagle_config_mix", MOTOR_MIX)
    return out + "\n#endif\n"
