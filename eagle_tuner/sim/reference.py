"""The readable twin of sim/kernel.py: the same sampled-data loop in plain numpy, for the tests.

It uses core.model.full_dynamics for (2.8a), (2.9), (2.6a) (plus the disturbance torque I^-1 tau),
core.quaternion.error for the attitude error and core.params.MOTOR_MIX for the physical limit, and
takes the very same `simulate.Prepared` inputs (noise drawn outside), so the compiled path can be
held to it at 1e-9. Every step of the kernel's module doc is here, step 8 too (entries below
`kernel.TINY` flushed to zero), so both hold the same exact zeros. About 1000x slower: never used
on a hot path.
"""

from __future__ import annotations

import numpy as np

from ..core.model import C_D, full_dynamics
from ..core.params import MOTOR_MIX, Derived
from ..core.quaternion import error, multiply
from .columns import TINY
from .plant import SATURATION_MODES
from .result import SimResult
from .runner import Prepared, make_result

__all__ = ["simulate_reference", "saturate", "integrate_exact_linear", "integrate_rk4", "INTEGRATORS"]


def saturate(u: np.ndarray, mode: str, u_max: np.ndarray, u_hover: float) -> tuple[np.ndarray, np.ndarray]:
    """(u limited, per-axis bool 'was limited'): u_max clips per axis; physical clips motor throttles.

    Parameters
    ----------
    u : array_like (3,)
        Commanded inputs (ux, uy, uz), fractions of full throttle (deviation from hover).
    mode : {"none", "u_max", "physical", "both"}
        Where to limit (sim/kernel.py, step 4); "both" applies u_max, then the motors' range.
    u_max : ndarray (3,)
        Per-axis limits (fractions of full throttle).
    u_hover : float
        Hover throttle u_h = n_h / k1 of each motor (fraction of full throttle).

    Returns
    -------
    u : ndarray (3,)
        The inputs after limiting.
    limited : ndarray (3,) of bool
        Which axes were changed by a limit.
    """
    u = np.array(u, dtype=float)
    hit = np.zeros(3, dtype=bool)
    if mode in ("u_max", "both"):
        limited = np.clip(u, -u_max, u_max)
        hit |= limited != u
        u = limited
    if mode in ("physical", "both"):
        throttle = u_hover + MOTOR_MIX @ u
        clipped = np.clip(throttle, 0.0, 1.0)
        if np.any(clipped != throttle):
            # The X mix's columns are orthogonal with norm 2: MOTOR_MIX' / 4 is its left inverse.
            back = MOTOR_MIX.T @ (clipped - u_hover) / 4.0
            hit |= np.abs(back - u) > 1e-12
            u = back
    return u, hit


def integrate_exact_linear(
    x: np.ndarray, u: np.ndarray, tau: np.ndarray, d: Derived, Ts: float, substeps: int
) -> np.ndarray:
    """One sample of (2.8a), (2.9), (2.6a), u and tau held: the kernel's integrator (its step 6).

    The linear part is solved exactly: the motors relax towards a = k1 u, n(s) = a + (n - a) e^(-k2 s),
    and the rates without their gyroscopic term follow w_lin(s) = w + c s + Gamma_n (n - a)
    (1 - e^(-k2 s)) / k2 with c = Gamma_n a + Gamma_u u + I^-1 tau. Classical RK4 integrates the
    rest, q and the gyroscopic part z = w - w_lin (z(0) = 0), in `substeps` steps; q is renormalised.

    Parameters
    ----------
    x : ndarray (10,)
        (q0..q3, w in rad/s, n in rev/s) at the start of the sample.
    u : ndarray (3,)
        Applied input (fractions of full throttle).
    tau : ndarray (3,)
        Disturbance torque (N m).
    d : Derived
        The plant's constants.
    Ts : float
        Sample period (s).
    substeps : int
        RK4 steps over Ts.

    Returns
    -------
    ndarray (10,)
        The state at the end of the sample.
    """
    inv_i = 1.0 / d.inertia
    a = d.k1 * u
    c = d.Gamma_n * a + d.Gamma_u * u + tau * inv_i
    h = Ts / substeps
    q, w, n = x[0:4], x[4:7], x[7:10]
    for _ in range(substeps):

        def w_lin(s: float, w: np.ndarray = w, n: np.ndarray = n) -> np.ndarray:
            return w + c * s + d.Gamma_n * (n - a) / d.k2 * -np.expm1(-d.k2 * s)

        def f(s: float, q: np.ndarray, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            ws = w_lin(s) + z
            return 0.5 * multiply(q, np.concatenate([[0.0], ws])), -np.cross(ws, d.inertia * ws) * inv_i

        z = np.zeros(3)
        k1q, k1z = f(0.0, q, z)
        k2q, k2z = f(0.5 * h, q + 0.5 * h * k1q, z + 0.5 * h * k1z)
        k3q, k3z = f(0.5 * h, q + 0.5 * h * k2q, z + 0.5 * h * k2z)
        k4q, k4z = f(h, q + h * k3q, z + h * k3z)
        q = q + h / 6.0 * (k1q + 2.0 * k2q + 2.0 * k3q + k4q)
        z = z + h / 6.0 * (k1z + 2.0 * k2z + 2.0 * k3z + k4z)
        w, n = w_lin(h) + z, a + (n - a) * np.exp(-d.k2 * h)
    return np.concatenate([q / np.linalg.norm(q), w, n])


def integrate_rk4(
    x: np.ndarray, u: np.ndarray, tau: np.ndarray, d: Derived, Ts: float, substeps: int
) -> np.ndarray:
    """The integrator before `integrate_exact_linear`: classical RK4 on all ten states.

    Kept to measure the kernel's integrator against (tests/test_sim.py, docs/simulator.md): at
    4 substeps it was the simulator's default. Arguments and result as `integrate_exact_linear`.

    Parameters
    ----------
    x : ndarray (10,)
        (q0..q3, w in rad/s, n in rev/s) at the start of the sample.
    u : ndarray (3,)
        Applied input (fractions of full throttle).
    tau : ndarray (3,)
        Disturbance torque (N m).
    d : Derived
        The plant's constants.
    Ts : float
        Sample period (s).
    substeps : int
        RK4 steps over Ts.

    Returns
    -------
    ndarray (10,)
        The state at the end of the sample.
    """
    inv_i = 1.0 / d.inertia

    def f(z: np.ndarray) -> np.ndarray:
        dz = full_dynamics(z, u, d)
        dz[4:7] += tau * inv_i  # a torque disturbance on (2.9)
        return dz

    h = Ts / substeps
    for _ in range(substeps):
        k1 = f(x)
        k2 = f(x + 0.5 * h * k1)
        k3 = f(x + 0.5 * h * k2)
        k4 = f(x + h * k3)
        x = x + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    x[0:4] /= np.linalg.norm(x[0:4])
    return x


INTEGRATORS = {"exact-linear": integrate_exact_linear, "rk4": integrate_rk4}


def simulate_reference(
    pr: Prepared, *, omega_check: bool = True, integrator: str = "exact-linear"
) -> SimResult:
    """The loop of sim/kernel.py's module doc, written for reading.

    The numpy twin of the compiled kernel: the tests hold the two to 1e-9 on the same inputs.

    Parameters
    ----------
    pr : Prepared
        A run assembled by `sim.runner.prepare` (plant, controller, reference, noise, options).
    omega_check : bool
        Count the run as diverged once |w| exceeds the options' rate limit (rad/s), as the kernel does.
    integrator : {"exact-linear", "rk4"}
        "exact-linear" is the kernel's (`integrate_exact_linear`); "rk4" the classical RK4 it
        replaced (`integrate_rk4`), to measure the kernel against.

    Returns
    -------
    SimResult
        The same fields as `sim.simulate` returns for `pr`.
    """
    step = INTEGRATORS[integrator]
    d = pr.params.derived
    c = pr.controller
    Ad, Bd, K, L = (np.asarray(a, dtype=float) for a in (c.Ad, c.Bd, c.K, c.L))
    u_max = np.asarray(c.u_max, dtype=float)
    mode = SATURATION_MODES[pr.sat]
    n = pr.t.size
    X, XH, U, S = np.empty((n, 10)), np.empty((n, 9)), np.empty((n, 3)), np.zeros(n, dtype=np.uint8)
    x, xh, u_prev = pr.x0.copy(), pr.xh0.copy(), np.zeros(3)
    for k in range(n):
        X[k] = x
        s = 1.0 if x[0] >= 0.0 else -1.0
        y = np.concatenate([s * x[1:4], x[4:7]]) + pr.noise[k, :6]
        if pr.obs == 0:
            xe = np.concatenate([s * x[1:4], x[4:10]])
        elif pr.obs == 1:
            xe = xh
        else:
            xe = xh + L @ (y - C_D @ xh)
        q_hat = np.concatenate([[np.sqrt(max(0.0, 1.0 - xe[0:3] @ xe[0:3]))], xe[0:3]])
        e = np.concatenate([error(pr.qref[k], q_hat)[1:], xe[3:9]])
        u, hit = saturate(-K @ e, mode, u_max, d.u_hover)
        XH[k], U[k], S[k] = xe, u, int(np.sum(hit * (1 << np.arange(3))))
        if pr.obs == 1:
            xh = Ad @ xh + Bd @ u + L @ (y - C_D @ xh)
        elif pr.obs == 2:
            xh = Ad @ xe + Bd @ u
        else:
            xh = xe
        applied = u_prev if pr.delay else u
        u_prev = u
        x = step(x, applied + pr.noise[k, 6:9], pr.torque[k], d, pr.Ts, pr.substeps)
        bad = not (np.all(np.isfinite(x)) and np.all(np.isfinite(xh)))
        if not bad:  # kernel step 8: entries below TINY are physically zero and are flushed to it
            x[np.abs(x) < TINY] = 0.0
            xh[np.abs(xh) < TINY] = 0.0
        if bad or (omega_check and np.linalg.norm(x[4:7]) > pr.omega_limit):
            return make_result(pr, X[: k + 1], XH[: k + 1], U[: k + 1], S[: k + 1], True)
    return make_result(pr, X, XH, U, S, False)
