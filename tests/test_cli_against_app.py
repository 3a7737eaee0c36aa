"""The README's link commands against a running app: `eagle-tuner vehicles` and
`eagle-tuner push --vehicle sim-1 --preset aggressive`, without --connect, reach the app's embedded
vehicle through this user's registry (link/registry.py), and only this user's: two users' apps on
one machine stay apart, and nothing goes to tcp/127.0.0.1:7447.

Real processes on loopback only: the app in a subprocess, the CLI in others; each "user" is a
registry folder of its own (``EAGLE_TUNER_RUN``), as two logins have two runtime folders.
"""

from __future__ import annotations

import contextlib
import json
import re
import signal
import subprocess
import sys
import threading
import time

import pytest
from link_helpers import REPO, decoy_on, free_loopback_endpoint, gainset, run_cli, spawn_cli

pytestmark = pytest.mark.timeout(240)


@contextlib.contextmanager
def running_app(*args: str, env: dict | None = None):
    """`eagle-tuner app --port 0 ARGS` until its link is up: yields (the lines it printed so far, proc)."""
    import os

    env = dict(os.environ, PYTHONPATH=str(REPO), **(env or {}))
    p = subprocess.Popen(
        [sys.executable, "-m", "eagle_tuner", "app", "--port", "0", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env=env,
        cwd=str(REPO),
    )
    # Every line the app prints, appended as it comes (also after the yield).
    seen: list[str] = []
    threading.Thread(target=lambda: [seen.append(x) for x in p.stdout], daemon=True).start()
    try:
        end = time.monotonic() + 150
        # the ready line, then the one saying where the CLI finds sim-1
        while not any("without --connect" in x or "warm-up failed" in x or "reach it" in x for x in seen):
            assert p.poll() is None, "".join(seen)
            assert time.monotonic() < end, "".join(seen)
            time.sleep(0.05)
        yield seen, p
    finally:
        if p.poll() is None:
            p.send_signal(signal.SIGINT)
            try:
                p.wait(timeout=30)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(10)


def _listening_on(lines: list[str]) -> str:
    m = next(
        (re.search(r"simulated vehicle sim-1 listening on (\S+)", x) for x in lines if "listening" in x), None
    )
    assert m is not None, "".join(lines)
    return m.group(1)


def _user(tmp_path, name: str) -> dict:
    d = tmp_path / f"run-{name}"
    return {"EAGLE_TUNER_RUN": str(d)}


def _gains_id(env: dict) -> str:
    r = run_cli("vehicles", "--vehicle", "sim-1", "--json", env=env)
    assert r.returncode == 0, r.stdout + r.stderr
    return json.loads(r.stdout)["gains_id"]


def test_the_readme_commands_reach_the_app_without_connect_and_nothing_goes_to_7447(tmp_path):
    user = _user(tmp_path, "ana")
    with decoy_on(7447) as decoy, running_app(env=user) as (lines, _):
        where = _listening_on(lines)
        assert where != "tcp/127.0.0.1:7447"
        assert any("without --connect find sim-1" in x for x in lines), "".join(lines)
        # Exactly as the README writes them: no --connect.
        r = run_cli("vehicles", "--json", env=user)
        assert r.returncode == 0, r.stdout + r.stderr
        rows = [json.loads(x) for x in r.stdout.splitlines()]
        assert [row["vehicle"] for row in rows] == ["sim-1"] and "error" not in rows[0], r.stdout
        r = run_cli("push", "--vehicle", "sim-1", "--preset", "aggressive", env=user)
        assert r.returncode == 0 and r.stdout.startswith("applied "), r.stdout + r.stderr
        assert _gains_id(user) == gainset("aggressive")["id"]
        r = run_cli("telemetry", "--vehicle", "sim-1", "--duration", "1.5", env=user)
        assert r.returncode == 0 and "spoofed" not in r.stdout, r.stdout + r.stderr
    if decoy is not None:
        assert decoy.accepted == 0, "a session went to tcp/127.0.0.1:7447 although nobody asked"


def test_two_users_apps_on_one_machine_stay_apart(tmp_path):
    ana, ben = _user(tmp_path, "ana"), _user(tmp_path, "ben")
    with running_app(env=ana) as (a_lines, _), running_app(env=ben) as (b_lines, _):
        assert _listening_on(a_lines) != _listening_on(b_lines)
        before = _gains_id(ben)
        r = run_cli("push", "--vehicle", "sim-1", "--preset", "aggressive", env=ana)
        assert r.returncode == 0 and r.stdout.startswith("applied "), r.stdout + r.stderr
        assert _gains_id(ana) == gainset("aggressive")["id"]
        assert _gains_id(ben) == before  # ana's push reached ana's sim-1 only
        for env in (ana, ben):  # each user sees one sim-1, not two sessions claiming the name
            r = run_cli("vehicles", "--json", env=env)
            assert [json.loads(x)["vehicle"] for x in r.stdout.splitlines()] == ["sim-1"], r.stdout
            r = run_cli("telemetry", "--vehicle", "sim-1", "--duration", "1.5", env=env)
            assert r.returncode == 0, r.stdout + r.stderr
            assert "two sessions claim" not in r.stdout


def test_push_and_vehicles_reach_the_app_where_it_says_it_listens(tmp_path):
    ep = free_loopback_endpoint()
    user = _user(tmp_path, "ana")
    with running_app("--sim-listen", ep, "--connect", free_loopback_endpoint(), env=user) as (lines, _):
        assert _listening_on(lines) == ep
        other = _user(tmp_path, "nobody")  # an empty registry: only --connect says where
        r = run_cli("vehicles", "--connect", ep, "--json", env=other)
        assert r.returncode == 0, r.stdout + r.stderr
        assert [json.loads(x)["vehicle"] for x in r.stdout.splitlines()] == ["sim-1"]
        r = run_cli("push", "--vehicle", "sim-1", "--preset", "aggressive", "--connect", ep, env=other)
        assert r.returncode == 0 and r.stdout.startswith("applied "), r.stdout + r.stderr
        assert (
            json.loads(
                run_cli("vehicles", "--connect", ep, "--vehicle", "sim-1", "--json", env=other).stdout
            )["gains_id"]
            == gainset("aggressive")["id"]
        )


def test_with_nothing_running_the_cli_says_where_it_looked(tmp_path):
    user = _user(tmp_path, "ana")
    r = run_cli("push", "--vehicle", "sim-1", "--preset", "aggressive", "--connect-wait", "0.5", env=user)
    assert r.returncode == 3 and "no vehicle of yours runs on this machine" in r.stdout, r.stdout + r.stderr
    assert user["EAGLE_TUNER_RUN"] in r.stdout


def test_a_vehicle_started_after_the_app_joins_its_page(tmp_path, monkeypatch):
    from eagle_tuner.app.server import AppOptions, start_app
    from eagle_tuner.core import presets

    user = _user(tmp_path, "ana")
    monkeypatch.setenv("EAGLE_TUNER_RUN", user["EAGLE_TUNER_RUN"])
    handle = start_app(presets.load("eagle-2018"), options=AppOptions(port=0, live_sim=False))
    try:
        assert handle.wait_ready(120.0) and handle.shared.link is not None, handle.shared.warm_error
        client = handle.shared.link.client
        assert client.wait_for_vehicle("sim-1", 10.0)
        # README's terminal 1, started after the app, without link options
        with spawn_cli(
            "vehicle", "--name", "late-1", "--duration", "60", ready="vehicle late-1 up", env=user
        ):
            assert client.wait_for_vehicle("late-1", 15.0)
            assert client.push("late-1", gainset("aggressive")).status == "applied"
            r = run_cli("vehicles", "--json", env=user)  # and the CLI sees both
            assert sorted(json.loads(x)["vehicle"] for x in r.stdout.splitlines()) == ["late-1", "sim-1"]
    finally:
        handle.stop()
