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
   [t_k, t_k+1) with the torque disturbance; RK4 with `substeps` fixed steps on (2.8a), (2.9), (2.6a);
   renormalise q.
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
from typing import Any

import numpy as np
from numba import njit, prange

__all__ = [
    "rhs",
    "sample_step",
    "run",
    "run_batch",
    "axis_metrics",
    "run_metrics",
    "run_measured",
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
    "WS_SIZE",
]

#: The columns of a metric array (per axis), the one statement of their order: `axis_metrics` writes
#: them by the indices below, `sim.metrics` (which exports this tuple), `from_array`, sim/batch.py
#: and auto-tune read them by the same names. Defined here, not imported: numba compiles the
#: indices into the cached machine code, and that cache is invalidated by changes to this file only.
METRIC_FIELDS = ("rise_s", "overshoot_pct", "settling_s", "sse_deg", "peak_err_deg", "peak_u", "saturated")
N_METRICS = len(METRIC_FIELDS)
M_RISE = METRIC_FIELDS.index("rise_s")
M_OVERSHOOT = METRIC_FIELDS.index("overshoot_pct")
M_SETTLING = METRIC_FIELDS.index("settling_s")
M_SSE = METRIC_FIELDS.index("sse_deg")
M_PEAK_ERR = METRIC_FIELDS.index("peak_err_deg")
M_PEAK_U = METRIC_FIELDS.index("peak_u")
M_SATURATED = METRIC_FIELDS.index("saturated")
TINY = 1e-100  # module doc, step 8
WS_SIZE = 34  # scratch floats sample_step needs: y, xe, next xhat, throttles, innovation
# nogil: a 0.4 ms run (or eight simulated vehicles on their threads) does not hold up the app's other
# threads. error_model="numpy": no zero-division checks and branches in the RK4 stages. fastmath is
# limited to FMA contraction: full fastmath would let LLVM assume no NaN and drop the isfinite checks.
_JIT: dict[str, Any] = dict(cache=True, nogil=True, error_model="numpy", fastmath={"contract"})
# Functions that allocate nothing compile without numba's runtime (sample_step says why).
_NO_RUNTIME: dict[str, Any] = dict(_JIT, _nrt=False)


@njit(inline="always", **_JIT)
def rhs(x, u, tq, pc):
    """(2.8a) qdot = 1/2 q (x) (0, w); (2.9) wdot = Gn n + Gu u - I^-1 (w x I w) + I^-1 tau; (2.6a).

    Tuples in and out: the RK4 stages live in registers, not in a scratch array (storing and
    reloading the stages cost 7 % of a run). Inlined into `_integrate` at numba's level.

    Parameters
    ----------
    x : tuple of 10 float
        The state (q0..q3, w in rad/s, n in rev/s).
    u : tuple of 3 float
        Inputs (fractions of full throttle), held over the sample.
    tq : tuple of 3 float
        Body disturbance torque (N m).
    pc : ndarray (28,)
        Plant vector of sim/plant.py.

    Returns
    -------
    tuple of 10 float
        The derivative (1/s for q, rad/s^2, rev/s^2), in the state's order.
    """
    q0, q1, q2, q3, wx, wy, wz, n0, n1, n2 = x
    hx, hy, hz = pc[6] * wx, pc[7] * wy, pc[8] * wz
    k21 = pc[10] * pc[9]
    k2 = pc[10]
    # pc[25:28] = 1 / I: a multiply instead of six divisions per stage
    return (
        0.5 * (-(q1 * wx + q2 * wy + q3 * wz)),
        0.5 * (q0 * wx + (q2 * wz - q3 * wy)),
        0.5 * (q0 * wy + (q3 * wx - q1 * wz)),
        0.5 * (q0 * wz + (q1 * wy - q2 * wx)),
        pc[0] * n0 + pc[3] * u[0] + (tq[0] - (wy * hz - wz * hy)) * pc[25],
        pc[1] * n1 + pc[4] * u[1] + (tq[1] - (wz * hx - wx * hz)) * pc[26],
        pc[2] * n2 + pc[5] * u[2] + (tq[2] - (wx * hy - wy * hx)) * pc[27],
        k21 * u[0] - k2 * n0,
        k21 * u[1] - k2 * n1,
        k21 * u[2] - k2 * n2,
    )


@njit(inline="always", **_JIT)
def _stage(x, c, d):
    """The RK4 stage state x + c d (10-tuples)."""
    return (
        x[0] + c * d[0],
        x[1] + c * d[1],
        x[2] + c * d[2],
        x[3] + c * d[3],
        x[4] + c * d[4],
        x[5] + c * d[5],
        x[6] + c * d[6],
        x[7] + c * d[7],
        x[8] + c * d[8],
        x[9] + c * d[9],
    )


@njit(inline="always", **_JIT)
def _rk4_sum(x, c, d1, d2, d3, d4):
    """x + c (d1 + 2 d2 + 2 d3 + d4) (10-tuples)."""
    return (
        x[0] + c * (d1[0] + 2.0 * d2[0] + 2.0 * d3[0] + d4[0]),
        x[1] + c * (d1[1] + 2.0 * d2[1] + 2.0 * d3[1] + d4[1]),
        x[2] + c * (d1[2] + 2.0 * d2[2] + 2.0 * d3[2] + d4[2]),
        x[3] + c * (d1[3] + 2.0 * d2[3] + 2.0 * d3[3] + d4[3]),
        x[4] + c * (d1[4] + 2.0 * d2[4] + 2.0 * d3[4] + d4[4]),
        x[5] + c * (d1[5] + 2.0 * d2[5] + 2.0 * d3[5] + d4[5]),
        x[6] + c * (d1[6] + 2.0 * d2[6] + 2.0 * d3[6] + d4[6]),
        x[7] + c * (d1[7] + 2.0 * d2[7] + 2.0 * d3[7] + d4[7]),
        x[8] + c * (d1[8] + 2.0 * d2[8] + 2.0 * d3[8] + d4[8]),
        x[9] + c * (d1[9] + 2.0 * d2[9] + 2.0 * d3[9] + d4[9]),
    )


@njit(inline="always", **_JIT)
def _integrate(x, u, tq, pc, Ts, substeps):
    """Classical RK4, `substeps` fixed steps over Ts with u held (ZOH); q renormalised at the end.

    x (10,) is updated in place; u and tq are 3-tuples (fractions of full throttle, N m).
    """
    h = Ts / substeps
    a = (x[0], x[1], x[2], x[3], x[4], x[5], x[6], x[7], x[8], x[9])
    for _ in range(substeps):
        d1 = rhs(a, u, tq, pc)
        d2 = rhs(_stage(a, 0.5 * h, d1), u, tq, pc)
        d3 = rhs(_stage(a, 0.5 * h, d2), u, tq, pc)
        d4 = rhs(_stage(a, h, d3), u, tq, pc)
        a = _rk4_sum(a, h / 6.0, d1, d2, d3, d4)
    nq = math.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2] + a[3] * a[3])
    for i in range(4):
        x[i] = a[i] / nq
    for i in range(4, 10):
        x[i] = a[i]


# Scratch offsets in ws: measurement y, estimate used, next estimate, throttles, innovation
# y - Cd xhat[k|k-1] (formed once: both observer forms use it in every row)
_Y, _XE, _XN, _THR, _INN = 0, 6, 15, 24, 28


# _nrt=False (numba's own string code uses it the same way): this function allocates nothing, and
# without the runtime numba wraps every call in atomic reference-count updates of its eight array
# arguments. Those updates were a fifth of a 5 s run (0.36 -> 0.28 ms, bench_sim.py).
@njit(**_NO_RUNTIME)
def sample_step(x, xh, up, ctrl, pc, obs, sat, delay, substeps, Ts, wlim, qref, noise, tq, k, rec, ws):
    """One control sample (module doc, steps 1-8) with row k of qref (., 4), noise (., 9), tq (., 3).

    Updates x, xh, up in place. ctrl: Ad [0:81], Bd [81:108], K [108:135], L [135:189],
    u_max [189:192] (sim/plant.py).

    Parameters
    ----------
    x : ndarray (10,)
        Plant state (q0..q3, w in rad/s, n in rev/s) at t_k; becomes the state at t_k+1.
    xh : ndarray (9,)
        Observer state; becomes the next estimate.
    up : ndarray (3,)
        The previous sample's input (used with `delay`); becomes this sample's.
    ctrl : ndarray (192,)
        Controller vector.
    pc : ndarray (28,)
        Plant vector.
    obs, sat : int
        Observer code (sim/plant.py `observer_code`) and saturation code (`saturation_code`).
    delay : bool
        Apply the previous sample's input (one-sample computation delay).
    substeps : int
        RK4 steps per sample.
    Ts : float
        Sample period (s).
    wlim : float
        Body-rate limit |w| (rad/s) beyond which the loop counts as diverged.
    qref, noise, tq : ndarray
        Rows (w, x, y, z), (sensor 6, process 3) and torque (N m); row k is used.
    k : int
        Sample index.
    rec : ndarray (13,)
        Receives the estimate used (9), u after saturation (3, fractions of full throttle) and the
        saturation bits (bit j = axis j was limited).
    ws : ndarray (WS_SIZE,)
        Scratch space.

    Returns
    -------
    bool
        True if the loop diverged in this sample.
    """
    # 1. measurement, on the q0 >= 0 side (2.12)
    s = 1.0 if x[0] >= 0.0 else -1.0
    for i in range(3):
        ws[_Y + i] = s * x[1 + i] + noise[k, i]
        ws[_Y + 3 + i] = x[4 + i] + noise[k, 3 + i]
    # 2. the estimate the controller uses
    if obs == 0:
        for i in range(3):
            ws[_XE + i] = s * x[1 + i]
        for i in range(3, 9):
            ws[_XE + i] = x[1 + i]
    else:
        for j in range(6):
            ws[_INN + j] = ws[_Y + j] - xh[j]
        if obs == 1:
            for i in range(9):
                ws[_XE + i] = xh[i]
        else:
            for i in range(9):
                acc = 0.0
                for j in range(6):
                    acc += ctrl[135 + 6 * i + j] * ws[_INN + j]
                ws[_XE + i] = xh[i] + acc
    # 3. error quaternion q_e = q_ref* (x) q_hat, vector part, q_e0 >= 0; u = -K e
    p1, p2, p3 = ws[_XE], ws[_XE + 1], ws[_XE + 2]
    p0 = math.sqrt(max(0.0, 1.0 - (p1 * p1 + p2 * p2 + p3 * p3)))
    r0, r1, r2, r3 = qref[k, 0], qref[k, 1], qref[k, 2], qref[k, 3]
    e0 = r0 * p0 + (r1 * p1 + r2 * p2 + r3 * p3)
    e1 = r0 * p1 - p0 * r1 - (r2 * p3 - r3 * p2)
    e2 = r0 * p2 - p0 * r2 - (r3 * p1 - r1 * p3)
    e3 = r0 * p3 - p0 * r3 - (r1 * p2 - r2 * p1)
    if e0 < 0.0:
        e1, e2, e3 = -e1, -e2, -e3
    for a in range(3):
        acc = ctrl[108 + 9 * a] * e1 + ctrl[108 + 9 * a + 1] * e2 + ctrl[108 + 9 * a + 2] * e3
        for j in range(3, 9):
            acc += ctrl[108 + 9 * a + j] * ws[_XE + j]
        rec[9 + a] = -acc
    # 4. saturation: sat 0 none, 1 u_max, 2 physical, 3 both (u_max first, then the motors)
    bits = 0
    if sat == 1 or sat == 3:
        for a in range(3):
            lim = ctrl[189 + a]
            if rec[9 + a] > lim:
                rec[9 + a] = lim
                bits |= 1 << a
            elif rec[9 + a] < -lim:
                rec[9 + a] = -lim
                bits |= 1 << a
    if sat == 2 or sat == 3:
        uh = pc[12]
        clipped = False
        for m in range(4):
            t = uh + pc[13 + 3 * m] * rec[9] + pc[14 + 3 * m] * rec[10] + pc[15 + 3 * m] * rec[11]
            if t > 1.0:
                t = 1.0
                clipped = True
            elif t < 0.0:
                t = 0.0
                clipped = True
            ws[_THR + m] = t
        if clipped:
            for a in range(3):
                acc = 0.0
                for m in range(4):
                    acc += pc[13 + 3 * m + a] * (ws[_THR + m] - uh)
                acc = 0.25 * acc
                if abs(acc - rec[9 + a]) > 1e-12:
                    bits |= 1 << a
                rec[9 + a] = acc
    rec[12] = bits
    for i in range(9):
        rec[i] = ws[_XE + i]
    u0, u1, u2 = rec[9], rec[10], rec[11]
    # 5. observer update for the next sample (predictor from xhat[k|k-1], current from xhat[k|k])
    if obs != 0:
        for i in range(9):
            acc = 0.0
            if obs == 1:
                for j in range(9):
                    acc += ctrl[9 * i + j] * xh[j]
                for j in range(6):
                    acc += ctrl[135 + 6 * i + j] * ws[_INN + j]
            else:
                for j in range(9):
                    acc += ctrl[9 * i + j] * ws[_XE + j]
            ws[_XN + i] = acc + ctrl[81 + 3 * i] * u0 + ctrl[82 + 3 * i] * u1 + ctrl[83 + 3 * i] * u2
        for i in range(9):
            xh[i] = ws[_XN + i]
    else:
        for i in range(9):
            xh[i] = ws[_XE + i]
    # 6. applied input (optionally one sample late) plus process noise, held over the sample
    if delay:
        a0, a1, a2 = up[0], up[1], up[2]
    else:
        a0, a1, a2 = u0, u1, u2
    up[0], up[1], up[2] = u0, u1, u2
    u = (a0 + noise[k, 6], a1 + noise[k, 7], a2 + noise[k, 8])
    _integrate(x, u, (tq[k, 0], tq[k, 1], tq[k, 2]), pc, Ts, substeps)
    # 7. divergence; 8. flush entries that are physically zero (module doc)
    for i in range(10):
        if not math.isfinite(x[i]):
            return True
        if abs(x[i]) < TINY:
            x[i] = 0.0
    for i in range(9):
        if not math.isfinite(xh[i]):
            return True
        if abs(xh[i]) < TINY:
            xh[i] = 0.0
    return x[4] * x[4] + x[5] * x[5] + x[6] * x[6] > wlim * wlim


@njit(**_JIT)
def run(x0, xh0, ctrl, pc, obs, sat, delay, substeps, Ts, wlim, qref, noise, torque, X, XH, U, S):
    """Samples k = 0..N-1 (N = len(qref)); rows of X, XH, U, S at t_k.

    Parameters
    ----------
    x0, xh0 : ndarray (10,), (9,)
        Initial plant state and estimate (sim.runner.initial_states).
    ctrl, pc : ndarray (192,), (28,)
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
    ws = np.empty(WS_SIZE)
    for k in range(n):
        for i in range(10):
            X[k, i] = x[i]
        bad = sample_step(
            x, xh, up, ctrl, pc, obs, sat, delay, substeps, Ts, wlim, qref, noise, torque, k, rec, ws
        )
        for i in range(9):
            XH[k, i] = rec[i]
        for i in range(3):
            U[k, i] = rec[9 + i]
        S[k] = np.uint8(rec[12])
        if bad:
            return k + 1, True
    return n, False


@njit(inline="always", **_JIT)
def rpy_deg(q0, q1, q2, q3):
    """Z-Y-X roll, pitch, yaw in degrees, the formulas of core.quaternion.to_rpy (q unit).

    A tuple rather than an output array: called once a row, an array argument cost two atomic
    reference-count updates per call (sample_step says why).

    Parameters
    ----------
    q0, q1, q2, q3 : float
        Unit quaternion (w, x, y, z).

    Returns
    -------
    tuple of 3 float
        (roll, pitch, yaw) in deg.
    """
    return (
        math.degrees(math.atan2(2.0 * (q0 * q1 + q2 * q3), 1.0 - 2.0 * (q1 * q1 + q2 * q2))),
        math.degrees(math.asin(min(1.0, max(-1.0, 2.0 * (q0 * q2 - q3 * q1))))),
        math.degrees(math.atan2(2.0 * (q0 * q3 + q1 * q2), 1.0 - 2.0 * (q2 * q2 + q3 * q3))),
    )


@njit(**_NO_RUNTIME)
def axis_metrics(y, r, u, sbits, axis, n, Ts, out):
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
    x0,
    xh0,
    ctrls,
    pcs,
    obs,
    sat,
    delay,
    substeps,
    Ts,
    wlim,
    qref,
    ref_deg,
    noise,
    torque,
    metrics,
    rows,
    diverged,
    keep,
    Yall,
    Uall,
):
    """The same scenario for P (controller, plant) pairs at once; per set only the metrics are kept.

    Noise and torque are shared by all sets (common random numbers: differences between sets come
    from the sets, not from the draws).

    Parameters
    ----------
    x0, xh0 : ndarray (10,), (9,)
        Initial plant state and estimate, the same for every set.
    ctrls, pcs : ndarray (P, 192), (P, 28)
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
        ws = np.empty(WS_SIZE)
        if keep:
            Y = Yall[p]
            U = Uall[p]
        else:
            Y = np.empty((3, n))
            U = np.empty((3, n))
        Sb = np.empty(n)
        ctrl = ctrls[p]
        pc = pcs[p]
        m = n
        bad = False
        for k in range(n):
            ang = rpy_deg(x[0], x[1], x[2], x[3])
            for a in range(3):
                Y[a, k] = ang[a]
            bad = sample_step(
                x, xh, up, ctrl, pc, obs, sat, delay, substeps, Ts, wlim, qref, noise, torque, k, rec, ws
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
def run_metrics(q, qref, U, S, Ts, out):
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
def run_measured(x0, xh0, ctrl, pc, obs, sat, delay, substeps, Ts, wlim, qref, noise, torque, X, XH, U, S, M):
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


# One float buffer for LoopStepper: dispatching a numba call costs ~0.3 us per argument, so the
# live path passes 4 arrays instead of 17 arguments. Offsets of the state buffer st:
ST_X, ST_XH, ST_UP, ST_QREF, ST_NOISE, ST_TQ, ST_REC, ST_WS = 0, 10, 19, 22, 26, 35, 38, 51
ST_SIZE = ST_WS + WS_SIZE


@njit(**_JIT)
def step_packed(st, ctrl, pc, cfg):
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
        cfg[4],
        cfg[5],
        st[ST_QREF:ST_NOISE].reshape((1, 4)),
        st[ST_NOISE:ST_TQ].reshape((1, 9)),
        st[ST_TQ:ST_REC].reshape((1, 3)),
        0,
        st[ST_REC:ST_WS],
        st[ST_WS:ST_SIZE],
    )
