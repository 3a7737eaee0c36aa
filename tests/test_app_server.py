"""The real viser server of the app, driven through its websocket like a browser (no Chromium)."""

from __future__ import annotations

import math
import urllib.request

import numpy as np
import pytest
from browser_helpers import CallbackWatch, ViserSocket, assert_paced, handle_id, wait_for

from eagle_tuner.app.server import AppOptions, start_app
from eagle_tuner.core import presets

pytestmark = pytest.mark.timeout(90)


@pytest.fixture(scope="module")
def app(tmp_path_factory):
    handle = start_app(
        presets.load("eagle-2018"),
        options=AppOptions(
            port=0, sim_vehicle=False, connect=(), presets_root=str(tmp_path_factory.mktemp("presets"))
        ),
    )
    try:
        yield handle
    finally:
        handle.stop()


@pytest.fixture
def sock(app):
    before = set(app.shared.tabs)
    s = ViserSocket(app.port)
    try:
        cid = wait_for(lambda: (set(app.shared.tabs) - before) or None, 10.0).pop()
        s.tab = app.shared.tabs[cid]
        yield s
    finally:
        s.close()


@pytest.fixture
def callbacks(app):
    """Counts the callbacks viser has yet to run (browser_helpers.CallbackWatch): made before a
    burst is sent, `callbacks.drain()` returns once every callback of the burst has run."""
    watch = CallbackWatch(app.server)
    try:
        yield watch
    finally:
        watch.close()


def _uuid(handle) -> str:
    return handle_id(handle)  # viser's id, read through the app's fence around its internals


def _contents(sock, handle) -> list[str]:
    # Markdown travels as its rendered source in the "_markdown" property, HTML as "content".
    return [
        u.get("_markdown", u.get("content"))
        for u in sock.updates_of(_uuid(handle))
        if "_markdown" in u or "content" in u
    ]


def test_the_page_is_served_on_loopback(app):
    assert app.shared.options.host == "127.0.0.1"
    html = urllib.request.urlopen(f"http://127.0.0.1:{app.port}/", timeout=5).read().decode()
    assert "<html" in html.lower()


def test_a_weight_update_from_the_socket_redesigns_and_reaches_the_client(app, sock):
    tab = sock.tab
    slider = tab.tuning.handles["control.Q[0]"]
    K_before = tab.session.design.K[0, 0]
    sock.set_value(_uuid(slider), 3.0)  # log10: Q roll = 1000
    wait_for(lambda: tab.session.values()["control.Q[0]"] == pytest.approx(1000.0), 10.0)
    assert tab.session.values()["control.Q[1]"] == pytest.approx(1000.0)  # linked by default
    K_after = tab.session.design.K[0, 0]
    assert K_after > K_before
    # The K table the browser receives carries the new gain, and the pitch slider moved too.
    expected = f"{K_after:.4g}"
    wait_for(lambda: any(expected in c for c in _contents(sock, tab.tuning.gains)), 10.0)
    twin = tab.tuning.handles["control.Q[1]"]
    wait_for(lambda: any(u.get("value") == pytest.approx(3.0) for u in sock.updates_of(_uuid(twin))), 10.0)


def test_a_fast_burst_on_one_slider_ends_on_its_last_value(app, sock, callbacks):
    """viser runs a client's callbacks on a pool in any order; the session must still end where the
    user left the control (the tab reads the handle's value under its lock)."""
    tab = sock.tab
    slider = _uuid(tab.tuning.handles["control.Q[5]"])
    values = [-1.0 + 0.03 * i for i in range(60)]
    for v in values:
        sock.set_value(slider, v)
    want = 10 ** values[-1]
    wait_for(lambda: tab.session.values()["control.Q[5]"] == pytest.approx(want), 10.0)
    callbacks.drain()  # every callback of the burst has run, the stragglers too
    assert callbacks.submitted >= len(values)
    assert tab.session.values()["control.Q[5]"] == pytest.approx(want)
    np.testing.assert_array_equal(tab.session.design.K, tab.session.snapshot()[0].design().K)


def test_details_follow_the_newest_edit_only(app, sock, monkeypatch, callbacks):
    """K goes out at once; the metrics and the pole chart once a burst pauses, for its last design."""
    from eagle_tuner.app import render
    from eagle_tuner.app import tab as tab_module

    # A longer pause than the page's 60 ms, so that a loaded machine cannot split the burst.
    monkeypatch.setattr(tab_module, "DETAILS_DELAY_S", 2.0)
    tab = sock.tab
    slider = _uuid(tab.tuning.handles["control.R[2]"])
    # The new tab's own renders (its build, and warm-up's, which starts the live simulation) and
    # their details (timers of the old 60 ms) are on the socket before counting.
    assert app.wait_ready(60.0) and app.shared.warm_error is None, app.shared.warm_error
    wait_for(lambda: tab.live is not None, 20.0)
    wait_for(lambda: tab._details_timer is not None and not tab._details_timer.is_alive(), 10.0)
    sock.barrier(tab.client)
    gains0, poles0 = len(_contents(sock, tab.tuning.gains)), len(_contents(sock, tab.tuning.poles))
    values = [0.1 + 0.02 * i for i in range(12)]
    for v in values:  # back to back
        sock.set_value(slider, v)
    wait_for(lambda: tab.session.values()["control.R[2]"] == pytest.approx(10 ** values[-1]), 10.0)
    final = tab.session.design
    k_text = render.gains_html(final)
    wait_for(lambda: k_text in _contents(sock, tab.tuning.gains)[gains0:], 10.0)
    assert len(_contents(sock, tab.tuning.poles)) == poles0  # K is on the page before any detail
    final_svg = render.poles_svg(final.poles, final.observer_poles)
    wait_for(lambda: any(final_svg in c for c in _contents(sock, tab.tuning.poles)), 10.0)
    # Every edit of the burst applied (each cancelled the details timer before it), the last
    # timer done, and all the tab queued meanwhile received: no later details can come.
    callbacks.drain()
    wait_for(lambda: not tab._details_timer.is_alive(), 10.0)
    sock.barrier(tab.client)
    poles = _contents(sock, tab.tuning.poles)[poles0:]
    assert poles == [poles[-1]] and final_svg in poles[-1]  # the details once, for the last design


def test_an_invalid_value_is_refused_at_the_field_and_the_design_stays(app, sock):
    tab = sock.tab
    design = tab.session.design
    tau = tab.tuning.handles["motor.tau"]
    sock.set_value(_uuid(tau), -0.5)
    wait_for(
        lambda: any("motor.tau" in c and "Refused" in c for c in _contents(sock, tab.tuning.status)), 10.0
    )
    assert tab.session.design is design
    assert tab.session.values()["motor.tau"] == 0.035
    # The field is put back to the last valid value, and a notification says why.
    wait_for(lambda: any(u.get("value") == 0.035 for u in sock.updates_of(_uuid(tau))), 10.0)
    notes = sock.of_type("NotificationShowMessage")
    assert any("motor.tau" in n["props"]["body"] for n in notes)


def test_garbage_from_the_socket_does_not_break_the_tab(app, sock):
    tab = sock.tab
    mass = tab.tuning.handles["airframe.mass"]
    for bad in ("heavy", None, [1, 2], 1e308 * 10):
        sock.set_value(_uuid(mass), bad)
    sock.set_value(_uuid(mass), 1.9)
    wait_for(lambda: tab.session.values()["airframe.mass"] == 1.9, 10.0)
    assert math.isfinite(tab.session.design.spectral_radius)


def test_each_tab_has_its_own_session(app, sock):
    other = ViserSocket(app.port)
    try:
        known = {id(sock.tab)}
        tab2 = wait_for(lambda: next((t for t in app.shared.each_tab() if id(t) not in known), None), 10.0)
        sock.set_value(_uuid(sock.tab.tuning.handles["control.R[2]"]), 1.5)
        wait_for(lambda: sock.tab.session.values()["control.R[2]"] == pytest.approx(10**1.5), 10.0)
        assert tab2.session.values()["control.R[2]"] == 8.0
    finally:
        other.close()
    wait_for(lambda: tab2.closed, 10.0)  # a closed tab stops its threads


def test_the_live_simulation_follows_the_reference_slider(app, sock):
    assert app.wait_ready(60.0), app.shared.warm_error
    assert app.shared.warm_error is None
    tab = sock.tab
    wait_for(lambda: tab.live is not None and tab.live.latest is not None, 20.0)
    fly = tab.panels["Fly"]
    sock.set_value(_uuid(fly.sliders[0]), 10.0)  # roll 10 degrees
    from eagle_tuner.core import quaternion as quat

    def roll():
        return math.degrees(quat.to_rpy(tab.live.latest.q)[0])

    wait_for(lambda: abs(roll() - 10.0) < 2.0, 10.0)
    # Paced by the clock at 238 Hz: neither free-running nor stalled (bounds a busy machine cannot
    # break: a rate measured over a window once failed with other test runs beside it).
    assert tab.live.clock.period == pytest.approx(1 / 238.0)
    assert_paced(lambda: tab.live.steps, 238.0)
    # Kick: the live vehicle is knocked off the reference and comes back.
    sock.set_value(_uuid(fly.actions), "Kick")
    wait_for(lambda: abs(roll() - 10.0) > 3.0, 5.0, interval=0.005)
    wait_for(lambda: abs(roll() - 10.0) < 2.0, 10.0)
    # The scene's quadcopter is posed from the simulation.
    frames = [m for m in sock.of_type("SetOrientationMessage") if m.get("name") == "/quad"]
    assert frames and np.linalg.norm(frames[-1]["wxyz"]) == pytest.approx(1.0, abs=1e-6)


def test_a_fast_burst_on_the_reference_slider_ends_on_its_last_value(app, sock, callbacks):
    from eagle_tuner.core import quaternion as quat

    tab = sock.tab
    wait_for(lambda: tab.live is not None, 20.0)
    fly = tab.panels["Fly"]
    values = [-20.0 + 0.5 * i for i in range(60)]  # roll, degrees
    for v in values:
        sock.set_value(_uuid(fly.sliders[0]), v)
    want = quat.from_rpy(math.radians(values[-1]), 0.0, 0.0)
    wait_for(lambda: np.allclose(fly.q_ref, want), 10.0)
    callbacks.drain()  # every callback of the burst has run, the stragglers too
    assert callbacks.submitted >= len(values)
    np.testing.assert_allclose(fly.q_ref, want)
    np.testing.assert_allclose(fly.scene.ghost.wxyz, want, atol=1e-12)  # the ghost shows it too
    sock.set_value(_uuid(fly.sliders[0]), 0.0)


def test_the_gizmo_sets_the_reference_sliders(app, sock):
    tab = sock.tab
    fly = tab.panels["Fly"]
    from eagle_tuner.core import quaternion as quat

    q = quat.from_rpy(np.radians(12.0), np.radians(-8.0), 0.0)
    # The browser echoes the owner stamped on the gizmo it received (this tab's scene scope).
    gizmo = wait_for(
        lambda: next(
            (m for m in sock.of_type("TransformControlsMessage") if m["name"] == "/ref_gizmo"), None
        ),
        10.0,
    )
    sock.send(
        {
            "type": "TransformControlsUpdateMessage",
            "name": "/ref_gizmo",
            "wxyz": tuple(float(x) for x in q),
            "position": (0.0, 0.0, 0.6),
            "owner": gizmo.get("owner", ""),
        }
    )
    wait_for(lambda: abs(fly.sliders[0].value - 12.0) < 0.6 and abs(fly.sliders[1].value + 8.0) < 0.6, 10.0)
    np.testing.assert_allclose(fly.q_ref, q, atol=1e-9)


# -- with the embedded simulated vehicle ------------------------------------------------------


@pytest.fixture(scope="module")
def vapp(tmp_path_factory):
    handle = start_app(presets.load("eagle-2018"), options=AppOptions(port=0, connect=(), scene_fps=10.0))
    try:
        assert handle.wait_ready(60.0) and handle.shared.link is not None, handle.shared.warm_error
        yield handle
    finally:
        handle.stop()


def _click(sock, handle, value=True):
    sock.set_value(_uuid(handle), value)


def _confirm_push(sock, tab, n_before: int, gid: str) -> None:
    """Press the confirmation's "Push <id> to sim-1" button, found in what the page received."""
    label = f"Push {gid} to sim-1"
    msg = wait_for(
        lambda: next(
            (m for m in sock.of_type("GuiButtonMessage")[n_before:] if m["props"]["label"] == label), None
        ),
        10.0,
    )
    sock.set_value(msg["uuid"], True)


def _notes(sock) -> list[str]:
    return [f"{n['props']['title']}: {n['props']['body']}" for n in sock.of_type("NotificationShowMessage")]


def test_push_reject_apply_revert_and_record_on_the_simulated_vehicle(vapp):
    import io

    from mcap.reader import make_reader

    before = set(vapp.shared.tabs)
    sock = ViserSocket(vapp.port)
    try:
        tab = vapp.shared.tabs[wait_for(lambda: (set(vapp.shared.tabs) - before) or None, 10.0).pop()]
        panel = tab.panels["Vehicle"]
        wait_for(lambda: panel.vehicle() == "sim-1", 20.0)
        node = vapp.shared.link.node
        first_id = node.active_id
        # Armed, a new set is refused with the protocol's code, and nothing changes on the vehicle.
        _click(sock, panel.arming, "Arm")
        wait_for(lambda: node.airframe.armed, 10.0)
        sock.set_value(_uuid(tab.tuning.handles["control.Q[2]"]), 1.5)
        wait_for(lambda: tab.session.values()["control.Q[2]"] == pytest.approx(10**1.5), 10.0)
        gid = panel.gainset()["id"]
        assert gid != first_id
        n = len(sock.of_type("GuiButtonMessage"))
        _click(sock, panel.push)
        _confirm_push(sock, tab, n, gid)
        wait_for(lambda: any("rejected (armed)" in x for x in _notes(sock)), 10.0)
        assert node.active_id == first_id
        # Disarmed, the same push is applied and the telemetry reports the new id.
        _click(sock, panel.arming, "Disarm")
        wait_for(lambda: not node.airframe.armed, 10.0)
        n = len(sock.of_type("GuiButtonMessage"))
        _click(sock, panel.push)
        _confirm_push(sock, tab, n, gid)
        wait_for(lambda: any("sim-1: applied" in x for x in _notes(sock)), 10.0)
        assert node.active_id == gid
        feed = vapp.shared.link.feed("sim-1")
        wait_for(lambda: feed.latest() is not None and feed.latest().gains_id == gid, 10.0)
        # Revert asks first (issue 12 item 14), then puts the last known good set back.
        n = len(sock.of_type("GuiButtonMessage"))
        _click(sock, panel.revert)
        label = f"Revert sim-1 to {first_id}"
        msg = wait_for(
            lambda: next(
                (m for m in sock.of_type("GuiButtonMessage")[n:] if m["props"]["label"] == label), None
            ),
            10.0,
        )
        assert node.active_id == gid  # nothing happened before the confirmation
        sock.set_value(msg["uuid"], True)
        wait_for(lambda: node.active_id == first_id, 10.0)
        # Record about half a second of telemetry and download it as MCAP.
        _click(sock, panel.record, "Start")
        wait_for(lambda: panel.recording(), 10.0)
        # about half a second of it (telemetry at 238 Hz): counted, not slept, so a slow machine
        # still records that much
        wait_for(lambda: panel._recording is not None and panel._recording.recorder.messages >= 120, 20.0)
        _click(sock, panel.record, "Stop + download")
        start = wait_for(lambda: next(iter(sock.of_type("FileTransferStartDownload")), None), 10.0)
        assert start["filename"].startswith("eagle-sim-1-") and start["filename"].endswith(".mcap")
        parts = wait_for(
            lambda: (
                (
                    p := [
                        m
                        for m in sock.of_type("FileTransferPart")
                        if m["transfer_uuid"] == start["transfer_uuid"]
                    ]
                )
                and len(p) == start["part_count"]
                and p
            ),
            10.0,
        )
        data = b"".join(bytes(p["content"]) for p in sorted(parts, key=lambda p: p["part_index"]))
        topics = [ch.topic for _, ch, _ in make_reader(io.BytesIO(data)).iter_messages()]
        assert topics.count("eagle/sim-1/telemetry") > 50  # ~140 at 238 Hz
        assert "eagle/sim-1/gains/active" in topics
        # The newest recording stays on disk for the Fit tab, with the same bytes.
        path = panel.last_recording
        assert open(path, "rb").read() == data
        fit = tab.panels["Fit"]
        assert fit.start()  # "Fit latest recording" fits that file
        assert fit.wait(30.0)
        # Disarmed half a second is no flight: the fit says so about exactly the recorded samples.
        n_tm = topics.count("eagle/sim-1/telemetry")
        assert fit.error is not None and f"in {n_tm} samples" in fit.error, fit.error
    finally:
        sock.close()


def test_the_auto_tune_tab_applies_its_result_to_the_tab(app, sock):
    tab = sock.tab
    panel = tab.panels["Auto-tune"]
    k_before = tab.session.design.K.copy()
    panel.max_time.value = 60.0
    assert panel.start() and panel.wait(90.0)
    assert panel.result is not None and panel.result.met
    assert panel.apply()
    wait_for(lambda: not np.allclose(tab.session.design.K, k_before) or None, 10.0)
    np.testing.assert_allclose(tab.session.design.K, panel.result.K, rtol=1e-9, atol=1e-12)
    assert "Fit" in tab.panels


def test_three_tabs_editing_at_once_stay_separate_and_consistent(app):
    """Three sockets fire bursts of edits concurrently; each tab ends on exactly the design of its own
    last values (the pool runs callbacks concurrently: the tab lock must serialise them)."""
    import threading

    socks, tabs = [], []
    try:
        for _ in range(3):
            known = {id(t) for t in app.shared.each_tab()}
            s = ViserSocket(app.port)
            socks.append(s)
            tabs.append(
                wait_for(
                    lambda known=known: next((t for t in app.shared.each_tab() if id(t) not in known), None),
                    10.0,
                )
            )
        plans = [
            ("control.Q[2]", [0.5 + 0.05 * i for i in range(25)]),
            ("control.R[0]", [0.2 + 0.05 * i for i in range(25)]),
            ("motor.tau", [0.02 + 0.001 * i for i in range(25)]),
        ]

        def burst(sock, tab, key, values):
            for v in values:
                sock.set_value(_uuid(tab.tuning.handles[key]), v)

        threads = [
            threading.Thread(target=burst, args=(s, t, k, vs)) for s, t, (k, vs) in zip(socks, tabs, plans)
        ]
        for th in threads:
            th.start()
        for th in threads:
            th.join()
        from eagle_tuner.app.fields import BY_KEY
        from eagle_tuner.app.panels.tuning import from_widget

        for tab, (key, vs) in zip(tabs, plans):
            want = from_widget(BY_KEY[key], vs[-1])
            wait_for(
                lambda tab=tab, key=key, want=want: tab.session.values()[key] == pytest.approx(want), 10.0
            )
            current, d, _ = tab.session.snapshot()
            np.testing.assert_array_equal(d.K, current.design().K)
            others = [k for k, _ in plans if k != key and not (key == "control.R[0]" and k == "control.R[1]")]
            base = presets.load("eagle-2018")
            for k in others:
                assert tab.session.values()[k] == base.get(k)  # untouched by the other tabs
    finally:
        for s in socks:
            s.close()


def test_a_separately_started_vehicle_is_listed_pushed_and_streams(tmp_path):
    """`eagle-tuner vehicle` in its own process, the app with --no-sim-vehicle connecting to it."""
    import signal
    import subprocess
    import sys

    from eagle_tuner.link import free_loopback_endpoint

    ep = free_loopback_endpoint()
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "eagle_tuner",
            "vehicle",
            "--name",
            "ext-1",
            "--listen",
            ep,
            "--duration",
            "60",
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    handle = None
    try:
        handle = start_app(
            presets.load("eagle-2018"),
            options=AppOptions(
                port=0, sim_vehicle=False, connect=(ep,), scene_fps=5.0, presets_root=str(tmp_path)
            ),
        )
        assert handle.wait_ready(60.0) and handle.shared.link is not None
        hub = handle.shared.link
        wait_for(lambda: "ext-1" in hub.vehicles(), 20.0)
        sock = ViserSocket(handle.port)
        try:
            tab = wait_for(lambda: next(iter(handle.shared.each_tab()), None), 10.0)
            panel = tab.panels["Vehicle"]
            wait_for(lambda: panel.vehicle() == "ext-1", 10.0)
            sock.set_value(_uuid(tab.tuning.handles["control.R[2]"]), 1.0)
            wait_for(lambda: tab.session.values()["control.R[2]"] == pytest.approx(10.0), 10.0)
            gid = panel.gainset()["id"]
            r = hub.client.push("ext-1", panel.gainset(), timeout=3.0)
            assert r.status == "applied" and r.id == gid
            feed = hub.feed("ext-1")
            wait_for(lambda: feed.latest() is not None and feed.latest().gains_id == gid, 10.0)
            wait_for(
                lambda: "ext-1" in tab.panels["Vehicle"].status.content and "online" in panel.status.content,
                10.0,
            )
        finally:
            sock.close()
    finally:
        if handle is not None:
            handle.stop()
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def test_margins_are_computed_on_request(app, sock):
    tab = sock.tab
    sock.set_value(_uuid(tab.tuning.margins_button), True)
    wait_for(
        lambda: any("gain margin" in c and "disk margin" in c for c in _contents(sock, tab.tuning.margins)),
        10.0,
    )
    sock.set_value(_uuid(tab.tuning.handles["control.R[2]"]), 1.2)  # a new design clears the old margins
    wait_for(lambda: tab.tuning.margins.content == "", 10.0)
