"""`eagle-tuner app --foxglove`: the page's link serves every vehicle's live telemetry to Foxglove
(app/foxglove_feed.py), here the embedded simulated vehicle's at its full 238 Hz, over real Zenoh."""

from __future__ import annotations

import sys

import numpy as np
from foxglove_helpers import FoxgloveClient
from link_helpers import Proc, free_loopback_endpoint

from eagle_tuner.app.server import AppOptions, start_app
from eagle_tuner.core import presets


def test_the_app_serves_its_vehicles_live_telemetry_to_a_foxglove_client(tmp_path):
    handle = start_app(
        presets.load("eagle-2018"),
        options=AppOptions(
            port=0, connect=(), scene_fps=5.0, sim_listen=free_loopback_endpoint(),
            presets_root=str(tmp_path), live_sim=False, foxglove="127.0.0.1:0",
        ),
    )  # fmt: skip
    try:
        assert handle.wait_ready(180.0) and handle.shared.warm_error is None, handle.shared.warm_error
        hub = handle.shared.link
        assert hub.foxglove_error is None and hub.foxglove.bridge.host == "127.0.0.1"
        fox = FoxgloveClient(hub.foxglove.url)
        try:
            fox.wait_channel("eagle/sim-1/telemetry", 60.0)
            fox.wait_channel("eagle/sim-1/gains/active", 60.0)
            fox.subscribe("eagle/sim-1/telemetry", 1)
            got = fox.messages(300, timeout=60.0)
        finally:
            fox.close()
        assert hub.foxglove.vehicles() == ["sim-1"]
    finally:
        handle.stop()
    seq = np.array([m["seq"] for _t, _ns, m in got])
    assert len(got) == 300 and all(m["vehicle"] == "sim-1" for _t, _ns, m in got)
    assert np.mean(np.diff(seq) == 1) >= 0.95  # every control sample of the 238 Hz loop
    assert abs(np.median(np.diff([m["t"] for _t, _ns, m in got])) - 1 / 238) < 1e-6


def test_the_app_refuses_a_bad_foxglove_address_before_it_starts():
    for bad, expect in (("0.0.0.0:0", "loopback"), ("127.0.0.1:99999", "0..65535")):
        proc = Proc([sys.executable, "-m", "eagle_tuner", "app", "--port", "0", "--foxglove", bad])
        rc = proc.p.wait(timeout=120)
        out = proc.p.stdout.read() if proc.p.stdout else ""
        assert rc == 2 and "--foxglove" in out and expect in out, out
