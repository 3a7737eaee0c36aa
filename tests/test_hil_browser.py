"""The page and a hardware-in-the-loop vehicle, end to end in real headless Chromium: `eagle-tuner
hil` (the C flight controller in its own process, flying the simulated airframe, behind its serial
line) and the app connected to it. A design pushed from the page is applied by the C core (its
RESULT carries the id it computed over the bytes it received, printed by the bridge), its 238 Hz
telemetry is on the page's charts, a step on the vehicle is measured against the model's
prediction, and a revert from the page puts the old set back on the controller."""

from __future__ import annotations

import re
import shutil

import numpy as np
import pytest
from browser_helpers import (
    chromium_context,
    handle_id,
    have_chromium,
    open_app,
    type_value,
    uplot_state,
    wait_for,
)
from link_helpers import free_loopback_endpoint, spawn_cli

from eagle_tuner.app.server import AppOptions, start_app
from eagle_tuner.core import gainset, presets
from eagle_tuner.firmware import wire

pytestmark = [
    pytest.mark.browser,
    pytest.mark.timeout(600),
    pytest.mark.skipif(not have_chromium(), reason="needs /usr/bin/chromium (CI installs it)"),
    pytest.mark.skipif(shutil.which("cc") is None, reason="needs a C compiler (CI installs gcc)"),
]


def _uuid(h) -> str:
    return handle_id(h)


def _note(page, text: str, timeout_s: float = 15.0) -> None:
    page.get_by_text(text).filter(visible=True).first.wait_for(timeout=timeout_s * 1000)


def _computed_by_the_controller(gs: dict) -> str:
    """The id the C core must compute over the bytes the bridge sends for ``gs``."""
    own = gainset.VehicleModel.from_params(presets.load("eagle-2018").params, 238.0)
    return wire.wire_id(wire.gain_bytes(gainset.validate(gs, gainset.VehicleRules(model=own))))


def test_push_telemetry_step_and_revert_on_a_hardware_in_the_loop_vehicle(tmp_path, monkeypatch):
    ep = free_loopback_endpoint()
    monkeypatch.setenv("EAGLE_TUNER_CACHE", str(tmp_path / "cache"))
    with spawn_cli(
        "hil", "--name", "hil-1", "--listen", ep, "--no-noise", "--duration", "240", "--no-audit",
        ready="hil hil-1 (flight controller", timeout=120,
    ) as hil, start_app(
        presets.load("eagle-2018"),
        options=AppOptions(port=0, connect=(ep,), sim_vehicle=False, scene_fps=5.0, presets_root=str(tmp_path)),
    ) as app, chromium_context() as browser:  # fmt: skip
        assert app.wait_ready(120.0) and app.shared.warm_error is None
        page = open_app(browser, app.url, timeout_s=90.0)
        tab = wait_for(lambda: next(iter(app.shared.each_tab()), None), 15.0)
        page.get_by_role("tab", name="Vehicle", exact=True).click()
        vehicle = tab.panels["Vehicle"]
        wait_for(lambda: vehicle.vehicle() == "hil-1", 20.0)
        feed = app.shared.link.feed("hil-1")
        wait_for(lambda: feed.latest() is not None, 15.0)
        old = feed.latest().gains_id
        # The app's client knows what the vehicle flies before the push (its gains/active was put
        # before the app joined): what the page's revert will put back.
        client = app.shared.link.client
        wait_for(
            lambda: (a := client.active_gains("hil-1", timeout=2.0)) is not None and a["id"] == old, 60.0
        )

        # Push a new design from the page: applied by the C core, which computed the id of the bytes.
        page.get_by_role("tab", name="Tune", exact=True).click()
        type_value(page, _uuid(tab.tuning.typed["control.Q[0]"]), "300")
        wait_for(lambda: tab.session.values()["control.Q[0]"] == pytest.approx(300.0), 10.0)
        page.get_by_role("tab", name="Vehicle", exact=True).click()
        gs = vehicle.gainset()
        gid = gs["id"]
        assert gid != old
        page.get_by_role("button", name="Push current design…").click()
        _note(page, "Vehicle: hardware-in-the-loop, fs 238 Hz")  # what the confirmation says it is
        page.get_by_role("button", name=f"Push {gid} to hil-1").click()
        line = hil.wait_line(f"flight controller applied {gid}", 20.0)
        assert f"it computed {_computed_by_the_controller(gs)} over the bytes" in line, line
        wait_for(lambda: feed.latest().gains_id == gid, 10.0)  # the controller's own telemetry says so
        assert client.last_known_good("hil-1")["id"] == old
        page.get_by_text(f"active gains {gid} (= this tab)", exact=False).filter(visible=True).first.wait_for(
            timeout=15_000
        )

        # Its telemetry, at the controller's 238 Hz, on the page's chart.
        # (the page prints the rate it receives, which a loaded machine's scheduling bends; the
        # samples' own clock and seq below say the controller streams every one of its 238 a second)
        status = page.get_by_text(re.compile(r"telemetry \d+ Hz, \d+ received")).filter(visible=True).first
        status.wait_for(timeout=15_000)
        chart = vehicle.plots.attitude
        st = wait_for(lambda: (s := uplot_state(page, _uuid(chart))) is not None and s["n"] > 100 and s, 15.0)
        assert st["xmin"] < -1.0 <= 0.0 <= st["xmax"]  # seconds of history up to now
        h = feed.snapshot()[-400:]  # what the chart draws from: every sample, 1/238 s apart
        seq = np.array([tm.seq for tm in h])
        assert np.median(np.diff([tm.t for tm in h])) == pytest.approx(1 / 238.0, abs=1e-9)
        assert np.mean(np.diff(seq) == 1) > 0.95, np.diff(seq)

        # A step on the vehicle, measured against the model's prediction.
        page.get_by_role("button", name="Arm", exact=True).click()
        # (generous waits: on a loaded 2-core machine a click, a Zenoh get and the serial line each
        # take their turn behind Chromium's software rendering)
        armed_at = wait_for(lambda: (tm := feed.latest()) is not None and tm.armed and tm.seq, 30.0)
        wait_for(lambda: feed.latest().seq > armed_at + 300, 20.0)  # 1.3 s of flight: settled
        s = vehicle.step
        type_value(page, _uuid(s.size), "10")
        type_value(page, _uuid(s.duration), "1.5")
        wait_for(lambda: float(s.size.value) == 10.0 and float(s.duration.value) == 1.5, 10.0)
        page.get_by_role("button", name="Step on the vehicle", exact=True).click()
        _note(page, "step on hil-1 done", 60.0)
        page.get_by_text("measured on hil-1", exact=False).filter(visible=True).first.wait_for(timeout=10_000)
        r = s.result
        assert r is not None and r.predicted is not None, r and r.notes
        assert r.measured.rise_s is not None and r.predicted.rise_s is not None
        assert abs(r.measured.rise_s - r.predicted.rise_s) < 0.5 * r.predicted.rise_s, (
            r.measured,
            r.predicted,
        )
        assert 8.0 < float(np.max(r.measured_deg) - r.measured_deg[0]) < 13.0
        st = wait_for(
            lambda: (x := uplot_state(page, _uuid(s.chart))) is not None and x["n"] > 100 and x, 10.0
        )
        assert st["xmin"] < 0.0 < st["xmax"]

        # Revert from the page: the controller flies the old set again.
        page.get_by_role("button", name="Disarm", exact=True).click()
        wait_for(lambda: not feed.latest().armed, 30.0)
        page.get_by_role("button", name="Revert to last known good").click()
        confirm = page.get_by_role("button", name=f"Revert hil-1 to {old}")
        confirm.wait_for(timeout=60_000)
        confirm.click()
        hil.wait_line(f"flight controller applied {old}", 20.0)
        wait_for(lambda: feed.latest().gains_id == old, 10.0)
        page.close()
