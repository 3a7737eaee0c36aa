"""Key paths into a preset: ``motor.tau``, ``control.fs``, ``control.Q[0]``, ``observer.form``.

The one owner of the key syntax that ``--set`` (cli/_common.py), the page's fields (app/fields.py)
and auto-tune use, so a value read off the page can be typed on the command line unchanged.
Only the syntax lives here, below the modules that hold the values: `Parameters.section_field`
(core/params.py) and `Preset.get` / `Preset.with_value` (core/presets.py) parse with `parse_key`
and read or rebuild their own sections.

Grammar: ``section.name`` or ``section.name[i]``. Sections: ``airframe``, ``propeller``, ``motor``
(the fields of core.params, SI units), ``control`` (``fs`` in Hz; vectors ``Q`` (9,), ``R`` (3,),
``u_max`` (3,)) and ``observer`` (vectors ``process`` (3,), ``sensor`` (6,); ``form``). A vector
without an index takes a whole sequence, or one number for every entry.
"""

from __future__ import annotations

import re
from typing import Any

from .errors import ParameterError

__all__ = ["parse_key", "VECTORS", "PHYSICAL_SECTIONS"]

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
