"""simulate(): the compiled loop against the readable reference, the linear model and the seed's claims."""

import dataclasses
import math

import numpy as np
import pytest

from eagle_tuner.core import presets
from eagle_tuner.core.gainset import Controller
from eagle_tuner.core.model import reduce_state
from eagle_tuner.core.quaternion import from_rpy, to_rpy
from eagle_tuner.sim import LoopStepper, Scenario, SimError, SimOptions, simulate
from eagle_tuner.sim.reference import simulate_reference
from eagle_tuner.sim.runner import prepare, run_prepared, zero_noise


@pytest.fixture(scope="module")
def eagle():
    p = presets.load("eagle-2018")
    return p.params, p.design()


def _with(c: Controller, **kw) -> Controller:
    f = dict(fs=c.fs, Ad=c.Ad, Bd=c.Bd, Cd=c.Cd, K=c.K, L=c.L, observer=c.observer, u_max=c.u_max)
    f.update(kw)
    return Controller(**f)


BUSY = Scenario.steps(
    [("roll", 8.0, 0.1), ("yaw", -5.0, 0.4)], duration=1.0, q0=[0.03, -0.02, 0.01]
).with_kick(0.6, 0.05, [0.3, -0.2, 0.05])


@pytest.mark.parametrize(
    "opts",
    [
        SimOptions(process_noise=True),  # predictor observer, both noises, physical limits
        SimOptions(observer=False, saturation="both", delay=True, substeps=2),
        SimOptions(saturation="u_max", seed=7, observer_init="zero"),
        SimOptions(saturation="none", noise=False),
    ],
    ids=["predictor-noise", "full-state-both-delay", "u_max-zero-init", "none-clean"],
)
def test_fast_path_matches_reference(eagle, opts):
    params, d = eagle
    pr = prepare(params, d, BUSY, opts)
    fast, ref = run_prepared(pr), simulate_reference(pr)
    if fast.twin is not None:  # a noisy run's metrics are its noise-free twin's (sim/metrics.py)
        quiet = dataclasses.replace(pr, noise=zero_noise(pr.t.size), twin=False)
        assert fast.metrics == fast.twin.metrics
        np.testing.assert_allclose(fast.twin.q, simulate_reference(quiet).q, rtol=0, atol=1e-9)
        _same_metrics(fast.twin.metrics, simulate_reference(quiet).metrics)
        fast = run_prepared(dataclasses.replace(pr, twin=False))
    assert fast.t.size == ref.t.size == 239
    for name in ("q", "omega", "n", "xhat", "u", "motor_speeds"):
        np.testing.assert_allclose(getattr(fast, name), getattr(ref, name), rtol=0, atol=1e-9, err_msg=name)
    assert np.array_equal(fast.saturated, ref.saturated)
    _same_metrics(fast.metrics, ref.metrics)


def _same_metrics(a, b):
    for ma, mb in zip(a.axes, b.axes):
        for (k, va), vb in zip(vars(ma).items(), vars(mb).values()):
            if va is None or isinstance(va, bool):
                assert va == vb, k
            else:
                assert va == pytest.approx(vb, abs=1e-9), k


def test_current_observer_matches_reference(eagle):
    params, _ = eagle
    p = presets.load("eagle-2018")
    from eagle_tuner.core.design import ObserverSpec, design

    spec = p.observer
    d = design(params, p.control, ObserverSpec(process=spec.process, sensor=spec.sensor, form="current"))
    pr = prepare(params, d, BUSY, SimOptions(process_noise=True))
    assert pr.obs == 2
    fast, ref = run_prepared(pr), simulate_reference(pr)
    np.testing.assert_allclose(fast.xhat, ref.xhat, atol=1e-9)
    np.testing.assert_allclose(fast.q, ref.q, atol=1e-9)
    assert fast.verdict == "stable"


def test_seed_claim_tilt_decays_without_saturating(eagle):
    params, d = eagle
    for opts in (SimOptions(noise=False), SimOptions(noise=False, observer=False)):
        r = simulate(params, d, Scenario.tilt([0.02, -0.01, 0.005]), opts)
        assert r.verdict == "stable" and r.t[-1] == pytest.approx(5.0)
        assert np.max(np.abs(r.q[-1, 1:])) < 1e-4
        assert not r.any_saturated and not r.metrics.saturated
        assert np.isclose(np.linalg.norm(r.q, axis=1), 1.0, atol=1e-12).all()


def test_large_tilt_saturates_reports_and_recovers(eagle):
    params, d = eagle
    tilt = Scenario.tilt(from_rpy(math.radians(60), math.radians(-30), 0))
    r = simulate(params, d, tilt, SimOptions(noise=False, saturation="physical"))
    assert r.verdict == "stable"
    assert r.metrics.roll.saturated and r.saturated[:10, 0].all()
    assert r.metrics.roll.peak_u == pytest.approx(0.5)  # both sides of the X clipped: the physical limit
    assert np.max(np.abs(r.q[-1, 1:])) < 1e-3
    assert r.metrics.roll.settling_s is not None and r.metrics.roll.settling_s < 3.0
    # The default is the vehicle's loop: u_max first, then the motors
    vehicle = simulate(params, d, tilt, SimOptions(noise=False))
    assert SimOptions().saturation == "both" and vehicle.metrics.roll.peak_u == pytest.approx(d.u_max[0])
    u_max = simulate(params, d, Scenario.tilt([0.4, 0, 0]), SimOptions(noise=False, saturation="u_max"))
    assert u_max.metrics.roll.peak_u == pytest.approx(d.u_max[0]) and u_max.metrics.roll.saturated
    free = simulate(params, d, Scenario.tilt([0.4, 0, 0]), SimOptions(noise=False, saturation="none"))
    assert free.metrics.roll.peak_u > 1.0 and not free.any_saturated


def _linear_prediction(d, x0, k, observer):
    Acl = d.Ad - d.Bd @ d.K
    if not observer:
        xs = [x0]
        for _ in range(k - 1):
            xs.append(Acl @ xs[-1])
        return np.array(xs)
    # [x; xhat] with the predictor observer, xhat0 = x0 (observer_init="true")
    Z = np.block([[d.Ad, -d.Bd @ d.K], [d.L @ d.Cd, d.Ad - d.Bd @ d.K - d.L @ d.Cd]])
    z = np.concatenate([x0, x0])
    xs = [x0]
    for _ in range(k - 1):
        z = Z @ z
        xs.append(z[:9])
    return np.array(xs)


@pytest.mark.parametrize("observer", [False, True])
def test_linear_model_predicts_small_tilts(eagle, observer):
    params, d = eagle
    q_vec = np.array([0.002, -0.001, 0.0005])
    r = simulate(
        params,
        d,
        Scenario.tilt(q_vec, duration=1.5),
        SimOptions(noise=False, saturation="none", observer=observer),
    )
    x0 = reduce_state(r.q[0].tolist() + r.omega[0].tolist() + r.n[0].tolist())
    lin = _linear_prediction(d, x0, r.t.size, observer)
    nonlin = np.hstack([r.q[:, 1:], r.omega, r.n])
    for block, scale in ((slice(0, 3), 0.002), (slice(3, 6), None), (slice(6, 9), None)):
        amp = scale or np.max(np.abs(lin[:, block]))
        err = np.max(np.abs(nonlin[:, block] - lin[:, block]))
        assert err < 2e-3 * amp, (block, err, amp)  # second order in a 0.2 % tilt


def test_divergence_stops_early_and_says_when(eagle):
    params, d = eagle
    bad = _with(d.controller(), K=-d.K)
    r = simulate(params, bad, Scenario.tilt([0.01, 0, 0]), SimOptions(noise=False, saturation="none"))
    assert r.verdict == "diverged"
    assert r.diverged_at_s is not None and 0.0 < r.diverged_at_s < 5.0
    assert r.t.size < 1191 and r.diverged_at_s == pytest.approx(r.t[-1] + r.Ts)
    assert np.isfinite(r.q).all() and np.isfinite(r.u).all()
    assert np.linalg.norm(r.omega[-1]) <= 50.0
    blown = simulate(
        params,
        _with(d.controller(), K=d.K * 1e6),
        Scenario.tilt([0.01, 0, 0]),
        SimOptions(noise=False, saturation="none", omega_limit=1e300),
    )
    assert blown.verdict == "diverged" and np.isfinite(blown.q).all()


def test_reference_steps_and_sequences(eagle):
    params, d = eagle
    r = simulate(
        params, d, Scenario.steps([("roll", 10.0, 0.5), ("pitch", -5.0, 2.0)]), SimOptions(noise=False)
    )
    m = r.metrics
    assert 0.1 < m.roll.rise_s < 1.0 and m.roll.settling_s < 4.0 and abs(m.roll.sse_deg) < 0.05
    assert 0.1 < m.pitch.rise_s < 1.0 and m.pitch.overshoot_pct < 20
    assert m.yaw.rise_s is None and m.yaw.overshoot_pct is None  # no yaw step: undefined, not NaN
    rpy = np.degrees(to_rpy(r.q_ref))
    assert np.allclose(rpy[r.t < 0.5], 0.0) and np.allclose(rpy[-1], [10.0, -5.0, 0.0])
    seq = simulate(
        params,
        d,
        Scenario.sequence([(0.2, from_rpy(0, 0, math.radians(20))), (3.0, [1, 0, 0, 0])]),
        SimOptions(noise=False),
    )
    yaw = np.degrees(to_rpy(seq.q))[:, 2]
    assert yaw[seq.t.searchsorted(2.9)] == pytest.approx(20.0, abs=0.5)
    assert abs(yaw[-1]) < 1.0
    assert seq.metrics.yaw.rise_s is not None  # the last yaw event (back to 0 at 3 s)


def test_kick_scenario(eagle):
    params, d = eagle
    r = simulate(
        params, d, Scenario(duration=3.0).with_kick(1.0, 0.1, [0.0, 0.4, 0.0]), SimOptions(noise=False)
    )
    pitch = np.degrees(to_rpy(r.q))[:, 1]
    assert np.all(pitch[r.t < 1.0] == 0.0)
    assert r.metrics.pitch.peak_err_deg > 1.0 and abs(pitch[-1]) < 0.05
    assert r.metrics.pitch.rise_s is None


def _aggressive(params):
    p = presets.load("eagle-2018")
    from eagle_tuner.core.design import ControlSpec, Weights, design

    w = Weights([1e4, 1e4, 1e3, 1, 1, 1, 0.01, 0.01, 0.01], [1, 1, 1])
    return design(params, ControlSpec(fs=p.control.fs, weights=w, u_max=p.control.u_max), p.observer)


@pytest.mark.parametrize("case", ["busy-process-noise", "tune-step-aggressive", "tilt-60deg-saturating"])
def test_integrator_agrees_with_the_former_rk4(eagle, case):
    # The kernel solves the motors and the rates' linear part exactly and integrates the rest with
    # RK4 in one step per sample (sim/kernel.py, step 6). Documented tolerance (docs/simulator.md):
    # within 1e-8 in q of the former classical RK4 at 4 substeps (as 16 of those agreed with 4),
    # 1e-7 rad/s in w and 1e-7 of max|n| in n; against a converged solution (RK4, 32 substeps)
    # 5e-9 in q, with w and n errors no larger than twice those of the former 4-substep RK4.
    from eagle_tuner.sim import tune_step

    params, d = eagle
    ts = tune_step()
    sc, ctrl, opts = {
        "busy-process-noise": (BUSY, d, SimOptions(process_noise=True, metrics_on="flight")),
        "tune-step-aggressive": (ts.scenario, _aggressive(params), ts.options),
        "tilt-60deg-saturating": (
            Scenario.tilt(from_rpy(math.radians(60), math.radians(-30), 0), duration=1.0),
            d,
            SimOptions(noise=False),
        ),
    }[case]
    pr = dataclasses.replace(prepare(params, ctrl, sc, opts), substeps=SimOptions().substeps, twin=False)
    assert pr.substeps == 1
    fast = run_prepared(pr)
    old4 = simulate_reference(dataclasses.replace(pr, substeps=4), integrator="rk4")
    exact = simulate_reference(dataclasses.replace(pr, substeps=32), integrator="rk4")
    assert fast.t.size == old4.t.size == exact.t.size and fast.verdict == "stable"
    n_max = np.abs(exact.n).max()

    def err(a, b):
        return tuple(float(np.abs(getattr(a, f) - getattr(b, f)).max()) for f in ("q", "omega", "n"))

    q, w, n = err(fast, old4)
    assert q <= 1e-8 and w <= 1e-7 and n <= 1e-7 * n_max, (q, w, n)
    q, w, n = err(fast, exact)
    q4, w4, n4 = err(old4, exact)
    assert q <= 5e-9 and w <= max(2 * w4, 1e-9) and n <= max(2 * n4, 1e-9 * n_max), (q, w, n, q4, w4, n4)


def test_twin_flown_alongside_equals_separate_runs(eagle):
    # simulate flies a noisy run and its noise-free twin in one compiled loop (kernel.run_twin):
    # each must be exactly what flying it alone gives
    params, d = eagle
    sc = Scenario.step("roll", 10.0, at=0.2, duration=1.0)
    both = simulate(params, d, sc, SimOptions(process_noise=True))
    noisy = simulate(params, d, sc, SimOptions(process_noise=True, metrics_on="flight"))
    quiet = simulate(params, d, sc, SimOptions(noise=False))
    for name in ("q", "omega", "n", "xhat", "u", "saturation_bits"):
        assert np.array_equal(getattr(both, name), getattr(noisy, name)), name
        assert np.array_equal(getattr(both.twin, name), getattr(quiet, name)), name
    assert both.metrics == quiet.metrics == both.twin.metrics and both.metrics != noisy.metrics
    assert both.twin.twin is None and both.verdict == both.twin.verdict == "stable"


def test_options_change_the_flight(eagle):
    params, d = eagle
    sc = Scenario.step("roll", 10.0, at=0.2, duration=2.0)
    base = simulate(params, d, sc, SimOptions(noise=False))
    tilt = Scenario.tilt([0.05, 0, 0], duration=0.1)
    late = simulate(params, d, tilt, SimOptions(noise=False, delay=True))
    now = simulate(params, d, tilt, SimOptions(noise=False))
    assert np.all(late.omega[1] == 0.0) and np.all(late.n[1] == 0.0)  # u[0] acts only from t_1
    assert np.any(now.n[1] != 0.0)
    np.testing.assert_allclose(late.n[2], now.n[1], atol=1e-4 * np.abs(now.n[1]).max())
    noisy = [simulate(params, d, sc, SimOptions(seed=s)).q for s in (1, 1, 2)]
    assert np.array_equal(noisy[0], noisy[1]) and not np.array_equal(noisy[0], noisy[2])
    proc = simulate(params, d, sc, SimOptions(noise=False, process_noise=True))
    assert not np.allclose(proc.q, base.q, atol=1e-6)
    fine = simulate(params, d, sc, SimOptions(noise=False, substeps=16))
    np.testing.assert_allclose(fine.q, base.q, atol=1e-8)  # RK4 at 4 substeps is converged
    assert np.allclose(
        base.motor_speeds,
        params.derived.n_h + base.n @ np.array([[1, -1, 1], [1, 1, -1], [-1, 1, 1], [-1, -1, -1]]).T,
    )


def test_noise_blocks_are_cached_read_only(eagle):
    # simulate caches its scaled noise (a slider drag re-runs the same seed many times a second):
    # a caller must not be able to change what the next run draws
    params, d = eagle
    sc = Scenario.tilt([0.02, 0.0, 0.0], duration=1.0)
    noisy, quiet = prepare(params, d, sc), prepare(params, d, sc, SimOptions(noise=False))
    for pr in (noisy, quiet):
        with pytest.raises(ValueError, match="read-only"):
            pr.noise[0, 0] = 1.0
    assert np.any(noisy.noise[:, :6]) and not np.any(noisy.noise[:, 6:]) and not np.any(quiet.noise)
    assert prepare(params, d, sc).noise is noisy.noise  # the cached block, not a copy
    np.testing.assert_array_equal(simulate(params, d, sc).q, simulate(params, d, sc).q)
    other = prepare(params, d, sc, SimOptions(sensor_var=(1e-4,) * 6))
    np.testing.assert_allclose(
        other.noise[:, 0] / noisy.noise[:, 0], math.sqrt(1e-4 / d.observer_spec.sensor[0])
    )


def test_stepper_and_simulate_fly_the_same_flight(eagle):
    params, d = eagle
    r = simulate(
        params, d, Scenario.tilt([0.02, 0.0, 0.0], duration=1.0), SimOptions(seed=4, process_noise=True)
    )
    s = LoopStepper(params, d, q0=[0.02, 0.0, 0.0], seed=4, process_noise=True, omega_limit=50.0)
    qs = np.array([s.step().q for _ in range(r.t.size)])
    np.testing.assert_allclose(qs, r.q, atol=1e-12)


def test_bad_inputs_are_clear_errors(eagle):
    params, d = eagle
    with pytest.raises(SimError, match="saturation"):
        SimOptions(saturation="soft")
    with pytest.raises(SimError, match="substeps"):
        SimOptions(substeps=0)
    with pytest.raises(SimError, match="sensor_var"):
        SimOptions(sensor_var=[1, 2])
    with pytest.raises(SimError, match="duration"):
        Scenario(duration=-1)
    with pytest.raises(SimError, match="q0"):
        Scenario(q0=[2.0, 0, 0])
    with pytest.raises(SimError, match="steps"):
        Scenario.steps([("heave", 1.0, 0.0)])
    with pytest.raises(SimError, match="kick.torque"):
        Scenario().with_kick(1.0, 0.1, [1.0])
    with pytest.raises(SimError, match="controller"):
        simulate(params, "K", Scenario())
    with pytest.raises(SimError, match="controller.L"):
        simulate(params, _with(d.controller(), L=np.zeros((6, 9))), Scenario())
    assert issubclass(SimError, ValueError)


@pytest.mark.parametrize("observer", [False, True])
def test_a_long_noise_free_run_never_computes_on_subnormal_floats(eagle, observer):
    # Found as: a 505 s noise-free run cost 36x per second what a 5 s run did, because the decaying
    # state reached subnormal floats (below 2.2e-308). Entries below kernel.TINY are flushed to zero.
    from eagle_tuner.sim.kernel import TINY

    params, d = eagle
    sc = Scenario(duration=505.0, q0=Scenario.tilt([0.02, -0.01, 0.005]).q0)
    r = simulate(params, d, sc, SimOptions(noise=False, observer=observer))
    assert r.verdict == "stable" and r.t[-1] == pytest.approx(505.0, abs=2 / d.fs)
    for name in ("q", "omega", "n", "xhat"):
        a = np.abs(getattr(r, name))
        assert np.all((a == 0.0) | (a >= TINY)), f"{name} holds an entry in (0, {TINY})"
    # the flush acts only on what is physically zero: the start of the run is untouched
    short = simulate(params, d, Scenario(duration=5.0, q0=sc.q0), SimOptions(noise=False, observer=observer))
    np.testing.assert_array_equal(short.q, r.q[: short.t.size])


def test_the_reference_flushes_what_the_kernel_flushes(eagle):
    """sim/reference.py was called the kernel's readable twin but lacked its step 8 (entries below
    TINY flushed to zero): from a state near TINY the kernel held exact zeros the twin did not."""
    from eagle_tuner.sim.kernel import TINY

    params, d = eagle
    tiny = Scenario(duration=0.5, q0=[1.0, 3 * TINY, -2 * TINY, TINY], omega0=[TINY, 0.0, 0.0])
    pr = prepare(params, d, tiny, SimOptions(noise=False))
    fast, ref = run_prepared(pr), simulate_reference(pr)
    for name in ("q", "omega", "n", "xhat"):
        a, b = getattr(fast, name), getattr(ref, name)
        assert (a == 0.0).any(), name  # the run reaches the flush
        assert np.array_equal(a == 0.0, b == 0.0), name
        np.testing.assert_allclose(a, b, rtol=1e-9, atol=0.0, err_msg=name)
