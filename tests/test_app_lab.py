"""The app joins a lab router with a group's login (`eagle-tuner lab init`, docs/lab/), sees a vehicle logged in there and pushes to it."""

from __future__ import annotations

import pytest
from link_helpers import free_loopback_endpoint, gainset, run_cli, spawn_cli, vehicle_node

from eagle_tuner.app.server import AppOptions, start_app
from eagle_tuner.core import presets
from eagle_tuner.link.config import LinkConfig

pytestmark = pytest.mark.timeout(120)


def _lab_init(tmp_path, ep):
    """A lab written by `eagle-tuner lab init`: group g1 with vehicle lab-7 (usrpwd + access control)."""
    d = tmp_path / "lab"
    r = run_cli("lab", "init", "--groups", "g1", "--vehicles", "g1:lab-7", "-o", str(d), "--router", ep)
    assert r.returncode == 0, r.stderr
    return d


def test_the_app_logs_in_to_the_lab_router_and_pushes(tmp_path):
    ep = free_loopback_endpoint()
    lab = _lab_init(tmp_path, ep)
    with spawn_cli("router", "--config", str(lab / "router.json5"), ready="router"):
        vlink = LinkConfig(config_file=str(lab / "vehicles" / "lab-7.json5"))
        with vehicle_node(name="lab-7", link=vlink) as node:
            handle = start_app(
                presets.load("eagle-2018"),
                options=AppOptions(
                    port=0,
                    sim_vehicle=False,
                    live_sim=False,
                    connect=(ep,),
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
            finally:
                handle.stop()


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
