"""protocol/: one encoder and one set of decoding rules for eagle.telemetry/1."""

import dataclasses
import json
import subprocess
import sys

import pytest
from mcap.writer import CompressionType, Writer

from eagle_tuner import fit, review
from eagle_tuner.protocol import (
    TELEMETRY_SCHEMA,
    TELEMETRY_TEMPLATE,
    TELEMETRY_VECTORS,
    Keys,
    MessageError,
    Telemetry,
    parse_telemetry,
    telemetry_bytes,
    telemetry_fields,
    telemetry_message,
)
from eagle_tuner.protocol.messages import encode
from eagle_tuner.protocol.recording import NOT_UNIT_REASON, read_telemetry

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


def test_the_fast_template_writes_what_telemetry_message_writes():
    s = SAMPLE
    text = TELEMETRY_TEMPLATE % (
        json.dumps(s["vehicle"]),
        s["seq"],
        s["t"],
        *s["q"],
        *s["w"],
        *s["n_hat"],
        *s["u"],
        *s["q_ref"],
        json.dumps(s["gains_id"]),
        "true",
        s["thrust"],
    )
    assert json.loads(text) == telemetry_message(**s)
    assert parse_telemetry(text.encode()) == parse_telemetry(telemetry_bytes(**s))


def test_a_sample_round_trips_and_the_recorded_form_adds_recv_only():
    tm = parse_telemetry(telemetry_bytes(**SAMPLE, stamp=1.7e9, missed=2, saturated=False), recv=1.7e9 + 0.01)
    assert isinstance(tm, Telemetry)
    msg = tm.message()
    assert msg["recv"] == pytest.approx(1.7e9 + 0.01) and set(msg) - set(tm.message(recv=False)) == {"recv"}
    assert parse_telemetry(json.dumps(msg).encode(), recv=tm.recv) == tm


def test_the_recording_schema_has_the_messages_vectors():
    props = TELEMETRY_SCHEMA["properties"]
    for k, n in TELEMETRY_VECTORS.items():
        assert props[k]["minItems"] == props[k]["maxItems"] == n
    assert set(TELEMETRY_SCHEMA["required"]) == set(telemetry_message(**SAMPLE))


@pytest.mark.parametrize(
    "over, field",
    [({"armed": "yes"}, "armed"), ({"q": [1.0, 0.0, 0.0]}, "q"), ({"t": 10**400}, "t"), ({"seq": -1}, "seq")],
)
def test_telemetry_fields_applies_parse_telemetrys_rules(over, field):
    obj = {**json.loads(telemetry_bytes(**SAMPLE)), **over}
    with pytest.raises(MessageError) as live:
        parse_telemetry(json.dumps(obj).encode())
    with pytest.raises(MessageError) as rec:
        telemetry_fields(obj, ("seq", "t", "q", "armed"))
    assert live.value.field == rec.value.field == field
    with pytest.raises(MessageError, match="present"):
        telemetry_fields({"schema": "eagle.telemetry/1"}, ("thrust",))


def test_each_required_telemetry_field_has_one_rule_for_the_wire_and_for_recordings():
    """messages.py wrote the rules twice (inline in parse_telemetry and in _TELEMETRY_RULES) and its
    "check" of the vector lengths compared TELEMETRY_VECTORS with a literal copy of itself."""
    required = set(TELEMETRY_SCHEMA["required"]) - {"schema"}
    assert required == set(telemetry_message(**SAMPLE)) - {"schema"}
    good = json.loads(telemetry_bytes(**SAMPLE))
    assert telemetry_fields(good, tuple(sorted(required))) == {
        k: v
        for k, v in dataclasses.asdict(parse_telemetry(telemetry_bytes(**SAMPLE))).items()
        if k in required
    }
    for k in sorted(required):
        bad = [None]
        if k in TELEMETRY_VECTORS:
            n = TELEMETRY_VECTORS[k]
            bad += [[0.0] * (n - 1), [0.0] * (n + 1)]
            telemetry_fields({**good, k: [1.0] + [0.0] * (n - 1)}, (k,))  # its length is accepted
        for value in bad:
            obj = {**good, k: value}
            with pytest.raises(MessageError) as live:
                parse_telemetry(json.dumps(obj).encode())
            with pytest.raises(MessageError) as rec:
                telemetry_fields(obj, (k,))
            assert live.value.field == rec.value.field == k, (k, value)


def _mcap(path, payloads):
    with open(path, "wb") as f:
        w = Writer(f, compression=CompressionType.ZSTD)
        w.start()
        ch = w.register_channel(
            "eagle/hop-1/telemetry", "json", w.register_schema("eagle.telemetry/1", "jsonschema", b"{}")
        )
        for i, p in enumerate(payloads):
            w.add_message(ch, log_time=i, publish_time=i, data=p, sequence=i)
        w.finish()


def test_fit_and_review_refuse_what_the_link_refuses(tmp_path):
    """Before, fit/data.py and review/flight.py decoded telemetry by hand: an "armed": "yes" sample
    (refused by the link) was read as disarmed by both, silently."""
    msgs = [dict(SAMPLE, seq=k, t=k / 238) for k in range(2400)]
    payloads = [telemetry_bytes(**m) for m in msgs]
    payloads[100] = json.dumps({**json.loads(payloads[100]), "armed": "yes"}).encode()
    path = tmp_path / "bad.mcap"
    _mcap(path, payloads)
    with pytest.raises(MessageError) as live:
        parse_telemetry(payloads[100])
    with pytest.raises(fit.FitError) as f:
        fit.load_mcap(path)
    with pytest.raises(review.FlightError) as r:
        review.load_mcap(path)
    assert live.value.field == "armed"
    assert (
        f.value.field == "eagle/hop-1/telemetry[100].armed"
        and r.value.field == "eagle/hop-1/telemetry[100].armed"
    )


def test_fit_and_review_read_a_recording_by_one_set_of_rules(tmp_path):
    """fit/data.py sorted by seq and kept a q off the unit sphere; review/flight.py sorted by t and
    skipped it: one recording gave two sample sets. Now both read through protocol.recording."""
    msgs = [dict(SAMPLE, seq=k, t=k / 238, armed=k >= 20) for k in range(2400)]
    for k in range(5):  # IMU not ready on the ground: q = 0, outside the armed stretch
        msgs[k]["q"] = (0.0, 0.0, 0.0, 0.0)
    payloads = [telemetry_bytes(**m) for m in msgs]
    payloads[300], payloads[301] = payloads[301], payloads[300]  # arrival order is not sample order
    path = tmp_path / "rules.mcap"
    _mcap(path, payloads)
    with open(path, "rb") as f:
        rec = read_telemetry(f, str(path), fields=("armed",))
    assert rec.messages == 2400 and len(rec) == 2395 and sorted(rec.dropped.tolist()) == [0, 1, 2, 3, 4]
    assert rec.columns["seq"].tolist() == list(range(5, 2400))
    flight, log = fit.load_mcap(path), review.load_mcap(path)
    assert log.skipped == {NOT_UNIT_REASON: 5} and log.seq.tolist() == list(range(5, 2400))
    armed = log.armed
    assert flight.seq.tolist() == log.seq[armed].tolist() and flight.t.tolist() == log.t[armed].tolist()
    # In the stretch a fit needs every sample: the skipped message is named, not a "lost sample".
    bad = list(payloads)
    bad[500] = telemetry_bytes(**dict(msgs[500], q=(0.5, 0.5, 0.5, 0.6)))
    _mcap(path, bad)
    with pytest.raises(fit.FitError) as e:
        fit.load_mcap(path)
    assert e.value.field == "eagle/hop-1/telemetry[500].q" and "unit quaternion" in e.value.expected
    assert review.load_mcap(path).skipped == {NOT_UNIT_REASON: 6}


def test_the_recorder_writes_the_protocols_encoding_on_the_protocols_keys(tmp_path):
    """The recorder had its own json.dumps (ensure_ascii=False, the wire's encode escaped non-ASCII)
    and wrote any vehicle string into its topic (``eagle/a/b/gains/active``)."""
    from mcap.reader import make_reader

    from eagle_tuner.link.recorder import Recorder

    tm = parse_telemetry(telemetry_bytes(**SAMPLE), recv=1.7e9)
    gains = {"schema": "eagle.gains/1", "author": "Jörg", "K": [[1.0]]}
    assert encode(gains) == json.dumps(gains, separators=(",", ":"), ensure_ascii=False).encode()
    with pytest.raises(ValueError):
        encode({"author": "\ud800"})  # not text: every receiver refuses it, so it is never sent
    path = tmp_path / "r.mcap"
    with Recorder(path) as rec:
        assert rec.write_telemetry(tm) and rec.write_gains("hop-1", gains, t=1.7e9)
        assert not rec.write_gains("a/b", gains, t=1.7e9) and rec.skipped == 1 and "vehicle" in rec.last_skip
    with open(path, "rb") as f:
        got = {c.topic: m.data for _s, c, m in make_reader(f).iter_messages()}
    keys = Keys("eagle", "hop-1")
    assert got == {keys.telemetry: encode(tm.message()), keys.gains_active: encode(gains)}


def test_the_protocol_loads_neither_zenoh_nor_viser():
    code = (
        "import sys, eagle_tuner.protocol; print(sorted(m for m in ('viser', 'zenoh') if m in sys.modules))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=120
    )
    assert out.stdout.strip() == "[]"
