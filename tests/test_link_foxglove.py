"""Live telemetry in Foxglove (link/foxglove_live.py, `eagle-tuner telemetry --foxglove`).

A real simulated vehicle publishes over real Zenoh on loopback; the bridge (foxglove-sdk's own
server) serves it; the client here speaks Foxglove's WebSocket protocol (the messages of
``foxglove.websocket.v1`` under the subprotocol name ``foxglove.sdk.v1``) with the `websockets`
package as Foxglove does: it reads the advertised channels and their JSON Schemas, subscribes, and decodes
the binary message frames (opcode 1, subscription id u32, log time u64, payload).
"""

from __future__ import annotations

import json
import re
import sys
import threading
import time

import numpy as np
import pytest
from foxglove_helpers import FoxgloveClient
from link_helpers import Proc, free_loopback_endpoint, tuner, vehicle_node

from eagle_tuner.link.foxglove_live import FoxgloveBridge, FoxgloveError, parse_address
from eagle_tuner.protocol.messages import Telemetry
from eagle_tuner.protocol.schemas import GAINS_SCHEMA, TELEMETRY_SCHEMA

FS = 238.0


def test_addresses_default_to_loopback_and_bad_ones_are_refused():
    assert parse_address(None) == ("127.0.0.1", 8765)
    assert parse_address("") == ("127.0.0.1", 8765)
    assert parse_address(":0") == ("127.0.0.1", 0)
    assert parse_address("9000") == ("127.0.0.1", 9000)
    assert parse_address("localhost:9001") == ("localhost", 9001)
    assert parse_address("[::1]:9002") == ("::1", 9002)
    assert parse_address("10.0.0.5:9000", allow_remote=True) == ("10.0.0.5", 9000)
    for bad, field in (
        ("0.0.0.0:8765", "foxglove host"),
        ("127.0.0.1:70000", "foxglove port"),
        ("x:y", "foxglove"),
    ):
        with pytest.raises(FoxgloveError) as e:
            parse_address(bad)
        assert e.value.field == field and "expected" in str(e.value)


def _tm(seq: int, **kw) -> Telemetry:
    fields = dict(
        vehicle="sim-1", seq=seq, t=seq / FS, q=(1, 0, 0, 0), w=(0.1, 0, 0), n_hat=(0, 0, 0),
        u=(0.01, 0, 0), q_ref=(1, 0, 0, 0), gains_id="abc", armed=True, thrust=0.5, recv=1e9 + seq / FS,
    )  # fmt: skip
    fields.update(kw)
    return Telemetry(**fields)


def test_the_vehicles_given_are_advertised_before_any_sample():
    # made before the server starts, so a client connecting as the first sample comes cannot meet
    # the SDK's advertise/subscribe race (module doc)
    with FoxgloveBridge("127.0.0.1", 0, vehicles=("sim-1",)) as fx:
        assert fx.channels() == ["eagle/sim-1/gains/active", "eagle/sim-1/telemetry"]
        fox = FoxgloveClient(fx.url)
        try:
            ch = fox.wait_channel("eagle/sim-1/telemetry", 30.0)
            assert json.loads(ch["schema"]) == TELEMETRY_SCHEMA
            assert "eagle/sim-1/gains/active" in fox.channels
        finally:
            fox.close()
    with pytest.raises(FoxgloveError) as e:
        FoxgloveBridge("127.0.0.1", 0, vehicles=("no/such",))
    assert e.value.field == "vehicle" and e.value.value == "no/such"


def test_a_bad_sample_is_counted_and_skipped_not_fatal():
    with FoxgloveBridge("127.0.0.1", 0) as fx:
        assert fx.write_telemetry(_tm(1))  # nobody subscribed: counted as idle, not encoded
        assert fx.idle == 1 and fx.messages == 0
        assert not fx.write_gains("no/such vehicle", {"schema": "eagle.gains/1"})
        assert fx.skipped == 1 and "vehicle" in fx.last_skip
        assert fx.channels() == ["eagle/sim-1/telemetry"]
        fox = FoxgloveClient(fx.url)
        try:
            fox.wait_channel("eagle/sim-1/telemetry", 30.0)
            fox.subscribe("eagle/sim-1/telemetry", 1)
            end = time.monotonic() + 30.0
            seq = 2
            while fx.messages == 0 and time.monotonic() < end:  # the subscription reaches the server
                fx.write_telemetry(_tm(seq))
                seq += 1
                time.sleep(0.01)
            assert not fx.write_telemetry(_tm(seq, w=(float("nan"), 0, 0)))  # strict JSON: refused
            assert fx.skipped == 2
            fx.write_telemetry(_tm(seq + 1))
            got = fox.messages(fx.messages, timeout=30.0)
        finally:
            fox.close()
    assert got and got[-1][2]["seq"] == seq + 1 and got[-1][1] == int((1e9 + (seq + 1) / FS) * 1e9)
    assert all(m["seq"] != seq for _t, _ns, m in got)
    assert not fx.write_telemetry(_tm(1))  # closed: refused quietly


def _pump(stream, fx: FoxgloveBridge, stop: threading.Event) -> None:
    while not stop.wait(0.01):
        for tm in stream.drain():
            fx.write_telemetry(tm)


def test_a_foxglove_client_receives_238_hz_telemetry_of_a_real_vehicle():
    ep = free_loopback_endpoint()
    stop = threading.Event()
    with vehicle_node(ep) as node, tuner(ep) as client, FoxgloveBridge("127.0.0.1", 0) as fx:
        assert fx.host == "127.0.0.1" and fx.port > 0
        stream = client.subscribe_telemetry(node.name, capacity=65536)
        assert stream.wait_for(10, timeout=60.0), "no telemetry from the simulated vehicle"
        gs = client.active_gains(node.name, timeout=10.0)
        assert gs is not None
        fx.write_gains(node.name, gs)
        pump = threading.Thread(target=_pump, args=(stream, fx, stop), daemon=True)
        pump.start()
        fox = FoxgloveClient(fx.url)
        try:
            ch = fox.wait_channel("eagle/sim-1/telemetry", 30.0)
            assert fox.server_info is not None and fox.server_info["name"] == "eagle_tuner"
            assert ch["encoding"] == "json" and ch["schemaName"] == "eagle.telemetry/1"
            assert ch["schemaEncoding"] == "jsonschema" and json.loads(ch["schema"]) == TELEMETRY_SCHEMA
            gch = fox.wait_channel("eagle/sim-1/gains/active", 30.0)
            assert json.loads(gch["schema"]) == GAINS_SCHEMA
            fox.subscribe("eagle/sim-1/telemetry", 1)
            fox.subscribe("eagle/sim-1/gains/active", 2)
            got = fox.messages(int(2 * FS), timeout=60.0)
        finally:
            fox.close()
            stop.set()
            pump.join(5.0)
    tel = [m for topic, _ns, m in got if topic == "eagle/sim-1/telemetry"]
    gains = [m for topic, _ns, m in got if topic == "eagle/sim-1/gains/active"]
    assert len(tel) >= FS, f"{len(tel)} telemetry messages: expected at least one second's worth"
    assert gains and gains[0]["id"] == gs["id"]  # the active gains, resent to the new subscriber
    seq = np.array([m["seq"] for m in tel])
    t = np.array([m["t"] for m in tel])
    # Every control sample, not a decimated stream: consecutive seq, 1/238 s apart on the vehicle clock.
    assert np.mean(np.diff(seq) == 1) >= 0.95, np.unique(np.diff(seq), return_counts=True)
    assert abs(np.median(np.diff(t)) - 1 / FS) < 1e-6
    first = tel[0]
    assert set(TELEMETRY_SCHEMA["required"]) <= set(first) and first["vehicle"] == "sim-1"
    assert abs(np.linalg.norm(first["q"]) - 1) < 1e-6


def test_the_telemetry_command_serves_foxglove_until_stopped():
    ep = free_loopback_endpoint()
    with vehicle_node(ep) as node:
        proc = Proc(
            [sys.executable, "-m", "eagle_tuner", "telemetry", "--vehicle", node.name, "--connect", ep,
             "--foxglove", "127.0.0.1:0", "--duration", "120", "--quiet", "--no-audit"]
        )  # fmt: skip
        try:
            line = proc.wait_line("foxglove: serving", timeout=90.0)
            url = re.search(r"ws://127\.0\.0\.1:\d+", line)
            assert url, line
            fox = FoxgloveClient(url.group(0))
            try:
                fox.wait_channel("eagle/sim-1/telemetry", 60.0)
                fox.subscribe("eagle/sim-1/telemetry", 7)
                got = fox.messages(100, timeout=60.0)
            finally:
                fox.close()
        finally:
            rc = proc.stop()
    assert len(got) == 100 and all(m["vehicle"] == "sim-1" for _t, _ns, m in got)
    assert rc == 0, proc.output()
    assert re.search(r"served \d+ messages to Foxglove", proc.output()), proc.output()


def test_the_telemetry_command_refuses_a_remote_foxglove_host_without_allow_remote():
    proc = Proc(
        [sys.executable, "-m", "eagle_tuner", "telemetry", "--vehicle", "sim-1", "--foxglove", "0.0.0.0:0",
         "--no-audit"]
    )  # fmt: skip
    rc = proc.p.wait(timeout=60)
    out = proc.p.stdout.read() if proc.p.stdout else ""
    assert rc == 2 and "--foxglove" in out and "loopback" in out, out
