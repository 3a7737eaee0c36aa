/* The EAGLE flight-controller core: one control sample of the observer and LQR of the seed's model
 * (eagle_fc_step), and gain sets staged, checked on the controller's OWN model and swapped at a
 * sample boundary (eagle_fc_stage). C99, static memory only, no floating-point exception on any
 * input. docs/firmware.md is the manual.
 *
 * Precision: the loop runs in eagle_real_t, float unless the build defines EAGLE_REAL_DOUBLE; every
 * check of a staged set runs in double.
 *
 * Concurrency: eagle_fc_step may run in a sample interrupt while eagle_fc_stage / eagle_fc_post run
 * in the main loop. Handover is one byte each way (swap, cmd_posted): the main loop writes the
 * staging slot or the command, then sets the byte (EAGLE_BARRIER() in between); the step takes it
 * at its start and clears it. A single-threaded loop (the host build) needs nothing more. */
#ifndef EAGLE_FC_H
#define EAGLE_FC_H

#include <stddef.h>
#include <stdint.h>

#ifdef EAGLE_REAL_DOUBLE
typedef double eagle_real_t;
#else
typedef float eagle_real_t;
#endif

#ifndef EAGLE_BARRIER /* e.g. -DEAGLE_BARRIER()='__asm__ volatile("dmb" ::: "memory")' on a Cortex-M */
#define EAGLE_BARRIER() ((void)0)
#endif

#define EAGLE_NX 9
#define EAGLE_NU 3
#define EAGLE_NY 6

/* Reject codes: the protocol's (docs/protocol.md), in its order, plus busy. 0 = accepted. */
enum {
    EAGLE_OK = 0,
    EAGLE_REJ_SCHEMA = 1,
    EAGLE_REJ_SHAPE = 2,
    EAGLE_REJ_NON_FINITE = 3,
    EAGLE_REJ_INTEGRITY = 4,
    EAGLE_REJ_RATE = 5,
    EAGLE_REJ_LIMIT = 6,
    EAGLE_REJ_MODEL = 7,
    EAGLE_REJ_UNSTABLE = 8,
    EAGLE_REJ_OBSERVER_UNSTABLE = 9,
    EAGLE_REJ_ARMED = 10,
    EAGLE_REJ_BUSY = 11
};

/* The gain-set bytes (docs/firmware.md, "Gain-set bytes"): little-endian, doubles IEEE-754. */
#define EAGLE_BLOB_VERSION 1
#define EAGLE_BLOB_SIZE 1992
#define EAGLE_BLOB_FS 8
#define EAGLE_BLOB_ZID 16
#define EAGLE_BLOB_AD 24
#define EAGLE_BLOB_BD (EAGLE_BLOB_AD + 8 * 81)
#define EAGLE_BLOB_CD (EAGLE_BLOB_BD + 8 * 27)
#define EAGLE_BLOB_K (EAGLE_BLOB_CD + 8 * 54)
#define EAGLE_BLOB_L (EAGLE_BLOB_K + 8 * 27)
#define EAGLE_BLOB_UMAX (EAGLE_BLOB_L + 8 * 54)

typedef struct {
    eagle_real_t K[EAGLE_NU * EAGLE_NX];   /* u = -K (xhat - xref), row-major 3 x 9 */
    eagle_real_t L[EAGLE_NX * EAGLE_NY];   /* observer gain, row-major 9 x 6 */
    eagle_real_t u_max[EAGLE_NU];          /* |u_j| <= u_max[j], fraction of full throttle */
    uint8_t observer;                      /* 1 predictor, 2 current (docs/protocol.md) */
    uint8_t allow_in_flight;               /* the set's own permission (the policy decides too) */
    uint8_t zid[8];                        /* the protocol's GainSet id, 16 hex digits as 8 bytes */
    uint8_t wid[8];                        /* SHA-256 of the gain-set bytes, first 8 (0: built in) */
} eagle_gains_t;

typedef struct {
    eagle_real_t q[4];    /* attitude (w, x, y, z) from the board's attitude estimator, unit */
    eagle_real_t gyro[3]; /* body rates about x, y, z, rad/s */
    uint16_t lost;        /* samples the board lost since the previous one (0 normally) */
} eagle_sensors_t;

typedef struct {
    eagle_real_t u[EAGLE_NU];    /* command after u_max and the motors' range, fraction of full throttle */
    eagle_real_t throttle[4];    /* motors 0 front-left, 1 rear-left, 2 rear-right, 3 front-right, [0, 1] */
    eagle_real_t n_hat[3];       /* estimated motor-speed deviations, rev/s */
    eagle_real_t q[4];           /* the attitude the step used (w, x, y, z) */
    eagle_real_t w[3];           /* the body rates it used, rad/s */
    eagle_real_t thrust;         /* collective throttle held (hover), 0 disarmed */
    uint8_t armed;
    uint8_t saturated;           /* bit j: axis j was limited */
    uint8_t sensor_fault;        /* 1: this sample's sensors were not plausible (prediction only) */
} eagle_output_t;

enum { EAGLE_CMD_ARM = 1, EAGLE_CMD_DISARM = 2, EAGLE_CMD_REFERENCE = 3 };

typedef struct {
    uint8_t type;
    eagle_real_t q_ref[4]; /* EAGLE_CMD_REFERENCE: unit attitude (w, x, y, z) */
} eagle_command_t;

typedef struct {
    uint8_t code;     /* EAGLE_OK or EAGLE_REJ_* */
    uint8_t detail;   /* which part failed (docs/firmware.md, "Reject details") */
    uint8_t unchanged; /* EAGLE_OK for the set already flying: nothing staged */
    double value;     /* the figure behind the verdict: rho, mismatch, fs, peak ... */
    uint8_t wid[8];   /* SHA-256 of the received bytes, first 8: what this controller computed */
    uint8_t zid[8];   /* the set's protocol id, as carried in its bytes */
} eagle_verdict_t;

typedef struct {
    /* the controller's own model, in loop precision (Cd = [I6 0] by the protocol's state order) */
    eagle_real_t Ad[EAGLE_NX * EAGLE_NX];
    eagle_real_t Bd[EAGLE_NX * EAGLE_NU];
    eagle_real_t u_hover;
    eagle_real_t mix[12];        /* motor m's throttle = u_hover + mix[3m..3m+2] . u (X layout) */
    eagle_gains_t slot[2];
    volatile uint8_t active;     /* the slot the step flies */
    volatile uint8_t swap;       /* 1: slot[active ^ 1] is checked, the next step swaps; 2: refused armed */
    volatile uint8_t cmd_posted; /* 1: cmd waits for the next step */
    eagle_command_t cmd;
    eagle_real_t xhat[EAGLE_NX]; /* observer state: xhat[k|k-1] */
    eagle_real_t q_ref[4];
    eagle_real_t q_last[4], w_last[3];
    uint8_t armed;
    uint8_t policy_in_flight;    /* 1: sets marked allow_in_flight may be swapped in while armed */
    uint32_t seq;                /* samples stepped */
    uint32_t missed;             /* samples the board reported lost */
    uint32_t sensor_faults, estimate_resets, swaps, arm_refused;
    uint8_t model_id[8];         /* SHA-256 of the model's doubles (Ad, Bd, Cd row-major, LE), first 8 */
} eagle_fc_t;

/* Power-up: the compiled-in model, policy and initial gain set (eagle_config.h); disarmed. */
void eagle_fc_init(eagle_fc_t *fc);

/* One control sample (docs/firmware.md, "The sample"). Never fails: implausible sensors give a
 * prediction-only sample and sensor_fault = 1; disarmed, u = 0 and the motors are off. */
void eagle_fc_step(eagle_fc_t *fc, const eagle_sensors_t *s, eagle_output_t *out);

/* Check the gain-set bytes blob[0..len) against every rule on the controller's own model (in the
 * order of docs/firmware.md) and, if they pass, stage them for the next sample boundary. claimed
 * is the 8-byte SHA-256 prefix the sender computed. Fills *v; returns v->code. */
int eagle_fc_stage(eagle_fc_t *fc, const uint8_t *blob, size_t len, const uint8_t claimed[8],
                   eagle_verdict_t *v);

/* Hand a command to the next sample; -1 (nothing changes) while the previous one still waits. */
int eagle_fc_post(eagle_fc_t *fc, const eagle_command_t *cmd);

/* The active set, as the step flies it. */
const eagle_gains_t *eagle_fc_active(const eagle_fc_t *fc);

/* The compiled-in limits (eagle_config.h). */
double eagle_fc_rate_hz(void);
double eagle_fc_k_limit(void);
double eagle_fc_u_limit(void);
double eagle_fc_model_tol(void);

/* Little-endian readers of the wire format (no alignment assumptions). */
uint16_t eagle_get_u16(const uint8_t *p);
uint32_t eagle_get_u32(const uint8_t *p);
uint64_t eagle_get_u64(const uint8_t *p);
double eagle_get_f64(const uint8_t *p);

#endif
