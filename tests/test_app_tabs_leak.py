"""No tab outlives its connection (issue 11 item 5), found with quick connect/close from a raw client.

The attack: 20 websockets closed within ~0.2 s of connecting left 17 tabs, each with its 238 Hz
live simulation, and the app at ~90 % CPU with nobody connected. Here 50 are opened and closed
quickly (loopback, one at a time, bounded), after the simulator is warm so every tab would start
its live simulation, with the embedded simulated vehicle as the attack had it (a tab then takes 0.2-2 s
to build, the window the race needs); afterwards the app has no tab, no thread more than before, and idles.
"""

from __future__ import annotations

import threading
import time

import msgspec.msgpack
import pytest
import viser
from browser_helpers import wait_for
from websockets.sync.client import connect

from eagle_tuner.app.server import AppOptions, start_app
from eagle_tuner.core import presets

pytestmark = pytest.mark.timeout(180)

CAMERA = {
    "type": "ViewerCameraMessage",
    "wxyz": (1.0, 0.0, 0.0, 0.0),
    "position": (1.0, -1.0, 1.0),
    "fov": 1.3,
    "near": 0.01,
    "far": 100.0,
    "image_height": 800,
    "image_width": 1200,
    "look_at": (0.0, 0.0, 0.6),
    "up_direction": (0.0, 0.0, 1.0),
}


def _own_threads() -> list[threading.Thread]:
    """Threads but viser's callback pool (it grows to its 32 workers and keeps them: not a leak)."""
    return [t for t in threading.enumerate() if not t.name.startswith("ThreadPoolExecutor")]


def test_fifty_quick_connect_close_leave_no_tab_thread_or_load():
    handle = start_app(presets.load("eagle-2018"), options=AppOptions(port=0, connect=()))
    try:
        assert handle.wait_ready(120.0), handle.shared.warm_error
        # What all tabs share, started once by the first tab that selects the vehicle: its telemetry
        # feed (a Zenoh subscriber thread). Started here, so the tabs below are the first ones
        # built, the slow builds (0.2-2 s) the attack raced.
        handle.shared.link.feed("sim-1")
        time.sleep(1.0)
        threads_before = len(_own_threads())
        camera = msgspec.msgpack.encode(CAMERA)
        for i in range(50):
            ws = connect(f"ws://127.0.0.1:{handle.port}", subprotocols=[f"viser-v{viser.__version__}"])
            ws.send(camera)  # the server now builds this client's tab
            time.sleep(0.004 * (i % 50))  # closed 0-0.2 s later: while its tab is being built
            ws.close()
        # Every tab closed: none registered, none left running its live simulation.
        wait_for(lambda: not handle.shared.tabs, 20.0)
        time.sleep(2.0)  # a tab built after its disconnect would have registered by now
        assert handle.shared.tabs == {}
        assert not handle.shared.gone, "a disconnect waits for a tab that never comes"
        wait_for(lambda: len(_own_threads()) <= threads_before, 20.0)
        assert len(_own_threads()) <= threads_before, [t.name for t in _own_threads()]
        # Idle: the process uses a small fraction of one core with no client (a leaked tab's
        # simulation at 238 Hz alone took about a third of one).
        c0, t0 = time.process_time(), time.monotonic()
        time.sleep(2.0)
        cpu = (time.process_time() - c0) / (time.monotonic() - t0)
        print(f"idle CPU after 50 quick tabs: {cpu * 100:.1f} % of one core")
        assert cpu < 0.25
    finally:
        handle.stop()
