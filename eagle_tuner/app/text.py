"""Text from the network, made fit for the page: one helper for every place the page shows it.

A vehicle (or anyone who can publish on the link) chooses the strings the page shows: vehicle
names, GainSet ``author``/``preset``/``id``, reject codes and reasons, telemetry ``vehicle`` and
``gains_id``, info fields. A lone surrogate (``"\\ud800"``, valid JSON) in one of
them made viser's msgpack encoder raise and every tab was disconnected. `clean` makes any such
value safe before it reaches a GUI call:

- lone surrogates (U+D800..U+DFFF) become U+FFFD; JSON's escaped surrogate *pairs* were already
  joined into one character by the decoder and are kept;
- control characters (C0, DEL, C1) and the bidirectional overrides that can make text read
  backwards are removed (a newline would also break the markdown the text is put in);
- an HTML tag opening ``<x``, ``</``, ``<!``, ``<?`` gets ``‹`` instead of ``<``: viser renders
  markdown's raw HTML unsanitised, so a name like ``<style>...`` would restyle the page;
  ``<=`` and ``a < b`` are left alone;
- at most `MAX_CHARS` characters (an ellipsis marks the cut).

`clean_obj` applies it to every string inside dicts, lists, tuples, frozen dataclasses and an
exception's ``code``/``reason``, returning the same object when nothing needed changing (no copy
for the 238 Hz telemetry in the usual case).
"""

from __future__ import annotations

import dataclasses
import re
from typing import Any, TypeVar

__all__ = ["clean", "clean_obj", "is_clean", "MAX_CHARS"]

#: Longest network string shown: ids are 16-64 characters, reasons a line; a 10 MB "reason" is not.
MAX_CHARS = 240

_SURROGATE = re.compile("[\ud800-\udfff]")
_CONTROL = re.compile("[\x00-\x1f\x7f-\x9f\u202a-\u202e\u2066-\u2069]")
_TAG = re.compile(r"<(?=[A-Za-z/!?])")
T = TypeVar("T")


def clean(value: Any, limit: int = MAX_CHARS) -> str:
    """`value` as a string the page can show (see the module doc); non-strings via str()."""
    s = value if isinstance(value, str) else str(value)
    if len(s) > 4 * limit:  # do not scan megabytes to throw them away
        s = s[: 4 * limit]
    if not s.isascii():
        s = _SURROGATE.sub("\ufffd", s)
    s = _CONTROL.sub(" ", s) if _CONTROL.search(s) else s
    s = _TAG.sub("\u2039", s)
    if len(s) > limit:
        s = s[: limit - 1] + "…"
    return s


def is_clean(value: str, limit: int = MAX_CHARS) -> bool:
    return clean(value, limit) == value


def clean_obj(obj: T, depth: int = 0) -> T:
    """`obj` with every string in it cleaned; the very same object when none changed."""
    if isinstance(obj, str):
        return clean(obj)  # type: ignore[return-value]  # obj is a str, so str is T: mypy does not narrow a TypeVar
    if depth > 8 or obj is None or isinstance(obj, (int, float, bool, bytes)):
        return obj
    if isinstance(obj, dict):
        out = {clean(k) if isinstance(k, str) else k: clean_obj(v, depth + 1) for k, v in obj.items()}
        same = len(out) == len(obj) and all(k in out and out[k] is v for k, v in obj.items())
        return obj if same else out  # type: ignore[return-value]  # a dict for a dict T: mypy does not narrow a TypeVar
    if isinstance(obj, (list, tuple)):
        items = [clean_obj(v, depth + 1) for v in obj]
        if all(a is b for a, b in zip(items, obj)):
            return obj
        if isinstance(obj, list):
            return items  # type: ignore[return-value]  # a list for a list T: mypy does not narrow a TypeVar
        return type(obj)(*items) if hasattr(obj, "_fields") else tuple(items)  # type: ignore[return-value]  # obj's own (named)tuple type: mypy does not narrow T
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        changes = {}
        for f in dataclasses.fields(obj):
            if not f.init:
                continue
            v = getattr(obj, f.name)
            c = clean_obj(v, depth + 1)
            if c is not v:
                changes[f.name] = c
        return dataclasses.replace(obj, **changes) if changes else obj
    if isinstance(obj, BaseException):
        for name in ("code", "reason"):
            v = getattr(obj, name, None)
            if isinstance(v, str):
                try:
                    setattr(obj, name, clean(v))
                except AttributeError:
                    pass
        if obj.args and any(isinstance(a, str) for a in obj.args):
            obj.args = tuple(clean(a) if isinstance(a, str) else a for a in obj.args)
        return obj
    return obj
