"""Scrubbing the Review tab in a real browser. Prints medians, p95 and ratios.

What is timed: a real EAGLE flight (../shared/flights/eagle1.dat, or a synthetic log of the same
format and length when absent) is open in the Review tab of a headless Chromium page, and a user
types a new time into the timeline slider's box. The clock starts at the page's ``input`` event and
stops, polled every 4 ms by a timer in the page, when the page holds the answer: the time line
shows the new t, and the browser's uPlot attitude chart and motor chart hold the samples at the new
cursor (their values at the cursor rows checked against the recording). Target: p95 <= 100 ms.

Peers measured in the same run:
- ``tune``: a typed weight change in the Tune tab of the same page, timed as bench_app.py times it
  (the figure the project already meets), so a busy machine shows in both;
- ``render``: ReviewPanel.seek on the server (the Python work of a scrub: slicing the window of
  five charts, the time line, the pose), no transport;
- ``socket``: the same scrub sent over viser's websocket by a Python client, until the new time
  line arrives (server + transport, no browser rendering).

Configurations: the 3D view at 30 scene updates per second (the default; the replayed quadcopter's
props spin, so the view animates) with the page's frame cap on auto; the same while the replay
plays at 1x (charts at 10 Hz, the slider moving); and the scene paused (rate 0).

Run:  python benchmarks/bench_review_page.py [--scrubs 40] [--quick]
Screenshot for the README:  python benchmarks/bench_review_page.py --screenshot docs/screenshots/review.png
(opens eagle1.dat's second flight at 214 s with the what-if overlay, takes the picture, no timing).
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "tests"))

from browser_helpers import (  # noqa: E402
    ViserSocket,
    chromium_context,
    dismiss_notices,
    field_input,
    open_app,
    wait_for,
)

from eagle_tuner.app._viser_private import element_id  # noqa: E402

FLIGHTS = Path(os.environ.get("EAGLE_SHARED_FLIGHTS") or HERE.parent.parent / "shared" / "flights")
if not FLIGHTS.is_dir():
    FLIGHTS = Path("/work/shared/flights")

_ARM = """([label, charts, timeoutMs]) => {
    window.__benchInputAt = undefined; window.__benchResult = undefined;
    if (!window.__benchListening) { window.__benchListening = true;
        document.addEventListener('input', () => { if (window.__benchInputAt === undefined) window.__benchInputAt = performance.now(); }, true); }
    const armed = performance.now();
    const atCursor = (u, want) => {
        const tp = window.__viserTestpoints && window.__viserTestpoints.uplots;
        const c = tp && tp[u] && tp[u].chart; if (!c) return false;
        const cur = c.data[c.data.length - 1];
        for (let k = 0; k < cur.length; k++) if (cur[k] !== null && !Number.isNaN(cur[k]))
            return Math.abs(c.data[1][k] - want) < 1e-6;
        return false;
    };
    const check = () => {
        const t0 = window.__benchInputAt, now = performance.now();
        if (t0 !== undefined && document.body.textContent.includes(label)
            && charts.every(([u, want]) => atCursor(u, want))) { window.__benchResult = now - t0; return; }
        if (now - armed > timeoutMs) { window.__benchResult = -1; return; }
        setTimeout(check, 4);
    };
    setTimeout(check, 4);
}"""

CONFIGS = (
    ("3D view at 30 Hz, frame cap auto (default), replay paused", 30.0, False),
    ("3D view at 30 Hz, replay playing at 1x", 30.0, True),
    ("3D view paused (scene rate 0)", 0.0, False),
)


def log_bytes() -> tuple[str, bytes]:
    path = FLIGHTS / "eagle1.dat"
    if path.is_file():
        return "eagle1.dat", path.read_bytes()
    from review_records import flight_records  # noqa: E402  (tests/: the documented 208-byte format)

    print(f"note: {path} not found; a synthetic log of the same length is used")
    return "synthetic.dat", flight_records(12738, armed_from=1000)


def open_review(app, ctx, name: str, content: bytes, flight: int = 1):
    """A page with the log open in its Review tab on flight `flight` (0-based): (page, tab, panel)."""
    known = {id(t) for t in app.shared.each_tab()}
    page = open_app(ctx, app.url, timeout_s=60)
    tab = wait_for(lambda: next((t for t in app.shared.each_tab() if id(t) not in known), None), 20.0)
    page.get_by_role("tab", name="Review", exact=True).click()
    rv = tab.panels["Review"]
    with page.expect_file_chooser() as fc:
        page.get_by_role("button", name="Open a .mcap or .dat file").click()
    fc.value.set_files({"name": name, "mimeType": "application/octet-stream", "buffer": content})
    wait_for(lambda: rv.track is not None, 30.0)
    if len(rv.track.flights) > flight:
        field_input(page, element_id(rv.flights)).click()
        page.get_by_role("option", name=rv._flight_names[flight + 1]).click()
        wait_for(lambda: rv.flight == flight, 10.0)
    dismiss_notices(page)
    return page, tab, rv


def targets(rv, n: int) -> list[float]:
    """n distinct times spread over the open flight (every answer changes the view)."""
    a, b = rv.track.span(rv.flight)
    rng = np.random.default_rng(1)
    return [round(float(v), 2) for v in rng.uniform(a + 1.0, b - 1.0, n)]


def expected(rv, v: float):
    tr = rv.track
    charts = [[element_id(rv.charts.attitude), float(np.interp(v, tr.t, tr.rpy_deg[:, 0]))]]
    if tr.motors is not None:
        charts.append([element_id(rv.charts.handles["motors"]), float(np.interp(v, tr.t, tr.motors[:, 0]))])
    return f"t = {v:.2f} s", charts


def browser_run(app, name, content, n, fps, playing):
    with chromium_context() as ctx:
        page, tab, rv = open_review(app, ctx, name, content)
        tab.panels["Fly"].rate.value = f"{fps:g}"
        time.sleep(2.0)
        box = field_input(page, element_id(rv.slider))
        if playing:
            page.get_by_role("button", name="▶ Play").click()
        lat, misses = [], 0
        for v in targets(rv, n):
            label, charts = expected(rv, v)
            page.evaluate(_ARM, [label, charts, 5000])
            box.fill(f"{v:.2f}")
            page.wait_for_function("window.__benchResult !== undefined", timeout=10_000)
            ms = page.evaluate("window.__benchResult")
            if ms < 0:
                misses += 1
            else:
                lat.append(ms / 1e3)
            time.sleep(0.3)
        if playing:
            page.get_by_role("button", name="Pause", exact=True).click()
        tune = tune_peer(app, page, tab, max(10, n // 2))
        page.close()
    wait_for(lambda: len(app.shared.each_tab()) == 0, 10.0)
    return lat, misses, tune


def tune_peer(app, page, tab, n):
    """The Tune tab's typed weight change in the same page, timed as bench_app.py times it (K and
    the attitude preview on the page): the figure the project already meets, measured under the
    same load as the scrubs, so the two can be read against each other."""
    import bench_app

    from eagle_tuner.app import render
    from eagle_tuner.app.session import TuningSession

    page.get_by_role("tab", name="Tune", exact=True).click()
    preset = tab.session.loaded
    chart = element_id(tab.tuning.preview.attitude)
    box = field_input(page, element_id(tab.tuning.typed[bench_app.KEY]))  # the typed value, as a user does
    lat = []
    for i in range(n):
        v = 2.0 + 0.05 * (i % 20)
        text = f"{10**v:g}"
        up = TuningSession(preset, previewer=app.shared.previewer()).set(bench_app.KEY, text)
        k_text = f"{up.design.K[0, 0]:.4g}"
        last = float(np.asarray(up.preview.angles_deg)[-1, 0])
        svg = render.poles_svg(up.design.poles, up.design.observer_poles)
        pole_title = svg.split("<title>", 1)[1].split("</title>", 1)[0]
        page.evaluate(bench_app._ARM, [k_text, chart, last, pole_title, 5000])
        box.fill(text)
        box.press("Enter")  # a typed value is sent when it is committed
        page.wait_for_function("window.__benchDetails !== undefined", timeout=10_000)
        ms = page.evaluate("window.__benchResult")
        if ms >= 0:
            lat.append(ms / 1e3)
        time.sleep(0.7)
    page.get_by_role("tab", name="Review", exact=True).click()
    return lat


def peers(app, name, content, n):
    """(render s, socket s) of n scrubs: the server's work alone, and over the websocket."""
    sock = ViserSocket(app.port)
    try:
        # a tab counts once its panels are built (the Review panel is the last one)
        tab = wait_for(lambda: next((t for t in app.shared.each_tab() if "Review" in t.panels), None), 30.0)
        rv = tab.panels["Review"]
        rv.open_bytes(name, content)
        wait_for(lambda: rv.track is not None, 30.0)
        vs = targets(rv, n)
        t_render = []
        for v in vs:
            t0 = time.perf_counter()
            rv.seek(v)
            t_render.append(time.perf_counter() - t0)
        uuid_s, uuid_l = element_id(rv.slider), element_id(rv.time_label)
        t_socket = []
        for v in reversed(vs):
            n0 = len(sock.updates_of(uuid_l))
            t0 = time.perf_counter()
            sock.set_value(uuid_s, v)
            wait_for(lambda n0=n0: len(sock.updates_of(uuid_l)) > n0, 10.0, interval=0.0005)
            t_socket.append(time.perf_counter() - t0)
            time.sleep(0.05)
    finally:
        sock.close()
    wait_for(lambda: len(app.shared.each_tab()) == 0, 10.0)
    return t_render, t_socket


def screenshot(app, name, content, path: str) -> None:
    with chromium_context(width=1440, height=1500) as ctx:
        page, tab, rv = open_review(app, ctx, name, content)
        page.get_by_role("button", name="What if: fly this tab's design on these references").click()
        try:
            page.get_by_text("RMS tracking error (deg)").first.wait_for(timeout=30_000)
        except Exception:  # noqa: BLE001 - a build without the what-if: the picture without it
            print("note: no what-if shown")
        a, b = rv.track.span(rv.flight)
        v = min(max(214.0, a), b)
        box = field_input(page, element_id(rv.slider))
        box.fill(f"{v:.2f}")
        page.get_by_text(f"t = {v:.2f} s", exact=False).first.wait_for(timeout=10_000)
        time.sleep(1.5)
        page.mouse.move(10, 450)
        dismiss_notices(page)
        # the upload's "File uploaded successfully" notice too: nothing over the 3D view
        page.evaluate(
            "() => document.querySelectorAll('.mantine-Notification-root button').forEach(b => b.click())"
        )
        time.sleep(0.5)
        page.screenshot(path=path)
        page.close()
    print(f"wrote {path}")


def pct(xs, q):
    return float(np.percentile(np.asarray(xs), q))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scrubs", type=int, default=40)
    ap.add_argument("--quick", action="store_true", help="only the default configuration")
    ap.add_argument("--screenshot", metavar="PNG", help="only take the README picture into PNG")
    args = ap.parse_args()

    from eagle_tuner.app.server import AppOptions, start_app
    from eagle_tuner.core import presets

    name, content = log_bytes()
    with start_app(
        presets.load("eagle-2018"), options=AppOptions(port=0, connect=(), sim_vehicle=False)
    ) as app:
        assert app.wait_ready(120), app.shared.warm_error
        if args.screenshot:
            screenshot(app, name, content, args.screenshot)
            return 0
        t_render, t_socket = peers(app, name, content, max(10, args.scrubs // 2))
        results = []
        for label, fps, playing in CONFIGS:
            if args.quick and results:
                break
            results.append((label, *browser_run(app, name, content, args.scrubs, fps, playing)))

    def line(what, xs):
        return f"{what:<8} n={len(xs):3d}  median {statistics.median(xs) * 1e3:8.2f} ms   p95 {pct(xs, 95) * 1e3:8.2f} ms"

    print(f"recording: {name} ({len(content)} bytes), scrubbing its second flight")
    print(line("render", t_render))
    print(line("socket", t_socket))
    for label, lat, misses, tune in results:
        print(f"-- browser, {label}")
        if lat:
            print(line("browser", lat) + "   (target p95 <= 100 ms)")
            if tune:
                print(line("tune", tune) + "   (peer: a Tune-tab edit in the same page, as bench_app.py)")
            print(
                f"   ratios (median): browser/socket {statistics.median(lat) / statistics.median(t_socket):.1f}x, "
                f"browser/render {statistics.median(lat) / statistics.median(t_render):.1f}x"
                + (f", browser/tune {statistics.median(lat) / statistics.median(tune):.2f}x" if tune else "")
            )
        print(f"   misses (no answer within 5 s): {misses}")
    print(f"load average at the end: {os.getloadavg()[0]:.1f} (2 cores)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
