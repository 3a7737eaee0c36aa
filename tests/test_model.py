"""Nonlinear models (2.6a), (2.8a), (2.9), (2.14) and the linearisation (2.15)."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from eagle_tuner.core import quaternion as qt
from eagle_tuner.core.model import (
    C_D,
    M_matrix,
    expand_state,
    full_dynamics,
    linearise,
    reduce_state,
    reduced_dynamics,
)
from eagle_tuner.core.params import Parameters

D = Parameters().derived
rng = np.random.default_rng(3)


def _numeric_jacobian(f, x, u, eps=1e-7):
    J = np.zeros((len(f(x, u)), len(x)))
    for i in range(len(x)):
        dx = np.zeros_like(x)
        dx[i] = eps
        J[:, i] = (f(x + dx, u) - f(x - dx, u)) / (2 * eps)
    return J


def test_analytic_linearisation_matches_numerical_jacobian_at_hover():
    A, B = linearise(D)  # (2.15)

    def f(x, u):
        return reduced_dynamics(x, u, D)

    x0, u0 = np.zeros(9), np.zeros(3)
    np.testing.assert_allclose(_numeric_jacobian(f, x0, u0), A, atol=1e-7)

    def g(u, x):
        return reduced_dynamics(x, u, D)

    Bn = np.column_stack([(g(u0 + e, x0) - g(u0 - e, x0)) / 2e-7 for e in np.eye(3) * 1e-7])
    np.testing.assert_allclose(Bn, B, rtol=1e-6, atol=1e-6)
    assert np.allclose(A[0:3, 3:6], 0.5 * np.eye(3)) and np.allclose(A[6:9, 6:9], -D.k2 * np.eye(3))
    np.testing.assert_array_equal(C_D, np.hstack([np.eye(6), np.zeros((6, 3))]))  # (2.16)


def test_equilibrium_is_hover():
    assert np.all(full_dynamics(np.r_[1.0, np.zeros(9)], np.zeros(3), D) == 0)
    assert np.all(reduced_dynamics(np.zeros(9), np.zeros(3), D) == 0)


def test_quaternion_rate_matches_2_10_and_2_13():
    for _ in range(20):
        q = qt.normalise(rng.normal(size=4))
        q[0] = abs(q[0])
        w = rng.normal(size=3)
        qdot = full_dynamics(np.r_[q, w, np.zeros(3)], np.zeros(3), D)[0:4]
        assert qdot[0] == pytest.approx(-0.5 * w @ q[1:])  # (2.10a)
        np.testing.assert_allclose(qdot[1:], -0.5 * np.cross(w, q[1:]) + 0.5 * q[0] * w)  # (2.10b)
        np.testing.assert_allclose(qdot[1:], 0.5 * M_matrix(q[1:]) @ w)  # (2.13)


def test_full_and_reduced_models_agree_while_unit():
    x0 = np.r_[qt.from_rpy(0.2, -0.1, 0.3), 0.3, -0.2, 0.2, 0.2, -0.3, 0.1]

    def u(t):
        return 0.001 * np.array([np.sin(3 * t), np.cos(2 * t), np.sin(t)])

    full = solve_ivp(
        lambda t, x: full_dynamics(x, u(t), D), (0, 2), x0, rtol=1e-11, atol=1e-12, dense_output=True
    )
    red = solve_ivp(
        lambda t, x: reduced_dynamics(x, u(t), D),
        (0, 2),
        reduce_state(x0),
        rtol=1e-11,
        atol=1e-12,
        dense_output=True,
    )
    for t in np.linspace(0, 2, 21):
        xf = full.sol(t)
        assert xf[0] > 0.3  # stays on the q0 > 0 branch of (2.12)
        np.testing.assert_allclose(reduce_state(xf), red.sol(t), atol=1e-8)
    np.testing.assert_allclose(expand_state(reduce_state(x0)), x0, atol=1e-15)


def test_unit_norm_is_preserved_over_a_long_integration():
    x0 = np.r_[qt.from_rpy(0.5, 0.4, -1.0), 2.0, -1.0, 3.0, 0.0, 0.0, 0.0]
    sol = solve_ivp(
        lambda t, x: full_dynamics(x, np.zeros(3), D),
        (0, 60),
        x0,
        rtol=1e-10,
        atol=1e-12,
        t_eval=np.linspace(0, 60, 200),
    )
    norms = np.linalg.norm(sol.y[0:4], axis=0)
    assert np.max(np.abs(norms - 1)) < 1e-7
    # torque-free rotation conserves the angular momentum magnitude |I w|
    L = np.linalg.norm(D.inertia[:, None] * sol.y[4:7], axis=0)
    assert np.ptp(L) < 1e-7 * L[0]
