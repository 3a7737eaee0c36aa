"""The link subcommands as a user runs them: a vehicle process and push / vehicles / telemetry / router."""

import json

import pytest
from link_helpers import free_loopback_endpoint, gainset, rehash, run_cli, spawn_cli


@pytest.fixture(scope="module")
def vehicle():
    ep = free_loopback_endpoint()
    with spawn_cli(
        "vehicle", "--name", "cli-1", "--listen", ep, "--duration", "600", ready="vehicle cli-1 up"
    ) as p:
        yield ep, p


def test_push_exit_codes(vehicle, tmp_path):
    ep, _ = vehicle
    r = run_cli("push", "--vehicle", "cli-1", "--preset", "aggressive", "--connect", ep)
    assert r.returncode == 0 and r.stdout.startswith("applied "), r.stdout + r.stderr
    r = run_cli(
        "push", "--vehicle", "cli-1", "--preset", "aggressive", "--set", "control.fs=200", "--connect", ep
    )
    assert r.returncode == 1 and "rate" in r.stdout
    r = run_cli(
        "push",
        "--vehicle",
        "ghost",
        "--preset",
        "aggressive",
        "--connect",
        ep,
        "--timeout",
        "0.5",
        "--connect-wait",
        "0.5",
    )
    assert r.returncode == 3 and r.stdout.startswith("unreachable")
    f = tmp_path / "gs.json"
    f.write_text(json.dumps(gainset("first-flight")))
    r = run_cli("push", "--vehicle", "cli-1", "--gains", str(f), "--connect", ep)
    assert r.returncode == 0, r.stdout + r.stderr
    bad = gainset()
    bad["L"] = [[0.0] * 6] * 9
    f.write_text(json.dumps(rehash(bad)))
    r = run_cli("push", "--vehicle", "cli-1", "--gains", str(f), "--connect", ep)
    assert r.returncode == 1 and "observer_unstable" in r.stdout


def test_push_without_preset_or_gains_is_refused_and_changes_nothing(vehicle):
    # As the issue found it: `push --vehicle v2 --connect ...` with neither flag silently pushed
    # eagle-2018. Now it is a usage error (exit 2) before any link is opened.
    ep, _ = vehicle
    before = json.loads(run_cli("vehicles", "--connect", ep, "--vehicle", "cli-1", "--json").stdout)
    assert before["gains_id"] != gainset("eagle-2018")["id"]  # so a silent default push would show
    r = run_cli("push", "--vehicle", "cli-1", "--connect", ep)
    assert r.returncode == 2, r.stdout + r.stderr
    assert "--preset" in r.stderr and "--gains" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    after = json.loads(run_cli("vehicles", "--connect", ep, "--vehicle", "cli-1", "--json").stdout)
    assert after["gains_id"] == before["gains_id"]


@pytest.mark.parametrize(
    "args",
    [
        ["push", "--vehicle", "a b"],
        ["push", "--vehicle", "x", "--connect", "tcp/10.1.2.3:7447"],
        ["push", "--vehicle", "x", "--connect", "nonsense"],
        ["push", "--vehicle", "x", "--gains", "/nonexistent.json"],
        ["push", "--vehicle", "x", "--gains", "f.json", "--preset", "aggressive"],
        ["push", "--vehicle", "x", "--timeout", "-1"],
        ["vehicles", "--arm"],
        ["vehicles", "--vehicle", "x", "--ref", "1,2"],
        ["telemetry", "--vehicle", "x", "--duration", "0"],
        ["vehicle", "--name", "no/slash"],
        ["vehicle", "--zenoh-config", "/nonexistent.json5"],
        ["router", "--listen", "tcp/0.0.0.0:7447"],
    ],
)
def test_bad_arguments_exit_2_with_one_line(args):
    r = run_cli(*args)
    assert r.returncode == 2, r.stdout + r.stderr
    assert "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1


def test_vehicles_lists_and_commands(vehicle):
    ep, proc = vehicle
    r = run_cli("vehicles", "--connect", ep, "--json")
    assert r.returncode == 0, r.stderr
    rows = [json.loads(line) for line in r.stdout.splitlines()]
    assert [row["vehicle"] for row in rows] == ["cli-1"] and rows[0]["kind"] == "simulated"
    r = run_cli("vehicles", "--connect", ep, "--vehicle", "cli-1", "--arm")
    assert r.returncode == 0 and "armed=True" in r.stdout
    # A set other than the active one (re-sending the active id is answered "applied" and changes
    # nothing, per the protocol): refused while armed.
    r = run_cli(
        "push", "--vehicle", "cli-1", "--preset", "eagle-2018", "--set", "control.R=10", "--connect", ep
    )
    assert r.returncode == 1 and "armed" in r.stdout, r.stdout
    r = run_cli("vehicles", "--connect", ep, "--vehicle", "cli-1", "--ref", "5,0,0")
    assert r.returncode == 0 and "set_ref ok" in r.stdout
    r = run_cli("vehicles", "--connect", ep, "--vehicle", "cli-1", "--ref", "90,0,0")
    assert r.returncode == 1 and "value" in r.stdout
    r = run_cli("vehicles", "--connect", ep, "--vehicle", "cli-1", "--disarm")
    assert r.returncode == 0 and "armed=False" in r.stdout
    r = run_cli("vehicles", "--connect", ep, "--vehicle", "ghost", "--arm", "--wait", "0.5")
    assert r.returncode == 3


def test_telemetry_records_mcap(vehicle, tmp_path):
    from mcap.reader import make_reader

    ep, _ = vehicle
    out = tmp_path / "flight.mcap"
    r = run_cli("telemetry", "--vehicle", "cli-1", "--connect", ep, "--duration", "1.5", "--record", str(out))
    assert r.returncode == 0, r.stdout + r.stderr
    assert "lost 0" in r.stdout.splitlines()[-1]
    with open(out, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        topics = {c.topic for c in summary.channels.values()}
        assert topics == {"eagle/cli-1/telemetry", "eagle/cli-1/gains/active"}
        assert {s.name: s.encoding for s in summary.schemas.values()} == {
            "eagle.telemetry/1": "jsonschema",
            "eagle.gains/1": "jsonschema",
        }
        n = sum(1 for _ in reader.iter_messages(topics=["eagle/cli-1/telemetry"]))
        assert n > 200


def test_telemetry_from_nobody_exits_3():
    r = run_cli(
        "telemetry",
        "--vehicle",
        "ghost",
        "--connect",
        free_loopback_endpoint(),
        "--duration",
        "0.5",
        "--quiet",
    )
    assert r.returncode == 3 and "received 0" in r.stdout


def test_vehicle_stops_cleanly_on_sigterm(vehicle):
    ep, proc = vehicle
    proc.stop()
    assert proc.p.returncode == 0
    assert "stopped:" in proc.output()


def test_vehicle_takes_commands_on_stdin():
    import subprocess
    import sys

    ep = free_loopback_endpoint()
    p = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "eagle_tuner",
            "vehicle",
            "--name",
            "cli-2",
            "--listen",
            ep,
            "--duration",
            "30",
        ],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        assert "vehicle cli-2 up" in p.stdout.readline()
        p.stdin.write("arm\n")
        p.stdin.flush()
        assert "armed=True" in p.stdout.readline()
        p.stdin.write("ref 10 0 0\n")
        p.stdin.flush()
        line = p.stdout.readline()
        assert "armed=True" in line and "0.0872" in line  # sin(5 degrees): a 10 degree roll reference
        p.stdin.write("fly\n")
        p.stdin.flush()
        assert "commands:" in p.stdout.readline()
        p.stdin.write("quit\n")
        p.stdin.flush()
        assert p.wait(15) == 0
    finally:
        if p.poll() is None:
            p.kill()
            p.wait(10)


def test_no_router_and_taken_port_are_one_line_errors():
    from link_helpers import raw_session

    r = run_cli(
        "push",
        "--vehicle",
        "x",
        "--preset",
        "aggressive",
        "--mode",
        "client",
        "--connect",
        free_loopback_endpoint(),
    )
    assert r.returncode == 3 and r.stdout.startswith("unreachable") and "Traceback" not in r.stderr
    ep = free_loopback_endpoint()
    with raw_session(listen=(ep,)):  # the port is taken
        r = run_cli("vehicle", "--name", "dup", "--listen", ep, "--duration", "1")
    assert r.returncode == 2 and "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1, (
        r.stderr
    )


def test_a_model_update_from_the_cli_is_explicit_refused_armed_and_then_judges_pushes(tmp_path):
    """After a fit, `vehicles --set-model` is the one way to change what a vehicle judges sets on."""
    import os
    import subprocess
    import sys

    from link_helpers import REPO

    from eagle_tuner.core import presets

    p = presets.load("eagle-2018")
    fitted = p.with_meta(name="fitted", group="lab")
    fitted = presets.Preset(
        meta=fitted.meta,
        params=p.params.replace("airframe.Ixx", 0.040),
        control=p.control,
        observer=p.observer,
    )
    store = tmp_path / "presets"
    presets.PresetStore(store, readonly=()).save(fitted)
    env = dict(os.environ, EAGLE_TUNER_PRESETS=str(store))

    def cli(*args):
        return subprocess.run(
            [sys.executable, "-m", "eagle_tuner", *args],
            capture_output=True,
            text=True,
            timeout=60,
            cwd=str(REPO),
            env=env,
            stdin=subprocess.DEVNULL,
        )

    ep = free_loopback_endpoint()
    with spawn_cli(
        "vehicle", "--name", "cm-1", "--listen", ep, "--duration", "60", ready="vehicle cm-1 up"
    ) as v:
        r = cli("push", "--vehicle", "cm-1", "--preset", "lab/fitted", "--connect", ep)
        assert r.returncode == 1 and "model" in r.stdout, r.stdout + r.stderr  # a push never updates it
        assert cli("vehicles", "--vehicle", "cm-1", "--arm", "--connect", ep).returncode == 0
        r = cli("vehicles", "--vehicle", "cm-1", "--set-model", "lab/fitted", "--connect", ep)
        assert r.returncode == 1 and "armed" in r.stdout, r.stdout + r.stderr
        assert cli("vehicles", "--vehicle", "cm-1", "--disarm", "--connect", ep).returncode == 0
        r = cli("vehicles", "--vehicle", "cm-1", "--set-model", "lab/fitted", "--connect", ep)
        assert r.returncode == 0 and "model updated from preset lab/fitted" in r.stdout, r.stdout + r.stderr
        r = cli("push", "--vehicle", "cm-1", "--preset", "lab/fitted", "--connect", ep)
        assert r.returncode == 0 and r.stdout.startswith("applied"), r.stdout + r.stderr
        r = cli("vehicles", "--vehicle", "cm-1", "--json", "--connect", ep)
        row = json.loads(r.stdout.splitlines()[0])
        assert row["model_updates"] == 1 and row["model_source"] == "set_model: preset lab/fitted"
        v.stop()
    assert "model updated by cmd" in v.output()  # the vehicle's log
