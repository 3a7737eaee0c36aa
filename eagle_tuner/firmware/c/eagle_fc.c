/* The flight-controller core (eagle_fc.h). The step is the loop of eagle_tuner/sim/kernel.py's
 * module doc, steps 1-5, for the observer forms of docs/protocol.md, with u limited to u_max and
 * then to the motors' throttle range ("both"), as the simulated vehicle flies. */
#include "eagle_fc.h"

#include <math.h>
#include <string.h>

#include "eagle_check.h"
#include "eagle_config.h" /* generated: the model, limits and initial gains (eagle-tuner firmware) */
#include "eagle_sha256.h"

#define NX EAGLE_NX
#define NU EAGLE_NU
#define NY EAGLE_NY

/* Largest |estimate entry| kept: beyond it the observer is restarted (no overflow can follow). */
#define XHAT_MAX 1e6

/* Loop-precision maths: float functions in a float build (a Cortex-M4F has no double unit). */
#ifdef EAGLE_REAL_DOUBLE
#define RSQRT sqrt
#define RABS fabs
#define RFINITE eagle_finite_double
#else
#define RSQRT sqrtf
#define RABS fabsf
#define RFINITE eagle_finite_float
#endif

uint16_t eagle_get_u16(const uint8_t *p) { return (uint16_t)(p[0] | (p[1] << 8)); }

uint32_t eagle_get_u32(const uint8_t *p) {
    return (uint32_t)p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16) | ((uint32_t)p[3] << 24);
}

uint64_t eagle_get_u64(const uint8_t *p) {
    return (uint64_t)eagle_get_u32(p) | ((uint64_t)eagle_get_u32(p + 4) << 32);
}

double eagle_get_f64(const uint8_t *p) {
    uint64_t b = eagle_get_u64(p);
    double x;
    memcpy(&x, &b, sizeof x);
    return x;
}

double eagle_fc_rate_hz(void) { return EAGLE_CONFIG_FS_HZ; }
double eagle_fc_k_limit(void) { return EAGLE_CONFIG_K_LIMIT; }
double eagle_fc_u_limit(void) { return EAGLE_CONFIG_U_LIMIT; }
double eagle_fc_model_tol(void) { return EAGLE_CONFIG_MODEL_TOL; }

/* A limit in loop precision that never exceeds the double it came from (a float rounded up
 * would let |u| pass u_max by half an ulp). */
static eagle_real_t toward_zero(double x) {
    eagle_real_t r = (eagle_real_t)x;
#ifndef EAGLE_REAL_DOUBLE
    if (fabs((double)r) > fabs(x)) r = nextafterf(r, 0.0f);
#endif
    return r;
}

static void load_gains(eagle_gains_t *g, const double *K, const double *L, const double *u_max,
                       uint8_t observer, uint8_t allow, const uint8_t zid[8], const uint8_t wid[8]) {
    int i;
    for (i = 0; i < NU * NX; i++) g->K[i] = (eagle_real_t)K[i];
    for (i = 0; i < NX * NY; i++) g->L[i] = (eagle_real_t)L[i];
    for (i = 0; i < NU; i++) g->u_max[i] = toward_zero(u_max[i]);
    g->observer = observer;
    g->allow_in_flight = allow;
    memcpy(g->zid, zid, 8);
    memcpy(g->wid, wid, 8);
}

static void put_f64(uint8_t *p, double x) {
    uint64_t b;
    int i;
    memcpy(&b, &x, sizeof b);
    for (i = 0; i < 8; i++) p[i] = (uint8_t)(b >> (8 * i));
}

void eagle_fc_init(eagle_fc_t *fc) {
    static const uint8_t zero[8] = {0, 0, 0, 0, 0, 0, 0, 0};
    eagle_sha256_t h;
    uint8_t buf[8], digest[32];
    int i;
    memset(fc, 0, sizeof *fc);
    for (i = 0; i < NX * NX; i++) fc->Ad[i] = (eagle_real_t)eagle_config_Ad[i];
    for (i = 0; i < NX * NU; i++) fc->Bd[i] = (eagle_real_t)eagle_config_Bd[i];
    fc->u_hover = (eagle_real_t)EAGLE_CONFIG_U_HOVER;
    for (i = 0; i < 12; i++) fc->mix[i] = (eagle_real_t)eagle_config_mix[i];
    fc->policy_in_flight = EAGLE_CONFIG_POLICY_IN_FLIGHT;
    load_gains(&fc->slot[0], eagle_config_K, eagle_config_L, eagle_config_u_max, EAGLE_CONFIG_INITIAL_OBSERVER,
               EAGLE_CONFIG_INITIAL_ALLOW_IN_FLIGHT, eagle_config_zid, zero);
    fc->slot[1] = fc->slot[0];
    fc->q_ref[0] = 1;
    fc->q_last[0] = 1;
    eagle_sha256_init(&h);
    for (i = 0; i < NX * NX; i++) {
        put_f64(buf, eagle_config_Ad[i]);
        eagle_sha256_update(&h, buf, 8);
    }
    for (i = 0; i < NX * NU; i++) {
        put_f64(buf, eagle_config_Bd[i]);
        eagle_sha256_update(&h, buf, 8);
    }
    for (i = 0; i < NY * NX; i++) {
        put_f64(buf, eagle_config_Cd[i]);
        eagle_sha256_update(&h, buf, 8);
    }
    eagle_sha256_final(&h, digest);
    memcpy(fc->model_id, digest, 8);
}

const eagle_gains_t *eagle_fc_active(const eagle_fc_t *fc) { return &fc->slot[fc->active & 1]; }

int eagle_fc_post(eagle_fc_t *fc, const eagle_command_t *cmd) {
    if (fc->cmd_posted) return -1;
    fc->cmd = *cmd;
    EAGLE_BARRIER();
    fc->cmd_posted = 1;
    return 0;
}

/* -- the sample ------------------------------------------------------------------------------ */

static int plausible(const eagle_sensors_t *s) {
    int i;
    eagle_real_t n2 = 0;
    for (i = 0; i < 4; i++) {
        if (!RFINITE(s->q[i]) || !(RABS(s->q[i]) <= (eagle_real_t)1.5)) return 0;
        n2 += s->q[i] * s->q[i];
    }
    for (i = 0; i < 3; i++)
        if (!RFINITE(s->gyro[i]) || !(RABS(s->gyro[i]) <= (eagle_real_t)EAGLE_CONFIG_GYRO_MAX))
            return 0;
    return n2 >= (eagle_real_t)0.25 && n2 <= (eagle_real_t)2.25;
}

/* y = (s q1, s q2, s q3, wx, wy, wz) with s the sign of q0: the q0 >= 0 side of (2.12). */
static void measure(const eagle_sensors_t *s, eagle_real_t y[NY]) {
    eagle_real_t sg = s->q[0] >= 0 ? (eagle_real_t)1 : (eagle_real_t)-1;
    int i;
    for (i = 0; i < 3; i++) {
        y[i] = sg * s->q[1 + i];
        y[3 + i] = s->gyro[i];
    }
}

static void restart_estimate(eagle_fc_t *fc, const eagle_real_t *y) {
    int i;
    for (i = 0; i < NX; i++) fc->xhat[i] = (y != NULL && i < NY) ? y[i] : (eagle_real_t)0;
}

static void take_commands(eagle_fc_t *fc, int valid, const eagle_real_t *y) {
    const eagle_gains_t *next;
    int i;
    if (fc->swap == 1) { /* the sample boundary: the whole staged set, or nothing */
        next = &fc->slot[(fc->active ^ 1) & 1];
        if (fc->armed && !(fc->policy_in_flight && next->allow_in_flight)) {
            fc->swap = 2;
        } else {
            fc->active = (uint8_t)((fc->active ^ 1) & 1);
            fc->swaps++;
            EAGLE_BARRIER();
            fc->swap = 0;
        }
    }
    if (fc->cmd_posted) {
        const eagle_command_t *c = &fc->cmd;
        if (c->type == EAGLE_CMD_ARM && !fc->armed) {
            if (valid) {
                fc->armed = 1;
                restart_estimate(fc, y); /* from the measurement, motors at hover (n = 0) */
            } else {
                fc->arm_refused++;
            }
        } else if (c->type == EAGLE_CMD_DISARM) {
            fc->armed = 0;
        } else if (c->type == EAGLE_CMD_REFERENCE) {
            for (i = 0; i < 4; i++) fc->q_ref[i] = c->q_ref[i];
        }
        EAGLE_BARRIER();
        fc->cmd_posted = 0;
    }
}

void eagle_fc_step(eagle_fc_t *fc, const eagle_sensors_t *s, eagle_output_t *out) {
    const eagle_gains_t *g;
    eagle_real_t y[NY], inn[NY], xe[NX], xn[NX], u[NU], thr[4];
    eagle_real_t p0, p1, p2, p3, r0, r1, r2, r3, e0, e1, e2, e3, acc, uh;
    int valid = plausible(s), i, j, m, a, clipped = 0, fresh = 0;
    uint8_t bits = 0;

    fc->missed += s->lost;
    if (valid) {
        measure(s, y);
        for (i = 0; i < 4; i++) fc->q_last[i] = s->q[i];
        for (i = 0; i < 3; i++) fc->w_last[i] = s->gyro[i];
    } else {
        fc->sensor_faults++;
    }
    take_commands(fc, valid, valid ? y : NULL);
    g = eagle_fc_active(fc);
    memset(out, 0, sizeof *out);
    for (i = 0; i < 4; i++) out->q[i] = fc->q_last[i];
    for (i = 0; i < 3; i++) out->w[i] = fc->w_last[i];
    out->sensor_fault = (uint8_t)!valid;
    fc->seq++;
    if (!fc->armed) return; /* motors off, u = 0, nothing estimated */
    out->armed = 1;
    out->thrust = fc->u_hover;

    /* 1-2. the innovation y - Cd xhat[k|k-1] and the estimate the controller uses */
    for (j = 0; j < NY; j++) inn[j] = valid ? y[j] - fc->xhat[j] : (eagle_real_t)0;
    for (i = 0; i < NX; i++) {
        acc = 0;
        if (g->observer == 2)
            for (j = 0; j < NY; j++) acc += g->L[NY * i + j] * inn[j];
        xe[i] = fc->xhat[i] + acc;
    }
    /* 3. q_e = q_ref* (x) q_hat, q_hat = (sqrt(1 - |p|^2), p), on the q_e0 >= 0 side; u = -K e */
    p1 = xe[0];
    p2 = xe[1];
    p3 = xe[2];
    acc = (eagle_real_t)1 - (p1 * p1 + p2 * p2 + p3 * p3);
    p0 = acc > 0 ? RSQRT(acc) : (eagle_real_t)0;
    r0 = fc->q_ref[0];
    r1 = fc->q_ref[1];
    r2 = fc->q_ref[2];
    r3 = fc->q_ref[3];
    e0 = r0 * p0 + (r1 * p1 + r2 * p2 + r3 * p3);
    e1 = r0 * p1 - p0 * r1 - (r2 * p3 - r3 * p2);
    e2 = r0 * p2 - p0 * r2 - (r3 * p1 - r1 * p3);
    e3 = r0 * p3 - p0 * r3 - (r1 * p2 - r2 * p1);
    if (e0 < 0) {
        e1 = -e1;
        e2 = -e2;
        e3 = -e3;
    }
    for (a = 0; a < NU; a++) {
        const eagle_real_t *k = &g->K[NX * a];
        acc = k[0] * e1 + k[1] * e2 + k[2] * e3;
        for (j = 3; j < NX; j++) acc += k[j] * xe[j];
        u[a] = -acc;
    }
    /* 4. u_max per axis, then each motor's throttle u_h + MIX u in [0, 1], u recovered by MIX' / 4 */
    for (a = 0; a < NU; a++) {
        if (u[a] > g->u_max[a]) {
            u[a] = g->u_max[a];
            bits |= (uint8_t)(1u << a);
        } else if (u[a] < -g->u_max[a]) {
            u[a] = -g->u_max[a];
            bits |= (uint8_t)(1u << a);
        }
    }
    uh = fc->u_hover;
    for (m = 0; m < 4; m++) {
        eagle_real_t t = uh + fc->mix[3 * m] * u[0] + fc->mix[3 * m + 1] * u[1] + fc->mix[3 * m + 2] * u[2];
        if (t > 1) {
            t = 1;
            clipped = 1;
        } else if (t < 0) {
            t = 0;
            clipped = 1;
        }
        thr[m] = t;
    }
    if (clipped) {
        for (a = 0; a < NU; a++) {
            acc = 0;
            for (m = 0; m < 4; m++) acc += fc->mix[3 * m + a] * (thr[m] - uh);
            acc = (eagle_real_t)0.25 * acc;
            if (RABS(acc - u[a]) > (eagle_real_t)1e-12) bits |= (uint8_t)(1u << a);
            u[a] = acc;
        }
    }
    /* 5. the observer, fed the u really sent: predictor from xhat[k|k-1], current from xhat[k|k] */
    for (i = 0; i < NX; i++) {
        acc = 0;
        if (g->observer == 2) {
            for (j = 0; j < NX; j++) acc += fc->Ad[NX * i + j] * xe[j];
        } else {
            for (j = 0; j < NX; j++) acc += fc->Ad[NX * i + j] * fc->xhat[j];
            for (j = 0; j < NY; j++) acc += g->L[NY * i + j] * inn[j];
        }
        xn[i] = acc + fc->Bd[NU * i] * u[0] + fc->Bd[NU * i + 1] * u[1] + fc->Bd[NU * i + 2] * u[2];
        if (!RFINITE(xn[i]) || !(RABS(xn[i]) <= (eagle_real_t)XHAT_MAX)) fresh = 1;
    }
    if (fresh) { /* cannot follow from a checked set; kept so that nothing can ever overflow */
        fc->estimate_resets++;
        restart_estimate(fc, valid ? y : NULL);
    } else {
        for (i = 0; i < NX; i++) fc->xhat[i] = xn[i];
    }
    for (a = 0; a < NU; a++) out->u[a] = u[a];
    for (m = 0; m < 4; m++) out->throttle[m] = thr[m];
    for (i = 0; i < 3; i++) out->n_hat[i] = xe[6 + i];
    out->saturated = bits;
}

/* -- staging: every rule, on the controller's own model ------------------------------------------ */

static int all_finite(const uint8_t *p, int count) {
    int i;
    for (i = 0; i < count; i++)
        if (!eagle_finite_bits64(eagle_get_u64(p + 8 * i))) return 0;
    return 1;
}

static void read_f64s(const uint8_t *p, double *out, int count) {
    int i;
    for (i = 0; i < count; i++) out[i] = eagle_get_f64(p + 8 * i);
}

static int reject(eagle_verdict_t *v, uint8_t code, uint8_t detail, double value) {
    v->code = code;
    v->detail = detail;
    v->value = value;
    return code;
}

/* Static scratch for the checks (not on the stack: ~3.5 kB), used only by eagle_fc_stage. */
static struct {
    double Ad[NX * NX], Bd[NX * NU], Cd[NY * NX], K[NU * NX], L[NX * NY], u_max[NU];
    double M[NX * NX];
} scratch;

int eagle_fc_stage(eagle_fc_t *fc, const uint8_t *b, size_t len, const uint8_t claimed[8], eagle_verdict_t *v) {
    static const uint8_t zero[8] = {0, 0, 0, 0, 0, 0, 0, 0};
    uint8_t digest[32];
    double fs, peak, worst, rho, x;
    int i, j, k, worst_at = 0;
    const eagle_gains_t *now = eagle_fc_active(fc);

    memset(v, 0, sizeof *v);
    if (fc->swap != 0) return reject(v, EAGLE_REJ_BUSY, 0, 0.0); /* the previous set still waits */
    if (len < 1 || b[0] != EAGLE_BLOB_VERSION) return reject(v, EAGLE_REJ_SCHEMA, 0, len < 1 ? 0.0 : b[0]);
    if (len != EAGLE_BLOB_SIZE) return reject(v, EAGLE_REJ_SHAPE, 0, (double)len);
    eagle_sha256(b, len, digest);
    memcpy(v->wid, digest, 8);
    memcpy(v->zid, b + EAGLE_BLOB_ZID, 8);
    if (memcmp(digest, claimed, 8) != 0) return reject(v, EAGLE_REJ_INTEGRITY, 0, 0.0);
    if (b[1] != NX || b[2] != NU || b[3] != NY) return reject(v, EAGLE_REJ_SHAPE, 1, 0.0);
    if ((b[4] != 1 && b[4] != 2) || (b[5] & 0xfe) != 0 || b[6] != 0 || b[7] != 0)
        return reject(v, EAGLE_REJ_SCHEMA, 1, 0.0);
    if (!all_finite(b + EAGLE_BLOB_FS, 1) || !all_finite(b + EAGLE_BLOB_AD, 81 + 27 + 54 + 27 + 54 + 3))
        return reject(v, EAGLE_REJ_NON_FINITE, 0, 0.0);
    fs = eagle_get_f64(b + EAGLE_BLOB_FS);
    if (!(fabs(fs - EAGLE_CONFIG_FS_HZ) <= 1e-9 * EAGLE_CONFIG_FS_HZ)) return reject(v, EAGLE_REJ_RATE, 0, fs);
    read_f64s(b + EAGLE_BLOB_AD, scratch.Ad, NX * NX);
    read_f64s(b + EAGLE_BLOB_BD, scratch.Bd, NX * NU);
    read_f64s(b + EAGLE_BLOB_CD, scratch.Cd, NY * NX);
    read_f64s(b + EAGLE_BLOB_K, scratch.K, NU * NX);
    read_f64s(b + EAGLE_BLOB_L, scratch.L, NX * NY);
    read_f64s(b + EAGLE_BLOB_UMAX, scratch.u_max, NU);
    /* limit: u_max in (0, u_limit], |K| and |L| within the bound */
    peak = 0.0;
    for (i = 0; i < NU; i++) {
        if (!(scratch.u_max[i] > 0.0)) return reject(v, EAGLE_REJ_LIMIT, 0, scratch.u_max[i]);
        if (scratch.u_max[i] > peak) peak = scratch.u_max[i];
    }
    if (peak > EAGLE_CONFIG_U_LIMIT) return reject(v, EAGLE_REJ_LIMIT, 1, peak);
    peak = 0.0;
    for (i = 0; i < NU * NX; i++)
        if (fabs(scratch.K[i]) > peak) peak = fabs(scratch.K[i]);
    if (peak > EAGLE_CONFIG_K_LIMIT) return reject(v, EAGLE_REJ_LIMIT, 2, peak);
    peak = 0.0;
    for (i = 0; i < NX * NY; i++)
        if (fabs(scratch.L[i]) > peak) peak = fabs(scratch.L[i]);
    if (peak > EAGLE_CONFIG_K_LIMIT) return reject(v, EAGLE_REJ_LIMIT, 3, peak);
    /* model: the set's Ad, Bd, Cd against the controller's own */
    worst = eagle_rel_frobenius(scratch.Ad, eagle_config_Ad, NX * NX);
    x = eagle_rel_frobenius(scratch.Bd, eagle_config_Bd, NX * NU);
    if (x > worst) {
        worst = x;
        worst_at = 1;
    }
    x = eagle_rel_frobenius(scratch.Cd, eagle_config_Cd, NY * NX);
    if (x > worst) {
        worst = x;
        worst_at = 2;
    }
    if (worst > EAGLE_CONFIG_MODEL_TOL) return reject(v, EAGLE_REJ_MODEL, (uint8_t)worst_at, worst);
    /* unstable: rho(Ad - Bd K) on the OWN model, never the set's */
    for (i = 0; i < NX; i++)
        for (j = 0; j < NX; j++) {
            x = eagle_config_Ad[NX * i + j];
            for (k = 0; k < NU; k++) x -= eagle_config_Bd[NU * i + k] * scratch.K[NX * k + j];
            scratch.M[NX * i + j] = x;
        }
    if (eagle_spectral_radius(scratch.M, NX, &rho) != 0) return reject(v, EAGLE_REJ_UNSTABLE, 1, -1.0);
    if (!(rho < 1.0)) return reject(v, EAGLE_REJ_UNSTABLE, 0, rho);
    /* observer_unstable: predictor Ad - L Cd, current (I - L Cd) Ad, on the own model */
    for (i = 0; i < NX; i++)
        for (j = 0; j < NX; j++) {
            if (b[4] == 1) {
                x = eagle_config_Ad[NX * i + j];
                for (k = 0; k < NY; k++) x -= scratch.L[NY * i + k] * eagle_config_Cd[NX * k + j];
            } else {
                int r;
                x = 0.0;
                for (r = 0; r < NX; r++) { /* row i of (I - L Cd) times column j of Ad */
                    double ilc = (i == r) ? 1.0 : 0.0;
                    for (k = 0; k < NY; k++) ilc -= scratch.L[NY * i + k] * eagle_config_Cd[NX * k + r];
                    x += ilc * eagle_config_Ad[NX * r + j];
                }
            }
            scratch.M[NX * i + j] = x;
        }
    if (eagle_spectral_radius(scratch.M, NX, &rho) != 0) return reject(v, EAGLE_REJ_OBSERVER_UNSTABLE, 1, -1.0);
    if (!(rho < 1.0)) return reject(v, EAGLE_REJ_OBSERVER_UNSTABLE, 0, rho);
    /* the same bytes as the set flying now: accepted again, nothing changes */
    if (memcmp(digest, now->wid, 8) == 0 || (memcmp(now->wid, zero, 8) == 0 && memcmp(v->zid, now->zid, 8) == 0)) {
        v->unchanged = 1;
        return reject(v, EAGLE_OK, 0, 0.0);
    }
    if (fc->armed && !(fc->policy_in_flight && (b[5] & 1)))
        return reject(v, EAGLE_REJ_ARMED, fc->policy_in_flight, 0.0);
    load_gains(&fc->slot[(fc->active ^ 1) & 1], scratch.K, scratch.L, scratch.u_max, b[4], (uint8_t)(b[5] & 1),
               b + EAGLE_BLOB_ZID, digest);
    EAGLE_BARRIER();
    fc->swap = 1;
    return reject(v, EAGLE_OK, 0, 0.0);
}
