"""The Vehicle tab closing the loop, in real headless Chromium against real vehicles:
a kick the vehicle accepts, the vehicle beside the simulation in the 3D view,
missed deadlines, a step on the vehicle against the model's prediction (on the embedded sim-1
and on a separately started `eagle-tuner vehicle`), and the push history with a re-push."""

from __future__ import annotations

import json
import re
import time

import numpy as np
import pytest
from browser_helpers import (
    chromium_context,
    handle_id,
    have_chromium,
    open_app,
    type_value,
    uplot_state,
    wait_for,
)
from link_helpers import embedded_app, free_loopback_endpoint, spawn_cli

from eagle_tuner.app.server import AppOptions, start_app
from eagle_tuner.core import presets
from eagle_tuner.core import quaternion as quat

pytestmark = [
    pytest.mark.browser,
    pytest.mark.timeout(180),
    pytest.mark.skipif(not have_chromium(), reason="needs /usr/bin/chromium (CI installs it)"),
]


def _uuid(h) -> str:
    return handle_id(h)  # viser's id, read through the app's fence around its internals


@pytest.fixture(scope="module")
def app(tmp_path_factory):
    with embedded_app(tmp_path_factory.mktemp("presets"), scene_fps=10.0, ready_s=60.0) as handle:
        yield handle


@pytest.fixture(scope="module")
def browser():
    with chromium_context() as ctx:
        yield ctx


def _open(app, browser):
    known = {id(t) for t in app.shared.each_tab()}
    page = open_app(browser, app.url)
    tab = wait_for(lambda: next((t for t in app.shared.each_tab() if id(t) not in known), None), 15.0)
    page.get_by_role("tab", name="Vehicle", exact=True).click()
    return page, tab


@pytest.fixture(scope="module")
def first(app, browser):
    page, tab = _open(app, browser)
    wait_for(lambda: tab.panels["Vehicle"].vehicle() == "sim-1", 20.0)
    try:
        yield page, tab
    finally:
        page.close()


def _note(page, text: str, timeout_s: float = 10.0) -> None:
    page.get_by_text(text).filter(visible=True).first.wait_for(timeout=timeout_s * 1000)


def _set_armed(page, app, armed: bool) -> None:
    """Press Arm or Disarm; return once the telemetry the page reads says so too (it lags the
    vehicle by a sample or more, and the page decides on it)."""
    node, feed = app.shared.link.node, app.shared.link.feed("sim-1")
    page.get_by_role("button", name="Arm" if armed else "Disarm", exact=True).click()
    wait_for(lambda: node.airframe.armed == armed, 10.0)
    wait_for(lambda: (tm := feed.latest()) is not None and tm.armed == armed, 10.0)


def _audit_since(app, t0: float) -> list[dict]:
    """The app's audit log file (what a lab's instructor reads), its tuner records since `t0`."""
    path = app.shared.link.client.audit.path
    rows = [json.loads(line) for line in path.read_text(encoding="utf-8").splitlines() if line.strip()]
    return [r for r in rows if r["side"] == "tuner" and r["time"] >= t0]


def test_kick_is_accepted_and_the_vehicle_is_disturbed(app, first):
    # As the issue found it: Arm, then Kick, was always "kick rejected | torque = [2.4, 1.5, 0.3]".
    page, tab = first
    t0 = time.time()
    feed = app.shared.link.feed("sim-1")
    _set_armed(page, app, True)
    wait_for(lambda: (tm := feed.latest()) is not None and tm.armed, 10.0)
    wait_for(lambda: len(feed.snapshot()) > 400, 10.0)
    # armed samples in the buffer itself, not only the latest one (the buffer may lag it)
    wait_for(lambda: sum(tm.armed for tm in feed.snapshot()[-200:]) >= 50, 10.0)
    quiet = max(np.linalg.norm(tm.w) for tm in feed.snapshot()[-200:] if tm.armed)
    seq0 = feed.latest().seq
    page.get_by_role("button", name="Kick", exact=True).click()
    _note(page, "sim-1: kick done")
    # The vehicle's own telemetry shows the disturbance: body rates far above the hover's noise.
    wait_for(lambda: feed.latest().seq > seq0 + 120, 10.0)
    after = [tm for tm in feed.snapshot() if tm.seq > seq0]
    peak = max(np.linalg.norm(tm.w) for tm in after)
    tilt = max(np.degrees(np.max(np.abs(quat.to_rpy(np.asarray(tm.q))))) for tm in after)
    assert peak > 0.5 and peak > 5 * quiet and tilt > 3.0, (peak, quiet, tilt)
    # The app's audit log names the tab that armed and kicked (not just "app").
    got = {(r["action"], r["result"], r["source"]) for r in _audit_since(app, t0)}
    me = f"tab:{tab.panels['Vehicle'].ctx.client_id}"
    assert {("arm", "ok", me), ("kick", "ok", me)} <= got, got
    # Strength is settable; beyond the vehicle's announced limit the page refuses, naming it.
    vehicle = tab.panels["Vehicle"]
    box = page.locator(f"[id='{_uuid(vehicle.kick_torque)}']").locator("input").first
    if box.count() == 0:
        box = (
            page.locator(f"label[for='{_uuid(vehicle.kick_torque)}']")
            .locator("xpath=ancestor::div[contains(@class, 'mantine-Flex-root')][1]")
            .locator("input")
            .first
        )
    box.click()
    box.fill("2.5")
    box.press("Enter")
    wait_for(lambda: float(vehicle.kick_torque.value[0]) == 2.5, 10.0)
    page.get_by_role("button", name="Kick", exact=True).click()
    _note(page, "sim-1: kick refused")
    page.get_by_text("<= 2 N m (the vehicle's limit)", exact=False).filter(visible=True).first.wait_for(
        timeout=10_000
    )
    # Missed control deadlines are on the page (the vehicle reports them in its telemetry).
    page.get_by_text(re.compile(r"missed deadlines \d+")).filter(visible=True).first.wait_for(timeout=10_000)


def test_the_vehicle_is_shown_beside_the_simulation_not_instead(app, first):
    # As the issue found it: with "show it in the 3D scene" on, the Fly charts showed the
    # simulation while the one quadcopter showed the vehicle, with nothing saying so.
    page, tab = first
    node = app.shared.link.node
    if not node.airframe.armed:
        _set_armed(page, app, True)
    app.shared.link.client.set_reference("sim-1", quat.from_rpy(0.0, np.radians(20.0), 0.0))
    feed = app.shared.link.feed("sim-1")
    wait_for(lambda: abs(np.degrees(quat.to_rpy(np.asarray(feed.latest().q))[1]) - 20.0) < 2.0, 10.0)
    page.get_by_text("show it in the 3D scene").first.click()
    page.get_by_role("tab", name="Fly", exact=True).click()
    page.get_by_text("is **sim-1** from its telemetry", exact=False).or_(
        page.get_by_text("from its telemetry", exact=False)
    ).filter(visible=True).first.wait_for(timeout=10_000)

    def poses():
        return page.evaluate(
            """() => { const m = window.__viserMutable; const p = m && m.nodePoseData;
            if (!p || !p['/quad'] || !p['/vehicle_quad']) return null;
            return {sim: Array.from(p['/quad'].wxyz), veh: Array.from(p['/vehicle_quad'].wxyz)}; }"""
        )

    got = wait_for(
        lambda: (
            (p := poses()) is not None
            and abs(np.degrees(quat.to_rpy(np.asarray(p["veh"]))[1]) - 20.0) < 3.0
            and p
        ),
        15.0,
    )
    # In the browser: the vehicle's quadcopter pitched 20 degrees, the simulation's level.
    assert abs(np.degrees(quat.to_rpy(np.asarray(got["sim"]))[1])) < 3.0, got
    app.shared.link.client.set_reference("sim-1", quat.IDENTITY)
    page.get_by_role("tab", name="Vehicle", exact=True).click()
    page.get_by_text("show it in the 3D scene").first.click()
    wait_for(lambda: not tab.panels["Vehicle"].follow.value, 10.0)


def _step(page, tab, *, size: str = "10", duration: str = "1.5") -> None:
    s = tab.panels["Vehicle"].step
    type_value(page, _uuid(s.size), size)
    type_value(page, _uuid(s.duration), duration)
    wait_for(lambda: float(s.size.value) == float(size) and float(s.duration.value) == float(duration), 10.0)
    page.get_by_role("button", name="Step on the vehicle", exact=True).click()


def _at_rest(feed, *, deg: float = 1.0, seconds: float = 0.5) -> bool:
    """The vehicle has held its reference within `deg` for the last `seconds` of its telemetry:
    a settle measured before a step (instead of a fixed wait that a loaded machine outlasts)."""
    recent = feed.snapshot()[-int(seconds * 238) :]
    if len(recent) < int(seconds * 238):
        return False
    return all(
        np.degrees(2.0 * np.arccos(min(1.0, abs(float(np.dot(tm.q, tm.q_ref)))))) < deg for tm in recent
    )


def _check_step(page, tab, name: str) -> None:
    s = tab.panels["Vehicle"].step
    _note(page, f"step on {name} done", 30.0)
    page.get_by_text(f"measured on {name}", exact=False).filter(visible=True).first.wait_for(timeout=10_000)
    r = s.result
    assert r is not None and r.predicted is not None, r and r.notes
    # Both tables have a rise time, and the model (the same airframe) predicts the vehicle closely.
    assert r.measured.rise_s is not None and r.predicted.rise_s is not None
    assert abs(r.measured.rise_s - r.predicted.rise_s) < 0.5 * r.predicted.rise_s, (r.measured, r.predicted)
    # The prediction flies the vehicle's loop (the set's u_max, then the motors): a 10 deg step asks
    # more than u_max of eagle-2018, and both peaks are the clamp (the model once predicted 0.374).
    assert abs(r.predicted.peak_u - r.measured.peak_u) < 0.01, (r.measured, r.predicted)
    assert 8.0 < float(np.max(r.measured_deg) - r.measured_deg[0]) < 13.0
    state = wait_for(
        lambda: (st := uplot_state(page, _uuid(s.chart))) is not None and st["n"] > 100 and st, 10.0
    )
    assert state["xmin"] < 0.0 < state["xmax"]  # the pre-roll and the step, on the page's chart
    # The page shows the measured rise time in the step's own table (the Tune tab's hidden preview
    # table can hold the same figure, so the cell is looked up in the visible step table's row).
    rise = f"{r.measured.rise_s:.3g}"
    table = page.locator("table").filter(has_text=f"measured on {name}").filter(visible=True).first
    row = table.locator("tr").filter(has_text="rise_s").first
    row.wait_for(timeout=10_000)
    assert row.locator("td").nth(1).inner_text().strip() == rise, row.inner_text()
    table.locator("tr").filter(has_text="peak_u (fraction of full throttle)").first.wait_for(timeout=10_000)


def test_step_on_the_embedded_vehicle_against_the_prediction(app, first):
    page, tab = first
    page.get_by_role("tab", name="Vehicle", exact=True).click()
    _set_armed(page, app, False)
    _step(page, tab)
    _note(page, "sim-1: step refused")
    page.get_by_text("is disarmed: a step needs the loop closed", exact=False).filter(
        visible=True
    ).first.wait_for(timeout=10_000)
    _set_armed(page, app, True)
    feed = app.shared.link.feed("sim-1")
    # Beyond the vehicle's own tilt bound (60 deg): its refusal and reason reach the page.
    q40 = quat.from_rpy(np.radians(40.0), 0.0, 0.0)
    app.shared.link.client.set_reference("sim-1", q40)
    wait_for(lambda: np.allclose(feed.latest().q_ref, q40, atol=1e-9), 10.0)
    _step(page, tab, size="25")
    _note(page, "step refused by sim-1", 15.0)
    page.get_by_text("a tilt of at most 60 degrees", exact=False).filter(visible=True).first.wait_for(
        timeout=10_000
    )
    assert np.allclose(app.shared.link.node.airframe.q_ref, q40, atol=1e-9)  # nothing changed
    app.shared.link.client.set_reference("sim-1", quat.IDENTITY)
    wait_for(lambda: np.allclose(feed.latest().q_ref, quat.IDENTITY, atol=1e-9) and _at_rest(feed), 30.0)
    _step(page, tab)
    _check_step(page, tab, "sim-1")


def test_push_history_in_order_and_repush_of_an_earlier_set(app, first):
    page, tab = first
    t0 = time.time()
    node = app.shared.link.node
    vehicle = tab.panels["Vehicle"]
    page.get_by_role("tab", name="Vehicle", exact=True).click()
    if node.airframe.armed:
        _set_armed(page, app, False)
    ids = []
    for value in ("316", "1000"):  # two designs: Q roll 316, then 1000 (typed as values, Tune tab)
        page.get_by_role("tab", name="Tune", exact=True).click()
        type_value(page, _uuid(tab.tuning.typed["control.Q[0]"]), value)
        wait_for(lambda v=value: tab.session.values()["control.Q[0]"] == pytest.approx(float(v)), 10.0)
        page.get_by_role("tab", name="Vehicle", exact=True).click()
        gid = vehicle.gainset()["id"]
        page.get_by_role("button", name="Push current design…").click()
        page.get_by_role("button", name=f"Push {gid} to sim-1").click()
        wait_for(lambda g=gid: node.active_id == g, 10.0)
        ids.append(gid)
    me = vehicle.tab_label()
    table = vehicle.history.table
    wait_for(lambda: ids[1] in table.content, 10.0)
    rows = [r for r in table.content.splitlines() if r.startswith("| ") and "`" in r]
    pushed = [r for r in rows if ids[0] in r or ids[1] in r]
    assert [ids[0] in pushed[0], ids[1] in pushed[1]] == [True, True], rows
    for r in pushed:
        assert f"{me} (this tab)" in r and "eagle-2018" in r and vehicle.gainset()["author"] in r, r
    assert "← active" in pushed[1]
    page.get_by_text(f"{me} (this tab)", exact=False).filter(visible=True).first.wait_for(timeout=10_000)
    # Re-push the first: choose it in the list, confirm, and it is active again.
    key = next(o for o in vehicle.history.choice.options if ids[0] in o)
    page.locator(f"[id='{_uuid(vehicle.history.choice)}']").click()
    page.get_by_role("option", name=key).click()
    wait_for(lambda: vehicle.history.choice.value == key, 10.0)
    page.get_by_role("button", name="Re-push selected set…").click()
    page.get_by_text("The vehicle will check, in order").filter(visible=True).first.wait_for(timeout=10_000)
    assert node.active_id == ids[1]  # nothing before the confirmation
    page.get_by_role("button", name=f"Re-push {ids[0]} to sim-1").click()
    wait_for(lambda: node.active_id == ids[0], 10.0)
    wait_for(lambda: table.content.count(ids[0]) == 2, 10.0)
    last = [r for r in table.content.splitlines() if r.startswith("| ")][-1]
    assert ids[0] in last and "(re-push)" in last and "← active" in last, last
    # Revert asks too, and puts back the set the re-push replaced.
    page.get_by_role("button", name="Revert to last known good").click()
    page.get_by_role("button", name=f"Revert sim-1 to {ids[1]}").wait_for(timeout=10_000)
    assert node.active_id == ids[0]
    page.get_by_role("button", name=f"Revert sim-1 to {ids[1]}").click()
    wait_for(lambda: node.active_id == ids[1], 10.0)
    wait_for(lambda: "(revert)" in table.content.splitlines()[-1], 10.0)
    # The app's audit log: the two pushes, the re-push and the revert, each applied, each by this tab.
    rows = [(r["action"], r["gainset_id"], r["result"], r["source"]) for r in _audit_since(app, t0)]
    rows = [r for r in rows if r[0] in ("push", "revert")]
    src = f"tab:{vehicle.ctx.client_id}"
    want = [("push", ids[0]), ("push", ids[1]), ("push", ids[0]), ("revert", ids[1])]
    assert [(a, g) for a, g, _, _ in rows] == want and {(res, s) for _, _, res, s in rows} == {
        ("applied", src)
    }, rows


def test_step_on_a_separately_started_vehicle(browser, tmp_path):
    ep = free_loopback_endpoint()
    with spawn_cli("vehicle", "--name", "v2", "--listen", ep, "--duration", "120", ready="vehicle v2 up"):
        with start_app(
            presets.load("eagle-2018"),
            options=AppOptions(
                port=0, connect=(ep,), sim_vehicle=False, scene_fps=5.0, presets_root=str(tmp_path)
            ),
        ) as other:
            assert other.wait_ready(60.0) and other.shared.warm_error is None
            page, tab = _open(other, browser)
            try:
                wait_for(lambda: tab.panels["Vehicle"].vehicle() == "v2", 20.0)
                feed = other.shared.link.feed("v2")
                page.get_by_role("button", name="Arm", exact=True).click()
                wait_for(lambda: (tm := feed.latest()) is not None and tm.armed, 10.0)
                wait_for(lambda: _at_rest(feed), 30.0)  # settled after arming
                _step(page, tab)
                _check_step(page, tab, "v2")
            finally:
                page.close()
