"""The vehicle's own model on the page, in real headless Chromium against the app's embedded sim-1:
a student who changes an inertia is told
before the push that the vehicle will refuse it (`model`), updates the vehicle's model explicitly
(a confirmation listing the change, refused while armed), and then the push is applied; a model
update made with the CLI (`eagle-tuner vehicles --set-model`) shows up on the page.

As the gap was found: Ixx changed on the Tune tab, the push dialog said "passes every check", and
the vehicle answered `rejected (model)`.
"""

from __future__ import annotations

import pytest
from browser_helpers import chromium_context, field_input, have_chromium, open_app, type_value, wait_for
from link_helpers import embedded_app, run_cli

from eagle_tuner.app import model_check
from eagle_tuner.app._viser_private import element_id
from eagle_tuner.core import presets

pytestmark = [
    pytest.mark.browser,
    pytest.mark.timeout(420),
    pytest.mark.skipif(not have_chromium(), reason="needs /usr/bin/chromium (CI installs it)"),
]

UPDATE = "Update the vehicle's model to this tab's parameters…"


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


def _text(page, text: str, timeout_s: float = 10.0) -> None:
    page.get_by_text(text, exact=False).filter(visible=True).first.wait_for(timeout=timeout_s * 1000)


def _set_armed(page, app, armed: bool) -> None:
    node, feed = app.shared.link.node, app.shared.link.feed("sim-1")
    page.get_by_role("button", name="Arm" if armed else "Disarm", exact=True).click()
    wait_for(lambda: node.airframe.armed == armed, 10.0)
    wait_for(lambda: (tm := feed.latest()) is not None and tm.armed == armed, 10.0)


def _type_param(page, tab, key: str, value: str) -> None:
    """Type a parameter on the Tune tab, opening its folder first if it is collapsed."""
    _to(page, "Tune")
    uuid = element_id(tab.tuning.typed[key])
    box = field_input(page, uuid)
    if not box.is_visible():
        page.get_by_text("Airframe", exact=True).first.click()
        box.wait_for(state="visible", timeout=10_000)
    type_value(page, uuid, value)
    wait_for(lambda: tab.session.values()[key] == pytest.approx(float(value)), 10.0)


def _dialog(page):
    return page.get_by_role("dialog").last


def test_changed_inertia_warns_model_then_update_then_push_applied(app, page_tab):
    page, tab = page_tab
    node = app.shared.link.node
    vehicle = tab.panels["Vehicle"]
    _to(page, "Vehicle")
    if node.airframe.armed:
        _set_armed(page, app, False)
    model0, active0 = node.model.id, node.active_id
    # Tune: Ixx 0.0321 -> 0.035, as a fit or a student would.
    _type_param(page, tab, "airframe.Ixx", "0.035")
    mine = model_check.model_of_params(tab.session.design.params, tab.session.design.fs).id
    assert model0 == model_check.model_of_params(app.shared.preset.params, node.airframe.fs).id != mine
    _to(page, "Vehicle")
    # The push dialog warns ahead, naming the change against the vehicle's model (preset eagle-2018).
    gid = vehicle.gainset()["id"]
    page.get_by_role("button", name="Push current design…").click()
    dlg = _dialog(page)
    dlg.get_by_text("Checked here against those rules", exact=False).filter(visible=True).first.wait_for(
        timeout=10_000
    )
    # Before: "passes every check", and the vehicle then answered `rejected (model)`.
    assert "passes every check" not in dlg.inner_text()
    dlg.get_by_text("sim-1 will refuse this set", exact=False).filter(visible=True).first.wait_for(
        timeout=10_000
    )
    dlg.get_by_text("expected rejected", exact=False).filter(visible=True).first.wait_for(timeout=10_000)
    dlg.get_by_text("airframe.Ixx", exact=False).filter(visible=True).first.wait_for(timeout=10_000)
    dlg.get_by_text("0.0321", exact=False).filter(visible=True).first.wait_for(timeout=10_000)
    assert node.model.id == model0 and node.active_id == active0  # nothing sent yet
    dlg.get_by_role("button", name="Cancel").click()
    # The status line says it too, with the vehicle's model id and this tab's.
    _text(page, "this tab's design is refused", 15.0)
    _text(page, mine)
    # The action the dialog offers: a confirmation listing the change, then the vehicle's set_model.
    page.get_by_role("button", name="Push current design…").click()
    dlg = _dialog(page)
    dlg.get_by_role("button", name=UPDATE).click()
    dlg = _dialog(page)
    dlg.get_by_text("Update sim-1's model?", exact=False).filter(visible=True).first.wait_for(timeout=10_000)
    dlg.get_by_text("airframe.Ixx", exact=False).filter(visible=True).first.wait_for(timeout=10_000)
    assert node.model.id == model0  # still nothing before the confirmation
    dlg.get_by_role("button", name=f"Update sim-1's model to {mine}").click()
    wait_for(lambda: node.model.id == mine, 10.0)
    _text(page, "sim-1: model updated")
    # The app's audit log names this tab as the one that changed the vehicle's model.
    rec = app.shared.link.client.audit.recent(vehicle="sim-1", action="set_model")[-1]
    assert rec.result == "ok" and rec.source == f"tab:{vehicle.ctx.client_id}", rec
    entry = node.model_log[-1]
    assert entry["old_id"] == model0 and entry["new_id"] == mine and "airframe.Ixx" in entry["source"]
    # In the push history as a model update by this tab; the status line matches again.
    table = vehicle.history.table
    wait_for(lambda: "model update" in table.content and mine in table.content, 10.0)
    row = next(r for r in table.content.splitlines() if "model update" in r)
    assert f"{vehicle.tab_label()} (this tab)" in row and model0 in row, row
    _text(page, "= this tab's parameters", 15.0)
    # Now the tab's design passes the pre-check and the vehicle applies it.
    page.get_by_role("button", name="Push current design…").click()
    dlg = _dialog(page)
    dlg.get_by_text("passes every check", exact=False).filter(visible=True).first.wait_for(timeout=10_000)
    assert "will refuse this set" not in dlg.inner_text()
    dlg.get_by_role("button", name=f"Push {gid} to sim-1").click()
    wait_for(lambda: node.active_id == gid, 10.0)
    _text(page, "sim-1: applied")


def test_model_update_refused_while_armed_with_the_reason(app, page_tab):
    page, tab = page_tab
    node = app.shared.link.node
    _to(page, "Vehicle")
    # A tab whose parameters differ from the vehicle's model, so there is something to update.
    _type_param(page, tab, "airframe.Iyy", "0.036")
    _to(page, "Vehicle")
    _set_armed(page, app, True)
    before, updates = node.model.id, node.stats["model_updates"]
    page.get_by_role("button", name=UPDATE).first.click()
    _text(page, "sim-1: model update refused")
    _text(page, "the vehicle is armed, and its model changes only on the ground")
    assert node.model.id == before and node.stats["model_updates"] == updates  # nothing changed
    assert page.get_by_text("Update sim-1's model?").count() == 0  # no confirmation offered
    _set_armed(page, app, False)


def test_cli_set_model_against_the_embedded_vehicle_shows_on_the_page(app, page_tab, tmp_path):
    page, tab = page_tab
    node = app.shared.link.node
    vehicle = tab.panels["Vehicle"]
    _to(page, "Vehicle")
    if node.airframe.armed:
        _set_armed(page, app, False)
    # A fitted preset saved in the app's store (as `fit --save` would), pushed to sim-1 by the CLI.
    base = presets.load("eagle-2018")
    fitted = base.with_meta(name="ixx-fit", group="lab")
    fitted = type(fitted)(
        meta=fitted.meta,
        params=base.params.replace("airframe.Ixx", 0.0333),
        control=base.control,
        observer=base.observer,
    )
    path = app.shared.store.save(fitted)
    expected = model_check.model_of_params(fitted.params, node.airframe.fs).id
    before = node.model.id
    assert expected != before
    r = run_cli(
        "vehicles",
        "--vehicle",
        "sim-1",
        "--set-model",
        str(path),
        "--connect",
        app.shared.link.sim_endpoint,
        "--wait",
        "10",
    )
    assert r.returncode == 0, r.stdout + r.stderr
    assert expected in r.stdout and before in r.stdout, r.stdout
    assert node.model.id == expected
    # The page: the status line shows the vehicle's new model and its source, not this tab's.
    _text(page, expected, 15.0)
    _text(page, "preset lab/ixx-fit", 10.0)
    _text(page, "this tab's design is refused", 10.0)
    # The push history: a model update by someone else.
    table = vehicle.history.table
    wait_for(lambda: expected in table.content, 10.0)
    row = next(r for r in table.content.splitlines() if expected in r and "model update" in r)
    assert "elsewhere" in row and "lab/ixx-fit" in row, row
    # The push dialog names the parameters behind the vehicle's model (the store's preset).
    page.get_by_role("button", name="Push current design…").click()
    dlg = _dialog(page)
    dlg.get_by_text("preset lab/ixx-fit", exact=False).filter(visible=True).first.wait_for(timeout=10_000)
    dlg.get_by_text("0.0333", exact=False).filter(visible=True).first.wait_for(timeout=10_000)
    dlg.get_by_role("button", name="Cancel").click()


def _setup_stale(page, app, tab, ixx: str):
    node, hub = app.shared.link.node, app.shared.link
    vehicle = tab.panels["Vehicle"]
    _to(page, "Vehicle")
    if node.airframe.armed:
        _set_armed(page, app, False)
    before = dict(hub.active_gains("sim-1", refresh=True))
    _type_param(page, tab, "airframe.Ixx", ixx)
    d = tab.session.design
    mine = model_check.model_of_params(d.params, d.fs).id
    hub.set_model("sim-1", d.params.as_dict(), source="test: the tab's parameters", new_id=mine, by="test")
    assert node.model.id == mine
    r = hub.push("sim-1", vehicle.gainset(), by="test")
    assert r.status == "applied", r
    good = hub.last_known_good("sim-1")
    assert good["id"] == before["id"] and model_check.set_model_id(good) != node.model.id
    _to(page, "Vehicle")
    return good, model_check.set_model_id(good)


def test_revert_after_a_model_change_offers_the_redesign_and_it_is_applied(app, page_tab):
    page, tab = page_tab
    node = app.shared.link.node
    good, good_model = _setup_stale(page, app, tab, "0.0345")
    good_ixx = good["provenance"]["params"]["airframe"]["Ixx"]
    page.get_by_role("button", name="Revert to last known good").click()
    dlg = _dialog(page)
    dlg.get_by_text("Two ways out", exact=False).filter(visible=True).first.wait_for(timeout=10_000)
    text = dlg.inner_text()
    # As found: "no parameter differs" (the tab against the vehicle, both 0.0345), "the nonlinear
    # preview has not run yet (the simulator is warming up)" long after warm-up, and a Revert
    # button whose click the vehicle refused `model` with nothing said about what to do.
    assert "no parameter differs" not in text and "warming up" not in text, text
    assert "sim-1 will refuse this set" in text and "airframe.Ixx" in text, text
    assert f"{good_ixx:.6g}" in text and "0.0345" in text, text  # the set's value and the model's
    assert "The nonlinear preview of this set on this tab's parameters" in text, text
    assert dlg.get_by_role("button", name=f"Revert sim-1 to {good['id']}").count() == 0
    assert dlg.get_by_role("button", name=f"Restore sim-1's model {good_model}, then revert").count() == 1
    dlg.get_by_role("button", name="Redesign these weights on sim-1's model…").click()
    # The weights of the good set on the vehicle's model, in the Tune tab, then its push dialog.
    wait_for(lambda: list(tab.session.design.control.weights.Q) == good["provenance"]["Q"], 10.0)
    assert tab.session.design.params.airframe.Ixx == pytest.approx(0.0345)
    gid = tab.panels["Vehicle"].gainset()["id"]
    dlg = _dialog(page)
    dlg.get_by_text("passes every check", exact=False).filter(visible=True).first.wait_for(timeout=10_000)
    dlg.get_by_role("button", name=f"Push {gid} to sim-1").click()
    wait_for(lambda: node.active_id == gid, 10.0)
    assert model_check.set_model_id(app.shared.link.active_gains("sim-1", refresh=True)) == node.model.id


def test_revert_after_a_model_change_can_restore_the_old_model_first(app, page_tab):
    page, tab = page_tab
    node = app.shared.link.node
    good, good_model = _setup_stale(page, app, tab, "0.0333")
    page.get_by_role("button", name="Revert to last known good").click()
    dlg = _dialog(page)
    dlg.get_by_role("button", name=f"Restore sim-1's model {good_model}, then revert").click()
    wait_for(lambda: node.model.id == good_model, 10.0)
    wait_for(lambda: node.active_id == good["id"], 10.0)
    _text(page, "sim-1: reverted")
    entry = node.model_log[-1]
    assert entry["new_id"] == good_model and f"the model of set {good['id']} (revert)" in entry["source"]
