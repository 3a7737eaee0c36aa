"""Continuous-time attitude dynamics of the seed, full and reduced, and the linearisation at hover.

Full model, state (q0, q1, q2, q3, wx, wy, wz, nx, ny, nz), input u = (ux, uy, uz):

    qdot = 1/2 q (x) (0, w)                                        (2.8a)
    wdot = Gamma_n n + Gamma_u u - I^-1 (w x (I w))                (2.9)
    ndot = k2 k1 u - k2 n                                           (2.6a)

Reduced model (2.14), state x = (q, w, n) with q the vector part and q0 = +sqrt(1 - |q|^2) (2.12):

    qdot = 1/2 M(q) w,  M(q) = q0 I + [q]x^T  ...as in (2.13)

Linearisation at q = 0, w = 0, n = 0, u = 0 (2.15) and the measurement matrix (2.16):

    A = [[0, I/2, 0], [0, 0, Gamma_n], [0, 0, -k2 I]],  B = [[0], [Gamma_u], [k2 k1 I]],  C = [I6 0]

and its zero-order-hold discretisation at a loop's sample period (`discretise`), the plant the
design (core/design.py) and the vehicle's own model check (core/gainset.py) both start from.
"""

from __future__ import annotations

import math

import numpy as np

from .params import Derived
from .quaternion import multiply

__all__ = [
    "STATE_NAMES",
    "STATE_LABELS",
    "INPUT_NAMES",
    "OUTPUT_NAMES",
    "FULL_STATE_NAMES",
    "full_dynamics",
    "reduced_dynamics",
    "M_matrix",
    "linearise",
    "discretise",
    "discretise_axes",
    "discretise_params",
    "C_D",
    "reduce_state",
    "expand_state",
]

STATE_NAMES = ("q1", "q2", "q3", "wx", "wy", "wz", "nx", "ny", "nz")
FULL_STATE_NAMES = ("q0",) + STATE_NAMES
#: Each state as a person reads it: the attitude states with the rotation they measure ("q1 roll").
STATE_LABELS = (
    tuple(f"{s} {axis}" for s, axis in zip(STATE_NAMES[:3], ("roll", "pitch", "yaw"), strict=True))
    + STATE_NAMES[3:]
)
#: The inputs u (differential throttle per axis, fractions of full throttle).
INPUT_NAMES = ("ux", "uy", "uz")
#: The measured outputs y = C_D x (2.16): the attitude and the body rates.
OUTPUT_NAMES = STATE_NAMES[:6]

C_D = np.hstack([np.eye(6), np.zeros((6, 3))])  # (2.16)
C_D.setflags(write=False)


def full_dynamics(x: np.ndarray, u: np.ndarray, d: Derived) -> np.ndarray:
    """Right-hand side of (2.8a), (2.9), (2.6a) for the 10-state full model.

    Parameters
    ----------
    x : ndarray (10,)
        Full state (q0, q1, q2, q3, wx, wy, wz, nx, ny, nz): unit quaternion (w, x, y, z), body
        rates (rad/s) and motor-speed deviations from hover per axis (rev/s).
    u : array_like (3,)
        Inputs (ux, uy, uz), fractions of full throttle (deviation from hover).
    d : Derived
        Gamma_n (rad/s^2 per rev/s), Gamma_u (rad/s^2 per unit input), inertia (kg m^2),
        k1 (rev/s per unit input), k2 (1/s).

    Returns
    -------
    ndarray (10,)
        dx/dt: (qdot (1/s), wdot (rad/s^2), ndot (rev/s^2)).
    """
    q, w, n = x[0:4], x[4:7], x[7:10]
    u = np.asarray(u, dtype=float)
    J = d.inertia  # the seed's I: principal inertias (kg m^2)
    qdot = 0.5 * multiply(q, np.concatenate([[0.0], w]))
    wdot = d.Gamma_n * n + d.Gamma_u * u - np.cross(w, J * w) / J
    ndot = d.k2 * d.k1 * u - d.k2 * n
    return np.concatenate([qdot, wdot, ndot])


def M_matrix(q: np.ndarray) -> np.ndarray:
    """M(q) of (2.13).

    Parameters
    ----------
    q : array_like (3,)
        Quaternion vector part (x, y, z), |q| <= 1; q0 = +sqrt(1 - |q|^2) (2.12).

    Returns
    -------
    ndarray (3, 3)
        M(q) = q0 I + [q]x^T, so that qdot = 1/2 M(q) w (2.14a).
    """
    q1, q2, q3 = q
    q0 = np.sqrt(max(0.0, 1.0 - q1 * q1 - q2 * q2 - q3 * q3))
    return np.array([[q0, -q3, q2], [q3, q0, -q1], [-q2, q1, q0]])


def reduced_dynamics(x: np.ndarray, u: np.ndarray, d: Derived) -> np.ndarray:
    """Right-hand side of the reduced 9-state model (2.14).

    Parameters
    ----------
    x : ndarray (9,)
        Reduced state (q1, q2, q3, wx, wy, wz, nx, ny, nz): quaternion vector part, body rates
        (rad/s) and motor-speed deviations from hover (rev/s).
    u : array_like (3,)
        Inputs (ux, uy, uz), fractions of full throttle (deviation from hover).
    d : Derived
        Gamma_n (rad/s^2 per rev/s), Gamma_u (rad/s^2 per unit input), inertia (kg m^2),
        k1 (rev/s per unit input), k2 (1/s).

    Returns
    -------
    ndarray (9,)
        dx/dt: (qdot (1/s), wdot (rad/s^2), ndot (rev/s^2)).
    """
    q, w, n = x[0:3], x[3:6], x[6:9]
    u = np.asarray(u, dtype=float)
    J = d.inertia  # the seed's I: principal inertias (kg m^2)
    qdot = 0.5 * M_matrix(q) @ w
    wdot = d.Gamma_n * n + d.Gamma_u * u - np.cross(w, J * w) / J
    ndot = d.k2 * d.k1 * u - d.k2 * n
    return np.concatenate([qdot, wdot, ndot])


def linearise(d: Derived) -> tuple[np.ndarray, np.ndarray]:
    """(A, B) of (2.15): the Jacobians of (2.14) at the hover equilibrium.

    Parameters
    ----------
    d : Derived
        Gamma_n (rad/s^2 per rev/s), Gamma_u (rad/s^2 per unit input), k1 (rev/s per unit
        input), k2 (1/s).

    Returns
    -------
    A : ndarray (9, 9)
        d(dx/dt)/dx at q = 0, w = 0, n = 0, u = 0 (1/s and the units of Gamma_n).
    B : ndarray (9, 3)
        d(dx/dt)/du there (rad/s^2 and rev/s^2 per unit input).
    """
    A = np.zeros((9, 9))
    A[0:3, 3:6] = 0.5 * np.eye(3)
    A[3:6, 6:9] = np.diag(d.Gamma_n)
    A[6:9, 6:9] = -d.k2 * np.eye(3)
    B = np.zeros((9, 3))
    B[3:6, :] = np.diag(d.Gamma_u)
    B[6:9, :] = d.k2 * d.k1 * np.eye(3)
    return A, B


def discretise(A: np.ndarray, B: np.ndarray, Ts: float) -> tuple[np.ndarray, np.ndarray]:
    """Zero-order-hold discretisation by the matrix exponential of the augmented system.

    Parameters
    ----------
    A : ndarray (n, n)
        Continuous-time state matrix (1/s), e.g. the A of (2.15).
    B : ndarray (n, m)
        Continuous-time input matrix (state units per second per input unit), e.g. the B of (2.15).
    Ts : float
        Sample period (s).

    Returns
    -------
    Ad : ndarray (n, n)
        expm(A Ts): the state transition over one sample (dimensionless per sample).
    Bd : ndarray (n, m)
        The integral of expm(A s) B over one sample, the input held constant (ZOH).
    """
    n, m = B.shape
    M = np.zeros((n + m, n + m))
    M[:n, :n] = A
    M[:n, n:] = B
    # lazy: scipy.linalg costs ~0.35 s CPU (2026-12-21); a fit or a review of a log loads this module
    # and the presets for their parameters, and only a design or a model check needs the exponential. A numpy Pade
    # expm agreed to 1e-15 but moved the integrators' eigenvalue 1 of Ad below 1, which the
    # vehicle's "observer spectral radius < 1" rule then let pass for L = 0 (tests/test_link_cli.py)
    import scipy.linalg

    E = scipy.linalg.expm(M * Ts)
    return E[:n, :n], E[:n, n:]


def reduce_state(x_full: np.ndarray) -> np.ndarray:
    """(q0, q, w, n) -> (q, w, n), flipping q to the q0 >= 0 hemisphere (2.12).

    Parameters
    ----------
    x_full : array_like (10,)
        Full state: quaternion (w, x, y, z), body rates (rad/s), motor-speed deviations (rev/s).

    Returns
    -------
    ndarray (9,)
        (q1, q2, q3, wx, wy, wz, nx, ny, nz), q negated when q0 < 0 (q and -q are one rotation).
    """
    x_full = np.asarray(x_full, dtype=float)
    sign = -1.0 if x_full[0] < 0.0 else 1.0
    return np.concatenate([sign * x_full[1:4], x_full[4:10]])


def expand_state(x: np.ndarray) -> np.ndarray:
    """(q, w, n) -> (q0, q, w, n) with the positive root q0 of (2.12).

    Parameters
    ----------
    x : array_like (9,)
        Reduced state: quaternion vector part, body rates (rad/s), motor-speed deviations (rev/s).

    Returns
    -------
    ndarray (10,)
        (q0, q1, q2, q3, wx, ...), q0 = sqrt(max(0, 1 - |q|^2)).
    """
    x = np.asarray(x, dtype=float)
    q0 = np.sqrt(max(0.0, 1.0 - float(x[0:3] @ x[0:3])))
    return np.concatenate([[q0], x])


# -- the closed-form ZOH of (2.15), per axis chain -------------------------------------------------
# One discretisation of the seed's model for the design and for every VehicleModel built from
# parameters (the vehicle's own, the tab's): a model id hashes the exact numbers, so the two must
# come from one function, not from two that agree to 1e-15.

_AXES = np.array([[0, 3, 6], [1, 4, 7], [2, 5, 8]])  # axis j's states (q_j, w_j, n_j)
_AXIS_ROWS = np.arange(3)[:, None]


def _scatter_axes(X: np.ndarray) -> np.ndarray:
    out = np.zeros((9, 9))
    out[_AXES[:, :, None], _AXES[:, None, :]] = X
    return out


def _lag_integrals(x: float) -> tuple[float, float, float]:
    """f1, f2, f3 of x = k2 Ts: the iterated integrals of the motor lag e^(-k2 s) over a sample, / Ts^n.

    f1 = (1 - e^-x) / x, f2 = (x - 1 + e^-x) / x^2, f3 = (x^2/2 - x + 1 - e^-x) / x^3. The closed
    forms cancel to a few digits for the small x of a fast loop (238 Hz, tau = 35 ms: x = 0.12), so
    below x = 1 they are summed as their Taylor series (f_m = sum_j (-x)^j / (j + m)!, 20 terms:
    the first one left out is below 1e-19 of the sum).
    """
    if x >= 1.0:
        em1 = math.expm1(-x)
        return -em1 / x, (x + em1) / (x * x), (0.5 * x * x - x - em1) / (x * x * x)
    f1 = f2 = f3 = 0.0
    term = 1.0  # (-x)^j / j!
    for j in range(20):
        f1 += term / (j + 1)
        f2 += term / ((j + 1) * (j + 2))
        f3 += term / ((j + 1) * (j + 2) * (j + 3))
        term *= -x / (j + 1)
    return f1, f2, f3


def discretise_axes(d: Derived, Ts: float) -> tuple[np.ndarray, np.ndarray]:
    """The exact ZOH of (2.15) in closed form, per axis: what `discretise` computes, without expm.

    Each axis j is the chain q_j <- w_j <- n_j <- u_j (qdot = w/2, wdot = Gamma_n n + Gamma_u u,
    ndot = -k2 n + k2 k1 u), whose matrix exponential is exact in terms of e^(-k2 Ts) and the
    integrals of `_lag_integrals`: with phi_m = Ts^m f_m,
    Ad_j = [[1, Ts/2, Gamma_n phi_2 / 2], [0, 1, Gamma_n phi_1], [0, 0, e^(-k2 Ts)]] and
    Bd_j = [Gamma_u Ts^2 / 4 + Gamma_n k2 k1 phi_3 / 2, Gamma_u Ts + Gamma_n k2 k1 phi_2, k1 (1 - e^(-k2 Ts))].
    Agrees with `discretise` to 1e-15 (tests/test_design.py) at a tenth of its cost.

    Parameters
    ----------
    d : Derived
        Gamma_n (rad/s^2 per rev/s), Gamma_u (rad/s^2 per unit input), k1 (rev/s per unit input),
        k2 (1/s).
    Ts : float
        Sample period (s).

    Returns
    -------
    a : ndarray (3, 3, 3)
        Per axis (roll, pitch, yaw) the block of Ad on (q_j, w_j, n_j).
    b : ndarray (3, 3)
        Per axis the column of Bd on (q_j, w_j, n_j) for u_j.
    """
    x = d.k2 * Ts
    f1, f2, f3 = _lag_integrals(x)
    g = np.asarray(d.Gamma_n, dtype=float)
    gu = np.asarray(d.Gamma_u, dtype=float)
    a = np.zeros((3, 3, 3))
    a[:, 0, 0] = a[:, 1, 1] = 1.0
    a[:, 0, 1] = 0.5 * Ts
    a[:, 0, 2] = 0.5 * Ts * Ts * f2 * g
    a[:, 1, 2] = Ts * f1 * g
    a[:, 2, 2] = 1.0 - x * f1  # e^-x
    b = np.empty((3, 3))
    k1 = d.k1
    b[:, 0] = 0.25 * Ts * Ts * gu + 0.5 * k1 * x * Ts * Ts * f3 * g
    b[:, 1] = Ts * gu + k1 * x * Ts * f2 * g
    b[:, 2] = k1 * x * f1
    return a, b


def discretise_params(d: Derived, Ts: float) -> tuple[np.ndarray, np.ndarray]:
    """Ad, Bd of (2.15) at Ts by the closed form of `discretise_axes`, as full matrices.

    Parameters
    ----------
    d : Derived
        Gamma_n, Gamma_u, k1, k2 of the airframe (SI units, as `discretise_axes`).
    Ts : float
        Sample period (s).

    Returns
    -------
    Ad : ndarray (9, 9)
        The state transition over one sample.
    Bd : ndarray (9, 3)
        The input matrix over one sample, the input held constant (ZOH).
    """
    a, b = discretise_axes(d, Ts)
    Bd = np.zeros((9, 3))
    Bd[_AXES, _AXIS_ROWS] = b
    return _scatter_axes(a), Bd
