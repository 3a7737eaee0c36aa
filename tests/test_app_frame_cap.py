"""The page's 3D frame cap (eagle_tuner/app/frame_cap.py, web_assets/frame_cap.js), in real Chromium."""

from __future__ import annotations

import time

import pytest

from browser_helpers import chromium_context, have_chromium, open_app, wait_for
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


def _renders_per_s(page, seconds: float = 3.0) -> float:
    r0, t0 = page.evaluate(_STATE)["renders"], time.perf_counter()
    time.sleep(seconds)
    return (page.evaluate(_STATE)["renders"] - r0) / (time.perf_counter() - t0)


def _choose(page, label: str, option: str) -> None:
    """Pick an option of a viser dropdown as a user does: open it, click the option."""
    page.get_by_label(label).first.click()
    page.get_by_role("option", name=option, exact=True).click()


@pytest.mark.browser
@pytest.mark.timeout(150)
@pytest.mark.skipif(not have_chromium(), reason="needs /usr/bin/chromium (CI installs it)")
def test_auto_caps_a_software_renderer_and_the_user_can_change_it():
    with start_app(presets.load("eagle-2018"), options=AppOptions(port=0, connect=(), sim_vehicle=False)) as app, \
            chromium_context() as ctx:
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
        rate = _renders_per_s(page)  # the scene moves at 30 Hz meanwhile (the live simulation)
        assert 1.0 <= rate <= 15.0 * 1.1 + 0.5, rate  # spaced at least 1/15 s apart, and still animating

        _choose(page, "3D frame cap (fps)", "off")
        wait_for(lambda: page.evaluate(_STATE)["fps"] == 0, 10.0)
        assert page.evaluate(_STATE)["mode"] == "off"
        assert _renders_per_s(page, 2.0) >= 1.0
        page.close()
