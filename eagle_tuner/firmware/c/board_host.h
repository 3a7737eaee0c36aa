/* The host build's board (board_host.c): the companion's serial line is a pseudo-terminal, the
 * airframe a simulator on the other end of a SOCK_SEQPACKET socket (docs/firmware.md, "Hardware
 * in the loop"). POSIX. */
#ifndef EAGLE_BOARD_HOST_H
#define EAGLE_BOARD_HOST_H

#include <stddef.h>

/* Open the pseudo-terminal (raw, 8 bits) and take the simulator's socket. Writes the slave's path
 * (what the companion opens) into path. 0 on success, -1 with errno set. */
int eagle_host_open(int sim_fd, char *path, size_t path_cap);
void eagle_host_close(void);

#define EAGLE_SIM_SENSOR_SIZE 64 /* "EGS1", k u32, q f64 x 4, gyro f64 x 3 */
#define EAGLE_SIM_MOTOR_SIZE 68  /* "EGM1", k u32, armed u8, saturated u8, 0 u16, u f64 x 3, throttle f64 x 4 */

#endif
