#include "protocol.h"

#include <string.h>

#include "cobs.h"
#include "crc32.h"

/* ---- little-endian fields ------------------------------------------------------------- */

uint16_t bp_get_u16(const uint8_t *p) { return (uint16_t)(p[0] | (p[1] << 8)); }

uint32_t bp_get_u32(const uint8_t *p)
{
    return (uint32_t)p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16) |
           ((uint32_t)p[3] << 24);
}

/* Two's complement without implementation-defined conversions. */
static int16_t as_i16(uint16_t u)
{
    return u <= 0x7FFFu ? (int16_t)u : (int16_t)((int32_t)u - 65536);
}

static int32_t as_i32(uint32_t u)
{
    return u <= 0x7FFFFFFFu ? (int32_t)u : (int32_t)(u - 0x80000000u) - 0x7FFFFFFF - 1;
}

static uint8_t *put_u8(uint8_t *p, uint8_t v)
{
    *p = v;
    return p + 1;
}

uint8_t *bp_put_u16(uint8_t *p, uint16_t v)
{
    p[0] = (uint8_t)v;
    p[1] = (uint8_t)(v >> 8);
    return p + 2;
}

uint8_t *bp_put_u32(uint8_t *p, uint32_t v)
{
    p[0] = (uint8_t)v;
    p[1] = (uint8_t)(v >> 8);
    p[2] = (uint8_t)(v >> 16);
    p[3] = (uint8_t)(v >> 24);
    return p + 4;
}

/* ---- bodies ------------------------------------------------------------------------------ */

/* The fixed body length of a type without a joint count; -1: counted (or unknown). */
static int fixed_body_length(uint8_t type)
{
    switch (type) {
    case BP_ENABLE: case BP_DISABLE: case BP_CLEAR_FAULT: case BP_POLL: case BP_GET_TIMING:
        return 0;
    case BP_HELLO: case BP_SET_WATCHDOG: case BP_SET_GRIPPER_FORCE: case BP_NAK:
        return 2;
    case BP_PING: case BP_PONG: case BP_ACK:
        return 4;
    case BP_TIMING:
        return 20;
    default:
        return -1;
    }
}

static bool known_type(uint8_t type)
{
    return fixed_body_length(type) >= 0 || type == BP_COMMAND || type == BP_IDENTITY ||
           type == BP_STATE;
}

static bool decode_command(const uint8_t *b, size_t len, bp_command_t *c)
{
    if (len < 3u) {
        return false;
    }
    c->seq = bp_get_u16(b);
    c->n = b[2];
    if (c->n > BP_MAX_JOINTS || len != 5u + 2u * c->n) {
        return false;
    }
    for (size_t i = 0; i < c->n; i++) {
        c->torque_mnm[i] = as_i16(bp_get_u16(b + 3 + 2 * i));
    }
    c->gripper = bp_get_u16(b + 3 + 2u * c->n);
    return true;
}

static bool decode_identity(const uint8_t *b, size_t len, bp_identity_t *id)
{
    if (len < 2u) {
        return false;
    }
    memset(id, 0, sizeof *id);
    id->version = bp_get_u16(b);
    if (id->version != BP_VERSION) {
        return true;       /* another version: its version only, so a host names it (§7) */
    }
    if (len < 27u) {
        return false;
    }
    id->n = b[2];
    if (id->n > BP_MAX_JOINTS || len != 27u + 6u * id->n) {
        return false;
    }
    id->capabilities = b[3];
    id->max_rate_hz = bp_get_u16(b + 4);
    id->firmware = bp_get_u32(b + 6);
    memcpy(id->uid, b + 10, BP_UID_BYTES);
    id->gripper_full_opening_10um = bp_get_u16(b + 22);
    id->gripper_force_limit_cn = bp_get_u16(b + 24);
    id->reset_cause = b[26];
    for (size_t i = 0; i < id->n; i++) {
        id->counts_per_rev[i] = bp_get_u32(b + 27 + 4 * i);
        id->torque_limit_mnm[i] = bp_get_u16(b + 27 + 4u * id->n + 2 * i);
    }
    return true;
}

static bool decode_state(const uint8_t *b, size_t len, bp_state_t *s)
{
    if (len < 7u) {
        return false;
    }
    s->seq = bp_get_u16(b);
    s->time_us = bp_get_u32(b + 2);
    s->n = b[6];
    if (s->n > BP_MAX_JOINTS || len != 15u + 8u * s->n) {
        return false;
    }
    for (size_t i = 0; i < s->n; i++) {
        s->counts[i] = as_i32(bp_get_u32(b + 7 + 4 * i));
        s->impulse_unms[i] = as_i32(bp_get_u32(b + 7 + 4u * s->n + 4 * i));
    }
    const uint8_t *tail = b + 7 + 8u * s->n;
    s->gripper_opening_10um = bp_get_u16(tail);
    s->gripper_force_cn = as_i16(bp_get_u16(tail + 2));
    s->status = bp_get_u16(tail + 4);
    s->rx_errors = bp_get_u16(tail + 6);
    return true;
}

/* The body of a known type into msg; false: not the length its type defines. A Hello may be
 * longer than its 2 bytes (§2: a later host's; the bytes after its version are ignored). */
static bool decode_body(uint8_t type, const uint8_t *b, size_t len, bp_message_t *msg)
{
    int fixed = fixed_body_length(type);
    if (fixed >= 0 && (type == BP_HELLO ? len < (size_t)fixed : len != (size_t)fixed)) {
        return false;
    }
    switch (type) {
    case BP_HELLO: msg->u.version = bp_get_u16(b); return true;
    case BP_SET_WATCHDOG: msg->u.timeout_ms = bp_get_u16(b); return true;
    case BP_SET_GRIPPER_FORCE: msg->u.force_cn = bp_get_u16(b); return true;
    case BP_PING: case BP_PONG: msg->u.token = bp_get_u32(b); return true;
    case BP_ACK:
        msg->u.ack.request = b[0];
        msg->u.ack.result = b[1];
        msg->u.ack.status = bp_get_u16(b + 2);
        return true;
    case BP_NAK:
        msg->u.nak.request = b[0];
        msg->u.nak.reason = b[1];
        return true;
    case BP_TIMING:
        msg->u.timing = (bp_timing_t){bp_get_u32(b), bp_get_u32(b + 4), bp_get_u32(b + 8),
                                      bp_get_u32(b + 12), bp_get_u32(b + 16)};
        return true;
    case BP_COMMAND: return decode_command(b, len, &msg->u.command);
    case BP_IDENTITY: return decode_identity(b, len, &msg->u.identity);
    case BP_STATE: return decode_state(b, len, &msg->u.state);
    default: return true;      /* Enable, Disable, ClearFault, Poll, GetTiming: no body */
    }
}

bp_frame_result_t bp_unframe(const uint8_t *chunk, size_t len, uint8_t *payload,
                             size_t *payload_len)
{
    size_t raw_len = 0;
    if (len > BP_MAX_CHUNK || !cobs_decode(chunk, len, payload, &raw_len)) {
        return BP_FRAME_BAD_COBS;
    }
    if (raw_len < 5u) {
        return BP_FRAME_TOO_SHORT;
    }
    *payload_len = raw_len - 4u;
    if (crc32(payload, *payload_len) != bp_get_u32(payload + *payload_len)) {
        return BP_FRAME_BAD_CRC;
    }
    return BP_FRAME_MESSAGE;
}

bp_frame_result_t bp_decode_chunk(const uint8_t *chunk, size_t len, bp_message_t *msg)
{
    uint8_t raw[BP_MAX_CHUNK];
    size_t payload_len = 0;
    bp_frame_result_t framing = bp_unframe(chunk, len, raw, &payload_len);
    if (framing != BP_FRAME_MESSAGE) {
        return framing;
    }
    uint8_t type = raw[0];
    memset(msg, 0, sizeof *msg);
    msg->type = type;
    if (!known_type(type) || !decode_body(type, raw + 1, payload_len - 1u, msg)) {
        memset(msg, 0, sizeof *msg);
        msg->type = type;
        msg->u.nak.request = type;
        msg->u.nak.reason = known_type(type) ? BP_NAK_BAD_LENGTH : BP_NAK_UNKNOWN_TYPE;
        return BP_FRAME_UNUSABLE;
    }
    return BP_FRAME_MESSAGE;
}

/* ---- encoding ---------------------------------------------------------------------------- */

/* The body of msg after its type byte; NULL for a message no frame can carry. */
static uint8_t *encode_body(const bp_message_t *msg, uint8_t *p)
{
    switch (msg->type) {
    case BP_ENABLE: case BP_DISABLE: case BP_CLEAR_FAULT: case BP_POLL: case BP_GET_TIMING:
        return p;
    case BP_HELLO: return bp_put_u16(p, msg->u.version);
    case BP_SET_WATCHDOG: return bp_put_u16(p, msg->u.timeout_ms);
    case BP_SET_GRIPPER_FORCE: return bp_put_u16(p, msg->u.force_cn);
    case BP_PING: case BP_PONG: return bp_put_u32(p, msg->u.token);
    case BP_ACK:
        p = put_u8(p, msg->u.ack.request);
        p = put_u8(p, msg->u.ack.result);
        return bp_put_u16(p, msg->u.ack.status);
    case BP_NAK:
        p = put_u8(p, msg->u.nak.request);
        return put_u8(p, msg->u.nak.reason);
    case BP_TIMING: {
        const bp_timing_t *t = &msg->u.timing;
        p = bp_put_u32(p, t->clock_hz);
        p = bp_put_u32(p, t->tick_max);
        p = bp_put_u32(p, t->tick_mean);
        p = bp_put_u32(p, t->exchange_max);
        return bp_put_u32(p, t->exchange_mean);
    }
    case BP_COMMAND: {
        const bp_command_t *c = &msg->u.command;
        if (c->n > BP_MAX_JOINTS) {
            return NULL;
        }
        p = bp_put_u16(p, c->seq);
        p = put_u8(p, c->n);
        for (size_t i = 0; i < c->n; i++) {
            p = bp_put_u16(p, (uint16_t)c->torque_mnm[i]);
        }
        return bp_put_u16(p, c->gripper);
    }
    case BP_IDENTITY: {
        const bp_identity_t *id = &msg->u.identity;
        if (id->n > BP_MAX_JOINTS) {
            return NULL;
        }
        p = bp_put_u16(p, id->version);
        p = put_u8(p, id->n);
        p = put_u8(p, id->capabilities);
        p = bp_put_u16(p, id->max_rate_hz);
        p = bp_put_u32(p, id->firmware);
        memcpy(p, id->uid, BP_UID_BYTES);
        p += BP_UID_BYTES;
        p = bp_put_u16(p, id->gripper_full_opening_10um);
        p = bp_put_u16(p, id->gripper_force_limit_cn);
        p = put_u8(p, id->reset_cause);
        for (size_t i = 0; i < id->n; i++) {
            p = bp_put_u32(p, id->counts_per_rev[i]);
        }
        for (size_t i = 0; i < id->n; i++) {
            p = bp_put_u16(p, id->torque_limit_mnm[i]);
        }
        return p;
    }
    case BP_STATE: {
        const bp_state_t *s = &msg->u.state;
        if (s->n > BP_MAX_JOINTS) {
            return NULL;
        }
        p = bp_put_u16(p, s->seq);
        p = bp_put_u32(p, s->time_us);
        p = put_u8(p, s->n);
        for (size_t i = 0; i < s->n; i++) {
            p = bp_put_u32(p, (uint32_t)s->counts[i]);
        }
        for (size_t i = 0; i < s->n; i++) {
            p = bp_put_u32(p, (uint32_t)s->impulse_unms[i]);
        }
        p = bp_put_u16(p, s->gripper_opening_10um);
        p = bp_put_u16(p, (uint16_t)s->gripper_force_cn);
        p = bp_put_u16(p, s->status);
        return bp_put_u16(p, s->rx_errors);
    }
    default:
        return NULL;
    }
}

size_t bp_encode(const bp_message_t *msg, uint8_t frame[BP_MAX_FRAME])
{
    uint8_t raw[1u + BP_MAX_BODY + 4u];
    raw[0] = msg->type;
    uint8_t *end = encode_body(msg, raw + 1);
    if (end == NULL) {
        return 0;
    }
    return bp_frame(raw, (size_t)(end - raw), frame);
}

size_t bp_frame(uint8_t *raw, size_t payload_len, uint8_t *frame)
{
    bp_put_u32(raw + payload_len, crc32(raw, payload_len));
    size_t len = cobs_encode(raw, payload_len + 4u, frame);
    frame[len] = 0u;
    return len + 1u;
}

/* ---- the receiver ------------------------------------------------------------------------ */

void bp_receiver_init(bp_receiver_t *rx)
{
    memset(rx, 0, sizeof *rx);
}

static void count_rx_error(bp_receiver_t *rx)
{
    if (rx->rx_errors < 0xFFFFu) {
        rx->rx_errors++;
    }
}

bp_rx_result_t bp_receive_byte(bp_receiver_t *rx, uint8_t byte, bp_message_t *msg)
{
    if (byte != 0u) {
        if (rx->in_long_run) {
            return BP_RX_NOTHING;
        }
        if (rx->len == BP_MAX_CHUNK) {         /* the 256th byte without a delimiter */
            rx->in_long_run = true;
            rx->len = 0;
            count_rx_error(rx);                /* the whole run, once */
            return BP_RX_NOTHING;
        }
        rx->chunk[rx->len++] = byte;
        return BP_RX_NOTHING;
    }
    if (rx->in_long_run) {                     /* the delimiter ends the run */
        rx->in_long_run = false;
        return BP_RX_NOTHING;
    }
    size_t len = rx->len;
    rx->len = 0;
    if (len == 0u) {
        return BP_RX_NOTHING;                  /* back-to-back delimiters */
    }
    switch (bp_decode_chunk(rx->chunk, len, msg)) {
    case BP_FRAME_MESSAGE:
        return BP_RX_MESSAGE;
    case BP_FRAME_UNUSABLE:
        return BP_RX_UNUSABLE;
    default:
        count_rx_error(rx);
        return BP_RX_NOTHING;
    }
}
