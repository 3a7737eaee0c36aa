"""Compiled (numba) sampled-data loop: one control sample, a whole run, and a parallel batch.

The readable twin of this file is `sim/reference.py` (numpy, `core.model.full_dynamics`); the tests
hold the two to 1e-9 on the same inputs. Everything here is written out in scalars because that is
what makes it ~1000x faster than numpy per step (docs/simulator.md).

One control sample k (plant state x = (q0..q3, w, n) at t_k, vectors of `sim/plant.py`):

1. Measure y[k] = (s q1, s q2, s q3, w) + v[k], s = sign(q0) so q0 >= 0 as in (2.12), v ~ N(0, sensor).
2. Estimate: full-state uses the true reduced state; ``predictor`` uses xhat[k|k-1];
   ``current`` uses xhat[k|k] = xhat[k|k-1] + L (y[k] - Cd xhat[k|k-1])       (docs/protocol.md)
3. Error e = (vec(q_e), w_hat, n_hat), q_e = q_ref* (x) q_hat, sign so q_e0 >= 0 (core.quaternion.error),
   q_hat = (sqrt(1 - |q|^2), q) from the estimate (2.12); u[k] = -K e.
4. Saturate: ``u_max`` clips each axis to +-u_max; ``physical`` clips each motor's throttle
   u_h + MOTOR_MIX @ u to [0, 1] and recovers u = MOTOR_MIX' (throttle - u_h) / 4 (the columns of the
   X mix are orthogonal with norm 2, so this is the least-squares inverse and exact when nothing clips).
5. Observer update: predictor xhat[k+1] = Ad xhat + Bd u + L (y - Cd xhat); current
   xhat[k+1|k] = Ad xhat[k|k] + Bd u. The observer is fed the saturated u, the command really sent.
6. Apply u (or u[k-1] with the one-sample computation delay) plus process noise w[k], held (ZOH) over
   [t_k, t_k+1) with the torque disturbance, integrating (2.8a), (2.9), (2.6a): the motors and the
   rates' linear part in closed form, classical RK4 in `substeps` fixed steps on q and the
   gyroscopic part of w (`_integrate`; within 1e-8 in q of RK4 on all ten states at 4 substeps,
   docs/simulator.md); renormalise q.
7. Diverged if any state or estimate is not finite or |w| exceeds the limit.
8. Flush to zero every state and estimate entry below TINY (1e-100) in magnitude. A noise-free run
   decays towards the equilibrium geometrically; left alone its entries reach subnormal floats
   (below 2.2e-308) after a few hundred seconds, and every operation on a subnormal costs ~100x a
   normal one: a 505 s noise-free run cost 36x per second what a 5 s run did. 1e-100 (of a
   quaternion component, a rate in rad/s, a motor speed in rps) is physically zero, and the
   products the next sample forms of two or three such entries stay normal floats.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np
from numba import njit, prange

from .columns import (
    M_OVERSHOOT,
    M_PEAK_ERR,
    M_PEAK_U,
    M_RISE,
    M_SATURATED,
    M_SETTLING,
    M_SSE,
    METRIC_FIELDS,
    N_METRICS,
    TINY,
)

__all__ = [
    "integration_constants",
    "sample_step",
    "run",
    "run_batch",
    "axis_metrics",
    "run_metrics",
    "run_measured",
    "run_twin",
    "rpy_deg",
    "METRIC_FIELDS",
    "N_METRICS",
    "M_RISE",
    "M_OVERSHOOT",
    "M_SETTLING",
    "M_SSE",
    "M_PEAK_ERR",
    "M_PEAK_U",
    "M_SATURATED",
    "TINY",
]

if TYPE_CHECKING:
    from numpy.typing import NDArray

    #: A float array (the plant, controller, state and noise vectors and the output rows).
    F64 = NDArray[np.float64]
    #: Saturation bits, as uint8 rows or as the float copy the metrics pass take.
    Bits = NDArray[np.uint8] | NDArray[np.float64]
    F3 = tuple[float, float, float]
    F4 = tuple[float, float, float, float]
    F6 = tuple[float, float, float, float, float, float]
    F9 = tuple[float, float, float, float, float, float, float, float, float]
    F10 = tuple[float, float, float, float, float, float, float, float, float, float]

# The metric columns and TINY are stated in sim/columns.py (numba-free: sim.metrics and the C
# kernel read them too). numba compiles them into the cached machine code and keys that cache on
# this file alone, so they are checked here: a change there fails at import until this file, and
# with it the cache, changes too.
_CACHED_WITH = (
    ("rise_s", "overshoot_pct", "settling_s", "sse_deg", "peak_err_deg", "peak_u", "saturated"),
    1e-100,
)
if (METRIC_FIELDS, TINY) != _CACHED_WITH:
    raise ImportError(
        f"sim/columns.py states {(METRIC_FIELDS, TINY)}, sim/kernel.py was cached with {_CACHED_WITH}: "
        "update _CACHED_WITH in sim/kernel.py (numba's cache is keyed on that file)"
    )
# nogil: a 0.4 ms run (or eight simulated vehicles on their threads) does not hold up the app's other
# threads. error_model="numpy": no zero-division checks and branches in the RK4 stages. fastmath is
# limited to FMA contraction: full fastmath would let LLVM assume no NaN and drop the isfinite checks.
_JIT: dict[str, Any] = dict(cache=True, nogil=True, error_model="numpy", fastmath={"contract"})
# Functions that allocate nothing compile without numba's runtime (sample_step says why).
_NO_RUNTIME: dict[str, Any] = dict(_JIT, _nrt=False)


@njit(inline="always", **_JIT)
def integration_constants(pc: F64, Ts: float, substeps: int) -> F3:
    """The integration step and the motor-lag factors of a plant, formed once per run.

    The motors' first-order lag (2.6a) over a half and a whole step: two exp calls per sample would
    cost a fifth of the integration. expm1 keeps them exact for small k2 h.

    Parameters
    ----------
    pc : ndarray (34,)
        Plant vector (sim/plant.py); pc[10] is k2 (1/s).
    Ts : float
        Sample period (s).
    substeps : int
        Integration steps per sample.

    Returns
    -------
    tuple of 3 float
        h = Ts / substeps (s), e1 = 1 - exp(-k2 h / 2), e2 = 1 - exp(-k2 h).
    """
    h = Ts / substeps
    return h, -math.expm1(-0.5 * pc[10] * h), -math.expm1(-pc[10] * h)


@njit(inline="always", **_JIT)
def _qdot(q0: float, q1: float, q2: float, q3: float, wx: float, wy: float, wz: float) -> F4:
    """(2.8a) qdot = 1/2 q (x) (0, w)."""
    return (
        0.5 * (-(q1 * wx + q2 * wy + q3 * wz)),
        0.5 * (q0 * wx + (q2 * wz - q3 * wy)),
        0.5 * (q0 * wy + (q3 * wx - q1 * wz)),
        0.5 * (q0 * wz + (q1 * wy - q2 * wx)),
    )


@njit(inline="always", **_JIT)
def _integrate(x: F64, u: F3, tq: F3, pc: F64, substeps: int, ic: F3) -> F10:
    """One sample of (2.8a), (2.9), (2.6a) with u and tq held (ZOH): module doc, step 6.

    The linear part is solved exactly: with a = k1 u the motors' target, n(s) = a + (n - a) e^(-k2 s)
    and w_lin(s) = w + c s + Gamma_n (n - a) (1 - e^(-k2 s)) / k2, c = Gamma_n a + Gamma_u u + I^-1 tau.
    Classical RK4 integrates what is left, q and the gyroscopic part z of w (w = w_lin + z,
    zdot = -I^-1 (w x I w), z(0) = 0), `substeps` steps of h; q is renormalised at the end.
    x (10,) is read, the state at the end of the sample returned as a 10-tuple; u and tq are
    3-tuples (fractions of full throttle, N m); ic is `integration_constants`. Scalars throughout,
    so LLVM keeps every stage in registers.
    """
    h, e1, e2 = ic
    hh = 0.5 * h
    h6 = h / 6.0
    q0, q1, q2, q3 = x[0], x[1], x[2], x[3]
    wx, wy, wz = x[4], x[5], x[6]
    nx, ny, nz = x[7], x[8], x[9]
    k1 = pc[9]
    ax, ay, az = k1 * u[0], k1 * u[1], k1 * u[2]
    cx = pc[0] * ax + pc[3] * u[0] + tq[0] * pc[25]
    cy = pc[1] * ay + pc[4] * u[1] + tq[1] * pc[26]
    cz = pc[2] * az + pc[5] * u[2] + tq[2] * pc[27]
    gx, gy, gz = pc[28], pc[29], pc[30]
    for _ in range(substeps):
        # w_lin at the half step and the end of this step
        bx, by, bz = pc[31] * (nx - ax), pc[32] * (ny - ay), pc[33] * (nz - az)
        mx, my, mz = wx + hh * cx + e1 * bx, wy + hh * cy + e1 * by, wz + hh * cz + e1 * bz
        fx, fy, fz = wx + h * cx + e2 * bx, wy + h * cy + e2 * by, wz + h * cz + e2 * bz
        # stage 1 (z = 0: w itself)
        d1 = _qdot(q0, q1, q2, q3, wx, wy, wz)
        z1x, z1y, z1z = gx * wy * wz, gy * wz * wx, gz * wx * wy
        # stage 2
        vx, vy, vz = mx + hh * z1x, my + hh * z1y, mz + hh * z1z
        d2 = _qdot(q0 + hh * d1[0], q1 + hh * d1[1], q2 + hh * d1[2], q3 + hh * d1[3], vx, vy, vz)
        z2x, z2y, z2z = gx * vy * vz, gy * vz * vx, gz * vx * vy
        # stage 3
        vx, vy, vz = mx + hh * z2x, my + hh * z2y, mz + hh * z2z
        d3 = _qdot(q0 + hh * d2[0], q1 + hh * d2[1], q2 + hh * d2[2], q3 + hh * d2[3], vx, vy, vz)
        z3x, z3y, z3z = gx * vy * vz, gy * vz * vx, gz * vx * vy
        # stage 4
        vx, vy, vz = fx + h * z3x, fy + h * z3y, fz + h * z3z
        d4 = _qdot(q0 + h * d3[0], q1 + h * d3[1], q2 + h * d3[2], q3 + h * d3[3], vx, vy, vz)
        z4x, z4y, z4z = gx * vy * vz, gy * vz * vx, gz * vx * vy
        q0 = q0 + h6 * (d1[0] + 2.0 * d2[0] + 2.0 * d3[0] + d4[0])
        q1 = q1 + h6 * (d1[1] + 2.0 * d2[1] + 2.0 * d3[1] + d4[1])
        q2 = q2 + h6 * (d1[2] + 2.0 * d2[2] + 2.0 * d3[2] + d4[2])
        q3 = q3 + h6 * (d1[3] + 2.0 * d2[3] + 2.0 * d3[3] + d4[3])
        wx = fx + h6 * (z1x + 2.0 * z2x + 2.0 * z3x + z4x)
        wy = fy + h6 * (z1y + 2.0 * z2y + 2.0 * z3y + z4y)
        wz = fz + h6 * (z1z + 2.0 * z2z + 2.0 * z3z + z4z)
        nx, ny, nz = nx - e2 * (nx - ax), ny - e2 * (ny - ay), nz - e2 * (nz - az)
    iq = 1.0 / math.sqrt(q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3)
    return (q0 * iq, q1 * iq, q2 * iq, q3 * iq, wx, wy, wz, nx, ny, nz)


@njit(inline="always", **_JIT)
def _dot3(a: F64, o: int, v0: float, v1: float, v2: float) -> float:
    """a[o] v0 + a[o+1] v1 + a[o+2] v2."""
    return a[o] * v0 + a[o + 1] * v1 + a[o + 2] * v2


@njit(inline="always", **_JIT)
def _dot6(a: F64, o: int, v: F6) -> float:
    """a[o:o+6] . v (v a 6-tuple) as two partial sums: half the dependent chain of one."""
    return _dot3(a, o, v[0], v[1], v[2]) + _dot3(a, o + 3, v[3], v[4], v[5])


@njit(inline="always", **_JIT)
def _dot9(a: F64, o: int, v: F9) -> float:
    """a[o:o+9] . v (v a 9-tuple) as three partial sums."""
    return (_dot3(a, o, v[0], v[1], v[2]) + _dot3(a, o + 3, v[3], v[4], v[5])) + _dot3(
        a, o + 6, v[6], v[7], v[8]
    )


@njit(inline="always", **_JIT)
def _then3(acc: float, a: F64, o: int, v0: float, v1: float, v2: float) -> float:
    """acc + a[o:o+3] . (v0, v1, v2), the v terms added last (they arrive last: the input u)."""
    return ((acc + a[o] * v0) + a[o + 1] * v1) + a[o + 2] * v2


@njit(inline="always", **_JIT)
def _flush(v: float) -> float:
    """0 for an entry below TINY in magnitude (module doc, step 8), else the entry."""
    return 0.0 if abs(v) < TINY else v


# _nrt=False (numba's own string code uses it the same way): this function allocates nothing, and
# without the runtime numba wraps every call in atomic reference-count updates of its array
# arguments. Those updates were a fifth of a 5 s run (0.36 -> 0.28 ms, bench_sim.py). Every
# intermediate is a scalar or a tuple, never a scratch array: LLVM cannot tell that two arrays do
# not overlap, so each value stored to scratch and read back cost a store-to-load round trip on
# the sample's dependent chain (measurement -> estimate -> u -> integration). Not inlined at numba's
# level: compiled once and called by the five kernels below, it kept the first compile at 35 s
# (inlined into each: 200 s; the code before: 81 s, all at load 8-13) for 2 % of a 5 s run.
@njit(**_NO_RUNTIME)
def sample_step(
    x: F64,
    xh: F64,
    up: F64,
    ctrl: F64,
    pc: F64,
    obs: int,
    sat: int,
    delay: bool,
    substeps: int,
    ic: F3,
    wlim: float,
    qref: F64,
    noise: F64,
    tq: F64,
    k: int,
    rec: F64,
) -> bool:
    """One control sample (module doc, steps 1-8) with row k of qref (., 4), noise (., 9), tq (., 3).

    Updates x, xh, up in place. ctrl: Ad [0:81], Bd [81:108], K [108:135], L [135:189],
    u_max [189:192], the per-axis flag [192] (sim/plant.py).

    Parameters
    ----------
    x : ndarray (10,)
        Plant state (q0..q3, w in rad/s, n in rev/s) at t_k; becomes the state at t_k+1.
    xh : ndarray (9,)
        Observer state; becomes the next estimate.
    up : ndarray (3,)
        The previous sample's input (used with `delay`); becomes this sample's.
    ctrl : ndarray (193,)
        Controller vector.
    pc : ndarray (34,)
        Plant vector.
    obs, sat : int
        Observer code (sim/plant.py `observer_code`) and saturation code (`saturation_code`).
    delay : bool
        Apply the previous sample's input (one-sample computation delay).
    substeps : int
        Integration steps per sample (step 6).
    ic : tuple of 3 float
        `integration_constants(pc, Ts, substeps)`: the step (s) and the motor-lag factors.
    wlim : float
        Body-rate limit |w| (rad/s) beyond which the loop counts as diverged.
    qref, noise, tq : ndarray
        Rows (w, x, y, z), (sensor 6, process 3) and torque (N m); row k is used.
    k : int
        Sample index.
    rec : ndarray (13,)
        Receives the estimate used (9), u after saturation (3, fractions of full throttle) and the
        saturation bits (bit j = axis j was limited).

    Returns
    -------
    bool
        True if the loop diverged in this sample.
    """
    # 1. measurement, on the q0 >= 0 side (2.12)
    s = 1.0 if x[0] >= 0.0 else -1.0
    p1, p2, p3 = s * x[1], s * x[2], s * x[3]
    y = (
        p1 + noise[k, 0],
        p2 + noise[k, 1],
        p3 + noise[k, 2],
        x[4] + noise[k, 3],
        x[5] + noise[k, 4],
        x[6] + noise[k, 5],
    )
    # 2. the estimate the controller uses, and the innovation y - Cd xhat[k|k-1]
    xp = (xh[0], xh[1], xh[2], xh[3], xh[4], xh[5], xh[6], xh[7], xh[8])
    inn = (y[0] - xp[0], y[1] - xp[1], y[2] - xp[2], y[3] - xp[3], y[4] - xp[4], y[5] - xp[5])
    # every entry coupling two axes is exactly zero (sim/plant.py): the sums over one axis's states
    axes = ctrl[192] != 0.0
    if obs == 0:
        xe = (p1, p2, p3, x[4], x[5], x[6], x[7], x[8], x[9])
    elif obs == 1:
        xe = xp
    elif axes:
        xe = (
            xp[0] + (ctrl[135] * inn[0] + ctrl[138] * inn[3]),
            xp[1] + (ctrl[142] * inn[1] + ctrl[145] * inn[4]),
            xp[2] + (ctrl[149] * inn[2] + ctrl[152] * inn[5]),
            xp[3] + (ctrl[153] * inn[0] + ctrl[156] * inn[3]),
            xp[4] + (ctrl[160] * inn[1] + ctrl[163] * inn[4]),
            xp[5] + (ctrl[167] * inn[2] + ctrl[170] * inn[5]),
            xp[6] + (ctrl[171] * inn[0] + ctrl[174] * inn[3]),
            xp[7] + (ctrl[178] * inn[1] + ctrl[181] * inn[4]),
            xp[8] + (ctrl[185] * inn[2] + ctrl[188] * inn[5]),
        )
    else:
        xe = (
            xp[0] + _dot6(ctrl, 135, inn),
            xp[1] + _dot6(ctrl, 141, inn),
            xp[2] + _dot6(ctrl, 147, inn),
            xp[3] + _dot6(ctrl, 153, inn),
            xp[4] + _dot6(ctrl, 159, inn),
            xp[5] + _dot6(ctrl, 165, inn),
            xp[6] + _dot6(ctrl, 171, inn),
            xp[7] + _dot6(ctrl, 177, inn),
            xp[8] + _dot6(ctrl, 183, inn),
        )
    # 3. error quaternion q_e = q_ref* (x) q_hat, vector part, q_e0 >= 0; u = -K e
    a1, a2, a3 = xe[0], xe[1], xe[2]
    a0 = math.sqrt(max(0.0, 1.0 - (a1 * a1 + a2 * a2 + a3 * a3)))
    r0, r1, r2, r3 = qref[k, 0], qref[k, 1], qref[k, 2], qref[k, 3]
    e0 = r0 * a0 + (r1 * a1 + r2 * a2 + r3 * a3)
    e1 = r0 * a1 - a0 * r1 - (r2 * a3 - r3 * a2)
    e2 = r0 * a2 - a0 * r2 - (r3 * a1 - r1 * a3)
    e3 = r0 * a3 - a0 * r3 - (r1 * a2 - r2 * a1)
    if e0 < 0.0:
        e1, e2, e3 = -e1, -e2, -e3
    # the rate and motor terms first: they do not wait for the square root
    if axes:
        u0 = -((ctrl[111] * xe[3] + ctrl[114] * xe[6]) + ctrl[108] * e1)
        u1 = -((ctrl[121] * xe[4] + ctrl[124] * xe[7]) + ctrl[118] * e2)
        u2 = -((ctrl[131] * xe[5] + ctrl[134] * xe[8]) + ctrl[128] * e3)
    else:
        u0 = -_then3(
            _dot3(ctrl, 111, xe[3], xe[4], xe[5]) + _dot3(ctrl, 114, xe[6], xe[7], xe[8]),
            ctrl,
            108,
            e1,
            e2,
            e3,
        )
        u1 = -_then3(
            _dot3(ctrl, 120, xe[3], xe[4], xe[5]) + _dot3(ctrl, 123, xe[6], xe[7], xe[8]),
            ctrl,
            117,
            e1,
            e2,
            e3,
        )
        u2 = -_then3(
            _dot3(ctrl, 129, xe[3], xe[4], xe[5]) + _dot3(ctrl, 132, xe[6], xe[7], xe[8]),
            ctrl,
            126,
            e1,
            e2,
            e3,
        )
    # 4. saturation: sat 0 none, 1 u_max, 2 physical, 3 both (u_max first, then the motors)
    bits = 0
    if sat == 1 or sat == 3:
        if u0 > ctrl[189]:
            u0, bits = ctrl[189], bits | 1
        elif u0 < -ctrl[189]:
            u0, bits = -ctrl[189], bits | 1
        if u1 > ctrl[190]:
            u1, bits = ctrl[190], bits | 2
        elif u1 < -ctrl[190]:
            u1, bits = -ctrl[190], bits | 2
        if u2 > ctrl[191]:
            u2, bits = ctrl[191], bits | 4
        elif u2 < -ctrl[191]:
            u2, bits = -ctrl[191], bits | 4
    if sat == 2 or sat == 3:
        uh = pc[12]
        t0 = uh + _dot3(pc, 13, u0, u1, u2)
        t1 = uh + _dot3(pc, 16, u0, u1, u2)
        t2 = uh + _dot3(pc, 19, u0, u1, u2)
        t3 = uh + _dot3(pc, 22, u0, u1, u2)
        if t0 > 1.0 or t0 < 0.0 or t1 > 1.0 or t1 < 0.0 or t2 > 1.0 or t2 < 0.0 or t3 > 1.0 or t3 < 0.0:
            d0 = min(1.0, max(0.0, t0)) - uh
            d1 = min(1.0, max(0.0, t1)) - uh
            d2 = min(1.0, max(0.0, t2)) - uh
            d3 = min(1.0, max(0.0, t3)) - uh
            b0 = 0.25 * (pc[13] * d0 + pc[16] * d1 + pc[19] * d2 + pc[22] * d3)
            b1 = 0.25 * (pc[14] * d0 + pc[17] * d1 + pc[20] * d2 + pc[23] * d3)
            b2 = 0.25 * (pc[15] * d0 + pc[18] * d1 + pc[21] * d2 + pc[24] * d3)
            if abs(b0 - u0) > 1e-12:
                bits |= 1
            if abs(b1 - u1) > 1e-12:
                bits |= 2
            if abs(b2 - u2) > 1e-12:
                bits |= 4
            u0, u1, u2 = b0, b1, b2
    for i in range(9):
        rec[i] = xe[i]
    rec[9], rec[10], rec[11], rec[12] = u0, u1, u2, bits
    # 5. observer update for the next sample (predictor from xhat[k|k-1], current from xhat[k|k])
    if obs == 1 and axes:
        xn = (
            (ctrl[0] * xp[0] + ctrl[3] * xp[3] + ctrl[6] * xp[6])
            + (ctrl[135] * inn[0] + ctrl[138] * inn[3])
            + ctrl[81] * u0,
            (ctrl[10] * xp[1] + ctrl[13] * xp[4] + ctrl[16] * xp[7])
            + (ctrl[142] * inn[1] + ctrl[145] * inn[4])
            + ctrl[85] * u1,
            (ctrl[20] * xp[2] + ctrl[23] * xp[5] + ctrl[26] * xp[8])
            + (ctrl[149] * inn[2] + ctrl[152] * inn[5])
            + ctrl[89] * u2,
            (ctrl[27] * xp[0] + ctrl[30] * xp[3] + ctrl[33] * xp[6])
            + (ctrl[153] * inn[0] + ctrl[156] * inn[3])
            + ctrl[90] * u0,
            (ctrl[37] * xp[1] + ctrl[40] * xp[4] + ctrl[43] * xp[7])
            + (ctrl[160] * inn[1] + ctrl[163] * inn[4])
            + ctrl[94] * u1,
            (ctrl[47] * xp[2] + ctrl[50] * xp[5] + ctrl[53] * xp[8])
            + (ctrl[167] * inn[2] + ctrl[170] * inn[5])
            + ctrl[98] * u2,
            (ctrl[54] * xp[0] + ctrl[57] * xp[3] + ctrl[60] * xp[6])
            + (ctrl[171] * inn[0] + ctrl[174] * inn[3])
            + ctrl[99] * u0,
            (ctrl[64] * xp[1] + ctrl[67] * xp[4] + ctrl[70] * xp[7])
            + (ctrl[178] * inn[1] + ctrl[181] * inn[4])
            + ctrl[103] * u1,
            (ctrl[74] * xp[2] + ctrl[77] * xp[5] + ctrl[80] * xp[8])
            + (ctrl[185] * inn[2] + ctrl[188] * inn[5])
            + ctrl[107] * u2,
        )
    elif obs == 2 and axes:
        xn = (
            (ctrl[0] * xe[0] + ctrl[3] * xe[3] + ctrl[6] * xe[6]) + ctrl[81] * u0,
            (ctrl[10] * xe[1] + ctrl[13] * xe[4] + ctrl[16] * xe[7]) + ctrl[85] * u1,
            (ctrl[20] * xe[2] + ctrl[23] * xe[5] + ctrl[26] * xe[8]) + ctrl[89] * u2,
            (ctrl[27] * xe[0] + ctrl[30] * xe[3] + ctrl[33] * xe[6]) + ctrl[90] * u0,
            (ctrl[37] * xe[1] + ctrl[40] * xe[4] + ctrl[43] * xe[7]) + ctrl[94] * u1,
            (ctrl[47] * xe[2] + ctrl[50] * xe[5] + ctrl[53] * xe[8]) + ctrl[98] * u2,
            (ctrl[54] * xe[0] + ctrl[57] * xe[3] + ctrl[60] * xe[6]) + ctrl[99] * u0,
            (ctrl[64] * xe[1] + ctrl[67] * xe[4] + ctrl[70] * xe[7]) + ctrl[103] * u1,
            (ctrl[74] * xe[2] + ctrl[77] * xe[5] + ctrl[80] * xe[8]) + ctrl[107] * u2,
        )
    elif obs == 1:
        xn = (
            _then3(_dot9(ctrl, 0, xp) + _dot6(ctrl, 135, inn), ctrl, 81, u0, u1, u2),
            _then3(_dot9(ctrl, 9, xp) + _dot6(ctrl, 141, inn), ctrl, 84, u0, u1, u2),
            _then3(_dot9(ctrl, 18, xp) + _dot6(ctrl, 147, inn), ctrl, 87, u0, u1, u2),
            _then3(_dot9(ctrl, 27, xp) + _dot6(ctrl, 153, inn), ctrl, 90, u0, u1, u2),
            _then3(_dot9(ctrl, 36, xp) + _dot6(ctrl, 159, inn), ctrl, 93, u0, u1, u2),
            _then3(_dot9(ctrl, 45, xp) + _dot6(ctrl, 165, inn), ctrl, 96, u0, u1, u2),
            _then3(_dot9(ctrl, 54, xp) + _dot6(ctrl, 171, inn), ctrl, 99, u0, u1, u2),
            _then3(_dot9(ctrl, 63, xp) + _dot6(ctrl, 177, inn), ctrl, 102, u0, u1, u2),
            _then3(_dot9(ctrl, 72, xp) + _dot6(ctrl, 183, inn), ctrl, 105, u0, u1, u2),
        )
    elif obs == 2:
        xn = (
            _then3(_dot9(ctrl, 0, xe), ctrl, 81, u0, u1, u2),
            _then3(_dot9(ctrl, 9, xe), ctrl, 84, u0, u1, u2),
            _then3(_dot9(ctrl, 18, xe), ctrl, 87, u0, u1, u2),
            _then3(_dot9(ctrl, 27, xe), ctrl, 90, u0, u1, u2),
            _then3(_dot9(ctrl, 36, xe), ctrl, 93, u0, u1, u2),
            _then3(_dot9(ctrl, 45, xe), ctrl, 96, u0, u1, u2),
            _then3(_dot9(ctrl, 54, xe), ctrl, 99, u0, u1, u2),
            _then3(_dot9(ctrl, 63, xe), ctrl, 102, u0, u1, u2),
            _then3(_dot9(ctrl, 72, xe), ctrl, 105, u0, u1, u2),
        )
    else:
        xn = xe
    # 6. applied input (optionally one sample late) plus process noise, held over the sample
    if delay:
        v0, v1, v2 = up[0], up[1], up[2]
    else:
        v0, v1, v2 = u0, u1, u2
    up[0], up[1], up[2] = u0, u1, u2
    u = (v0 + noise[k, 6], v1 + noise[k, 7], v2 + noise[k, 8])
    xs = _integrate(x, u, (tq[k, 0], tq[k, 1], tq[k, 2]), pc, substeps, ic)
    # 7. divergence: x - x is 0 for a finite entry and NaN for inf or NaN, so one sum tests all 19;
    # 8. flush entries that are physically zero (module doc), when there is one (rare)
    bad = 0.0
    low = math.inf
    for i in range(10):
        bad += xs[i] - xs[i]
        low = min(low, abs(xs[i]))
    for i in range(9):
        bad += xn[i] - xn[i]
        low = min(low, abs(xn[i]))
    if bad != 0.0 or low >= TINY:
        for i in range(10):
            x[i] = xs[i]
        for i in range(9):
            xh[i] = xn[i]
        if bad != 0.0:
            return True
    else:
        for i in range(10):
            x[i] = _flush(xs[i])
        for i in range(9):
            xh[i] = _flush(xn[i])
    return xs[4] * xs[4] + xs[5] * xs[5] + xs[6] * xs[6] > wlim * wlim


@njit(**_JIT)
def run(
    x0: F64,
    xh0: F64,
    ctrl: F64,
    pc: F64,
    obs: int,
    sat: int,
    delay: bool,
    substeps: int,
    Ts: float,
    wlim: float,
    qref: F64,
    noise: F64,
    torque: F64,
    X: F64,
    XH: F64,
    U: F64,
    S: NDArray[np.uint8],
) -> tuple[int, bool]:
    """Samples k = 0..N-1 (N = len(qref)); rows of X, XH, U, S at t_k.

    Parameters
    ----------
    x0, xh0 : ndarray (10,), (9,)
        Initial plant state and estimate (sim.runner.initial_states).
    ctrl, pc : ndarray (193,), (34,)
        Controller and plant vectors (sim/plant.py).
    obs, sat, delay, substeps, Ts, wlim
        As for `sample_step` (Ts in s, wlim in rad/s).
    qref, noise, torque : ndarray (N, 4), (N, 9), (N, 3)
        Reference (w, x, y, z), noise and torque (N m) per sample.
    X, XH, U, S : ndarray (N, 10), (N, 9), (N, 3), (N,) uint8
        Receive the state, estimate, input (fractions of full throttle) and saturation bits.

    Returns
    -------
    rows : int
        Rows written (N, or the sample after the divergence).
    diverged : bool
        Whether the loop diverged.
    """
    n = qref.shape[0]
    x = x0.copy()
    xh = xh0.copy()
    up = np.zeros(3)
    rec = np.empty(13)
    ic = integration_constants(pc, Ts, substeps)
    for k in range(n):
        for i in range(10):
            X[k, i] = x[i]
        bad = sample_step(
            x, xh, up, ctrl, pc, obs, sat, delay, substeps, ic, wlim, qref, noise, torque, k, rec
        )
        for i in range(9):
            XH[k, i] = rec[i]
        for i in range(3):
            U[k, i] = rec[9 + i]
        S[k] = np.uint8(rec[12])
        if bad:
            return k + 1, True
    return n, False


# atan on [0, 0.66] as Cephes (S. Moshier) writes it: x + x^3 P(x^2) / Q(x^2), larger arguments
# reduced by atan(t) = pi/4 + atan((t - 1)/(t + 1)) and pi/2 - atan(1/t); at most 2 ulp from the
# C library's correctly rounded atan2, at a fifth of its cost: the metrics take three angles a row,
# and the library's atan2 and asin were half of a 5 s run's metrics.
_AT_P = (
    -8.750608600031904122785e-1,
    -1.615753718733365076637e1,
    -7.500855792314704667340e1,
    -1.228866684490136173410e2,
    -6.485021904942025371773e1,
)
_AT_Q = (
    2.485846490142306297962e1,
    1.650270098316988542046e2,
    4.328810604912902668951e2,
    4.853903996359136964868e2,
    1.945506571482613964425e2,
)
_AT_MOREBITS = 6.123233995736765886130e-17  # pi/2 - fl(pi/2)
_AT_T3P8 = 2.41421356237309504880  # tan(3 pi/8)


@njit(inline="always", **_JIT)
def _atan_nonneg(t: float) -> float:
    """atan(t) for 0 <= t <= 1 (the caller reduces larger ones)."""
    if t > 0.66:
        y0, z, more = 0.25 * math.pi, (t - 1.0) / (t + 1.0), 0.5 * _AT_MOREBITS
    else:
        y0, z, more = 0.0, t, 0.0
    zz = z * z
    p = (((_AT_P[0] * zz + _AT_P[1]) * zz + _AT_P[2]) * zz + _AT_P[3]) * zz + _AT_P[4]
    q = ((((zz + _AT_Q[0]) * zz + _AT_Q[1]) * zz + _AT_Q[2]) * zz + _AT_Q[3]) * zz + _AT_Q[4]
    return y0 + (z * zz * p / q + z + more)


@njit(inline="always", **_JIT)
def atan2(y: float, x: float) -> float:
    """math.atan2 for finite (y, x), signed zeros included, within 2 ulp (the constants above)."""
    ay, ax = abs(y), abs(x)
    if ax == ay:
        r = 0.0 if ax == 0.0 else 0.25 * math.pi
    elif ax > ay:
        r = _atan_nonneg(ay / ax)
    else:
        r = (0.5 * math.pi - _atan_nonneg(ax / ay)) + _AT_MOREBITS
    if x < 0.0 or (x == 0.0 and math.copysign(1.0, x) < 0.0):
        r = (math.pi - r) + 2.0 * _AT_MOREBITS
    return math.copysign(r, y)


@njit(inline="always", **_JIT)
def rpy_deg(q0: float, q1: float, q2: float, q3: float) -> F3:
    """Z-Y-X roll, pitch, yaw in degrees, the formulas of core.quaternion.to_rpy (q unit).

    A tuple rather than an output array: called once a row, an array argument cost two atomic
    reference-count updates per call (sample_step says why). asin(s) = atan2(s, sqrt(1 - s^2)).

    Parameters
    ----------
    q0, q1, q2, q3 : float
        Unit quaternion (w, x, y, z).

    Returns
    -------
    tuple of 3 float
        (roll, pitch, yaw) in deg.
    """
    s = min(1.0, max(-1.0, 2.0 * (q0 * q2 - q3 * q1)))
    return (
        math.degrees(atan2(2.0 * (q0 * q1 + q2 * q3), 1.0 - 2.0 * (q1 * q1 + q2 * q2))),
        math.degrees(atan2(s, math.sqrt((1.0 - s) * (1.0 + s)))),
        math.degrees(atan2(2.0 * (q0 * q3 + q1 * q2), 1.0 - 2.0 * (q2 * q2 + q3 * q3))),
    )


@njit(**_NO_RUNTIME)
def axis_metrics(y: F64, r: F64, u: F64, sbits: Bits, axis: int, n: int, Ts: float, out: F64) -> None:
    """Step metrics of one axis over rows 0..n-1 (see sim/metrics.py for the definitions).

    Parameters
    ----------
    y, r : ndarray (N,)
        The axis's attitude and reference angle (deg).
    u : ndarray (N,)
        The axis's input (fraction of full throttle).
    sbits : ndarray (N,)
        Saturation bits (bit j = axis j was limited), as floats or uint8.
    axis : int
        0 roll, 1 pitch, 2 yaw.
    n : int
        Number of rows to use.
    Ts : float
        Sample period (s).
    out : ndarray (N_METRICS,)
        Receives, in the columns of METRIC_FIELDS: rise_s (s), overshoot_pct (%), settling_s (s),
        sse_deg (deg), peak_err_deg (deg), peak_u (fraction of full throttle), saturated (0/1); NaN marks a metric that is not defined
        (no step on this axis, never reached 90 %, not settled).

    Returns
    -------
    None
        The metrics are written to `out`.
    """
    # Two passes (this runs three times per simulate; five passes cost a tenth of a 5 s call):
    # 1. over all rows: the last setpoint change ke, the peak input, whether the axis saturated
    ke = 0
    peak_u = 0.0
    satd = 0.0
    bit = 1 << axis
    for k in range(n):
        # a tolerance, not !=: changing one axis's setpoint moves the others' angles by rounding
        if k > 0 and abs(r[k] - r[k - 1]) > 1e-6:
            ke = k
        a = abs(u[k])
        if a > peak_u:
            peak_u = a
        if int(sbits[k]) & bit:
            satd = 1.0
    # 2. from ke: peak error, the tail's mean error, and (with a step) rise, overshoot, settling
    y0 = y[ke]
    r1 = r[n - 1]
    step = r1 - y0
    has_step = abs(step) >= 1e-3
    tail = max(1, (n - ke) // 10)  # <= n - ke: the tail lies inside pass 2
    k_tail = n - tail
    band = 0.02 * abs(step)
    peak_err = 0.0
    acc = 0.0
    k10 = -1
    k90 = -1
    over = 0.0
    klast = -1
    for k in range(ke, n):
        yk = y[k]
        e = abs(r[k] - yk)
        if e > peak_err:
            peak_err = e
        if k >= k_tail:
            acc += r1 - yk
        if has_step:
            f = (yk - y0) / step
            if k10 < 0 and f >= 0.1:
                k10 = k
            if k90 < 0 and f >= 0.9:
                k90 = k
            o = (yk - r1) / step
            if o > over:
                over = o
            if abs(yk - r1) > band:
                klast = k
    out[M_SSE] = acc / tail
    out[M_PEAK_ERR] = peak_err
    out[M_PEAK_U] = peak_u
    out[M_SATURATED] = satd
    if not has_step:
        out[M_RISE] = np.nan
        out[M_OVERSHOOT] = np.nan
        out[M_SETTLING] = np.nan
        return
    out[M_RISE] = (k90 - k10) * Ts if (k10 >= 0 and k90 >= 0) else np.nan
    out[M_OVERSHOOT] = 100.0 * over
    if klast == n - 1:
        out[M_SETTLING] = np.nan
    elif klast < 0:
        out[M_SETTLING] = 0.0
    else:
        out[M_SETTLING] = (klast + 1 - ke) * Ts
    return


@njit(parallel=True, **_JIT)
def run_batch(
    x0: F64,
    xh0: F64,
    ctrls: F64,
    pcs: F64,
    obs: int,
    sat: int,
    delay: bool,
    substeps: int,
    Ts: float,
    wlim: float,
    qref: F64,
    ref_deg: F64,
    noise: F64,
    torque: F64,
    metrics: F64,
    rows: NDArray[np.int64],
    diverged: NDArray[np.bool_],
    keep: bool,
    Yall: F64,
    Uall: F64,
) -> None:
    """The same scenario for P (controller, plant) pairs at once; per set only the metrics are kept.

    Noise and torque are shared by all sets (common random numbers: differences between sets come
    from the sets, not from the draws).

    Parameters
    ----------
    x0, xh0 : ndarray (10,), (9,)
        Initial plant state and estimate, the same for every set.
    ctrls, pcs : ndarray (P, 193), (P, 34)
        Controller and plant vectors per set.
    obs, sat, delay, substeps, Ts, wlim
        As for `sample_step` (Ts in s, wlim in rad/s).
    qref : ndarray (N, 4)
        Reference (w, x, y, z) per sample.
    ref_deg : ndarray (3, N)
        The reference roll/pitch/yaw (deg).
    noise, torque : ndarray (N, 9), (N, 3)
        Noise and torque (N m) per sample.
    metrics : ndarray (P, 3, 7)
        Receives each set's metrics (as `axis_metrics`).
    rows, diverged : ndarray (P,)
        Receive each set's rows flown and whether it diverged.
    keep : bool
        Also write the angles (deg) and inputs of every set to Yall, Uall (P, 3, N).
    Yall, Uall : ndarray
        Outputs with `keep`; unused (any shape) otherwise.

    Returns
    -------
    None
        Everything is written to the output arrays.
    """
    P = ctrls.shape[0]
    n = qref.shape[0]
    for p in prange(P):
        x = x0.copy()
        xh = xh0.copy()
        up = np.zeros(3)
        rec = np.empty(13)
        if keep:
            Y = Yall[p]
            U = Uall[p]
        else:
            Y = np.empty((3, n))
            U = np.empty((3, n))
        Sb = np.empty(n)
        ctrl = ctrls[p]
        pc = pcs[p]
        ic = integration_constants(pc, Ts, substeps)
        m = n
        bad = False
        for k in range(n):
            ang = rpy_deg(x[0], x[1], x[2], x[3])
            for a in range(3):
                Y[a, k] = ang[a]
            bad = sample_step(
                x, xh, up, ctrl, pc, obs, sat, delay, substeps, ic, wlim, qref, noise, torque, k, rec
            )
            for a in range(3):
                U[a, k] = rec[9 + a]
            Sb[k] = rec[12]
            if bad:
                m = k + 1
                break
        rows[p] = m
        diverged[p] = bad
        for a in range(3):
            axis_metrics(Y[a], ref_deg[a], U[a], Sb, a, m, Ts, metrics[p, a])


@njit(**_JIT)
def run_metrics(q: F64, qref: F64, U: F64, S: Bits, Ts: float, out: F64) -> None:
    """Metrics (3, 7) of a run's rows.

    Parameters
    ----------
    q, qref : ndarray (n, 4)
        Attitude and reference (w, x, y, z).
    U : ndarray (n, 3)
        Inputs (fractions of full throttle).
    S : ndarray (n,) of uint8
        Saturation bits.
    Ts : float
        Sample period (s).
    out : ndarray (3, 7)
        Receives the metrics per axis (as `axis_metrics`).

    Returns
    -------
    None
        The metrics are written to `out`.
    """
    n = q.shape[0]
    Y = np.empty((3, n))
    R = np.empty((3, n))
    Uc = np.empty((3, n))
    Sb = np.empty(n)
    for k in range(n):
        ang = rpy_deg(q[k, 0], q[k, 1], q[k, 2], q[k, 3])
        for a in range(3):
            Y[a, k] = ang[a]
        # References are held for many samples: convert a row only when it differs from the last
        # (the same angles either way; it halves the trigonometry of a step run)
        if (
            k == 0
            or qref[k, 0] != qref[k - 1, 0]
            or qref[k, 1] != qref[k - 1, 1]
            or qref[k, 2] != qref[k - 1, 2]
            or qref[k, 3] != qref[k - 1, 3]
        ):
            ang = rpy_deg(qref[k, 0], qref[k, 1], qref[k, 2], qref[k, 3])
            for a in range(3):
                R[a, k] = ang[a]
        else:
            for a in range(3):
                R[a, k] = R[a, k - 1]
        for a in range(3):
            Uc[a, k] = U[k, a]
        Sb[k] = S[k]
    for a in range(3):
        axis_metrics(Y[a], R[a], Uc[a], Sb, a, n, Ts, out[a])


@njit(**_JIT)
def run_measured(
    x0: F64,
    xh0: F64,
    ctrl: F64,
    pc: F64,
    obs: int,
    sat: int,
    delay: bool,
    substeps: int,
    Ts: float,
    wlim: float,
    qref: F64,
    noise: F64,
    torque: F64,
    X: F64,
    XH: F64,
    U: F64,
    S: NDArray[np.uint8],
    M: F64,
) -> tuple[int, bool]:
    """`run`, then `run_metrics` of the rows flown into M (3, 7): what `sim.simulate` calls.

    One compiled call instead of two: the second call's dispatch and the copies that made its
    inputs contiguous cost 3 % of a 5 s run.

    Parameters
    ----------
    x0, xh0, ctrl, pc, obs, sat, delay, substeps, Ts, wlim, qref, noise, torque, X, XH, U, S
        As for `run` (Ts in s, wlim in rad/s).
    M : ndarray (3, 7)
        Receives the metrics per axis of the rows flown (as `axis_metrics`: s, %, s, deg, deg,
        fraction of full throttle, 0/1).

    Returns
    -------
    rows : int
        Rows written.
    diverged : bool
        Whether the loop diverged.
    """
    rows, diverged = run(
        x0, xh0, ctrl, pc, obs, sat, delay, substeps, Ts, wlim, qref, noise, torque, X, XH, U, S
    )
    run_metrics(X[:rows, 0:4], qref[:rows], U[:rows], S[:rows], Ts, M)
    return rows, diverged


@njit(**_JIT)
def run_twin(
    x0: F64,
    xh0: F64,
    ctrl: F64,
    pc: F64,
    obs: int,
    sat: int,
    delay: bool,
    substeps: int,
    Ts: float,
    wlim: float,
    qref: F64,
    noise: F64,
    quiet: F64,
    torque: F64,
    X: F64,
    XH: F64,
    U: F64,
    S: NDArray[np.uint8],
    X2: F64,
    XH2: F64,
    U2: F64,
    S2: NDArray[np.uint8],
    M: F64,
) -> tuple[int, bool, int, bool]:
    """`run` of a noisy flight and of its noise-free twin side by side, and `run_metrics` of the twin into M.

    What `sim.simulate` calls for a noisy run (the metrics are the twin's, sim/metrics.py). The two
    flights are independent chains of dependent arithmetic; flown in one loop, the processor works
    on one while the other waits for its results, so the pair costs less than two calls of `run`.

    Parameters
    ----------
    x0, xh0, ctrl, pc, obs, sat, delay, substeps, Ts, wlim, qref, torque
        As for `run` (Ts in s, wlim in rad/s); the same for both flights.
    noise, quiet : ndarray (N, 9)
        The noisy flight's noise and the twin's (zeros).
    X, XH, U, S : ndarray
        Receive the noisy flight's rows (as for `run`).
    X2, XH2, U2, S2 : ndarray
        Receive the twin's rows.
    M : ndarray (3, 7)
        Receives the twin's metrics per axis (as `axis_metrics`).

    Returns
    -------
    rows, diverged, rows2, diverged2 : int, bool, int, bool
        Rows written and whether the loop diverged, for the noisy flight and for the twin.
    """
    n = qref.shape[0]
    x, x2 = x0.copy(), x0.copy()
    xh, xh2 = xh0.copy(), xh0.copy()
    up, up2 = np.zeros(3), np.zeros(3)
    rec, rec2 = np.empty(13), np.empty(13)
    ic = integration_constants(pc, Ts, substeps)
    rows, rows2 = n, n
    live, live2 = True, True
    for k in range(n):
        if live:
            for i in range(10):
                X[k, i] = x[i]
            bad = sample_step(
                x, xh, up, ctrl, pc, obs, sat, delay, substeps, ic, wlim, qref, noise, torque, k, rec
            )
            for i in range(9):
                XH[k, i] = rec[i]
            for i in range(3):
                U[k, i] = rec[9 + i]
            S[k] = np.uint8(rec[12])
            if bad:
                rows, live = k + 1, False
        if live2:
            for i in range(10):
                X2[k, i] = x2[i]
            bad = sample_step(
                x2, xh2, up2, ctrl, pc, obs, sat, delay, substeps, ic, wlim, qref, quiet, torque, k, rec2
            )
            for i in range(9):
                XH2[k, i] = rec2[i]
            for i in range(3):
                U2[k, i] = rec2[9 + i]
            S2[k] = np.uint8(rec2[12])
            if bad:
                rows2, live2 = k + 1, False
        if not (live or live2):
            break
    run_metrics(X2[:rows2, 0:4], qref[:rows2], U2[:rows2], S2[:rows2], Ts, M)
    return rows, not live, rows2, not live2


# One float buffer for LoopStepper: dispatching a numba call costs ~0.3 us per argument, so the
# live path passes 4 arrays instead of 17 arguments. Offsets of the state buffer st:
ST_X, ST_XH, ST_UP, ST_QREF, ST_NOISE, ST_TQ, ST_REC, ST_SIZE = 0, 10, 19, 22, 26, 35, 38, 51


@njit(**_JIT)
def step_packed(st: F64, ctrl: F64, pc: F64, cfg: F64) -> bool:
    """sample_step on the packed buffer st (offsets ST_*); cfg = (obs, sat, delay, substeps, Ts, wlim)."""
    return sample_step(
        st[ST_X:ST_XH],
        st[ST_XH:ST_UP],
        st[ST_UP:ST_QREF],
        ctrl,
        pc,
        int(cfg[0]),
        int(cfg[1]),
        cfg[2] != 0.0,
        int(cfg[3]),
        integration_constants(pc, cfg[4], int(cfg[3])),
        cfg[5],
        st[ST_QREF:ST_NOISE].reshape((1, 4)),
        st[ST_NOISE:ST_TQ].reshape((1, 9)),
        st[ST_TQ:ST_REC].reshape((1, 3)),
        0,
        st[ST_REC:ST_SIZE],
    )
