"""`eagle-tuner lab init` and the lab it writes, through the real router (`eagle-tuner router --config`).

The hole, the way it was found: with a vehicle's login one could declare
``eagle/ghost-9/alive``, publish another vehicle's telemetry and declare a ``gains`` queryable that
captured pushes. Here an impostor holds vehicle v1's real login and tries each; group g2's tuner
tries to push to g1's vehicle.
"""

from __future__ import annotations

import json
import re
import stat
import time

import pytest
from link_helpers import (
    fake_telemetry,
    free_loopback_endpoint,
    gainset,
    run_cli,
    spawn_cli,
    tuner,
    vehicle_node,
)

from eagle_tuner.link.audit import AuditLog
from eagle_tuner.link.config import LinkConfig, LinkConfigError, open_session
from eagle_tuner.link.tuner import Unreachable
from eagle_tuner.protocol.messages import ack_message, encode

pytestmark = pytest.mark.timeout(180)


@pytest.fixture(scope="module")
def lab(tmp_path_factory):
    """A lab of groups g1 (v1, v2) and g2 (v3) written by `lab init`, its router up, v1 and v3 flying."""
    d = tmp_path_factory.mktemp("lab") / "lab"
    ep = free_loopback_endpoint()
    r = run_cli(
        "lab", "init", "--groups", "g1,g2", "--vehicles", "g1:v1,v2", "g2:v3", "-o", str(d), "--router", ep
    )
    assert r.returncode == 0, r.stderr

    def login(path: str) -> LinkConfig:
        return LinkConfig(config_file=str(d / path))  # the generated file as it is: its endpoint, its login

    with spawn_cli("router", "--config", str(d / "router.json5"), ready="router") as router:
        with (
            vehicle_node(name="v1", link=login("vehicles/v1.json5")) as v1,
            vehicle_node(name="v3", link=login("vehicles/v3.json5"), seed=1) as v3,
        ):
            yield {"dir": d, "ep": ep, "login": login, "v1": v1, "v3": v3, "router": router}


def test_init_writes_random_private_logins(lab):
    d = lab["dir"]
    creds = dict(line.split(":", 1) for line in (d / "credentials.txt").read_text().splitlines())
    assert set(creds) == {"tuner-g1", "tuner-g2", "vehicle-v1", "vehicle-v2", "vehicle-v3", "viewer"}
    assert len(set(creds.values())) == len(creds)  # one password each
    assert all(re.fullmatch(r"[A-Za-z0-9_-]{22}", p) for p in creds.values())  # 16 random bytes
    for f in ("credentials.txt", "router.json5", "vehicles/v1.json5", "tuners/g2.json5", "viewer.json5"):
        assert stat.S_IMODE((d / f).stat().st_mode) == 0o600, f
    v1 = json.loads((d / "vehicles/v1.json5").read_text().split("\n", 1)[1])
    assert v1["transport"]["auth"]["usrpwd"] == {"user": "vehicle-v1", "password": creds["vehicle-v1"]}
    assert v1["connect"]["endpoints"] == [lab["ep"]]
    assert "tuners/g1.json5" in (d / "INSTRUCTIONS.md").read_text()


def test_a_group_pushes_to_its_own_vehicle(lab):
    with tuner(link=lab["login"]("tuners/g1.json5")) as t:
        t.audit = AuditLog(None)
        assert t.wait_for_vehicle("v1", 5)
        with t.subscribe_telemetry("v1") as st:
            new = gainset("aggressive")
            assert t.push("v1", new).status == "applied" and lab["v1"].active_id == new["id"]
            assert st.wait_for(20, 5) and st.stats().identity == "verified" and st.stats().spoofed == 0
            assert t.push("v1", gainset()).status == "applied"
        assert t.vehicles() == ["v1"]  # v3 belongs to g2: g1 does not even see it
        # the audit names the group by its login
        assert [(r.action, r.login, r.result) for r in t.audit.recent()] == [
            ("push", "tuner-g1", "applied")
        ] * 2


def test_another_group_cannot_push(lab):
    v1 = lab["v1"]
    before = v1.active_id
    with tuner(link=lab["login"]("tuners/g2.json5")) as g2:
        assert g2.wait_for_vehicle("v3", 5)  # logged in and working for its own vehicle ...
        assert not g2.wait_for_vehicle("v1", 1.0)  # ... g1's vehicle is invisible to it
        r = g2.push("v1", gainset("aggressive"), timeout=1.0)
        assert r.status == "unreachable"
        with pytest.raises(Unreachable):
            g2.arm("v1", timeout=0.5)
    assert v1.active_id == before and not v1.airframe.armed


def test_an_impostor_with_v1s_login_cannot_pass_for_another_vehicle(lab):
    login, v3 = lab["login"], lab["v3"]
    captured = []

    def capture(query):  # what the impostor did: ack every push
        captured.append(1)
        query.reply(query.key_expr, encode(ack_message(id="captured", previous_id="", t=0.0)))

    with (
        tuner(link=login("viewer.json5")) as viewer,
        tuner(link=login("tuners/g2.json5")) as g2,
        tuner(link=login("tuners/g1.json5")) as g1,
    ):
        assert viewer.wait_for_vehicle("v1", 5) and viewer.wait_for_vehicle("v3", 5)
        imp = open_session(login("vehicles/v1.json5"))
        try:
            ghost = imp.liveliness().declare_token("eagle/ghost-9/alive")
            q3 = imp.declare_queryable("eagle/v3/gains", capture, complete=True)
            q2 = imp.declare_queryable("eagle/v2/gains", capture, complete=True)  # v2 is not running
            with g2.subscribe_telemetry("v3") as st, viewer.subscribe_telemetry("v3") as vst:
                assert st.wait_for(20, 5)
                for _ in range(50):
                    imp.put("eagle/v3/telemetry", fake_telemetry("v3", "fake-v3"))
                    time.sleep(0.004)
                time.sleep(0.5)
                seen = {tm.gains_id for tm in st.drain()} | {tm.gains_id for tm in vst.drain()}
            assert "fake-v3" not in seen and seen  # the real v3's telemetry came through, the forgery not
            # the ghost's token never reached anyone, not even the viewer who sees every vehicle
            assert not viewer.wait_for_vehicle("ghost-9", 1.0)
            assert "ghost-9" not in viewer.query_vehicles(timeout=1.0)
            # a push to v3 reaches the real v3, never the impostor's queryable
            new = gainset("aggressive")
            r = g2.push("v3", new, timeout=2.0)
            assert r.status == "applied" and r.id == new["id"] and v3.active_id == new["id"]
            assert g2.push("v3", gainset()).status == "applied"
            # a push to v2 (not running) is unreachable, not captured
            assert g1.push("v2", gainset("aggressive"), timeout=1.0).status == "unreachable"
            assert captured == []
            for e in (ghost, q3, q2):
                e.undeclare()
        finally:
            imp.close()


def test_a_vehicle_login_cannot_run_under_another_name(lab):
    """v1's login starting a vehicle named v2: the router drops its token, queryables and telemetry."""
    with tuner(link=lab["login"]("viewer.json5")) as viewer:
        with vehicle_node(name="v2", link=lab["login"]("vehicles/v1.json5"), seed=2):
            assert not viewer.wait_for_vehicle("v2", 1.5)
        with tuner(link=lab["login"]("tuners/g1.json5")) as g1:
            assert g1.push("v2", gainset("aggressive"), timeout=1.0).status == "unreachable"


def test_the_viewer_pushes_nothing(lab):
    v1 = lab["v1"]
    before = v1.active_id
    with tuner(link=lab["login"]("viewer.json5")) as viewer:
        assert viewer.wait_for_vehicle("v1", 5)
        assert viewer.push("v1", gainset("aggressive"), timeout=1.0).status == "unreachable"
    assert v1.active_id == before


@pytest.mark.parametrize(
    "argv, expected",
    [
        (["--groups", "g1", "--vehicles", "g2:v1"], "a group given in --groups"),
        (["--groups", "g1", "--vehicles", "g1:v1", "g1:v1"], "each vehicle in one group"),
        (["--groups", "g1", "--vehicles", "g1:v/1"], "[A-Za-z0-9_-]"),
        (["--groups", "g1,g1", "--vehicles", "g1:v1"], "each group named once"),
        (["--groups", "g1", "--vehicles", "v1"], "GROUP:VEHICLE"),
        (["--groups", "g1", "--vehicles", "g1:v1", "--router", "tcp/192.0.2.1:7447"], "--allow-remote"),
    ],
)
def test_init_refuses_bad_input_with_one_line(tmp_path, argv, expected):
    r = run_cli("lab", "init", *argv, "-o", str(tmp_path / "out"))
    assert r.returncode == 2 and expected in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert not (tmp_path / "out").exists()


def test_init_refuses_to_overwrite(tmp_path):
    (tmp_path / "keep.txt").write_text("x")
    r = run_cli("lab", "init", "--groups", "g1", "--vehicles", "g1:v1", "-o", str(tmp_path))
    assert r.returncode == 2 and "new or empty folder" in r.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["keep.txt"]


def test_fifty_wrong_passwords_are_refused_and_the_router_still_serves(lab):
    """Guessing a login, bounded: 50 guesses in a row at a group's login (loopback). None gets in;
    the router neither falls over nor locks the real login out (benchmarks/bench_login.py measures
    the rate; docs/lab/README.md gives what it means for a 128-bit generated password)."""
    refused = 0
    for i in range(50):
        try:
            open_session(
                LinkConfig(mode="client", connect=(lab["ep"],), user="tuner-g1", password=f"guess-{i:012d}")
            ).close()
        except LinkConfigError:
            refused += 1
    assert refused == 50
    assert lab["router"].p.poll() is None
    with tuner(link=lab["login"]("tuners/g1.json5")) as t:
        assert t.wait_for_vehicle("v1", 5)
        assert t.push("v1", gainset("aggressive")).status == "applied"
        assert t.push("v1", gainset()).status == "applied"
