/* eagle-fc-host: the flight-controller core as a host program (docs/firmware.md, "Hardware in the
 * loop"). Usage: eagle-fc-host --sim-fd N   (a SOCK_SEQPACKET socket to the simulator)
 *                eagle-fc-host --info       (the build's figures, then exit)
 * Prints "eagle-fc: pty PATH ..." once the companion can open PATH, and its counters on exit. */
#define _XOPEN_SOURCE 700

#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "board_host.h"
#include "eagle_fc.h"
#include "eagle_link.h"
#include "eagle_loop.h"

static volatile int stop_flag;
static eagle_fc_t fc;
static eagle_link_t link_state;

static void on_signal(int sig) {
    (void)sig;
    stop_flag = 1;
}

static void hex(const uint8_t *b, char *out) {
    static const char digits[] = "0123456789abcdef";
    int i;
    for (i = 0; i < 8; i++) {
        out[2 * i] = digits[b[i] >> 4];
        out[2 * i + 1] = digits[b[i] & 15];
    }
    out[16] = 0;
}

int main(int argc, char **argv) {
    char path[256], zid[17], model[17];
    int sim_fd = -1, i, r;
    struct sigaction sa;
    const eagle_link_stats_t *st = &link_state.stats;
    eagle_fc_init(&fc);
    eagle_link_init(&link_state);
    hex(eagle_fc_active(&fc)->zid, zid);
    hex(fc.model_id, model);
    for (i = 1; i < argc; i++) {
        if (strcmp(argv[i], "--sim-fd") == 0 && i + 1 < argc) {
            char *end;
            long v = strtol(argv[++i], &end, 10);
            if (*end != 0 || v < 0 || v > 65535) {
                fprintf(stderr, "eagle-fc: --sim-fd %s: expected a file descriptor number\n", argv[i]);
                return 2;
            }
            sim_fd = (int)v;
        } else if (strcmp(argv[i], "--info") == 0) {
            printf("real=%s fs=%.17g gains=%s model=%s sizeof_fc=%u sizeof_link=%u blob=%d\n",
                   sizeof(eagle_real_t) == 8 ? "double" : "float", eagle_fc_rate_hz(), zid, model,
                   (unsigned)sizeof fc, (unsigned)sizeof link_state, EAGLE_BLOB_SIZE);
            return 0;
        } else {
            fprintf(stderr, "usage: eagle-fc-host --sim-fd N | --info\n");
            return 2;
        }
    }
    if (sim_fd < 0) {
        fprintf(stderr, "usage: eagle-fc-host --sim-fd N | --info\n");
        return 2;
    }
    memset(&sa, 0, sizeof sa);
    sa.sa_handler = on_signal;
    sigemptyset(&sa.sa_mask);
    sigaction(SIGTERM, &sa, NULL);
    sigaction(SIGINT, &sa, NULL);
    sa.sa_handler = SIG_IGN;
    sigaction(SIGPIPE, &sa, NULL);
    if (eagle_host_open(sim_fd, path, sizeof path) != 0) {
        perror("eagle-fc: cannot open the pseudo-terminal");
        return 1;
    }
    printf("eagle-fc: pty %s real=%s fs=%.17g gains=%s model=%s\n", path,
           sizeof(eagle_real_t) == 8 ? "double" : "float", eagle_fc_rate_hz(), zid, model);
    fflush(stdout);
    r = eagle_run(&fc, &link_state, &stop_flag);
    eagle_host_close();
    printf("eagle-fc: stopped (%s): samples=%lu missed=%lu sensor_faults=%lu swaps=%lu frames_ok=%lu "
           "crc_errors=%lu cobs_errors=%lu overflows=%lu unknown=%lu applied=%lu rejected=%lu "
           "abandoned=%lu state_dropped=%lu\n",
           r < 0 ? "simulator gone" : "signal", (unsigned long)fc.seq, (unsigned long)fc.missed,
           (unsigned long)fc.sensor_faults, (unsigned long)fc.swaps, (unsigned long)st->frames_ok,
           (unsigned long)st->crc_errors, (unsigned long)st->cobs_errors, (unsigned long)st->overflows,
           (unsigned long)st->unknown, (unsigned long)st->applied, (unsigned long)st->rejected,
           (unsigned long)st->uploads_abandoned, (unsigned long)st->tx_dropped_state);
    return 0;
}
