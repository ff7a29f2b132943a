/* The servo-bridge wire protocol v5 (docs/protocol.md): messages, their codec and the
 * receiver's framing. Pure functions of bytes: no clock, no hardware. */
#ifndef BRIDGE_PROTOCOL_H
#define BRIDGE_PROTOCOL_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#define BP_VERSION 5u
#define BP_MAX_JOINTS 28u      /* State's 15 + 8n body ≤ 240 bytes (§2) */
#define BP_MAX_BODY 240u
#define BP_MAX_CHUNK 255u      /* COBS bytes between delimiters; a longer run is garbage */
#define BP_UID_BYTES 12u
#define BP_MAX_FRAME 256u      /* the longest frame on the wire, delimiter included */
#define BP_DEFAULT_WATCHDOG_MS 30u

enum bp_type {
    BP_HELLO = 0x01, BP_ENABLE = 0x02, BP_DISABLE = 0x03, BP_SET_WATCHDOG = 0x04,
    BP_CLEAR_FAULT = 0x05, BP_PING = 0x06, BP_SET_GRIPPER_FORCE = 0x07, BP_GET_TIMING = 0x08,
    BP_COMMAND = 0x10, BP_POLL = 0x11,
    BP_ACK = 0x80, BP_IDENTITY = 0x81, BP_PONG = 0x86, BP_TIMING = 0x88, BP_STATE = 0x90,
    BP_NAK = 0xFF,
};

/* status bits (§4) */
#define BP_ENABLED 0x0001u
#define BP_FAULT_LATCHED 0x0002u
#define BP_WATCHDOG 0x0004u
#define BP_OVERCURRENT 0x0008u
#define BP_DRIVER_FAULT 0x0010u
#define BP_TORQUE_CLIPPED 0x0020u
#define BP_BOARD_RESET 0x0040u      /* the board reset itself: Identity's reset_cause says how */

/* Identity capability bits (§3) */
#define BP_CAP_TORQUE 0x01u
#define BP_CAP_GRIPPER 0x02u
#define BP_CAP_LOCKSTEP 0x04u
#define BP_CAP_TORQUE_MEASURED 0x08u

/* Identity's reset_cause (§3): why the board last started */
enum bp_reset_cause {
    BP_RESET_POWER_ON = 0, BP_RESET_WATCHDOG = 1, BP_RESET_FAULT_HANDLER = 2,
    BP_RESET_BROWN_OUT = 3, BP_RESET_SOFTWARE = 4, BP_RESET_LOW_POWER = 5,
};

enum bp_ack_result { BP_ACK_OK = 0, BP_ACK_REFUSED = 1, BP_ACK_BAD_ARGUMENT = 2 };
enum bp_nak_reason { BP_NAK_UNKNOWN_TYPE = 1, BP_NAK_BAD_LENGTH = 2, BP_NAK_BAD_JOINT_COUNT = 3 };

typedef struct {
    uint16_t seq;
    uint8_t n;
    int16_t torque_mnm[BP_MAX_JOINTS];
    uint16_t gripper;
} bp_command_t;

typedef struct {
    uint16_t version;
    uint8_t n;                /* 0 when the version is not BP_VERSION: only version is read */
    uint8_t capabilities;
    uint16_t max_rate_hz;
    uint32_t firmware;
    uint8_t uid[BP_UID_BYTES];
    uint16_t gripper_full_opening_10um;
    uint16_t gripper_force_limit_cn;
    uint8_t reset_cause;      /* BP_RESET_* */
    uint32_t counts_per_rev[BP_MAX_JOINTS];
    uint16_t torque_limit_mnm[BP_MAX_JOINTS];
} bp_identity_t;

typedef struct {
    uint16_t seq;
    uint32_t time_us;
    uint8_t n;
    int32_t counts[BP_MAX_JOINTS];
    int32_t impulse_unms[BP_MAX_JOINTS];
    uint16_t gripper_opening_10um;
    int16_t gripper_force_cn;
    uint16_t status;
    uint16_t rx_errors;
} bp_state_t;

typedef struct {
    uint8_t request;
    uint8_t result;
    uint16_t status;
} bp_ack_t;

typedef struct {
    uint8_t request;
    uint8_t reason;
} bp_nak_t;

/* The board's own timing since the previous GetTiming (§3), in its clock's cycles. */
typedef struct {
    uint32_t clock_hz;         /* the cycles' rate; 0: the board does not measure itself */
    uint32_t tick_max, tick_mean;            /* the control tick's work */
    uint32_t exchange_max, exchange_mean;    /* a request's last byte to its reply queued */
} bp_timing_t;

/* One message; `type` says which member holds it (none for the bodiless requests). */
typedef struct {
    uint8_t type;
    union {
        uint16_t version;          /* Hello */
        uint16_t timeout_ms;       /* SetWatchdog */
        uint32_t token;            /* Ping, Pong */
        uint16_t force_cn;         /* SetGripperForce */
        bp_command_t command;
        bp_identity_t identity;
        bp_state_t state;
        bp_ack_t ack;
        bp_nak_t nak;
        bp_timing_t timing;
    } u;
} bp_message_t;

/* What one chunk between delimiters was. */
typedef enum {
    BP_FRAME_MESSAGE,          /* a message: *msg holds it */
    BP_FRAME_UNUSABLE,         /* intact, but of unknown type or wrong length: msg->u.nak holds
                                  the type and the Nak reason (§2); a board answers Nak */
    BP_FRAME_BAD_COBS,         /* discarded and counted (rx_errors) … */
    BP_FRAME_TOO_SHORT,
    BP_FRAME_BAD_CRC,
} bp_frame_result_t;

/* Decode one chunk (no delimiter, at most BP_MAX_CHUNK bytes). */
bp_frame_result_t bp_decode_chunk(const uint8_t *chunk, size_t len, bp_message_t *msg);

/* Encode a message as a whole frame, delimiter included, into frame (BP_MAX_FRAME bytes);
 * returns its length, or 0 for a message no frame can carry (n above BP_MAX_JOINTS, an
 * unknown type). */
size_t bp_encode(const bp_message_t *msg, uint8_t frame[BP_MAX_FRAME]);

/* The framing of §2 for any payload (type ‖ body), such as the QEMU build's plant link's. */
/* raw holds payload_len bytes and room for 4 more (its CRC is appended there); frame has room
 * for COBS_ENCODED_MAX(payload_len + 4) + 1 bytes. Returns the frame's length, delimiter
 * included. */
size_t bp_frame(uint8_t *raw, size_t payload_len, uint8_t *frame);
/* One chunk (no delimiter, at most BP_MAX_CHUNK bytes) → its payload, the CRC checked, into
 * payload (room for len bytes): BP_FRAME_MESSAGE, or why it is damaged. */
bp_frame_result_t bp_unframe(const uint8_t *chunk, size_t len, uint8_t *payload,
                             size_t *payload_len);

/* Little-endian fields. */
uint16_t bp_get_u16(const uint8_t *p);
uint32_t bp_get_u32(const uint8_t *p);
uint8_t *bp_put_u16(uint8_t *p, uint16_t v);
uint8_t *bp_put_u32(uint8_t *p, uint32_t v);

/* The receiver's framing (§2): bytes in, one chunk's result out at each delimiter. */
typedef struct {
    uint8_t chunk[BP_MAX_CHUNK];
    uint16_t len;
    bool in_long_run;          /* discarding an over-long run up to the next delimiter */
    uint16_t rx_errors;        /* discarded chunks since power-up, saturating (State's field) */
} bp_receiver_t;

typedef enum { BP_RX_NOTHING, BP_RX_MESSAGE, BP_RX_UNUSABLE } bp_rx_result_t;

void bp_receiver_init(bp_receiver_t *rx);

/* Feed one received byte. At a delimiter that ends an intact frame, returns BP_RX_MESSAGE or
 * BP_RX_UNUSABLE with *msg filled in as bp_decode_chunk does; otherwise BP_RX_NOTHING (a byte
 * of a frame, an empty chunk, or garbage counted in rx_errors). */
bp_rx_result_t bp_receive_byte(bp_receiver_t *rx, uint8_t byte, bp_message_t *msg);

#endif
