"""The original EAGLE firmware's log record: its 208-byte layout and its JSON form ``eagle.eagle_log/1``.

The one owner of both: `RECORD_FIELDS` (52 four-byte words by the names of the format table),
`RECORD_DTYPE` to read them, and the JSON message an import writes for every record on
``<prefix>/<vehicle>/eagle_log`` (`EAGLE_LOG_SCHEMA`): its index ``record`` and every word by its
name, uint32 words as integers, float32 words as the exact float, a non-finite float as the string
"NaN", "Infinity" or "-Infinity". `encode` writes it (review/importer.py), `decode` reads it back
(review/flight.py, the motor commands and the firmware's rate estimate of an imported recording).

The encoder turns the records into text column-wise (numpy -> lists once, then one %-format per
record; a record with a non-finite word goes through json.dumps instead), which is most of the speed
of an import (benchmarks/bench_review.py).
"""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np

__all__ = ["SCHEMA", "RECORD_SIZE", "RECORD_FIELDS", "RECORD_DTYPE", "EAGLE_LOG_SCHEMA", "encode", "decode"]

SCHEMA = "eagle.eagle_log/1"
#: Bytes per record of the firmware's log (52 four-byte words).
RECORD_SIZE = 208
#: (name, type, words) in record order, by the names of the format table (f = float32, u = uint32).
RECORD_FIELDS: tuple[tuple[str, str, int], ...] = (
    ("mode", "u", 1),
    ("frametime", "f", 1),
    ("tuning", "f", 1),
    ("size", "u", 1),
    ("q_ref", "f", 4),
    ("q", "f", 4),
    ("w", "f", 3),
    ("u", "f", 3),
    ("q_hat", "f", 4),
    ("w_hat", "f", 3),
    ("n_hat", "f", 3),
    ("motors", "f", 4),
    ("h_ref", "f", 1),
    ("h", "f", 1),
    ("u_t", "f", 1),
    ("n_hat_alt", "f", 1),
    ("h_hat", "f", 1),
    ("v_hat", "f", 1),
    ("thrust", "f", 1),
    ("yaw_offset", "f", 1),
    ("rc", "f", 4),
    ("configuration", "u", 1),
    ("counters", "u", 7),
)
RECORD_DTYPE = np.dtype(
    [(name, f"<{kind}4", (n,)) if n > 1 else (name, f"<{kind}4") for name, kind, n in RECORD_FIELDS]
)
assert RECORD_DTYPE.itemsize == RECORD_SIZE


def _field_schema(kind: str, n: int) -> dict:
    one: dict = (
        {"type": "integer", "minimum": 0, "maximum": 2**32 - 1}
        if kind == "u"
        else {"type": ["number", "string"], "description": "float32; NaN/Infinity/-Infinity as strings"}
    )
    return one if n == 1 else {"type": "array", "items": one, "minItems": n, "maxItems": n}


EAGLE_LOG_SCHEMA = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": SCHEMA,
    "description": "one record of the original EAGLE firmware's 208-byte log, every word by its name",
    "type": "object",
    "properties": {
        "schema": {"const": SCHEMA},
        "record": {"type": "integer", "description": "0-based record index in the log"},
        **{name: _field_schema(kind, n) for name, kind, n in RECORD_FIELDS},
    },
    "required": ["schema", "record", *(name for name, _, _ in RECORD_FIELDS)],
}


def _columns(rec: np.ndarray) -> list[list]:
    """One Python list per word (52) of all records: float32 words as floats, uint32 as ints."""
    words = np.ascontiguousarray(rec).view(np.uint32).reshape(rec.size, 52)
    floats = words.view(np.float32).astype(np.float64)
    out = []
    w = 0
    for _name, kind, n in RECORD_FIELDS:
        for i in range(n):
            out.append(words[:, w + i].tolist() if kind == "u" else floats[:, w + i].tolist())
        w += n
    return out


def _log_template() -> str:
    parts = ['{"schema":"' + SCHEMA + '","record":%d']
    for name, kind, n in RECORD_FIELDS:
        one = "%d" if kind == "u" else "%r"
        parts.append(f',"{name}":' + (one if n == 1 else "[" + ",".join([one] * n) + "]"))
    return "".join(parts) + "}"


_LOG_TEMPLATE = _log_template()


def _json_float(x: float) -> float | str:
    if math.isfinite(x):
        return x
    return "NaN" if math.isnan(x) else ("Infinity" if x > 0 else "-Infinity")


def _log_json(k: int, row: tuple) -> bytes:
    """A record with a non-finite word, the slow and careful way (json.dumps, strings for non-finite)."""
    obj: dict = {"schema": SCHEMA, "record": k}
    w = 0
    for name, kind, n in RECORD_FIELDS:
        vals = [v if kind == "u" else _json_float(v) for v in row[w : w + n]]
        obj[name] = vals[0] if n == 1 else vals
        w += n
    return json.dumps(obj, separators=(",", ":"), allow_nan=False).encode()


def encode(rec: np.ndarray) -> list[bytes]:
    """The ``eagle.eagle_log/1`` message of every record, in order (module doc).

    Parameters
    ----------
    rec : numpy.ndarray
        Records of `RECORD_DTYPE`, shape (N,), valid or not (every word is kept as it is).

    Returns
    -------
    list of bytes
        N JSON objects: ``{"schema": "eagle.eagle_log/1", "record": k, "mode": ..., ...}``, the
        record index k from 0.
    """
    rows = list(zip(*_columns(rec)))
    words = np.ascontiguousarray(rec).view(np.uint32).reshape(rec.size, 52)
    float_words = [
        w for w, kind in enumerate(k for _, k, n in RECORD_FIELDS for _ in range(n)) if kind == "f"
    ]
    nonfinite = np.asarray(~np.isfinite(words.view(np.float32)[:, float_words]).all(axis=1), dtype=bool)
    bad = [bool(b) for b in nonfinite]
    return [
        _log_json(k, row) if bad[k] else (_LOG_TEMPLATE % (k, *row)).encode() for k, row in enumerate(rows)
    ]


_NON_FINITE = {"NaN": math.nan, "Infinity": math.inf, "-Infinity": -math.inf}


def _float(v: Any) -> Any:
    return _NON_FINITE.get(v, v) if isinstance(v, str) else v


def decode(payload: bytes | str) -> dict[str, Any]:
    """One ``eagle.eagle_log/1`` message back as a dict, non-finite float words as floats again.

    Parameters
    ----------
    payload : bytes or str
        One message as `encode` wrote it.

    Returns
    -------
    dict
        ``record`` and every word by its name (``"frametime"``: float, s; ``"motors"``: list of 4
        floats; ``"configuration"``: int); the strings "NaN", "Infinity", "-Infinity" of a float
        word as those floats. Fields the message lacks are absent.

    Raises
    ------
    ValueError
        If the payload is not JSON or not a JSON object.
    """
    obj = json.loads(payload)
    if not isinstance(obj, dict):
        raise ValueError(f"an eagle.eagle_log/1 message is a JSON object, not {type(obj).__name__}")
    for name, kind, _ in RECORD_FIELDS:
        if kind == "f" and name in obj:
            v = obj[name]
            obj[name] = [_float(x) for x in v] if isinstance(v, list) else _float(v)
    return obj
