/* The serial link between the flight controller and its companion computer (docs/firmware.md,
 * "Serial protocol"): COBS frames ending in a zero byte, each [type, version, payload, CRC-16]; a
 * resynchronising, bounded receiver; gain-set upload in chunks with ack/reject; the state stream;
 * arm / disarm / reference. C99, static memory. */
#ifndef EAGLE_LINK_H
#define EAGLE_LINK_H

#include <stddef.h>
#include <stdint.h>

#include "eagle_fc.h"

#define EAGLE_LINK_PROTOCOL 1
#define EAGLE_FRAME_MAX 256                      /* decoded: type + version + payload + CRC */
#define EAGLE_PAYLOAD_MAX (EAGLE_FRAME_MAX - 4)
#define EAGLE_ENCODED_MAX (EAGLE_FRAME_MAX + 2) /* COBS overhead of 256 bytes, without the 0 */
#define EAGLE_CHUNK_MAX 200                      /* gain-set bytes per CHUNK */
#define EAGLE_TX_SIZE 2048                       /* bytes of encoded frames waiting for the line */
#define EAGLE_TX_RESERVE 512                     /* kept free of state frames, for replies */
#define EAGLE_RX_PER_POLL 1024                   /* at most this much input is parsed per loop pass */

/* Message types: companion -> controller 0x01-0x7f, controller -> companion 0x81-0xff. */
enum {
    EAGLE_MSG_HELLO = 0x01,
    EAGLE_MSG_BEGIN = 0x02,
    EAGLE_MSG_CHUNK = 0x03,
    EAGLE_MSG_COMMIT = 0x04,
    EAGLE_MSG_ARM = 0x05,
    EAGLE_MSG_DISARM = 0x06,
    EAGLE_MSG_REFERENCE = 0x07,
    EAGLE_MSG_INFO = 0x81,
    EAGLE_MSG_CHUNK_ACK = 0x82,
    EAGLE_MSG_RESULT = 0x83,
    EAGLE_MSG_CMD_ACK = 0x84,
    EAGLE_MSG_STATE = 0x85,
    EAGLE_MSG_ERROR = 0x8f
};
#define EAGLE_MSG_VERSION 1 /* every message type is at version 1 */

/* CMD_ACK status: 0 done, EAGLE_REJ_SCHEMA (a bad value), EAGLE_REJ_BUSY (the previous command
 * still waits for a sample), EAGLE_CMD_NO_SENSORS (arm refused: the sensors are not plausible). */
#define EAGLE_CMD_NO_SENSORS 12

/* RESULT status */
enum { EAGLE_RESULT_APPLIED = 1, EAGLE_RESULT_REJECTED = 2 };

typedef struct {
    uint32_t frames_ok, crc_errors, cobs_errors, overflows, unknown, bad_version, bad_length;
    uint32_t tx_dropped_state, tx_dropped_reply, applied, rejected, uploads_abandoned;
} eagle_link_stats_t;

typedef struct {
    /* receiver: encoded bytes of the frame being read, dropped whole if it grows too long */
    uint8_t rx[EAGLE_ENCODED_MAX];
    uint16_t rx_n;
    uint8_t rx_overflow;
    uint8_t frame[EAGLE_FRAME_MAX];
    /* transmitter: a ring of whole encoded frames */
    uint8_t tx[EAGLE_TX_SIZE];
    uint16_t tx_head, tx_len;
    /* the upload being received */
    uint8_t blob[EAGLE_BLOB_SIZE];
    uint8_t up_state; /* 0 idle, 1 receiving, 2 staged: waiting for the swap */
    uint16_t up_token, up_total, up_have;
    uint8_t up_claimed[8];
    uint32_t up_last; /* fc->seq of the last chunk */
    uint8_t prev_zid[8];
    /* the last result, re-sent when its COMMIT is repeated (its reply was lost) */
    uint8_t last_result[64];
    uint16_t last_result_len, last_token;
    uint8_t have_last;
    /* commits per time: a bucket of EAGLE_COMMIT_BURST, one more every EAGLE_COMMIT_EVERY samples */
    uint32_t bucket_seq;
    uint16_t bucket;
    /* a command waiting for the step to take it */
    uint8_t cmd_wait, cmd_type;
    uint16_t cmd_token;
    eagle_link_stats_t stats;
} eagle_link_t;

#define EAGLE_COMMIT_BURST 5
#define EAGLE_COMMIT_EVERY 12   /* samples: ~20 commits/s at 238 Hz */
#define EAGLE_UPLOAD_IDLE 476   /* samples without a chunk before an upload is abandoned (~2 s) */

void eagle_link_init(eagle_link_t *l);

/* Feed received bytes (any amount, any content): complete frames are handled at once. */
void eagle_link_rx(eagle_link_t *l, eagle_fc_t *fc, const uint8_t *data, size_t len);

/* After each step: answer what the step has now taken (a swapped set, a command). */
void eagle_link_service(eagle_link_t *l, eagle_fc_t *fc);

/* Queue the state frame of the sample just stepped (dropped, and counted, if the line is behind). */
void eagle_link_state(eagle_link_t *l, const eagle_fc_t *fc, const eagle_output_t *out);

/* The bytes waiting to be sent: *len contiguous bytes at the returned pointer; then consume. */
const uint8_t *eagle_link_tx_peek(const eagle_link_t *l, size_t *len);
void eagle_link_tx_consume(eagle_link_t *l, size_t n);

/* Framing, exposed for tests and other transports. */
uint16_t eagle_crc16(const uint8_t *data, size_t len); /* CRC-16/CCITT-FALSE */
/* COBS-encode src[0..len) into dst (room for len + len / 254 + 1); returns the encoded length. */
size_t eagle_cobs_encode(const uint8_t *src, size_t len, uint8_t *dst);
/* Decode; returns the decoded length, or -1 if the bytes are not valid COBS or exceed cap. */
int eagle_cobs_decode(const uint8_t *src, size_t len, uint8_t *dst, size_t cap);

#endif
