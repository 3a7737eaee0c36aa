"""A slow page gets fewer streamed updates, never a growing backlog (app/pacing.py), against the
app's embedded sim-1 with its scene at 30 Hz:

- a page that keeps up acknowledges what it painted; a page whose main thread is busy (a script
  blocking it 0.9 s of every 1 s) is sent fewer updates and never has more than `pacing.WINDOW`
  paced batches waiting (counted in the page, at each drain of viser's queue: as found, every pose
  of the busy second was applied at once, ~30 of them, and a click waited behind them);
- a raw websocket client that never reads: what the server holds for it (viser's per-client buffer,
  the socket's write buffer) stays bounded while its tab's streams go on;
- the Fly tab answers a click within 0.5 s (median of five; none beyond 2 s), on the page's clock, while both cores are loaded by a
  busy loop bounded in time (ended in the test).
"""

from __future__ import annotations

import socket
import statistics
import subprocess
import sys
import threading
import time

import pytest
from browser_helpers import chromium_context, field_input, have_chromium, open_app, wait_for
from link_helpers import embedded_app

from eagle_tuner.app._viser_private import backlog, element_id

pytestmark = [pytest.mark.timeout(420)]

browser = pytest.mark.browser
needs_chromium = pytest.mark.skipif(not have_chromium(), reason="needs /usr/bin/chromium (CI installs it)")


@pytest.fixture(scope="module")
def app(tmp_path_factory):
    with embedded_app(tmp_path_factory.mktemp("presets"), scene_fps=30.0, ready_s=180.0) as handle:
        yield handle


def _new_tab(app, known):
    return wait_for(lambda: next((t for t in app.shared.each_tab() if id(t) not in known), None), 15.0)


def _observe(seconds: float, sample) -> list:
    """`sample()` every 50 ms for `seconds` (an observation window, not a wait for a condition)."""
    out, stop = [], threading.Event()
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        out.append(sample())
        stop.wait(0.05)
    return out


@browser
@needs_chromium
def test_a_busy_page_gets_fewer_updates_and_never_a_backlog(app):
    with chromium_context() as ctx:
        known = {id(t) for t in app.shared.each_tab()}
        page = open_app(ctx, app.url)
        tab = _new_tab(app, known)
        pacer, fly = tab.pacer, tab.panels["Fly"]
        wait_for(lambda: pacer.stats()["active"] and pacer.stats()["acked"] >= 10, 60.0)
        page.evaluate(f"window.__eagleFrameCap.watchPoses({fly.scene.root.name!r})")

        def window(seconds):
            s0, f0 = pacer.stats(), fly.frames
            samples = _observe(seconds, lambda: pacer.stats()["outstanding"])
            s1 = pacer.stats()
            return s1["sent"] - s0["sent"], fly.frames - f0, max(samples), s1

        sent_fast, frames_fast, out_fast, _ = window(3.0)
        assert out_fast <= pacer.window + 1
        assert frames_fast > 0

        page.evaluate(
            """() => { window.__busy = setInterval(() => {
                 const end = performance.now() + 900; while (performance.now() < end) {} }, 1000); }"""
        )
        page.evaluate(f"window.__eagleFrameCap.watchPoses({fly.scene.root.name!r})")  # counts anew
        skipped0 = pacer.stats()["skipped"]
        sent_busy, frames_busy, out_busy, s_busy = window(5.0)
        page.evaluate("() => clearInterval(window.__busy)")
        poses = page.evaluate("window.__eagleFrameCap.poseBacklog()")
        paced = page.evaluate("window.__eagleFrameCap.paced()")
        print(
            f"\nfast page: {sent_fast / 3.0:.1f} updates/s; busy page: {sent_busy / 5.0:.1f} updates/s, "
            f"at most {out_busy} unacknowledged, {poses} poses and {paced['backlog']} batches waiting at one drain"
        )
        # The busy page is sent fewer updates per second, and never more than the window (or one
        # probe past it) waits for it; the server skipped ticks instead of queueing them.
        assert sent_busy / 5.0 < sent_fast / 3.0, (sent_busy, sent_fast)
        assert out_busy <= pacer.window + 1, out_busy  # the window, and a probe after PROBE_S
        assert s_busy["skipped"] > skipped0
        assert poses <= pacer.window + 1, poses
        # Once the page is free again it keeps up again: acknowledgements catch up.
        wait_for(lambda: pacer.stats()["outstanding"] < pacer.window, 10.0)
        page.close()


def _raw_socket(port: int):
    """A websocket that says hello as a viewer does (so the app builds its tab) and never reads;
    a small receive buffer, so the server meets a full socket within seconds."""
    import msgspec.msgpack
    import viser
    from websockets.sync.client import connect

    sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    sock.connect(("127.0.0.1", port))
    ws = connect(
        f"ws://127.0.0.1:{port}",
        sock=sock,
        subprotocols=[f"viser-v{viser.__version__}"],
        max_size=None,
        open_timeout=10,
    )
    hello = {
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
    ws.send(msgspec.msgpack.encode(hello))
    return ws


def test_a_client_that_never_reads_is_held_a_bounded_backlog(app):
    known = {id(t) for t in app.shared.each_tab()}
    ws = _raw_socket(app.port)
    try:
        tab = _new_tab(app, known)
        fly, cid = tab.panels["Fly"], tab.client.client_id
        server = app.server
        # The socket is full once the server's sender has bytes it cannot write.
        wait_for(lambda: backlog(server, cid)[1] > 0, 60.0)
        f0 = fly.frames
        samples = _observe(6.0, lambda: backlog(server, cid))
        frames = fly.frames - f0
        first = samples[: len(samples) // 2]
        last = samples[len(samples) // 2 :]
        print(
            f"\nnon-reading client: {frames} scene updates made in 6 s; held: at most "
            f"{max(m for m, _ in samples)} messages, {max(b for _, b in samples)} bytes"
        )
        assert frames > 30  # its streams went on (never acknowledged: not paced)
        # What is held does not grow with the updates made: the newest of each element's
        # properties in viser's buffer, and one write's worth of bytes.
        assert max(m for m, _ in last) <= max(m for m, _ in first) + 10, samples
        assert max(m for m, _ in samples) < 500, samples
        assert max(b for _, b in samples) < 2 * 1024 * 1024, samples
    finally:
        ws.close()


def _busy_cores(seconds: float) -> list[subprocess.Popen]:
    loop = f"import time\nend = time.monotonic() + {seconds}\nwhile time.monotonic() < end:\n    pass\n"
    return [subprocess.Popen([sys.executable, "-c", loop]) for _ in range(2)]


@browser
@needs_chromium
def test_the_fly_tab_answers_a_click_within_half_a_second_on_a_loaded_machine(app):
    with chromium_context() as ctx:
        known = {id(t) for t in app.shared.each_tab()}
        page = open_app(ctx, app.url)
        tab = _new_tab(app, known)
        fly = tab.panels["Fly"]
        wait_for(lambda: tab.pacer.stats()["active"], 60.0)
        page.get_by_role("tab", name="Fly", exact=True).click()
        box = field_input(page, element_id(fly.sliders[0]))
        box.wait_for(state="visible", timeout=10_000)
        level = page.get_by_role("button", name="Level", exact=True)
        # The page's clock: from the press of "Level" to the roll box showing 0 (the server's
        # answer applied), polled in the page every 10 ms.
        page.evaluate(
            """(uuid) => {
              window.__clicks = [];
              document.addEventListener('pointerdown', () => { window.__t0 = performance.now(); }, true);
              const box = () => { const el = document.getElementById(uuid);
                return el.tagName === 'INPUT' ? el : el.parentElement.querySelector('input.mantine-NumberInput-input, input:not([type=hidden])'); };
              setInterval(() => { if (window.__t0 !== undefined && box().value === '0') {
                  window.__clicks.push(performance.now() - window.__t0); window.__t0 = undefined; } }, 10);
            }""",
            element_id(fly.sliders[0]),
        )
        procs = _busy_cores(60.0)
        try:
            for i in range(5):
                fly.sliders[0].value = 10.0 + i  # shown in the box (programmatic: flies nothing)
                wait_for(lambda v=10.0 + i: box.input_value() == f"{v:g}", 10.0)
                level.click()
                wait_for(lambda n=i + 1: page.evaluate("window.__clicks.length") >= n, 10.0)
            times = page.evaluate("window.__clicks")
        finally:
            for p in procs:
                p.kill()
                p.wait(timeout=5.0)
        print(f"\nFly tab, both cores busy: click -> answer {[round(t) for t in times]} ms")
        # The typical click within 0.5 s, and none frozen: the freeze found took 155 s; one click
        # of five at 0.65 s was seen once when the whole suite ran beside the two busy loops
        assert statistics.median(times) <= 500.0, times
        assert max(times) <= 2000.0, times
        page.close()
