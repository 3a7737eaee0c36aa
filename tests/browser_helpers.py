"""Real headless Chromium (Debian's /usr/bin/chromium) through Playwright, for app tests and benchmarks.

Flags: no network beyond loopback (field notes: without them Chromium keeps calling home), software
WebGL so viser's scene renders, and a fresh profile per launch that is deleted afterwards.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
import time

CHROMIUM = "/usr/bin/chromium"
ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--use-gl=swiftshader",
    "--enable-unsafe-swiftshader",
]


def have_chromium() -> bool:
    return os.path.exists(CHROMIUM)


@contextlib.contextmanager
def chromium_context(*, width: int = 1280, height: int = 820, **options):
    """A persistent Playwright context on a fresh profile; everything is closed and removed after.
    `options` go to Playwright's launch_persistent_context (e.g. ignore_https_errors=True)."""
    from playwright.sync_api import sync_playwright

    profile = tempfile.mkdtemp(prefix="eagle-chromium-")
    try:
        with sync_playwright() as pw:
            ctx = pw.chromium.launch_persistent_context(
                profile,
                executable_path=CHROMIUM,
                args=ARGS,
                headless=True,
                viewport={"width": width, "height": height},
                accept_downloads=True,
                **options,
            )
            try:
                yield ctx
            finally:
                ctx.close()
    finally:
        shutil.rmtree(profile, ignore_errors=True)


def open_app(ctx, url: str, *, timeout_s: float = 30.0):
    """A new page on the app, after the tuning panel has rendered (its summary shows a spectral radius)."""
    page = ctx.new_page()
    page.goto(url)
    page.get_by_text("spectral radius").filter(visible=True).first.wait_for(timeout=timeout_s * 1000)
    dismiss_notices(page)
    return page


def dismiss_notices(page) -> None:
    """Close viser's "Software WebGL rendering detected" notice if it is shown."""
    with contextlib.suppress(Exception):
        note = page.locator(".mantine-Notification-root").filter(has_text="Software WebGL")
        if note.count():
            note.first.locator("button").first.click(timeout=2000)


def wait_for(predicate, timeout_s: float = 10.0, interval: float = 0.05):
    deadline = time.monotonic() + timeout_s
    while True:
        value = predicate()
        if value:
            return value
        if time.monotonic() > deadline:
            raise TimeoutError(f"condition not met within {timeout_s} s")
        time.sleep(interval)


#: A FixedRateClock's default max_lag (sim/clock.py): the most a late loop catches up back to back.
MAX_LAG_S = 0.25  # not imported: this module stays free of the app's imports


def assert_paced(steps, fs: float, *, seconds: float = 1.0, timeout: float = 30.0) -> None:
    """A loop paced by its clock at `fs`: it advances (`seconds` of samples arrive within
    `timeout`, however slow the machine) and never runs ahead of its deadlines (sample k waits for
    t0 + k/fs, so no interval holds more than its own samples plus a catch-up of at most
    MAX_LAG_S). Neither bound depends on how loaded the machine is."""
    n0, t0 = steps(), time.monotonic()
    wait_for(lambda: steps() >= n0 + seconds * fs, timeout)
    n, elapsed = steps() - n0, time.monotonic() - t0
    assert n <= (elapsed + MAX_LAG_S) * fs + 2, (
        f"{n} samples in {elapsed:.2f} s at {fs} Hz: ahead of its clock"
    )


class ViserSocket:
    """A headless "browser": viser's websocket protocol driven from Python (field notes).

    Connects with subprotocol ``viser-v<version>``, sends a first ViewerCameraMessage (the server
    counts the client as connected, building its tab, after it), decodes every window of messages
    the server sends (zstd msgpack + binary buffers) into `self.messages`, and sends GUI updates
    as a browser does, which fire the handles' on_update callbacks.
    """

    def __init__(self, port: int, *, path: str = "", origin: str | None = None, headers=None, ssl=None):
        import threading

        import msgspec.msgpack
        import viser
        import zstandard
        from websockets.sync.client import connect

        self._msgpack = msgspec.msgpack
        self._zstd = zstandard.ZstdDecompressor()
        self.ws = connect(
            f"{'wss' if ssl is not None else 'ws'}://127.0.0.1:{port}{path}",
            subprotocols=[f"viser-v{viser.__version__}"],
            max_size=None,
            # A bound, not a pace: a fresh app's first handshake waited >10 s once in a full CI run
            # (its start-up threads loading the simulator); nothing waits it out when it answers.
            open_timeout=30,
            origin=origin,
            additional_headers=headers,
            ssl=ssl,
        )
        self.messages: list[dict] = []
        self.closed_by: Exception | None = None
        self._lock = threading.Lock()
        self._closed = False
        self._rx = threading.Thread(target=self._receive, daemon=True)
        self._rx.start()
        self.send(
            {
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
        )

    def _receive(self) -> None:
        while not self._closed:
            try:
                raw = self.ws.recv(timeout=0.5)
            except TimeoutError:
                continue
            except Exception as e:
                self.closed_by = e  # e.g. ConnectionClosedError(1011) when the server dropped us
                return
            n_inner = int.from_bytes(raw[0:8], "little")
            n_comp = int.from_bytes(raw[8:16], "little")
            inner = self._zstd.decompress(raw[16 : 16 + n_comp], max_output_size=n_inner)
            batch = self._msgpack.decode(inner)
            with self._lock:
                self.messages.extend(batch["messages"])

    def send(self, message: dict) -> None:
        self.ws.send(self._msgpack.encode(message))

    @property
    def alive(self) -> bool:
        """The server has not closed this connection."""
        return self.closed_by is None and self._rx.is_alive()

    def set_value(self, uuid: str, value) -> None:
        self.send({"type": "GuiUpdateMessage", "uuid": uuid, "updates": {"value": value}})

    def of_type(self, kind: str) -> list[dict]:
        with self._lock:
            return [m for m in self.messages if m.get("type") == kind]

    def updates_of(self, uuid: str) -> list[dict]:
        return [m["updates"] for m in self.of_type("GuiUpdateMessage") if m.get("uuid") == uuid]

    def handled(self, client, timeout: float = 10.0) -> None:
        """Return once the server has handled every message this socket sent before the call (the
        camera marker of `page_barrier`, sent on this socket; `client` is this socket's tab's)."""
        marker, message = _camera_probe(client)
        self.send(message)
        wait_for(lambda: client.camera.image_height == marker, timeout)

    def barrier(self, client, timeout: float = 10.0) -> None:
        """Return once this socket has received everything the server queued for `client` (this
        socket's tab) before the call: a hidden markdown queued after it arrives after it (one
        client's messages go out in order); TimeoutError if the server dropped the connection."""
        probe = client.gui.add_markdown("", visible=False)
        try:
            uuid = handle_id(probe)
            wait_for(lambda: any(m.get("uuid") == uuid for m in self.of_type("GuiMarkdownMessage")), timeout)
        finally:
            probe.remove()

    def close(self) -> None:
        self._closed = True
        try:
            self.ws.close()
        finally:
            self._rx.join(timeout=2.0)


def field_input(page, uuid: str):
    """The typed-entry <input> of a viser control: the element itself (number, text) or, for a
    slider, the number box viser puts beside it."""
    el = page.locator(f"[id='{uuid}']")
    if el.count() == 0:
        # Text fields carry the uuid only on their label: take the input of the label's row.
        row = page.locator(f"label[for='{uuid}']").locator(
            "xpath=ancestor::div[contains(@class, 'mantine-Flex-root')][1]"
        )
        return row.locator("input, textarea").first
    if el.evaluate("e => e.tagName") in ("INPUT", "TEXTAREA"):
        return el
    return el.locator("xpath=..").locator("input.mantine-NumberInput-input, input:not([type=hidden])").first


def type_value(page, uuid: str, value) -> None:
    """Type a value into a control as a user does: select all, type, Enter."""
    box = field_input(page, uuid)
    box.click()
    box.fill(str(value))
    box.press("Enter")


def uplot_state(page, uuid: str) -> dict | None:
    """What the browser's uPlot chart holds (viser's __viserTestpoints): points and x/y scales."""
    return page.evaluate(
        """(u) => { const tp = window.__viserTestpoints && window.__viserTestpoints.uplots;
        const c = tp && tp[u] && tp[u].chart; if (!c) return null;
        return {n: c.data[0].length, last: Array.from(c.data.map(s => s[s.length - 1])),
                xmin: c.scales.x.min, xmax: c.scales.x.max}; }""",
        uuid,
    )


def handle_id(handle) -> str:
    """viser's id of a GUI control on the page (websocket messages, DOM ids), read through the
    app's one fence around viser's internals (app/_viser_private.py)."""
    from eagle_tuner.app._viser_private import element_id

    return element_id(handle)


class CallbackWatch:
    """How many callbacks viser has queued on its thread pool and not finished, so a test can wait
    for "every callback of what was sent has run" instead of sleeping a guess.

    viser 1.1.1 runs sync callbacks (GUI updates, connect/disconnect) on one ThreadPoolExecutor,
    its private `_thread_executor` (tests only: the app's own viser internals are fenced in
    app/_viser_private.py); this wraps its `submit`. Callbacks queued before the watch was made are
    not counted: make it before sending. A message's handler queues its callbacks on viser's event
    loop in arrival order, so once the server has handled the last message sent (a value it set,
    `page_barrier`), `drain()` returns after every callback of every earlier message, too.
    """

    def __init__(self, server):
        import threading

        pool = server._thread_executor
        self._idle = threading.Condition()
        self._pending = 0
        self.submitted = 0  #: callbacks counted so far (a test can check the watch saw its burst)
        submit = pool.submit

        def counted(fn, /, *args, **kwargs):
            with self._idle:
                self._pending += 1
                self.submitted += 1
            try:
                future = submit(fn, *args, **kwargs)
            except BaseException:
                self._done(None)
                raise
            future.add_done_callback(self._done)
            return future

        pool.submit = counted
        self._undo = lambda: setattr(pool, "submit", submit) if pool.submit is counted else None

    def _done(self, _future) -> None:
        with self._idle:
            self._pending -= 1
            self._idle.notify_all()

    def drain(self, timeout_s: float = 10.0) -> None:
        """Return once no counted callback is queued or running; TimeoutError after `timeout_s`."""
        with self._idle:
            if not self._idle.wait_for(lambda: self._pending == 0, timeout_s):
                raise TimeoutError(f"{self._pending} viser callback(s) still pending after {timeout_s} s")

    def close(self) -> None:
        self._undo()


_probes = iter(range(10**6))


def _camera_probe(client) -> tuple[int, dict]:
    """A camera message as the server has `client`'s camera, its image height a fresh marker."""
    marker = 100_000 + next(_probes)
    cam = client.camera
    return marker, {
        "type": "ViewerCameraMessage",
        "wxyz": [float(x) for x in cam.wxyz],
        "position": [float(x) for x in cam.position],
        "fov": float(cam.fov),
        "near": float(cam.near),
        "far": float(cam.far),
        "image_height": marker,
        "image_width": int(cam.image_width),
        "look_at": [float(x) for x in cam.look_at],
        "up_direction": [float(x) for x in cam.up_direction],
    }


def page_barrier(page, client, timeout_s: float = 10.0) -> None:
    """Return once the server has handled every message `page` sent before this call.

    The page sends a camera message carrying a marker (its image height) through viser's own socket
    (`window.__viserMutable.sendMessage`, viser's hook for its browser tests); viser handles one
    client's messages in order, so when the server's camera state shows the marker, every earlier
    message was handled (their callbacks queued: `CallbackWatch.drain` waits for those). The other
    camera fields are sent as the server has them; the page's next camera move overwrites the marker.
    """
    marker, message = _camera_probe(client)
    page.evaluate("(m) => window.__viserMutable.sendMessage(m)", message)
    wait_for(lambda: client.camera.image_height == marker, timeout_s)
