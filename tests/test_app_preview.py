"""The step preview of the tuning page (eagle_tuner/app/preview.py): nominal run and robustness band."""

import numpy as np
import pytest

from eagle_tuner import sim
from eagle_tuner.app.preview import BAND_SETS, NonlinearPreview, linear_step
from eagle_tuner.core import presets
from eagle_tuner.core import quaternion as quat


@pytest.fixture(scope="module")
def preset():
    return presets.load("eagle-2018")


def test_the_band_is_the_min_max_of_single_runs_on_the_same_plants(preset):
    d = preset.design()
    pv = NonlinearPreview(sim)
    p = pv(d)
    plants = pv.plants(d.params)
    assert len(plants) == BAND_SETS
    runs = [np.degrees(quat.to_rpy(sim.simulate(q, d, pv.scenario, pv.options).q)) for q in plants]
    stack = np.stack(runs + [p.angles_deg])
    np.testing.assert_allclose(p.band[0], stack.min(axis=0), atol=1e-9)
    np.testing.assert_allclose(p.band[1], stack.max(axis=0), atol=1e-9)
    lo, hi = p.band
    assert np.all(lo <= p.angles_deg + 1e-12) and np.all(p.angles_deg <= hi + 1e-12)
    assert np.max(hi - lo) > 0.05  # degrees: the plants differ enough to show


def test_the_plant_set_is_kept_for_weight_edits_and_redrawn_for_physics(preset):
    pv = NonlinearPreview(sim)
    d = preset.design()
    first = pv.plants(d.params)
    heavier_q = preset.with_value("control.Q[0]", 2.0 * preset.control.weights.Q[0])
    assert pv.plants(heavier_q.params) is first
    slower = preset.with_value("motor.tau", preset.params.motor.tau * 1.2)
    redrawn = pv.plants(slower.params)
    assert redrawn is not first
    assert all(q.motor.tau != p.motor.tau for q, p in zip(redrawn, first))


def test_nonlinear_and_linear_previews_agree_on_a_small_step(preset):
    d = preset.design()
    nl = NonlinearPreview(sim, step_deg=(2.0, 2.0, 2.0), band_sets=0)(d)
    lin = linear_step(d, step_deg=(2.0, 2.0, 2.0))
    assert nl.band is None and nl.source == "nonlinear"
    n = min(len(nl.t), len(lin.t))
    assert np.max(np.abs(nl.angles_deg[:n] - lin.angles_deg[:n])) < 0.1  # degrees, on a 2-degree step


def test_the_preview_shows_what_simulate_returned_and_names_its_scenario(preset):
    """The app's metrics are sim.simulate()'s, its verdict sim.judge()'s."""
    d = preset.design()
    pv = NonlinearPreview(sim, band_sets=0)
    p = pv(d)
    r = sim.simulate(d.params, d, sim.tune_step().scenario, sim.tune_step().options)
    assert p.metrics == r.metrics and p.verdict == sim.judge(r)
    assert p.scenario == sim.tune_step().describe(d.observer)
    assert p.scenario.startswith("tune-step: step to roll 10, pitch 10, yaw 10 deg at 0 s; 1.5 s; noise off")
    # The page's copies of the Tune step (kept so the page starts without importing the simulator)
    from eagle_tuner.app import preview

    assert preview.STEP_DEG == sim.TUNE_STEP_DEG and preview.DURATION == sim.TUNE_DURATION_S
