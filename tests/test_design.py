"""Discrete design: ZOH at fs, controllability/observability, LQR (dlqr) and Kalman (dlqe) gains."""

import dataclasses

import numpy as np
import pytest
import scipy.linalg as sl

from eagle_tuner.core import design as dm
from eagle_tuner.core.design import ControlSpec, DesignError, ObserverSpec, Weights, design
from eagle_tuner.core.model import discretise, linearise
from eagle_tuner.core.params import Parameters
from eagle_tuner.core.presets import load


@pytest.fixture(scope="module")
def preset():
    return load("eagle-2018")


@pytest.fixture(scope="module")
def d(preset):
    return preset.design()


def test_zoh_discretisation_is_exact(d):
    A, B = linearise(d.derived)
    Ts = 1 / 238
    np.testing.assert_allclose(d.Ad, sl.expm(A * Ts), atol=1e-14)
    # Bd = int_0^Ts expm(A s) ds B, by quadrature
    s = np.linspace(0, Ts, 2001)
    integrand = np.array([sl.expm(A * si) @ B for si in s])
    np.testing.assert_allclose(d.Bd, np.trapezoid(integrand, s, axis=0), rtol=1e-6, atol=1e-12)


@pytest.mark.parametrize("fs", [1e4, 238.0, 50.0, 28.5, 10.0, 1.0])
def test_closed_form_zoh_equals_the_matrix_exponential(d, fs):
    # design() discretises each axis chain in closed form (dm.discretise_axes); k2 Ts spans both
    # sides of 1, where the lag integrals switch from their Taylor series to the closed forms
    A, B = linearise(d.derived)
    Ad, Bd = discretise(A, B, 1.0 / fs)
    a, b = dm.discretise_axes(d.derived, 1.0 / fs)
    axes = np.array([[0, 3, 6], [1, 4, 7], [2, 5, 8]])
    for j in range(3):
        np.testing.assert_allclose(a[j], Ad[np.ix_(axes[j], axes[j])], rtol=0, atol=1e-15 * np.abs(Ad).max())
        np.testing.assert_allclose(b[j], Bd[axes[j], j], rtol=0, atol=1e-15 * np.abs(Bd).max())
    # the integrators' eigenvalue stays exactly 1 (the vehicle's observer rule relies on it)
    assert np.all(a[:, 0, 0] == 1.0) and np.all(a[:, 1, 1] == 1.0)
    if fs == d.control.fs:  # design() builds its 9x9 Ad, Bd from these blocks
        np.testing.assert_allclose(d.Ad, Ad, rtol=0, atol=1e-15 * np.abs(Ad).max())
        np.testing.assert_allclose(d.Bd, Bd, rtol=0, atol=1e-15 * np.abs(Bd).max())


def test_seed_claims_controllable_and_observable(d):
    # below (2.15): (A, B) and (Ad, Bd) controllable; below (2.16): (Cd, Ad) observable
    assert d.controllable and d.observable
    A, B = linearise(d.derived)
    assert dm.is_controllable(A, B)
    assert np.linalg.matrix_rank(np.hstack([np.linalg.matrix_power(d.Ad, k) @ d.Bd for k in range(9)])) == 9


def test_lqr_gain_matches_scipy_and_python_control(preset, d):
    import control

    Q, R = np.diag(preset.control.weights.Q), np.diag(preset.control.weights.R)
    X = sl.solve_discrete_are(d.Ad, d.Bd, Q, R)
    K = np.linalg.solve(R + d.Bd.T @ X @ d.Bd, d.Bd.T @ X @ d.Ad)
    np.testing.assert_allclose(d.P, X, rtol=1e-9, atol=1e-9 * np.abs(X).max())
    np.testing.assert_allclose(d.K, K, rtol=1e-9, atol=1e-12)
    Kc, _, E = control.dlqr(d.Ad, d.Bd, Q, R, method="scipy")
    np.testing.assert_allclose(d.K, Kc, rtol=1e-8, atol=1e-11)
    np.testing.assert_allclose(np.sort(np.abs(d.poles)), np.sort(np.abs(E)), rtol=1e-9)
    assert d.spectral_radius < 1


def test_kalman_gains_both_forms(preset, d):
    import control

    W, V = np.diag(preset.observer.process), np.diag(preset.observer.sensor)
    Lc, S, _ = control.dlqe(d.Ad, d.Bd, d.Cd, W, V, method="scipy")  # python-control: predictor gain
    np.testing.assert_allclose(d.L_predictor, Lc, rtol=1e-8, atol=1e-12)
    np.testing.assert_allclose(d.L, d.L_predictor)  # the preset asks for the predictor form
    # current (filter) gain: P C'(C P C' + V)^-1 with the a-priori covariance
    St = sl.solve_discrete_are(d.Ad.T, d.Cd.T, d.Bd @ W @ d.Bd.T, V)
    Lf = St @ d.Cd.T @ np.linalg.inv(d.Cd @ St @ d.Cd.T + V)
    np.testing.assert_allclose(d.L_current, Lf, rtol=1e-8, atol=1e-12)
    np.testing.assert_allclose(d.L_predictor, d.Ad @ d.L_current, atol=1e-14)
    cur = design(
        preset.params,
        preset.control,
        ObserverSpec(preset.observer.process, preset.observer.sensor, "current"),
    )
    assert cur.observer == "current"
    np.testing.assert_allclose(cur.L, Lf, rtol=1e-8, atol=1e-12)
    np.testing.assert_allclose(
        np.sort(np.abs(cur.observer_poles)),
        np.sort(np.abs(np.linalg.eigvals((np.eye(9) - Lf @ d.Cd) @ d.Ad))),
        rtol=1e-8,
    )
    assert d.observer_spectral_radius < 1 and cur.observer_spectral_radius < 1


def test_coupled_fallback_agrees_with_axis_split(d):
    # one 9x9 Riccati solve (what a model coupling the axes would need) gives the per-axis solutions
    Q = np.diag(d.control.weights.Q)
    X = dm.solve_dare_stack(
        np.stack([d.Ad]), np.stack([(d.Bd / d.control.weights.R) @ d.Bd.T]), np.stack([Q])
    )[0]
    np.testing.assert_allclose(X, d.P, rtol=1e-9, atol=1e-9 * np.abs(X).max())
    assert dm.splits_per_axis(d.Ad, d.Bd)  # the structure design() relies on (linearise always gives it)
    Ad = d.Ad.copy()
    Ad[0, 1] = 1e-9  # a tiny coupling: no axis split any more
    assert not dm.splits_per_axis(Ad, d.Bd)


def test_design_is_immutable(d):
    with pytest.raises(ValueError, match="read-only"):
        d.K[0, 0] = 1.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        d.K = None  # type: ignore[misc]  # the point: a frozen field refuses assignment


@pytest.mark.parametrize(
    "Q,R,field",
    [
        ([-1] + [1] * 8, [1, 1, 1], "control.Q[0]"),
        ([1] * 9, [0, 1, 1], "control.R[0]"),
        ([1] * 9, [1, -1, 1], "control.R[1]"),
        ([np.nan] + [1] * 8, [1, 1, 1], "control.Q[0]"),
        ([1] * 8, [1, 1, 1], "control.Q"),
        ([0, 0, 0] + [1] * 6, [1, 1, 1], "control.Q"),
        ([1] * 9, [np.inf, 1, 1], "control.R[0]"),
    ],
)
def test_weights_that_are_not_definite_are_refused(Q, R, field):
    with pytest.raises(DesignError) as e:
        Weights(Q, R)
    assert e.value.field == field and e.value.expected


def test_undetectable_weights_raise_instead_of_nan():
    # q1 unweighted but w1 weighted: the q1 integrator mode is unobservable from Q on the unit circle
    p = Parameters()
    with pytest.raises(DesignError) as e:
        design(p, ControlSpec(weights=Weights([0, 1, 1, 1, 1, 1, 0, 0, 0], [1, 1, 1])))
    assert "stabilising" in e.value.expected


def test_uncontrollable_pair_raises():
    # k4 = 0 on z and no rotor drag (C_P tiny is still controllable); remove the arm length instead:
    # zero roll/pitch torque is not a physical parameter set, so build the check directly.
    A, B = linearise(Parameters().derived)
    B2 = B.copy()
    B2[6, 0] = 0.0  # u_x no longer reaches n_x
    assert not dm.is_controllable(A, B2)


def test_bad_sample_rate_and_limits():
    with pytest.raises(DesignError) as e:
        ControlSpec(fs=0.0)
    assert e.value.field == "control.fs"
    with pytest.raises(DesignError) as e:
        ControlSpec(u_max=[0.2, 0.2, 1.5])
    assert e.value.field == "control.u_max"
    with pytest.raises(DesignError) as e:
        ObserverSpec(form="kalman")
    assert e.value.field == "observer.form"


def test_faster_sampling_moves_poles_towards_one(preset):
    slow = design(
        preset.params, ControlSpec(100.0, preset.control.weights, preset.control.u_max), preset.observer
    )
    fast = design(
        preset.params, ControlSpec(1000.0, preset.control.weights, preset.control.u_max), preset.observer
    )
    assert slow.spectral_radius < fast.spectral_radius < 1
    # the same continuous closed loop: log(z) fs agrees roughly for the dominant pole
    assert np.log(slow.spectral_radius) * 100 == pytest.approx(np.log(fast.spectral_radius) * 1000, rel=0.15)
