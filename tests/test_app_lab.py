"""The app joins a lab router with a group's login (`eagle-tuner lab init`, docs/lab/), sees a vehicle
logged in there and pushes to it: started exactly as docs/lab/README.md writes it (the group's
file, no --connect), so the file's router endpoint is the one used; a listener on the old default
port 7447 is never contacted."""

from __future__ import annotations

import pytest
from link_helpers import decoy_on, free_loopback_endpoint, gainset, run_cli, spawn_cli, vehicle_node

from eagle_tuner.app.server import AppOptions, start_app
from eagle_tuner.core import presets
from eagle_tuner.link.config import LinkConfig

pytestmark = pytest.mark.timeout(180)


def _lab_init(tmp_path, ep):
    """A lab written by `eagle-tuner lab init`: group g1 with vehicle lab-7 (usrpwd + access control)."""
    d = tmp_path / "lab"
    r = run_cli("lab", "init", "--groups", "g1", "--vehicles", "g1:lab-7", "-o", str(d), "--router", ep)
    assert r.returncode == 0, r.stderr
    return d


def test_the_app_logs_in_to_the_lab_router_and_pushes_there_and_nowhere_else(tmp_path):
    ep = free_loopback_endpoint()  # the router on a port of its own, never 7447
    assert not ep.endswith(":7447")
    lab = _lab_init(tmp_path, ep)
    with (
        decoy_on(7447) as decoy,
        spawn_cli("router", "--config", str(lab / "router.json5"), ready="router"),
    ):
        vlink = LinkConfig(config_file=str(lab / "vehicles" / "lab-7.json5"))
        with vehicle_node(name="lab-7", link=vlink) as node:
            # `eagle-tuner app --zenoh-config lab/tuners/g1.json5 --no-sim-vehicle`, as docs/lab says
            handle = start_app(
                presets.load("eagle-2018"),
                options=AppOptions(
                    port=0,
                    sim_vehicle=False,
                    live_sim=False,
                    zenoh_config=str(lab / "tuners" / "g1.json5"),
                ),
            )
            try:
                assert handle.wait_ready(60.0) and handle.shared.link is not None, handle.shared.warm_error
                client = handle.shared.link.client
                assert client.wait_for_vehicle("lab-7", 10.0)
                new = gainset("aggressive")
                result = client.push("lab-7", new)
                assert result.status == "applied" and node.active_id == new["id"]
                assert client.arm("lab-7")["armed"] is True
                # the CLI as docs/lab writes it: the group's file, no --connect
                r = run_cli(
                    "push",
                    "--zenoh-config",
                    str(lab / "tuners" / "g1.json5"),
                    "--vehicle",
                    "lab-7",
                    "--preset",
                    "first-flight",
                )
                assert r.returncode == 1 and "armed" in r.stdout, r.stdout + r.stderr  # reached, refused
            finally:
                handle.stop()
        if decoy is not None:
            assert decoy.accepted == 0, "a session went to tcp/127.0.0.1:7447 although the file names another"


def test_the_embedded_vehicle_is_not_mixed_into_a_router_login(tmp_path):
    # A client of a router talks to its router: the embedded sim-1 is not linked (and said so),
    # and nothing is added to the file's endpoints, neither 7447 nor sim-1's port.
    ep = free_loopback_endpoint()
    lab = _lab_init(tmp_path, ep)
    with (
        decoy_on(7447) as decoy,
        spawn_cli("router", "--config", str(lab / "router.json5"), ready="router"),
    ):
        vlink = LinkConfig(config_file=str(lab / "vehicles" / "lab-7.json5"))
        with vehicle_node(name="lab-7", link=vlink):
            handle = start_app(
                presets.load("eagle-2018"),
                options=AppOptions(port=0, live_sim=False, zenoh_config=str(lab / "tuners" / "g1.json5")),
            )
            try:
                assert handle.wait_ready(90.0) and handle.shared.link is not None, handle.shared.warm_error
                hub = handle.shared.link
                assert hub.node is not None and not hub.sim_linked
                assert hub.client.wait_for_vehicle("lab-7", 10.0)
                assert hub.client.push("lab-7", gainset("aggressive")).status == "applied"
                assert "sim-1" not in hub.client.vehicles()
            finally:
                handle.stop()
        if decoy is not None:
            assert decoy.accepted == 0


def test_without_the_login_the_app_never_links(tmp_path):
    ep = free_loopback_endpoint()
    lab = _lab_init(tmp_path, ep)
    with spawn_cli("router", "--config", str(lab / "router.json5"), ready="router"):
        handle = start_app(
            presets.load("eagle-2018"),
            options=AppOptions(port=0, sim_vehicle=False, live_sim=False, connect=(ep,)),
        )
        try:
            assert handle.wait_ready(60.0)
            client = handle.shared.link.client
            assert not _connected_within(client, 3.0)  # refused by the router's usrpwd check
        finally:
            handle.stop()


def _connected_within(client, seconds: float) -> bool:
    import time

    end = time.monotonic() + seconds
    while time.monotonic() < end:
        if client.connected():
            return True
        time.sleep(0.1)
    return False
