/* The serial link (eagle_link.h; byte layouts in docs/firmware.md). Everything received is
 * untrusted: lengths are checked before any field is read, an unknown type or version is counted
 * and answered with ERROR, and a frame that is too long is dropped whole up to the next zero byte. */
#include "eagle_link.h"

#include <math.h>
#include <string.h>

#include "eagle_check.h"

static void put_u16(uint8_t *p, uint16_t v) {
    p[0] = (uint8_t)v;
    p[1] = (uint8_t)(v >> 8);
}

static void put_u32(uint8_t *p, uint32_t v) {
    int i;
    for (i = 0; i < 4; i++) p[i] = (uint8_t)(v >> (8 * i));
}

static void put_f64(uint8_t *p, double x) {
    uint64_t b;
    int i;
    memcpy(&b, &x, sizeof b);
    for (i = 0; i < 8; i++) p[i] = (uint8_t)(b >> (8 * i));
}

/* float32 on the wire, rounded toward zero: |u| in the stream never exceeds the |u| flown. */
static void put_f32(uint8_t *p, eagle_real_t x) {
    float f = (float)x;
    uint32_t b;
    if (!eagle_finite_float(f)) f = 0.0f;
#ifdef EAGLE_REAL_DOUBLE
    if (fabs((double)f) > fabs(x)) f = nextafterf(f, 0.0f);
#endif
    memcpy(&b, &f, sizeof b);
    put_u32(p, b);
}

uint16_t eagle_crc16(const uint8_t *data, size_t len) {
    uint16_t crc = 0xffffu;
    size_t i;
    int b;
    for (i = 0; i < len; i++) {
        crc ^= (uint16_t)(data[i] << 8);
        for (b = 0; b < 8; b++) crc = (crc & 0x8000u) ? (uint16_t)((crc << 1) ^ 0x1021u) : (uint16_t)(crc << 1);
    }
    return crc;
}

size_t eagle_cobs_encode(const uint8_t *src, size_t len, uint8_t *dst) {
    size_t out = 1, code_at = 0, i;
    uint8_t code = 1;
    for (i = 0; i < len; i++) {
        if (src[i] == 0) {
            dst[code_at] = code;
            code_at = out++;
            code = 1;
        } else {
            dst[out++] = src[i];
            if (++code == 0xff) {
                dst[code_at] = code;
                code_at = out++;
                code = 1;
            }
        }
    }
    dst[code_at] = code;
    return out;
}

int eagle_cobs_decode(const uint8_t *src, size_t len, uint8_t *dst, size_t cap) {
    size_t i = 0, out = 0;
    while (i < len) {
        uint8_t code = src[i++];
        size_t k;
        if (code == 0 || i + (size_t)(code - 1) > len) return -1;
        for (k = 1; k < code; k++) {
            if (src[i] == 0 || out >= cap) return -1;
            dst[out++] = src[i++];
        }
        if (code != 0xff && i < len) {
            if (out >= cap) return -1;
            dst[out++] = 0;
        }
    }
    return (int)out;
}

void eagle_link_init(eagle_link_t *l) {
    memset(l, 0, sizeof *l);
    l->bucket = EAGLE_COMMIT_BURST;
}

/* -- sending ----------------------------------------------------------------------------------- */

static size_t tx_free(const eagle_link_t *l) { return EAGLE_TX_SIZE - l->tx_len; }

static void tx_put(eagle_link_t *l, const uint8_t *p, size_t n) {
    size_t i;
    for (i = 0; i < n; i++) {
        l->tx[(l->tx_head + l->tx_len) % EAGLE_TX_SIZE] = p[i];
        l->tx_len++;
    }
}

/* Frame type, version and payload; whole or not at all. is_state: leave room for replies. */
static void send(eagle_link_t *l, uint8_t type, const uint8_t *payload, size_t n, int is_state) {
    uint8_t raw[EAGLE_FRAME_MAX], enc[EAGLE_ENCODED_MAX + 1];
    size_t e;
    uint16_t crc;
    if (n > EAGLE_PAYLOAD_MAX) return;
    raw[0] = type;
    raw[1] = EAGLE_MSG_VERSION;
    if (n > 0) memcpy(raw + 2, payload, n);
    crc = eagle_crc16(raw, n + 2);
    raw[n + 2] = (uint8_t)crc;
    raw[n + 3] = (uint8_t)(crc >> 8);
    e = eagle_cobs_encode(raw, n + 4, enc);
    enc[e++] = 0;
    if (tx_free(l) < e + (is_state ? EAGLE_TX_RESERVE : 0)) {
        if (is_state)
            l->stats.tx_dropped_state++;
        else
            l->stats.tx_dropped_reply++;
        return;
    }
    tx_put(l, enc, e);
}

const uint8_t *eagle_link_tx_peek(const eagle_link_t *l, size_t *len) {
    size_t run = EAGLE_TX_SIZE - l->tx_head;
    *len = l->tx_len < run ? l->tx_len : run;
    return l->tx + l->tx_head;
}

void eagle_link_tx_consume(eagle_link_t *l, size_t n) {
    if (n > l->tx_len) n = l->tx_len;
    l->tx_head = (uint16_t)((l->tx_head + n) % EAGLE_TX_SIZE);
    l->tx_len = (uint16_t)(l->tx_len - n);
}

static void send_error(eagle_link_t *l, uint8_t type, uint8_t version, uint8_t code) {
    uint8_t p[3];
    p[0] = type;
    p[1] = version;
    p[2] = code;
    send(l, EAGLE_MSG_ERROR, p, 3, 0);
}

static void send_info(eagle_link_t *l, const eagle_fc_t *fc) {
    uint8_t p[96];
    const eagle_gains_t *g = eagle_fc_active(fc);
    const eagle_link_stats_t *s = &l->stats;
    p[0] = EAGLE_LINK_PROTOCOL;
    p[1] = (uint8_t)sizeof(eagle_real_t);
    p[2] = fc->policy_in_flight;
    p[3] = fc->armed;
    put_f64(p + 4, eagle_fc_rate_hz());
    put_f64(p + 12, eagle_fc_k_limit());
    put_f64(p + 20, eagle_fc_u_limit());
    put_f64(p + 28, eagle_fc_model_tol());
    memcpy(p + 36, fc->model_id, 8);
    memcpy(p + 44, g->zid, 8);
    memcpy(p + 52, g->wid, 8);
    put_u16(p + 60, EAGLE_BLOB_SIZE);
    put_u16(p + 62, EAGLE_CHUNK_MAX);
    put_u32(p + 64, s->frames_ok);
    put_u32(p + 68, s->crc_errors + s->cobs_errors);
    put_u32(p + 72, s->overflows);
    put_u32(p + 76, s->tx_dropped_state);
    put_u32(p + 80, s->applied);
    put_u32(p + 84, s->rejected);
    put_u32(p + 88, fc->sensor_faults);
    put_u32(p + 92, fc->missed);
    send(l, EAGLE_MSG_INFO, p, 96, 0);
}

static void send_chunk_ack(eagle_link_t *l, uint16_t token, uint16_t next) {
    uint8_t p[4];
    put_u16(p, token);
    put_u16(p + 2, next);
    send(l, EAGLE_MSG_CHUNK_ACK, p, 4, 0);
}

/* RESULT: token u16, status u8, code u8, detail u8, value f64, wid[8], zid[8], previous zid[8],
 * retry_after_ms u16 (docs/firmware.md). Kept, to be re-sent if its COMMIT comes again. */
static void send_result(eagle_link_t *l, uint16_t token, const eagle_verdict_t *v, const uint8_t prev[8],
                        uint16_t retry_ms) {
    uint8_t *p = l->last_result;
    put_u16(p, token);
    p[2] = v->code == EAGLE_OK ? EAGLE_RESULT_APPLIED : EAGLE_RESULT_REJECTED;
    p[3] = v->code;
    p[4] = v->detail;
    put_f64(p + 5, v->value);
    memcpy(p + 13, v->wid, 8);
    memcpy(p + 21, v->zid, 8);
    memcpy(p + 29, prev, 8);
    put_u16(p + 37, retry_ms);
    l->last_result_len = 39;
    l->last_token = token;
    l->have_last = 1;
    if (v->code == EAGLE_OK)
        l->stats.applied++;
    else
        l->stats.rejected++;
    send(l, EAGLE_MSG_RESULT, p, 39, 0);
}

static void send_cmd_ack(eagle_link_t *l, uint16_t token, uint8_t type, uint8_t status, uint8_t armed) {
    uint8_t p[5];
    put_u16(p, token);
    p[2] = type;
    p[3] = status;
    p[4] = armed;
    send(l, EAGLE_MSG_CMD_ACK, p, 5, 0);
}

void eagle_link_state(eagle_link_t *l, const eagle_fc_t *fc, const eagle_output_t *o) {
    uint8_t p[95];
    const eagle_gains_t *g = eagle_fc_active(fc);
    double t = (double)(fc->seq - 1u) / eagle_fc_rate_hz();
    int i;
    uint8_t flags = (uint8_t)((o->armed ? 1u : 0u) | (o->saturated ? 2u : 0u) | (o->sensor_fault ? 4u : 0u) |
                              (l->up_state != 0 ? 8u : 0u));
    put_u32(p, fc->seq - 1u);
    put_f64(p + 4, t);
    for (i = 0; i < 4; i++) put_f32(p + 12 + 4 * i, o->q[i]);
    for (i = 0; i < 3; i++) put_f32(p + 28 + 4 * i, o->w[i]);
    for (i = 0; i < 3; i++) put_f32(p + 40 + 4 * i, o->n_hat[i]);
    for (i = 0; i < 3; i++) put_f32(p + 52 + 4 * i, o->u[i]);
    for (i = 0; i < 4; i++) put_f32(p + 64 + 4 * i, fc->q_ref[i]);
    memcpy(p + 80, g->zid, 8);
    p[88] = flags;
    put_f32(p + 89, o->thrust);
    put_u16(p + 93, (uint16_t)(fc->missed > 0xffffu ? 0xffffu : fc->missed));
    send(l, EAGLE_MSG_STATE, p, 95, 1);
}

/* -- handling ---------------------------------------------------------------------------------- */

static int take_commit(eagle_link_t *l, const eagle_fc_t *fc, uint16_t *retry_ms) {
    uint32_t gained = (fc->seq - l->bucket_seq) / EAGLE_COMMIT_EVERY;
    if (gained > 0) {
        uint32_t b = l->bucket + gained;
        l->bucket = (uint16_t)(b > EAGLE_COMMIT_BURST ? EAGLE_COMMIT_BURST : b);
        l->bucket_seq += gained * EAGLE_COMMIT_EVERY;
    }
    if (l->bucket == 0) {
        uint32_t wait = EAGLE_COMMIT_EVERY - (fc->seq - l->bucket_seq);
        *retry_ms = (uint16_t)(1000.0 * wait / eagle_fc_rate_hz() + 1.0);
        return 0;
    }
    if (l->bucket == EAGLE_COMMIT_BURST) l->bucket_seq = fc->seq; /* a full bucket starts refilling now */
    l->bucket--;
    return 1;
}

static void on_commit(eagle_link_t *l, eagle_fc_t *fc, uint16_t token) {
    eagle_verdict_t v;
    uint16_t retry = 0;
    const eagle_gains_t *now = eagle_fc_active(fc);
    if (l->have_last && token == l->last_token && l->up_state != 2 &&
        !(l->up_state == 1 && token == l->up_token)) {
        send(l, EAGLE_MSG_RESULT, l->last_result, l->last_result_len, 0); /* its reply was lost */
        return;
    }
    memset(&v, 0, sizeof v);
    if (l->up_state != 1 || token != l->up_token) {
        v.code = EAGLE_REJ_SCHEMA; /* no upload of that token */
        v.detail = 2;
        send_result(l, token, &v, now->zid, 0);
        return;
    }
    if (l->up_have != l->up_total) {
        v.code = EAGLE_REJ_SCHEMA; /* committed before every byte arrived */
        v.detail = 3;
        v.value = l->up_have;
        l->up_state = 0;
        send_result(l, token, &v, now->zid, 0);
        return;
    }
    if (!take_commit(l, fc, &retry)) {
        v.code = EAGLE_REJ_BUSY; /* the bytes stay: the same COMMIT may come again after retry */
        send_result(l, token, &v, now->zid, retry);
        return;
    }
    memcpy(l->prev_zid, now->zid, 8);
    eagle_fc_stage(fc, l->blob, l->up_total, l->up_claimed, &v);
    if (v.code == EAGLE_OK && !v.unchanged) {
        l->up_state = 2; /* answered by eagle_link_service once the step has swapped */
        return;
    }
    if (v.code != EAGLE_REJ_BUSY) l->up_state = 0;
    send_result(l, token, &v, v.unchanged ? l->prev_zid : now->zid,
                (uint16_t)(v.code == EAGLE_REJ_BUSY ? 1000.0 / eagle_fc_rate_hz() + 1.0 : 0));
}

static void handle(eagle_link_t *l, eagle_fc_t *fc, const uint8_t *f, size_t n) {
    uint8_t type = f[0], version = f[1];
    const uint8_t *p = f + 2;
    size_t len = n - 2;
    uint16_t token;
    eagle_command_t cmd;
    int i;
    if (type == 0 || type >= 0x80 || type > EAGLE_MSG_REFERENCE) {
        l->stats.unknown++;
        send_error(l, type, version, EAGLE_REJ_SCHEMA);
        return;
    }
    if (version != EAGLE_MSG_VERSION) {
        l->stats.bad_version++;
        send_error(l, type, version, EAGLE_REJ_SCHEMA);
        return;
    }
    switch (type) {
    case EAGLE_MSG_HELLO:
        send_info(l, fc);
        return;
    case EAGLE_MSG_BEGIN: /* token u16, total u16, claimed SHA-256 prefix [8] */
        if (len != 12) break;
        token = eagle_get_u16(p);
        if (l->up_state == 2) { /* a set is staged and not yet swapped in: come back in a sample */
            eagle_verdict_t v;
            memset(&v, 0, sizeof v);
            v.code = EAGLE_REJ_BUSY;
            send_result(l, token, &v, eagle_fc_active(fc)->zid, (uint16_t)(1000.0 / eagle_fc_rate_hz() + 1.0));
            return;
        }
        if (l->up_state == 1 && token != l->up_token) l->stats.uploads_abandoned++;
        if (eagle_get_u16(p + 2) != EAGLE_BLOB_SIZE) {
            eagle_verdict_t v;
            memset(&v, 0, sizeof v);
            v.code = EAGLE_REJ_SHAPE;
            v.value = eagle_get_u16(p + 2);
            l->up_state = 0;
            send_result(l, token, &v, eagle_fc_active(fc)->zid, 0);
            return;
        }
        if (!(l->up_state == 1 && token == l->up_token)) { /* a repeated BEGIN keeps what arrived */
            l->up_state = 1;
            l->up_token = token;
            l->up_total = EAGLE_BLOB_SIZE;
            l->up_have = 0;
            memcpy(l->up_claimed, p + 4, 8);
        }
        l->up_last = fc->seq;
        send_chunk_ack(l, token, l->up_have);
        return;
    case EAGLE_MSG_CHUNK: { /* token u16, offset u16, bytes */
        uint16_t off;
        size_t k;
        if (len < 5 || len > 4 + EAGLE_CHUNK_MAX) break;
        token = eagle_get_u16(p);
        off = eagle_get_u16(p + 2);
        k = len - 4;
        if (l->up_state != 1 || token != l->up_token) {
            send_chunk_ack(l, token, 0xffffu); /* no such upload: begin again */
            return;
        }
        if (off == l->up_have && (size_t)off + k <= l->up_total) {
            memcpy(l->blob + off, p + 4, k);
            l->up_have = (uint16_t)(l->up_have + k);
        }
        l->up_last = fc->seq;
        send_chunk_ack(l, token, l->up_have);
        return;
    }
    case EAGLE_MSG_COMMIT:
        if (len != 2) break;
        on_commit(l, fc, eagle_get_u16(p));
        return;
    case EAGLE_MSG_ARM:
    case EAGLE_MSG_DISARM:
    case EAGLE_MSG_REFERENCE:
        if (len != (type == EAGLE_MSG_REFERENCE ? 34u : 2u)) break;
        token = eagle_get_u16(p);
        memset(&cmd, 0, sizeof cmd);
        cmd.type = type == EAGLE_MSG_ARM ? EAGLE_CMD_ARM : type == EAGLE_MSG_DISARM ? EAGLE_CMD_DISARM : EAGLE_CMD_REFERENCE;
        if (type == EAGLE_MSG_REFERENCE) {
            double q[4], n2 = 0.0, nrm;
            for (i = 0; i < 4; i++) {
                if (!eagle_finite_bits64(eagle_get_u64(p + 2 + 8 * i))) break;
                q[i] = eagle_get_f64(p + 2 + 8 * i);
                if (!(fabs(q[i]) <= 2.0)) break;
                n2 += q[i] * q[i];
            }
            if (i < 4 || !(fabs(n2 - 1.0) <= 1e-6)) { /* a unit quaternion, as the node checked */
                send_cmd_ack(l, token, type, EAGLE_REJ_SCHEMA, fc->armed);
                return;
            }
            nrm = sqrt(n2);
            for (i = 0; i < 4; i++) cmd.q_ref[i] = (eagle_real_t)(q[i] / nrm);
        }
        if (l->cmd_wait || eagle_fc_post(fc, &cmd) != 0) {
            send_cmd_ack(l, token, type, EAGLE_REJ_BUSY, fc->armed);
            return;
        }
        l->cmd_wait = 1;
        l->cmd_type = type;
        l->cmd_token = token;
        return;
    default:
        break;
    }
    l->stats.bad_length++;
    send_error(l, type, version, EAGLE_REJ_SHAPE);
}

static void frame_done(eagle_link_t *l, eagle_fc_t *fc) {
    int n;
    uint16_t crc;
    if (l->rx_overflow) {
        l->stats.overflows++;
    } else if (l->rx_n > 0) {
        n = eagle_cobs_decode(l->rx, l->rx_n, l->frame, sizeof l->frame);
        if (n < 4) {
            l->stats.cobs_errors++;
        } else {
            crc = eagle_crc16(l->frame, (size_t)n - 2);
            if (crc != eagle_get_u16(l->frame + n - 2)) {
                l->stats.crc_errors++;
            } else {
                l->stats.frames_ok++;
                handle(l, fc, l->frame, (size_t)n - 2);
            }
        }
    }
    l->rx_n = 0;
    l->rx_overflow = 0;
}

void eagle_link_rx(eagle_link_t *l, eagle_fc_t *fc, const uint8_t *data, size_t len) {
    size_t i;
    for (i = 0; i < len; i++) {
        uint8_t c = data[i];
        if (c == 0) {
            frame_done(l, fc);
        } else if (l->rx_n < sizeof l->rx) {
            l->rx[l->rx_n++] = c;
        } else {
            l->rx_overflow = 1; /* dropped whole; the next zero byte resynchronises */
        }
    }
}

void eagle_link_service(eagle_link_t *l, eagle_fc_t *fc) {
    if (l->up_state == 2 && fc->swap != 1) {
        eagle_verdict_t v;
        const eagle_gains_t *now = eagle_fc_active(fc);
        memset(&v, 0, sizeof v);
        if (fc->swap == 2) { /* armed between the check and the boundary: refused, nothing changed */
            fc->swap = 0;
            v.code = EAGLE_REJ_ARMED;
            v.detail = fc->policy_in_flight;
            memcpy(v.zid, fc->slot[(fc->active ^ 1) & 1].zid, 8);
            memcpy(v.wid, fc->slot[(fc->active ^ 1) & 1].wid, 8);
        } else {
            memcpy(v.zid, now->zid, 8);
            memcpy(v.wid, now->wid, 8);
        }
        l->up_state = 0;
        send_result(l, l->up_token, &v, l->prev_zid, 0);
    }
    if (l->up_state == 1 && fc->seq - l->up_last > EAGLE_UPLOAD_IDLE) {
        l->up_state = 0; /* the line went quiet mid-upload: drop it, the flying set stays */
        l->stats.uploads_abandoned++;
    }
    if (l->cmd_wait && !fc->cmd_posted) {
        uint8_t ok = (uint8_t)((l->cmd_type == EAGLE_MSG_ARM && !fc->armed) ? EAGLE_CMD_NO_SENSORS : EAGLE_OK);
        send_cmd_ack(l, l->cmd_token, l->cmd_type, ok, fc->armed);
        l->cmd_wait = 0;
    }
}
