"""Typed values in real headless Chromium: what a student types into a Q/R
field or a physical parameter (Ixx, tau, ...) is applied exactly and shown, or refused aloud
naming the field, the value and the range (or the core's reason: the triangle inequality of the
inertias); never clamped; roll and pitch stay linked. Typed key by key, committed by Enter, Tab or
a click elsewhere, as a user does. Bryson entries and the responsiveness master set the same
weights; a parameter's linear slider drags it and its typed value follows."""

from __future__ import annotations

import math

import pytest
from browser_helpers import CallbackWatch, chromium_context, have_chromium, open_app, page_barrier, wait_for

from eagle_tuner.app._viser_private import element_id
from eagle_tuner.app.fields import format_value
from eagle_tuner.core import presets

pytestmark = [
    pytest.mark.browser,
    pytest.mark.timeout(180),
    pytest.mark.skipif(not have_chromium(), reason="needs /usr/bin/chromium (CI installs it)"),
]

ROLL, PITCH = "control.Q[0]", "control.Q[1]"


@pytest.fixture(scope="module")
def page_and_tab(running_app):
    with chromium_context() as ctx:
        page = open_app(ctx, running_app.url)
        tab = wait_for(lambda: next(iter(running_app.shared.each_tab()), None), 15.0)
        wait_for(lambda: page.evaluate("() => !!window.__eagleTyped"), 10.0)
        watch = CallbackWatch(running_app.server)
        try:
            yield page, tab, watch
        finally:
            watch.close()


def _settled(page, tab, watch) -> None:
    """Everything the page sent until now has been handled by the server and every callback it
    queued has run: what was not applied by now was never going to be (instead of a sleep)."""
    page_barrier(page, tab.client)
    watch.drain()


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
    page, tab, watch = page_and_tab
    before = tab.session.values()[ROLL]
    box = _box(page, tab.tuning.typed[ROLL])
    box.click()
    box.press("Control+a")
    box.press_sequentially(text, delay=30)
    _settled(page, tab, watch)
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
    page, tab, _ = page_and_tab
    before = tab.session.values()
    shown = _box(page, tab.tuning.typed[ROLL]).input_value()
    _type(page, tab.tuning.typed[ROLL], text, "Enter")
    _toast(page, f"control.Q[0] = {text!r} refused: expected a number in [1e-06, 1e+06] or 0")
    assert tab.session.values() == before
    # The field shows the value in force again (not the refused text, not a clamp).
    wait_for(lambda: float(_box(page, tab.tuning.typed[ROLL]).input_value()) == before[ROLL], 10.0)
    assert float(shown) == pytest.approx(before[ROLL], rel=1e-5)


def test_a_comma_as_the_decimal_mark_is_refused_saying_the_mark_is_a_point(page_and_tab):
    page, tab, _ = page_and_tab
    before = tab.session.values()
    # As found: "3,5" refused with only the range, which a student who typed 3.5 reads as "in range".
    _type(page, tab.tuning.typed["control.R[0]"], "3,5", "Enter")
    _toast(page, "the decimal mark is a point: 3.5, not 3,5")
    assert tab.session.values() == before
    assert "the decimal mark is a point: 3.5, not 3,5" in tab.tuning.status.content


def test_the_slider_number_box_that_clamps_is_not_offered(page_and_tab):
    page, tab, _ = page_and_tab
    uuid = element_id(tab.tuning.handles[ROLL])
    box = page.locator(f"[id='{uuid}']").locator("xpath=..").locator("input.mantine-NumberInput-input")
    assert box.count() == 1 and not box.first.is_visible()


def test_bryson_entries_set_the_weights_and_show_them(page_and_tab):
    page, tab, _ = page_and_tab
    page.get_by_text("Bryson: largest acceptable", exact=False).filter(visible=True).first.wait_for(
        timeout=10_000
    )
    # Max roll error 5 deg: q1 ~ roll/2, so Q = 1 / (2.5 deg in rad)^2; pitch is linked.
    _type(page, tab.tuning.bryson[ROLL], "5", "Enter")
    want = 1.0 / math.radians(2.5) ** 2
    wait_for(lambda: tab.session.values()[ROLL] == pytest.approx(want, rel=1e-12), 10.0)
    assert tab.session.values()[PITCH] == pytest.approx(want, rel=1e-12)
    page.get_by_text(f"Q = diag({want:.6g}, {want:.6g},", exact=False).filter(visible=True).first.wait_for(
        timeout=10_000
    )
    # Max ux = half of u_max: R = 1 / (0.5 u_max)^2.
    u_max = float(tab.session.current.control.u_max[0])
    _type(page, tab.tuning.bryson["control.R[0]"], "0.5", "Tab")
    wait_for(lambda: tab.session.values()["control.R[0]"] == pytest.approx(1 / (0.5 * u_max) ** 2), 10.0)
    # A nonsense entry is refused with the entry's name and range.
    _type(page, tab.tuning.bryson[ROLL], "-3", "Enter")
    _toast(page, "max roll error (deg) (control.Q[0]) = '-3' refused: expected a number in")
    assert tab.session.values()[ROLL] == pytest.approx(want, rel=1e-12)


def test_the_responsiveness_master_scales_q_against_r(page_and_tab):
    page, tab, _ = page_and_tab
    Q0 = tab.session.current.control.weights.Q.copy()
    R0 = tab.session.current.control.weights.R.copy()
    thumb = page.locator(f"[id='{element_id(tab.tuning.master)}']").locator("[role=slider]").first
    thumb.focus()
    thumb.press("End")  # x10
    wait_for(lambda: tab.session.responsiveness == pytest.approx(10.0), 10.0)
    Q1 = tab.session.current.control.weights.Q
    assert Q1 == pytest.approx(10.0 * Q0, rel=1e-12)
    assert list(tab.session.current.control.weights.R) == list(R0)
    page.get_by_text("responsiveness: Q x 10 against R").filter(visible=True).first.wait_for(timeout=10_000)
    thumb.press("Home")  # x0.1
    wait_for(lambda: tab.session.responsiveness == pytest.approx(0.1), 10.0)
    assert tab.session.current.control.weights.Q == pytest.approx(0.1 * Q0, rel=1e-12)


# -- physical parameters, fs and u_max: the same typed field, with a linear slider under it -------

IXX, TAU = "airframe.Ixx", "motor.tau"
_FOLDER = {
    "airframe": "Airframe",
    "motor": "Motor",
    "propeller": "Propeller",
    "sampling": "Sampling and input limits",
}


@pytest.fixture
def fresh(page_and_tab):
    """The page on the preset as in its file, with the folder of every field used here open."""
    page, tab, watch = page_and_tab
    tab.load(presets.load("eagle-2018"))
    for key in (IXX, TAU):
        if not _box(page, tab.tuning.typed[key]).is_visible():
            page.get_by_text(_FOLDER[key.split(".")[0]], exact=True).first.click()
            _box(page, tab.tuning.typed[key]).wait_for(state="visible", timeout=10_000)
    page.locator(".mantine-Notification-root button").evaluate_all("bs => bs.forEach(b => b.click())")
    return page, tab, watch


@pytest.mark.parametrize(
    "key,start,text,commit,want",
    [
        (IXX, None, "3.4e-2", "Enter", 0.034),
        (IXX, None, "0.034", "click", 0.034),
        (TAU, 0.05, "35e-3", "Enter", 0.035),
        (TAU, None, "1e-3", "Tab", 0.001),
        (TAU, None, "0.5", "click", 0.5),
    ],
)
def test_a_typed_parameter_is_applied_exactly_as_typed(fresh, key, start, text, commit, want):
    page, tab, watch = fresh
    if start is not None:  # 35e-3 is the file's tau: start elsewhere so the edit shows
        tab.apply(key, start)
    before = tab.session.values()[key]
    assert before != want
    box = _box(page, tab.tuning.typed[key])
    box.click()
    box.press("Control+a")
    box.press_sequentially(text, delay=30)
    _settled(page, tab, watch)
    assert tab.session.values()[key] == before  # keystrokes are not edits ("35e-3" is not 3, 35, 35e)
    assert box.input_value() == text  # nothing dropped the "e" while typing
    if commit == "click":
        page.get_by_text("responsiveness: Q x").first.click()
    else:
        box.press(commit)
    wait_for(lambda: tab.session.values()[key] == want, 10.0)  # exactly, not to the slider's step
    assert tab.session.current.design().K == pytest.approx(tab.session.design.K, rel=1e-12)
    # The page: the text as typed, the slider at the value, the hint with the value in force (the
    # slider and its hint follow with the design's details).
    assert _box(page, tab.tuning.typed[key]).input_value() == text
    wait_for(lambda: f"current value {want:.6g}" in tab.tuning.handles[key].hint, 10.0)
    assert tab.tuning.handles[key].value == pytest.approx(want)


@pytest.mark.parametrize("text", ["abc", "-1", "1000", "", "0.0005"])
@pytest.mark.parametrize("key,unit", [(IXX, "kg m^2"), (TAU, "s")])
def test_a_bad_typed_parameter_is_refused_aloud_and_the_field_restored(fresh, key, unit, text):
    page, tab, _ = fresh
    before = tab.session.values()
    design = tab.session.design
    _type(page, tab.tuning.typed[key], text, "Enter")
    _toast(page, f"{key} = {text!r} refused: expected a number in [0.001, 0.5] {unit}")
    assert tab.session.values() == before and tab.session.design is design
    # The field shows the value in force again (not the text, not a clamp to 0.5 or 0.001).
    wait_for(lambda: _box(page, tab.tuning.typed[key]).input_value() == format_value(before[key]), 10.0)
    assert f"**{key}** = `{text!r}` refused: expected a number in" in tab.tuning.status.content


@pytest.mark.parametrize(
    "key,text,message",
    [
        (
            IXX,
            "0.1",
            "airframe.Ixx = '0.1' refused: expected at most the sum of the other two principal inertias "
            "(0.0915 kg m^2; triangle inequality)",
        ),
        (  # the core names the inertia that breaks it, which is not the one typed
            "airframe.Izz",
            "0.001",
            "airframe.Izz = '0.001' refused: airframe.Iyy = 0.034 would fail, expected at most the sum "
            "of the other two principal inertias (0.0331 kg m^2; triangle inequality)",
        ),
    ],
)
def test_an_inertia_that_breaks_the_triangle_inequality_is_refused_with_the_cores_reason(
    fresh, key, text, message
):
    page, tab, _ = fresh
    before = tab.session.values()
    _type(page, tab.tuning.typed[key], text, "Tab")
    _toast(page, message)
    assert tab.session.values() == before
    wait_for(lambda: _box(page, tab.tuning.typed[key]).input_value() == format_value(before[key]), 10.0)


def test_escape_puts_the_shown_parameter_back_and_applies_nothing(fresh):
    page, tab, watch = fresh
    box = _box(page, tab.tuning.typed[TAU])
    box.click()
    box.press("Control+a")
    box.press_sequentially("0.2", delay=30)
    box.press("Escape")
    assert box.input_value() == "0.035"
    page.get_by_text("responsiveness: Q x").first.click()  # the blur commits nothing
    _settled(page, tab, watch)
    assert tab.session.values()[TAU] == 0.035


def test_the_linear_slider_drags_the_parameter_and_its_typed_value_follows(fresh):
    page, tab, _ = fresh
    uuid = element_id(tab.tuning.handles[IXX])
    # Its own number box (which drops the "e" and clamps) is not offered; the thumb is.
    box = page.locator(f"[id='{uuid}']").locator("xpath=..").locator("input.mantine-NumberInput-input")
    assert box.count() == 1 and not box.first.is_visible()
    thumb = page.locator(f"[id='{uuid}']").locator("[role=slider]").first
    thumb.focus()
    thumb.press("ArrowRight")  # one step, 0.0001 kg m^2
    wait_for(lambda: tab.session.values()[IXX] == pytest.approx(0.0322, abs=1e-12), 10.0)
    wait_for(lambda: _box(page, tab.tuning.typed[IXX]).input_value() == "0.0322", 10.0)


def test_reset_and_an_applied_preset_show_in_the_typed_parameters(fresh):
    page, tab, _ = fresh
    _type(page, tab.tuning.typed[TAU], "0.06", "Enter")
    wait_for(lambda: tab.session.values()[TAU] == 0.06, 10.0)
    # Another panel's Apply (the fit's proposed update goes this way): typed field and slider follow.
    tab.apply_preset(tab.session.current.with_value(IXX, 0.03439))
    wait_for(lambda: _box(page, tab.tuning.typed[IXX]).input_value() == "0.03439", 10.0)
    assert tab.tuning.handles[IXX].value == 0.03439
    page.get_by_role("button", name="Reset to loaded preset").click()
    # It asks first, listing what would be lost (as found: the tuning was gone at one click).
    dlg = page.get_by_role("dialog").last
    dlg.get_by_text("loses 2 change(s)", exact=False).wait_for(timeout=10_000)
    rows = dlg.locator("tr").all_inner_texts()
    assert any("motor.tau" in r and "0.035" in r and "0.06" in r for r in rows), rows
    assert any("airframe.Ixx" in r and "0.03439" in r for r in rows), rows
    dlg.get_by_role("button", name="Cancel").click()
    assert tab.session.values()[TAU] == 0.06  # Cancel keeps the tuning
    page.get_by_role("button", name="Reset to loaded preset").click()
    page.get_by_role("dialog").last.get_by_role("button", name="Reset to eagle/eagle-2018").click()
    wait_for(lambda: tab.session.values()[TAU] == 0.035 and tab.session.values()[IXX] == 0.0321, 10.0)
    wait_for(lambda: _box(page, tab.tuning.typed[TAU]).input_value() == "0.035", 10.0)
    assert _box(page, tab.tuning.typed[IXX]).input_value() == "0.0321"
    assert tab.tuning.handles[TAU].value == 0.035
