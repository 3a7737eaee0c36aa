"""`eagle-tuner router` (Zenoh's router in a real process) with vehicles and tuners, and the lab's
authentication and access control (docs/lab/*.json5)."""

import shutil
import subprocess
import time

import pytest
from link_helpers import (
    REPO,
    fake_telemetry,
    free_loopback_endpoint,
    gainset,
    run_cli,
    spawn_cli,
    tuner,
    vehicle_node,
    wait_subscribed,
)

from eagle_tuner.link.config import LinkConfig, LinkConfigError, open_session

LAB = REPO / "docs" / "lab"


def test_two_vehicles_and_two_tuners_meet_at_a_router():
    ep = free_loopback_endpoint()
    client = lambda: LinkConfig(mode="client", connect=(ep,))  # noqa: E731
    with spawn_cli("router", "--listen", ep, ready="router") as router:
        with (
            vehicle_node(name="r-1", link=client()) as v1,
            vehicle_node(name="r-2", link=client(), seed=1) as v2,
        ):
            with tuner(link=client()) as t1, tuner(link=client()) as t2:
                for t in (t1, t2):
                    assert t.wait_for_vehicle("r-1", 5) and t.wait_for_vehicle("r-2", 5)
                    assert t.vehicles() == ["r-1", "r-2"]
                streams = [t.subscribe_telemetry(n) for t in (t1, t2) for n in ("r-1", "r-2")]
                seen = []
                t2.on_gains_changed(lambda name, gs: seen.append((name, gs["id"])))
                # Telemetry reaching each tuner means the router knows its subscriptions, gains/active
                # too (declared before, on the same link): the announcements below reach t2.
                assert all(s.wait_for(1, 10) for s in streams)
                a, b = gainset("aggressive"), gainset("first-flight")
                assert t1.push("r-1", a).status == "applied"
                assert t2.push("r-2", b).status == "applied"
                assert (v1.active_id, v2.active_id) == (a["id"], b["id"])
                assert all(s.wait_for(100, 5) for s in streams)
                assert all(s.stats().lost == 0 for s in streams)
                deadline = time.monotonic() + 3
                while ("r-1", a["id"]) not in seen and time.monotonic() < deadline:
                    time.sleep(0.02)
                assert ("r-1", a["id"]) in seen  # t2 learned of t1's push through the router
                assert t2.active_gains("r-1")["id"] == a["id"]
    assert router.p.returncode == 0  # SIGTERM: a clean close


def _openssl(*args, cwd):
    subprocess.run(["openssl", *args], cwd=cwd, check=True, capture_output=True, timeout=60)


@pytest.mark.skipif(shutil.which("openssl") is None, reason="needs openssl to make a test CA")
def test_tls_as_documented_in_the_lab_readme(tmp_path):
    """docs/lab/README.md's TLS settings, on loopback: a client that trusts the lab CA gets through,
    one that does not (no CA configured) is never linked."""
    _openssl(
        "req",
        "-x509",
        "-newkey",
        "rsa:2048",
        "-nodes",
        "-keyout",
        "ca-key.pem",
        "-out",
        "ca.pem",
        "-days",
        "2",
        "-subj",
        "/CN=EAGLE test CA",
        cwd=tmp_path,
    )
    _openssl(
        "req",
        "-newkey",
        "rsa:2048",
        "-nodes",
        "-keyout",
        "router-key.pem",
        "-out",
        "router.csr",
        "-subj",
        "/CN=localhost",
        cwd=tmp_path,
    )
    (tmp_path / "san.ext").write_text("subjectAltName=DNS:localhost,IP:127.0.0.1\n")
    _openssl(
        "x509",
        "-req",
        "-in",
        "router.csr",
        "-CA",
        "ca.pem",
        "-CAkey",
        "ca-key.pem",
        "-CAcreateserial",
        "-out",
        "router.pem",
        "-days",
        "2",
        "-extfile",
        "san.ext",
        cwd=tmp_path,
    )
    # relative paths: resolved against the config file's folder (link/config.py)
    (tmp_path / "router.json5").write_text(
        '{ mode: "router", transport: { link: { tls: { root_ca_certificate: '
        '"ca.pem", listen_certificate: "router.pem", listen_private_key: '
        '"router-key.pem" } } } }'
    )
    (tmp_path / "client.json5").write_text(
        '{ mode: "client", transport: { link: { tls: { root_ca_certificate: '
        '"ca.pem", verify_name_on_connect: true } } } }'
    )
    ep = "tls/localhost:" + free_loopback_endpoint().rsplit(":", 1)[1]
    client = lambda: LinkConfig(config_file=str(tmp_path / "client.json5"), connect=(ep,))  # noqa: E731
    with spawn_cli("router", "--config", str(tmp_path / "router.json5"), "--listen", ep, ready="router"):
        with vehicle_node(name="tls-1", link=client()) as node, tuner(link=client()) as t:
            assert t.wait_for_vehicle("tls-1", 5)
            assert t.push("tls-1", gainset("aggressive")).status == "applied"
            assert node.active_id == gainset("aggressive")["id"]
        with tuner(link=LinkConfig(connect=(ep,))) as untrusting:  # no CA: the handshake fails
            assert not untrusting.wait_connected(1.0)


_LAB_DIRS: dict = {}  # router endpoint -> the folder `lab init` wrote for it


@pytest.fixture(scope="module")
def lab(tmp_path_factory):
    """A router with a lab written by `eagle-tuner lab init` (group g1 with vehicle lab-1: usrpwd +
    access control) and the vehicle lab-1 logged in with its own login."""
    d = tmp_path_factory.mktemp("lab") / "lab"
    ep = free_loopback_endpoint()
    r = run_cli("lab", "init", "--groups", "g1", "--vehicles", "g1:lab-1", "-o", str(d), "--router", ep)
    assert r.returncode == 0, r.stderr
    _LAB_DIRS[ep] = d
    with spawn_cli("router", "--config", str(d / "router.json5"), ready="router"):
        with vehicle_node(name="lab-1", link=_role(ep, "vehicle")) as node:
            yield ep, node


def _role(ep, role):
    path = {"vehicle": "vehicles/lab-1.json5", "tuner": "tuners/g1.json5"}[role]
    return LinkConfig(config_file=str(_LAB_DIRS[ep] / path), connect=(ep,))


def test_a_tuner_user_pushes_and_receives_telemetry(lab):
    ep, node = lab
    with tuner(link=_role(ep, "tuner")) as t:
        assert t.wait_for_vehicle("lab-1", 5)
        with t.subscribe_telemetry("lab-1") as st:
            new = gainset("aggressive")
            assert t.push("lab-1", new).status == "applied" and node.active_id == new["id"]
            assert st.wait_for(50, 5) and st.stats().lost == 0
            assert t.push("lab-1", gainset()).status == "applied"


def test_without_credentials_no_push(lab):
    ep, node = lab
    before = node.active_id
    # client mode: the router refuses the login, so the session does not even open
    with pytest.raises(LinkConfigError):
        open_session(LinkConfig(mode="client", connect=(ep,)))
    # peer mode opens (Zenoh keeps retrying) but is never linked: nothing can be pushed
    with tuner(link=LinkConfig(connect=(ep,))) as anon:
        assert not anon.wait_connected(1.0)
        assert anon.push("lab-1", gainset("aggressive"), timeout=0.5).status == "unreachable"
    # wrong password: the same
    with tuner(link=LinkConfig(connect=(ep,), user="tuner-g1", password="wrong-" * 4)) as wrong:
        assert not wrong.wait_connected(1.0)
        assert wrong.push("lab-1", gainset("aggressive"), timeout=0.5).status == "unreachable"
    assert node.active_id == before


def test_a_vehicle_user_cannot_query_gains(lab):
    ep, node = lab
    before = node.active_id
    with tuner(link=_role(ep, "vehicle")) as other:
        assert other.wait_connected(3)  # logged in ...
        time.sleep(0.2)
        r = other.push("lab-1", gainset("aggressive"), timeout=0.5)
        assert r.status == "unreachable"  # ... but its query never reaches the vehicle
    assert node.active_id == before


def test_only_vehicles_publish_telemetry(lab):
    ep, node = lab
    with tuner(link=_role(ep, "tuner")) as watcher:
        assert watcher.wait_for_vehicle("lab-1", 5)
        with watcher.subscribe_telemetry("lab-1") as st:
            assert st.wait_for(20, 5)
            forgers = {}
            for role in ("tuner", "vehicle"):
                s = open_session(_role(ep, role))
                forgers[role] = s
            try:
                # The vehicle login's forger learns of the watcher's subscription (a put before that
                # is lost); the tuner login never does (the router shares no telemetry route with it).
                assert wait_subscribed(forgers["vehicle"], "eagle/lab-1/telemetry")
                for role, s in forgers.items():
                    for _ in range(20):
                        s.put("eagle/lab-1/telemetry", fake_telemetry("lab-1", f"fake-{role}"))
                        time.sleep(0.005)  # the forgery's pace, not a synchronisation
                end = time.monotonic() + 10.0  # the control's 20 (the vehicle login's) have all come
                while st.stats().spoofed < 20 and time.monotonic() < end:
                    time.sleep(0.02)
                ids = {tm.gains_id for tm in st.drain()}
                spoofed = st.stats().spoofed
            finally:
                for s in forgers.values():
                    s.close()
        # a tuner (and a session without credentials, which is not even linked) cannot inject
        # telemetry: the router drops it. The vehicle's own login gets through the router (the
        # control: the path works), and the stream drops those 20 as unsigned (link/identity.py).
        assert "fake-tuner" not in ids and "fake-vehicle" not in ids
        assert spoofed == 20
        with tuner(link=LinkConfig(connect=(ep,))) as anon:
            anon.session.put("eagle/lab-1/telemetry", fake_telemetry("lab-1", "fake-anon"))
            assert not anon.connected()


def test_the_shipped_lab_files_cannot_authenticate(lab):
    """docs/lab/*.json5 are templates: the router refuses to start on them, and their logins are
    refused by a generated router."""
    ep, _ = lab
    r = run_cli(
        "router",
        "--config",
        str(LAB / "router.json5"),
        "--listen",
        free_loopback_endpoint(),
        "--duration",
        "1",
    )
    assert r.returncode == 2 and "lab init" in r.stderr and "credentials" in r.stderr, r.stderr
    for role in ("tuner", "vehicle"):  # client mode: the router refuses the login, the session does not open
        with pytest.raises(LinkConfigError):
            open_session(LinkConfig(config_file=str(LAB / f"{role}.json5"), connect=(ep,)))


def test_the_router_refuses_placeholder_and_short_passwords(tmp_path):
    (tmp_path / "router.json5").write_text((LAB / "router.json5").read_text())
    for line in ("tuner-g1:CHANGE-ME-tuner-password", "tuner-g1:tuner", "no-colon-here"):
        (tmp_path / "credentials.txt").write_text(line + "\n")
        r = run_cli(
            "router",
            "--config",
            str(tmp_path / "router.json5"),
            "--listen",
            free_loopback_endpoint(),
            "--duration",
            "1",
        )
        assert r.returncode == 2 and "credentials.txt:1" in r.stderr, r.stderr
        assert "tuner-password" not in r.stderr  # the message names the line, never the password


def test_the_router_template_is_what_lab_init_writes():
    """docs/lab/router.json5 shows the rules `lab init` generates (for g1 with sim-1), not older ones."""
    import json

    import zenoh

    from eagle_tuner.link.lab import parse_plan, router_config

    shipped = json.loads(zenoh.Config.from_file(str(LAB / "router.json5")).get_json("access_control"))
    made = router_config(
        parse_plan("g1", ["g1:sim-1"]), listen="tcp/127.0.0.1:7447", router_password="x", dictionary_file="c"
    )["access_control"]

    def key(r):
        return (r["id"], r["permission"], tuple(r["flows"]), tuple(r["messages"]), tuple(r["key_exprs"]))

    assert [key(r) for r in shipped["rules"]] == [key(r) for r in made["rules"]]
    assert [(s["id"], s["usernames"]) for s in shipped["subjects"]] == [
        (s["id"], s["usernames"]) for s in made["subjects"]
    ]
    assert [(p["rules"], p["subjects"]) for p in shipped["policies"]] == [
        (p["rules"], p["subjects"]) for p in made["policies"]
    ]
    assert shipped["default_permission"] == "deny" and shipped["enabled"] is True
