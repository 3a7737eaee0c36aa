"""The tunable fields of a design, one table: key, label, unit, group, scale and the range offered.

What a user tunes on the page (app/fields.py builds its fields from this table) and by key path
on the command line (core/keypath.py's syntax: ``motor.tau``, ``control.Q[0]``). The physical
parameters' labels, units and ranges are core/params.py's field metadata (`field_info`: the unit
and the valid range the core checks, the short label and the range a UI offers); the weights',
variances' and sampling entries' are stated here, by core/model.py's names of the states, inputs
and outputs. Pure data: no UI, no I/O.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from .model import INPUT_NAMES, OUTPUT_NAMES, STATE_LABELS
from .params import field_info

__all__ = ["Tunable", "TUNABLES", "GROUPS", "Group", "Scale", "PHYSICAL_KEYS"]

Group = Literal["weights", "observer", "airframe", "motor", "propeller", "sampling"]
Scale = Literal["log", "linear"]
GROUPS: tuple[Group, ...] = ("weights", "observer", "airframe", "motor", "propeller", "sampling")


@dataclass(frozen=True)
class Tunable:
    """One tunable field. ``lo``, ``hi``, ``step``: the range offered (a slider's; log: of the
    log10 value), which is also the range a typed value must be in; the core checks its own
    limits after (`field_info`'s range)."""

    key: str
    label: str  #: the short name, without the unit ("mass", "Q q1 roll")
    unit: str  #: "" when dimensionless
    group: Group
    scale: Scale
    lo: float
    hi: float
    step: float
    zero_ok: bool = False  #: a log field that also takes 0 (a state with no weight, a noiseless input)


#: The physical parameters a user tunes, in the page's order (each one's row is its metadata).
PHYSICAL_KEYS = (
    "airframe.mass",
    "airframe.arm_length",
    "airframe.Ixx",
    "airframe.Iyy",
    "airframe.Izz",
    "motor.Kv",
    "motor.tau",
    "motor.V_max",
    "motor.V_min",
    "propeller.CT",
    "propeller.CP",
    "propeller.diameter",
    "propeller.mass",
)


def _physical(key: str) -> Tunable:
    section, name = key.split(".")
    meta = field_info(section, name)
    lo, hi, step = meta["tune"]
    unit = "" if meta["unit"] == "-" else meta["unit"]
    group: Group = section  # type: ignore[assignment]  # a physical section is a group
    return Tunable(key, meta["label"], unit, group, "linear", lo, hi, step)


def _table() -> tuple[Tunable, ...]:
    out = [
        Tunable(
            f"control.Q[{i}]",
            f"Q {s}",
            "",
            "weights",
            "log",
            *((-12.0, 6.0) if i >= 6 else (-6.0, 6.0)),
            0.01,
            True,
        )
        for i, s in enumerate(STATE_LABELS)
    ]
    out += [
        Tunable(f"control.R[{i}]", f"R {u}", "", "weights", "log", -4.0, 6.0, 0.01)
        for i, u in enumerate(INPUT_NAMES)
    ]
    out += [
        Tunable(f"observer.process[{i}]", f"process var {u}", "", "observer", "log", -12.0, 2.0, 0.01, True)
        for i, u in enumerate(INPUT_NAMES)
    ]
    out += [
        Tunable(
            f"observer.sensor[{i}]",
            f"sensor var {y}",
            "rad^2/s^2" if y.startswith("w") else "",
            "observer",
            "log",
            -12.0,
            2.0,
            0.01,
        )
        for i, y in enumerate(OUTPUT_NAMES)
    ]
    out += [_physical(k) for k in PHYSICAL_KEYS]
    out.append(Tunable("control.fs", "fs", "Hz", "sampling", "linear", 10.0, 2000.0, 1.0))
    out += [
        Tunable(f"control.u_max[{i}]", f"u_max {u}", "", "sampling", "linear", 0.01, 1.0, 0.01)
        for i, u in enumerate(INPUT_NAMES)
    ]
    return tuple(out)


TUNABLES = _table()
