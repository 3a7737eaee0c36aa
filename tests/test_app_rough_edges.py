"""Rough edges of the page found by a new user, in real headless Chromium: the
step preview stays in view while the motor fields are edited; K and L' fit the panel; the
Auto-tune and Fit tabs open expanded; the auto-tune chart's x axis is seconds, not dates; a
download is a real download whose toast closes itself."""

from __future__ import annotations

import pytest
from browser_helpers import chromium_context, field_input, have_chromium, open_app, wait_for

from eagle_tuner.app._viser_private import element_id
from eagle_tuner.core import presets

pytestmark = [
    pytest.mark.browser,
    pytest.mark.timeout(180),
    pytest.mark.skipif(not have_chromium(), reason="needs /usr/bin/chromium (CI installs it)"),
]


@pytest.fixture(scope="module")
def page_and_tab(running_app):
    with chromium_context() as ctx:
        page = open_app(ctx, running_app.url)
        tab = wait_for(lambda: next(iter(running_app.shared.each_tab()), None), 15.0)
        yield page, tab


_CHART_BOX = """(prefix) => { const t = Array.from(document.querySelectorAll('.u-title'))
    .find(e => e.textContent.startsWith(prefix)); if (!t) return null;
    const r = t.parentElement.getBoundingClientRect(); return [r.top, r.bottom, window.innerHeight]; }"""


def test_the_step_preview_stays_in_view_while_motor_fields_are_edited(page_and_tab):
    page, tab = page_and_tab
    page.get_by_text("Motor", exact=True).first.click()  # open the folder
    tau = field_input(page, element_id(tab.tuning.typed["motor.tau"]))  # the typed value
    tau.scroll_into_view_if_needed()
    tau.click()
    tau.fill("0.04")
    tau.press("Enter")
    wait_for(lambda: tab.session.values()["motor.tau"] == 0.04, 10.0)
    # The panel scrolled to the motor fields, and the preview chart is still on screen, above them.
    tau_top = tau.bounding_box()["y"]
    top, bottom, height = wait_for(lambda: page.evaluate(_CHART_BOX, "Preview step"), 5.0)
    assert 0 <= top and bottom <= height and bottom <= tau_top + 1
    scrolled = page.evaluate(
        "() => Math.max(...Array.from(document.querySelectorAll('.mantine-ScrollArea-viewport')).map(v => v.scrollTop))"
    )
    assert scrolled > 100


def test_k_and_l_tables_fit_the_panel(page_and_tab):
    page, tab = page_and_tab
    page.get_by_text("Design: K, L, poles, metrics").first.click()
    page.get_by_text("nz").filter(visible=True).first.wait_for(timeout=10_000)
    widths = page.evaluate(
        """() => Array.from(document.querySelectorAll('table')).filter(t => t.textContent.includes('nz'))
        .map(t => [t.scrollWidth, t.parentElement.clientWidth])"""
    )
    assert len(widths) >= 2
    for table, box in widths:
        assert table <= box, f"a table {table} px wide in a {box} px panel is cut off"


def test_auto_tune_and_fit_open_expanded_and_the_chart_x_axis_is_seconds(page_and_tab):
    page, tab = page_and_tab
    page.get_by_role("tab", name="Auto-tune", exact=True).click()
    page.get_by_role("button", name="Start auto-tune").wait_for(state="visible", timeout=10_000)
    uuid = element_id(tab.panels["Auto-tune"].plot)
    x_is_time = page.evaluate("(u) => window.__viserTestpoints.uplots[u].chart.scales.x.time", uuid)
    assert x_is_time is False  # uPlot's default time axis printed 1970
    page.get_by_role("tab", name="Fit", exact=True).click()
    page.get_by_role("button", name="Fit latest recording").wait_for(state="visible", timeout=10_000)


def test_a_download_is_saved_and_its_toast_closes(page_and_tab):
    page, tab = page_and_tab
    page.get_by_role("tab", name="Presets", exact=True).click()
    with page.expect_download(timeout=10_000) as info:
        page.get_by_role("button", name="Preset .toml").click()
    download = info.value
    assert download.suggested_filename == "eagle-2018.toml"
    text = open(download.path(), encoding="utf-8").read()
    assert presets.loads(text).params.motor.tau == tab.session.values()["motor.tau"]
    toast = page.locator(".mantine-Notification-root").filter(has_text="eagle-2018.toml")
    wait_for(lambda: toast.count() == 0, 15.0)
