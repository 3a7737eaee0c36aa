"""Key paths into a preset: ``motor.tau``, ``control.fs``, ``control.Q[0]``, ``observer.form``.

The one owner of the key syntax that ``--set`` (cli/_common.py), the page's fields (app/fields.py)
and auto-tune use, so a value read off the page can be typed on the command line unchanged.
`Preset.get` and `Preset.with_value` (core/presets.py) call these functions.

Grammar: ``section.name`` or ``section.name[i]``. Sections: ``airframe``, ``propeller``, ``motor``
(the fields of core.params, SI units), ``control`` (``fs`` in Hz; vectors ``Q`` (9,), ``R`` (3,),
``u_max`` (3,)) and ``observer`` (vectors ``process`` (3,), ``sensor`` (6,); ``form``). A vector
without an index takes a whole sequence, or one number for every entry.
"""

from __future__ import annotations

import dataclasses
import re
from typing import TYPE_CHECKING, Any

import numpy as np

from .design import ControlSpec, ObserverSpec, Weights
from .params import ParameterError

if TYPE_CHECKING:
    from .presets import Preset

__all__ = ["parse_key", "get_value", "with_value", "VECTORS", "PHYSICAL_SECTIONS"]

_KEY = re.compile(r"^(\w+)\.(\w+)(?:\[(\d+)\])?$")
PHYSICAL_SECTIONS = ("airframe", "propeller", "motor")
#: Vector fields per section and their lengths.
VECTORS = {"control": {"Q": 9, "R": 3, "u_max": 3}, "observer": {"process": 3, "sensor": 6}}
_SCALARS = {"control": ("fs",), "observer": ("form",)}


def parse_key(key: Any, value: Any = None) -> tuple[str, str, int | None]:
    """(section, name, index or None) of a key; ParameterError naming the key if it is not one."""
    m = _KEY.match(key.strip()) if isinstance(key, str) else None
    if not m:
        raise ParameterError(str(key), value, "a key SECTION.NAME or SECTION.NAME[i], e.g. control.Q[0]")
    section, name, index = m.group(1), m.group(2), m.group(3)
    i = int(index) if index is not None else None
    if section in PHYSICAL_SECTIONS:
        if i is not None:
            raise ParameterError(key, value, f"{section}.{name} without an index (not a vector)")
        return section, name, None
    if section not in VECTORS:
        raise ParameterError(key, value, "a section among airframe, propeller, motor, control, observer")
    names = tuple(VECTORS[section]) + _SCALARS[section]
    if name not in names:
        raise ParameterError(key, value, f"one of {section}.{{{', '.join(names)}}}")
    if name in _SCALARS[section]:
        if i is not None:
            raise ParameterError(key, value, f"{section}.{name} without an index (not a vector)")
    elif i is not None and not i < VECTORS[section][name]:
        n = VECTORS[section][name]
        raise ParameterError(key, value, f"an index of {section}.{name} in 0..{n - 1}")
    return section, name, i


def _vectors(preset: Preset, section: str) -> dict[str, Any]:
    if section == "control":
        c = preset.control
        return {"Q": c.weights.Q, "R": c.weights.R, "u_max": c.u_max, "fs": c.fs}
    o = preset.observer
    return {"process": o.process, "sensor": o.sensor, "form": o.form}


def get_value(preset: Preset, key: str) -> Any:
    """The value at `key`: a float, a string (observer.form) or, for a whole vector, a float array."""
    section, name, i = parse_key(key)
    if section in PHYSICAL_SECTIONS:
        sub = getattr(preset.params, section)
        if name not in {f.name for f in dataclasses.fields(sub)}:
            names = ", ".join(sorted(f.name for f in dataclasses.fields(sub)))
            raise ParameterError(key, None, f"one of {section}.{{{names}}}")
        v = getattr(sub, name)
        return v if v is None or name == "motors" else float(v)  # None: a modelled inertia
    v = _vectors(preset, section)[name]
    if i is not None:
        return float(v[i])
    return np.array(v, dtype=float) if isinstance(v, np.ndarray) else v


def with_value(preset: Preset, key: str, value: Any) -> Preset:
    """The preset with one key changed; validated by the core (ParameterError / DesignError)."""
    section, name, i = parse_key(key, value)
    if section in PHYSICAL_SECTIONS:
        return dataclasses.replace(preset, params=preset.params.replace(key, value))
    cur = dict(_vectors(preset, section))
    if name in VECTORS[section]:
        vec = np.array(cur[name], dtype=float)
        if i is not None:
            vec[i] = _number(key, value)
        else:
            vec = _whole(key, value, vec.size)
        cur[name] = vec
    else:
        cur[name] = value
    if section == "control":
        spec = ControlSpec(fs=cur["fs"], weights=Weights(cur["Q"], cur["R"]), u_max=cur["u_max"])
        return dataclasses.replace(preset, control=spec)
    ospec = ObserverSpec(process=cur["process"], sensor=cur["sensor"], form=cur["form"])
    return dataclasses.replace(preset, observer=ospec)


def _number(key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ParameterError(key, value, "a number")
    return float(value)


def _whole(key: str, value: Any, n: int) -> np.ndarray:
    if isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool):
        return np.full(n, float(value))
    try:
        arr = np.array([_number(key, v) for v in value], dtype=float)
    except TypeError:
        raise ParameterError(key, value, f"a number or {n} numbers") from None
    if arr.size != n:
        raise ParameterError(key, value, f"1 or {n} numbers, got {arr.size}")
    return arr
