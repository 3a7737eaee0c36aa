"""Responsiveness of the tuning page in a real browser. Prints medians, p95 and ratios.

What is timed: a user types a new weight into the typed "Q q1 roll" field of a real headless
Chromium page and presses Enter (the 3D scene animating from the live simulation meanwhile), from
the browser's ``input`` event of the commit (web_assets/typed_fields.js) to the moment the page holds both the new K[0, 0] in the gains table and the new
preview in the attitude chart (polled every 4 ms by a timer in the page). Targets: p95 <= 50 ms for K + preview, <= 100 ms for the details.

Peers measured in the same run, to read the browser figure against:
- ``design``: core.design.design alone (the numerical floor);
- ``session``: TuningSession.set (design + nonlinear preview + robustness band), what a change costs
  the server;
- ``socket``: the same change sent over viser's websocket by a Python client, until the new K
  table arrives (server + transport, no browser rendering).
Also reported: start-up (command -> first HTTP answer, with the embedded simulated vehicle; peer:
``python -c "import viser"``), the 3D view's frame rate (three.js renders per second, and
requestAnimationFrame callbacks per second) and the scene pose updates the server sent per second
while the changes were made.

Configurations (`CONFIGS`): the 30 Hz scene with the page's 3D frame cap on "auto" (the default:
on a GPU-less WebGL renderer, as here, 30 fps at half resolution, frames drawn only when the scene
changed, typing into a tuning field pauses the drawing until 1 s after the last keystroke, and an
edit of a tuning field holds frames until its answer and details are applied; web_assets/frame_cap.js;
the value is filled in and Enter pressed at once, so the commit lands in that typing pause, as a
user's Enter within 1 s of the last keystroke does), the same with the cap off
(viser renders as fast as it can while the scene moves, nothing is held; GUI updates are still
applied without waiting for a frame), and the scene paused. Here the browser renders WebGL in
software (SwiftShader) on the same two cores as the server, so how much the 3D view renders, and
when, decides the latency.

``--enter-after 1.2`` presses Enter 1.2 s after filling the value in: the typing pause has ended
and the edit lands on an animating scene (a user who waits before pressing Enter).

Run: python benchmarks/bench_app.py [--changes 40] [--quick] [--enter-after S]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "tests"))

from browser_helpers import ViserSocket, chromium_context, field_input, open_app, wait_for  # noqa: E402

from eagle_tuner.app._viser_private import element_id  # noqa: E402

KEY = "control.Q[0]"

# Armed before the value is typed, so that Playwright's own actionability waits after typing are
# not counted: the clock starts at the page's first `input` event and stops, polled every 4 ms by a
# timer (not by animation frames, which a busy software renderer delays), when the page's DOM holds
# the new K entry and the browser's uPlot chart holds the new preview; a second time is taken when
# the details (the pole chart, sent once the page acknowledged the painted answer) show the new design too.
_ARM = """([markdownText, chartUuid, expectedLast, detailsText, timeoutMs]) => {
    window.__benchInputAt = undefined; window.__benchResult = undefined; window.__benchDetails = undefined;
    if (!window.__benchListening) { window.__benchListening = true;
        document.addEventListener('input', () => { if (window.__benchInputAt === undefined) window.__benchInputAt = performance.now(); }, true); }
    const armed = performance.now();
    const check = () => {
        const t0 = window.__benchInputAt, now = performance.now();
        if (t0 !== undefined) {
            const text = document.body.textContent;
            if (window.__benchResult === undefined) {
                const tp = window.__viserTestpoints && window.__viserTestpoints.uplots && window.__viserTestpoints.uplots[chartUuid];
                let chart = false;
                if (tp) { const d = tp.chart.data[1]; chart = Math.abs(d[d.length - 1] - expectedLast) < 1e-9; }
                if (text.includes(markdownText) && chart) window.__benchResult = now - t0;
            }
            if (window.__benchResult !== undefined && text.includes(detailsText)) { window.__benchDetails = now - t0; return; }
        }
        if (now - armed > timeoutMs) {
            if (window.__benchResult === undefined) window.__benchResult = -1;
            window.__benchDetails = -1; return;
        }
        setTimeout(check, 4);
    };
    setTimeout(check, 4);
}"""

_FPS = """(ms) => new Promise((resolve) => { let n = 0; const t0 = performance.now();
    const tick = () => { n++; if (performance.now() - t0 < ms) requestAnimationFrame(tick); else resolve(n * 1000 / (performance.now() - t0)); };
    requestAnimationFrame(tick); })"""


#: (label, scene pose updates per second, page URL query, the page's 3D frame cap: app/frame_cap.py).
CONFIGS = (
    ("scene 30 Hz, frame cap auto (default)", 30.0, "", "auto"),
    ("scene 30 Hz, frame cap off (no cap, no frame hold; GUI updates still first)", 30.0, "", "off"),
    ("scene paused", 0.0, "", "auto"),
)

_RENDERS = "() => window.__viserTestpoints ? window.__viserTestpoints.rendererInfo.render.frame : -1"


def _browser(app, preset, values, fps, query, cap, enter_after=0.0):
    """Latencies (s), misses, page fps, 3D renders per second, scene update rate and the cap's state."""
    from eagle_tuner.app import frame_cap, render
    from eagle_tuner.app.session import TuningSession
    from eagle_tuner.app.tab import SCENE_HOLD_S

    with chromium_context() as ctx:
        page = open_app(ctx, app.url + "/" + query, timeout_s=60)
        tab = wait_for(lambda: next(iter(app.shared.each_tab()), None), 20.0)
        fly = tab.panels["Fly"]
        fly.rate.value = f"{fps:g}"
        frame_cap.set_cap(tab.client, cap)
        wait_for(
            lambda: page.evaluate("() => window.__eagleFrameCap && window.__eagleFrameCap.mode") == cap, 20.0
        )
        wait_for(lambda: tab.live is not None, 30.0)
        time.sleep(2.0)
        cap_state = page.evaluate(
            "() => { const c = window.__eagleFrameCap; return [c.fps, c.dpr, c.renderer]; }"
        )
        chart = element_id(tab.tuning.preview.attitude)
        box = field_input(page, element_id(tab.tuning.typed[KEY]))  # a typed value, committed on Enter
        lat, details, misses = [], [], 0
        frames0, tf0 = fly.frames, time.perf_counter()
        for v in values:
            text = f"{10**v:g}"
            up = TuningSession(preset, previewer=app.shared.previewer()).set(KEY, text)
            k_text = f"{up.design.K[0, 0]:.4g}"
            last = float(np.asarray(up.preview.angles_deg)[-1, 0])
            svg = render.poles_svg(up.design.poles, up.design.observer_poles)
            pole_title = svg.split("<title>", 1)[1].split("</title>", 1)[0]
            page.evaluate(_ARM, [k_text, chart, last, pole_title, 5000])
            box.fill(text)
            if enter_after:  # the Enter after the typing pause (frame_cap.js) ended: the scene animating
                time.sleep(enter_after)
            box.press("Enter")  # the page sends the typed value when it is committed
            page.wait_for_function("window.__benchDetails !== undefined", timeout=10_000)
            ms, ms_details = page.evaluate("[window.__benchResult, window.__benchDetails]")
            if ms < 0:
                misses += 1
            else:
                lat.append(ms / 1e3)
                if ms_details >= 0:
                    details.append(ms_details / 1e3)
            # Let the scene resume (the tab holds poses SCENE_HOLD_S after an edit): each edit then
            # lands on an animating scene, as a user's first change after watching it does.
            time.sleep(SCENE_HOLD_S + 0.4)
        scene_rate = (fly.frames - frames0) / (time.perf_counter() - tf0)
        page_fps = page.evaluate(_FPS, 3000)
        r0, t0 = page.evaluate(_RENDERS), time.perf_counter()
        time.sleep(3.0)
        renders = (page.evaluate(_RENDERS) - r0) / (time.perf_counter() - t0)
        page.close()
    wait_for(lambda: len(app.shared.each_tab()) == 0, 10.0)
    return lat, details, misses, page_fps, renders, scene_rate, cap_state


def _startup(runs: int = 3) -> tuple[list[float], list[float]]:
    """Seconds from launching `python -m eagle_tuner` to its first HTTP answer, and, as the peer,
    to the end of `python -c "import viser"` (the import floor)."""
    import re
    import signal
    import subprocess
    import urllib.request

    from eagle_tuner.link import free_loopback_endpoint

    app, floor = [], []
    for _ in range(runs):
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-c", "import viser"], check=True)
        floor.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        p = subprocess.Popen(
            [sys.executable, "-m", "eagle_tuner", "--port", "0", "--connect", free_loopback_endpoint()],
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        try:
            for line in p.stdout:
                m = re.search(r"tuning page at (http://\S+)", line)
                if m:
                    urllib.request.urlopen(m.group(1), timeout=10).read()
                    app.append(time.perf_counter() - t0)
                    break
        finally:
            p.send_signal(signal.SIGINT)
            try:
                p.wait(timeout=30)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
    return app, floor


def pct(xs, q):
    return float(np.percentile(np.asarray(xs), q))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--changes", type=int, default=40)
    ap.add_argument("--quick", action="store_true", help="only the default configuration")
    ap.add_argument(
        "--enter-after",
        type=float,
        default=0.0,
        help="seconds between filling in the value and Enter (1.2: after the page's typing pause)",
    )
    args = ap.parse_args()

    from eagle_tuner.app.server import AppOptions, start_app
    from eagle_tuner.app.session import TuningSession
    from eagle_tuner.core import presets
    from eagle_tuner.core.design import design

    preset = presets.load("eagle-2018")
    values = [2.0 + 0.05 * (i % 20) for i in range(args.changes)]  # log10 Q roll, all distinct in a cycle
    with start_app(preset, options=AppOptions(port=0, connect=(), sim_vehicle=False)) as app:
        assert app.wait_ready(120), app.shared.warm_error
        # -- peers without the browser ----------------------------------------------------------------
        t_design, t_session = [], []
        sess = TuningSession(preset, previewer=app.shared.previewer())
        for v in values:
            cand = preset.with_value(KEY, 10**v).with_value("control.Q[1]", 10**v)
            t0 = time.perf_counter()
            design(cand.params, cand.control, cand.observer)
            t_design.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            sess.set(KEY, 10**v)
            t_session.append(time.perf_counter() - t0)
        t_socket = []
        sock = ViserSocket(app.port)
        try:
            tab = wait_for(lambda: next(iter(app.shared.each_tab()), None), 20.0)
            uuid_s, uuid_md = element_id(tab.tuning.handles[KEY]), element_id(tab.tuning.gains)
            for v in values[: max(10, args.changes // 2)]:
                n0 = len(sock.updates_of(uuid_md))
                t0 = time.perf_counter()
                sock.set_value(uuid_s, v)
                wait_for(lambda n0=n0: len(sock.updates_of(uuid_md)) > n0, 10.0, interval=0.0005)
                t_socket.append(time.perf_counter() - t0)
                time.sleep(0.05)
        finally:
            sock.close()
        wait_for(lambda: len(app.shared.each_tab()) == 0, 10.0)

        # -- the browser, per configuration -----------------------------------------------------------
        results = []
        for label, fps, query, cap in CONFIGS:
            if args.quick and results:
                break
            results.append((label, *_browser(app, preset, values, fps, query, cap, args.enter_after)))

    def line(name, xs):
        return f"{name:<10} n={len(xs):3d}  median {statistics.median(xs) * 1e3:8.2f} ms   p95 {pct(xs, 95) * 1e3:8.2f} ms"

    up, floor = _startup()
    print(
        f"start-up to first page: median {statistics.median(up):.2f} s (max {max(up):.2f} s, target <= 3 s); "
        f"'import viser' alone {statistics.median(floor):.2f} s; ratio {statistics.median(up) / statistics.median(floor):.1f}x"
    )
    print(line("design", t_design))
    print(line("session", t_session))
    print(line("socket", t_socket))
    renderer = results[0][-1][2] if results else "?"
    print(f"browser WebGL renderer: {renderer}")
    for label, lat, details, misses, page_fps, renders, scene_rate, (cap_fps, cap_dpr, _) in results:
        print(f"-- browser, {label}: cap {cap_fps:g} fps, fixed DPR {cap_dpr}")
        if lat:
            print(line("browser", lat) + "   (target p95 <= 50 ms)")
            if details:
                print(
                    line("details", details) + "   (metrics and pole chart shown too; target p95 <= 100 ms)"
                )
            print(
                f"   ratios (median): browser/session {statistics.median(lat) / statistics.median(t_session):.1f}x, "
                f"browser/socket {statistics.median(lat) / statistics.median(t_socket):.1f}x"
            )
        print(
            f"   misses (no update within 5 s): {misses}; 3D view {renders:.1f} renders/s (three.js, 3 s idle "
            f"after the edits); requestAnimationFrame {page_fps:.1f} /s; scene pose updates sent {scene_rate:.1f} /s"
        )
    print(
        f"session/design {statistics.median(t_session) / statistics.median(t_design):.1f}x, "
        f"socket/session {statistics.median(t_socket) / statistics.median(t_session):.1f}x (medians)"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
