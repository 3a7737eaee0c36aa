"""Typed weights in real headless Chromium (issue 12 items 1, 2): what a student types into a Q/R
field is applied exactly and shown, or refused aloud naming the field, the value and the range;
never clamped; roll and pitch stay linked. Typed key by key, committed by Enter, Tab or a click
elsewhere, as a user does. Bryson entries and the responsiveness master set the same weights."""

from __future__ import annotations

import math
import time

import pytest
from browser_helpers import chromium_context, have_chromium, open_app, wait_for

from eagle_tuner.app._viser_private import element_id
from eagle_tuner.app.server import AppOptions, start_app
from eagle_tuner.core import presets

pytestmark = [
    pytest.mark.browser,
    pytest.mark.timeout(180),
    pytest.mark.skipif(not have_chromium(), reason="needs /usr/bin/chromium (CI installs it)"),
]

ROLL, PITCH = "control.Q[0]", "control.Q[1]"


@pytest.fixture(scope="module")
def page_and_tab(tmp_path_factory):
    handle = start_app(
        presets.load("eagle-2018"),
        options=AppOptions(
            port=0, connect=(), scene_fps=10.0, presets_root=str(tmp_path_factory.mktemp("presets"))
        ),
    )
    try:
        assert handle.wait_ready(60.0)
        with chromium_context() as ctx:
            page = open_app(ctx, handle.url)
            tab = wait_for(lambda: next(iter(handle.shared.each_tab()), None), 15.0)
            wait_for(lambda: page.evaluate("() => !!window.__eagleTyped"), 10.0)
            yield page, tab
    finally:
        handle.stop()


def _box(page, handle):
    """The <input> of a viser text field (its id is on the label of its row)."""
    uuid = element_id(handle)
    return (
        page.locator(f"label[for='{uuid}']")
        .locator("xpath=ancestor::div[contains(@class, 'mantine-Flex-root')][1]")
        .locator("input")
        .first
    )


def _type(page, handle, text: str, commit: str) -> None:
    """Select the field, type `text` key by key, then commit: "Enter", "Tab" or "click" elsewhere."""
    box = _box(page, handle)
    box.click()
    box.press("Control+a")
    if text:
        box.press_sequentially(text, delay=30)
    else:
        box.press("Backspace")
    if commit == "click":
        page.get_by_text("responsiveness: Q x").first.click()  # somewhere that is not a control
    else:
        box.press(commit)


def _toast(page, text: str) -> None:
    page.locator(".mantine-Notification-root").filter(has_text=text).first.wait_for(timeout=10_000)


@pytest.mark.parametrize(
    "text,commit,want",
    [("12", "Enter", 12.0), ("1e2", "Tab", 100.0), ("1000", "click", 1000.0), ("0.5", "Enter", 0.5)],
)
def test_a_typed_weight_is_applied_exactly_as_typed_and_stays_linked(page_and_tab, text, commit, want):
    page, tab = page_and_tab
    before = tab.session.values()[ROLL]
    box = _box(page, tab.tuning.typed[ROLL])
    box.click()
    box.press("Control+a")
    box.press_sequentially(text, delay=30)
    time.sleep(0.3)
    # Keystrokes are not edits: nothing was applied before the commit ("1000" is not 1, 10, 100).
    assert tab.session.values()[ROLL] == before
    if commit == "click":
        page.get_by_text("responsiveness: Q x").first.click()  # somewhere that is not a control
    else:
        box.press(commit)
    wait_for(lambda: tab.session.values()[ROLL] == want, 10.0)
    assert tab.session.values()[PITCH] == want  # the linked twin: the same value, not clamped
    # What the page shows: the typed text in roll, the same value in pitch, the slider at log10.
    wait_for(lambda: float(_box(page, tab.tuning.typed[PITCH]).input_value()) == want, 10.0)
    assert _box(page, tab.tuning.typed[ROLL]).input_value() == text
    assert tab.tuning.handles[ROLL].value == pytest.approx(math.log10(want), abs=1e-4)
    assert tab.tuning.handles[PITCH].value == pytest.approx(math.log10(want), abs=1e-4)
    K = tab.session.design.K
    assert K[0, 0] == pytest.approx(tab.session.current.design().K[0, 0])


@pytest.mark.parametrize("text", ["abc", "-7", "", "1e7"])
def test_a_bad_typed_weight_is_refused_aloud_and_changes_nothing(page_and_tab, text):
    page, tab = page_and_tab
    before = tab.session.values()
    shown = _box(page, tab.tuning.typed[ROLL]).input_value()
    _type(page, tab.tuning.typed[ROLL], text, "Enter")
    _toast(page, f"control.Q[0] = {text!r} refused: expected a number in [1e-06, 1e+06] or 0")
    assert tab.session.values() == before
    # The field shows the value in force again (not the refused text, not a clamp).
    wait_for(lambda: float(_box(page, tab.tuning.typed[ROLL]).input_value()) == before[ROLL], 10.0)
    assert float(shown) == pytest.approx(before[ROLL], rel=1e-5)


def test_the_slider_number_box_that_clamps_is_not_offered(page_and_tab):
    page, tab = page_and_tab
    uuid = element_id(tab.tuning.handles[ROLL])
    box = page.locator(f"[id='{uuid}']").locator("xpath=..").locator("input.mantine-NumberInput-input")
    assert box.count() == 1 and not box.first.is_visible()


def test_bryson_entries_set_the_weights_and_show_them(page_and_tab):
    page, tab = page_and_tab
    page.get_by_text("Bryson: largest acceptable", exact=False).first.wait_for(timeout=10_000)
    # Max roll error 5 deg: q1 ~ roll/2, so Q = 1 / (2.5 deg in rad)^2; pitch is linked.
    _type(page, tab.tuning.bryson[ROLL], "5", "Enter")
    want = 1.0 / math.radians(2.5) ** 2
    wait_for(lambda: tab.session.values()[ROLL] == pytest.approx(want, rel=1e-12), 10.0)
    assert tab.session.values()[PITCH] == pytest.approx(want, rel=1e-12)
    page.get_by_text(f"Q = diag({want:.6g}, {want:.6g},", exact=False).first.wait_for(timeout=10_000)
    # Max ux = half of u_max: R = 1 / (0.5 u_max)^2.
    u_max = float(tab.session.current.control.u_max[0])
    _type(page, tab.tuning.bryson["control.R[0]"], "0.5", "Tab")
    wait_for(lambda: tab.session.values()["control.R[0]"] == pytest.approx(1 / (0.5 * u_max) ** 2), 10.0)
    # A nonsense entry is refused with the entry's name and range.
    _type(page, tab.tuning.bryson[ROLL], "-3", "Enter")
    _toast(page, "max roll error (deg) (control.Q[0]) = '-3' refused: expected a number in")
    assert tab.session.values()[ROLL] == pytest.approx(want, rel=1e-12)


def test_the_responsiveness_master_scales_q_against_r(page_and_tab):
    page, tab = page_and_tab
    Q0 = tab.session.current.control.weights.Q.copy()
    R0 = tab.session.current.control.weights.R.copy()
    thumb = page.locator(f"[id='{element_id(tab.tuning.master)}']").locator("[role=slider]").first
    thumb.focus()
    thumb.press("End")  # x10
    wait_for(lambda: tab.session.responsiveness == pytest.approx(10.0), 10.0)
    Q1 = tab.session.current.control.weights.Q
    assert Q1 == pytest.approx(10.0 * Q0, rel=1e-12)
    assert list(tab.session.current.control.weights.R) == list(R0)
    page.get_by_text("responsiveness: Q x 10 against R").first.wait_for(timeout=10_000)
    thumb.press("Home")  # x0.1
    wait_for(lambda: tab.session.responsiveness == pytest.approx(0.1), 10.0)
    assert tab.session.current.control.weights.Q == pytest.approx(0.1 * Q0, rel=1e-12)
