"""The one shape of a refused input: the field, the value and what was expected.

`FieldError` is the base of every error that names a bad input of the user, a file or the network
(core.params, core.design, core.presets, protocol.messages, sim, fit, review, link, firmware, the
app's kick and step): each subclass also keeps its built-in (``class DesignError(FieldError,
ValueError)``), so ``except ValueError`` still catches it. The message is written here once,
``"<field> = <value>: expected <expected>"``; a subclass only says how its value is shown (`_show`:
`repr`, or `shown` for values from files and the network, which may be huge or unprintable) and any
words after the value (`after_value`).

`ParameterError` lives here rather than in core/params.py because the key syntax
(core/keypath.py), which core/params.py and core/presets.py both build on, raises it too;
``core.params.ParameterError`` is the same class.

This module imports nothing (not even numpy), so the lightest module may raise these errors.
"""

from __future__ import annotations

import sys
from typing import Any, ClassVar

__all__ = ["FieldError", "ParameterError", "shown", "cut"]


def cut(text: str, limit: int) -> str:
    """`text`, or its first ``limit - 3`` characters and ``...`` when it is longer than `limit`.

    Parameters
    ----------
    text : str
        The text to bound.
    limit : int
        The most characters returned (at least 3).

    Returns
    -------
    str
        At most `limit` characters.
    """
    return text if len(text) <= limit else text[: limit - 3] + "..."


def shown(value: Any, limit: int = 80, *, most: int = 8, noun: str = "", arrays: bool = False) -> str:
    """A short ASCII repr of a value that cannot itself fail, for an error message.

    Values from files and the network may be 10 MB lists, 5000-digit integers (``str`` refuses
    them), deep nests or lone surrogates: none of them is echoed whole.

    Parameters
    ----------
    value : object
        The refused value.
    limit : int, optional
        The most characters of the result (default 80).
    most : int, optional
        A list, tuple or dict with more entries than this is shown by its type and size only
        (default 8).
    noun : str, optional
        Words after the count of such a collection, e.g. ``" entries"`` (default none).
    arrays : bool, optional
        Show a numpy array of at most `most` entries as its list and a larger one by its shape
        (default False: ``ascii`` of the array, as for any other value).

    Returns
    -------
    str
        ``ascii(value)`` bounded to `limit`, or
        ``"<list of 12>"``, ``"<array of shape [3, 4]>"``, ``"<int>"`` when it cannot be printed.
    """
    if isinstance(value, (list, tuple, dict)) and len(value) > most:
        return f"<{type(value).__name__} of {len(value)}{noun}>"
    np = sys.modules.get("numpy")  # an array exists only once numpy is loaded: no import here
    if arrays and np is not None and isinstance(value, np.ndarray):
        if value.size > most:
            return f"<array of shape {list(value.shape)}>"
        value = value.tolist()
    try:
        text = ascii(value)
    except (ValueError, RecursionError):  # int -> str beyond 4300 digits, nesting
        text = f"<{type(value).__name__}>"
    return cut(text, limit)


class FieldError(Exception):
    """A refused input: carries the field, the value and what was expected (module doc).

    Parameters
    ----------
    field : str
        Which input, as the user would name it (``"motor.tau"``, ``"gainset.K[2][0]"``).
    value : object
        What was given (kept whole in `.value`; the message shows it bounded, see `_show`).
    expected : str
        What would have been accepted (``"a number in (0, 1] s"``).
    """

    #: words between the value and ``: expected``, e.g. ``" refused"``
    after_value: ClassVar[str] = ""

    @staticmethod
    def _show(value: Any) -> str:
        """How the message writes the value: ``repr``; a subclass whose values come from files or
        the network sets ``_show = staticmethod(shown)`` (bounded, cannot fail).

        Parameters
        ----------
        value : object
            The refused value.

        Returns
        -------
        str
            Its text in the message.
        """
        return repr(value)

    def __init__(self, field: str, value: Any, expected: str):
        self.field = field
        self.value = value
        self.expected = expected
        super().__init__(self._message())

    def _where(self) -> str:
        """Text before the field (e.g. a file's path and ``": "``); none by default."""
        return ""

    def _expected_text(self) -> str:
        """The `expected` part as the message writes it; whole by default."""
        return f"{self.expected}"

    def _message(self) -> str:
        value = self._show(self.value)
        return f"{self._where()}{self.field} = {value}{self.after_value}: expected {self._expected_text()}"


class ParameterError(FieldError, ValueError):
    """A parameter is outside its physical range; carries the field, the value and what was expected."""
