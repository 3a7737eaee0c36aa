"""The link attacks of the attack run on the landed stops, each tried the way it was found: real Zenoh
sessions on loopback, an attacker session beside the vehicle and the tuner, bounded in count and
time. Where the lab deployment reached the wrong router (the decoy on 7447) see
tests/test_app_lab.py; two users' apps on one machine, tests/test_cli_against_app.py.

- a replayed old signed ``gains/active`` (and one forged before the key is known) is not believed;
  a replayed old ``info`` (an old model) neither;
- 300 pushes as fast as a session can send them: `busy` with ``retry_after_s`` beyond the rate
  limit, no validation under the node's lock, the loop's telemetry keeps its rate;
- a flood of unsigned held telemetry does not push the vehicle's held samples out of the verifier;
- a JSON string as a command, 300 announced names for `eagle-tuner vehicles`, a vehicle that is
  slow to answer, and absurd sequence numbers for the telemetry counters.
"""

from __future__ import annotations

import json
import logging
import threading
import time

import pytest
from link_helpers import (
    base_protocol_vehicle,
    fake_telemetry,
    free_loopback_endpoint,
    gainset,
    raw_session,
    run_cli,
    vehicle_node,
)

from eagle_tuner.link.config import LinkConfig, open_session
from eagle_tuner.link.identity import attachment_bytes
from eagle_tuner.link.tuner import TunerClient
from eagle_tuner.link.vehicle import RateLimits
from eagle_tuner.protocol.messages import encode, info_message

pytestmark = pytest.mark.timeout(180)


def _wait(pred, timeout=10.0):
    end = time.monotonic() + timeout
    while not pred():
        if time.monotonic() > end:
            return False
        time.sleep(0.02)
    return True


@pytest.fixture
def net():
    """A vehicle (listening), a tuner connected to it that listens for the attacker, the attacker."""
    ep_v, ep_t = free_loopback_endpoint(), free_loopback_endpoint()
    with vehicle_node(ep_v, name="atk-1") as node:
        client = TunerClient(LinkConfig(connect=(ep_v,), listen=(ep_t,)))
        attacker = open_session(LinkConfig(connect=(ep_t, ep_v)))
        try:
            assert client.wait_for_vehicle("atk-1", 10)
            assert _wait(lambda: len(list(attacker.info.peers_zid())) >= 2)
            yield node, client, attacker
        finally:
            attacker.close()
            client.close()


# -- signed announcements carry a sequence ---------------------------------------------------------------


def test_a_replayed_old_gains_active_is_not_believed(net):
    node, client, attacker = net
    seen: list[str] = []
    client.on_gains_changed(lambda name, gs: seen.append(gs["id"]))
    with client.subscribe_telemetry("atk-1") as st:  # the tuner learns the vehicle's key
        assert _wait(lambda: st.stats().identity == "verified")
        captured: list[tuple[bytes, bytes | None]] = []
        sub = attacker.declare_subscriber(
            "eagle/atk-1/gains/active",
            lambda s: captured.append((s.payload.to_bytes(), attachment_bytes(s))),
        )
        time.sleep(0.5)  # the vehicle learns of the attacker's subscription
        old, new = gainset("aggressive"), gainset("first-flight")
        assert client.push("atk-1", old).status == "applied"
        assert _wait(lambda: any(json.loads(p)["id"] == old["id"] for p, _ in captured))
        assert client.push("atk-1", new).status == "applied"
        assert _wait(lambda: seen[-1:] == [new["id"]])
        replay = next((p, a) for p, a in captured if json.loads(p)["id"] == old["id"])
        before = client.spoofed_gains.get("atk-1", 0)
        for _ in range(5):  # the vehicle's own signature, its own bytes: only the order is wrong
            attacker.put("eagle/atk-1/gains/active", replay[0], attachment=replay[1])
        assert _wait(lambda: client.spoofed_gains.get("atk-1", 0) >= before + 5)
        sub.undeclare()
    assert client.active_gains("atk-1", refresh=False)["id"] == new["id"] == node.active_id
    assert seen[-1] == new["id"] and old["id"] not in seen[seen.index(new["id"]) :]


def test_a_gains_active_forged_before_the_key_is_known_is_never_believed(net):
    node, client, attacker = net
    forged = gainset("aggressive", author="mallory")
    attacker.put("eagle/atk-1/gains/active", encode(forged))  # no signature at all
    # The tuner has not asked for the key yet (no stream, no callback): the put waits, unbelieved.
    time.sleep(0.5)
    assert client.active_gains("atk-1", refresh=False) is None
    # Asked now: the key is learnt, the waiting put judged and refused, the real set read.
    assert client.active_gains("atk-1")["id"] == node.active_id != forged["id"]
    assert _wait(lambda: client.spoofed_gains.get("atk-1", 0) >= 1)
    assert client.active_gains("atk-1", refresh=False)["id"] == node.active_id


def test_a_replayed_old_info_does_not_put_the_old_model_back(net):
    node, client, attacker = net
    # The attacker keeps a signed info reply from before the model changed...
    old = [(r.ok.payload.to_bytes(), attachment_bytes(r.ok)) for r in attacker.get("eagle/atk-1/info")]
    assert len(old) == 1 and old[0][1] is not None and old[0][1].startswith(b"E3")
    old_model = json.loads(old[0][0])["model_id"]
    from eagle_tuner.core import presets

    params = presets.load("eagle-2018").params.as_dict()
    params["airframe"]["Ixx"] = 0.034  # an inertia change, as after a fit
    client.command("atk-1", "set_model", params=params, source="test", timeout=3.0)
    new_model = client.info("atk-1").extra["model_id"]
    assert new_model != old_model
    # ...and answers every info query with it from then on.
    q = attacker.declare_queryable(
        "eagle/atk-1/info", lambda query: query.reply(query.key_expr, old[0][0], attachment=old[0][1])
    )
    try:
        time.sleep(0.5)
        for _ in range(5):
            assert client.info("atk-1").extra["model_id"] == new_model
        assert client.spoofed_info.get("atk-1", 0) == 0  # a valid signature, just older: not chosen
    finally:
        q.undeclare()


# -- pushes and commands are rate limited, validation runs outside the node's lock ------------------


def test_three_hundred_pushes_get_busy_beyond_the_limit_and_the_loop_keeps_its_rate(monkeypatch):
    from eagle_tuner.core import gainset as gs_mod

    ep = free_loopback_endpoint()
    limits = RateLimits()
    with vehicle_node(ep, name="fld-1") as node, raw_session(connect=(ep,)) as raw:
        assert _wait(lambda: list(raw.info.peers_zid()))
        held_during_validation = []
        validate = gs_mod.validate

        def free() -> bool:  # from another thread: can the node's lock be taken right now?
            if not node._lock.acquire(timeout=0.05):
                return False
            node._lock.release()
            return True

        def checked(obj, rules):  # is the node's lock free while a set is validated?
            got: list[bool] = []
            t = threading.Thread(target=lambda: got.append(free()))
            t.start()
            t.join()
            held_during_validation.append(not got[0])
            return validate(obj, rules)

        monkeypatch.setattr(gs_mod, "validate", checked)
        sets = [encode(gainset("aggressive")), encode(gainset("first-flight"))]
        published0, t0 = node.stats["published"], time.monotonic()
        # 300 gets sent at once (each returns a handle at once), the answers collected after.
        pending = [raw.get("eagle/fld-1/gains", payload=sets[i % 2], timeout=20.0) for i in range(300)]
        answers = []
        for h in pending:
            for r in h:
                answers.append(
                    json.loads(r.ok.payload.to_bytes())
                    if r.ok is not None
                    else json.loads(r.err.payload.to_bytes())
                )
        elapsed = time.monotonic() - t0
        published = node.stats["published"] - published0
    applied = [a for a in answers if a.get("status") == "applied"]
    busy = [a for a in answers if a.get("code") == "busy"]
    print(
        f"push flood: 300 answered in {elapsed:.2f} s, {len(applied)} applied, {len(busy)} busy; "
        f"telemetry {published} samples ({published / elapsed:.0f} Hz)"
    )
    assert len(answers) == 300 and len(applied) + len(busy) == 300
    assert 1 <= len(applied) <= limits.push_burst + limits.push_per_s * elapsed + 1
    assert all(0 < b["retry_after_s"] <= 1.0 / limits.push_per_s + 1e-6 for b in busy)
    assert node.stats["busy"] == len(busy) and node.stats["handler_errors"] == 0
    assert held_during_validation and not any(held_during_validation)
    # the control loop kept publishing at its rate through the flood (238 Hz; loose: shared machine)
    assert published >= 0.8 * 238 * elapsed


def test_an_honest_push_after_a_flood_waits_as_told_and_is_applied():
    ep = free_loopback_endpoint()
    with vehicle_node(ep, name="fld-2") as node, raw_session(connect=(ep,)) as raw:
        with TunerClient(LinkConfig(connect=(ep,))) as client:
            assert client.wait_for_vehicle("fld-2", 10)
            flood = encode(gainset("aggressive"))
            for h in [raw.get("eagle/fld-2/gains", payload=flood, timeout=10.0) for _ in range(40)]:
                list(h)
            new = gainset("first-flight")
            r = client.push("fld-2", new, timeout=5.0, retries=0)
            assert r.status == "applied" and node.active_id == new["id"], r
            # with no time left to wait, the answer is the vehicle's busy with its retry-after
            for h in [raw.get("eagle/fld-2/gains", payload=flood, timeout=10.0) for _ in range(40)]:
                list(h)
            r = client.push("fld-2", gainset("eagle-2018"), timeout=0.2, retries=0)
            assert r.status == "rejected" and r.code == "busy" and 0 < r.retry_after_s <= 0.5, r


def test_commands_beyond_the_limit_are_busy():
    ep = free_loopback_endpoint()
    limits = RateLimits()
    with vehicle_node(ep, name="fld-3") as node, raw_session(connect=(ep,)) as raw:
        assert _wait(lambda: list(raw.info.peers_zid()))
        cmd = json.dumps({"schema": "eagle.cmd/1", "cmd": "disarm"}).encode()
        t0 = time.monotonic()
        pending = [raw.get("eagle/fld-3/cmd", payload=cmd, timeout=10.0) for _ in range(100)]
        codes = []
        for h in pending:
            for r in h:
                codes.append("ok" if r.ok is not None else json.loads(r.err.payload.to_bytes())["code"])
        elapsed = time.monotonic() - t0
        assert limits.cmd_burst <= codes.count("ok") <= limits.cmd_burst + limits.cmd_per_s * elapsed + 1
        assert set(codes) == {"ok", "busy"} and len(codes) == 100 and node.stats["handler_errors"] == 0


# -- the verifier's hold is bounded per claimed sender --------------------------------------------------


def test_a_flood_of_unsigned_held_samples_does_not_push_the_vehicles_out(net):
    node, client, attacker = net
    with client.subscribe_telemetry("atk-1") as st:
        assert _wait(lambda: st.stats().identity == "verified") and st.wait_for(50, 10)
        pub = attacker.declare_publisher("eagle/atk-1/telemetry")
        time.sleep(0.5)
        forged = [fake_telemetry("atk-1", "forged", seq=10**6 + i) for i in range(4096)]
        s0, p0, t0, n = st.stats(), node.stats["published"], time.monotonic(), 0
        peak = 0
        # As fast as this session can put, for at most 3 s or 60,000 samples: "held" (E0), claiming
        # no sender (and so not the vehicle's publisher).
        while time.monotonic() - t0 < 3.0 and n < 60_000:
            pub.put(forged[n % 4096], attachment=b"E0")
            n += 1
            if n % 1000 == 0:
                peak = max(peak, st._gate.held)
        time.sleep(0.5)  # the last real batch is signed
        s1, published = st.stats(), node.stats["published"] - p0
    believed = s1.received - s0.received
    print(
        f"flood: {n} held samples in {time.monotonic() - t0 - 0.5:.2f} s; vehicle published {published}, "
        f"believed {believed}, lost {s1.lost - s0.lost}, dropped as spoofed {s1.spoofed - s0.spoofed}, "
        f"peak held {peak}"
    )
    assert n >= 5000, f"the flood reached only {n} samples"
    assert s1.spoofed - s0.spoofed > 1000  # the flood did reach the verifier, and was dropped as forged
    assert not any(tm.gains_id == "forged" for tm in st.drain())
    # every real sample of the window believed (a few may still wait for their signature)
    assert believed >= published - 16 and s1.lost == s0.lost, (believed, published, s1.lost - s0.lost)
    assert peak <= 256 * 9  # bounded: hold_max per share, the vehicle's and 8 others


# -- smaller ones ------------------------------------------------------------------------------------


@pytest.mark.parametrize("payload", [b'"arm"', b"42", b"[1, 2]", b"null", b'"set_model"'])
def test_a_json_value_that_is_not_an_object_is_a_schema_reject_without_a_traceback(payload, caplog):
    ep = free_loopback_endpoint()
    with vehicle_node(ep, name="cmd-1") as node, raw_session(connect=(ep,)) as raw:
        assert _wait(lambda: list(raw.info.peers_zid()))
        with caplog.at_level(logging.ERROR, logger="eagle_tuner"):
            replies = list(raw.get("eagle/cmd-1/cmd", payload=payload, timeout=5.0))
            gains = list(raw.get("eagle/cmd-1/gains", payload=payload, timeout=5.0))
        for r in replies + gains:
            assert r.err is not None and json.loads(r.err.payload.to_bytes())["code"] == "schema"
        assert len(replies) == 1 and len(gains) == 1
        assert node.stats["handler_errors"] == 0 and not caplog.records


def test_vehicles_asks_three_hundred_announced_names_at_once():
    ep, ep_g = free_loopback_endpoint(), free_loopback_endpoint()
    with vehicle_node(ep, name="real-1"), raw_session(listen=(ep_g,)) as ghosts:
        tokens = [ghosts.liveliness().declare_token(f"eagle/ghost-{i}/alive") for i in range(300)]
        try:
            t0 = time.monotonic()
            r = run_cli("vehicles", "--connect", ep, "--connect", ep_g, "--json", "--wait", "8", timeout=90)
            took = time.monotonic() - t0
        finally:
            for t in tokens:
                t.undeclare()
    assert r.returncode == 0, r.stdout + r.stderr
    rows = {row["vehicle"]: row for row in map(json.loads, r.stdout.splitlines())}
    assert len(rows) == 301 and "error" not in rows["real-1"] and rows["real-1"]["kind"] == "simulated"
    assert all("did not answer" in rows[f"ghost-{i}"]["error"] for i in range(300))
    print(f"300 silent names + 1 vehicle listed in {took:.1f} s (CLI start included)")


def test_vehicles_waits_for_a_vehicle_that_is_slow_to_answer():
    # Found on a loaded machine: the app's sim-1 was missing from `vehicles`, its answer came after
    # the fixed wait. An info answer 1.5 s late (more than the old 1 s per name) is waited for.
    ep = free_loopback_endpoint()
    info = info_message(
        vehicle="slow-1",
        fs=238.0,
        apply_policy="disarmed_only",
        k_limit=1000.0,
        kind="hardware",
        version="fw",
    )

    def late(query):
        time.sleep(1.5)
        query.reply(query.key_expr, encode(info))

    s = open_session(LinkConfig(listen=(ep,)))
    q = s.declare_queryable("eagle/slow-1/info", late)
    token = s.liveliness().declare_token("eagle/slow-1/alive")
    try:
        r = run_cli("vehicles", "--connect", ep, "--json", "--wait", "6")
    finally:
        token.undeclare()
        q.undeclare()
        s.close()
    rows = [json.loads(x) for x in r.stdout.splitlines()]
    assert [row["vehicle"] for row in rows] == ["slow-1"] and rows[0].get("kind") == "hardware", r.stdout


def test_absurd_sequence_numbers_are_not_counted_as_lost_samples():
    ep = free_loopback_endpoint()
    base = open_session(LinkConfig(listen=(ep,)))
    try:
        with base_protocol_vehicle(base, "seq-1"), TunerClient(LinkConfig(connect=(ep,))) as client:
            assert client.wait_for_vehicle("seq-1", 10)
            st = client.subscribe_telemetry("seq-1")
            assert _wait(lambda: st.stats().identity == "unsigned")
            seqs = [*range(10), 2**62, 10, 11, 2**63 - 1, 3, 4, 2**61, 5, 6, 7]
            pub = base.declare_publisher("eagle/seq-1/telemetry")
            time.sleep(0.5)
            for seq in seqs:
                pub.put(fake_telemetry("seq-1", "g", seq=seq))
                time.sleep(0.01)
            assert st.wait_for(len(seqs), 10)
            s = st.stats()
    finally:
        base.close()
    assert s.lost < 10, s  # 2.9e20 before: each jump counted as samples lost
    assert s.restarts >= 3
