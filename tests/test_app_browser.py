"""End to end in real headless Chromium: tune, push to the embedded simulated vehicle, presets, two tabs."""

from __future__ import annotations

import os

import pytest
from browser_helpers import (
    chromium_context,
    dismiss_notices,
    handle_id,
    have_chromium,
    open_app,
    type_value,
    uplot_state,
    wait_for,
)

from eagle_tuner.core import presets

pytestmark = [
    pytest.mark.browser,
    pytest.mark.timeout(120),
    pytest.mark.skipif(not have_chromium(), reason="needs /usr/bin/chromium (CI installs it)"),
]

#: Screenshots go to a temporary folder: the test suite never rewrites the tracked
#: docs/screenshots/*.png. `python benchmarks/screenshots.py` refreshes those on purpose by
#: setting this variable to docs/screenshots.
SHOTS_ENV = "EAGLE_TUNER_SCREENSHOTS"


@pytest.fixture(scope="module")
def shots(tmp_path_factory) -> str:
    return os.environ.get(SHOTS_ENV) or str(tmp_path_factory.mktemp("screenshots"))


@pytest.fixture(scope="module")
def app(running_app):
    """The module's app (tests/conftest.py `running_app`)."""
    return running_app


@pytest.fixture(scope="module")
def browser():
    with chromium_context() as ctx:
        yield ctx


@pytest.fixture(scope="module")
def first(app, browser):
    """One page shared by the tests in order (a page load costs seconds here): (page, its Tab)."""
    known = {id(t) for t in app.shared.each_tab()}
    page = open_app(browser, app.url)
    state = {"page": page, "tab": _tab_of(app, known)}
    try:
        yield state
    finally:
        page.close()


def _tab_of(app, known: set):
    return wait_for(lambda: next((t for t in app.shared.each_tab() if id(t) not in known), None), 15.0)


def _uuid(h) -> str:
    return handle_id(h)  # viser's id, read through the app's fence around its internals


def test_tune_push_and_watch_telemetry(app, first, shots):
    page, tab = first["page"], first["tab"]
    # The live simulation animates the scene; the first page shows the tuned preset.
    wait_for(lambda: tab.live is not None and tab.panels["Fly"].frames > 10, 20.0)
    k_old = f"{tab.session.design.K[0, 0]:.4g}"
    page.get_by_text(k_old, exact=True).filter(visible=True).first.wait_for(timeout=10_000)

    # Change the roll weight by typing its value: K and the preview change on the page.
    type_value(page, _uuid(tab.tuning.typed["control.Q[0]"]), "1000")
    wait_for(lambda: tab.session.values()["control.Q[0]"] == pytest.approx(1000.0), 10.0)
    k_new = f"{tab.session.design.K[0, 0]:.4g}"
    assert k_new != k_old
    page.get_by_text(k_new, exact=True).filter(visible=True).first.wait_for(timeout=10_000)
    chart = _uuid(tab.tuning.preview.attitude)
    final_roll = float(tab.session.preview.angles_deg[-1, 0])
    wait_for(
        lambda: (s := uplot_state(page, chart)) is not None and abs(s["last"][1] - final_roll) < 1e-6, 10.0
    )
    page.mouse.move(10, 400)  # no tooltip in the picture
    dismiss_notices(page)
    page.screenshot(path=os.path.join(shots, "app.png"))

    # An invalid typed value is refused at the field with the reason.
    page.get_by_text("Motor", exact=True).first.click()  # open the folder
    type_value(page, _uuid(tab.tuning.typed["motor.tau"]), "-1")
    page.get_by_text("Refused:").filter(visible=True).first.wait_for(timeout=10_000)
    assert tab.session.values()["motor.tau"] == 0.035

    # Push to the embedded simulated vehicle through the confirmation.
    page.get_by_role("tab", name="Vehicle", exact=True).click()
    vehicle = tab.panels["Vehicle"]
    wait_for(lambda: vehicle.vehicle() == "sim-1", 20.0)
    page.get_by_text("telemetry", exact=False).filter(visible=True).first.wait_for(timeout=10_000)
    page.get_by_role("button", name="Push current design…").click()
    page.get_by_text("The vehicle will check, in order").wait_for(timeout=10_000)
    want = vehicle.gainset()["id"]
    page.get_by_role("button", name=f"Push {want} to sim-1").click()
    page.get_by_text("sim-1: applied").filter(visible=True).first.wait_for(timeout=10_000)
    assert app.shared.link.node.active_id == want
    # Telemetry from the vehicle arrives, runs the pushed gains and is charted.
    feed = app.shared.link.feed("sim-1")
    wait_for(lambda: (tm := feed.latest()) is not None and tm.gains_id == want, 10.0)
    tchart = _uuid(vehicle.plots.attitude)
    wait_for(lambda: (s := uplot_state(page, tchart)) is not None and s["n"] > 100, 10.0)
    page.get_by_text(f"active gains {want} (= this tab)", exact=False).filter(visible=True).first.wait_for(
        timeout=10_000
    )
    dismiss_notices(page)
    page.screenshot(path=os.path.join(shots, "vehicle.png"))


def test_save_and_reload_a_preset(app, first):
    page, tab = first["page"], first["tab"]
    page.get_by_role("tab", name="Tune", exact=True).click()
    type_value(page, _uuid(tab.tuning.typed["motor.tau"]), "0.05")
    wait_for(lambda: tab.session.values()["motor.tau"] == 0.05, 10.0)
    page.get_by_role("tab", name="Presets", exact=True).click()
    panel = tab.panels["Presets"]
    type_value(page, _uuid(panel.name), "slow-motors")
    type_value(page, _uuid(panel.group), "group-7")
    wait_for(lambda: panel.name.value == "slow-motors" and panel.group.value == "group-7", 10.0)
    page.get_by_role("button", name="Save preset").click()
    page.get_by_text("Preset saved").filter(visible=True).first.wait_for(timeout=10_000)
    assert (
        presets.PresetStore(app.shared.options.presets_root, readonly=())
        .load("group-7/slow-motors")
        .params.motor.tau
        == 0.05
    )

    # Back to the shipped preset, then load the saved one from the list: tau comes back.
    tab.panels["Presets"].choice.value = "eagle/eagle-2018"  # what picking it in the list sends
    page.get_by_role("button", name="Load", exact=True).click()
    wait_for(lambda: tab.session.values()["motor.tau"] == 0.035, 10.0)
    tab.panels["Presets"].choice.value = "group-7/slow-motors"
    page.get_by_role("button", name="Load", exact=True).click()
    wait_for(lambda: tab.session.loaded.meta.name == "slow-motors", 10.0)
    assert tab.session.values()["motor.tau"] == 0.05
    page.get_by_text("loaded: group-7/slow-motors").filter(visible=True).first.wait_for(timeout=10_000)

    # Upload: a broken file is refused with the field that is wrong; a good one is loaded in this tab.
    upload = page.locator("input[type=file]").first
    bad = presets.dumps(presets.load("eagle-2018")).replace("tau = 0.035", "tau = -3.0")
    upload.set_input_files({"name": "broken.toml", "mimeType": "text/plain", "buffer": bad.encode()})
    page.get_by_text("motor.tau").filter(visible=True).first.wait_for(timeout=10_000)
    page.get_by_text("Upload refused").filter(visible=True).first.wait_for(timeout=10_000)
    assert tab.session.values()["motor.tau"] == 0.05
    good = presets.dumps(presets.load("eagle-2018").with_meta(name="uploaded", group="group-8"))
    upload.set_input_files(
        {
            "name": "uploaded.toml",
            "mimeType": "text/plain",
            "buffer": good.replace("tau = 0.035", "tau = 0.06").encode(),
        }
    )
    wait_for(lambda: tab.session.loaded.meta.name == "uploaded", 15.0)
    assert tab.session.values()["motor.tau"] == 0.06


def test_two_tabs_tune_independently_and_hear_of_pushes(app, browser, first):
    p1, t1 = first["page"], first["tab"]
    p1.get_by_role("tab", name="Tune", exact=True).click()
    known = {id(t) for t in app.shared.each_tab()}
    p2 = open_app(browser, app.url)
    t2 = _tab_of(app, known)
    type_value(p1, _uuid(t1.tuning.typed["control.R[2]"]), "31.6")
    wait_for(lambda: t1.session.values()["control.R[2]"] == 31.6, 10.0)
    assert t2.session.values()["control.R[2]"] == 8.0
    k2 = f"{t2.session.design.K[2, 2]:.4g}"
    p2.get_by_text(k2, exact=True).filter(visible=True).first.wait_for(timeout=10_000)
    # A push from tab 1 is announced in tab 2.
    v1 = t1.panels["Vehicle"]
    wait_for(lambda: v1.vehicle() == "sim-1", 20.0)
    # A design on other parameters (tau = 0.06 s) is not the vehicle's own model: refused.
    assert t1.session.set("motor.tau", 0.06).ok  # the session directly: the field may be folded away
    r = app.shared.link.client.push("sim-1", v1.gainset(), timeout=3.0)
    assert r.status == "rejected" and r.code == "model", r
    assert t1.session.set("motor.tau", 0.035).ok
    r = app.shared.link.client.push("sim-1", v1.gainset(), timeout=3.0)
    assert r.status == "applied", r
    p2.get_by_text("sim-1: new active gains").filter(visible=True).first.wait_for(timeout=10_000)
    p2.close()
