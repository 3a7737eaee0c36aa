/* The simulator's closed loop (sim/kernel.py's `run_measured` and `run_twin`) in C99, for the
 * processes that fly a few runs and should not pay numba's start (sim/native.py says when).
 *
 * The same arithmetic as sim/kernel.py, written in the same order (the module doc there states the
 * loop, steps 1-8, and the vectors of sim/plant.py); tests/test_sim_native.py holds the two to
 * 1e-12 (rows) and 1e-9 (metrics) on the same inputs. The metric columns and TINY come from
 * sim/columns.py as -D flags, so that they are stated once. Nothing here allocates: the caller
 * passes every buffer.
 */
#include <math.h>
#include <stdint.h>

#if !defined(EAGLE_M_RISE) || !defined(EAGLE_M_OVERSHOOT) || !defined(EAGLE_M_SETTLING) || \
    !defined(EAGLE_M_SSE) || !defined(EAGLE_M_PEAK_ERR) || !defined(EAGLE_M_PEAK_U) ||      \
    !defined(EAGLE_M_SATURATED) || !defined(EAGLE_N_METRICS) || !defined(EAGLE_TINY)
#error "build with the -D flags of sim/native.py (the metric columns of sim/columns.py and TINY)"
#endif

#define PI 3.14159265358979323846
#define DEG (180.0 / PI)

int eagle_sim_abi(void);
int eagle_sim_fly(const double *x0, const double *xh0, const double *ctrl, const double *pc, int obs,
                  int sat, int delay, int substeps, double Ts, double wlim, long n,
                  const double *qref, const double *noise, const double *quiet,
                  const double *torque, double *X, double *XH, double *U, uint8_t *S, double *X2,
                  double *XH2, double *U2, uint8_t *S2, double *M, double *scratch, long *rows);

/* The interface's version: sim/native.py refuses a library that answers another number. */
int eagle_sim_abi(void) { return 1; }

typedef struct {
    double h, e1, e2;
} ic_t;

static ic_t integration_constants(const double *pc, double Ts, int substeps) {
    ic_t ic;
    ic.h = Ts / substeps;
    ic.e1 = -expm1(-0.5 * pc[10] * ic.h);
    ic.e2 = -expm1(-pc[10] * ic.h);
    return ic;
}

/* (2.8a) qdot = 1/2 q (x) (0, w) */
static void qdot(double q0, double q1, double q2, double q3, double wx, double wy, double wz,
                 double d[4]) {
    d[0] = 0.5 * (-(q1 * wx + q2 * wy + q3 * wz));
    d[1] = 0.5 * (q0 * wx + (q2 * wz - q3 * wy));
    d[2] = 0.5 * (q0 * wy + (q3 * wx - q1 * wz));
    d[3] = 0.5 * (q0 * wz + (q1 * wy - q2 * wx));
}

/* One sample of (2.8a), (2.9), (2.6a) with u and tq held: kernel._integrate. */
static void integrate(const double *x, const double u[3], const double tq[3], const double *pc,
                      int substeps, ic_t ic, double xs[10]) {
    const double h = ic.h, e1 = ic.e1, e2 = ic.e2;
    const double hh = 0.5 * h, h6 = h / 6.0;
    double q0 = x[0], q1 = x[1], q2 = x[2], q3 = x[3];
    double wx = x[4], wy = x[5], wz = x[6];
    double nx = x[7], ny = x[8], nz = x[9];
    const double k1 = pc[9];
    const double ax = k1 * u[0], ay = k1 * u[1], az = k1 * u[2];
    const double cx = pc[0] * ax + pc[3] * u[0] + tq[0] * pc[25];
    const double cy = pc[1] * ay + pc[4] * u[1] + tq[1] * pc[26];
    const double cz = pc[2] * az + pc[5] * u[2] + tq[2] * pc[27];
    const double gx = pc[28], gy = pc[29], gz = pc[30];
    for (int s = 0; s < substeps; s++) {
        double d1[4], d2[4], d3[4], d4[4];
        const double bx = pc[31] * (nx - ax), by = pc[32] * (ny - ay), bz = pc[33] * (nz - az);
        const double mx = wx + hh * cx + e1 * bx, my = wy + hh * cy + e1 * by,
                     mz = wz + hh * cz + e1 * bz;
        const double fx = wx + h * cx + e2 * bx, fy = wy + h * cy + e2 * by,
                     fz = wz + h * cz + e2 * bz;
        double vx, vy, vz;
        qdot(q0, q1, q2, q3, wx, wy, wz, d1);
        const double z1x = gx * wy * wz, z1y = gy * wz * wx, z1z = gz * wx * wy;
        vx = mx + hh * z1x;
        vy = my + hh * z1y;
        vz = mz + hh * z1z;
        qdot(q0 + hh * d1[0], q1 + hh * d1[1], q2 + hh * d1[2], q3 + hh * d1[3], vx, vy, vz, d2);
        const double z2x = gx * vy * vz, z2y = gy * vz * vx, z2z = gz * vx * vy;
        vx = mx + hh * z2x;
        vy = my + hh * z2y;
        vz = mz + hh * z2z;
        qdot(q0 + hh * d2[0], q1 + hh * d2[1], q2 + hh * d2[2], q3 + hh * d2[3], vx, vy, vz, d3);
        const double z3x = gx * vy * vz, z3y = gy * vz * vx, z3z = gz * vx * vy;
        vx = fx + h * z3x;
        vy = fy + h * z3y;
        vz = fz + h * z3z;
        qdot(q0 + h * d3[0], q1 + h * d3[1], q2 + h * d3[2], q3 + h * d3[3], vx, vy, vz, d4);
        const double z4x = gx * vy * vz, z4y = gy * vz * vx, z4z = gz * vx * vy;
        q0 = q0 + h6 * (d1[0] + 2.0 * d2[0] + 2.0 * d3[0] + d4[0]);
        q1 = q1 + h6 * (d1[1] + 2.0 * d2[1] + 2.0 * d3[1] + d4[1]);
        q2 = q2 + h6 * (d1[2] + 2.0 * d2[2] + 2.0 * d3[2] + d4[2]);
        q3 = q3 + h6 * (d1[3] + 2.0 * d2[3] + 2.0 * d3[3] + d4[3]);
        wx = fx + h6 * (z1x + 2.0 * z2x + 2.0 * z3x + z4x);
        wy = fy + h6 * (z1y + 2.0 * z2y + 2.0 * z3y + z4y);
        wz = fz + h6 * (z1z + 2.0 * z2z + 2.0 * z3z + z4z);
        nx = nx - e2 * (nx - ax);
        ny = ny - e2 * (ny - ay);
        nz = nz - e2 * (nz - az);
    }
    const double iq = 1.0 / sqrt(q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3);
    xs[0] = q0 * iq;
    xs[1] = q1 * iq;
    xs[2] = q2 * iq;
    xs[3] = q3 * iq;
    xs[4] = wx;
    xs[5] = wy;
    xs[6] = wz;
    xs[7] = nx;
    xs[8] = ny;
    xs[9] = nz;
}

static double dot3(const double *a, int o, double v0, double v1, double v2) {
    return a[o] * v0 + a[o + 1] * v1 + a[o + 2] * v2;
}

static double dot6(const double *a, int o, const double *v) {
    return dot3(a, o, v[0], v[1], v[2]) + dot3(a, o + 3, v[3], v[4], v[5]);
}

static double dot9(const double *a, int o, const double *v) {
    return (dot3(a, o, v[0], v[1], v[2]) + dot3(a, o + 3, v[3], v[4], v[5])) +
           dot3(a, o + 6, v[6], v[7], v[8]);
}

static double then3(double acc, const double *a, int o, double v0, double v1, double v2) {
    return ((acc + a[o] * v0) + a[o + 1] * v1) + a[o + 2] * v2;
}

static double flush(double v) { return fabs(v) < EAGLE_TINY ? 0.0 : v; }

/* Python's min/max on two floats (the first unless the second is strictly smaller/larger). */
static double pmin(double a, double b) { return b < a ? b : a; }
static double pmax(double a, double b) { return b > a ? b : a; }

/* One control sample: kernel.sample_step (its docstring gives the arguments). */
static int sample_step(double *x, double *xh, double *up, const double *ctrl, const double *pc,
                       int obs, int sat, int delay, int substeps, ic_t ic, double wlim,
                       const double *qref, const double *noise, const double *tq, long k,
                       double rec[13]) {
    const double *nz = noise + 9 * k;
    /* 1. measurement, on the q0 >= 0 side (2.12) */
    const double s = x[0] >= 0.0 ? 1.0 : -1.0;
    const double p1 = s * x[1], p2 = s * x[2], p3 = s * x[3];
    const double y[6] = {p1 + nz[0], p2 + nz[1], p3 + nz[2], x[4] + nz[3], x[5] + nz[4], x[6] + nz[5]};
    /* 2. the estimate the controller uses, and the innovation */
    double xp[9], inn[6], xe[9], xn[9];
    for (int i = 0; i < 9; i++) xp[i] = xh[i];
    for (int i = 0; i < 6; i++) inn[i] = y[i] - xp[i];
    const int axes = ctrl[192] != 0.0;
    if (obs == 0) {
        xe[0] = p1;
        xe[1] = p2;
        xe[2] = p3;
        for (int i = 3; i < 9; i++) xe[i] = x[i + 1];
    } else if (obs == 1) {
        for (int i = 0; i < 9; i++) xe[i] = xp[i];
    } else if (axes) {
        xe[0] = xp[0] + (ctrl[135] * inn[0] + ctrl[138] * inn[3]);
        xe[1] = xp[1] + (ctrl[142] * inn[1] + ctrl[145] * inn[4]);
        xe[2] = xp[2] + (ctrl[149] * inn[2] + ctrl[152] * inn[5]);
        xe[3] = xp[3] + (ctrl[153] * inn[0] + ctrl[156] * inn[3]);
        xe[4] = xp[4] + (ctrl[160] * inn[1] + ctrl[163] * inn[4]);
        xe[5] = xp[5] + (ctrl[167] * inn[2] + ctrl[170] * inn[5]);
        xe[6] = xp[6] + (ctrl[171] * inn[0] + ctrl[174] * inn[3]);
        xe[7] = xp[7] + (ctrl[178] * inn[1] + ctrl[181] * inn[4]);
        xe[8] = xp[8] + (ctrl[185] * inn[2] + ctrl[188] * inn[5]);
    } else {
        for (int i = 0; i < 9; i++) xe[i] = xp[i] + dot6(ctrl, 135 + 6 * i, inn);
    }
    /* 3. error quaternion q_e = q_ref* (x) q_hat, vector part, q_e0 >= 0; u = -K e */
    const double a1 = xe[0], a2 = xe[1], a3 = xe[2];
    const double a0 = sqrt(pmax(0.0, 1.0 - (a1 * a1 + a2 * a2 + a3 * a3)));
    const double *r = qref + 4 * k;
    const double r0 = r[0], r1 = r[1], r2 = r[2], r3 = r[3];
    const double e0 = r0 * a0 + (r1 * a1 + r2 * a2 + r3 * a3);
    double e1 = r0 * a1 - a0 * r1 - (r2 * a3 - r3 * a2);
    double e2 = r0 * a2 - a0 * r2 - (r3 * a1 - r1 * a3);
    double e3 = r0 * a3 - a0 * r3 - (r1 * a2 - r2 * a1);
    if (e0 < 0.0) {
        e1 = -e1;
        e2 = -e2;
        e3 = -e3;
    }
    double u0, u1, u2;
    if (axes) {
        u0 = -((ctrl[111] * xe[3] + ctrl[114] * xe[6]) + ctrl[108] * e1);
        u1 = -((ctrl[121] * xe[4] + ctrl[124] * xe[7]) + ctrl[118] * e2);
        u2 = -((ctrl[131] * xe[5] + ctrl[134] * xe[8]) + ctrl[128] * e3);
    } else {
        u0 = -then3(dot3(ctrl, 111, xe[3], xe[4], xe[5]) + dot3(ctrl, 114, xe[6], xe[7], xe[8]),
                    ctrl, 108, e1, e2, e3);
        u1 = -then3(dot3(ctrl, 120, xe[3], xe[4], xe[5]) + dot3(ctrl, 123, xe[6], xe[7], xe[8]),
                    ctrl, 117, e1, e2, e3);
        u2 = -then3(dot3(ctrl, 129, xe[3], xe[4], xe[5]) + dot3(ctrl, 132, xe[6], xe[7], xe[8]),
                    ctrl, 126, e1, e2, e3);
    }
    /* 4. saturation: 0 none, 1 u_max, 2 physical, 3 both (u_max first, then the motors) */
    int bits = 0;
    if (sat == 1 || sat == 3) {
        if (u0 > ctrl[189]) {
            u0 = ctrl[189];
            bits |= 1;
        } else if (u0 < -ctrl[189]) {
            u0 = -ctrl[189];
            bits |= 1;
        }
        if (u1 > ctrl[190]) {
            u1 = ctrl[190];
            bits |= 2;
        } else if (u1 < -ctrl[190]) {
            u1 = -ctrl[190];
            bits |= 2;
        }
        if (u2 > ctrl[191]) {
            u2 = ctrl[191];
            bits |= 4;
        } else if (u2 < -ctrl[191]) {
            u2 = -ctrl[191];
            bits |= 4;
        }
    }
    if (sat == 2 || sat == 3) {
        const double uh = pc[12];
        const double t0 = uh + dot3(pc, 13, u0, u1, u2);
        const double t1 = uh + dot3(pc, 16, u0, u1, u2);
        const double t2 = uh + dot3(pc, 19, u0, u1, u2);
        const double t3 = uh + dot3(pc, 22, u0, u1, u2);
        if (t0 > 1.0 || t0 < 0.0 || t1 > 1.0 || t1 < 0.0 || t2 > 1.0 || t2 < 0.0 || t3 > 1.0 ||
            t3 < 0.0) {
            const double d0 = pmin(1.0, pmax(0.0, t0)) - uh;
            const double d1 = pmin(1.0, pmax(0.0, t1)) - uh;
            const double d2 = pmin(1.0, pmax(0.0, t2)) - uh;
            const double d3 = pmin(1.0, pmax(0.0, t3)) - uh;
            const double b0 = 0.25 * (pc[13] * d0 + pc[16] * d1 + pc[19] * d2 + pc[22] * d3);
            const double b1 = 0.25 * (pc[14] * d0 + pc[17] * d1 + pc[20] * d2 + pc[23] * d3);
            const double b2 = 0.25 * (pc[15] * d0 + pc[18] * d1 + pc[21] * d2 + pc[24] * d3);
            if (fabs(b0 - u0) > 1e-12) bits |= 1;
            if (fabs(b1 - u1) > 1e-12) bits |= 2;
            if (fabs(b2 - u2) > 1e-12) bits |= 4;
            u0 = b0;
            u1 = b1;
            u2 = b2;
        }
    }
    for (int i = 0; i < 9; i++) rec[i] = xe[i];
    rec[9] = u0;
    rec[10] = u1;
    rec[11] = u2;
    rec[12] = (double)bits;
    /* 5. observer update for the next sample (predictor from xhat[k|k-1], current from xhat[k|k]) */
    if (obs == 1 && axes) {
        xn[0] = (ctrl[0] * xp[0] + ctrl[3] * xp[3] + ctrl[6] * xp[6]) +
                (ctrl[135] * inn[0] + ctrl[138] * inn[3]) + ctrl[81] * u0;
        xn[1] = (ctrl[10] * xp[1] + ctrl[13] * xp[4] + ctrl[16] * xp[7]) +
                (ctrl[142] * inn[1] + ctrl[145] * inn[4]) + ctrl[85] * u1;
        xn[2] = (ctrl[20] * xp[2] + ctrl[23] * xp[5] + ctrl[26] * xp[8]) +
                (ctrl[149] * inn[2] + ctrl[152] * inn[5]) + ctrl[89] * u2;
        xn[3] = (ctrl[27] * xp[0] + ctrl[30] * xp[3] + ctrl[33] * xp[6]) +
                (ctrl[153] * inn[0] + ctrl[156] * inn[3]) + ctrl[90] * u0;
        xn[4] = (ctrl[37] * xp[1] + ctrl[40] * xp[4] + ctrl[43] * xp[7]) +
                (ctrl[160] * inn[1] + ctrl[163] * inn[4]) + ctrl[94] * u1;
        xn[5] = (ctrl[47] * xp[2] + ctrl[50] * xp[5] + ctrl[53] * xp[8]) +
                (ctrl[167] * inn[2] + ctrl[170] * inn[5]) + ctrl[98] * u2;
        xn[6] = (ctrl[54] * xp[0] + ctrl[57] * xp[3] + ctrl[60] * xp[6]) +
                (ctrl[171] * inn[0] + ctrl[174] * inn[3]) + ctrl[99] * u0;
        xn[7] = (ctrl[64] * xp[1] + ctrl[67] * xp[4] + ctrl[70] * xp[7]) +
                (ctrl[178] * inn[1] + ctrl[181] * inn[4]) + ctrl[103] * u1;
        xn[8] = (ctrl[74] * xp[2] + ctrl[77] * xp[5] + ctrl[80] * xp[8]) +
                (ctrl[185] * inn[2] + ctrl[188] * inn[5]) + ctrl[107] * u2;
    } else if (obs == 2 && axes) {
        xn[0] = (ctrl[0] * xe[0] + ctrl[3] * xe[3] + ctrl[6] * xe[6]) + ctrl[81] * u0;
        xn[1] = (ctrl[10] * xe[1] + ctrl[13] * xe[4] + ctrl[16] * xe[7]) + ctrl[85] * u1;
        xn[2] = (ctrl[20] * xe[2] + ctrl[23] * xe[5] + ctrl[26] * xe[8]) + ctrl[89] * u2;
        xn[3] = (ctrl[27] * xe[0] + ctrl[30] * xe[3] + ctrl[33] * xe[6]) + ctrl[90] * u0;
        xn[4] = (ctrl[37] * xe[1] + ctrl[40] * xe[4] + ctrl[43] * xe[7]) + ctrl[94] * u1;
        xn[5] = (ctrl[47] * xe[2] + ctrl[50] * xe[5] + ctrl[53] * xe[8]) + ctrl[98] * u2;
        xn[6] = (ctrl[54] * xe[0] + ctrl[57] * xe[3] + ctrl[60] * xe[6]) + ctrl[99] * u0;
        xn[7] = (ctrl[64] * xe[1] + ctrl[67] * xe[4] + ctrl[70] * xe[7]) + ctrl[103] * u1;
        xn[8] = (ctrl[74] * xe[2] + ctrl[77] * xe[5] + ctrl[80] * xe[8]) + ctrl[107] * u2;
    } else if (obs == 1) {
        for (int i = 0; i < 9; i++)
            xn[i] = then3(dot9(ctrl, 9 * i, xp) + dot6(ctrl, 135 + 6 * i, inn), ctrl, 81 + 3 * i, u0,
                          u1, u2);
    } else if (obs == 2) {
        for (int i = 0; i < 9; i++) xn[i] = then3(dot9(ctrl, 9 * i, xe), ctrl, 81 + 3 * i, u0, u1, u2);
    } else {
        for (int i = 0; i < 9; i++) xn[i] = xe[i];
    }
    /* 6. applied input (optionally one sample late) plus process noise, held over the sample */
    double v0 = u0, v1 = u1, v2 = u2;
    if (delay) {
        v0 = up[0];
        v1 = up[1];
        v2 = up[2];
    }
    up[0] = u0;
    up[1] = u1;
    up[2] = u2;
    const double u[3] = {v0 + nz[6], v1 + nz[7], v2 + nz[8]};
    const double *t = tq + 3 * k;
    const double tk[3] = {t[0], t[1], t[2]};
    double xs[10];
    integrate(x, u, tk, pc, substeps, ic, xs);
    /* 7. divergence (x - x is NaN for inf or NaN); 8. flush entries that are physically zero */
    double bad = 0.0, low = INFINITY;
    for (int i = 0; i < 10; i++) {
        bad += xs[i] - xs[i];
        low = pmin(low, fabs(xs[i]));
    }
    for (int i = 0; i < 9; i++) {
        bad += xn[i] - xn[i];
        low = pmin(low, fabs(xn[i]));
    }
    if (bad != 0.0 || low >= EAGLE_TINY) {
        for (int i = 0; i < 10; i++) x[i] = xs[i];
        for (int i = 0; i < 9; i++) xh[i] = xn[i];
        if (bad != 0.0) return 1;
    } else {
        for (int i = 0; i < 10; i++) x[i] = flush(xs[i]);
        for (int i = 0; i < 9; i++) xh[i] = flush(xn[i]);
    }
    return xs[4] * xs[4] + xs[5] * xs[5] + xs[6] * xs[6] > wlim * wlim;
}

/* atan on [0, 0.66] as Cephes writes it: kernel._atan_nonneg and kernel.atan2 (same constants). */
static const double AT_P[5] = {-8.750608600031904122785e-1, -1.615753718733365076637e1,
                               -7.500855792314704667340e1, -1.228866684490136173410e2,
                               -6.485021904942025371773e1};
static const double AT_Q[5] = {2.485846490142306297962e1, 1.650270098316988542046e2,
                               4.328810604912902668951e2, 4.853903996359136964868e2,
                               1.945506571482613964425e2};
#define AT_MOREBITS 6.123233995736765886130e-17

static double atan_nonneg(double t) {
    double y0, z, more;
    if (t > 0.66) {
        y0 = 0.25 * PI;
        z = (t - 1.0) / (t + 1.0);
        more = 0.5 * AT_MOREBITS;
    } else {
        y0 = 0.0;
        z = t;
        more = 0.0;
    }
    const double zz = z * z;
    const double p = (((AT_P[0] * zz + AT_P[1]) * zz + AT_P[2]) * zz + AT_P[3]) * zz + AT_P[4];
    const double q = ((((zz + AT_Q[0]) * zz + AT_Q[1]) * zz + AT_Q[2]) * zz + AT_Q[3]) * zz + AT_Q[4];
    return y0 + (z * zz * p / q + z + more);
}

static double fast_atan2(double y, double x) {
    const double ay = fabs(y), ax = fabs(x);
    double r;
    if (ax == ay)
        r = ax == 0.0 ? 0.0 : 0.25 * PI;
    else if (ax > ay)
        r = atan_nonneg(ay / ax);
    else
        r = (0.5 * PI - atan_nonneg(ax / ay)) + AT_MOREBITS;
    if (x < 0.0 || (x == 0.0 && copysign(1.0, x) < 0.0)) r = (PI - r) + 2.0 * AT_MOREBITS;
    return copysign(r, y);
}

/* kernel.rpy_deg: Z-Y-X roll, pitch, yaw (deg) of a unit quaternion */
static void rpy_deg(double q0, double q1, double q2, double q3, double out[3]) {
    const double s = pmin(1.0, pmax(-1.0, 2.0 * (q0 * q2 - q3 * q1)));
    out[0] = fast_atan2(2.0 * (q0 * q1 + q2 * q3), 1.0 - 2.0 * (q1 * q1 + q2 * q2)) * DEG;
    out[1] = fast_atan2(s, sqrt((1.0 - s) * (1.0 + s))) * DEG;
    out[2] = fast_atan2(2.0 * (q0 * q3 + q1 * q2), 1.0 - 2.0 * (q2 * q2 + q3 * q3)) * DEG;
}

/* kernel.axis_metrics: the step metrics of one axis over rows 0..n-1 into out (N_METRICS) */
static void axis_metrics(const double *y, const double *r, const double *u, const double *sbits,
                         int axis, long n, double Ts, double *out) {
    long ke = 0;
    double peak_u = 0.0, satd = 0.0;
    const int bit = 1 << axis;
    for (long k = 0; k < n; k++) {
        if (k > 0 && fabs(r[k] - r[k - 1]) > 1e-6) ke = k;
        const double a = fabs(u[k]);
        if (a > peak_u) peak_u = a;
        if ((int)sbits[k] & bit) satd = 1.0;
    }
    const double y0 = y[ke], r1 = r[n - 1];
    const double step = r1 - y0;
    const int has_step = fabs(step) >= 1e-3;
    const long tail = (n - ke) / 10 > 1 ? (n - ke) / 10 : 1;
    const long k_tail = n - tail;
    const double band = 0.02 * fabs(step);
    double peak_err = 0.0, acc = 0.0, over = 0.0;
    long k10 = -1, k90 = -1, klast = -1;
    for (long k = ke; k < n; k++) {
        const double yk = y[k];
        const double e = fabs(r[k] - yk);
        if (e > peak_err) peak_err = e;
        if (k >= k_tail) acc += r1 - yk;
        if (has_step) {
            const double f = (yk - y0) / step;
            if (k10 < 0 && f >= 0.1) k10 = k;
            if (k90 < 0 && f >= 0.9) k90 = k;
            const double o = (yk - r1) / step;
            if (o > over) over = o;
            if (fabs(yk - r1) > band) klast = k;
        }
    }
    out[EAGLE_M_SSE] = acc / tail;
    out[EAGLE_M_PEAK_ERR] = peak_err;
    out[EAGLE_M_PEAK_U] = peak_u;
    out[EAGLE_M_SATURATED] = satd;
    if (!has_step) {
        out[EAGLE_M_RISE] = NAN;
        out[EAGLE_M_OVERSHOOT] = NAN;
        out[EAGLE_M_SETTLING] = NAN;
        return;
    }
    out[EAGLE_M_RISE] = (k10 >= 0 && k90 >= 0) ? (k90 - k10) * Ts : NAN;
    out[EAGLE_M_OVERSHOOT] = 100.0 * over;
    if (klast == n - 1)
        out[EAGLE_M_SETTLING] = NAN;
    else if (klast < 0)
        out[EAGLE_M_SETTLING] = 0.0;
    else
        out[EAGLE_M_SETTLING] = (klast + 1 - ke) * Ts;
}

/* kernel.run_metrics of n rows (X with 10 columns, q in the first 4), scratch of 10 n doubles. */
static void run_metrics(const double *X, const double *qref, const double *U, const uint8_t *S,
                        long n, double Ts, double *M, double *scratch) {
    double *Y = scratch, *R = scratch + 3 * n, *Uc = scratch + 6 * n, *Sb = scratch + 9 * n;
    double ang[3];
    for (long k = 0; k < n; k++) {
        const double *q = X + 10 * k;
        rpy_deg(q[0], q[1], q[2], q[3], ang);
        for (int a = 0; a < 3; a++) Y[a * n + k] = ang[a];
        const double *r = qref + 4 * k;
        if (k == 0 || r[0] != r[-4] || r[1] != r[-3] || r[2] != r[-2] || r[3] != r[-1]) {
            rpy_deg(r[0], r[1], r[2], r[3], ang);
            for (int a = 0; a < 3; a++) R[a * n + k] = ang[a];
        } else {
            for (int a = 0; a < 3; a++) R[a * n + k] = R[a * n + k - 1];
        }
        for (int a = 0; a < 3; a++) Uc[a * n + k] = U[3 * k + a];
        Sb[k] = S[k];
    }
    for (int a = 0; a < 3; a++)
        axis_metrics(Y + a * n, R + a * n, Uc + a * n, Sb, a, n, Ts, M + EAGLE_N_METRICS * a);
}

/* One flight's sample k: the row of X at t_k, the sample, the rows of XH, U, S. */
static int fly_row(double *x, double *xh, double *up, const double *ctrl, const double *pc, int obs,
                   int sat, int delay, int substeps, ic_t ic, double wlim, const double *qref,
                   const double *noise, const double *torque, long k, double *X, double *XH,
                   double *U, uint8_t *S) {
    double rec[13];
    for (int i = 0; i < 10; i++) X[10 * k + i] = x[i];
    const int bad =
        sample_step(x, xh, up, ctrl, pc, obs, sat, delay, substeps, ic, wlim, qref, noise, torque, k, rec);
    for (int i = 0; i < 9; i++) XH[9 * k + i] = rec[i];
    for (int i = 0; i < 3; i++) U[3 * k + i] = rec[9 + i];
    S[k] = (uint8_t)rec[12];
    return bad;
}

/* kernel.run_measured (quiet == NULL: one flight, metrics of its rows) or kernel.run_twin (the
 * noisy flight with `noise` and its twin with `quiet` into X2.., metrics of the twin's rows).
 * Rows are C-contiguous float64 (S uint8); M is (3, N_METRICS); scratch holds 10 n doubles.
 * rows[0], rows[1] receive the rows written of each flight. Returns bit 0: the flight diverged,
 * bit 1: the twin diverged. */
int eagle_sim_fly(const double *x0, const double *xh0, const double *ctrl, const double *pc, int obs,
                  int sat, int delay, int substeps, double Ts, double wlim, long n,
                  const double *qref, const double *noise, const double *quiet,
                  const double *torque, double *X, double *XH, double *U, uint8_t *S, double *X2,
                  double *XH2, double *U2, uint8_t *S2, double *M, double *scratch, long *rows) {
    double x[10], xh[9], up[3] = {0.0, 0.0, 0.0};
    double x2[10], xh2[9], up2[3] = {0.0, 0.0, 0.0};
    for (int i = 0; i < 10; i++) x[i] = x2[i] = x0[i];
    for (int i = 0; i < 9; i++) xh[i] = xh2[i] = xh0[i];
    const ic_t ic = integration_constants(pc, Ts, substeps);
    const int twin = quiet != 0;
    long rows1 = n, rows2 = n;
    int live = 1, live2 = twin;
    for (long k = 0; k < n; k++) {
        if (live && fly_row(x, xh, up, ctrl, pc, obs, sat, delay, substeps, ic, wlim, qref, noise,
                            torque, k, X, XH, U, S)) {
            rows1 = k + 1;
            live = 0;
        }
        if (live2 && fly_row(x2, xh2, up2, ctrl, pc, obs, sat, delay, substeps, ic, wlim, qref,
                             quiet, torque, k, X2, XH2, U2, S2)) {
            rows2 = k + 1;
            live2 = 0;
        }
        if (!(live || live2)) break;
    }
    rows[0] = rows1;
    rows[1] = twin ? rows2 : 0;
    if (twin)
        run_metrics(X2, qref, U2, S2, rows2, Ts, M, scratch);
    else
        run_metrics(X, qref, U, S, rows1, Ts, M, scratch);
    return (live ? 0 : 1) | (twin && !live2 ? 2 : 0);
}
