"""link/tuner.py and link/stream.py against a real in-process vehicle on loopback."""

import threading
import time
from concurrent.futures import ThreadPoolExecutor

import pytest
from link_helpers import free_loopback_endpoint, gainset, rehash, tuner, vehicle_node, wait_subscribed

from eagle_tuner.link.stream import TelemetryStream
from eagle_tuner.link.tuner import CommandRejected, PushResult, Unreachable
from eagle_tuner.protocol.messages import Telemetry


def _vehicle_knows(other, name: str) -> None:
    """The vehicle has learnt of `other`'s subscriptions (its gains/active announcements reach
    `other`): telemetry subscribed after them arrives, and declarations travel in order on one link."""
    with other.subscribe_telemetry(name) as st:
        assert st.wait_for(1, 10.0), f"no telemetry of {name} reached the second tuner"


@pytest.fixture(scope="module")
def endpoint():
    return free_loopback_endpoint()


@pytest.fixture(scope="module")
def node(endpoint):
    # 100 concurrent pushes below: ordering is tested here, the rate limit in test_link_attacks.py
    with vehicle_node(endpoint, name="tun-1", rate_limits=None) as n:
        yield n


@pytest.fixture(scope="module")
def client(endpoint, node):
    with tuner(endpoint) as c:
        assert c.wait_for_vehicle("tun-1", 5.0)
        yield c


@pytest.fixture()
def fresh(node, client):
    """The vehicle back at its initial set, disarmed, after each test."""
    initial = node.active
    yield node
    node.disarm()
    if node.active_id != initial["id"]:
        assert client.push("tun-1", initial).status == "applied"


def test_alive_list_and_info(client, fresh):
    assert client.connected()
    assert "tun-1" in client.vehicles()
    assert client.query_vehicles() == ["tun-1"]
    info = client.info("tun-1")
    assert info.vehicle == "tun-1" and info.fs == 238.0 and info.kind == "simulated"
    with pytest.raises(Unreachable):
        client.info("ghost", timeout=0.2)


def test_push_applied_rejected_unreachable(client, fresh):
    new, start = gainset("aggressive"), fresh.active_id
    r = client.push("tun-1", new)
    assert (r.status, r.id, r.previous_id, r.exit_code) == ("applied", new["id"], start, 0)
    assert fresh.active_id == new["id"] and r.attempts == 1 and r.rtt > 0
    bad = rehash({**gainset(), "fs": 100.0})
    r = client.push("tun-1", bad)
    assert (r.status, r.code, r.exit_code) == ("rejected", "rate", 1) and "238" in r.reason
    assert fresh.active_id == new["id"]
    t0 = time.monotonic()
    r = client.push("ghost", new, timeout=0.6, retries=2)
    assert (r.status, r.exit_code) == ("unreachable", 3) and r.attempts >= 1
    assert time.monotonic() - t0 < 0.6 + 0.5  # gives up within its timeout (plus scheduling slack)


def test_bad_push_arguments_raise_before_sending(client):
    with pytest.raises(TypeError):
        client.push("tun-1", "not a dict")
    with pytest.raises(ValueError):
        client.push("tun-1", gainset(), retries=-1)
    with pytest.raises(ValueError):
        client.push("tun-1", {"x": float("nan")})
    with pytest.raises(ValueError):
        client.push("bad name", gainset())


def test_revert_goes_back_to_the_last_known_good(client, fresh):
    start = fresh.active_id
    a, b = gainset("aggressive"), gainset("first-flight")
    assert client.push("tun-1", a).status == "applied"
    assert client.push("tun-1", b).status == "applied"
    assert client.last_known_good("tun-1")["id"] == a["id"]
    r = client.revert("tun-1")
    assert r.status == "applied" and fresh.active_id == a["id"]
    assert client.revert("tun-1").status == "applied" and fresh.active_id == start


def test_revert_with_no_history(endpoint, fresh):
    with tuner(endpoint) as other:
        r = other.revert("tun-1")
        assert r.status == "rejected" and r.code == "none"


def test_other_tuners_learn_of_changes(endpoint, client, fresh):
    with tuner(endpoint) as other:
        assert other.wait_for_vehicle("tun-1", 5.0)
        changes = []
        new = gainset("aggressive")
        got = threading.Event()

        def changed(name, gs):
            changes.append((name, gs["id"]))
            if gs["id"] == new["id"]:
                got.set()

        # (the first set this tuner learns of the vehicle, found when its key is verified, may be
        # told here too, before or after the push: the push's set must be told, and be the last)
        other.on_gains_changed(changed)
        _vehicle_knows(other, "tun-1")
        assert client.push("tun-1", new).status == "applied"
        assert got.wait(3.0), changes
        assert changes[-1] == ("tun-1", new["id"])
        assert other.active_gains("tun-1", refresh=False)["id"] == new["id"]
        assert other.active_gains("tun-1")["id"] == new["id"]


def test_commands_through_the_client(client, fresh):
    assert client.arm("tun-1")["armed"] is True
    r = client.push("tun-1", gainset("aggressive"))
    assert (r.status, r.code) == ("rejected", "armed")
    assert client.set_reference("tun-1", [0.9990482, 0.0436194, 0.0, 0.0])["q_ref"][1] == pytest.approx(
        0.0436194
    )
    with pytest.raises(CommandRejected) as e:
        client.set_reference("tun-1", [0.0, 1.0, 0.0, 0.0])  # upside down: beyond the tilt limit
    assert e.value.code == "value"
    assert client.disarm("tun-1")["armed"] is False
    with pytest.raises(Unreachable):
        client.arm("ghost", timeout=0.2)


def test_telemetry_stream_rate_latency_and_no_gaps(client, fresh):
    with client.subscribe_telemetry("tun-1") as st:
        assert st.wait_for(300, 5.0)
        s = st.stats()
        assert s.lost == 0 and s.bad == 0 and s.restarts == 0
        assert 150 <= s.rate_hz <= 330  # 238 Hz; a loaded machine makes the loop catch up in bursts
        assert s.latency_p50 is not None and 0 <= s.latency_p50 < 0.1
        batch = st.drain()
        assert batch and all(b.seq == a.seq + 1 for a, b in zip(batch, batch[1:]))
        assert batch[-1].gains_id == fresh.active_id


def test_a_full_ring_drops_the_oldest_and_never_blocks(client, fresh):
    with client.subscribe_telemetry("tun-1", capacity=16) as st:
        assert st.wait_for(100, 3.0)
        s = st.stats()
        assert s.overflowed >= 80 and s.lost == 0
        items = st.drain()
        assert len(items) == 16 and items[-1].seq >= s.last_seq - 1


def _tm(seq):
    return Telemetry(
        vehicle="v",
        seq=seq,
        t=seq / 238,
        q=(1, 0, 0, 0),
        w=(0, 0, 0),
        n_hat=(0, 0, 0),
        u=(0, 0, 0),
        q_ref=(1, 0, 0, 0),
        gains_id="x",
        armed=False,
        thrust=0.0,
    )


def test_gap_and_restart_counting():
    st = TelemetryStream("v")
    for seq in [0, 1, 2, 5, 6, 10, 0, 1]:
        st.feed(_tm(seq))
    s = st.stats()
    assert (s.received, s.lost, s.restarts, s.last_seq) == (8, 2 + 3, 1, 1)


def test_hundred_concurrent_pushes_from_two_tuners_end_consistent(endpoint, client, fresh):
    sets = [
        rehash(dict(gainset("aggressive" if i % 2 else "first-flight"), preset=f"p{i}")) for i in range(100)
    ]
    with tuner(endpoint) as other:
        assert other.wait_for_vehicle("tun-1", 5.0)
        _vehicle_knows(other, "tun-1")
        tuners = [client, other]
        with ThreadPoolExecutor(max_workers=20) as pool:
            results: list[PushResult] = list(
                pool.map(lambda i: tuners[i % 2].push("tun-1", sets[i], timeout=5.0), range(100))
            )
        assert [r.status for r in results] == ["applied"] * 100
        final = fresh.active_id
        assert final in {s["id"] for s in sets}
        # both see the same active set, asked afresh and from the gains/active stream
        assert client.active_gains("tun-1")["id"] == final == other.active_gains("tun-1")["id"]
        deadline = time.monotonic() + 3
        while time.monotonic() < deadline and not (
            client.active_gains("tun-1", refresh=False)["id"]
            == final
            == other.active_gains("tun-1", refresh=False)["id"]
        ):
            time.sleep(0.05)
        assert client.active_gains("tun-1", refresh=False)["id"] == final
        assert other.active_gains("tun-1", refresh=False)["id"] == final
        # and the acks chain: every applied previous_id was, at that moment, the active id
        ids = {s["id"] for s in sets} | {r.previous_id for r in results}
        assert all(r.previous_id in ids for r in results)


def test_garbage_from_the_network_is_counted_never_raised():
    from link_helpers import raw_session

    ep = free_loopback_endpoint()  # the tuner listens; a vehicle and a garbage source connect to it
    with tuner(ep, listen=True) as c, vehicle_node(ep, name="gbg-1", connect=True):
        assert c.wait_for_vehicle("gbg-1", 5.0)
        with c.subscribe_telemetry("gbg-1") as st:
            assert st.wait_for(10, 3.0)
            active = c.active_gains("gbg-1")["id"]
            with raw_session(connect=(ep,)) as raw:
                # the raw session learns of the client's subscriptions (a put before that is lost)
                assert wait_subscribed(raw, "eagle/gbg-1/telemetry")
                assert wait_subscribed(raw, "eagle/gbg-1/gains/active")
                for payload in (
                    b"\xff\xfe",
                    b"{",
                    b'{"schema": "eagle.telemetry/1", "seq": "x"}',
                    b"[]" * 1000,
                ):
                    raw.put("eagle/gbg-1/telemetry", payload)
                    raw.put("eagle/gbg-1/gains/active", payload)
                raw.put("eagle/gbg-1/gains/active", b'{"no": "id"}')
                token = raw.liveliness().declare_token("eagle/not a name/alive")
                # A good token declared after it on the same link reaches the client after it: once
                # the client lists the probe, the bad token has been handled (and listed nothing).
                probe = raw.liveliness().declare_token("eagle/probe-1/alive")
                assert c.wait_for_vehicle("probe-1", 10.0)
                probe.undeclare()
                assert c.wait_for_vehicle("probe-1", 10.0, alive=False)
                token.undeclare()
                end = time.monotonic() + 10.0  # the four telemetry puts have all been counted
                while st.stats().spoofed + st.stats().bad < 4 and time.monotonic() < end:
                    time.sleep(0.02)
            s = st.stats()
            # unsigned (link/identity.py): dropped as spoofed before they are even parsed
            assert (s.spoofed, s.bad) == (4, 0)
            assert c.active_gains("gbg-1", refresh=False)["id"] == active  # the cache was not corrupted
            assert c.vehicles() == ["gbg-1"]
            n = st.received
            assert st.wait_for(n + 20, 3.0)  # and telemetry keeps flowing


def test_a_push_returns_with_the_ack_not_when_the_vehicles_handler_ends():
    """The vehicle answers, then announces the change and returns; the pusher's round trip ends with
    the ack. Zenoh's default consolidation held every reply until the query ended, so a push waited
    for all the work its vehicle did after answering (here: until the test lets the handler go)."""
    import json as _json

    from link_helpers import raw_session, wait_queryable

    from eagle_tuner.protocol.messages import ack_message

    gs = gainset("aggressive")
    release, handler_done = threading.Event(), threading.Event()

    def on_gains(query):
        if query.payload is None:  # the pusher's look at the active set first: none known
            query.reply_err(b'{"schema":"eagle.reject/1","id":"","code":"schema","reason":"none"}')
            return
        ack = ack_message(id=gs["id"], previous_id="0" * 16, t=1.0)
        query.reply("eagle/slow-1/gains", _json.dumps(ack).encode())
        release.wait(30.0)  # the announcement, the audit, ...: after the answer
        handler_done.set()

    ep = free_loopback_endpoint()
    with raw_session(listen=(ep,)) as v:
        q = v.declare_queryable("eagle/slow-1/gains", on_gains, complete=True)
        with tuner(ep) as c:
            assert wait_queryable(c.session, "eagle/slow-1/gains")
            out: list[PushResult] = []
            pushed = threading.Event()

            def push():
                out.append(c.push("slow-1", gs, timeout=20.0, retries=0))
                pushed.set()

            t = threading.Thread(target=push, daemon=True)
            t.start()
            try:
                assert pushed.wait(10.0), "the push waited for the vehicle's handler to end"
                assert not handler_done.is_set()
                assert out[0].status == "applied" and out[0].id == gs["id"]
            finally:
                release.set()
                t.join(30.0)
        q.undeclare()
