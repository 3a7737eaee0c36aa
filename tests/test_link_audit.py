"""The audit log: every push, revert, arm, disarm is recorded with time, login,
source, vehicle, GainSet id and result, on the tuner side and on the vehicle side (link/audit.py).
Real files, real Zenoh sessions, the real CLI."""

from __future__ import annotations

import json
import os
import threading
import time

import pytest
from link_helpers import free_loopback_endpoint, gainset, run_cli, spawn_cli, vehicle_node

from eagle_tuner.link.audit import AuditLog, AuditRecord, default_path
from eagle_tuner.link.config import LinkConfig
from eagle_tuner.link.tuner import CommandRejected, TunerClient, Unreachable

pytestmark = pytest.mark.timeout(120)


def _lines(path) -> list[dict]:
    return [json.loads(line) for line in path.read_text(encoding="utf-8").splitlines()]


def test_records_are_appended_as_json_lines_and_kept_in_memory(tmp_path):
    path = tmp_path / "a" / "tuner.jsonl"
    with AuditLog(path, capacity=3) as log:
        for i in range(5):
            log.record(side="tuner", action="push", vehicle=f"v{i % 2}", gainset_id=f"g{i}", result="applied")
        assert [r.gainset_id for r in log.recent()] == ["g2", "g3", "g4"]  # bounded, oldest first
        assert [r.gainset_id for r in log.recent(vehicle="v0")] == ["g2", "g4"]
        assert [r.gainset_id for r in log.recent(limit=1)] == ["g4"]
    rows = _lines(path)
    assert [r["gainset_id"] for r in rows] == ["g0", "g1", "g2", "g3", "g4"]  # the file keeps everything
    assert oct(path.stat().st_mode & 0o777) == "0o600"
    again = AuditLog(path, capacity=2)  # a restart: the page's history is still there
    try:
        assert [r.gainset_id for r in again.recent()] == ["g3", "g4"]
        again.record(side="tuner", action="revert", vehicle="v1", gainset_id="g3", result="applied")
    finally:
        again.close()
    assert len(_lines(path)) == 6


def test_network_text_is_made_safe_and_bad_lines_are_skipped(tmp_path):
    path = tmp_path / "v.jsonl"
    path.write_text('{"no": "record"}\nnot json\n', encoding="utf-8")
    with AuditLog(path) as log:
        assert log.skipped == 2
        r = log.record(
            side="vehicle", action="push", vehicle="v", author="\ud800" + "x" * 1000, result="applied"
        )
        assert "\ud800" not in r.author and len(r.author) <= 200
    last = json.loads(path.read_text(encoding="utf-8").splitlines()[-1])
    assert last["author"] == r.author
    with pytest.raises(ValueError, match="time"):
        AuditRecord(time="now", side="tuner", action="push", vehicle="v")


def test_two_writers_on_one_file_never_interleave_within_a_line(tmp_path):
    path = tmp_path / "shared.jsonl"
    logs = [AuditLog(path), AuditLog(path)]

    def write(log, tag):
        for i in range(300):
            log.record(side="tuner", action="push", vehicle=tag, gainset_id=str(i), detail="y" * 150)

    threads = [threading.Thread(target=write, args=(lg, f"w{k}")) for k, lg in enumerate(logs)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    for lg in logs:
        lg.close()
    rows = _lines(path)  # every line parses
    assert len(rows) == 600 and {r["vehicle"] for r in rows} == {"w0", "w1"}


def test_pushes_reverts_and_commands_are_recorded_on_both_sides(tmp_path):
    ep = free_loopback_endpoint()
    with vehicle_node(ep, name="aud-1") as node:
        node.audit = AuditLog(tmp_path / "vehicle.jsonl")
        with TunerClient(LinkConfig(connect=(ep,)), audit=AuditLog(tmp_path / "tuner.jsonl")) as c:
            assert c.wait_for_vehicle("aud-1", 5)
            first, aggressive = node.active_id, gainset("aggressive", author="ana")
            assert c.push("aud-1", aggressive, source="tab:7").status == "applied"
            c.arm("aud-1")
            assert c.push("aud-1", gainset("first-flight")).status == "rejected"  # armed
            c.set_reference("aud-1", (1, 0, 0, 0))  # a stream of references: not recorded
            c.disarm("aud-1")
            assert c.revert("aud-1").status == "applied"
            assert c.push("ghost-1", aggressive, timeout=0.3).status == "unreachable"
            with pytest.raises(Unreachable):
                c.arm("ghost-1", timeout=0.3)
            with pytest.raises(CommandRejected):
                c.command("aud-1", "kick", torque=[9, 9, 9], duration=0.1)  # out of bounds
            tuner_side = c.audit.recent()
        node.audit.close()
    got = [(r.action, r.vehicle, r.result, r.code, r.source) for r in tuner_side]
    assert (
        got
        == [
            ("push", "aud-1", "applied", "", "tab:7"),
            ("arm", "aud-1", "ok", "", "api"),
            ("push", "aud-1", "rejected", "armed", "api"),
            ("disarm", "aud-1", "ok", "", "api"),
            ("revert", "aud-1", "applied", "", "api"),
            ("push", "ghost-1", "unreachable", "", "api"),
            ("arm", "ghost-1", "unreachable", "", "api"),
            ("kick", "aud-1", "rejected", "value", "api"),
        ][: len(got)]
    )
    assert len(got) == 8
    assert tuner_side[0].gainset_id == aggressive["id"] and tuner_side[0].author == "ana"
    assert tuner_side[4].gainset_id == first  # the revert pushed back what was there before
    assert all(r.side == "tuner" and r.time > 0 for r in tuner_side)
    vehicle_side = [
        (r["action"], r["gainset_id"], r["result"], r["code"]) for r in _lines(tmp_path / "vehicle.jsonl")
    ]
    assert vehicle_side[:5] == [
        ("push", aggressive["id"], "applied", ""),
        ("arm", aggressive["id"], "ok", ""),
        ("push", gainset("first-flight")["id"], "rejected", "armed"),
        ("disarm", aggressive["id"], "ok", ""),
        ("push", first, "applied", ""),
    ]
    assert ("cmd", "value") in [(a, code) for a, _, _, code in vehicle_side]  # refused before it is a command


def test_the_cli_writes_its_audit_where_it_says(tmp_path):
    ep = free_loopback_endpoint()
    vfile, tfile = tmp_path / "v.jsonl", tmp_path / "t.jsonl"
    with spawn_cli("vehicle", "--name", "aud-2", "--listen", ep, "--audit", str(vfile), ready="up"):
        r = run_cli(
            "push", "--vehicle", "aud-2", "--preset", "aggressive", "--connect", ep, "--audit", str(tfile)
        )
        assert r.returncode == 0, r.stdout + r.stderr
        r = run_cli("vehicles", "--connect", ep, "--vehicle", "aud-2", "--arm")  # default path
        assert r.returncode == 0, r.stdout + r.stderr
        r = run_cli("vehicles", "--connect", ep, "--vehicle", "aud-2", "--disarm", "--no-audit")
        assert r.returncode == 0
    (push,) = _lines(tfile)
    assert (push["action"], push["result"], push["source"], push["vehicle"]) == (
        "push",
        "applied",
        "cli",
        "aud-2",
    )
    default = default_path("tuner")  # tests point $EAGLE_TUNER_AUDIT at a temporary folder (conftest.py)
    assert str(default).startswith(os.environ["EAGLE_TUNER_AUDIT"])
    arms = [r for r in _lines(default) if r["vehicle"] == "aud-2"]
    assert [(r["action"], r["result"]) for r in arms] == [
        ("arm", "ok")
    ]  # --no-audit: the disarm is not there
    vehicle_side = [(r["side"], r["action"], r["result"]) for r in _lines(vfile)]
    assert vehicle_side == [
        ("vehicle", "push", "applied"),
        ("vehicle", "arm", "ok"),
        ("vehicle", "disarm", "ok"),
    ]
    r = run_cli(
        "push", "--vehicle", "aud-2", "--preset", "aggressive", "--connect", ep, "--audit", str(tmp_path)
    )  # a folder
    assert r.returncode == 2 and "--audit" in r.stderr and len(r.stderr.strip().splitlines()) == 1


def test_time_is_wall_clock_seconds(tmp_path):
    with AuditLog(None) as log:
        t0 = time.time()
        r = log.record(side="tuner", action="push", vehicle="v")
        assert t0 <= r.time <= time.time()
