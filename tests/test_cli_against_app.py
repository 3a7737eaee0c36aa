"""The README's link commands against a running app (issue 12 item 10): `eagle-tuner vehicles` and
`eagle-tuner push --vehicle sim-1 --preset aggressive` reach the app's embedded vehicle.

Real processes on loopback only: the app in a subprocess, the CLI in others. The default path
(the embedded vehicle on the CLI's default tcp/127.0.0.1:7447, commands without --connect) runs
when 7447 is free on this machine and is skipped otherwise; the other tests pick free ports.
"""

from __future__ import annotations

import contextlib
import json
import re
import signal
import socket
import subprocess
import sys
import threading
import time

import pytest
from browser_helpers import wait_for
from link_helpers import REPO, free_loopback_endpoint, raw_session, run_cli

pytestmark = pytest.mark.timeout(120)

DEFAULT = "tcp/127.0.0.1:7447"


def _port_free(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        # As Zenoh binds: connections of a just-stopped listener in TIME_WAIT do not make it busy.
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
        return True


@contextlib.contextmanager
def running_app(*args: str):
    """`eagle-tuner app --port 0 ARGS` until its link is up: yields (the lines it printed so far, proc)."""
    import os

    env = dict(os.environ, PYTHONPATH=str(REPO))
    p = subprocess.Popen(
        [sys.executable, "-m", "eagle_tuner", "app", "--port", "0", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env=env,
        cwd=str(REPO),
    )
    # Every line the app prints, appended as it comes (also after the yield: a busy-port notice
    # follows the ready line, and the test waits for it rather than for a guessed delay).
    seen: list[str] = []
    threading.Thread(target=lambda: [seen.append(x) for x in p.stdout], daemon=True).start()
    try:
        end = time.monotonic() + 90
        while not any("link ready" in x or "warm-up failed" in x for x in seen):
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


def test_the_readme_commands_reach_the_app_on_the_default_endpoint():
    if not _port_free(7447):
        pytest.skip("tcp/127.0.0.1:7447 is in use on this machine (another vehicle, router or app)")
    with running_app() as (lines, _):
        where = _listening_on(lines)
        if where != DEFAULT:
            assert not _port_free(7447), f"7447 is free, yet the app's vehicle listens on {where}"
            pytest.skip(f"7447 was taken meanwhile by someone else; the app listened on {where}")
        # Exactly as the README writes them: no --connect.
        r = run_cli("vehicles", "--json")
        assert r.returncode == 0, r.stdout + r.stderr
        rows = [json.loads(x) for x in r.stdout.splitlines()]
        assert "sim-1" in [row["vehicle"] for row in rows], r.stdout
        r = run_cli("push", "--vehicle", "sim-1", "--preset", "aggressive")
        assert r.returncode == 0 and r.stdout.startswith("applied "), r.stdout + r.stderr


def test_push_and_vehicles_reach_the_app_where_it_says_it_listens():
    ep = free_loopback_endpoint()
    with running_app("--sim-listen", ep, "--connect", free_loopback_endpoint()) as (lines, _):
        assert _listening_on(lines) == ep
        r = run_cli("vehicles", "--connect", ep, "--json")
        assert r.returncode == 0, r.stdout + r.stderr
        assert [json.loads(x)["vehicle"] for x in r.stdout.splitlines()] == ["sim-1"]
        r = run_cli("push", "--vehicle", "sim-1", "--preset", "aggressive", "--connect", ep)
        assert r.returncode == 0 and r.stdout.startswith("applied "), r.stdout + r.stderr
        r = run_cli("vehicles", "--connect", ep, "--vehicle", "sim-1", "--json")
        from link_helpers import gainset

        assert json.loads(r.stdout)["gains_id"] == gainset("aggressive")["id"]


def test_a_busy_default_endpoint_is_said_and_the_app_listens_elsewhere():
    # Take 7447 ourselves if it is free (if it is not, someone else already has it: same case).
    with raw_session(listen=(DEFAULT,)) if _port_free(7447) else contextlib.nullcontext():
        with running_app("--connect", free_loopback_endpoint()) as (lines, _):
            where = _listening_on(lines)
            assert where != DEFAULT
            with contextlib.suppress(TimeoutError):  # the assert below says what was printed
                wait_for(lambda: any("is busy" in x for x in lines), 30.0)
            notice = next((x for x in lines if "is busy" in x), None)
            assert notice is not None and DEFAULT in notice and f"--connect {where}" in notice, "".join(lines)
            r = run_cli("vehicles", "--connect", where, "--json")
            assert r.returncode == 0 and "sim-1" in r.stdout, r.stdout + r.stderr
