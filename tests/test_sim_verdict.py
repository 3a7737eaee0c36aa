"""sim.judge, sim.metrics' saturation profile and the named scenarios."""

import dataclasses

import numpy as np
import pytest

from eagle_tuner import sim
from eagle_tuner.app import render
from eagle_tuner.app.preview import NonlinearPreview
from eagle_tuner.core import presets
from eagle_tuner.core.design import Weights, design
from eagle_tuner.sim.metrics import saturation_profile

TS = 1.0 / 238.0


@pytest.fixture(scope="module")
def eagle():
    return presets.load("eagle-2018")


def _with_q(p, q_roll, q_pitch):
    Q = p.control.weights.Q.copy()
    Q[0], Q[1] = q_roll, q_pitch
    control = dataclasses.replace(p.control, weights=Weights(Q, p.control.weights.R))
    return design(p.params, control, p.observer)


@pytest.mark.parametrize("name", ["eagle-2018", "first-flight", "aggressive"])
def test_shipped_presets_fly_their_own_preview_without_a_warning(name):
    """The saturation warning fired on every shipped preset; their limited stretches are
    a few samples at the step while the error shrinks (brief saturation, tracking kept)."""
    d = presets.load(name).design()
    p = NonlinearPreview(sim, band_sets=0)(d)
    assert render.warnings(d, p) == []
    assert p.verdict.kind == "fine"
    assert all(s.lost_at_s is None and s.longest_s < 0.05 for s in p.verdict.saturation)
    assert any(s.share > 0 for s in p.verdict.saturation)  # they do touch the limits, briefly
    assert "brief saturation" in render.summary_markdown(d, p) and "⚠️" not in render.summary_markdown(d, p)


def test_q_roll_1e6_is_not_fine(eagle):
    """Q roll = 1e6 (pitch linked, as on the page) swings the preview; the verdict says when."""
    d = _with_q(eagle, 1e6, 1e6)
    out = sim.tune_step().run(d.params, d)
    assert out.result.verdict == "stable"  # the simulator's own stop never triggers ...
    v = out.verdict
    assert v.kind == "diverged" and 0.5 < v.at_s < 1.5  # ... but the attitude error passes 90 deg
    assert v.headline == f"diverges at {v.at_s:.2f} s"
    w = render.warnings(d, NonlinearPreview(sim, band_sets=0)(d))
    assert any("diverges at" in x for x in w)
    # Roll alone at 1e6: the limited input bangs from side to side, the roll never settles.
    roll = sim.tune_step((10.0, 0.0, 0.0)).run(d.params, d).verdict
    assert roll.kind == "oscillating" and roll.axis == "roll" and roll.at_s < 0.5


def test_tracking_lost_while_limited_is_saturation_limited(eagle):
    """Q roll = 1e4: the limited brake cannot stop the roll at its reference (25 % overshoot)."""
    d = _with_q(eagle, 1e4, 1e4)
    v = sim.tune_step((10.0, 0.0, 0.0)).run(d.params, d).verdict
    assert v.kind == "saturation-limited" and v.axis == "roll"
    assert v.saturation[0].lost_at_s == pytest.approx(v.at_s) and v.saturation[0].longest_s > 0.05
    # The same gains without input limits: the overshoot goes, so it was the limits' doing.
    free = sim.NamedScenario(
        "free", sim.tune_step((10.0, 0.0, 0.0)).scenario, sim.SimOptions(noise=False, saturation="none")
    )
    assert free.run(d.params, d).verdict.kind == "fine"


def test_a_slow_design_is_slow_and_a_stopped_run_diverged(eagle):
    v = sim.tune_step().run(eagle.params, _with_q(eagle, 1.0, 1.0)).verdict
    assert v.kind == "slow" and v.at_s == pytest.approx(1.5)
    d = eagle.design()
    bad = dataclasses.replace(d.controller(), K=-d.K)
    r = sim.simulate(
        d.params, bad, sim.Scenario.step("roll", 10.0, at=0.0, duration=3.0), sim.SimOptions(noise=False)
    )
    v = sim.judge(r)
    assert v.kind == "diverged" and v.at_s is not None and v.at_s < 3.0


def test_saturation_profile_tells_brief_saturation_from_tracking_lost():
    n = 100
    sat = np.zeros((n, 3), dtype=bool)
    err = np.zeros((n, 3))
    sat[0:5, 0] = True  # roll: limited while the error shrinks -> brief
    err[:, 0] = np.linspace(10.0, 0.0, n)
    sat[55:80, 1] = True  # pitch: limited while the error shrinks, then grows again (overshoot)
    err[:, 1] = np.abs(np.linspace(6.0, -3.0, n))
    roll, pitch, yaw = saturation_profile(sat, err, TS, band=0.2)
    assert roll.share == 0.05 and roll.longest_s == pytest.approx(5 * TS) and roll.lost_at_s is None
    assert roll.brief and not pitch.brief and not yaw.brief
    assert pitch.share == 0.25 and pitch.lost_at_s == pytest.approx(55 * TS)
    assert yaw == sim.AxisSaturation(0.0, 0.0, None)


def test_noisy_runs_take_their_metrics_on_the_noise_free_twin(eagle):
    """With noise on, settling was the last jitter out of a 0.2 deg band (4.38 s)."""
    d = eagle.design()
    sc = sim.Scenario.step("roll", 10.0, at=0.5)
    quiet = sim.simulate(d.params, d, sc, sim.SimOptions(noise=False))
    noisy = sim.simulate(d.params, d, sc, sim.SimOptions())
    assert noisy.twin is not None and quiet.twin is None
    assert noisy.metrics == quiet.metrics and noisy.metrics.roll.settling_s == pytest.approx(0.74, abs=0.02)
    assert not np.array_equal(noisy.q, quiet.q)  # the trajectory is the noisy flight
    flight = sim.simulate(d.params, d, sc, sim.SimOptions(metrics_on="flight"))
    assert flight.twin is None and flight.metrics.roll.settling_s > 3.0  # why the twin
    # A batch takes them the same way (its sets share the noise draw and so the twin).
    b = sim.simulate_batch([d.params, d.params], d, sc, sim.SimOptions())
    assert b.metric("settling_s", "roll")[0] == pytest.approx(quiet.metrics.roll.settling_s, abs=1e-12)
    assert sim.judge(noisy) == sim.judge(quiet)
    with pytest.raises(sim.SimError, match="metrics_on"):
        sim.SimOptions(metrics_on="both")


def test_named_scenarios_say_what_they_are():
    t = sim.tune_step()
    assert t.describe("predictor") == (
        "tune-step: step to roll 10, pitch 10, yaw 10 deg at 0 s; 1.5 s; noise off; "
        "predictor observer in the loop; limits u_max then motors (the vehicle's)"
    )
    cli = sim.NamedScenario(
        "cli", sim.Scenario.step("roll", 10.0, at=0.5).with_kick(1.0, 0.05, (0.3, 0, 0)), sim.SimOptions()
    )
    text = cli.describe()
    assert "step to roll 10 deg at 0.5 s" in text and "kick (0.3, 0, 0) N m at 1 s" in text
    assert "measurement noise on (seed 0), metrics on the noise-free twin" in text
    assert (
        "full-state feedback" in sim.NamedScenario("x", t.scenario, sim.SimOptions(observer=False)).describe()
    )
