"""One verdict per design, the same everywhere, in real headless Chromium.

The way the issue found it: auto-tune said "spec met", "Apply best weights" and the Tune table then
showed a roll rise above the limit (auto-tune stepped one axis at a time, the page all three at
once); and Q roll = 1e6 swung the preview by tens of degrees while the push dialog said the design
"passes every check".
"""

from __future__ import annotations

import pytest
from browser_helpers import chromium_context, handle_id, have_chromium, open_app, type_value, wait_for

pytestmark = [
    pytest.mark.browser,
    pytest.mark.timeout(240),
    pytest.mark.skipif(not have_chromium(), reason="needs /usr/bin/chromium (CI installs it)"),
]


APP_OPTIONS = {"scene_fps": 5.0}  #: tests/conftest.py `running_app`


@pytest.fixture(scope="module")
def app(running_app):
    """The module's app (tests/conftest.py `running_app`)."""
    return running_app


@pytest.fixture(scope="module")
def page_and_tab(app):
    with chromium_context() as ctx:
        known = {id(t) for t in app.shared.each_tab()}
        page = open_app(ctx, app.url)
        tab = wait_for(lambda: next((t for t in app.shared.each_tab() if id(t) not in known), None), 15.0)
        # The app was warm before the page opened: the tab's preview is the simulator's.
        wait_for(lambda: tab.session.preview.source == "nonlinear", 30.0)
        try:
            yield page, tab
        finally:
            page.close()


def _shown(page, text: str, timeout_s: float = 10.0) -> None:
    """Wait until `text` is visible on the page (other tabs hold hidden copies of some lines)."""
    page.get_by_text(text, exact=False).filter(visible=True).first.wait_for(timeout=timeout_s * 1000)


def _uuid(h) -> str:
    return handle_id(h)  # viser's id, read through the app's fence around its internals


def _tune_table(page) -> dict[str, dict[str, str]]:
    """The Tune table as the browser shows it: {axis: {column: cell text}}."""
    table = page.locator("table").filter(has_text="settling").filter(visible=True).first
    table.wait_for(timeout=10_000)
    heads = [h.strip() for h in table.locator("th").all_inner_texts()]
    out = {}
    for tr in table.locator("tbody tr").all():
        cells = [c.strip() for c in tr.locator("td").all_inner_texts()]
        out[cells[0]] = dict(zip(heads, cells))
    return out


def _seconds(cell: str) -> float:
    assert cell.endswith(" s"), cell
    return float(cell[:-2])


def test_auto_tune_met_is_met_in_the_tune_table_after_apply(page_and_tab):
    page, tab = page_and_tab
    page.get_by_role("tab", name="Auto-tune", exact=True).click()
    # The folder is open by default (a collapsed tab looked empty): clicking its title would close it.
    panel = tab.panels["Auto-tune"]
    type_value(page, _uuid(panel.max_time), "60")
    wait_for(lambda: panel.max_time.value == 60.0, 10.0)
    page.get_by_role("button", name="Start auto-tune").click()
    _shown(page, "spec met", 120.0)
    r = panel.result
    assert r is not None and r.met
    page.get_by_role("button", name="Apply best weights").click()
    wait_for(lambda: list(tab.session.design.control.weights.Q) == list(r.weights.Q), 10.0)

    page.get_by_role("tab", name="Tune", exact=True).click()
    # The table is the Tune preview's, of the design just applied (its K entry shows on the page).
    wait_for(lambda: tab.session.preview.source == "nonlinear", 20.0)
    k = f"{tab.session.design.K[0, 0]:.4g}"
    page.get_by_text(k, exact=True).filter(visible=True).first.wait_for(timeout=10_000)
    wait_for(lambda: tab.tuning.metrics.content.count("<td") > 20, 10.0)
    rows = _tune_table(page)
    for axis, a in zip(("roll", "pitch", "yaw"), r.spec.axes):
        assert _seconds(rows[axis]["rise"]) <= a.rise, (axis, rows[axis])
        assert _seconds(rows[axis]["settling"]) <= a.settling, (axis, rows[axis])
        assert float(rows[axis]["overshoot"].split()[0]) <= a.overshoot, (axis, rows[axis])
    # ... and the numbers are auto-tune's own for the three together (the same scenario, so the
    # same run's beginning); each axis alone met them too (the Vehicle tab's step).
    for j, axis in enumerate(("roll", "pitch", "yaw")):
        together = r.per_case(j, 0)["together"], r.per_case(j, 2)["together"]
        assert _seconds(rows[axis]["rise"]) == pytest.approx(together[0], rel=2e-3, abs=1e-3)
        assert _seconds(rows[axis]["settling"]) == pytest.approx(together[1], rel=2e-3, abs=1e-3)
        assert r.per_case(j, 0)[axis] <= r.spec.axes[j].rise
    _shown(page, "nonlinear verdict: fine")
    _shown(page, "Scenario tune-step:")
    # The auto-tune table names the same scenario: the Tune page's steps, all three axes at once,
    # and each axis alone.
    page.get_by_role("tab", name="Auto-tune", exact=True).click()
    _shown(page, "each stepped alone (roll-step, pitch-step, yaw-step) and the three together (tune-step)")
    _shown(page, "step to roll 10, pitch 10, yaw 10 deg at 0 s")


def test_q_roll_1e6_is_not_fine_and_the_push_dialog_asks_for_confirmation(app, page_and_tab):
    page, tab = page_and_tab
    page.get_by_role("tab", name="Tune", exact=True).click()
    type_value(page, _uuid(tab.tuning.typed["control.Q[0]"]), "1000000")  # Q roll = 1e6 (pitch linked)
    wait_for(lambda: tab.session.values()["control.Q[0]"] == pytest.approx(1e6), 10.0)
    wait_for(lambda: tab.session.preview.source == "nonlinear", 10.0)
    p = tab.session.preview
    # The preview swings far from the 10 deg reference, and the verdict says so, with the time.
    assert abs(p.angles_deg).max() > 45.0
    v = p.verdict
    assert v.kind in ("diverged", "oscillating") and v.at_s is not None
    _shown(page, f"nonlinear preview {v.headline}")

    page.get_by_role("tab", name="Vehicle", exact=True).click()
    vehicle = tab.panels["Vehicle"]
    wait_for(lambda: vehicle.vehicle() == "sim-1", 30.0)
    before = app.shared.link.node.active_id
    page.get_by_role("button", name="Push current design…").click()
    _shown(page, f"The vehicle's checks are linear; the nonlinear preview {v.headline}.")
    want = vehicle.gainset()["id"]
    push = page.get_by_role("button", name=f"Push {want} to sim-1")
    assert push.is_disabled()  # not without the tick
    page.get_by_text("push anyway", exact=True).click()
    wait_for(push.is_enabled, 10.0)
    page.get_by_role("button", name="Cancel").click()
    assert app.shared.link.node.active_id == before  # nothing was pushed
