"""The app's lifecycle: start the viser server, build a `Tab` per browser tab, warm up, stop.

``start_app(preset, options=...)`` returns an `AppHandle` at once with the page already served;
the simulator's JIT and the Zenoh link come up in a background thread while each tab shows a
"warming up" notice: the page is up within seconds of the command, the heavy work comes after.
"""

from __future__ import annotations

import ssl
import threading
import time
import warnings
from collections.abc import Callable
from types import ModuleType
from typing import TYPE_CHECKING, Any

from ..core.presets import Preset, PresetStore
from . import drafts
from ._viser_private import start_server
from .access import Gate
from .options import AppOptions
from .panels import extra_panels
from .preview import NonlinearPreview, linear_step
from .tab import Tab
from .text import clean
from .warmup import warm_app

if TYPE_CHECKING:
    import viser

    from .linkhub import LinkHub
    from .panels import Panel, PanelContext

__all__ = ["AppOptions", "AppHandle", "start_app"]


class Shared:
    """What every tab shares: presets on disk, the link and vehicles, warm-up state, the tabs."""

    def __init__(self, server: viser.ViserServer, preset: Preset, options: AppOptions):
        self.server = server
        self.preset = preset
        self.options = options
        self.store = PresetStore(options.presets_root) if options.presets_root else PresetStore()
        self.tabs: dict[int, Tab] = {}  #: client id -> Tab
        self.tabs_lock = threading.Lock()
        self.ready = threading.Event()
        self.warm_error: str | None = None
        #: what the page says while warming up, and how long it takes (app/warmup.py); "" until known
        self.warm_note = ""
        self.sim: ModuleType | None = None  #: eagle_tuner.sim once imported and compiled
        self.link: LinkHub | None = None  #: once the link is up (app/linkhub.py)
        self.stopping = threading.Event()

    def previewer(self) -> Callable[..., Any]:
        """The nonlinear simulator once warm (one per tab: it keeps the last band's plant set), else linear."""
        if self.sim is None:
            return linear_step

        return NonlinearPreview(self.sim)

    def extra_panels(self) -> list[tuple[str, Callable[[PanelContext], Panel]]]:
        return extra_panels()

    def each_tab(self) -> list[Tab]:
        with self.tabs_lock:
            return list(self.tabs.values())


class AppHandle:
    """A running app; `stop()` (or leaving the `with` block) ends the server and every thread."""

    def __init__(self, server: viser.ViserServer, shared: Shared, warm: threading.Thread, gate: Gate) -> None:
        self.server = server
        self.shared = shared
        self._warm = warm
        self.gate = gate  #: the access rules (app/access.py); gate.token is the login token or None

    @property
    def port(self) -> int:
        return self.server.get_port()

    @property
    def url(self) -> str:
        host = self.shared.options.host
        scheme = "https" if self.shared.options.tls_cert else "http"
        if host in ("0.0.0.0", "", "::"):
            host = "127.0.0.1"
        elif ":" in host:
            host = f"[{host}]"
        return f"{scheme}://{host}:{self.port}"

    @property
    def login_url(self) -> str:
        """The URL to open: with the login token when one is required (app/access.py)."""
        return self.url + (self.gate.login_path() if self.gate.token else "")

    def wait_ready(self, timeout: float = 60.0) -> bool:
        return self.shared.ready.wait(timeout)

    def stop(self) -> None:
        self.shared.stopping.set()
        for tab in self.shared.each_tab():
            tab.close()
        self._warm.join(timeout=5.0)  # a daemon thread: a compile in progress does not hold up Ctrl-C
        drafts.close_store(self.shared)  # the last changes reach the drafts file
        if self.shared.link is not None:
            self.shared.link.close()
        self.server.stop()

    def __enter__(self) -> AppHandle:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


def _warm_app(shared: Shared) -> None:
    """Import and compile the simulator, then bring up the link; tabs are told when done."""
    try:
        warm_app(shared)
    except Exception as e:  # a failed warm-up leaves a working tuner without live parts
        shared.warm_error = f"{type(e).__name__}: {e}"
    finally:
        shared.ready.set()
        for tab in shared.each_tab():
            tab.on_ready()


def _tls_context(options: AppOptions) -> ssl.SSLContext | None:
    if options.tls_cert is None and options.tls_key is None:
        return None
    if not (options.tls_cert and options.tls_key):
        raise ValueError("tls: expected both a certificate (--tls-cert) and a key (--tls-key), got one")

    ctx = ssl.SSLContext(ssl.PROTOCOL_TLS_SERVER)
    ctx.minimum_version = ssl.TLSVersion.TLSv1_2
    try:
        ctx.load_cert_chain(options.tls_cert, options.tls_key)
    except (OSError, ssl.SSLError) as e:
        raise ValueError(
            f"tls: cannot load certificate {options.tls_cert!r} with key {options.tls_key!r}: {e}"
        ) from None
    return ctx


#: Largest upload any control accepts (the Fit tab's MCAP is the big one: app/panels/fit.py), by
#: what arrives: an upload declaring more, sending more than it declared, or with the tab's other
#: unfinished uploads above it is dropped (app/_viser_private.UploadLedger).
MAX_UPLOAD_BYTES = 64 * 2**20


def _upload_refused(shared: Shared, client_id: int, name: str, reason: str) -> None:
    with shared.tabs_lock:
        tab = shared.tabs.get(client_id)
    if tab is None:
        return
    threading.Thread(
        target=tab.client.add_notification,
        args=(
            "Upload refused",
            f"{clean(name, 80)} {reason}",
        ),
        kwargs={"color": "red", "auto_close_seconds": 10.0},
        daemon=True,
    ).start()


def _connected(shared: Shared, client_id: int) -> bool:
    """Whether viser still counts the client as connected (False once it has begun its disconnect)."""
    return client_id in shared.server.get_clients()


def _open_tab(shared: Shared, client: viser.ClientHandle) -> None:
    """viser's connect callback: build the client's tab and register it while the client is connected.

    viser 1.1.1 registers a client at its first camera message, then submits this callback to its
    thread pool; on close it removes the client from `get_clients()` and only then submits
    `_close_tab`, and only for a client it had registered. The two run on different pool threads
    in either order, and `_close_tab` may run while the tab is built (0.2 s, seconds under load).
    So the tab is registered under `tabs_lock` only if viser still lists the client then: listed,
    its `_close_tab` has yet to take the lock and will close the tab; not listed, this closes it.
    Nothing is remembered about a client without a tab, so no order leaves anything behind.
    """
    cid = client.client_id
    if shared.stopping.is_set() or not _connected(shared, cid):
        return  # closed (or the app stopped) before its tab was started: no tab to build
    try:
        tab = Tab(client, shared, shared.preset)
    except Exception as e:  # never let one tab's failure take the server down
        client.add_notification("This tab could not be built", f"{type(e).__name__}: {e}", color="red")
        raise
    with shared.tabs_lock:
        # `stop()` sets `stopping` before it takes this lock to close the registered tabs.
        keep = not shared.stopping.is_set() and _connected(shared, cid)
        if keep:
            shared.tabs[cid] = tab
    if not keep:  # its socket closed while the tab was built: nobody else would close it
        tab.close()
        return
    if shared.ready.is_set():
        tab.on_ready()


def _close_tab(shared: Shared, client: viser.ClientHandle) -> None:
    """viser's disconnect callback: close the client's tab if it was registered (else `_open_tab`
    will see the client gone and close or skip it itself)."""
    with shared.tabs_lock:
        tab = shared.tabs.pop(client.client_id, None)
    if tab is not None:
        tab.close()


def start_app(preset: Preset, *, options: AppOptions = AppOptions()) -> AppHandle:
    """Serve the page; ValueError for bad access/TLS options, OSError if the port is taken."""
    # A tab's render loop or details timer may send once more while its browser closes; viser then
    # warns that the message will not be delivered, which for a closed tab is what should happen.
    warnings.filterwarnings("ignore", message=r"Queued a \w+ on a closed connection", category=UserWarning)
    gate = Gate.for_host(options.host, login=options.login, origins=options.allow_origins)
    server = start_server(
        host=options.host,
        port=options.port,
        label="eagle_tuner",
        verbose=options.verbose,
        gate=gate,
        ssl_context=_tls_context(options),
        max_upload_bytes=MAX_UPLOAD_BYTES,
        on_upload_refused=lambda cid, name, reason: _upload_refused(shared, cid, name, reason),
    )
    if options.port != 0 and server.get_port() != options.port:
        # viser moves to the next free port on its own; a lab's bookmarks and proxy would then miss.
        moved = server.get_port()
        server.stop()
        raise OSError(98, f"port {options.port} is in use (viser would have moved to {moved})")
    server.initial_camera.position = (0.75, -0.95, 1.05)
    server.initial_camera.look_at = (0.0, 0.0, 0.6)
    shared = Shared(server, preset, options)
    drafts.store_for(shared)  # read the drafts file now (a tab left open reconnects to its draft)

    # Module-level functions looked up at each call (tests drive them in the orders viser allows).
    server.on_client_connect(lambda client: _open_tab(shared, client))
    server.on_client_disconnect(lambda client: _close_tab(shared, client))

    warm = threading.Thread(target=_warm_app, args=(shared,), name="eagle-warmup", daemon=True)
    warm.start()
    return AppHandle(server, shared, warm, gate)


def serve_forever(handle: AppHandle) -> None:
    try:
        while True:
            time.sleep(1.0)
    finally:
        handle.stop()
