"""Small things a new user saw on the page, in real headless Chromium against the app's embedded
sim-1: the push dialog's K-difference table fits the dialog (its last columns were cut off); one
push gives one toast (it gave two); no chart legend reads "Value" (the telemetry's input limits
were unlabelled); the auto-tune chart draws roll and yaw in the Tune preview's colours (one
palette, app/plots.py); a downloaded preset file says when it was made (`created = ""` before).

The other items of that list are tested where their feature is: the Reset confirmation in
test_app_typed.py and test_app_drafts.py, "restored after the reload" going away at the next edit
in test_app_drafts.py, `3,5` in test_app_typed.py, the what-if's name of a modified design in
test_app_review.py.
"""

from __future__ import annotations

import re

import pytest
from browser_helpers import chromium_context, have_chromium, open_app, wait_for
from link_helpers import embedded_app

from eagle_tuner.app._viser_private import element_id
from eagle_tuner.core import presets

pytestmark = [
    pytest.mark.browser,
    pytest.mark.timeout(420),
    pytest.mark.skipif(not have_chromium(), reason="needs /usr/bin/chromium (CI installs it)"),
]


@pytest.fixture(scope="module")
def app(tmp_path_factory):
    with embedded_app(tmp_path_factory.mktemp("presets"), scene_fps=5.0, ready_s=180.0) as handle:
        yield handle


@pytest.fixture(scope="module")
def page_tab(app):
    with chromium_context() as ctx:
        known = {id(t) for t in app.shared.each_tab()}
        page = open_app(ctx, app.url)
        tab = wait_for(lambda: next((t for t in app.shared.each_tab() if id(t) not in known), None), 15.0)
        wait_for(lambda: tab.panels["Vehicle"].vehicle() == "sim-1", 20.0)
        try:
            yield page, tab
        finally:
            page.close()


def _to(page, name: str) -> None:
    page.get_by_role("tab", name=name, exact=True).click()


def _toasts(page, text: str) -> int:
    return page.locator(".mantine-Notification-root").filter(has_text=text).count()


def test_the_push_dialogs_k_table_fits_and_one_push_gives_one_toast(app, page_tab):
    page, tab = page_tab
    node = app.shared.link.node
    vehicle = tab.panels["Vehicle"]
    _to(page, "Vehicle")
    tab.apply("control.R[0]", 5.0)  # a design other than the active one: the dialog shows K's change
    gid = vehicle.gainset()["id"]
    assert gid != node.active_id
    page.get_by_role("button", name="Push current design…").click()
    dlg = page.get_by_role("dialog").last
    dlg.get_by_text("K new - K active", exact=False).filter(visible=True).first.wait_for(timeout=10_000)
    # Every column of the K table, up to nz, inside the dialog (as found: nz and half of ny were
    # beyond its right edge); the table may scroll sideways in its box but never be clipped.
    box = dlg.evaluate(
        """(d) => { const t = Array.from(d.querySelectorAll('table'))
            .find(t => t.textContent.includes('nz') && t.textContent.includes('ux'));
          const r = d.getBoundingClientRect(), w = t.parentElement;
          return {table: t.scrollWidth, room: w.clientWidth, scroll: getComputedStyle(w).overflowX,
                  right: t.getBoundingClientRect().right, dialog: r.right}; }"""
    )
    assert box["table"] <= box["room"] or box["scroll"] == "auto", box
    assert box["right"] <= box["dialog"] + 1 or box["scroll"] == "auto", box
    nz = dlg.locator("th").filter(has_text=re.compile(r"^nz$")).first
    nz.scroll_into_view_if_needed()
    assert nz.is_visible()
    dlg.get_by_role("button", name=f"Push {gid} to sim-1").click()
    wait_for(lambda: node.active_id == gid, 10.0)
    page.get_by_text("sim-1: applied", exact=False).first.wait_for(timeout=10_000)
    # The vehicle's announcement of the new set has reached this tab once the status line shows it
    # (written after the link event, and messages to a tab arrive in order): no second toast.
    wait_for(lambda: f"`{gid}` (= this tab)" in vehicle.status.content, 15.0)
    page.get_by_text("(= this tab)", exact=False).filter(visible=True).first.wait_for(timeout=15_000)
    assert _toasts(page, "sim-1: applied") == 1
    assert _toasts(page, "sim-1: new active gains") == 0  # as found: this one too, for the same push


def test_no_chart_legend_reads_value(page_tab):
    page, tab = page_tab
    _to(page, "Vehicle")
    page.get_by_text("Vehicle telemetry: inputs", exact=False).first.wait_for(timeout=10_000)
    legends = page.evaluate(
        "() => Array.from(document.querySelectorAll('.u-legend')).map(e => e.textContent)"
    )
    assert legends and not [t for t in legends if "Value" in t], legends
    assert any("-ux max" in t for t in legends), legends


def _strokes(page, handle) -> dict:
    return page.evaluate(
        """(u) => { const c = window.__viserTestpoints.uplots[u].chart;
          const col = (s) => typeof s.stroke === "function" ? s.stroke(c, 1) : (s._stroke || s.stroke);
          return Object.fromEntries(c.series.map(s => [s.label, col(s)])); }""",
        element_id(handle),
    )


def test_the_auto_tune_chart_uses_the_tune_previews_colours(page_tab):
    page, tab = page_tab
    _to(page, "Auto-tune")
    page.get_by_role("button", name="Start auto-tune").wait_for(state="visible", timeout=10_000)
    tune = _strokes(page, tab.tuning.preview.attitude)
    auto = _strokes(page, tab.panels["Auto-tune"].plot)
    for axis in ("roll", "yaw"):  # as found: roll blue here, red on the Tune tab
        assert auto[axis] == tune[axis] and auto[f"{axis} ref"] == tune[f"{axis} ref"], (axis, tune, auto)
    _to(page, "Tune")


def test_a_downloaded_preset_says_when_it_was_made(page_tab):
    page, tab = page_tab
    # An applied result carries created = "" (the fit's proposal, auto-tune's weights).
    tab.apply_preset(tab.session.current.with_meta(created="").with_value("control.R[1]", 6.0))
    _to(page, "Presets")
    with page.expect_download(timeout=10_000) as info:
        page.get_by_role("button", name="Preset .toml").click()
    text = open(info.value.path(), encoding="utf-8").read()
    meta = presets.loads(text).meta
    assert re.fullmatch(r"\d{4}-\d\d-\d\dT\d\d:\d\d:\d\dZ", meta.created), text
    assert 'created = ""' not in text
    assert meta.author == tab.provenance()[1]  # a modified design is the user's
    _to(page, "Tune")
