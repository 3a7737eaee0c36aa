"""The Review tab in real headless Chromium: open uploads (a bad file, a synthetic EAGLE log, the real
../shared/flights/eagle1.dat when present), scrub, play, the what-if overlay with its metrics, and
live review of the embedded simulated vehicle's telemetry (scrub back, jump to live)."""

from __future__ import annotations

import math
import os

import numpy as np
import pytest
from browser_helpers import (
    chromium_context,
    field_input,
    have_chromium,
    open_app,
    type_value,
    uplot_state,
    wait_for,
)
from review_records import FLIGHTS, flight_records

from eagle_tuner.app._viser_private import element_id
from eagle_tuner.app.server import AppOptions, start_app
from eagle_tuner.core import presets

pytestmark = [
    pytest.mark.browser,
    pytest.mark.timeout(180),
    pytest.mark.skipif(not have_chromium(), reason="needs /usr/bin/chromium (CI installs it)"),
]

DT = 7 / 238  # the logs' record spacing: one record per 7 control samples


def _roll_q(deg: float) -> tuple[float, float, float, float]:
    a = math.radians(deg)
    return (math.cos(a / 2), math.sin(a / 2), 0.0, 0.0)


def synthetic_log() -> bytes:
    """600 records (17.6 s) in the 208-byte format: 100 on the ground, then a flight with a 10 deg
    roll reference step from record 200 to 400 that the measured attitude follows with a lag."""

    def ref(k):
        return 10.0 if 200 <= k < 400 else 0.0

    def roll(k):
        # first-order response to the reference, time constant 0.2 s (records are DT apart)
        r = 0.0
        for j in range(max(0, k - 60), k + 1):
            r += (ref(j) - r) * (1.0 - math.exp(-DT / 0.2))
        return r

    return flight_records(
        600,
        armed_from=100,
        q=lambda k: _roll_q(roll(k)),
        q_ref=lambda k: _roll_q(ref(k)),
    )


@pytest.fixture(scope="module")
def app():
    handle = start_app(presets.load("eagle-2018"), options=AppOptions(port=0, connect=(), scene_fps=10.0))
    try:
        assert handle.wait_ready(60.0) and handle.shared.warm_error is None, handle.shared.warm_error
        yield handle
    finally:
        handle.stop()


@pytest.fixture(scope="module")
def page_tab(app):
    with chromium_context() as ctx:
        known = {id(t) for t in app.shared.each_tab()}
        page = open_app(ctx, app.url)
        tab = wait_for(lambda: next((t for t in app.shared.each_tab() if id(t) not in known), None), 15.0)
        page.get_by_role("tab", name="Review", exact=True).click()
        try:
            yield page, tab
        finally:
            page.close()


def _uuid(h) -> str:
    return element_id(h)


def _upload(page, name: str, content: bytes) -> None:
    with page.expect_file_chooser() as fc:
        page.get_by_role("button", name="Open a .mcap or .dat file").click()
    fc.value.set_files({"name": name, "mimeType": "application/octet-stream", "buffer": content})


_AT_CURSOR = """(u) => { const tp = window.__viserTestpoints && window.__viserTestpoints.uplots;
    const c = tp && tp[u] && tp[u].chart; if (!c) return null;
    const cur = c.data[c.data.length - 1]; let i = -1;
    for (let k = 0; k < cur.length; k++) if (cur[k] !== null && !Number.isNaN(cur[k])) { i = k; break; }
    if (i < 0) return null;
    return {n: c.data[0].length, x: c.data[0][i], values: c.data.slice(1, -1).map(s => s[i])}; }"""


def at_cursor(page, handle) -> dict | None:
    """The browser chart's values at its cursor rows (x = 0): [series 1..] without the cursor."""
    return page.evaluate(_AT_CURSOR, _uuid(handle))


def test_a_bad_file_is_refused_and_nothing_is_open(page_tab):
    page, tab = page_tab
    rv = tab.panels["Review"]
    _upload(page, "short.dat", b"\x00" * 300)
    page.get_by_text("cannot open short.dat").filter(visible=True).first.wait_for(timeout=10_000)
    page.get_by_text("a multiple of 208 bytes", exact=False).filter(visible=True).first.wait_for(
        timeout=10_000
    )
    assert rv.track is None
    _upload(page, "broken.mcap", b"\x89MCAP0\r\n" + bytes(range(256)) * 4)  # magic, then garbage
    page.get_by_text("cannot open broken.mcap", exact=False).filter(visible=True).first.wait_for(
        timeout=10_000
    )
    page.get_by_text("expected telemetry messages", exact=False).filter(visible=True).first.wait_for(
        timeout=10_000
    )
    assert rv.track is None
    _upload(page, "notes.txt", b"hello")
    page.get_by_text("expected a .mcap or .dat file", exact=False).filter(visible=True).first.wait_for(
        timeout=10_000
    )
    assert rv.track is None


def test_open_a_log_scrub_play_and_what_if(page_tab):
    page, tab = page_tab
    rv = tab.panels["Review"]
    _upload(page, "synthetic.dat", synthetic_log())
    page.get_by_text("synthetic.dat", exact=False).filter(visible=True).first.wait_for(timeout=15_000)
    wait_for(lambda: rv.track is not None, 10.0)
    tr = rv.track
    assert len(tr) == 600 and len(tr.flights) == 1
    # The flight is listed and selected; the 3D view says it shows this replay.
    a, b = tr.flights[0]
    assert a == 100
    page.wait_for_function(
        "() => Array.from(document.querySelectorAll('input')).some(e => e.value.startsWith('flight 1:'))",
        timeout=10_000,
    )
    page.get_by_text("3D view: this replay", exact=False).filter(visible=True).first.wait_for(timeout=10_000)
    assert tab.scene_source() is not None
    np.testing.assert_allclose(tab.scene_source()[0], tr.q[a])

    # Scrub: type a time into the slider's box; the page's time line, chart cursor and 3D pose follow.
    t_step = float(tr.t[260])  # inside the reference step
    type_value(page, _uuid(rv.slider), f"{t_step:.2f}")
    page.get_by_text(f"t = {t_step:.2f} s", exact=False).filter(visible=True).first.wait_for(timeout=10_000)
    i = tr.index_at(round(t_step, 2))
    want_roll = float(np.interp(round(t_step, 2), tr.t, tr.rpy_deg[:, 0]))
    att = rv.charts.attitude
    got = wait_for(
        lambda: (s := at_cursor(page, att)) is not None and abs(s["values"][0] - want_roll) < 1e-6 and s,
        10.0,
    )
    assert got["x"] == 0.0
    assert abs(got["values"][3] - 10.0) < 1e-3  # roll reference at the cursor: the 10 deg step
    np.testing.assert_allclose(tab.scene_source()[0], tr.q[i])
    assert want_roll > 5.0

    # Drag the slider: every move is answered, the charts at most 30 times a second, and the last
    # position always (the charts end on the cursor where the drag stopped).
    box = page.locator(f"[id='{_uuid(rv.slider)}']").bounding_box()
    y = box["y"] + box["height"] / 2
    page.mouse.move(box["x"] + 0.2 * box["width"], y)
    page.mouse.down()
    page.mouse.move(box["x"] + 0.8 * box["width"], y, steps=40)  # back to back, as a quick drag
    page.mouse.up()
    # Where the page's slider stopped, as its number box shows it; once the server's cursor is
    # there, every move of the drag has been answered (one client's messages are handled in order).
    stopped = float(field_input(page, _uuid(rv.slider)).input_value())
    wait_for(
        lambda: rv.cursor == pytest.approx(stopped, abs=1e-9) and rv.cursor == float(rv.slider.value), 10.0
    )
    assert rv.cursor > float(tr.t[a]) + 1.0
    dragged = rv.cursor
    want = float(np.interp(dragged, tr.t, tr.rpy_deg[:, 0]))
    wait_for(lambda: (s := at_cursor(page, att)) is not None and abs(s["values"][0] - want) < 1e-6, 10.0)
    page.get_by_text(f"t = {dragged:.2f} s", exact=False).filter(visible=True).first.wait_for(timeout=10_000)

    # Play at 4x: the cursor moves on the page; pause stops it.
    rv.speed.value = "4x"
    page.get_by_role("button", name="▶ Play").click()
    wait_for(lambda: rv.cursor > t_step + 1.0, 10.0)
    page.get_by_role("button", name="Pause", exact=True).click()
    wait_for(lambda: not rv.playing, 5.0)
    stopped = rv.cursor
    page.get_by_text(f"t = {stopped:.2f} s", exact=False).filter(visible=True).first.wait_for(timeout=10_000)


def test_what_if_overlay_and_metrics(page_tab):
    """On the synthetic log opened by the test before: the tab's design on the flight's references."""
    page, tab = page_tab
    rv = tab.panels["Review"]
    tr = rv.track
    assert tr is not None and tr.name == "synthetic.dat"
    att = rv.charts.attitude
    t_step = float(tr.t[260])
    page.get_by_role("button", name="What if: fly this tab's design on these references").click()
    page.get_by_text("RMS tracking error (deg)").filter(visible=True).first.wait_for(timeout=30_000)
    page.get_by_text("saturated samples (%)").filter(visible=True).first.wait_for(timeout=10_000)
    wi = rv.whatif
    assert wi is not None
    # Recorded and what-if side by side per axis, as the page shows them (deg, -, %).
    for key, fmt, scale in (
        ("rms_err_deg", "{:.2f}", 1),
        ("peak_err_deg", "{:.2f}", 1),
        ("saturated_share", "{:.1f}", 100),
    ):
        rec, sim = getattr(wi.recorded, key)[0] * scale, getattr(wi.simulated, key)[0] * scale
        page.get_by_text(f"{fmt.format(rec)} / {fmt.format(sim)}", exact=True).filter(
            visible=True
        ).first.wait_for(timeout=10_000)
    assert 5.0 < wi.recorded.peak_err_deg[0] < 10.5 and 5.0 < wi.simulated.peak_err_deg[0] < 10.5  # the step
    page.get_by_text("what-if on flight 1", exact=False).filter(visible=True).first.wait_for(timeout=10_000)
    type_value(page, _uuid(rv.slider), f"{t_step:.2f}")
    # the overlay is drawn at the recording's samples, as the recorded lines are
    sim_roll = float(np.interp(round(t_step, 2), tr.t, wi.on_samples(tr.t)["rpy_deg"][:, 0]))
    wait_for(
        lambda: (
            (s := at_cursor(page, att)) is not None
            and s["values"][6] is not None
            and abs(s["values"][6] - sim_roll) < 1e-6
        ),
        10.0,
    )
    assert sim_roll > 3.0  # the design follows the 10 deg step too


@pytest.mark.skipif(not (FLIGHTS / "eagle1.dat").is_file(), reason="../shared/flights/eagle1.dat not present")
def test_a_real_eagle_log_replays_by_flight(page_tab):
    page, tab = page_tab
    rv = tab.panels["Review"]
    _upload(page, "eagle1.dat", (FLIGHTS / "eagle1.dat").read_bytes())
    page.get_by_text("eagle1.dat", exact=False).filter(visible=True).first.wait_for(timeout=15_000)
    wait_for(lambda: rv.track is not None and rv.track.name == "eagle1.dat", 10.0)
    assert len(rv.track.flights) == 3
    page.get_by_text("skipped", exact=False).filter(visible=True).first.wait_for(
        timeout=10_000
    )  # IMU-not-ready records
    # Pick the second flight: the timeline spans it; the motor chart is shown (the log has them).
    field_input(page, _uuid(rv.flights)).click()
    page.get_by_role("option", name=rv.flights.options[2]).click()
    wait_for(lambda: rv.flight == 1, 10.0)
    a, b = rv.track.span(1)
    assert rv.slider.min == pytest.approx(a, abs=0.01) and rv.slider.max == pytest.approx(b, abs=0.01)
    mid = round(0.5 * (a + b), 2)
    type_value(page, _uuid(rv.slider), f"{mid:.2f}")
    page.get_by_text(f"t = {mid:.2f} s (flight 2", exact=False).filter(visible=True).first.wait_for(
        timeout=10_000
    )
    want = float(np.interp(mid, rv.track.t, rv.track.motors[:, 0]))
    wait_for(
        lambda: (
            (s := at_cursor(page, rv.charts.handles["motors"])) is not None
            and abs(s["values"][0] - want) < 1e-6
        ),
        10.0,
    )


def test_live_review_scrubs_back_and_jumps_to_live(app, page_tab):
    page, tab = page_tab
    rv = tab.panels["Review"]
    vehicle = tab.panels["Vehicle"]
    wait_for(lambda: vehicle.vehicle() == "sim-1", 20.0)
    page.get_by_role("button", name="Review live").click()
    wait_for(lambda: rv.live is not None and rv.track is not None and rv.track.name == "live: sim-1", 15.0)
    page.get_by_text("live: sim-1", exact=False).filter(visible=True).first.wait_for(timeout=10_000)
    page.get_by_text("following the newest sample", exact=False).filter(visible=True).first.wait_for(
        timeout=10_000
    )
    # It grows: the timeline's end moves on, and the cursor with it.
    end0 = rv.slider.max
    wait_for(lambda: rv.slider.max > end0 + 1.0 and rv.cursor > end0 + 1.0, 15.0)
    # Scrub back during the flight: the cursor stays there while the recording grows.
    back = round(end0, 2)
    type_value(page, _uuid(rv.slider), f"{back:.2f}")
    page.get_by_text("scrubbed back", exact=False).filter(visible=True).first.wait_for(timeout=10_000)
    end1 = rv.slider.max
    wait_for(lambda: rv.slider.max > end1 + 1.0, 15.0)
    assert rv.cursor == pytest.approx(back, abs=0.01)
    page.get_by_text(f"t = {back:.2f} s", exact=False).filter(visible=True).first.wait_for(timeout=10_000)
    # Jump to live: the cursor is on the newest sample again.
    page.get_by_role("button", name="Jump to live").click()
    page.get_by_text("following the newest sample", exact=False).filter(visible=True).first.wait_for(
        timeout=10_000
    )
    wait_for(lambda: rv.cursor > end1, 10.0)


def test_open_the_newest_recording_made_on_the_page(app, page_tab):
    page, tab = page_tab
    rv, vehicle = tab.panels["Review"], tab.panels["Vehicle"]
    wait_for(lambda: vehicle.vehicle() == "sim-1", 20.0)
    page.get_by_role("tab", name="Vehicle", exact=True).click()
    page.get_by_role("button", name="Start", exact=True).click()
    page.get_by_text("recording sim-1 telemetry", exact=False).filter(visible=True).first.wait_for(
        timeout=10_000
    )
    # About two seconds of telemetry at 238 Hz: counted, not slept, so a slow machine records as much.
    wait_for(lambda: vehicle._recording is not None and vehicle._recording.recorder.messages >= 2 * 238, 30.0)
    page.get_by_role("button", name="Stop + download").click()
    wait_for(lambda: vehicle.last_recording is not None, 10.0)
    page.get_by_role("tab", name="Review", exact=True).click()
    page.get_by_role("button", name="Open newest recording (Vehicle tab)").click()
    name = os.path.basename(vehicle.last_recording)
    wait_for(lambda: rv.track is not None and rv.track.name == name, 15.0)
    assert rv.live is None  # opening a file ends the live review
    page.get_by_text(name, exact=False).filter(visible=True).first.wait_for(timeout=10_000)
    tr = rv.track
    assert len(tr) > 200 and tr.dt == pytest.approx(1 / 238, rel=0.05)  # the link's 238 Hz telemetry
    assert tr.motors is None and not rv.charts.handles["motors"].visible  # telemetry has no motor commands
    mid = round(float(tr.t[len(tr) // 2]), 2)
    type_value(page, _uuid(rv.slider), f"{mid:.2f}")
    page.get_by_text(f"t = {mid:.2f} s", exact=False).filter(visible=True).first.wait_for(timeout=10_000)


def test_compare_flights_and_the_step_response_on_the_page(page_tab, tmp_path):
    """A simulated flight decimated like the firmware's: added to the comparison (its table and
    overlay chart reach the browser), then its step response from the flight beside the design."""
    from step_flights import decimated_flight, write_mcap

    page, tab = page_tab
    rv = tab.panels["Review"]
    _p, _d, log = decimated_flight(25.0, (2.0, 2.0, 0.0), seed=9)
    write_mcap(log, tmp_path / "stepsim.mcap", gains_id="set-page")
    _upload(page, "stepsim.mcap", (tmp_path / "stepsim.mcap").read_bytes())
    wait_for(lambda: rv.track is not None and rv.track.name == "stepsim.mcap" and rv.flight == 0, 30.0)
    page.get_by_text("Compare flights · step response", exact=True).click()
    page.get_by_role("button", name="Add this flight to the comparison").click()
    page.get_by_text("set-page", exact=False).filter(visible=True).first.wait_for(timeout=60_000)
    sec = rv.compare
    state = wait_for(lambda: uplot_state(page, _uuid(sec.chart)), 20.0)
    assert state["n"] == len(sec.chart.data[0]) and state["xmin"] == pytest.approx(0.0, abs=1e-6)
    page.get_by_role("button", name="Step response of this flight (estimated from it)").click()
    page.get_by_text("Step response of stepsim.mcap", exact=False).filter(visible=True).first.wait_for(
        timeout=90_000
    )
    page.get_by_text("cannot, because the reference moved 0.000 deg RMS", exact=False).filter(
        visible=True
    ).first.wait_for(timeout=10_000)
    wait_for(lambda: (s := uplot_state(page, _uuid(sec.step_chart))) is not None and s["n"] > 100, 20.0)
