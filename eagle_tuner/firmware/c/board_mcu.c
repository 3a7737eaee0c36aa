/* board_mcu.c: a skeleton of the board interface (eagle_board.h) for a microcontroller, e.g. a
 * Cortex-M4F flight controller with the companion computer on a UART and an IMU that interrupts
 * once per sample (238 Hz). It compiles and links as it is; the parts marked PORT are where a
 * board's drivers go (docs/firmware.md, "Adopting it in a firmware").
 *
 * Interrupts fill two places the main loop drains: a ring of received UART bytes and one sensor
 * sample. The main loop (eagle_run) steps when a sample is there and serves the line in between.
 * A board whose checks of an uploaded set (~2 * 9x9 QR in software double precision) must not
 * delay a sample calls eagle_fc_step from the IMU interrupt instead, and the serial half of
 * eagle_run_once from the main loop; the core's handover (eagle_fc.h) is made for that. */
#include <stdint.h>
#include <string.h>

#include "eagle_board.h"
#include "eagle_loop.h"

#define RX_SIZE 1024u /* a power of two: ~11 ms of input at 921600 baud */
#define TX_SIZE 1024u

static volatile uint8_t rx_ring[RX_SIZE];
static volatile uint16_t rx_head, rx_tail;
static volatile uint32_t rx_overruns;
static volatile uint8_t tx_ring[TX_SIZE];
static volatile uint16_t tx_head, tx_tail;

static volatile float imu_q[4], imu_gyro[3];
static volatile uint8_t imu_ready;
static volatile uint16_t imu_lost;

/* PORT: the timer compare registers of the four ESC outputs (here plain variables). */
static volatile uint32_t motor_pwm[4];
#define PWM_OFF 1000u  /* us: ESC stopped */
#define PWM_FULL 2000u /* us: full throttle */

/* -- called from the board's interrupt handlers (PORT: wire them to the vectors) ---------------- */

void eagle_mcu_uart_rx_isr(uint8_t byte);
void eagle_mcu_uart_rx_isr(uint8_t byte) {
    uint16_t next = (uint16_t)((rx_head + 1u) & (RX_SIZE - 1u));
    if (next == rx_tail) {
        rx_overruns++; /* the frame it belonged to fails its CRC; the link resynchronises */
        return;
    }
    rx_ring[rx_head] = byte;
    rx_head = next;
}

/* Returns 1 and the next byte to send, 0 when the ring is empty (then disable the TX interrupt). */
int eagle_mcu_uart_tx_isr(uint8_t *byte);
int eagle_mcu_uart_tx_isr(uint8_t *byte) {
    if (tx_tail == tx_head) return 0;
    *byte = tx_ring[tx_tail];
    tx_tail = (uint16_t)((tx_tail + 1u) & (TX_SIZE - 1u));
    return 1;
}

/* The attitude estimator's quaternion (w, x, y, z) and the gyro rates (rad/s) of a new sample. */
void eagle_mcu_imu_isr(const float q[4], const float gyro[3]);
void eagle_mcu_imu_isr(const float q[4], const float gyro[3]) {
    int i;
    if (imu_ready) { /* the loop has not taken the previous sample: this one is lost, counted */
        if (imu_lost < 0xffffu) imu_lost++;
        return;
    }
    for (i = 0; i < 4; i++) imu_q[i] = q[i];
    for (i = 0; i < 3; i++) imu_gyro[i] = gyro[i];
    imu_ready = 1;
}

/* -- the four functions of eagle_board.h --------------------------------------------------------- */

int eagle_board_sensors(eagle_sensors_t *s, uint32_t wait_us) {
    int i;
    (void)wait_us; /* PORT: sleep (WFI) until an interrupt if there is nothing to do */
    if (!imu_ready) return 0;
    for (i = 0; i < 4; i++) s->q[i] = (eagle_real_t)imu_q[i];
    for (i = 0; i < 3; i++) s->gyro[i] = (eagle_real_t)imu_gyro[i];
    s->lost = imu_lost;
    imu_lost = 0;
    imu_ready = 0;
    return 1;
}

void eagle_board_motors(const eagle_output_t *out) {
    int m;
    for (m = 0; m < 4; m++) {
        eagle_real_t t = out->armed ? out->throttle[m] : (eagle_real_t)0;
        motor_pwm[m] = PWM_OFF + (uint32_t)(t * (eagle_real_t)(PWM_FULL - PWM_OFF) + (eagle_real_t)0.5);
    }
}

size_t eagle_board_serial_read(uint8_t *buf, size_t cap) {
    size_t n = 0;
    while (n < cap && rx_tail != rx_head) {
        buf[n++] = rx_ring[rx_tail];
        rx_tail = (uint16_t)((rx_tail + 1u) & (RX_SIZE - 1u));
    }
    return n;
}

size_t eagle_board_serial_write(const uint8_t *buf, size_t len) {
    size_t n = 0;
    while (n < len) {
        uint16_t next = (uint16_t)((tx_head + 1u) & (TX_SIZE - 1u));
        if (next == tx_tail) break;
        tx_ring[tx_head] = buf[n++];
        tx_head = next;
    }
    /* PORT: enable the UART's TX-empty interrupt here */
    return n;
}

/* -- the firmware's entry ----------------------------------------------------------------------- */

static eagle_fc_t fc;
static eagle_link_t link_state;

int main(void) {
    static volatile int stop;
    /* PORT: clocks, UART (921600 baud, 8N1), IMU, ESC timers; motors off until armed */
    eagle_fc_init(&fc);
    eagle_link_init(&link_state);
    for (;;) (void)eagle_run(&fc, &link_state, &stop);
}
