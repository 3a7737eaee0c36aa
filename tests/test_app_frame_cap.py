"""The page's 3D frame cap (eagle_tuner/app/frame_cap.py, web_assets/frame_cap.js), in real Chromium."""

from __future__ import annotations

import contextlib

import pytest
from browser_helpers import chromium_context, handle_id, have_chromium, open_app, wait_for

from eagle_tuner.app.frame_cap import CAP_CHOICES, parse_cap
from eagle_tuner.app.server import AppOptions, start_app
from eagle_tuner.core import presets


def test_parse_cap_takes_the_choices_and_refuses_the_rest():
    assert [parse_cap(c) for c in CAP_CHOICES] == ["auto", "off", 15, 20, 30, 60]
    for bad in ("0", "241", "-5", "fast", "", "12.5"):
        with pytest.raises(ValueError, match="expected 'auto', 'off' or frames per second"):
            parse_cap(bad)


_STATE = """() => { const c = window.__eagleFrameCap; const d = window.__viserTestpoints && window.__viserTestpoints.devSettings;
    return c && {mode: c.mode, fps: c.fps, software: c.software, renderer: c.renderer, dpr: c.dpr,
                 viserDpr: d ? d.get().fixedDpr : undefined,
                 renders: window.__viserTestpoints ? window.__viserTestpoints.rendererInfo.render.frame : -1}; }"""


# Renders over a window timed on the page's own clock: a late timer or a slow round trip to the
# test lengthens the window it measures, never counts frames outside it.
_WINDOW = """(ms) => new Promise((done) => { const r = () => window.__viserTestpoints.rendererInfo.render.frame;
    const r0 = r(), t0 = performance.now();
    setTimeout(() => done([r() - r0, (performance.now() - t0) / 1000]), ms); })"""


def _renders_per_s(page, seconds: float = 3.0) -> float:
    """The most frames a second the page rendered over `seconds` (for a cap's upper bound)."""
    n, elapsed = page.evaluate(_WINDOW, seconds * 1000)
    return n / elapsed


def _animates(page, frames: int = 3, timeout: float = 20.0) -> None:
    """The 3D view renders `frames` more frames within `timeout` (a frozen one renders none):
    however slowly a loaded machine renders, which a rate threshold would not survive."""
    r0 = page.evaluate(_STATE)["renders"]
    wait_for(lambda: page.evaluate(_STATE)["renders"] >= r0 + frames, timeout)


def _choose(page, label: str, option: str) -> None:
    """Pick an option of a viser dropdown as a user does: open it, click the option."""
    page.get_by_label(label).first.click()
    page.get_by_role("option", name=option, exact=True).click()


@pytest.mark.browser
@pytest.mark.timeout(150)
@pytest.mark.skipif(not have_chromium(), reason="needs /usr/bin/chromium (CI installs it)")
def test_auto_caps_a_software_renderer_and_the_user_can_change_it():
    with (
        start_app(
            presets.load("eagle-2018"), options=AppOptions(port=0, connect=(), sim_vehicle=False)
        ) as app,
        chromium_context() as ctx,
    ):
        assert app.wait_ready(60.0)
        page = open_app(ctx, app.url, timeout_s=60)
        st = wait_for(lambda: (s := page.evaluate(_STATE)) and s["viserDpr"] is not None and s, 20.0)
        # Headless Chromium here renders WebGL with SwiftShader: auto means 30 fps at half resolution.
        assert "SwiftShader" in st["renderer"] and st["software"] is True
        assert (st["mode"], st["fps"], st["dpr"], st["viserDpr"]) == ("auto", 30, 0.5, 0.5)

        page.get_by_role("tab", name="Fly").click()
        _choose(page, "3D frame cap (fps)", "15")
        wait_for(lambda: page.evaluate(_STATE)["fps"] == 15, 10.0)
        st = page.evaluate(_STATE)
        assert st["dpr"] is None and st["viserDpr"] is None  # an explicit cap leaves the resolution alone
        wait_for(lambda: next(iter(app.shared.each_tab())).live is not None, 30.0)
        _animates(page)  # still animating: the scene moves at 30 Hz meanwhile (the live simulation)
        rate = _renders_per_s(page)
        assert rate <= 15.0 * 1.1 + 0.5, rate  # spaced at least 1/15 s apart

        _choose(page, "3D frame cap (fps)", "off")
        wait_for(lambda: page.evaluate(_STATE)["fps"] == 0, 10.0)
        assert page.evaluate(_STATE)["mode"] == "off"
        _animates(page)
        page.close()


# Records, in the page, the three.js render count at the moment `text` first appears in the DOM
# (a MutationObserver runs in the same task as React's commit, so no frame can slip in between).
_WATCH = """(text) => { window.__seen = undefined;
    const renders = () => window.__viserTestpoints.rendererInfo.render.frame;
    const obs = new MutationObserver(() => {
        if (window.__seen === undefined && document.body.textContent.includes(text)) { window.__seen = renders(); obs.disconnect(); } });
    obs.observe(document.body, {childList: true, subtree: true, characterData: true}); }"""


# Resolves once the page's hold has ended: the ms since the input that began it (window.__atInputT).
_HOLD_ENDS = """() => new Promise((done) => { const c = window.__eagleFrameCap;
    const check = () => c.holding() ? setTimeout(check, 5) : done(performance.now() - window.__atInputT);
    check(); })"""


@contextlib.contextmanager
def _app_in_browser(preset=None):
    """The app (no embedded vehicle), one Chromium page on it with the script running, its tab."""
    with (
        start_app(
            preset or presets.load("eagle-2018"), options=AppOptions(port=0, connect=(), sim_vehicle=False)
        ) as app,
        chromium_context() as ctx,
    ):
        assert app.wait_ready(60.0)
        page = open_app(ctx, app.url, timeout_s=60)
        tab = wait_for(lambda: next(iter(app.shared.each_tab()), None), 20.0)
        wait_for(
            lambda: page.evaluate(
                "() => !!(window.__eagleFrameCap && window.__viserMutable && window.__viserTestpoints)"
            ),
            20.0,
        )
        yield app, page, tab
        page.close()


@pytest.mark.browser
@pytest.mark.timeout(150)
@pytest.mark.skipif(not have_chromium(), reason="needs /usr/bin/chromium (CI installs it)")
def test_gui_updates_queued_behind_a_pose_are_applied_before_the_next_frame():
    # viser alone applies such a batch in the next frame (and shows it after that frame's render).
    with _app_in_browser() as (app, page, tab):
        tab.panels["Fly"].rate.value = "0"  # no pose stream: this test sends its own pose
        probe = tab.client.scene.add_frame("/eagle_test_probe", show_axes=False)
        page.evaluate("() => window.__eagleFrameCap.set(0.2)")  # frames at least 5 s apart
        for n in range(3):
            # Right after a frame, the next one is >= 5 s away: anything applied before then was
            # applied without a frame.
            r0 = page.evaluate(_STATE)["renders"]
            wait_for(lambda r0=r0: page.evaluate(_STATE)["renders"] > r0, 20.0, interval=0.01)
            rendered = page.evaluate(_STATE)["renders"]
            first = page.evaluate("() => window.__eagleFrameCap.guiFirst")
            page.evaluate(_WATCH, f"probe answer {n}")
            with tab.client.atomic():
                probe.wxyz = (0.0, 1.0, 0.0, 0.0) if n % 2 == 0 else (1.0, 0.0, 0.0, 0.0)
                tab.tuning.status.content = f"probe answer {n}"
            tab.client.flush()
            wait_for(lambda: page.evaluate("() => window.__seen") is not None, 10.0, interval=0.01)
            assert page.evaluate("() => window.__seen") == rendered, (
                f"round {n}: the GUI update waited for a frame"
            )
            assert page.evaluate("() => window.__eagleFrameCap.guiFirst") > first
        # The pose is still rendered, in the next frame the cap allows.
        page.evaluate("() => window.__eagleFrameCap.set('auto')")
        r1 = page.evaluate(_STATE)["renders"]
        wait_for(lambda: page.evaluate(_STATE)["renders"] > r1, 10.0)


@pytest.mark.browser
@pytest.mark.timeout(180)
@pytest.mark.skipif(not have_chromium(), reason="needs /usr/bin/chromium (CI installs it)")
def test_an_edit_of_a_tuning_field_holds_frames_until_its_answer_and_other_inputs_do_not():
    from browser_helpers import field_input

    from eagle_tuner.app.session import TuningSession

    preset = presets.load("eagle-2018")
    with _app_in_browser(preset) as (app, page, tab):
        wait_for(lambda: tab.live is not None, 30.0)
        review_inputs = tab.panels["Review"].answer_ids()[0]  # the Review tab's time slider too
        assert page.evaluate("() => window.__eagleFrameCap.answerIdCount") == len(
            tab.tuning.input_ids()
        ) + len(review_inputs)
        # Generous, so a loaded machine's slow answer still ends the hold rather than the wait.
        page.evaluate("() => { window.__eagleFrameCap.answerWaitMs = 20000; }")
        box = field_input(page, handle_id(tab.tuning.typed["control.Q[0]"]))  # committed on Enter
        held_total = 0
        for n, log_q in enumerate((2.3, 2.6)):
            text = f"{10**log_q:g}"
            k_text = f"{TuningSession(preset, previewer=app.shared.previewer()).set('control.Q[0]', text).design.K[0, 0]:.4g}"
            _animates(page)  # the scene is animating again
            held0 = page.evaluate("() => window.__eagleFrameCap.held")
            page.evaluate(_WATCH, k_text)
            page.evaluate(
                "() => { document.addEventListener('input', () => { window.__atInput = window.__viserTestpoints.rendererInfo.render.frame; window.__atInputT = performance.now(); }, {capture: true, once: true}); }"
            )
            box.fill(text)
            box.press("Enter")
            wait_for(lambda: page.evaluate("() => window.__seen") is not None, 30.0)
            at_input, at_answer = page.evaluate("() => [window.__atInput, window.__seen]")
            assert at_answer == at_input, (
                f"edit {n}: {at_answer - at_input} frames rendered before the answer"
            )
            # frames requested meanwhile were held (none at all when the answer came before the
            # next frame was due: judged over the two edits below)
            held_total += page.evaluate("() => window.__eagleFrameCap.held") - held0
            # and the hold ends once the answer is painted (a browser frame later), not by the wait:
            # sooner than the wait after the input, on the page's clock (however slow the answer)
            held_ms = page.evaluate(_HOLD_ENDS)
            assert held_ms < 20000, f"edit {n}: the hold lasted {held_ms:.0f} ms, ended by the wait"
        assert held_total > 0, "no frame was held during either edit"
        # Frames go on after the answer (the scene resumes after tab.SCENE_HOLD_S).
        _animates(page, frames=6)

        # An edit the server does not answer with a design (the roll reference moves the ghost) holds nothing.
        page.get_by_role("tab", name="Fly").click()
        held0 = page.evaluate("() => window.__eagleFrameCap.held")
        field_input(page, handle_id(tab.panels["Fly"].sliders[0])).fill("5")
        wait_for(lambda: tab.panels["Fly"].sliders[0].value == 5.0, 10.0)
        assert not page.evaluate("() => window.__eagleFrameCap.holding()")
        assert page.evaluate("() => window.__eagleFrameCap.held") == held0


@pytest.mark.browser
@pytest.mark.timeout(150)
@pytest.mark.skipif(not have_chromium(), reason="needs /usr/bin/chromium (CI installs it)")
def test_a_hold_without_an_answer_ends_after_the_wait():
    with _app_in_browser() as (app, page, tab):
        wait_for(lambda: tab.live is not None, 30.0)
        # An input the page is told the server answers, which the server never hears of: only the
        # wait can end its hold, and the 3D view must not stay frozen.
        page.evaluate("""() => { const c = window.__eagleFrameCap; c.answerWaitMs = 1500;
            const el = document.createElement('input'); el.id = 'eagle-test-unanswered'; document.body.appendChild(el);
            c.answerInputs(['eagle-test-unanswered']); }""")
        held_since = page.evaluate("""() => { window.__heldFrom = performance.now();
            document.getElementById('eagle-test-unanswered').dispatchEvent(new Event('input', {bubbles: true}));
            return [window.__eagleFrameCap.holding(), window.__eagleFrameCap.held]; }""")
        assert held_since[0] is True
        # How long the hold lasted, on the page's clock from just before the input: a slow round
        # trip to the test can only make it look longer, never shorter.
        held_ms = wait_for(
            lambda: page.evaluate(
                "() => !window.__eagleFrameCap.holding() && Math.max(performance.now() - window.__heldFrom, 1e-3)"
            ),
            10.0,
            interval=0.02,
        )
        assert held_ms >= 500.0, held_ms  # held for the wait, not dropped at once
        assert page.evaluate("() => window.__eagleFrameCap.held") > held_since[1]  # the scene's frames waited
        _animates(page)  # and the 3D view animates again
