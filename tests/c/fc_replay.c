/* Replays a recorded sensor sequence through the flight-controller core, armed, from a given
 * estimate, and writes what it commands (tests/test_firmware_c.py compares it with the
 * simulator's controller). stdin: "EGR1", n u32, xhat0 f64 x 9, then per sample q f64 x 4,
 * gyro f64 x 3, q_ref f64 x 4. stdout per sample: u f64 x 3, n_hat f64 x 3, throttle f64 x 4,
 * saturated bits (as f64). Exit 0, or 1 on a malformed input. */
#include <stdio.h>
#include <string.h>

#include "eagle_fc.h"

static eagle_fc_t fc;

static int read_f64(double *out, size_t n) { return fread(out, sizeof(double), n, stdin) == n ? 0 : -1; }

int main(void) {
    char magic[4];
    unsigned char nb[4];
    unsigned long n, k;
    double x0[9], in[11], out[11];
    eagle_sensors_t s;
    eagle_output_t o;
    eagle_command_t c;
    int i;
    if (fread(magic, 1, 4, stdin) != 4 || memcmp(magic, "EGR1", 4) != 0) return 1;
    if (fread(nb, 1, 4, stdin) != 4) return 1;
    n = (unsigned long)nb[0] | ((unsigned long)nb[1] << 8) | ((unsigned long)nb[2] << 16) | ((unsigned long)nb[3] << 24);
    if (read_f64(x0, 9) != 0) return 1;
    eagle_fc_init(&fc);
    fc.armed = 1;
    for (i = 0; i < 9; i++) fc.xhat[i] = (eagle_real_t)x0[i];
    for (k = 0; k < n; k++) {
        if (read_f64(in, 11) != 0) return 1;
        for (i = 0; i < 4; i++) s.q[i] = (eagle_real_t)in[i];
        for (i = 0; i < 3; i++) s.gyro[i] = (eagle_real_t)in[4 + i];
        s.lost = 0;
        memset(&c, 0, sizeof c);
        c.type = EAGLE_CMD_REFERENCE;
        for (i = 0; i < 4; i++) c.q_ref[i] = (eagle_real_t)in[7 + i];
        if (eagle_fc_post(&fc, &c) != 0) return 1;
        eagle_fc_step(&fc, &s, &o);
        for (i = 0; i < 3; i++) out[i] = (double)o.u[i];
        for (i = 0; i < 3; i++) out[3 + i] = (double)o.n_hat[i];
        for (i = 0; i < 4; i++) out[6 + i] = (double)o.throttle[i];
        out[10] = (double)o.saturated;
        if (fwrite(out, sizeof(double), 11, stdout) != 11) return 1;
    }
    return fc.sensor_faults == 0 ? 0 : 1;
}
