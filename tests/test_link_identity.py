"""Spoofed telemetry, the way it was found: a second, real Zenoh session publishes on
``eagle/sim-1/telemetry`` at 472 Hz with status ARMED. The tuner must not believe it and must count
it (link/identity.py, link/stream.py).

Peer mode on loopback: the vehicle listens, the tuner connects to it and listens for the spoofer.
"""

from __future__ import annotations

import json
import time

import pytest
from link_helpers import (
    base_protocol_vehicle,
    fake_telemetry,
    free_loopback_endpoint,
    gainset,
    vehicle_node,
    wait_repliers,
    wait_subscribed,
)

from eagle_tuner.link.config import LinkConfig, open_session
from eagle_tuner.link.identity import SampleGate, Signer, Verifier
from eagle_tuner.link.tuner import TunerClient
from eagle_tuner.protocol.messages import encode, info_message

pytestmark = pytest.mark.timeout(120)


def _armed(name: str, seq: int, gains_id: str = "spoofed") -> bytes:
    return fake_telemetry(name, gains_id, seq=seq, stamp=time.time())


@pytest.fixture
def net():
    ep_v, ep_t = free_loopback_endpoint(), free_loopback_endpoint()
    with vehicle_node(ep_v, name="sim-1") as node:
        client = TunerClient(LinkConfig(connect=(ep_v,), listen=(ep_t,)))
        try:
            assert client.wait_for_vehicle("sim-1", 5)
            yield node, client, ep_t
        finally:
            client.close()


def _wait(pred, timeout=5.0):
    end = time.monotonic() + timeout
    while not pred():
        if time.monotonic() > end:
            return False
        time.sleep(0.02)
    return True


def _flood(session, key: str, payloads, hz: float = 472.0, attachment=None):
    """Put each payload, paced at ``hz``; returns how many were sent."""
    period, t0, n = 1.0 / hz, time.perf_counter(), 0
    for p in payloads:
        session.put(key, p) if attachment is None else session.put(key, p, attachment=attachment(p))
        n += 1
        rest = t0 + n * period - time.perf_counter()
        if rest > 0:
            time.sleep(rest)
    return n


def test_a_second_session_publishing_armed_at_472_hz_is_not_believed(net):
    node, client, ep_t = net
    with client.subscribe_telemetry("sim-1") as st:
        assert st.wait_for(20, 5) and st.stats().identity == "verified"
        spoofer = open_session(LinkConfig(connect=(ep_t,)))
        try:
            # the spoofer learns of the tuner's subscription (a put before that is lost)
            assert wait_subscribed(spoofer, "eagle/sim-1/telemetry")
            seq0 = st.latest().seq + 1
            before = st.received
            sent = _flood(spoofer, "eagle/sim-1/telemetry", (_armed("sim-1", seq0 + i) for i in range(472)))
            assert _wait(lambda: st.stats().spoofed >= sent * 0.9)
            seen = st.drain()
        finally:
            spoofer.close()
        s = st.stats()
        assert not node.airframe.armed
        assert seen and not any(tm.armed or tm.gains_id == "spoofed" for tm in seen)
        assert not st.latest().armed and st.latest().gains_id == node.active_id
        assert s.received > before  # the real vehicle's samples kept coming through meanwhile
        assert sent * 0.9 <= s.spoofed <= sent
        assert "spoofed" in s.identity_note and s.identity == "verified"


def test_a_copied_signature_or_a_replay_is_not_believed(net):
    node, client, ep_t = net
    with client.subscribe_telemetry("sim-1") as st:
        assert st.wait_for(20, 5)
        # an eavesdropper too: linked to the vehicle as well, it sees the real signed samples
        spoofer = open_session(LinkConfig(connect=(ep_t, node.link.listen[0])))
        real = []  # (payload, attachment) as the vehicle sent them, captured by the spoofer
        sub = spoofer.declare_subscriber(
            "eagle/sim-1/telemetry", lambda s: real.append((s.payload.to_bytes(), s.attachment.to_bytes()))
        )
        try:
            assert _wait(lambda: len(real) >= 50)
            payload, att = real[-1]
            newest = json.loads(payload)["seq"]
            # the tuner has seen them all (the replays below are older than what it believed)
            assert _wait(lambda: st.latest() is not None and st.latest().seq >= newest)
            forged = json.loads(payload)
            forged.update(armed=True, seq=forged["seq"] + 1000, gains_id="spoofed")
            n = _flood(spoofer, "eagle/sim-1/telemetry", [encode(forged)] * 20, attachment=lambda p: att)
            n += _flood(spoofer, "eagle/sim-1/telemetry", [p for p, _ in real[:20]], attachment=None)
            for p, a in real[:20]:  # verbatim replays: valid signatures, old seq
                spoofer.put("eagle/sim-1/telemetry", p, attachment=a)
            assert _wait(lambda: st.stats().spoofed >= n + 20)
        finally:
            sub.undeclare()
            spoofer.close()
        assert not any(tm.armed or tm.gains_id == "spoofed" for tm in st.drain())
        assert st.stats().restarts == 0  # a replay is not mistaken for a vehicle restart


def test_two_sessions_claiming_the_name_is_a_conflict_nobody_is_believed(net):
    node, client, ep_t = net
    impostor = open_session(LinkConfig(connect=(ep_t,)))
    fake = Signer()
    info = info_message(
        vehicle="sim-1",
        fs=238.0,
        apply_policy="disarmed_only",
        k_limit=1000.0,
        kind="simulated",
        version="x",
        identity=fake.announcement(),
    )
    q = impostor.declare_queryable(
        "eagle/sim-1/info", lambda query: query.reply(query.key_expr, encode(info))
    )
    try:
        # the tuner's session reaches both claimants' info (the vehicle's and the impostor's)
        assert wait_repliers(client.session, "eagle/sim-1/info", 2)
        with client.subscribe_telemetry("sim-1") as st:
            assert _wait(lambda: st.stats().identity == "conflict")
            assert wait_subscribed(impostor, "eagle/sim-1/telemetry")  # its samples reach the tuner
            for i in range(50):  # the impostor signs with its own key
                fake.put(impostor.declare_publisher("eagle/sim-1/telemetry"), _armed("sim-1", 10**6 + i))
            time.sleep(0.5)
            s = st.stats()
            assert s.received == 0 and st.latest() is None and s.unverified > 0
            assert "two sessions" in s.identity_note
    finally:
        q.undeclare()
        impostor.close()


def test_a_conflict_ends_when_the_second_claimant_leaves(net):
    # Found on the page: a second app's sim-1 seen once left this app's own sim-1 "not believed"
    # for good (telemetry 0 Hz) after the other app was gone. The tuner asks again while in conflict.
    node, client, ep_t = net
    impostor = open_session(LinkConfig(connect=(ep_t,)))
    info = info_message(
        vehicle="sim-1",
        fs=238.0,
        apply_policy="disarmed_only",
        k_limit=1000.0,
        kind="simulated",
        version="x",
        identity=Signer().announcement(),
    )
    q = impostor.declare_queryable(
        "eagle/sim-1/info", lambda query: query.reply(query.key_expr, encode(info))
    )
    assert wait_repliers(client.session, "eagle/sim-1/info", 2)  # both claimants reach the tuner
    with client.subscribe_telemetry("sim-1") as st:
        try:
            assert _wait(lambda: st.stats().identity == "conflict")
        finally:
            q.undeclare()
            impostor.close()
        assert _wait(lambda: st.stats().identity == "verified", 10.0), st.stats()
        assert st.wait_for(20, 5)  # the real vehicle's telemetry is believed again


def test_a_restarted_vehicle_is_believed_again_with_its_new_key():
    ep_v = free_loopback_endpoint()
    with TunerClient(LinkConfig(connect=(ep_v,))) as client:
        with vehicle_node(ep_v, name="rst-1") as first:
            assert client.wait_for_vehicle("rst-1", 5)
            st = client.subscribe_telemetry("rst-1")
            assert st.wait_for(20, 5)
            key1 = first._signer.public
        assert client.wait_for_vehicle("rst-1", 5, alive=False)
        with vehicle_node(ep_v, name="rst-1", seed=3) as second:
            assert second._signer.public != key1
            n = st.received
            assert st.wait_for(n + 50, 10)
            s = st.stats()
            assert s.identity == "verified" and s.spoofed == 0 and s.restarts == 1
            assert client.spoofed_gains.get("rst-1", 0) == 0
        st.close()


def test_a_forged_gains_active_does_not_change_the_known_active_set(net):
    node, client, ep_t = net
    with client.subscribe_telemetry("sim-1") as st:
        assert st.wait_for(10, 5)
        active = client.active_gains("sim-1")["id"]
        spoofer = open_session(LinkConfig(connect=(ep_t,)))
        try:
            assert wait_subscribed(spoofer, "eagle/sim-1/gains/active")  # it reaches the tuner
            spoofer.put("eagle/sim-1/gains/active", encode(gainset("aggressive")))
            assert _wait(lambda: client.spoofed_gains.get("sim-1", 0) == 1)
        finally:
            spoofer.close()
        assert client.active_gains("sim-1", refresh=False)["id"] == active == node.active_id


def test_a_vehicle_that_announces_no_key_is_believed_but_flagged():
    """A base-protocol vehicle (no ``identity`` in its info, unsigned telemetry): shown as before, with a note."""
    ep = free_loopback_endpoint()
    base = open_session(LinkConfig(listen=(ep,)))
    try:
        with base_protocol_vehicle(base, "base-1"), TunerClient(LinkConfig(connect=(ep,))) as client:
            assert client.wait_for_vehicle("base-1", 5)
            st = client.subscribe_telemetry("base-1")
            assert _wait(lambda: st.stats().identity == "unsigned")
            # Published until 20 arrived (bounded): a put right after a remote subscriber was
            # declared can be lost (field notes), which made a fixed burst of 20 flaky.
            for i in range(400):
                base.put("eagle/base-1/telemetry", _armed("base-1", i, gains_id="g"))
                if st.stats().received >= 20:
                    break
                time.sleep(0.01)
            assert st.wait_for(20, 5)
            assert "unsigned" in st.stats().identity_note and st.stats().spoofed == 0
    finally:
        base.close()


def test_the_vehicle_signs_with_the_key_it_announces():
    """Every sample is covered by a signature of the announced key (batched: link/identity.py)."""
    with vehicle_node(name="sig-1") as node, TunerClient(LinkConfig(connect=node.link.listen)) as c:
        assert c.wait_for_vehicle("sig-1", 5)
        info = c.info("sig-1")
        assert info.extra["identity"] == {"alg": "ed25519", "key": node._signer.public}
        got = []
        sub = c.session.declare_subscriber(
            "eagle/sig-1/telemetry", lambda s: got.append((s.payload.to_bytes(), s.attachment.to_bytes()))
        )
        assert _wait(lambda: len(got) >= 40)
        sub.undeclare()
    got = got[:40]
    assert any(a.startswith(b"E2") for _, a in got) and any(a == b"E0" for _, a in got)

    def believed(samples):
        out = []
        gate = SampleGate(lambda raw, recv: out.append(json.loads(raw)["seq"]) or True)
        gate.set_identity("verified", Verifier(info.extra["identity"]["key"]))
        for p, a in samples:
            gate.offer(p, a, 0.0)
        return out, gate

    seqs, gate = believed(got)
    last_signed = max(i for i, (_, a) in enumerate(got) if a.startswith(b"E2"))
    assert len(seqs) == last_signed + 1 and seqs == sorted(seqs) and gate.spoofed == 0
    tampered = list(got)
    tampered[0] = (tampered[0][0].replace(b'"armed":false', b'"armed":true'), tampered[0][1])
    assert tampered[0] != got[0]
    seqs2, gate2 = believed(tampered)
    assert seqs2 == seqs[1:] and gate2.spoofed == 1


def test_a_vehicle_whose_first_info_goes_unanswered_is_asked_again():
    """Under load an info reply can miss its timeout; the stream must not stay 'unknown' for good."""
    ep = free_loopback_endpoint()
    veh = open_session(LinkConfig(listen=(ep,)))
    signer, asked = Signer(), []
    info = info_message(
        vehicle="slow-1",
        fs=238.0,
        apply_policy="disarmed_only",
        k_limit=1000.0,
        kind="simulated",
        version="x",
        identity=signer.announcement(),
    )

    def on_info(q):
        asked.append(1)
        if len(asked) > 1:  # the first query is left unanswered
            q.reply(q.key_expr, encode(info))

    pub = veh.declare_publisher("eagle/slow-1/telemetry")
    entities = [
        veh.declare_queryable("eagle/slow-1/info", on_info),
        veh.liveliness().declare_token("eagle/slow-1/alive"),
    ]
    try:
        with TunerClient(LinkConfig(connect=(ep,))) as client:
            assert client.wait_for_vehicle("slow-1", 5)
            st = client.subscribe_telemetry("slow-1")
            assert wait_subscribed(veh, "eagle/slow-1/telemetry")  # the vehicle's session knows the tuner's
            stream = signer.stream(pub, batch=1)
            for i in range(20):
                stream.put(_armed("slow-1", i, gains_id="real"))
            assert _wait(lambda: st.stats().identity == "verified", 10)
            assert st.wait_for(20, 5)  # kept while unknown, believed once the key came
            assert len(asked) >= 2 and st.stats().spoofed == 0
    finally:
        for e in entities:
            e.undeclare()
        veh.close()


def test_signatures_are_plain_ed25519_both_ways_and_forgeries_are_refused():
    """The wire's signatures are RFC 8032 Ed25519 whichever library makes them: a vehicle of another
    implementation (OpenSSL, through `cryptography`) is believed, ours verifies there, and every
    forgery is refused: other bytes, another key, a bit flipped, a truncated signature, and the
    "universal" signature of a small-order key, which OpenSSL accepts for any message."""
    from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey, Ed25519PublicKey
    from cryptography.hazmat.primitives.serialization import Encoding, PublicFormat

    from eagle_tuner.link.identity import ANNOUNCE, SINGLE

    payload = _armed("sim-1", 7)
    ours = Signer()
    att = ours.sign(payload)
    Ed25519PublicKey.from_public_bytes(bytes.fromhex(ours.public)).verify(att[2:], payload)
    theirs = Ed25519PrivateKey.generate()
    key = theirs.public_key().public_bytes(Encoding.Raw, PublicFormat.Raw).hex()
    assert Verifier(key).verify(payload, SINGLE + theirs.sign(payload))
    ann = ours.announce("gains/active", payload)
    assert Verifier(ours.public).announcement("gains/active", payload, ann) == 1
    v = Verifier(ours.public)
    assert v.verify(payload, att)
    flipped = bytearray(att)
    flipped[10] ^= 1
    assert not v.verify(payload, bytes(flipped))
    assert not v.verify(payload + b" ", att)
    assert not v.verify(payload, att[:-1])
    assert not v.verify(payload, None)
    assert not Verifier(Signer().public).verify(payload, att)
    assert v.announcement("gains", payload, ann) is None  # another topic
    assert v.announcement("gains/active", payload, ann[:-1] + bytes([ann[-1] ^ 1])) is None
    assert ann.startswith(ANNOUNCE)
    small = bytes([1]) + bytes(31)  # the identity point: [S]B = R + [k]A holds for R = A, S = 0
    universal = small + bytes(32)
    Ed25519PublicKey.from_public_bytes(small).verify(universal, payload)  # OpenSSL believes it
    assert not Verifier(small.hex()).verify(payload, SINGLE + universal)
    with pytest.raises(ValueError):
        Verifier("ab" * 31)
