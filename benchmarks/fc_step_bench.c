/* Times the flight-controller core on this machine (benchmarks/bench_firmware.py): the median of
 * repeated blocks of control samples (armed, with a reference), and of full checks of a valid gain
 * set (SHA-256 of the bytes, limits, model, two spectral radii). Prints "step_ns=... stage_ns=...". */
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "eagle_config.h"
#include "eagle_fc.h"
#include "eagle_sha256.h"

static eagle_fc_t fc;

static double now_ns(void) {
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)t.tv_sec * 1e9 + (double)t.tv_nsec;
}

static int cmp(const void *a, const void *b) {
    double x = *(const double *)a, y = *(const double *)b;
    return x < y ? -1 : x > y;
}

int main(int argc, char **argv) {
    enum { BLOCK = 2000, REPS = 41 };
    static double step[REPS], stage[REPS];
    static uint8_t blob[EAGLE_BLOB_SIZE];
    uint8_t digest[32];
    eagle_sensors_t s;
    eagle_output_t o;
    eagle_verdict_t v;
    double x, sink = 0.0;
    int r, k, i;
    (void)argc;
    (void)argv;
    eagle_fc_init(&fc);
    fc.armed = 1;
    fc.q_ref[0] = (eagle_real_t)0.9961946980917455; /* 10 degrees of roll */
    fc.q_ref[1] = (eagle_real_t)0.08715574274765817;
    memset(&s, 0, sizeof s);
    s.q[0] = 1;
    /* the built-in set as gain-set bytes, so the check runs every rule and accepts */
    blob[0] = 1;
    blob[1] = 9;
    blob[2] = 3;
    blob[3] = 6;
    blob[4] = EAGLE_CONFIG_INITIAL_OBSERVER;
    x = EAGLE_CONFIG_FS_HZ;
    memcpy(blob + EAGLE_BLOB_FS, &x, 8);
    memcpy(blob + EAGLE_BLOB_ZID, eagle_config_zid, 8);
    blob[EAGLE_BLOB_ZID] ^= 1; /* another id: not "already flying" */
    memcpy(blob + EAGLE_BLOB_AD, eagle_config_Ad, sizeof eagle_config_Ad);
    memcpy(blob + EAGLE_BLOB_BD, eagle_config_Bd, sizeof eagle_config_Bd);
    memcpy(blob + EAGLE_BLOB_CD, eagle_config_Cd, sizeof eagle_config_Cd);
    memcpy(blob + EAGLE_BLOB_K, eagle_config_K, sizeof eagle_config_K);
    memcpy(blob + EAGLE_BLOB_L, eagle_config_L, sizeof eagle_config_L);
    memcpy(blob + EAGLE_BLOB_UMAX, eagle_config_u_max, sizeof eagle_config_u_max);
    (void)eagle_config_mix;
    eagle_sha256(blob, sizeof blob, digest);
    for (r = 0; r < REPS; r++) {
        double t0 = now_ns();
        for (k = 0; k < BLOCK; k++) {
            s.q[1] = (eagle_real_t)(0.001 * (k % 7));
            s.gyro[0] = (eagle_real_t)(0.01 * (k % 5));
            eagle_fc_step(&fc, &s, &o);
            sink += (double)o.u[0];
        }
        step[r] = (now_ns() - t0) / BLOCK;
        fc.armed = 0; /* a disarmed_only controller: the check runs to the end and stages it */
        t0 = now_ns();
        for (i = 0; i < 20; i++) {
            fc.swap = 0;
            if (eagle_fc_stage(&fc, blob, sizeof blob, digest, &v) != EAGLE_OK) {
                fprintf(stderr, "the check refused the built-in set: code %d\n", v.code);
                return 1;
            }
        }
        fc.swap = 0;
        stage[r] = (now_ns() - t0) / 20;
        fc.armed = 1;
    }
    qsort(step, REPS, sizeof step[0], cmp);
    qsort(stage, REPS, sizeof stage[0], cmp);
    printf("step_ns=%.1f stage_ns=%.1f real=%s sink=%g\n", step[REPS / 2], stage[REPS / 2],
           sizeof(eagle_real_t) == 8 ? "double" : "float", sink > 1e300 ? sink : 0.0);
    return 0;
}
