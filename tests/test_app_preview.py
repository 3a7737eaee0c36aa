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
    plants = pv._plants(d.params)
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
    first = pv._plants(d.params)
    heavier_q = preset.with_value("control.Q[0]", 2.0 * preset.control.weights.Q[0])
    assert pv._plants(heavier_q.params) is first
    slower = preset.with_value("motor.tau", preset.params.motor.tau * 1.2)
    redrawn = pv._plants(slower.params)
    assert redrawn is not first
    assert all(q.motor.tau != p.motor.tau for q, p in zip(redrawn, first))


def test_nonlinear_and_linear_previews_agree_on_a_small_step(preset):
    d = preset.design()
    nl = NonlinearPreview(sim, step_deg=(2.0, 2.0, 2.0), band_sets=0)(d)
    lin = linear_step(d, step_deg=(2.0, 2.0, 2.0))
    assert nl.band is None and nl.source == "nonlinear"
    n = min(len(nl.t), len(lin.t))
    assert np.max(np.abs(nl.angles_deg[:n] - lin.angles_deg[:n])) < 0.1  # degrees, on a 2-degree step
