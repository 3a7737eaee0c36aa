/* Throws everything at the flight-controller core and its link, with floating-point traps on
 * (invalid, division by zero, overflow) and the build's sanitizers: random bytes, valid frames of
 * every type with random payloads, bit flips of valid frames, gain-set uploads whose bytes are
 * random or corrupted (with a correct or a wrong SHA-256), and sensors that are NaN, infinite,
 * huge or subnormal. Exits 0 if nothing trapped, the core never flew a set that was not accepted
 * by eagle_fc_stage, every output stayed finite and within u_max, and the line's buffers stayed
 * within their bounds. Usage: fc_fuzz SEED ITERATIONS */
#define _GNU_SOURCE
#include <fenv.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "eagle_check.h"
#include "eagle_config.h" /* the controller's own model: to build sets it must accept */
#include "eagle_fc.h"
#include "eagle_link.h"
#include "eagle_sha256.h"

static eagle_fc_t fc;
static eagle_link_t lk;
static unsigned long long rng_state;

static unsigned rnd(void) { /* xorshift64* */
    rng_state ^= rng_state >> 12;
    rng_state ^= rng_state << 25;
    rng_state ^= rng_state >> 27;
    return (unsigned)((rng_state * 2685821657736338717ull) >> 33);
}

static double weird(void) {
    switch (rnd() % 10) {
    case 0: return NAN;
    case 1: return INFINITY;
    case 2: return -INFINITY;
    case 3: return 1e300;
    case 4: return 4.9e-324;
    case 5: return -1e30;
    case 6: {
        unsigned long long b = ((unsigned long long)rnd() << 32) | rnd();
        double x;
        memcpy(&x, &b, sizeof x); /* any bit pattern, signalling NaNs included */
        return x;
    }
    default: return ((double)(rnd() % 2000000) - 1e6) / 1e6;
    }
}

/* a value in loop precision from any bit pattern, never through an out-of-range conversion */
static eagle_real_t any_real(void) {
#ifdef EAGLE_REAL_DOUBLE
    return weird();
#else
    uint32_t b = rnd();
    float f;
    if (rnd() % 3 == 0) return (float)(((double)(rnd() % 2000) - 1000.0) / 1000.0);
    memcpy(&f, &b, sizeof f);
    return f;
#endif
}

static void frame(uint8_t type, uint8_t version, const uint8_t *p, size_t n, int flip) {
    uint8_t raw[300], enc[320];
    size_t e;
    uint16_t crc;
    if (n > 250) n = 250;
    raw[0] = type;
    raw[1] = version;
    memcpy(raw + 2, p, n);
    crc = eagle_crc16(raw, n + 2);
    raw[n + 2] = (uint8_t)crc;
    raw[n + 3] = (uint8_t)(crc >> 8);
    e = eagle_cobs_encode(raw, n + 4, enc);
    if (flip && e > 0) enc[rnd() % e] ^= (uint8_t)(1u << (rnd() % 8));
    enc[e++] = 0;
    eagle_link_rx(&lk, &fc, enc, e);
}

static int check_outputs(const eagle_output_t *o) {
    const eagle_gains_t *g = eagle_fc_active(&fc);
    int i;
    for (i = 0; i < 3; i++) {
        if (!eagle_finite_double((double)o->u[i]) || fabs((double)o->u[i]) > (double)g->u_max[i]) return 1;
        if (!eagle_finite_double((double)o->n_hat[i])) return 1;
    }
    for (i = 0; i < 4; i++)
        if (!eagle_finite_double((double)o->throttle[i]) || o->throttle[i] < 0 || o->throttle[i] > 1) return 1;
    if (lk.tx_len > EAGLE_TX_SIZE || lk.rx_n > EAGLE_ENCODED_MAX || lk.up_have > EAGLE_BLOB_SIZE) return 1;
    return 0;
}

int main(int argc, char **argv) {
    unsigned long it, iters;
    uint8_t p[260], blob[EAGLE_BLOB_SIZE], digest[32], accepted[4096][8];
    int n_accepted = 0, i;
    eagle_sensors_t s;
    eagle_output_t o;
    if (argc != 3) return 2;
    rng_state = strtoull(argv[1], NULL, 10) * 0x9E3779B97F4A7C15ull + 1;
    iters = strtoul(argv[2], NULL, 10);
    feenableexcept(FE_INVALID | FE_DIVBYZERO | FE_OVERFLOW);
    eagle_fc_init(&fc);
    eagle_link_init(&lk);
    memcpy(accepted[n_accepted++], eagle_fc_active(&fc)->zid, 8);
    for (it = 0; it < iters; it++) {
        unsigned what = rnd() % 12;
        size_t n = rnd() % 120, k;
        for (k = 0; k < n; k++) p[k] = (uint8_t)rnd();
        if (what == 0) { /* raw garbage */
            eagle_link_rx(&lk, &fc, p, n);
        } else if (what <= 3) { /* a frame of a known type, random payload, sometimes flipped */
            static const uint8_t types[] = {1, 2, 3, 4, 5, 6, 7, 0x81, 0x7f, 0};
            frame(types[rnd() % 10], (uint8_t)(rnd() % 4 == 0 ? rnd() : 1), p, n, (int)(rnd() % 4 == 0));
        } else if (what == 6) { /* a valid set (the own model, the built-in gains scaled), at times damaged */
            double scale = 1.0 + 0.002 * (double)(rnd() % 10), x;
            uint16_t token = (uint16_t)rnd();
            memset(blob, 0, sizeof blob);
            blob[0] = 1;
            blob[1] = 9;
            blob[2] = 3;
            blob[3] = 6;
            blob[4] = (uint8_t)EAGLE_CONFIG_INITIAL_OBSERVER;
            x = EAGLE_CONFIG_FS_HZ;
            memcpy(blob + EAGLE_BLOB_FS, &x, 8);
            for (k = 0; k < 8; k++) blob[EAGLE_BLOB_ZID + k] = (uint8_t)rnd();
            memcpy(blob + EAGLE_BLOB_AD, eagle_config_Ad, sizeof eagle_config_Ad);
            memcpy(blob + EAGLE_BLOB_BD, eagle_config_Bd, sizeof eagle_config_Bd);
            memcpy(blob + EAGLE_BLOB_CD, eagle_config_Cd, sizeof eagle_config_Cd);
            for (k = 0; k < 27; k++) {
                x = eagle_config_K[k] * scale;
                memcpy(blob + EAGLE_BLOB_K + 8 * k, &x, 8);
            }
            memcpy(blob + EAGLE_BLOB_L, eagle_config_L, sizeof eagle_config_L);
            memcpy(blob + EAGLE_BLOB_UMAX, eagle_config_u_max, sizeof eagle_config_u_max);
            (void)eagle_config_mix;
            (void)eagle_config_zid;
            eagle_sha256(blob, EAGLE_BLOB_SIZE, digest);
            if (rnd() % 3 == 0) blob[rnd() % EAGLE_BLOB_SIZE] ^= (uint8_t)(1u << (rnd() % 8)); /* after the hash */
            p[0] = (uint8_t)token;
            p[1] = (uint8_t)(token >> 8);
            p[2] = (uint8_t)(EAGLE_BLOB_SIZE & 0xff);
            p[3] = (uint8_t)(EAGLE_BLOB_SIZE >> 8);
            memcpy(p + 4, digest, 8);
            frame(EAGLE_MSG_BEGIN, 1, p, 12, 0);
            for (k = 0; k < EAGLE_BLOB_SIZE; k += EAGLE_CHUNK_MAX) {
                size_t len = EAGLE_BLOB_SIZE - k < EAGLE_CHUNK_MAX ? EAGLE_BLOB_SIZE - k : EAGLE_CHUNK_MAX;
                p[0] = (uint8_t)token;
                p[1] = (uint8_t)(token >> 8);
                p[2] = (uint8_t)k;
                p[3] = (uint8_t)(k >> 8);
                memcpy(p + 4, blob + k, len);
                frame(EAGLE_MSG_CHUNK, 1, p, len + 4, (int)(rnd() % 30 == 0));
            }
            p[0] = (uint8_t)token;
            p[1] = (uint8_t)(token >> 8);
            frame(EAGLE_MSG_COMMIT, 1, p, 2, 0);
            if (fc.swap == 1 && n_accepted < 4096) memcpy(accepted[n_accepted++], fc.slot[fc.active ^ 1].zid, 8);
        } else if (what <= 5) { /* a whole upload of random or damaged gain-set bytes */
            uint16_t token = (uint16_t)rnd();
            uint8_t claimed[8];
            for (k = 0; k < EAGLE_BLOB_SIZE; k++) blob[k] = (uint8_t)rnd();
            blob[0] = rnd() % 4 ? 1 : (uint8_t)rnd();
            blob[1] = 9;
            blob[2] = 3;
            blob[3] = 6;
            blob[4] = (uint8_t)(1 + rnd() % 2);
            blob[5] = blob[6] = blob[7] = 0;
            if (rnd() % 2) { /* plausible numbers: the own model's size, small gains */
                for (k = 8; k + 8 <= EAGLE_BLOB_SIZE; k += 8) {
                    double x = k == 8 ? 238.0 : rnd() % 3 == 0 ? weird() : ((double)(rnd() % 2001) - 1000.0) * 1e-3;
                    memcpy(blob + k, &x, 8); /* no arithmetic on the weird values: only the core's */
                }
            }
            eagle_sha256(blob, EAGLE_BLOB_SIZE, digest);
            memcpy(claimed, digest, 8);
            if (rnd() % 3 == 0) claimed[rnd() % 8] ^= 1;
            p[0] = (uint8_t)token;
            p[1] = (uint8_t)(token >> 8);
            p[2] = (uint8_t)(EAGLE_BLOB_SIZE & 0xff);
            p[3] = (uint8_t)(EAGLE_BLOB_SIZE >> 8);
            memcpy(p + 4, claimed, 8);
            frame(EAGLE_MSG_BEGIN, 1, p, 12, 0);
            for (k = 0; k < EAGLE_BLOB_SIZE; k += EAGLE_CHUNK_MAX) {
                size_t len = EAGLE_BLOB_SIZE - k < EAGLE_CHUNK_MAX ? EAGLE_BLOB_SIZE - k : EAGLE_CHUNK_MAX;
                p[0] = (uint8_t)token;
                p[1] = (uint8_t)(token >> 8);
                p[2] = (uint8_t)k;
                p[3] = (uint8_t)(k >> 8);
                memcpy(p + 4, blob + k, len);
                if (rnd() % 50 == 0) continue; /* a chunk lost on the line */
                frame(EAGLE_MSG_CHUNK, 1, p, len + 4, (int)(rnd() % 40 == 0));
            }
            p[0] = (uint8_t)token;
            p[1] = (uint8_t)(token >> 8);
            frame(EAGLE_MSG_COMMIT, 1, p, 2, 0);
            if (fc.swap == 1 && n_accepted < 4096) memcpy(accepted[n_accepted++], fc.slot[fc.active ^ 1].zid, 8);
        }
        /* a sample with sane or weird sensors */
        for (i = 0; i < 4; i++) s.q[i] = rnd() % 5 ? (eagle_real_t)(i == 0 ? 1.0 : 0.01 * ((int)(rnd() % 21) - 10)) : any_real();
        for (i = 0; i < 3; i++) s.gyro[i] = rnd() % 5 ? (eagle_real_t)(0.1 * ((int)(rnd() % 21) - 10)) : any_real();
        s.lost = (uint16_t)(rnd() % 50 == 0 ? rnd() : 0);
        if (rnd() % 200 == 0) { /* arm, disarm, references, through the link */
            p[0] = p[1] = 7;
            frame((uint8_t)(EAGLE_MSG_ARM + rnd() % 2), 1, p, 2, 0);
        }
        eagle_fc_step(&fc, &s, &o);
        eagle_link_service(&lk, &fc);
        eagle_link_state(&lk, &fc, &o);
        if (check_outputs(&o)) {
            fprintf(stderr, "fc_fuzz: output out of bounds at iteration %lu\n", it);
            return 1;
        }
        for (i = 0; i < n_accepted; i++)
            if (memcmp(accepted[i], eagle_fc_active(&fc)->zid, 8) == 0) break;
        if (i == n_accepted) {
            fprintf(stderr, "fc_fuzz: flying a set that eagle_fc_stage never accepted\n");
            return 1;
        }
        if (rnd() % 3 == 0) { /* the line drains */
            size_t len;
            (void)eagle_link_tx_peek(&lk, &len);
            eagle_link_tx_consume(&lk, len);
        }
    }
    printf("fc_fuzz: %lu iterations, frames_ok=%lu crc_errors=%lu cobs_errors=%lu overflows=%lu "
           "unknown=%lu bad_version=%lu bad_length=%lu applied=%lu rejected=%lu swaps=%lu sensor_faults=%lu\n",
           iters, (unsigned long)lk.stats.frames_ok, (unsigned long)lk.stats.crc_errors,
           (unsigned long)lk.stats.cobs_errors, (unsigned long)lk.stats.overflows, (unsigned long)lk.stats.unknown,
           (unsigned long)lk.stats.bad_version, (unsigned long)lk.stats.bad_length, (unsigned long)lk.stats.applied,
           (unsigned long)lk.stats.rejected, (unsigned long)fc.swaps, (unsigned long)fc.sensor_faults);
    return 0;
}
