"""JSON Schemas of the messages an MCAP recording carries (schema encoding ``jsonschema``).

Foxglove Studio and PlotJuggler need one per channel to plot fields by name; the link's recorder
and ``eagle-tuner import`` both register them. The telemetry schema, like the table of
docs/protocol.md (`telemetry_doc_table`; tests/test_protocol_table.py checks the doc against it),
is derived from the protocol's table of telemetry fields (`messages.TELEMETRY_FIELDS`).
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

from .messages import _GAINS_ID_MAX, COUNT_MAX, TELEMETRY, TELEMETRY_FIELDS, TelemetryField

__all__ = ["TELEMETRY_SCHEMA", "GAINS_SCHEMA", "telemetry_schema", "telemetry_doc_table"]

_VEC = lambda n: {"type": "array", "items": {"type": "number"}, "minItems": n, "maxItems": n}  # noqa: E731
_MATRIX = {"type": "array", "items": {"type": "array", "items": {"type": "number"}}}


def _description(r: TelemetryField) -> str:
    return f"{r.description}, {r.unit}" if r.unit else r.description


def telemetry_schema(table: Iterable[TelemetryField]) -> dict[str, Any]:
    """The JSON Schema of ``eagle.telemetry/1`` as recorded (the vehicle's fields and ``recv``)."""
    rows = tuple(table)
    props: dict[str, Any] = {"schema": {"const": TELEMETRY}}
    for r in rows:
        p: dict[str, Any] = _VEC(r.length) if r.type == "array" else {"type": r.type}
        if r.bounds is not None:
            p["minimum"], p["maximum"] = r.bounds
        if r.pattern is not None:
            p["pattern"] = r.pattern.pattern
        p["description"] = _description(r)
        props[r.name] = p
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": TELEMETRY,
        "type": "object",
        "properties": props,
        "required": ["schema", *(r.name for r in rows if r.presence == "required")],
    }


def _bounds(r: TelemetryField) -> str:
    if r.bounds is None:
        return "finite" if r.type in ("number", "array") else ""
    lo, hi = (f"{b:g}".replace("e+", "e") for b in r.bounds)
    if r.type == "integer" and r.bounds[1] == COUNT_MAX:
        return f"[{lo}, 2^63)"
    return f"[{lo}, {hi}]"


def _type(r: TelemetryField) -> str:
    if r.type == "array":
        return f"{r.length} numbers"
    if r.pattern is not None:
        return f"string `{r.pattern.pattern}`"
    if r.type == "string":
        return f"printable string, <= {_GAINS_ID_MAX} characters"
    return r.type


def telemetry_doc_table(table: Iterable[TelemetryField]) -> list[str]:
    """The Markdown table of docs/protocol.md's Telemetry section, one line per row."""
    lines = ["| field | type | unit | bounds | presence | meaning |", "|---|---|---|---|---|---|"]
    for r in table:
        lines.append(
            f"| `{r.name}` | {_type(r)} | {r.unit or '-'} | {_bounds(r) or '-'} | {r.presence} | {r.description} |"
        )
    return lines


TELEMETRY_SCHEMA = telemetry_schema(TELEMETRY_FIELDS)

GAINS_SCHEMA = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "eagle.gains/1",
    "type": "object",
    "properties": {
        "schema": {"const": "eagle.gains/1"},
        "id": {"type": "string"},
        "fs": {"type": "number"},
        "Ad": _MATRIX,
        "Bd": _MATRIX,
        "Cd": _MATRIX,
        "K": _MATRIX,
        "L": _MATRIX,
        "observer": {"enum": ["predictor", "current"]},
        "u_max": _VEC(3),
        "allow_in_flight": {"type": "boolean"},
    },
    "required": ["schema", "id", "fs", "Ad", "Bd", "Cd", "K", "L", "observer", "u_max"],
}
