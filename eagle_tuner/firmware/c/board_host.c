/* The board interface on a POSIX host (board_host.h): the four functions of eagle_board.h over a
 * pseudo-terminal and the simulator's socket. The simulator is the clock: a sample is due when its
 * sensor message arrives, and the motor message answers it with the same sample number. */
#define _XOPEN_SOURCE 700

#include "board_host.h"

#include <errno.h>
#include <fcntl.h>
#include <math.h>
#include <poll.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <termios.h>
#include <unistd.h>

#include "eagle_board.h"
#include "eagle_check.h"

static int sim_fd = -1, pty_fd = -1, pty_slave = -1;
static uint32_t last_k;
static int have_k;

static int raw_mode(int fd) {
    struct termios t;
    if (tcgetattr(fd, &t) != 0) return -1;
    t.c_iflag &= (tcflag_t) ~(IGNBRK | BRKINT | PARMRK | ISTRIP | INLCR | IGNCR | ICRNL | IXON | IXOFF);
    t.c_oflag &= (tcflag_t)~OPOST;
    t.c_lflag &= (tcflag_t) ~(ECHO | ECHONL | ICANON | ISIG | IEXTEN);
    t.c_cflag &= (tcflag_t) ~(CSIZE | PARENB);
    t.c_cflag |= CS8;
    t.c_cc[VMIN] = 1;
    t.c_cc[VTIME] = 0;
    return tcsetattr(fd, TCSANOW, &t);
}

int eagle_host_open(int fd, char *path, size_t cap) {
    const char *name;
    int flags;
    sim_fd = fd;
    pty_fd = posix_openpt(O_RDWR | O_NOCTTY);
    if (pty_fd < 0 || grantpt(pty_fd) != 0 || unlockpt(pty_fd) != 0) return -1;
    name = ptsname(pty_fd);
    if (name == NULL || strlen(name) + 1 > cap) return -1;
    strcpy(path, name);
    /* Held open by us too, so the master never sees a hang-up while no companion is attached
     * (its output then fills the line's buffer and further state frames are dropped, counted). */
    pty_slave = open(path, O_RDWR | O_NOCTTY);
    if (pty_slave < 0 || raw_mode(pty_slave) != 0) return -1;
    flags = fcntl(pty_fd, F_GETFL);
    if (flags < 0 || fcntl(pty_fd, F_SETFL, flags | O_NONBLOCK) != 0) return -1;
    return 0;
}

void eagle_host_close(void) {
    if (pty_slave >= 0) close(pty_slave);
    if (pty_fd >= 0) close(pty_fd);
    pty_slave = pty_fd = -1;
}

static double get_f64(const uint8_t *p) { return eagle_get_f64(p); }

/* A double from the simulator in loop precision; NaN (never a float overflow) if out of range. */
static eagle_real_t sane(const uint8_t *p) {
    double x = get_f64(p);
    if (!eagle_finite_double(x) || !(fabs(x) <= 1e6)) return (eagle_real_t)NAN;
    return (eagle_real_t)x;
}

int eagle_board_sensors(eagle_sensors_t *s, uint32_t wait_us) {
    struct pollfd fds[2];
    uint8_t m[EAGLE_SIM_SENSOR_SIZE + 8];
    ssize_t n;
    uint32_t k;
    int i, r;
    fds[0].fd = sim_fd;
    fds[0].events = POLLIN;
    fds[1].fd = pty_fd;
    fds[1].events = POLLIN;
    r = poll(fds, 2, (int)(wait_us / 1000u));
    if (r < 0) return errno == EINTR ? 0 : -1;
    if (fds[0].revents & (POLLERR | POLLNVAL)) return -1;
    if (!(fds[0].revents & (POLLIN | POLLHUP))) return 0; /* serial input (or nothing) first */
    n = recv(sim_fd, m, sizeof m, MSG_DONTWAIT);
    if (n == 0) return -1; /* the simulator closed its end */
    if (n < 0) return (errno == EAGAIN || errno == EWOULDBLOCK || errno == EINTR) ? 0 : -1;
    if (n != EAGLE_SIM_SENSOR_SIZE || memcmp(m, "EGS1", 4) != 0) return 0;
    k = eagle_get_u32(m + 4);
    s->lost = 0;
    if (have_k && k - last_k > 1u) s->lost = (uint16_t)((k - last_k - 1u) > 0xffffu ? 0xffffu : k - last_k - 1u);
    last_k = k;
    have_k = 1;
    for (i = 0; i < 4; i++) s->q[i] = sane(m + 8 + 8 * i);
    for (i = 0; i < 3; i++) s->gyro[i] = sane(m + 40 + 8 * i);
    return 1;
}

static void put_f64(uint8_t *p, double x) {
    uint64_t b;
    int i;
    memcpy(&b, &x, sizeof b);
    for (i = 0; i < 8; i++) p[i] = (uint8_t)(b >> (8 * i));
}

void eagle_board_motors(const eagle_output_t *out) {
    uint8_t m[EAGLE_SIM_MOTOR_SIZE];
    int i;
    memcpy(m, "EGM1", 4);
    for (i = 0; i < 4; i++) m[4 + i] = (uint8_t)(last_k >> (8 * i));
    m[8] = out->armed;
    m[9] = out->saturated;
    m[10] = m[11] = 0;
    for (i = 0; i < 3; i++) put_f64(m + 12 + 8 * i, (double)out->u[i]);
    for (i = 0; i < 4; i++) put_f64(m + 36 + 8 * i, out->armed ? (double)out->throttle[i] : 0.0);
    (void)send(sim_fd, m, sizeof m, MSG_DONTWAIT | MSG_NOSIGNAL);
}

size_t eagle_board_serial_read(uint8_t *buf, size_t cap) {
    ssize_t n = read(pty_fd, buf, cap);
    return n > 0 ? (size_t)n : 0;
}

size_t eagle_board_serial_write(const uint8_t *buf, size_t len) {
    ssize_t n = write(pty_fd, buf, len);
    return n > 0 ? (size_t)n : 0;
}
