"""The app's lifecycle: start the viser server, build a `Tab` per browser tab, warm up, stop.

``start_app(preset, options=...)`` returns an `AppHandle` at once with the page already served;
the simulator's JIT and the Zenoh link come up in a background thread while each tab shows a
"warming up" notice (issue 5: the page within 3 s of the command, heavy work after).
"""

from __future__ import annotations

import threading
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass

from ..core.presets import Preset, PresetStore
from .preview import linear_step

__all__ = ["AppOptions", "AppHandle", "start_app"]


@dataclass(frozen=True)
class AppOptions:
    host: str = "127.0.0.1"
    port: int = 8080  #: 0 picks a free port (tests)
    #: Zenoh endpoints of vehicles/routers to reach; None = tcp/127.0.0.1:7447, where a separately
    #: started `eagle-tuner vehicle` listens by default.
    connect: tuple[str, ...] | None = None
    sim_vehicle: bool = True  #: start the embedded simulated vehicle
    #: where the embedded vehicle listens; None = the CLI's default tcp/127.0.0.1:7447 when free,
    #: else a free loopback port (app/linkhub.py)
    sim_listen: str | None = None
    live_sim: bool = True  #: run a live simulation per tab
    scene_fps: float = 30.0  #: pose updates per second sent to each tab's 3D scene
    #: the browser's 3D frame cap (app/frame_cap.py): "auto" (30 fps on a GPU-less renderer), "off", or fps
    frame_cap: str | int = "auto"
    presets_root: str | None = None  #: where "save as" writes (default: core.presets.user_root())
    allow_remote: bool = False  #: allow non-loopback Zenoh endpoints in `connect`
    #: a json5 Zenoh config for the tuner's session (lab logins, TLS: docs/lab/tuner.json5)
    zenoh_config: str | None = None
    verbose: bool = False


class Shared:
    """What every tab shares: presets on disk, the link and vehicles, warm-up state, the tabs."""

    def __init__(self, server, preset: Preset, options: AppOptions):
        self.server = server
        self.preset = preset
        self.options = options
        self.store = PresetStore(options.presets_root) if options.presets_root else PresetStore()
        self.tabs: dict[int, object] = {}
        self.tabs_lock = threading.Lock()
        self.ready = threading.Event()
        self.warm_error: str | None = None
        self.sim = None  #: eagle_tuner.sim once imported and compiled
        self.link = None  #: a LinkHub once the link is up (app/linkhub.py)
        self.stopping = threading.Event()

    def previewer(self) -> Callable:
        """The nonlinear simulator once warm (one per tab: it keeps the last band's plant set), else linear."""
        if self.sim is None:
            return linear_step
        from .preview import NonlinearPreview

        return NonlinearPreview(self.sim)

    def extra_panels(self):
        from .panels import extra_panels

        return extra_panels()

    def each_tab(self):
        with self.tabs_lock:
            return list(self.tabs.values())


class AppHandle:
    """A running app; `stop()` (or leaving the `with` block) ends the server and every thread."""

    def __init__(self, server, shared: Shared, warm: threading.Thread):
        self.server = server
        self.shared = shared
        self._warm = warm

    @property
    def port(self) -> int:
        return self.server.get_port()

    @property
    def url(self) -> str:
        host = self.shared.options.host
        return f"http://{'127.0.0.1' if host in ('0.0.0.0', '') else host}:{self.port}"

    def wait_ready(self, timeout: float = 60.0) -> bool:
        return self.shared.ready.wait(timeout)

    def stop(self) -> None:
        self.shared.stopping.set()
        for tab in self.shared.each_tab():
            tab.close()
        self._warm.join(timeout=5.0)  # a daemon thread: a compile in progress does not hold up Ctrl-C
        if self.shared.link is not None:
            self.shared.link.close()
        self.server.stop()

    def __enter__(self) -> AppHandle:
        return self

    def __exit__(self, *exc) -> None:
        self.stop()


def _warm_up(shared: Shared) -> None:
    """Import and compile the simulator, then bring up the link; tabs are told when done."""
    from .warmup import warm_up

    try:
        warm_up(shared)
    except Exception as e:  # a failed warm-up leaves a working tuner without live parts
        shared.warm_error = f"{type(e).__name__}: {e}"
    finally:
        shared.ready.set()
        for tab in shared.each_tab():
            tab.on_ready()


def start_app(preset: Preset, *, options: AppOptions = AppOptions()) -> AppHandle:
    import viser

    from .tab import Tab

    # A tab's render loop or details timer may send once more while its browser closes; viser then
    # warns that the message will not be delivered, which for a closed tab is what should happen.
    warnings.filterwarnings("ignore", message=r"Queued a \w+ on a closed connection", category=UserWarning)
    server = viser.ViserServer(
        host=options.host, port=options.port, label="eagle_tuner", verbose=options.verbose
    )
    server.initial_camera.position = (0.75, -0.95, 1.05)
    server.initial_camera.look_at = (0.0, 0.0, 0.6)
    shared = Shared(server, preset, options)

    @server.on_client_connect
    def _(client) -> None:
        try:
            tab = Tab(client, shared, shared.preset)
        except Exception as e:  # never let one tab's failure take the server down
            client.add_notification("This tab could not be built", f"{type(e).__name__}: {e}", color="red")
            raise
        with shared.tabs_lock:
            shared.tabs[client.client_id] = tab
        if shared.ready.is_set():
            tab.on_ready()

    @server.on_client_disconnect
    def _(client) -> None:
        with shared.tabs_lock:
            tab = shared.tabs.pop(client.client_id, None)
        if tab is not None:
            tab.close()

    warm = threading.Thread(target=_warm_up, args=(shared,), name="eagle-warmup", daemon=True)
    warm.start()
    return AppHandle(server, shared, warm)


def serve_forever(handle: AppHandle) -> None:
    try:
        while True:
            time.sleep(1.0)
    finally:
        handle.stop()
