"""This user's registry of sessions (link/registry.py): what a command without link options connects
to. Entries live exactly as long as their process (a lock, not a pid), bad entries are skipped, and
nothing in it can take a command off this machine."""

from __future__ import annotations

import argparse
import json
import os
import stat
import subprocess
import sys
import time

import pytest

from eagle_tuner.cli.link_options import add_link_args, link_config
from eagle_tuner.link import registry


@pytest.fixture
def run(tmp_path, monkeypatch):
    d = tmp_path / "run"
    monkeypatch.setenv("EAGLE_TUNER_RUN", str(d))
    return d


def test_an_entry_is_there_while_registered_and_private(run):
    with registry.register("vehicle", "tcp/127.0.0.1:40001", name="sim-1") as r:
        assert registry.endpoints("vehicle") == ("tcp/127.0.0.1:40001",)
        assert registry.endpoints("tuner") == ()
        e = registry.entries()[0]
        assert (e.role, e.name, e.pid) == ("vehicle", "sim-1", os.getpid())
        assert stat.S_IMODE(r.path.stat().st_mode) == 0o600
        assert stat.S_IMODE(run.stat().st_mode) == 0o700
    assert registry.entries() == [] and not list(run.iterdir())


def test_the_entry_of_a_killed_process_is_removed_by_the_next_reader(run):
    code = (
        "import sys, time; from eagle_tuner.link import registry; "
        "registry.register('vehicle', 'tcp/127.0.0.1:40002', name='gone'); print('up', flush=True); time.sleep(60)"
    )
    p = subprocess.Popen(
        [sys.executable, "-c", code], stdout=subprocess.PIPE, text=True, env=dict(os.environ)
    )
    try:
        assert p.stdout.readline().strip() == "up"
        assert [e.name for e in registry.entries()] == ["gone"]
    finally:
        p.kill()  # kill -9: no cleanup of its own
        p.wait(10)
    assert registry.entries() == []
    assert not list(run.glob("*.json"))


def test_bad_entries_are_skipped_and_none_leaves_this_machine(run):
    with registry.register("vehicle", "tcp/127.0.0.1:40003", name="ok"):
        for name, body in {
            "vehicle-1-0.json": b"{not json",
            "vehicle-1-1.json": json.dumps(
                {
                    "schema": "eagle.endpoint/1",
                    "role": "vehicle",
                    "endpoint": "tcp/10.0.0.5:7447",
                    "pid": 1,
                    "started": 0,
                }
            ).encode(),
            "vehicle-1-2.json": json.dumps(
                {
                    "schema": "other/1",
                    "role": "vehicle",
                    "endpoint": "tcp/127.0.0.1:1",
                    "pid": 1,
                    "started": 0,
                }
            ).encode(),
            "vehicle-1-3.json": b"x" * 10_000,
        }.items():
            (run / name).write_bytes(body)
        import fcntl

        held = []  # as a live writer holds them: so they are read, and refused for what they say
        for f in sorted(run.glob("vehicle-1-*.json")):
            fd = os.open(f, os.O_RDONLY)
            fcntl.flock(fd, fcntl.LOCK_EX)
            held.append(fd)
        try:
            assert registry.endpoints("vehicle") == ("tcp/127.0.0.1:40003",)
            assert len(list(run.glob("vehicle-1-*.json"))) == 4  # live: kept, not used
        finally:
            for fd in held:
                os.close(fd)
        # Once nobody holds them they count as ended and are cleared.
        assert registry.endpoints("vehicle") == ("tcp/127.0.0.1:40003",)
        assert not list(run.glob("vehicle-1-*.json"))
    with pytest.raises(Exception, match="loopback"):
        registry.register("vehicle", "tcp/10.0.0.5:7447")


def _args(*argv: str) -> argparse.Namespace:
    p = argparse.ArgumentParser()
    add_link_args(p, role="tuner")
    return p.parse_args(list(argv))


def test_a_command_uses_the_registry_only_without_link_options(run, tmp_path):
    with registry.register("vehicle", "tcp/127.0.0.1:40004", name="sim-1"):
        assert link_config(_args(), role="tuner").connect == ("tcp/127.0.0.1:40004",)
        assert link_config(_args("--connect", "tcp/127.0.0.1:40005"), role="tuner").connect == (
            "tcp/127.0.0.1:40005",
        )
        cfg = tmp_path / "lab.json5"
        cfg.write_text('{ mode: "client", connect: { endpoints: ["tcp/127.0.0.1:40006"] } }')
        lc = link_config(_args("--zenoh-config", str(cfg)), role="tuner")
        assert lc.connect == () and lc.config_file == str(cfg)


def test_two_of_your_sessions_under_one_name_are_pointed_out(run, capsys):
    with (
        registry.register("vehicle", "tcp/127.0.0.1:40007", name="sim-1"),
        registry.register("vehicle", "tcp/127.0.0.1:40008", name="sim-1"),
    ):
        time.sleep(0.01)
        lc = link_config(_args(), role="tuner")
    assert set(lc.connect) == {"tcp/127.0.0.1:40007", "tcp/127.0.0.1:40008"}
    err = capsys.readouterr().err
    assert "2 of your sessions run a vehicle named 'sim-1'" in err and "--connect" in err
