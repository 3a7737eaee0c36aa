/* The board: the four functions a flight controller's hardware gives the EAGLE core
 * (docs/firmware.md, "The board interface"). The host build (board_host.c) implements them with a
 * pseudo-terminal and a socket to a simulator; a real board with its drivers (board_mcu.c is a
 * skeleton for a microcontroller). Units: rad/s, unit quaternions (w, x, y, z), throttle in [0, 1]. */
#ifndef EAGLE_BOARD_H
#define EAGLE_BOARD_H

#include <stddef.h>
#include <stdint.h>

#include "eagle_fc.h"

/* Wait at most wait_us microseconds for the next control sample. 1: a sample is due and *s holds
 * its sensors (attitude from the board's estimator, gyro rates, samples lost since the last one);
 * 0: none yet (the loop then serves the serial line and asks again); < 0: the board stops (the host
 * build: the simulator went away). May return early when serial input is waiting. */
int eagle_board_sensors(eagle_sensors_t *s, uint32_t wait_us);

/* Drive the motors for this sample: out->throttle[0..3] in [0, 1] while out->armed, else all off.
 * out->u carries the same command as (u_x, u_y, u_z), fractions of full throttle. */
void eagle_board_motors(const eagle_output_t *out);

/* Read at most cap bytes that arrived on the companion's serial line; never blocks (0: none). */
size_t eagle_board_serial_read(uint8_t *buf, size_t cap);

/* Write at most len bytes to the companion's serial line; never blocks; returns how many it took. */
size_t eagle_board_serial_write(const uint8_t *buf, size_t len);

#endif
