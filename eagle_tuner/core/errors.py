"""The core's errors that sit below every other core module.

`ParameterError` lives here rather than in core/params.py because the key syntax
(core/keypath.py), which core/params.py and core/presets.py both build on, raises it too;
``core.params.ParameterError`` is the same class.
"""

from __future__ import annotations

from typing import Any

__all__ = ["ParameterError"]


class ParameterError(ValueError):
    """A parameter is outside its physical range; carries the field, the value and what was expected."""

    def __init__(self, field: str, value: Any, expected: str):
        self.field = field
        self.value = value
        self.expected = expected
        super().__init__(f"{field} = {value!r}: expected {expected}")
