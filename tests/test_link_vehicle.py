"""link/vehicle.py on real Zenoh sessions: every reject code, bad bytes, idempotency, atomic swaps, commands.

One simulated vehicle per module (a node costs ~0.4 s to start); each test leaves it disarmed with
its initial gains, which the `vehicle` fixture checks and restores.
"""

import json
import threading
import time

import numpy as np
import pytest
from browser_helpers import wait_for
from link_helpers import (
    free_loopback_endpoint,
    gainset,
    raw_session,
    rehash,
    spawn_cli,
    vehicle_node,
    wait_queryable,
)

from eagle_tuner.core import gainset as core_gainset
from eagle_tuner.link.airframe import Airframe, AirframeSample, SimulatedAirframe
from eagle_tuner.link.config import LinkConfig
from eagle_tuner.link.identity import Verifier
from eagle_tuner.link.stream import TelemetryStream
from eagle_tuner.link.vehicle import VehicleNode


@pytest.fixture(scope="module")
def endpoint():
    return free_loopback_endpoint()


@pytest.fixture(scope="module")
def node(endpoint):
    # Many pushes by many tests: this vehicle takes them all (the rate limit: test_link_attacks.py).
    with vehicle_node(endpoint, name="veh-t", k_limit=500.0, rate_limits=None) as n:
        yield n


@pytest.fixture(scope="module")
def raw(endpoint, node):
    with raw_session(connect=(endpoint,)) as s:
        _wait_peer(s, node.name)
        yield s


@pytest.fixture()
def vehicle(node, raw):
    initial = node.active
    yield node
    node.disarm()
    if node.active_id != initial["id"]:
        assert _push(raw, node, json.dumps(initial).encode())[0] is True


def _get(raw, key, payload=None, timeout=2.0):
    kw = {"timeout": timeout}
    if payload is not None:
        kw.update(payload=payload, encoding="application/json")
    replies = list(raw.get(key, **kw))
    assert len(replies) == 1, f"exactly one reply expected, got {len(replies)}"
    r = replies[0]
    if r.ok is not None:
        return True, json.loads(r.ok.payload.to_bytes())
    return False, json.loads(r.err.payload.to_bytes())


def _push(raw, node, payload: bytes):
    return _get(raw, node.keys.gains, payload)


def _rejected(raw, node, payload: bytes, code: str):
    before = node.active_id
    ok, body = _push(raw, node, payload)
    assert ok is False, body
    assert body["schema"] == "eagle.reject/1" and body["code"] == code, body
    assert isinstance(body["reason"], str) and body["reason"]
    assert node.active_id == before  # validation before anything changes
    return body


def _subscribe(raw, node):
    st = TelemetryStream(node.name)
    st.set_identity("verified", Verifier(node._signer.public))  # believe what this node signed
    st.listen(lambda cb: raw.declare_subscriber(node.keys.telemetry, cb))
    return st


def test_plain_get_returns_the_active_set_and_info(vehicle, raw):
    ok, gs = _get(raw, vehicle.keys.gains)
    assert ok and gs["id"] == vehicle.active_id and core_gainset.gainset_id(gs) == gs["id"]
    ok, info = _get(raw, vehicle.keys.info)
    assert ok and info["schema"] == "eagle.info/1" and info["fs"] == 238.0
    assert (
        info["apply_policy"] == "disarmed_only" and info["k_limit"] == 500.0 and info["kind"] == "simulated"
    )


def test_apply_then_idempotent_resend(vehicle, raw):
    new = gainset("aggressive")
    first_active = vehicle.active_id
    ok, ack = _push(raw, vehicle, json.dumps(new).encode())
    assert ok and ack == {
        **ack,
        "schema": "eagle.ack/1",
        "status": "applied",
        "id": new["id"],
        "previous_id": first_active,
    }
    applied = vehicle.stats["applied"]
    ok, again = _push(raw, vehicle, json.dumps(new).encode())
    assert ok and again["status"] == "applied" and again["previous_id"] == first_active
    assert vehicle.stats["applied"] == applied and vehicle.active_id == new["id"]


@pytest.mark.parametrize(
    "payload",
    [
        b"\x00\xff\xfegarbage",
        b'{"schema": ',
        b"[1, 2, 3]",
        b"42",
        b'"gains"',
        b'{"schema": "eagle.gains/1", "id": NaN}',
    ],
)
def test_garbage_is_a_schema_reject(vehicle, raw, payload):
    _rejected(raw, vehicle, payload, "schema")


def test_wrong_schema_and_missing_fields(vehicle, raw):
    gs = gainset()
    _rejected(raw, vehicle, json.dumps({**gs, "schema": "eagle.gains/2"}).encode(), "schema")
    for key in ("K", "L", "fs", "observer", "id"):
        body = {k: v for k, v in gs.items() if k != key}
        _rejected(raw, vehicle, json.dumps(body).encode(), "schema")
    _rejected(raw, vehicle, json.dumps({**gs, "observer": "kalman"}).encode(), "schema")


def test_huge_payload_is_refused_unread(vehicle, raw):
    gs = gainset()
    huge = dict(gs, provenance={"padding": "x" * (300 * 1024)})
    body = _rejected(raw, vehicle, json.dumps(rehash(huge)).encode(), "schema")
    assert "262144" in body["reason"]


@pytest.mark.parametrize(
    "key,value",
    [
        ("K", [[0.0] * 9] * 2),
        ("L", [[0.0] * 5] * 9),
        ("Ad", [[1, 2], [3]]),
        ("u_max", [0.2, 0.2]),
        ("K", [["a"] * 9] * 3),
        ("Bd", [[True] * 3] * 9),
    ],
)
def test_wrong_shapes(vehicle, raw, key, value):
    _rejected(raw, vehicle, json.dumps(rehash({**gainset(), key: value})).encode(), "shape")


def test_non_finite_numbers(vehicle, raw):
    # JSON has no NaN, but 1e400 parses to inf: a vehicle must not take it
    obj = gainset()
    obj["K"][0][0] = "__INF__"
    text = json.dumps(obj).replace('"__INF__"', "1e400")
    _rejected(raw, vehicle, text.encode(), "non_finite")


def test_integrity(vehicle, raw):
    gs = gainset()
    gs["K"][0][0] *= 1.001  # a changed number must change the id
    _rejected(raw, vehicle, json.dumps(gs).encode(), "integrity")


def test_rate(vehicle, raw):
    _rejected(raw, vehicle, json.dumps(rehash({**gainset(), "fs": 200.0})).encode(), "rate")


def test_limit(vehicle, raw):
    gs = gainset()
    K = np.array(gs["K"])
    K[0, 0] = 600.0  # beyond this vehicle's k_limit of 500
    _rejected(raw, vehicle, json.dumps(rehash({**gs, "K": K.tolist()})).encode(), "limit")
    _rejected(raw, vehicle, json.dumps(rehash({**gs, "u_max": [0.2, -0.1, 0.1]})).encode(), "limit")


def test_unstable_and_observer_unstable(vehicle, raw):
    gs = gainset()
    _rejected(raw, vehicle, json.dumps(rehash({**gs, "K": [[0.0] * 9] * 3})).encode(), "unstable")
    _rejected(raw, vehicle, json.dumps(rehash({**gs, "L": [[0.0] * 6] * 9})).encode(), "observer_unstable")


def test_armed_vehicle_refuses_new_gains_but_answers_a_retry_of_the_active_set(vehicle, raw):
    active = vehicle.active
    _get(raw, vehicle.keys.cmd, json.dumps({"schema": "eagle.cmd/1", "cmd": "arm"}).encode())
    assert vehicle.airframe.armed
    _rejected(raw, vehicle, json.dumps(gainset("aggressive", allow_in_flight=True)).encode(), "armed")
    ok, ack = _push(raw, vehicle, json.dumps(active).encode())
    assert ok and ack["id"] == active["id"]  # idempotent: nothing would change


def test_in_flight_policy_needs_the_sets_permission_too(endpoint):
    with vehicle_node(free_loopback_endpoint(), name="veh-f", policy="in_flight") as n:
        with raw_session(connect=(n.link.listen[0],)) as raw:
            _wait_peer(raw, "veh-f")
            n.arm()
            _rejected(raw, n, json.dumps(gainset("aggressive")).encode(), "armed")
            ok, ack = _push(raw, n, json.dumps(gainset("aggressive", allow_in_flight=True)).encode())
            assert ok and ack["status"] == "applied"


def test_bad_messages_never_stall_the_loop(vehicle, raw):
    st = _subscribe(raw, vehicle)
    bad = [b"\xff" * 100, b"{", json.dumps({"schema": "eagle.gains/1"}).encode(), b" " * (400 * 1024)]
    sent = [0] * len(bad)
    stop = threading.Event()

    def flood(i: int, payload: bytes) -> None:
        while not stop.is_set() and sent[i] < 5000:  # bounded in count as well as in time
            _push(raw, vehicle, payload)
            sent[i] += 1

    threads = [threading.Thread(target=flood, args=(i, p)) for i, p in enumerate(bad)]
    try:
        assert st.wait_for(20, 3.0)
        for t in threads:
            t.start()
        wait_for(lambda: sum(sent) >= 20, 30.0)
        # While the bad requests go on, the loop goes on: 238 samples (a second of them) arrive
        # while the flood still runs. Judged on what arrives, not on a rate over wall-clock time,
        # which a loaded machine can break (and samples in flight when a short flood ends, too).
        before_samples, before_sent = st.received, sum(sent)
        assert st.wait_for(before_samples + 238, 30.0), "the loop stalled while bad requests were handled"
        assert sum(sent) > before_sent, "the flood was over before the samples came"
        print(f"\n{sum(sent)} bad requests; {sum(sent) - before_sent} while the 238 samples came")
        stop.set()
        for t in threads:
            t.join(30)
        assert st.wait_for(st.received + 238, 30.0), "the loop stalled after the bad requests"
        s = st.stats()
        assert s.lost == 0 and s.bad == 0
        assert vehicle.stats["handler_errors"] == 0
    finally:
        stop.set()
        for t in threads:
            if t.is_alive():
                t.join(30)
        st.close()


class CheckedAirframe(SimulatedAirframe):
    """Checks, on the loop thread, each sample's gains_id against the controller the stepper ran
    (`running`), through the Airframe interface's sample callback."""

    def __init__(self, *a, **kw):
        super().__init__(*a, **kw)
        self.seen, self.mismatches = [], []

    def start(self, on_sample):
        def checked(sample):
            ran = self.running
            if ran.id != sample.gains_id:
                self.mismatches.append((sample.seq, ran.id, sample.gains_id))
            self.seen.append(sample.gains_id)
            on_sample(sample)

        super().start(checked)


def test_swap_is_atomic_at_a_sample_boundary():
    """During 40 alternating pushes, every sample ran entirely on the set its telemetry names."""
    from eagle_tuner.core import presets

    ep = free_loopback_endpoint()
    p = presets.load("eagle-2018")
    airframe = CheckedAirframe(p.params)
    node = VehicleNode(
        airframe,
        gainset(),
        name="veh-a",
        policy="in_flight",
        link=LinkConfig(listen=(ep,)),
        rate_limits=None,  # 40 pushes in quick succession: the swap is tested, not the limit
    )
    node.start()
    try:
        node.arm()  # the stepper only runs armed
        a, b = gainset("aggressive", allow_in_flight=True), gainset("first-flight", allow_in_flight=True)
        with raw_session(connect=(ep,)) as raw:
            _wait_peer(raw, "veh-a")
            for i in range(40):
                ok, _ = _push(raw, node, json.dumps(a if i % 2 == 0 else b).encode())
                assert ok
                time.sleep(0.002 * (i % 5))
            time.sleep(0.05)
    finally:
        node.close()
    assert not airframe.mismatches
    switches = sum(1 for x, y in zip(airframe.seen, airframe.seen[1:]) if x != y)
    assert switches >= 10  # the pushes really landed between samples


def test_commands_arm_disarm_reference_kick_reset(vehicle, raw):
    st = _subscribe(raw, vehicle)
    try:

        def cmd(**c):
            return _get(raw, vehicle.keys.cmd, json.dumps({"schema": "eagle.cmd/1", **c}).encode())

        ok, r = cmd(cmd="arm")
        assert ok and r["schema"] == "eagle.cmd_ack/1" and r["armed"] is True
        q = [0.9961947, 0.0871557, 0.0, 0.0]  # 10 degrees of roll
        ok, r = cmd(cmd="set_ref", q_ref=q)
        assert ok and r["q_ref"] == pytest.approx(q, abs=1e-6)
        # The simulated vehicle follows the reference (seconds of simulated time, however long the
        # machine takes to run them; it settled within 1.2 s on a quiet one).
        end = time.monotonic() + 20.0
        while time.monotonic() < end and not (
            (last := st.latest()) is not None and last.armed and abs(last.q[1] - q[1]) <= 0.02
        ):
            time.sleep(0.02)
        last = st.latest()
        assert last.armed and last.q_ref == pytest.approx(q, abs=1e-6)
        assert last.q[1] == pytest.approx(q[1], abs=0.02)  # the simulated vehicle followed the reference
        ok, r = cmd(cmd="kick", torque=[0.3, 0, 0], duration=0.05)
        assert ok
        ok, r = cmd(cmd="reset")
        assert ok
        for bad, code in [
            ({"cmd": "fly"}, "schema"),
            ({"cmd": "set_ref", "q_ref": [3, 0, 0, 0]}, "value"),
            ({"cmd": "kick", "torque": [0, 0, 0], "duration": -1}, "value"),
        ]:
            ok, r = cmd(**bad)
            assert not ok and r["schema"] == "eagle.reject/1" and r["code"] == code
        ok, r = _get(raw, vehicle.keys.cmd, b"\xff\x00")
        assert not ok and r["code"] == "schema"
        ok, r = cmd(cmd="disarm")
        assert ok and r["armed"] is False
        # a sample is believed once its batch's signature arrived (link/identity.py: up to ~20 ms)
        end = time.monotonic() + 2.0
        while st.latest().armed and time.monotonic() < end:
            time.sleep(0.01)
        assert st.latest().armed is False and st.latest().u == (0.0, 0.0, 0.0)
        assert st.stats().lost == 0
    finally:
        st.close()


class FixedAirframe(Airframe):
    """The smallest real `Airframe` a companion computer could write: a fixed-rate thread reporting a
    constant attitude, applying whatever it is given. Used to show the node needs nothing else."""

    kind = "hardware"

    def __init__(self):
        self.applied = []
        self._armed = False
        self._stop = threading.Event()

    fs = property(lambda self: 238.0)
    armed = property(lambda self: self._armed)

    def start(self, on_sample):
        def loop():
            seq = 0
            while not self._stop.wait(1 / 238):
                on_sample(
                    AirframeSample(
                        seq=seq,
                        t=seq / 238,
                        q=(1, 0, 0, 0),
                        w=(0, 0, 0),
                        n_hat=(0, 0, 0),
                        u=(0, 0, 0),
                        q_ref=(1, 0, 0, 0),
                        gains_id=self.applied[-1].id,
                        armed=self._armed,
                        thrust=0.0,
                    )
                )
                seq += 1

        self._t = threading.Thread(target=loop, daemon=True)
        self._t.start()

    def stop(self):
        self._stop.set()
        self._t.join(2)

    def apply(self, controller):
        self.applied.append(controller)

    def arm(self):
        self._armed = True

    def disarm(self):
        self._armed = False

    def set_reference(self, q_ref):
        pass


def test_a_hardware_airframe_plugs_in_and_refuses_kicks():
    ep = free_loopback_endpoint()
    af = FixedAirframe()
    node = VehicleNode(af, gainset(), name="hw-1", link=LinkConfig(listen=(ep,)))
    node.start()
    try:
        with raw_session(connect=(ep,)) as raw:
            _wait_peer(raw, "hw-1")
            ok, info = _get(raw, node.keys.info)
            assert ok and info["kind"] == "hardware"
            ok, r = _get(
                raw,
                node.keys.cmd,
                json.dumps(
                    {"schema": "eagle.cmd/1", "cmd": "kick", "torque": [0.1, 0, 0], "duration": 0.1}
                ).encode(),
            )
            assert not ok and r["code"] == "unsupported"
            new = gainset("aggressive")
            ok, _ = _push(raw, node, json.dumps(new).encode())
            assert ok and af.applied[-1].id == new["id"]
            assert isinstance(af.applied[-1], core_gainset.Controller)
    finally:
        node.close()


def test_the_initial_set_must_pass_the_vehicles_rules():
    with pytest.raises(core_gainset.Rejected) as e:
        VehicleNode(FixedAirframe(), gainset(), name="hw-2", k_limit=1.0)
    assert e.value.code == "limit"


def _wait_peer(raw, name: str, timeout=5.0):
    """Linked to the vehicle `name`, and routed: its gains queryable is known (a get then reaches it)."""
    end = time.monotonic() + timeout
    while not list(raw.info.peers_zid()):
        assert time.monotonic() < end, "no peer"
        time.sleep(0.02)
    assert wait_queryable(raw, f"eagle/{name}/gains", timeout), f"{name}'s gains queryable never matched"


def test_decimated_telemetry_keeps_seq_contiguous():
    ep = free_loopback_endpoint()
    with vehicle_node(ep, name="veh-d", decimation=4) as n:
        with raw_session(connect=(ep,)) as raw:
            _wait_peer(raw, "veh-d")
            st = _subscribe(raw, n)
            try:
                assert st.wait_for(60, 3.0)
                s = st.stats()
                assert s.lost == 0 and 40 <= s.rate_hz <= 80  # 238 / 4 = 59.5 Hz
            finally:
                st.close()
            ok, info = _get(raw, n.keys.info)
            assert ok and info["decimation"] == 4
    with pytest.raises(ValueError, match="decimation"):
        VehicleNode(FixedAirframe(), gainset(), name="veh-e", decimation=0)


# -- issue 11: a vehicle that cannot be talked into flipping ---------------------------------------


def _cmd(raw, node, cmd, **fields):
    return _get(raw, node.keys.cmd, json.dumps({"schema": "eagle.cmd/1", "cmd": cmd, **fields}).encode())


def test_a_forged_model_is_refused_model(vehicle, raw):
    """Ad = 0.99 Ad, Bd = 0, K = -K_good (id recomputed) was `applied` and flipped the armed vehicle."""
    gs = gainset()
    forged = rehash(
        {
            **gs,
            "Ad": (0.99 * np.array(gs["Ad"])).tolist(),
            "Bd": np.zeros((9, 3)).tolist(),
            "K": (-np.array(gs["K"])).tolist(),
        }
    )
    body = _rejected(raw, vehicle, json.dumps(forged).encode(), "model")
    assert body["id"] == forged["id"] and "own model" in body["reason"]
    assert vehicle.rejects.get("model", 0) >= 1


def test_gains_of_999_on_the_vehicles_own_matrices_are_unstable():
    gs = gainset()
    K = 999.0 * np.random.default_rng(2).choice([-1.0, 1.0], size=(3, 9))
    with vehicle_node(free_loopback_endpoint(), name="veh-999", k_limit=1000.0) as n:
        with raw_session(connect=(n.link.listen[0],)) as raw:
            _wait_peer(raw, "veh-999")
            _rejected(raw, n, json.dumps(rehash({**gs, "K": K.tolist()})).encode(), "unstable")


def test_u_max_is_applied_every_sample_and_bounded_by_the_physical_limit(vehicle, raw):
    gs = gainset()
    _rejected(raw, vehicle, json.dumps(rehash({**gs, "u_max": [1e300, 0.2, 0.1]})).encode(), "limit")
    tight = rehash({**gs, "u_max": [0.01, 0.01, 0.01]})
    ok, ack = _push(raw, vehicle, json.dumps(tight).encode())
    assert ok, ack
    st = _subscribe(raw, vehicle)
    try:
        assert _cmd(raw, vehicle, "arm")[0]
        # 30 degrees of roll: the unclamped loop asks for |u| of about 0.3 here
        ok, _ = _cmd(
            raw, vehicle, "set_ref", q_ref=[float(np.cos(np.pi / 12)), float(np.sin(np.pi / 12)), 0, 0]
        )
        assert ok
        # Over 200 armed samples at the limit (counted, where a fixed 1.5 s could hold fewer on a
        # loaded machine).
        samples = []
        end = time.monotonic() + 30.0
        while len(samples) <= 200 and time.monotonic() < end:
            samples += [tm for tm in st.drain() if tm.armed and tm.gains_id == tight["id"]]
            time.sleep(0.02)
        assert len(samples) > 200
        peak = max(max(abs(u) for u in tm.u) for tm in samples)
        assert peak <= 0.01 + 1e-12, peak
        assert peak > 0.009  # the loop did push against the limit
        assert vehicle.stats["u_max_violations"] == 0
    finally:
        st.close()
        _cmd(raw, vehicle, "set_ref", q_ref=[1.0, 0.0, 0.0, 0.0])
        _cmd(raw, vehicle, "disarm")


@pytest.mark.parametrize("key", ["author", "preset"])
def test_a_lone_surrogate_or_long_text_is_refused_schema(vehicle, raw, key):
    gs = gainset()
    for value in ("\ud800", "x" * 201):
        payload = json.dumps(rehash({**gs, key: value})).encode()  # "\ud800" as a JSON escape
        assert b"\\ud800" in payload or value != "\ud800"
        body = _rejected(raw, vehicle, payload, "schema")
        assert key in body["reason"]


def test_a_model_update_is_explicit_refused_armed_and_logged():
    from eagle_tuner.core import presets
    from eagle_tuner.core.design import design

    p = presets.load("eagle-2018")
    heavier = p.params.as_dict()
    heavier["airframe"]["Ixx"] *= 1.2
    from eagle_tuner.core.params import Parameters

    new_params = Parameters.from_dict(heavier)
    redesigned = core_gainset.build(design(new_params, p.control, p.observer), preset="after-fit")
    with vehicle_node(free_loopback_endpoint(), name="veh-m") as n:
        with raw_session(connect=(n.link.listen[0],)) as raw:
            _wait_peer(raw, "veh-m")
            old_model = n.model.id
            # a set designed on other parameters is not a model update
            _rejected(raw, n, json.dumps(redesigned).encode(), "model")
            n.arm()
            ok, body = _cmd(raw, n, "set_model", params=heavier, source="fit of flight 3")
            assert not ok and body["code"] == "armed"
            assert n.model.id == old_model
            n.disarm()
            ok, body = _cmd(raw, n, "set_model", params={"airframe": {"Ixx": -1.0}})
            assert not ok and body["code"] == "value"
            ok, ack = _cmd(raw, n, "set_model", params=heavier, source="fit of flight 3")
            assert ok, ack
            assert ack["previous_model_id"] == old_model and ack["model_id"] == n.model.id != old_model
            assert n.stats["model_updates"] == 1 and n.model_log[-1]["source"] == "set_model: fit of flight 3"
            ok, info = _get(raw, n.keys.info)
            assert info["model_id"] == n.model.id and info["model_updates"] == 1
            ok, ack = _push(raw, n, json.dumps(redesigned).encode())
            assert ok and ack["id"] == redesigned["id"]
            # the old design no longer matches this vehicle's model
            _rejected(raw, n, json.dumps(gainset()).encode(), "model")


def _rss_mb(pid: int) -> float:
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    raise AssertionError("no VmRSS")


def test_an_oversized_get_is_never_buffered_by_the_vehicle():
    """Three 40 MB gets once left the vehicle process ~47 MB bigger (1000 MB ones: 2.2 GB): Zenoh
    buffered each whole message before the handler's 256 KiB check. Now the session drops it."""
    ep = free_loopback_endpoint()
    with spawn_cli("vehicle", "--name", "big-1", "--listen", ep, "--no-noise", ready="up") as proc:
        with raw_session(connect=(ep,)) as raw:
            _wait_peer(raw, "big-1")
            time.sleep(0.5)
            before = _rss_mb(proc.pid)
            for _ in range(3):
                replies = list(raw.get("eagle/big-1/gains", payload=b"x" * (40 << 20), timeout=1.0))
                assert all(r.ok is None for r in replies)  # never applied; dropped unread
            grown = _rss_mb(proc.pid) - before
            assert grown < 10.0, f"the vehicle grew {grown:.1f} MB"
            ok, ack = _get(raw, "eagle/big-1/gains", json.dumps(gainset("aggressive")).encode())
            assert ok and ack["status"] == "applied"


def test_a_400_digit_integer_is_a_reject_not_an_internal_error(vehicle, raw):
    gs = gainset()
    K = [list(r) for r in gs["K"]]
    K[0][0] = 10**400
    body = _rejected(raw, vehicle, json.dumps(rehash({**gs, "K": K})).encode(), "non_finite")
    assert "internal error" not in body["reason"]
    assert vehicle.stats["handler_errors"] == 0
