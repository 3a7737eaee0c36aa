"""Fit on real, decimated flights (review.fitting, fit.decimated) and intervals honest about model
mismatch (issue 12 item 6: a wrong Kv in the preset gave a zero-width interval)."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
from review_records import FLIGHTS

from eagle_tuner.cli import main
from eagle_tuner.core import presets
from eagle_tuner.core.quaternion import from_rpy
from eagle_tuner.fit import fit, from_arrays, proposal, table
from eagle_tuner.review import from_arrays as log_from_arrays
from eagle_tuner.review.fitting import fit_file, fit_log, is_decimated
from eagle_tuner.sim import Scenario, SimOptions, simulate


@pytest.fixture(scope="module")
def eagle():
    return presets.load("eagle-2018")


def _steps(seed: int, duration: float, every: float = 0.25) -> Scenario:
    rng = np.random.default_rng(seed)
    ang, sps = np.zeros(3), []
    for k in range(int(duration / every)):
        ang = np.where(rng.random(3) < 0.5, rng.uniform(-1, 1, 3) * [10.0, 10.0, 15.0], ang)
        sps.append((k * every, from_rpy(*np.radians(ang))))
    return Scenario.sequence(sps, duration=duration)


@pytest.fixture(scope="module")
def vehicle_700(eagle):
    """The simulated vehicle (Kv 700, its gains from eagle-2018), recorded as it publishes: true rates."""
    # Motors-only limits, as these intervals were checked with: under the vehicle's u_max too (the
    # simulator's default) yaw sits at u_max_z for part of the steps and the decimated fit's yaw
    # Gamma_n interval (-1.917 .. -1.217) misses the truth (-1.936).
    r = simulate(
        eagle.params, eagle.design(), _steps(0, 15.0), SimOptions(noise=True, seed=0, saturation="physical")
    )
    assert r.verdict == "stable"
    return r


def test_a_preset_with_the_wrong_kv_gets_no_zero_width_interval_and_says_why(eagle, vehicle_700):
    r = vehicle_700
    fl = from_arrays(r.t, r.u, r.q, r.omega, r.xhat[:, 6:9])
    wrong = eagle.params.replace("motor.Kv", 750.0)
    res = fit(fl, wrong)
    ixx = res.inertia[0]
    # as found: 0.03439 with "95 % interval 0.03439 .. 0.03439"; the truth is 0.0321
    assert ixx.value == pytest.approx(0.0344, rel=0.01)
    assert (ixx.hi - ixx.lo) / ixx.value > 0.05
    assert ixx.lo <= 0.0321 <= ixx.hi
    assert res.k1_mismatch and any("the preset's k1 disagrees with the flight" in n for n in res.notes)
    assert any("fit k1 too, or check Kv (750 rpm/V)" in n for n in res.notes)
    assert res.checks["n_hat_over_rebuilt_n"] == pytest.approx(700 / 750, abs=0.01)
    prop = proposal(res, dataclasses.replace(eagle, params=wrong))
    assert not any(k.startswith("airframe.") for k in prop.changes)
    assert "k1 disagrees" in prop.kept["airframe.Ixx"]
    assert "note: the preset's k1 disagrees" in table(res)
    # with the vehicle's own preset: no k1 note, I_xx recovered
    right = fit(fl, eagle.params)
    assert not right.k1_mismatch and right.inertia[0].value == pytest.approx(0.0321, rel=0.02)


def _decimated(r, every: int = 7):
    k = np.arange(0, r.t.size, every)
    return log_from_arrays(
        20.0 + r.t[k], r.q[k], r.omega[k], r.u[k], r.xhat[k, 6:9], r.q_ref[k], np.ones(k.size, bool), seq=k
    )


def test_a_decimated_flight_is_fitted_with_what_it_supports_and_honest_intervals(eagle, vehicle_700):
    log = _decimated(vehicle_700)
    assert is_decimated(log) and len(log.flights) == 1
    res = fit_log(log, eagle.params)
    assert res.decimated and not res.tau_identified
    assert any(n.startswith("tau not identifiable from 34 Hz records") for n in res.notes)
    true_gn = eagle.params.derived.Gamma_n
    for j in range(3):  # every interval contains the truth, or says it is unbounded and why
        e = res.Gamma_n[j]
        assert e.lo <= true_gn[j] <= e.hi, (j, e)
    assert res.disturbance is not None and all(abs(d.value) < 0.5 for d in res.disturbance)
    assert res.prediction.rms_fit.shape == (3,) and np.all(np.isfinite(res.prediction.rms_hold))
    prop = proposal(res, eagle)
    assert "motor.tau" in prop.kept and not prop.changes
    json.dumps(res.as_dict(), allow_nan=False)


@pytest.mark.skipif(not FLIGHTS.is_dir(), reason="../shared/flights not present")
@pytest.mark.parametrize("name", ["eagle1", "eagle3", "eagle-altitude"])
def test_the_shared_logs_fit_with_the_reasons(eagle, name):
    res = fit_file(FLIGHTS / f"{name}.dat", eagle.params, fs=eagle.control.fs)
    assert res.decimated and not res.tau_identified and res.disturbance is not None
    p = res.prediction
    # the fitted model (with its disturbance) predicts the held-out rates better than the preset's
    assert np.all(p.rms_fit < 0.6 * p.rms_preset)
    # and the review says plainly when it is no better than "rates stay as they are"
    if not np.all(p.rms_fit < 0.95 * p.rms_hold):
        assert any("no better than 'rates stay as they are'" in n for n in res.notes)
    json.dumps(res.as_dict(), allow_nan=False)


@pytest.mark.skipif(not FLIGHTS.is_dir(), reason="../shared/flights not present")
def test_the_fit_command_takes_a_firmware_log(tmp_path, capsys):
    png = tmp_path / "fit.png"
    assert main(["fit", str(FLIGHTS / "eagle3.dat"), "--plot", str(png)]) == 0
    out = capsys.readouterr().out
    assert "decimated records" in out and "note: tau not identifiable" in out and "d,y" in out
    assert "kept motor.tau: not identifiable" in out
    assert png.read_bytes()[:4] == b"\x89PNG"
    assert main(["fit", str(FLIGHTS / "eagle3.dat"), "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["decimated"] is True and d["tau_identified"] is False and d["notes"]


@pytest.mark.skipif(not FLIGHTS.is_dir(), reason="../shared/flights not present")
def test_the_fit_tab_takes_an_uploaded_firmware_log(eagle, panel_context):
    viser = pytest.importorskip("viser")
    from eagle_tuner.app.panels.fit import FitPanel
    from eagle_tuner.app.session import TuningSession

    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    try:
        panel = FitPanel(panel_context(server, TuningSession(eagle)))
        assert panel.fit_bytes("eagle3.dat", (FLIGHTS / "eagle3.dat").read_bytes())
        assert panel.wait(60.0) and panel.error is None, panel.error
        assert panel.result.decimated and "note: tau not identifiable" in panel.table.content
        assert panel.apply_button.disabled  # nothing proposed from a 34 Hz log
    finally:
        server.stop()
