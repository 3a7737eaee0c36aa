"""The compiled fast path of parse_telemetry (msgspec) judges exactly as the rules do.

`_rules_telemetry` is the protocol's parser as it was (json.loads + `_TELEMETRY_RULES`);
`parse_telemetry` now tries `_fast_telemetry` first. For every payload here, good or bad, the two must
give the same Telemetry (same values, same types) or the same MessageError (field, value, expected).
The last tests run a real Zenoh pair: a forged sample and a malformed signed one are still refused
by a TelemetryStream, counted as before.
"""

from __future__ import annotations

import json
import random
import time

import pytest
from link_helpers import gainset, raw_session, wait_subscribed

from eagle_tuner.link.config import free_loopback_endpoint
from eagle_tuner.link.identity import Signer, Verifier
from eagle_tuner.link.stream import TelemetryStream
from eagle_tuner.protocol.messages import (
    MessageError,
    Telemetry,
    _fast_telemetry,
    _rules_telemetry,
    parse_telemetry,
    telemetry_bytes,
    telemetry_message,
)

pytestmark = pytest.mark.timeout(120)


def _sample(**over) -> dict:
    msg = telemetry_message(
        vehicle="sim-1",
        seq=41,
        t=12.5,
        q=(0.999, 0.01, -0.02, 0.03),
        w=(0.1, -0.2, 0.3),
        n_hat=(1.5, -2.0, 0.25),
        u=(0.01, 0.02, -0.03),
        q_ref=(1.0, 0.0, 0.0, 0.0),
        gains_id="0123456789abcdef",
        armed=True,
        thrust=0.45,
        stamp=1.7e9,
        missed=3,
        saturated=False,
    )
    msg.update(over)
    return msg


def _outcome(parse, payload):
    try:
        tm = parse(payload)
    except MessageError as e:
        return ("refused", e.field, ascii(e.value), e.expected, str(e))
    except Exception as e:  # what the rules raise beyond MessageError must stay what it was
        return ("raised", type(e).__name__)
    return ("ok", tm, tuple((k, type(v)) for k, v in vars(tm).items()))


def _same(payload: bytes) -> None:
    fast = _outcome(lambda p: parse_telemetry(p, recv=5.0), payload)
    rules = _outcome(lambda p: _rules_telemetry(p, 5.0), payload)
    assert fast == rules, payload[:200]
    if fast[0] == "ok":
        tm = fast[1]
        assert isinstance(tm, Telemetry) and tm.recv == 5.0
        assert tm == Telemetry(**vars(tm))  # a well-formed dataclass instance, equal field by field


def test_a_vehicles_sample_takes_the_fast_path_with_the_rules_values():
    raw = telemetry_bytes(**{k: v for k, v in _sample().items() if k != "schema"})
    assert _fast_telemetry(raw, 1.0) is not None  # else the tests below would test nothing
    assert _fast_telemetry(raw, 1.0) == _rules_telemetry(raw, 1.0)
    _same(raw)


def test_random_good_samples_give_the_same_telemetry_both_ways():
    rng = random.Random(7)

    def num():
        return rng.choice(
            [
                rng.uniform(-1e3, 1e3),
                rng.randint(-(10**6), 10**6),
                rng.randint(-(2**70), 2**70),  # int literals beyond int64 in float fields
                rng.uniform(-1e-300, 1e-300),
                -0.0,
                0,
                5e-324,
                1.7976931348623157e308,
            ]
        )

    for _ in range(400):
        over = {
            k: [num() for _ in range(n)]
            for k, n in (("q", 4), ("w", 3), ("n_hat", 3), ("u", 3), ("q_ref", 4))
        }
        over.update(seq=rng.randint(0, 2**63 - 1), t=rng.choice([0, 0.0, 1.8e10, rng.uniform(0, 1e5)]))
        over.update(thrust=num(), stamp=rng.choice([0, 1.8e10, rng.uniform(0, 2e9)]))
        _same(json.dumps(_sample(**over)).encode())


BAD_VALUES = [
    True,
    None,
    "1",
    [],
    {},
    -1,
    2**63,
    10**400,
    1.5,
    1.8e10 + 1,
    "\ud800",
    "a" * 65,
    "x\ny",
    "\x7f",
    [1, 2, 3],
    [1, 2, 3, 4, 5],
    [True, 0, 0, 0],
    [1e308, 1e308, 1e308, 0],
    [10**308, 10**308, 0, 0],
    [1.7e308, 1.7e308, -1.7e308, 0],
    [None, 0, 0, 0],
    ["0", 0, 0],
]


@pytest.mark.parametrize(
    "field",
    ["schema", "vehicle", "seq", "t", "q", "w", "n_hat", "u", "q_ref", "gains_id", "armed", "thrust"]
    + ["stamp", "missed", "saturated", "extra"],
)
def test_every_bad_value_is_judged_as_the_rules_judge_it(field):
    for bad in BAD_VALUES:
        text = json.dumps(_sample(**{field: bad}), ensure_ascii=bool(bad == "\ud800"))
        _same(text.encode("utf-8", "surrogatepass"))
    missing = _sample()
    missing.pop(field, None)
    _same(json.dumps(missing).encode())


def test_malformed_payloads_are_judged_as_the_rules_judge_them():
    good = json.dumps(_sample())
    cases = [
        b"",
        b"null",
        b"[]",
        b"42",
        good.encode() + b" x",
        good.replace("0.45", "NaN").encode(),
        good.replace("0.45", "Infinity").encode(),
        good.replace("0.45", "1e400").encode(),
        good.replace('"armed": true', '"armed": 1').encode(),
        good.replace('"seq": 41', '"seq": 41.0').encode(),
        good.replace('"seq": 41', '"seq": ' + "9" * 5000).encode(),
        good.replace('"sim-1"', '"sim-\xff"').encode("latin-1"),
        good.replace('"sim-1"', '"s\\u0069m-1"').encode(),  # an escape: the same name
        good[:-1].encode() + b', "seq": -3}',  # a duplicate key: the last counts, in both
        good[:-1].encode() + b', "seq": 44}',
        good[:-1].encode() + b', "deep": ' + b"[" * 100_000 + b"]" * 100_000 + b"}",
        good[:-1].encode() + b', "recv": 3.0}',
        b" \n" + good.encode() + b"\t",
        good.encode()[: len(good) // 2],
        good.replace('"t": 12.5', '"t": -0').encode(),
    ]
    for raw in cases:
        _same(raw)
    with pytest.raises(MessageError, match="seq"):  # the duplicate's last value, -3, is what is judged
        parse_telemetry(cases[13])
    assert parse_telemetry(cases[14]).seq == 44


def _wait(pred, timeout=10.0) -> bool:
    end = time.monotonic() + timeout
    while not pred():
        if time.monotonic() > end:
            return False
        time.sleep(0.01)
    return True


def test_a_forged_or_malformed_sample_is_still_refused_on_the_fast_path():
    key = "eagle/fp-1/telemetry"
    vehicle, forger = Signer(), Signer()
    ep = free_loopback_endpoint()
    stream = TelemetryStream("fp-1", capacity=1000)
    with raw_session(listen=(ep,)) as pub_s, raw_session(connect=(ep,)) as sub_s:
        stream.set_identity("verified", Verifier(vehicle.public))
        stream.listen(lambda cb: sub_s.declare_subscriber(key, cb))
        assert wait_subscribed(pub_s, key)
        pub = pub_s.declare_publisher(key)

        def sample(seq, **over):
            msg = _sample(vehicle="fp-1", seq=seq, t=seq / 238.0, stamp=time.time())
            msg.update(over)
            return json.dumps(msg).encode()

        signed = vehicle.stream(pub, batch=4)
        for seq in range(8):
            signed.put(sample(seq))
        assert _wait(lambda: stream.received == 8)
        # well-formed, fast-path bytes, signed by another key: spoofed, never shown
        forged = sample(100, armed=False, gains_id="forged")
        assert _fast_telemetry(forged, 0.0) is not None
        pub.put(forged, attachment=forger.sign(forged))
        assert _wait(lambda: stream.spoofed == 1)
        # signed by the vehicle's key but not valid telemetry: counted bad, as the rules refuse it
        bad = sample(101, q=[1, 0, 0])
        with pytest.raises(MessageError) as e:
            parse_telemetry(bad)
        assert e.value.field == "q" and "a list of 4 finite numbers" in str(e.value)
        pub.put(bad, attachment=vehicle.sign(bad))
        assert _wait(lambda: stream.bad == 1)
        # a verbatim replay of a believed sample: its seq gives it away
        first = sample(102)
        pub.put(first, attachment=vehicle.sign(first))
        assert _wait(lambda: stream.received == 9)
        pub.put(first, attachment=vehicle.sign(first))
        assert _wait(lambda: stream.spoofed == 2)
        shown = stream.drain()
        assert [tm.seq for tm in shown] == [*range(8), 102]
        assert not any(tm.gains_id == "forged" for tm in shown)
        assert stream.stats().bad == 1 and stream.stats().spoofed == 2
        stream.close()


def test_the_stream_keeps_the_fast_paths_telemetry_as_the_rules_would():
    """What the ring holds is the protocol's Telemetry: the values of the rules' parse."""
    raw = json.dumps(_sample(seq=5, q=[1, 0, 0, 0], thrust=1)).encode()
    stream = TelemetryStream("sim-1")
    tm = parse_telemetry(raw, recv=2.0)
    stream.feed(tm)
    (kept,) = stream.drain()
    assert kept == _rules_telemetry(raw, 2.0)
    assert all(type(x) is float for x in (*kept.q, kept.thrust, kept.t))


def _decoded(f, raw):
    try:
        v = f(raw)
    except MessageError as e:
        return ("refused", e.field, ascii(e.value), e.expected)
    return ("ok", _typed(v))


def _typed(v):
    """A value with its exact types spelt out (1 and 1.0 and True compare equal; -0.0 and 0.0 too)."""
    if isinstance(v, dict):
        return ("dict", [(k, _typed(x)) for k, x in v.items()])
    if isinstance(v, list):
        return ("list", [_typed(x) for x in v])
    return (type(v).__name__, repr(v))


def _random_json(r: random.Random, depth: int = 0):
    k = r.random()
    if depth < 4 and k < 0.25:
        return {_random_text(r): _random_json(r, depth + 1) for _ in range(r.randint(0, 4))}
    if depth < 4 and k < 0.45:
        return [_random_json(r, depth + 1) for _ in range(r.randint(0, 5))]
    if k < 0.6:
        return r.uniform(-1, 1) * 10.0 ** r.randint(-320, 300)
    if k < 0.7:
        return r.choice([0, -1, 2**63, -(2**64) - 1, 10**40, True, False, None])
    return _random_text(r)


def _random_text(r: random.Random) -> str:
    alphabet = 'az09 "\\/\t\n\x00\x1f\x7f\x9f\u00e9\u2028\U0001f600'
    return "".join(r.choice(alphabet) for _ in range(r.randint(0, 6)))


def test_decode_gives_what_json_loads_gives_or_refuses_as_it_did():
    """`decode`'s compiled pass (msgspec) against `_loads` (json.loads, the decoder of old): the same
    values with the same types, or the same refusal, for good and bad payloads alike."""
    from eagle_tuner.protocol.messages import _FAST_NESTING, _loads, decode

    gs = json.dumps(gainset()).encode()
    good = json.dumps(_sample())
    cases = [
        gs,
        good.encode(),
        b"",
        b"null",
        b'{"a":1,"a":2}',  # duplicate keys: the last, in both
        b'{"a":NaN}',
        b'{"a":-Infinity}',
        b'{"a":1e400}',  # inf in json.loads (refused later as non_finite): so it stays
        b'{"a":' + b"9" * 5000 + b"}",
        b'{"a":"\\ud800"}',  # a lone surrogate escape: json.loads takes it (the rules refuse it later)
        b'{"a":"\\ud83d\\ude00"}',
        b'{"a":"\t"}',  # a raw control character inside a string: refused by both
        b'{"a":"\xff"}',
        b"\xef\xbb\xbf{}",
        b'{"a":1} x',
        b'{"a":01}',
        b'{"a":.5}',
        b'{"a":-0.0,"b":-0,"c":1E5,"d":5e-324,"e":1e-400}',
        b" \n\t{}\r\n",
        b"[" * 200 + b"]" * 200,
        b"[" * (_FAST_NESTING + 1) + b"]" * (_FAST_NESTING + 1),
        b"[" * 5000 + b"]" * 5000,
        gs[: len(gs) // 2],
    ]
    r = random.Random(24)
    cases += [json.dumps(_random_json(r), ensure_ascii=r.random() < 0.5).encode() for _ in range(400)]
    for raw in cases:
        assert _decoded(decode, raw) == _decoded(_loads, raw), raw[:80]
        assert _decoded(decode, bytearray(raw)) == _decoded(_loads, raw)
        assert _decoded(decode, memoryview(raw)) == _decoded(_loads, raw)


def test_a_received_gainset_is_judged_alike_after_either_decoder():
    """The vehicle's verdict on a pushed set is the same whichever pass decoded it."""
    from eagle_tuner.core import gainset as gs_mod
    from eagle_tuner.protocol.messages import _loads, decode

    good = gainset()
    variants = [
        json.dumps(good).encode(),
        json.dumps({**good, "fs": 1e400}).replace("Infinity", "1e400").encode(),
        json.dumps(good).replace('"eagle-2018"', '"eagle\\ud800"', 1).encode(),
        json.dumps({**good, "author": "x" * 300}).encode(),
        json.dumps({**good, "provenance": {"note": "a\tb\nc"}}).encode(),
    ]

    def verdict(raw, dec):
        try:
            c = gs_mod.validate(dec(raw), gs_mod.VehicleRules())
        except gs_mod.Rejected as e:
            return (e.code, e.reason)
        return ("ok", c.id)

    for raw in variants:
        assert verdict(raw, decode) == verdict(raw, _loads)
    assert verdict(variants[0], decode) == ("ok", good["id"])
    assert verdict(variants[2], decode)[0] == "schema"
