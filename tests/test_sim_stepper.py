"""LoopStepper: one real compiled sample at a time (eagle_tuner/sim/stepper.py)."""

import threading

import numpy as np
import pytest

from eagle_tuner.core import presets
from eagle_tuner.core.gainset import Controller
from eagle_tuner.core.params import MOTOR_MIX
from eagle_tuner.core.quaternion import from_rpy, to_rpy
from eagle_tuner.sim import LoopStepper, SimError


@pytest.fixture(scope="module")
def eagle():
    p = presets.load("eagle-2018")
    return p.params, p.design()


def _zero_gain(c: Controller) -> Controller:
    return Controller(
        fs=c.fs, Ad=c.Ad, Bd=c.Bd, Cd=c.Cd, K=np.zeros((3, 9)), L=c.L, observer=c.observer, u_max=c.u_max
    )


def test_tilt_decays_and_sample_fields(eagle):
    params, d = eagle
    s = LoopStepper(params, d.controller(), q0=[0.02, -0.01, 0.005], noise=False)
    first = s.step()
    assert first.k == 0 and first.t == 0.0
    assert np.allclose(first.q[1:], [0.02, -0.01, 0.005])
    assert first.u[0] < 0 and first.u[1] > 0  # pushes the tilt back
    for _ in range(1190):
        smp = s.step()
    assert smp.t == pytest.approx(1190 / 238.0)
    assert np.max(np.abs(smp.q[1:])) < 1e-4
    assert not smp.saturated and not smp.diverged
    assert smp.thrust == pytest.approx(params.derived.u_hover)
    # motor speeds are hover plus the X mix of the true n; with n ~ 0 all four are near n_h
    assert smp.motor_speeds.shape == (4,)
    assert np.allclose(smp.motor_speeds, params.derived.n_h, atol=0.5)


def test_reference_step_tracks(eagle):
    params, d = eagle
    s = LoopStepper(params, d.controller(), noise=True, seed=3)
    qr = from_rpy(np.radians(10.0), 0.0, 0.0)
    for _ in range(3 * 238):
        smp = s.step(qr)
    rpy = np.degrees(to_rpy(smp.q))
    assert rpy[0] == pytest.approx(10.0, abs=0.3)
    assert abs(rpy[1]) < 0.3 and abs(rpy[2]) < 0.3
    assert np.allclose(smp.q_ref, qr)


def test_same_seed_same_noise_different_seed_differs(eagle):
    params, d = eagle
    runs = []
    for seed in (1, 1, 2):
        s = LoopStepper(params, d.controller(), seed=seed, process_noise=True)
        runs.append(np.array([s.step().u for _ in range(600)]))
    assert np.array_equal(runs[0], runs[1])
    assert not np.allclose(runs[0], runs[2])


def test_set_controller_swaps_at_next_sample(eagle):
    params, d = eagle
    s = LoopStepper(params, d.controller(), q0=[0.05, 0, 0], noise=False)
    assert abs(s.step().u[0]) > 1e-3
    s.set_controller(_zero_gain(d.controller()))
    assert np.all(s.step().u == 0.0)  # the very next sample uses the new K
    s.set_controller(d.controller())
    assert abs(s.step().u[0]) > 1e-4


def test_swap_from_another_thread_is_clean(eagle):
    params, d = eagle
    s = LoopStepper(params, d.controller(), q0=[0.05, 0, 0], noise=False)
    zero, good = _zero_gain(d.controller()), d.controller()
    stop = threading.Event()

    def flipper():
        i = 0
        while not stop.is_set():
            s.set_controller(zero if i % 2 else good)
            i += 1

    th = threading.Thread(target=flipper)
    th.start()
    try:
        us = [s.step().u for _ in range(500)]
    finally:
        stop.set()
        th.join()
    assert all(np.all(np.isfinite(u)) for u in us)


def test_bad_inputs_raise_and_change_nothing(eagle):
    params, d = eagle
    c = d.controller()
    s = LoopStepper(params, c, noise=False, q0=[0.01, 0, 0])
    s.step()
    before = (s.t, s.controller)
    bad_rate = Controller(
        fs=100.0, Ad=c.Ad, Bd=c.Bd, Cd=c.Cd, K=c.K, L=c.L, observer=c.observer, u_max=c.u_max
    )
    with pytest.raises(SimError, match="controller.fs"):
        s.set_controller(bad_rate)
    bad_k = Controller(
        fs=c.fs,
        Ad=c.Ad,
        Bd=c.Bd,
        Cd=c.Cd,
        K=np.full((3, 9), np.nan),
        L=c.L,
        observer=c.observer,
        u_max=c.u_max,
    )
    with pytest.raises(SimError, match="controller.K"):
        s.set_controller(bad_k)
    with pytest.raises(SimError, match="q_ref"):
        s.step([0.0, 0.0, 0.0, 0.0])
    with pytest.raises(SimError, match="torque_Nm"):
        s.kick([1.0, 2.0], 0.1)
    with pytest.raises(SimError, match="duration_s"):
        s.kick([1.0, 0.0, 0.0], -1.0)
    with pytest.raises(SimError, match="saturation"):
        LoopStepper(params, c, saturation="soft")
    with pytest.raises(SimError, match="q0"):
        s.reset([2.0, 0.0, 0.0])
    assert (s.t, s.controller) == before
    assert s.step().u[0] < -1e-3  # the original gains still act


def test_kick_disturbs_then_recovers(eagle):
    params, d = eagle
    s = LoopStepper(params, d.controller(), noise=False)
    s.kick([0.3, 0.0, 0.0], 0.05)  # 0.3 N m for 12 samples about x
    peak = 0.0
    for _ in range(2 * 238):
        smp = s.step()
        peak = max(peak, abs(to_rpy(smp.q)[0]))
    assert np.degrees(peak) > 0.5
    assert abs(np.degrees(to_rpy(smp.q)[0])) < 0.05


def test_physical_saturation_reported_and_u_max_mode(eagle):
    params, d = eagle
    s = LoopStepper(
        params, d.controller(), q0=from_rpy(np.radians(60), 0, 0), noise=False, saturation="physical"
    )
    smp = s.step()
    assert smp.saturated
    # u_x = -3.6 * sin(30 deg) drives the left motors to 0 and the right ones to 1: the differential
    # part of the clipped throttles, MOTOR_MIX' (thr - u_h) / 4, is -0.5 whatever u_h is.
    thr = np.clip(params.derived.u_hover + MOTOR_MIX @ np.array([-1.8, 0.0, 0.0]), 0.0, 1.0)
    assert (
        smp.u[0]
        == pytest.approx((MOTOR_MIX.T @ (thr - params.derived.u_hover) / 4)[0])
        == pytest.approx(-0.5)
    )
    s2 = LoopStepper(
        params, d.controller(), q0=from_rpy(np.radians(60), 0, 0), noise=False, saturation="u_max"
    )
    smp2 = s2.step()
    assert smp2.saturated and abs(smp2.u[0]) == pytest.approx(d.u_max[0])
    s3 = LoopStepper(
        params, d.controller(), q0=from_rpy(np.radians(60), 0, 0), noise=False, saturation="none"
    )
    assert not s3.step().saturated


def test_divergence_holds_a_finite_state(eagle):
    params, d = eagle
    c = d.controller()
    bad = Controller(fs=c.fs, Ad=c.Ad, Bd=c.Bd, Cd=c.Cd, K=-c.K, L=c.L, observer=c.observer, u_max=c.u_max)
    s = LoopStepper(params, bad, q0=[0.01, 0, 0], noise=False, saturation="none", omega_limit=20.0)
    for _ in range(5 * 238):
        smp = s.step()
        if smp.diverged:
            break
    assert smp.diverged
    assert np.all(np.isfinite(smp.q)) and np.linalg.norm(smp.omega) <= 20.0
    again = s.step()
    assert again.diverged and again.k == smp.k + 1 and np.array_equal(again.q, smp.q)
    s.set_controller(c)
    s.reset()
    assert not s.step().diverged


def test_set_params_changes_the_plant(eagle):
    params, d = eagle
    a = LoopStepper(params, d.controller(), q0=[0.03, 0, 0], noise=False)
    b = LoopStepper(params, d.controller(), q0=[0.03, 0, 0], noise=False)
    b.set_params(params.replace("airframe.Ixx", 0.05))
    qa = [a.step().q for _ in range(30)][-1]
    qb = [b.step().q for _ in range(30)][-1]
    assert abs(qa[1] - qb[1]) > 1e-4  # heavier roll inertia: slower recovery
    assert qb[1] > qa[1]


def test_a_reset_flies_what_simulate_flies_from_the_same_initial_state(eagle):
    """LoopStepper.reset built x0/xh0 itself (the same sign rule as runner.initial_states, written
    again); both now come from runner.initial_state. From q0 with w < 0 (the other side of (2.12))
    and nonzero rates, the live stepper and simulate() fly the same samples."""
    from eagle_tuner.sim import Scenario, SimOptions, simulate

    params, d = eagle
    q0 = -np.asarray(from_rpy(0.05, -0.03, 0.02))
    w0 = [0.2, -0.1, 0.05]
    s = LoopStepper(params, d.controller(), noise=False, omega_limit=50.0)
    s.reset(q0, w0)
    live = [s.step() for _ in range(120)]
    r = simulate(params, d.controller(), Scenario(duration=0.5, q0=q0, omega0=w0), SimOptions(noise=False))
    assert np.allclose([x.q for x in live], r.q[:120], atol=1e-12)
    assert np.allclose([x.u for x in live], r.u[:120], atol=1e-12)
    assert np.allclose([x.n_hat for x in live], r.xhat[:120, 6:9], atol=1e-12)


def test_one_quaternion_rule_for_scenarios_and_the_live_stepper(eagle):
    """sim/scenario.py and sim/stepper.py each checked a given quaternion, with other words."""
    from eagle_tuner.sim import Scenario, Setpoint

    params, d = eagle
    s = LoopStepper(params, d.controller(), noise=False)
    for bad in ([0.0, 0.0, 0.0, 0.0], np.zeros(4), [np.nan, 0, 0, 1], [0.9, 0.9, 0.0], "q", [1.0, 0.0]):
        with pytest.raises(SimError) as live:
            s.step(bad)
        with pytest.raises(SimError) as scen:
            Setpoint(0.0, bad)
        assert live.value.field == "q_ref" and scen.value.field == "setpoint.q"
        assert live.value.expected == scen.value.expected, bad
    for good in ([2.0, 0.0, 0.0, 0.0], np.array([0.0, 3.0, 0.0, 0.0]), [0.1, 0.0, 0.0]):
        assert np.allclose(s.step(good).q_ref, Setpoint(0.0, good).q)
    s.reset([0.0, 0.1, 0.0])
    assert np.allclose(s.step().q, Scenario(q0=[0.0, 0.1, 0.0]).q0)
