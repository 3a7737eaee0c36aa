"""No tab outlives its connection, in every order viser runs the connect and disconnect callbacks.

viser 1.1.1 counts a client as connected at its first camera message and then submits the app's
connect callback (`server._open_tab`, which builds the tab: 0.2-2 s, far longer under load) to its
32-thread pool; when the socket closes it drops the client from `get_clients()` and then submits
the disconnect callback (`server._close_tab`), and only for a client it had counted as connected.
On the pool the two run in any order: the disconnect before the connect starts, while the tab is
built, or after it is registered. Each order is made here on purpose, by holding the callback or
the build on an event, and each must leave no tab, no thread and no entry in the app's
bookkeeping. Then the attack that found the leak: 50 websockets closed within ~0.2 s of connecting
(once 17 of 20 tabs kept their 238 Hz live simulation and the app idled at ~90 % CPU with nobody
connected), after which the app has no tab, no thread more than before, and idles.
"""

from __future__ import annotations

import threading
import time
from types import SimpleNamespace

import msgspec.msgpack
import pytest
import viser
from browser_helpers import ViserSocket, wait_for
from websockets.sync.client import connect

from eagle_tuner.app import server as app_server
from eagle_tuner.app.server import AppOptions, start_app
from eagle_tuner.core import presets

pytestmark = pytest.mark.timeout(180)

HOLD_S = 60.0  #: the longest a held callback or build waits for its release (a bug fails, never hangs)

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


def _idle_cpu(seconds: float = 2.0) -> float:
    """This process's CPU time per wall-clock second over `seconds` (printed, not asserted: it
    follows the machine's load, 25.2 % of one core here at load 23 against 16 % quiet)."""
    c0, t0 = time.process_time(), time.monotonic()
    time.sleep(seconds)  # a measurement window, not a synchronisation
    return (time.process_time() - c0) / (time.monotonic() - t0)


def _bookkeeping(shared) -> dict[str, int]:
    """The size of every container the app's shared state holds: what a forgotten id would grow."""
    return {k: len(v) for k, v in vars(shared).items() if isinstance(v, (dict, set, list, tuple))}


class Callbacks:
    """The app's connect and disconnect callbacks, wrapped: each call counted once it returns, the
    connect optionally held at its start, and the tab's build optionally held before it begins."""

    def __init__(self, monkeypatch, *, hold_connect: bool = False, hold_build: bool = False):
        self.lock = threading.Lock()
        self.opened: list[int] = []  #: client ids whose connect callback returned
        self.closed: list[int] = []  #: client ids whose disconnect callback returned
        self.tabs: list = []  #: every Tab built
        self.connect_entered = threading.Event()
        self.build_entered = threading.Event()
        self.release = threading.Event()
        open_tab, close_tab, tab_class = app_server._open_tab, app_server._close_tab, app_server.Tab

        def held_open(shared, client) -> None:
            try:
                if hold_connect:
                    self.connect_entered.set()
                    assert self.release.wait(HOLD_S), "the connect callback was never released"
                open_tab(shared, client)
            finally:
                with self.lock:
                    self.opened.append(client.client_id)

        def counted_close(shared, client) -> None:
            try:
                close_tab(shared, client)
            finally:
                with self.lock:
                    self.closed.append(client.client_id)

        def held_tab(client, shared, preset):
            if hold_build:
                self.build_entered.set()
                assert self.release.wait(HOLD_S), "the tab's build was never released"
            tab = tab_class(client, shared, preset)
            with self.lock:
                self.tabs.append(tab)
            return tab

        monkeypatch.setattr(app_server, "_open_tab", held_open)
        monkeypatch.setattr(app_server, "_close_tab", counted_close)
        monkeypatch.setattr(app_server, "Tab", held_tab)

    def returned(self, cid: int) -> bool:
        """Both callbacks of client `cid` have returned."""
        with self.lock:
            return cid in self.opened and cid in self.closed


def _start_shared_feed(handle) -> None:
    """What all tabs share, started once by the first tab that selects the vehicle: its telemetry
    feed (a Zenoh subscriber thread). Started before the tabs are counted, so a thread more after
    them is theirs."""
    feed = handle.shared.link.feed("sim-1")
    wait_for(lambda: feed.latest() is not None, 20.0)  # its subscriber delivers


@pytest.fixture(scope="class")
def app():
    handle = start_app(presets.load("eagle-2018"), options=AppOptions(port=0, connect=()))
    try:
        # Warm, so every tab built starts its live simulation (the thread a leaked tab keeps).
        assert handle.wait_ready(120.0), handle.shared.warm_error
        _start_shared_feed(handle)
        yield handle
    finally:
        handle.stop()


def _new_client(handle, before: set[int]) -> int:
    """The id of the one client viser has counted as connected since `before`."""
    return wait_for(lambda: set(handle.server.get_clients()) - before, 20.0).pop()


def _settled(handle, cbs: Callbacks, cid: int, threads_before: int, bookkeeping: dict[str, int]) -> None:
    """After both callbacks of `cid` returned: no tab registered, every tab built closed, no thread
    and no bookkeeping entry more than before the client came."""
    wait_for(lambda: cbs.returned(cid), HOLD_S)
    assert cid not in handle.shared.tabs
    assert handle.shared.tabs == {}
    assert all(tab.closed for tab in cbs.tabs), "a tab outlives its connection"
    assert _bookkeeping(handle.shared) == bookkeeping, "a client left an entry behind"
    wait_for(lambda: len(_own_threads()) <= threads_before, 20.0)
    assert len(_own_threads()) <= threads_before, [t.name for t in _own_threads()]


class TestEachOrder:
    """One app for the four orders (its feed and warm simulator shared), stopped before the tests
    below start theirs, so the idle measurement of the last sees only its own app."""

    def test_disconnect_after_the_tab_is_registered_closes_it(self, app, monkeypatch):
        cbs = Callbacks(monkeypatch)
        threads_before, bookkeeping = len(_own_threads()), _bookkeeping(app.shared)
        before = set(app.server.get_clients())
        sock = ViserSocket(app.port)
        cid = _new_client(app, before)
        tab = wait_for(lambda: app.shared.tabs.get(cid), 20.0)
        # Warm: its live simulation runs, the thread a leaked tab would keep.
        wait_for(lambda: tab.live is not None, 20.0)
        sock.close()
        _settled(app, cbs, cid, threads_before, bookkeeping)
        assert cbs.tabs == [tab] and tab.closed

    def test_disconnect_while_the_tab_is_built_closes_it_when_built(self, app, monkeypatch):
        cbs = Callbacks(monkeypatch, hold_build=True)
        threads_before, bookkeeping = len(_own_threads()), _bookkeeping(app.shared)
        before = set(app.server.get_clients())
        sock = ViserSocket(app.port)
        cid = _new_client(app, before)
        assert cbs.build_entered.wait(20.0), "the connect callback never began the tab"
        sock.close()
        wait_for(lambda: cid in cbs.closed, 20.0)  # the disconnect ran: the tab is not built yet
        assert cbs.tabs == [] and cid not in cbs.opened
        cbs.release.set()
        _settled(app, cbs, cid, threads_before, bookkeeping)
        assert len(cbs.tabs) == 1, "the held build was to finish"

    def test_disconnect_before_the_connect_runs_builds_no_tab(self, app, monkeypatch):
        cbs = Callbacks(monkeypatch, hold_connect=True)
        threads_before, bookkeeping = len(_own_threads()), _bookkeeping(app.shared)
        before = set(app.server.get_clients())
        sock = ViserSocket(app.port)
        cid = _new_client(app, before)
        assert cbs.connect_entered.wait(20.0), "viser never ran the connect callback"
        sock.close()
        wait_for(lambda: cid in cbs.closed, 20.0)  # the disconnect ran first
        cbs.release.set()
        _settled(app, cbs, cid, threads_before, bookkeeping)
        assert cbs.tabs == [], "a tab was built for a client already gone"

    def test_disconnect_without_connect_leaves_nothing(self, app, monkeypatch):
        """viser calls neither callback for a socket closed before its first camera message, nor the
        disconnect alone; the disconnect callback called alone still leaves nothing behind."""
        cbs = Callbacks(monkeypatch)
        threads_before, bookkeeping = len(_own_threads()), _bookkeeping(app.shared)
        before = set(app.server.get_clients())
        ws = connect(f"ws://127.0.0.1:{app.port}", subprotocols=[f"viser-v{viser.__version__}"])
        ws.close()  # no camera message: viser never counts it connected
        app_server._close_tab(app.shared, SimpleNamespace(client_id=10**9))  # an id never connected
        assert cbs.closed == [10**9] and cbs.opened == []
        assert set(app.server.get_clients()) == before and app.shared.tabs == {}
        assert _bookkeeping(app.shared) == bookkeeping, "a disconnect without a connect left an entry"
        # ... and the app still serves the next tab, and closes it.
        sock = ViserSocket(app.port)
        cid = _new_client(app, before)
        wait_for(lambda: app.shared.tabs.get(cid), 20.0)
        sock.close()
        _settled(app, cbs, cid, threads_before, bookkeeping)
        assert len(cbs.tabs) == 1


def test_stop_while_a_tab_is_built_closes_it_when_built(monkeypatch):
    cbs = Callbacks(monkeypatch, hold_build=True)
    handle = start_app(presets.load("eagle-2018"), options=AppOptions(port=0, connect=(), sim_vehicle=False))
    try:
        assert handle.wait_ready(120.0), handle.shared.warm_error
        before = set(handle.server.get_clients())
        sock = ViserSocket(handle.port)
        cid = _new_client(handle, before)
        assert cbs.build_entered.wait(20.0), "the connect callback never began the tab"
    finally:
        handle.stop()  # closes the tabs registered by now: this one is not
    sock.close()
    cbs.release.set()
    wait_for(lambda: cid in cbs.opened, HOLD_S)
    assert handle.shared.tabs == {}
    assert len(cbs.tabs) == 1 and cbs.tabs[0].closed, "a tab built during stop() outlives the app"


def test_fifty_quick_connect_close_leave_no_tab_thread_or_load(monkeypatch):
    cbs = Callbacks(monkeypatch)
    handle = start_app(presets.load("eagle-2018"), options=AppOptions(port=0, connect=()))
    try:
        assert handle.wait_ready(120.0), handle.shared.warm_error
        # Started here, so the tabs below are the first ones built, the slow builds the attack raced.
        _start_shared_feed(handle)
        threads_before, bookkeeping = len(_own_threads()), _bookkeeping(handle.shared)
        cpu_before = _idle_cpu()
        camera = msgspec.msgpack.encode(CAMERA)
        for i in range(50):
            ws = connect(f"ws://127.0.0.1:{handle.port}", subprotocols=[f"viser-v{viser.__version__}"])
            ws.send(camera)  # the server now builds this client's tab
            # The attack's shape, not a synchronisation: closed 0-0.2 s later, so the disconnects
            # land before, during and after the builds; every order must end the same way.
            time.sleep(0.004 * i)
            ws.close()
        # Each client sent its camera message before closing, so viser runs both callbacks of each:
        # once all 100 have returned, no tab can still be registered or built later.
        wait_for(lambda: len(cbs.opened) == 50 and len(cbs.closed) == 50, 150.0)
        assert sorted(cbs.opened) == sorted(cbs.closed)
        assert handle.shared.tabs == {}
        assert all(tab.closed for tab in cbs.tabs), "a tab outlives its connection"
        assert _bookkeeping(handle.shared) == bookkeeping, "a disconnect left an entry behind"
        wait_for(lambda: len(_own_threads()) <= threads_before, 20.0)
        assert len(_own_threads()) <= threads_before, [t.name for t in _own_threads()]
        # Idle: what made the app busy with nobody connected was a leaked tab's 238 Hz live
        # simulation (about a third of one core each), on its own thread: none runs, and no tab
        # holds one. Checked by the threads themselves; the CPU time over a window, which follows
        # the machine's load (an absolute 25 % bound failed at load 23), is printed beside the
        # same app's before the tabs.
        assert not [t for t in threading.enumerate() if t.name == "eagle-live-sim"], (
            "a live simulation runs on"
        )
        assert all(tab.live is None for tab in cbs.tabs)
        print(
            f"idle CPU after 50 quick tabs: {_idle_cpu() * 100:.1f} % of one core, before them "
            f"{cpu_before * 100:.1f} % ({len(cbs.tabs)} tabs built)"
        )
    finally:
        handle.stop()
