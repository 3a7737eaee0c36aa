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
    """(section, name, index or None) of a key; ParameterError naming the key if it is not one.

    Parameters
    ----------
    key : str
        A key path, e.g. ``"motor.tau"``, ``"control.fs"``, ``"control.Q[0]"`` or
        ``"observer.form"``; surrounding whitespace is ignored. Anything else (not a string
        included) is refused.
    value : object, optional
        The value meant for the key; only echoed in the error, so a refused ``--set KEY=VALUE``
        names both.

    Returns
    -------
    tuple of (str, str, int or None)
        The section (``"airframe"``, ``"propeller"``, ``"motor"``, ``"control"`` or
        ``"observer"``), the field name and the vector index: ``("control", "Q", 0)`` for
        ``"control.Q[0]"``, ``("motor", "tau", None)`` for ``"motor.tau"``.

    Raises
    ------
    ParameterError
        (field, value, expected) if the key is not ``section.name`` or ``section.name[i]``, the
        section is unknown, a control/observer name is unknown, a scalar or physical field has
        an index, or the index is outside the vector (0..8 for ``control.Q``). Physical field
        names (``motor.tau``) are checked by `get_value` / `with_value`, not here.
    """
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
    """The value at `key`: a float, a string (observer.form) or, for a whole vector, a float array.

    Parameters
    ----------
    preset : Preset
        The preset to read (core/presets.py); not changed.
    key : str
        A key path as for `parse_key`: ``"motor.tau"``, ``"airframe.mass"``, ``"control.Q[0]"``,
        ``"control.u_max"``, ``"observer.form"``.

    Returns
    -------
    float, int, str, numpy.ndarray or None
        A physical field as a float in its SI unit (``"motor.tau"``: 0.035 s, ``"airframe.mass"``
        in kg), or None for a modelled inertia (``"propeller.inertia"``, ``"motor.rotor_inertia"``
        left to the thin-rod / thin-ring model) and the int ``airframe.motors``; ``control.fs``
        in Hz; one vector entry as a float (``"control.Q[0]"``); a whole vector as a new float
        array (``"control.Q"``: (9,), ``"control.u_max"``: (3,) fractions of full throttle;
        ``"observer.sensor"``: (6,) variances in rad^2 and (rad/s)^2); ``observer.form`` as
        ``"predictor"`` or ``"current"``.

    Raises
    ------
    ParameterError
        (field, value, expected) if `key` is not a key path (`parse_key`) or names no field of
        its physical section.
    """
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
    """The preset with one key changed; validated by the core (ParameterError / DesignError).

    Parameters
    ----------
    preset : Preset
        The preset to start from; not changed.
    key : str
        A key path as for `parse_key`: ``"motor.tau"``, ``"control.fs"``, ``"control.Q[0]"``,
        ``"control.R"`` (a whole vector), ``"observer.form"``.
    value : object
        The new value in the field's unit: SI for the physical sections (``motor.tau`` in s,
        ``airframe.mass`` in kg), Hz for ``control.fs``, fractions of full throttle for
        ``control.u_max``; a number for one vector entry; for a whole vector either one number
        (every entry) or a sequence of its length (``control.Q``: 9, ``control.R``: 3);
        ``"predictor"`` or ``"current"`` for ``observer.form``.

    Returns
    -------
    Preset
        A copy with the one value changed and the section rebuilt (and so validated); the
        metadata is kept.

    Raises
    ------
    ParameterError
        (field, value, expected) if `key` is not a key path, a physical field is unknown or out
        of its range, or a vector value is not a number or has the wrong length.
    DesignError
        (field, value, expected) if the control or observer section refuses the value (e.g.
        ``control.fs`` outside [1, 10000] Hz, a negative weight, an unknown ``observer.form``).
    """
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
