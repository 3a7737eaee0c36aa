"""The auto-tune panel (eagle_tuner/app/panels/autotune.py) on a real viser server bound to 127.0.0.1,
built like every panel from a PanelContext (tests/conftest.py's panel_context) over a real session."""

import numpy as np
import pytest

viser = pytest.importorskip("viser")

from eagle_tuner.app.panels.autotune import AutotunePanel  # noqa: E402
from eagle_tuner.app.session import TuningSession  # noqa: E402
from eagle_tuner.core import presets  # noqa: E402


@pytest.fixture()
def server():
    s = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    yield s
    s.stop()


def test_panel_runs_a_search_previews_applies_and_saves(server, panel_context):
    session = TuningSession(presets.load("eagle-2018"))
    ctx = panel_context(server, session)
    panel = AutotunePanel(ctx)
    panel.max_time.value = 60.0  # a budget: the search stops as soon as the spec is met
    assert panel.stop_button.disabled and panel.apply_button.disabled
    assert panel.start()
    assert not panel.start()  # a second Start while running is ignored
    assert panel.wait(90.0)
    r = panel.result
    assert r is not None and r.met and panel.progress.value == 100.0
    assert "spec met" in panel.status.content and "| roll | rise |" in panel.table.content
    t, roll, roll_ref, yaw, yaw_ref = panel.plot.data
    assert t.size > 200 and roll_ref[-1] == pytest.approx(10.0) and abs(roll[-1] - 10.0) < 0.5
    assert not panel.apply_button.disabled and panel.stop_button.disabled and not panel.start_button.disabled
    # Apply: the tab's session flies the tuned weights, still "modified from" the loaded file.
    assert panel.apply()
    assert np.array_equal(session.current.control.weights.Q, r.weights.Q)
    assert np.array_equal(session.current.control.weights.R, r.weights.R)
    assert session.loaded.meta.name == "eagle-2018" and session.modified()
    panel.name.value = "panel-tuned"
    path = panel.save()
    assert (
        path is not None
        and ctx.store.load("eagle/panel-tuned").control.weights.Q.tolist() == r.weights.Q.tolist()
    )


def test_stop_button_ends_the_search_with_the_best_so_far(server, wait_for, panel_context):
    panel = AutotunePanel(panel_context(server, TuningSession(presets.load("eagle-2018"))))
    panel.rise_rp.value = 0.03  # unreachable: only Stop ends it before the budget
    panel.max_time.value = 60.0
    assert panel.start()
    # The search has reported progress (what the page shows) before Stop is pressed.
    wait_for(lambda: "iteration" in panel.status.content, 20.0)
    panel.stop()
    assert panel.wait(10.0)
    assert panel.result.reason == "stopped" and not panel.result.met
    assert "NOT met" in panel.status.content and "(stopped)" in panel.status.content


def test_bad_input_shows_an_error_and_changes_nothing(server, panel_context):
    panel = AutotunePanel(panel_context(server, TuningSession(presets.load("eagle-2018"))))
    panel.step.value = 0.0  # viser clamps to min on the client; Python may still set it
    assert not panel.start()
    assert panel.error and "step_deg" in panel.error and "cannot start" in panel.status.content
    assert panel.result is None and not panel.apply()


def test_a_headless_browser_click_starts_it_and_sees_progress(
    server, viser_socket, wait_for, handle_id, panel_context
):
    """viser's websocket protocol from Python: Start clicked as a browser does; updates reach it."""
    session = TuningSession(presets.load("eagle-2018"))
    built = []

    def on_connect(client):
        built.append(AutotunePanel(panel_context(client, session)))

    server.on_client_connect(on_connect)
    sock = viser_socket(server.get_port())
    try:
        wait_for(lambda: built, 10.0)
        panel = built[0]
        panel.max_time.value = 60.0
        start_uuid = handle_id(panel.start_button)
        wait_for(lambda: any(m.get("uuid") == start_uuid for m in sock.of_type("GuiButtonMessage")), 5.0)
        sock.set_value(start_uuid, True)
        wait_for(lambda: panel.result is not None, 90.0)
        assert panel.result.met
        bar = handle_id(panel.progress)
        wait_for(lambda: [u["value"] for u in sock.updates_of(bar) if "value" in u][-1:] == [100.0], 5.0)
        status = handle_id(panel.status)
        wait_for(lambda: any("spec met" in str(u.get("_markdown", "")) for u in sock.updates_of(status)), 5.0)
        plot = handle_id(panel.plot)
        assert sock.updates_of(plot)  # the preview's data reached the browser
    finally:
        for p in built:
            p.close()


def test_a_spec_the_vehicle_cannot_meet_says_why_on_the_panel(server, panel_context):
    panel = AutotunePanel(panel_context(server, TuningSession(presets.load("eagle-2018"))))
    assert "pycma" not in panel.method.options  # its import would hold every tab for seconds
    panel.rise_y.value = 0.12  # yaw cannot rise that fast at its u_max (0.143 s at full input)
    panel.max_time.value = 120.0
    assert panel.start()
    assert panel.wait(150.0)
    r = panel.result
    assert r is not None and not r.met and r.reason == "stagnated"
    assert "(stagnated)" in panel.status.content and "NOT met" in panel.status.content
    table = panel.table.content
    assert "| alone | together |" in table and "**Why not met:** yaw rise" in table
    assert "yaw rise needs more u_max" in table
