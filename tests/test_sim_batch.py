"""Batches over parameter sets (eagle_tuner/sim/batch.py), against single runs."""

import numpy as np
import pytest

from eagle_tuner.core import presets
from eagle_tuner.core.gainset import Controller
from eagle_tuner.core.params import INERTIA_RANGE_XY, ParameterError
from eagle_tuner.sim import (
    Scenario,
    SimError,
    SimOptions,
    sample_params,
    simulate,
    simulate_attitudes,
    simulate_batch,
)


@pytest.fixture(scope="module")
def eagle():
    p = presets.load("eagle-2018")
    return p.params, p.design()


SC = Scenario.steps([("roll", 10.0, 0.2), ("yaw", 5.0, 0.5)], duration=2.0)


def _close(a, b):
    assert (a is None) == (b is None)
    if a is not None:
        assert a == pytest.approx(b, abs=1e-9)


def test_batch_matches_single_runs_fixed_gains(eagle):
    params, d = eagle
    ps = sample_params(
        params,
        {
            "airframe.Ixx": INERTIA_RANGE_XY,
            "airframe.Iyy": INERTIA_RANGE_XY,
            "motor.tau": (0.03, 0.04),
            "propeller.CT": (0.09, 0.11),
        },
        40,
        seed=2,
    )
    assert ps[0] is params and len({p.airframe.Ixx for p in ps}) == 40
    assert all(INERTIA_RANGE_XY[0] <= p.airframe.Iyy <= INERTIA_RANGE_XY[1] for p in ps[1:])
    br = simulate_batch(ps, d, SC, SimOptions(seed=5))
    assert len(br) == 40 and br.n_diverged == 0 and set(br.verdict) == {"stable"}
    for i in (0, 17, 39):
        one = simulate(ps[i], d, SC, SimOptions(seed=5)).metrics
        for ma, mb in zip(one.axes, br.run_metrics(i).axes):
            for va, vb in zip(vars(ma).values(), vars(mb).values()):
                _close(va, vb)
    rise = br.metric("rise_s", "roll")
    spread = br.spread()["roll"]["rise_s"]
    assert spread["min"] == pytest.approx(rise.min()) and spread["max"] == pytest.approx(rise.max())
    worst = br.worst()["roll"]["overshoot_pct"]
    assert worst["value"] == pytest.approx(br.metric("overshoot_pct", "roll").max())
    assert br.metrics[worst["index"], 0, 1] == pytest.approx(worst["value"])


def test_redesign_mode_gives_each_plant_its_own_gains(eagle):
    params, d = eagle
    ps = [params, params.replace("airframe.Ixx", 0.05), params.replace("motor.tau", 0.06)]
    fixed = simulate_batch(ps, d, SC, SimOptions(noise=False))
    own = simulate_batch(ps, d, SC, SimOptions(noise=False), mode="redesign")
    assert own.mode == "redesign"
    np.testing.assert_allclose(own.metrics[0], fixed.metrics[0], atol=1e-12, equal_nan=True)
    assert abs(own.metric("rise_s", "roll")[1] - fixed.metric("rise_s", "roll")[1]) > 1e-3
    from eagle_tuner.core.design import design

    ref = simulate(ps[1], design(ps[1], d.control, d.observer_spec), SC, SimOptions(noise=False)).metrics.roll
    assert own.metric("rise_s", "roll")[1] == pytest.approx(ref.rise_s)


def test_divergence_in_a_batch_is_per_set(eagle):
    params, d = eagle
    c = d.controller()
    bad = Controller(fs=c.fs, Ad=c.Ad, Bd=c.Bd, Cd=c.Cd, K=-c.K, L=c.L, observer=c.observer, u_max=c.u_max)
    br = simulate_batch(
        [params, params], [c, bad], Scenario.tilt([0.01, 0, 0]), SimOptions(noise=False, saturation="none")
    )
    assert br.verdict == ("stable", "diverged")
    assert np.isnan(br.diverged_at_s[0]) and 0 < br.diverged_at_s[1] < 5.0
    single = simulate(params, bad, Scenario.tilt([0.01, 0, 0]), SimOptions(noise=False, saturation="none"))
    assert br.diverged_at_s[1] == pytest.approx(single.diverged_at_s)


def test_bad_batch_inputs(eagle):
    params, d = eagle
    with pytest.raises(ParameterError):
        sample_params(params, {"airframe.Ixx": (-1.0, 0.03)}, 5)
    with pytest.raises(ParameterError):
        sample_params(params, {"airframe.wings": (1.0, 2.0)}, 5)
    with pytest.raises(SimError, match="ranges"):
        sample_params(params, {"airframe.Ixx": (0.04, 0.03)}, 5)
    with pytest.raises(SimError, match="params_list"):
        simulate_batch([], d)
    with pytest.raises(SimError, match="mode"):
        simulate_batch([params], d, mode="both")
    with pytest.raises(SimError, match="controller"):
        simulate_batch([params, params], [d.controller()], SC)


def test_keep_angles_matches_single_runs(eagle):
    params, d = eagle
    from eagle_tuner.core.quaternion import to_rpy

    ps = [params, params.replace("airframe.Iyy", 0.033)]
    br = simulate_batch(ps, d, SC, SimOptions(noise=False), keep="angles")
    assert br.angles_deg.shape == (2, 477, 3) and br.u.shape == (2, 477, 3) and br.t.shape == (477,)
    one = simulate(ps[1], d, SC, SimOptions(noise=False))
    np.testing.assert_allclose(br.angles_deg[1], np.degrees(to_rpy(one.q)), atol=1e-9)
    np.testing.assert_allclose(br.u[1], one.u, atol=1e-12)
    assert simulate_batch(ps, d, SC).angles_deg is None
    with pytest.raises(SimError, match="keep"):
        simulate_batch(ps, d, SC, keep="all")


def test_attitudes_of_one_controller_on_many_plants_equal_single_runs(eagle):
    params, d = eagle
    ps = sample_params(params, {"airframe.Ixx": INERTIA_RANGE_XY, "motor.tau": (0.03, 0.05)}, 5, seed=4)
    opts = SimOptions(noise=True, seed=3)
    Q, diverged = simulate_attitudes(ps, d, SC, opts)
    assert Q.shape == (5, 477, 4) and not diverged.any()
    for i, p in enumerate(ps):
        np.testing.assert_allclose(Q[i], simulate(p, d, SC, opts).q, rtol=0, atol=1e-12)
    assert np.ptp(Q[:, -1, 1]) > 0  # the plants differ, so do their flights


def test_attitudes_are_nan_after_a_divergence(eagle):
    params, d = eagle
    c = d.controller()
    bad = Controller(fs=c.fs, Ad=c.Ad, Bd=c.Bd, Cd=c.Cd, K=-c.K, L=c.L, observer=c.observer, u_max=c.u_max)
    sc, opts = Scenario.tilt([0.01, 0, 0]), SimOptions(noise=False, saturation="none")
    Q, diverged = simulate_attitudes([params], bad, sc, opts)
    single = simulate(params, bad, sc, opts)
    rows = single.t.size
    assert diverged.tolist() == [True] and rows < Q.shape[1]
    np.testing.assert_allclose(Q[0, :rows], single.q, atol=1e-12)
    assert np.isnan(Q[0, rows:]).all()
    with pytest.raises(SimError) as e:
        simulate_attitudes([], d)
    assert e.value.field == "params_list"


def test_latin_sampling_puts_one_draw_in_each_stratum():
    # One sampler for batches and auto-tune: method="latin" stratifies each key.
    base = presets.load("eagle-2018").params
    ps = sample_params(base, {"motor.tau": (0.03, 0.04)}, 11, seed=5, method="latin")
    assert ps[0] is base
    taus = np.array([p.motor.tau for p in ps[1:]])
    strata = np.floor((taus - 0.03) / 0.001).astype(int)
    assert sorted(strata.tolist()) == list(range(10))
    with pytest.raises(SimError, match="method"):
        sample_params(base, {"motor.tau": (0.03, 0.04)}, 3, method="sobol")
