"""protocol.messages: one table of telemetry fields, from which the rest is derived.

The table is `Telemetry`'s fields (`TELEMETRY_FIELDS`). The codec (message builder, rules, compiled
fast path, bulk template), the recording's JSON Schema, the doc's table, the recording reader's
column types and what a vehicle node forwards of its airframe's sample all come from it, so adding
a field is one line there: the extended-table test below builds all of it from one added line.
"""

import dataclasses
import json
import re
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from eagle_tuner.link.airframe import AirframeSample
from eagle_tuner.protocol import recording
from eagle_tuner.protocol.messages import (
    TELEMETRY_FIELDS,
    TELEMETRY_TEMPLATE,
    TELEMETRY_VECTORS,
    MessageError,
    Telemetry,
    TelemetryCodec,
    _meta,
    parse_telemetry,
    telemetry_bytes,
    telemetry_message,
    telemetry_table,
    telemetry_texts,
)
from eagle_tuner.protocol.schemas import TELEMETRY_SCHEMA, telemetry_doc_table, telemetry_schema

DOC = Path(__file__).resolve().parents[1] / "docs" / "protocol.md"

SAMPLE = dict(
    vehicle="hop-1",
    seq=7,
    t=0.125,
    q=(0.9998, 0.0175, -0.0087, 0.0044),
    w=(0.1, -0.2, 0.3),
    n_hat=(1.5, -2.5, 0.25),
    u=(0.01, -0.02, 0.03),
    q_ref=(1.0, 0.0, 0.0, 0.0),
    gains_id="firmware-3",
    armed=True,
    thrust=0.55,
)


@dataclass(frozen=True)
class WithBattery(Telemetry):
    """The protocol's table plus one extension field: the one line a new field costs."""

    battery_v: float | None = field(
        default=None, metadata=_meta("battery voltage", unit="V", bounds=(0.0, 60.0))
    )


def test_the_docs_table_is_the_code_table():
    lines = DOC.read_text().splitlines()
    want = telemetry_doc_table(TELEMETRY_FIELDS)
    at = [i for i, line in enumerate(lines) if line == want[0]]
    assert len(at) == 1, "docs/protocol.md: expected one table of telemetry fields, headed:\n" + want[0]
    got = lines[at[0] : at[0] + len(want) + 1]
    assert got[: len(want)] == want, (
        "docs/protocol.md's table of telemetry fields should read:\n" + "\n".join(want)
    )
    assert not got[len(want)].startswith("|"), "docs/protocol.md's table has a row the code's table has not"


def test_the_table_rows_come_from_telemetrys_fields():
    assert [r.name for r in TELEMETRY_FIELDS] == [f.name for f in dataclasses.fields(Telemetry)]
    rows = {r.name: r for r in TELEMETRY_FIELDS}
    assert (rows["q"].type, rows["q"].length, rows["w"].unit) == ("array", 4, "rad/s")
    assert rows["stamp"].presence == "extension" and rows["recv"].presence == "recording"
    assert TELEMETRY_VECTORS == {"q": 4, "w": 3, "n_hat": 3, "u": 3, "q_ref": 4}
    # the recording's schema: every row, its bounds and units, the required ones required
    assert set(TELEMETRY_SCHEMA["properties"]) == {"schema", *rows}
    assert TELEMETRY_SCHEMA["required"] == [
        "schema",
        *(r.name for r in TELEMETRY_FIELDS if r.presence == "required"),
    ]
    assert TELEMETRY_SCHEMA["properties"]["t"]["maximum"] == rows["t"].bounds[1]
    assert TELEMETRY_SCHEMA["properties"]["w"]["description"].endswith("rad/s")
    # the reader's column types
    assert recording._DTYPES["seq"] is recording.np.int64 and recording._DTYPES["armed"] is bool


def test_a_field_without_a_row_or_an_extension_with_a_default_is_refused():
    @dataclass(frozen=True)
    class NoRow(Telemetry):
        battery_v: float | None = None

    with pytest.raises(TypeError, match="NoRow.battery_v"):
        telemetry_table(NoRow)

    @dataclass(frozen=True)
    class NotOptional(Telemetry):
        battery_v: float = field(default=12.0, metadata=_meta("battery voltage", unit="V"))

    with pytest.raises(TypeError, match="optional"):
        telemetry_table(NotOptional)


def test_one_added_line_extends_the_codec_the_schema_and_the_docs_table():
    codec = TelemetryCodec(WithBattery)
    row = codec.fields[-1]
    assert (row.name, row.type, row.unit, row.bounds, row.presence) == (
        "battery_v",
        "number",
        "V",
        (0.0, 60.0),
        "extension",
    )
    # message: the new field written when given, left out when not; the protocol's own codec unchanged
    msg = codec.message(**SAMPLE, battery_v=11.1)
    assert msg["battery_v"] == 11.1 and "battery_v" not in codec.message(**SAMPLE)
    assert {k: v for k, v in msg.items() if k != "battery_v"} == telemetry_message(**SAMPLE)
    with pytest.raises(TypeError):
        telemetry_message(**SAMPLE, battery_v=11.1)
    raw = json.dumps(msg, separators=(",", ":")).encode()
    # parse: the compiled fast path takes it, and gives what the rules give
    fast = codec.fast(raw, 2.0)
    assert isinstance(fast, WithBattery) and fast.battery_v == 11.1 and fast.recv == 2.0
    assert fast == codec.by_rules(raw, 2.0) == codec.parse(raw, recv=2.0)
    assert codec.parse(telemetry_bytes(**SAMPLE)).battery_v is None
    # its bounds: out of them the fast path declines and the rule names the field
    for bad in (61.0, -1.0, "12", True):
        payload = json.dumps({**msg, "battery_v": bad}).encode()
        assert codec.fast(payload, 0.0) is None
        with pytest.raises(MessageError) as e:
            codec.parse(payload)
        assert e.value.field == "battery_v"
    # the protocol's parser does not know it (an unknown field: the rules ignore it, as before)
    assert not hasattr(parse_telemetry(raw), "battery_v")
    # the JSON schema and the doc's table gain it
    schema = telemetry_schema(codec.fields)
    assert schema["properties"]["battery_v"] == {
        "type": "number",
        "minimum": 0.0,
        "maximum": 60.0,
        "description": "battery voltage, V",
    }
    assert "battery_v" not in schema["required"]
    doc = telemetry_doc_table(codec.fields)
    assert doc[:-1] == telemetry_doc_table(TELEMETRY_FIELDS)
    assert doc[-1] == "| `battery_v` | number | V | [0, 60] | extension | battery voltage |"
    # the bulk writer: the template unchanged for the required fields, the column written when given
    assert codec.template == TELEMETRY_TEMPLATE
    cols = {k: [v, v] for k, v in SAMPLE.items()}
    texts = codec.texts({**cols, "battery_v": [11.1, 10.9]})
    assert [json.loads(t)["battery_v"] for t in texts] == [11.1, 10.9]
    assert [json.loads(t) for t in codec.texts(cols)] == [telemetry_message(**SAMPLE)] * 2


def test_the_bulk_writer_writes_what_the_message_builder_writes():
    cols = {k: [v] for k, v in SAMPLE.items()}
    cols["stamp"] = [1.7e9]
    (text,) = telemetry_texts(cols)
    assert json.loads(text) == telemetry_message(**SAMPLE, stamp=1.7e9)
    assert parse_telemetry(text.encode()) == parse_telemetry(telemetry_bytes(**SAMPLE, stamp=1.7e9))
    with pytest.raises(ValueError, match="thrust"):
        telemetry_texts({k: v for k, v in cols.items() if k != "thrust"})
    with pytest.raises(ValueError, match="battery_v"):
        telemetry_texts({**cols, "battery_v": [11.1]})


_KINDS = {"array": tuple, "number": float, "integer": int, "boolean": bool, "string": str}


def test_the_airframe_sample_is_made_of_telemetry_fields_and_the_node_forwards_them_all():
    from eagle_tuner.link import vehicle

    rows = {r.name: r for r in TELEMETRY_FIELDS}
    hints = {f.name: f.type for f in dataclasses.fields(AirframeSample)}
    for name, hint in hints.items():
        assert name in rows, f"AirframeSample.{name} is no telemetry field"
        py = _KINDS[rows[name].type].__name__
        assert re.match(rf"^{py}\b", str(hint)), (name, hint, rows[name].type)
    # everything a vehicle sends that the node does not set itself comes from the airframe
    sent = {r.name for r in TELEMETRY_FIELDS if r.presence != "recording"}
    assert sent - set(hints) == {"vehicle", "stamp"}
    assert set(vehicle._FORWARDED) == set(hints) - {"seq"}
