/* The cooperative main loop (eagle_loop.h). A board that runs the step in its sample interrupt
 * instead calls eagle_fc_step there and the serial half of this pass from its main loop. */
#include "eagle_loop.h"

#include "eagle_board.h"

static void serve_line(eagle_fc_t *fc, eagle_link_t *link) {
    uint8_t buf[256];
    size_t total = 0, n, len;
    const uint8_t *p;
    while (total < EAGLE_RX_PER_POLL && (n = eagle_board_serial_read(buf, sizeof buf)) > 0) {
        eagle_link_rx(link, fc, buf, n);
        total += n;
    }
    eagle_link_service(link, fc);
    while (link->tx_len > 0) {
        p = eagle_link_tx_peek(link, &len);
        n = eagle_board_serial_write(p, len);
        if (n == 0) break; /* the line is full: the rest waits for the next pass */
        eagle_link_tx_consume(link, n);
    }
}

int eagle_run_once(eagle_fc_t *fc, eagle_link_t *link, uint32_t wait_us) {
    eagle_sensors_t s;
    eagle_output_t out;
    int r = eagle_board_sensors(&s, wait_us);
    if (r < 0) return r;
    if (r > 0) {
        eagle_fc_step(fc, &s, &out);
        eagle_board_motors(&out);
        eagle_link_service(link, fc);
        eagle_link_state(link, fc, &out);
    }
    serve_line(fc, link);
    return r > 0;
}

int eagle_run(eagle_fc_t *fc, eagle_link_t *link, volatile int *stop) {
    while (!*stop) {
        int r = eagle_run_once(fc, link, 2000);
        if (r < 0) return r;
    }
    return 0;
}
