"""Hardware in the loop on the Zenoh link: the C flight controller (its own process) flying the
simulated airframe, behind a SerialAirframe and the VehicleNode every vehicle uses, driven by a real
TunerClient; and the commands `eagle-tuner hil`, `eagle-tuner vehicles`, `eagle-tuner firmware`
and `eagle-tuner vehicle --serial`.

The Zenoh protocol does not change: a tuner tells this vehicle from a simulated one only by its
kind. What only a flight controller of its own adds is checked here too: a set the node accepts on
its (updated) model is still refused by the C code on the controller's own model, and a cut line
makes the vehicle unreachable while the old set flies.
"""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
from fault_line import FaultLine
from link_helpers import free_loopback_endpoint, run_cli, spawn_cli, tuner

from eagle_tuner.core import gainset, presets
from eagle_tuner.core import quaternion as quat
from eagle_tuner.firmware import wire
from eagle_tuner.link.config import LinkConfig
from eagle_tuner.link.hil import HilVehicle

pytestmark = [
    pytest.mark.timeout(300),
    pytest.mark.skipif(shutil.which("cc") is None, reason="needs a C compiler (CI installs gcc)"),
]


def wait_for(cond, timeout: float, what: str = "condition"):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        v = cond()
        if v:
            return v
        time.sleep(0.01)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return tmp_path_factory.mktemp("fc-cache")


def design_gs(q0: float = 300.0, **changes) -> dict:
    p = presets.load("eagle-2018").with_value("control.Q[0]", q0)
    for key, value in changes.items():
        p = p.with_value(key, value)
    return gainset.build(p.design(), preset="hil-test", author="test")


def _latest_id(stream) -> str | None:
    tm = stream.latest()
    return tm.gains_id if tm is not None else None


def test_a_hil_vehicle_is_a_vehicle_like_any_other_and_its_controller_judges_on_its_own_model(cache):
    ep = free_loopback_endpoint()
    with HilVehicle("hil-1", link=LinkConfig(listen=(ep,)), cache=cache) as hil, tuner(ep) as client:
        assert client.wait_for_vehicle("hil-1", 15.0)
        info = client.info("hil-1")
        assert info.kind == "hardware-in-the-loop" and info.fs == 238.0
        stream = client.subscribe_telemetry("hil-1")
        assert stream.wait_for(200, 15.0)
        first = stream.latest()
        assert first.gains_id == hil.initial["id"] and not first.armed
        a = hil.airframe
        # A push: applied by the C core, which computed the id of the bytes it received.
        gs = design_gs(300.0)
        r = client.push("hil-1", gs, timeout=5.0)
        assert r.status == "applied" and r.id == gs["id"], r
        c = gainset.validate(gs, gainset.VehicleRules(model=hil.node.model))
        assert a.last_result.applied and a.last_result.wire_id == wire.wire_id(wire.gain_bytes(c))
        wait_for(lambda: _latest_id(stream) == gs["id"], 5.0, "telemetry from the new set")
        # Armed, stepped, and the loop the controller closes holds the reference.
        client.arm("hil-1")
        client.set_reference("hil-1", quat.from_rpy(np.radians(10.0), 0.0, 0.0))
        wait_for(lambda: (tm := stream.latest()).armed and tm.q_ref[1] > 0.08, 5.0, "armed, new reference")
        time.sleep(1.5)  # let it settle: a 10 degree step rises in ~0.3 s
        truth = hil.plant.truth
        roll = np.degrees(quat.to_rpy(truth[0:4])[0])
        assert 7.0 < roll < 13.0, roll
        client.disarm("hil-1")
        wait_for(lambda: not stream.latest().armed, 5.0, "disarmed")
        # Refused by the node (as any vehicle of ours): a set for another rate, an unstable one.
        uploads = len(a.results)
        other_rate = gainset.build(
            presets.load("eagle-2018").with_value("control.fs", 200.0).design(), preset="x"
        )
        assert client.push("hil-1", other_rate, timeout=3.0).code == "rate"
        bad = dict(gs, K=(-np.asarray(gs["K"])).tolist())
        bad["id"] = gainset.gainset_id(bad)
        assert client.push("hil-1", bad, timeout=3.0).code == "unstable"
        assert len(a.results) == uploads  # the controller never had to see those
        # The node's model updated after a "fit" (explicit, logged): a set designed on it passes the
        # node, but the controller flies its own model and refuses it, in C, with `model`.
        fitted = presets.load("eagle-2018").with_value("airframe.Ixx", 0.0353)
        ack = client.command("hil-1", "set_model", params=fitted.params.as_dict(), source="test fit")
        assert ack["model_id"] != ack["previous_model_id"]
        on_fit = gainset.build(fitted.with_value("control.Q[0]", 300.0).design(), preset="fitted")
        r = client.push("hil-1", on_fit, timeout=5.0)
        assert r.status == "rejected" and r.code == "model" and "flight controller" in r.reason, r
        assert a.last_result.code == "model" and a.last_result.gains_id == on_fit["id"]
        time.sleep(0.2)
        assert _latest_id(stream) == gs["id"] and hil.node.active_id == gs["id"]  # the old set flies
        # The node's model back to the controller's: the node and the controller agree again, and a
        # revert (the set before) is applied by the controller.
        own = presets.load("eagle-2018").params.as_dict()
        client.command("hil-1", "set_model", params=own, source="test: back to the airframe's")
        r = client.revert("hil-1", timeout=5.0)
        assert r.status == "applied" and r.id == hil.initial["id"], r
        wait_for(lambda: _latest_id(stream) == hil.initial["id"], 5.0, "the reverted set")
        st = stream.stats()
        assert st.lost <= 0.02 * st.received, st


def test_the_line_cut_mid_push_makes_the_vehicle_unreachable_and_the_old_set_flies(cache):
    ep = free_loopback_endpoint()
    lines: list[FaultLine] = []

    def line(path):
        lines.append(FaultLine(path))
        return lines[-1].path

    try:
        with (
            HilVehicle("hil-c", link=LinkConfig(listen=(ep,)), cache=cache, line=line) as hil,
            tuner(ep) as client,
        ):
            assert client.wait_for_vehicle("hil-c", 15.0)
            stream = client.subscribe_telemetry("hil-c")
            assert stream.wait_for(100, 15.0)
            old = hil.initial["id"]
            gs = design_gs(450.0)
            lines[0].cut_after_up = 700  # mid-upload: BEGIN and a few chunks get through
            r = client.push("hil-c", gs, timeout=3.0, retries=2)
            assert r.status == "unreachable", r
            assert hil.node.active_id == old
            lines[0].heal()
            n = stream.received
            assert stream.wait_for(n + 100, 10.0)  # the stream resumes
            assert _latest_id(stream) == old  # the half-received set never flew
            assert client.push("hil-c", gs, timeout=5.0).status == "applied"
            wait_for(lambda: _latest_id(stream) == gs["id"], 5.0, "the set, pushed again")
    finally:
        for fl in lines:
            fl.close()


def test_a_flood_of_pushes_crashes_nothing(cache):
    ep = free_loopback_endpoint()
    with HilVehicle("hil-f", link=LinkConfig(listen=(ep,)), cache=cache) as hil, tuner(ep) as client:
        assert client.wait_for_vehicle("hil-f", 15.0)
        stream = client.subscribe_telemetry("hil-f")
        assert stream.wait_for(100, 15.0)
        sets = [design_gs(150.0 + 25 * i) for i in range(18)]
        results = []
        lock = threading.Lock()

        def push(chunk):
            for gs in chunk:
                r = client.push("hil-f", gs, timeout=8.0, retries=1)
                with lock:
                    results.append((gs["id"], r))

        threads = [threading.Thread(target=push, args=(sets[i::3],)) for i in range(3)]
        for t in threads:
            t.start()
        for t in threads:
            t.join(timeout=120)
        statuses = [r.status for _, r in results]
        assert len(results) == len(sets) and statuses.count("applied") >= len(sets) // 2, statuses
        assert hil.node.stats["handler_errors"] == 0
        n = stream.received
        assert stream.wait_for(n + 100, 10.0)
        active = hil.node.active_id
        wait_for(lambda: _latest_id(stream) == active, 5.0, "the node and the controller agreeing")
        assert active in {gid for gid, r in results if r.status == "applied"}


def test_eagle_tuner_hil_and_vehicles_list_it_as_hardware_in_the_loop(tmp_path, monkeypatch):
    ep = free_loopback_endpoint()
    monkeypatch.setenv("EAGLE_TUNER_CACHE", str(tmp_path / "cache"))  # the build, in this test's folder
    with spawn_cli(
        "hil", "--name", "hil-9", "--listen", ep, "--duration", "120", "--no-audit",
        ready="hil hil-9 (flight controller", timeout=120,
    ) as proc:  # fmt: skip
        r = run_cli("vehicles", "--connect", ep, "--json", "--wait", "5")
        rows = [json.loads(line) for line in r.stdout.splitlines() if line.startswith("{")]
        assert [(x["vehicle"], x["kind"]) for x in rows] == [("hil-9", "hardware-in-the-loop")], r.stdout
        r = run_cli("vehicles", "--connect", ep, "--wait", "5")
        assert re.search(r"hil-9\s+hardware-in-the-loop\s+238\.0 Hz", r.stdout), r.stdout
        pushed = run_cli(
            "push", "--vehicle", "hil-9", "--preset", "eagle-2018", "--set", "control.Q[0]=320",
            "--connect", ep, "--timeout", "5", "--no-audit",
        )  # fmt: skip
        assert pushed.returncode == 0, pushed.stdout + pushed.stderr
        gid = re.search(r"\b([0-9a-f]{16})\b", pushed.stdout).group(1)
        line = proc.wait_line(f"flight controller applied {gid}", 20.0)
        assert re.search(r"it computed [0-9a-f]{16} over the bytes", line), line
    out = proc.output()
    assert "hil hil-9 stopped:" in out and "eagle-fc: stopped (signal)" in out, out[-2000:]


def test_eagle_tuner_firmware_writes_sources_that_build(tmp_path):
    d = tmp_path / "fw"
    r = run_cli("firmware", str(d), "--set", "control.Q[0]=250", "--build", timeout=180)
    assert r.returncode == 0, r.stdout + r.stderr
    p = presets.load("eagle-2018").with_value("control.Q[0]", 250.0)
    gs = gainset.build(p.design(), preset=p.meta.name)  # the id leaves out author and time
    assert (d / "eagle_config.h").read_text().count(f'"{gs["id"]}"') == 1
    for name in ("eagle_fc.c", "eagle_link.c", "eagle_board.h", "board_mcu.c", "Makefile"):
        assert (d / name).is_file(), name
    info = subprocess.run([str(d / "eagle-fc-host"), "--info"], capture_output=True, text=True, timeout=30)
    assert f"gains={gs['id']}" in info.stdout, info.stdout
    bad = run_cli("firmware", str(tmp_path / "x"), "--k-limit", "1")  # |K| reaches 3.6: refused
    assert bad.returncode == 2 and "initial" in bad.stderr and "limit" in bad.stderr, bad.stderr


def test_eagle_tuner_firmware_builds_in_a_directory_named_relative_to_the_shell(tmp_path):
    # what a student types: `eagle-tuner firmware fw --build` in their own directory
    r = subprocess.run(
        [sys.executable, "-m", "eagle_tuner", "firmware", "fw", "--build"],
        capture_output=True,
        text=True,
        timeout=180,
        cwd=str(tmp_path),
        stdin=subprocess.DEVNULL,
    )
    assert r.returncode == 0, r.stdout + r.stderr
    assert (tmp_path / "fw" / "eagle-fc-host").is_file(), r.stderr


def test_eagle_tuner_vehicle_serial_puts_a_flight_controller_on_the_link(cache, tmp_path):
    hil = HilVehicle("unused", cache=cache)
    try:
        pty = hil.start_controller()
        ep = free_loopback_endpoint()
        with spawn_cli(
            "vehicle", "--serial", pty, "--name", "fc-1", "--listen", ep, "--duration", "120", "--no-audit",
            ready="vehicle fc-1 (flight controller on", timeout=60,
        ) as proc, tuner(ep) as client:  # fmt: skip
            assert client.wait_for_vehicle("fc-1", 15.0)
            assert client.info("fc-1").kind == "hardware"
            stream = client.subscribe_telemetry("fc-1")
            assert stream.wait_for(100, 15.0)
            gs = design_gs(280.0)
            r = client.push("fc-1", gs, timeout=5.0)
            assert r.status == "applied", r
            proc.wait_line(f"flight controller applied {gs['id']}", 20.0)
            wait_for(lambda: _latest_id(stream) == gs["id"], 5.0, "the controller's telemetry")
        assert "vehicle fc-1 stopped:" in proc.output()
        bad = run_cli("vehicle", "--serial", str(tmp_path / "no-such-port"), "--name", "x", "--no-audit")
        assert bad.returncode == 2 and "--serial" in bad.stderr, bad.stderr
    finally:
        hil.close()
