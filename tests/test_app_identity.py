"""The page says when telemetry is spoofed (issue 11 item 8): a second Zenoh session floods the vehicle's
telemetry key with ARMED; the Vehicle tab keeps showing the real, disarmed vehicle and a count of
the spoofed messages it dropped. Real viser server, a real websocket client, real Zenoh sessions."""

from __future__ import annotations

import time

import pytest
from browser_helpers import ViserSocket, wait_for
from link_helpers import fake_telemetry, free_loopback_endpoint, vehicle_node, wait_subscribed

from eagle_tuner.app.server import AppOptions, start_app
from eagle_tuner.core import presets
from eagle_tuner.link.config import LinkConfig, open_session

pytestmark = pytest.mark.timeout(180)


def test_the_vehicle_tab_counts_spoofed_telemetry_and_shows_the_real_state(tmp_path):
    ep_v, ep_s = free_loopback_endpoint(), free_loopback_endpoint()
    spoofer = open_session(LinkConfig(listen=(ep_s,)))  # the app links to it as to any peer
    try:
        with vehicle_node(ep_v, name="spf-1") as node:
            handle = start_app(
                presets.load("eagle-2018"),
                options=AppOptions(
                    port=0,
                    sim_vehicle=False,
                    live_sim=False,
                    connect=(ep_v, ep_s),
                    scene_fps=5.0,
                    presets_root=str(tmp_path),
                ),
            )
            try:
                assert handle.wait_ready(60.0) and handle.shared.link is not None
                sock = ViserSocket(handle.port)
                try:
                    tab = wait_for(lambda: next(iter(handle.shared.each_tab()), None), 10.0)
                    panel = tab.panels["Vehicle"]
                    wait_for(lambda: panel.vehicle() == "spf-1", 20.0)
                    wait_for(lambda: "online" in panel.status.content, 10.0)
                    # the spoofer learns of the app's subscription (a put before that is lost)
                    assert wait_subscribed(spoofer, "eagle/spf-1/telemetry", 10.0)
                    for i in range(472):  # one second at 472 Hz, status ARMED
                        spoofer.put(
                            "eagle/spf-1/telemetry",
                            fake_telemetry("spf-1", "spoofed", seq=10**6 + i),
                        )
                        time.sleep(1 / 472)  # the flood's pace, not a synchronisation
                    wait_for(lambda: "spoofed message(s) dropped" in panel.status.content, 10.0)
                    status = panel.status.content
                    assert "disarmed" in status and "ARMED" not in status, status
                    assert not node.airframe.armed
                finally:
                    sock.close()
            finally:
                handle.stop()
    finally:
        spoofer.close()
