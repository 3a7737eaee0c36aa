"""protocol/messages.py: keys, telemetry/info/ack/reject/cmd builders and their parsers."""

import json
import math

import pytest

from eagle_tuner.protocol import messages as m


def _telemetry(**over):
    kw = dict(
        vehicle="sim-1",
        seq=7,
        t=0.5,
        q=(1, 0, 0, 0),
        w=(0.1, 0.2, 0.3),
        n_hat=(0, 0, 0),
        u=(0.01, 0, 0),
        q_ref=(1, 0, 0, 0),
        gains_id="0123456789abcdef",
        armed=True,
        thrust=0.56,
        stamp=123.0,
        missed=2,
    )
    kw.update(over)
    return m.telemetry_bytes(**kw)


def test_keys_follow_the_protocol_table():
    k = m.Keys("eagle", "sim-1")
    assert (k.alive, k.info, k.telemetry, k.gains, k.gains_active, k.cmd) == (
        "eagle/sim-1/alive",
        "eagle/sim-1/info",
        "eagle/sim-1/telemetry",
        "eagle/sim-1/gains",
        "eagle/sim-1/gains/active",
        "eagle/sim-1/cmd",
    )
    assert m.Keys("eagle", "*").vehicle_of("eagle/sim-2/alive") == "sim-2"
    assert m.Keys("eagle", "*").vehicle_of("other/sim-2/alive") is None


@pytest.mark.parametrize("bad", ["", "a b", "a/b", "x" * 65, "é", None, 3])
def test_vehicle_names_are_one_key_chunk(bad):
    with pytest.raises(m.MessageError) as e:
        m.Keys("eagle", bad)
    assert e.value.field == "vehicle"


def test_telemetry_round_trip_has_the_protocol_fields():
    raw = _telemetry()
    obj = json.loads(raw)
    assert obj["schema"] == "eagle.telemetry/1"
    assert set(obj) >= {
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
    }
    tm = m.parse_telemetry(raw, recv=123.004)
    assert tm.seq == 7 and tm.q == (1.0, 0.0, 0.0, 0.0) and tm.armed is True and tm.missed == 2
    assert tm.latency == pytest.approx(0.004)


@pytest.mark.parametrize(
    "field,value,expect",
    [
        ("seq", 1.5, "seq"),
        ("q", [1, 0, 0], "q"),
        ("w", [0, "x", 0], "w"),
        ("armed", 1, "armed"),
        ("vehicle", "a b", "vehicle"),
        ("thrust", None, "thrust"),
        ("schema", "eagle.telemetry/2", "schema"),
    ],
)
def test_bad_telemetry_names_the_field(field, value, expect):
    obj = json.loads(_telemetry())
    obj[field] = value
    with pytest.raises(m.MessageError) as e:
        m.parse_telemetry(json.dumps(obj).encode())
    assert e.value.field == expect


@pytest.mark.parametrize("payload", [b"\xff\xfe garbage", b"{not json", b"[1,2", b'{"a": NaN}', None])
def test_decode_refuses_non_json(payload):
    with pytest.raises(m.MessageError):
        m.decode(payload)


def test_decode_refuses_huge_payloads_unread():
    with pytest.raises(m.MessageError, match="at most"):
        m.decode(b" " * (m.MAX_PAYLOAD + 1))
    assert m.decode(b" " * (m.MAX_PAYLOAD - 2) + b"{}") == {}


def test_info_and_push_replies_parse_back():
    info = m.info_message(
        vehicle="sim-1",
        fs=238,
        apply_policy="in_flight",
        k_limit=500,
        kind="simulated",
        version="x",
        armed=False,
    )
    vi = m.parse_info(m.encode(info))
    assert (vi.fs, vi.apply_policy, vi.kind, vi.extra) == (238.0, "in_flight", "simulated", {"armed": False})
    ack = m.parse_push_reply(m.encode(m.ack_message(id="a" * 16, previous_id="b" * 16, t=1.0)), ok=True)
    assert isinstance(ack, m.Ack) and ack.previous_id == "b" * 16
    rej = m.parse_push_reply(m.encode(m.reject_message(code="rate", reason="no", id="c" * 16)), ok=False)
    assert isinstance(rej, m.Reject) and rej.code == "rate"
    with pytest.raises(m.MessageError):
        m.parse_push_reply(m.encode(m.reject_message(code="rate", reason="no")), ok=True)


def test_commands_are_validated():
    assert m.parse_cmd(m.encode(m.cmd_message("arm"))).cmd == "arm"
    c = m.parse_cmd(m.encode(m.cmd_message("set_ref", q_ref=[-0.9990482, -0.0436194, 0, 0])))
    assert c.q_ref[0] > 0 and math.isclose(sum(x * x for x in c.q_ref), 1.0)  # w >= 0 hemisphere
    k = m.parse_cmd(m.encode(m.cmd_message("kick", torque=[0.1, 0, 0], duration=0.1)))
    assert k.torque == (0.1, 0.0, 0.0)
    cases = [
        (m.cmd_message("fly"), "cmd", "schema"),
        (m.cmd_message("set_ref", q_ref=[2, 0, 0, 0]), "q_ref", "value"),
        (m.cmd_message("set_ref", q_ref=[0.5, 0.8660254, 0, 0]), "q_ref", "value"),  # 120 degrees of roll
        (m.cmd_message("set_ref", q_ref=[1, 0, 0]), "q_ref", "schema"),
        (m.cmd_message("kick", torque=[9, 0, 0], duration=0.1), "torque", "value"),
        (m.cmd_message("kick", torque=[0, 0, 0], duration=5), "duration", "value"),
        ({"schema": "eagle.cmd/9", "cmd": "arm"}, "schema", "schema"),
    ]
    for msg, field, code in cases:
        with pytest.raises(m.MessageError) as e:
            m.parse_cmd(m.encode(msg))
        assert (e.value.field, e.value.code) == (field, code), msg


def test_integers_beyond_the_float_range_are_message_errors():
    """JSON has no limit on integers: 10**400 once raised OverflowError out of the parsers."""
    import json

    from eagle_tuner.protocol.messages import MessageError, parse_info, parse_telemetry, telemetry_bytes

    base = json.loads(
        telemetry_bytes(
            vehicle="a",
            seq=1,
            t=0.0,
            q=[1, 0, 0, 0],
            w=[0, 0, 0],
            n_hat=[0, 0, 0],
            u=[0, 0, 0],
            q_ref=[1, 0, 0, 0],
            gains_id="0123456789abcdef",
            armed=True,
            thrust=0.5,
        )
    )
    for over in ({"t": 10**400}, {"u": [10**400, 0, 0]}, {"thrust": -(10**400)}, {"stamp": 10**400}):
        with pytest.raises(MessageError):
            parse_telemetry(json.dumps({**base, **over}).encode())
    info = {
        "schema": "eagle.info/1",
        "vehicle": "a",
        "fs": 10**400,
        "apply_policy": "in_flight",
        "k_limit": 1.0,
        "kind": "simulated",
        "version": "x",
    }
    with pytest.raises(MessageError) as e:
        parse_info(json.dumps(info).encode())
    assert e.value.field == "fs"
