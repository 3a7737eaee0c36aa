"""JSON Schemas of the messages an MCAP recording carries (schema encoding ``jsonschema``).

Foxglove Studio and PlotJuggler need one per channel to plot fields by name; the link's recorder
and ``eagle-tuner import`` both register them. Field names and units follow docs/protocol.md and
`messages.TELEMETRY_VECTORS` (tests/test_protocol.py checks they agree).
"""

from __future__ import annotations

from .messages import T_RANGE, TELEMETRY, TELEMETRY_VECTORS

__all__ = ["TELEMETRY_SCHEMA", "GAINS_SCHEMA"]

_VEC = lambda n: {"type": "array", "items": {"type": "number"}, "minItems": n, "maxItems": n}  # noqa: E731
_MATRIX = {"type": "array", "items": {"type": "array", "items": {"type": "number"}}}

TELEMETRY_SCHEMA = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": TELEMETRY,
    "type": "object",
    "properties": {
        "schema": {"const": TELEMETRY},
        "vehicle": {"type": "string"},
        "seq": {"type": "integer"},
        "t": {
            "type": "number",
            "minimum": T_RANGE[0],
            "maximum": T_RANGE[1],
            "description": "vehicle clock, s",
        },
        "q": {**_VEC(TELEMETRY_VECTORS["q"]), "description": "attitude quaternion (w, x, y, z)"},
        "w": {**_VEC(TELEMETRY_VECTORS["w"]), "description": "body rates, rad/s"},
        "n_hat": {**_VEC(TELEMETRY_VECTORS["n_hat"]), "description": "estimated motor-speed deviations, rps"},
        "u": {**_VEC(TELEMETRY_VECTORS["u"]), "description": "command after saturation"},
        "q_ref": {**_VEC(TELEMETRY_VECTORS["q_ref"]), "description": "reference quaternion (w, x, y, z)"},
        "gains_id": {"type": "string"},
        "armed": {"type": "boolean"},
        "thrust": {"type": "number"},
        "stamp": {"type": "number", "description": "vehicle Unix time at publication, s"},
        "recv": {"type": "number", "description": "tuner Unix time at reception, s"},
        "missed": {"type": "integer"},
        "saturated": {"type": "boolean"},
    },
    "required": [
        "schema",
        "vehicle",
        "seq",
        "t",
        "q",
        "w",
        "n_hat",
        "u",
        "q_ref",
        "gains_id",
        "armed",
        "thrust",
    ],
}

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
