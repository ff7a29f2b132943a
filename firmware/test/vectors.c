/* Decode frames and encode them again: one frame a line on stdin (hex, the delimiter included),
 * one line out for each: "MESSAGE <name> <field>=<value> …" then "FRAME <hex>" (the message
 * encoded again), or "UNUSABLE request=<t> reason=<r>", or "DISCARDED <why>". The fields are
 * named as drivers/protocol.py names them, so a test compares the two codecs field by field. */
#include <ctype.h>
#include <inttypes.h>
#include <stdio.h>
#include <string.h>

#include "../core/protocol.h"

static void list_i32(const char *name, const int32_t *v, size_t n)
{
    printf(" %s=", name);
    for (size_t i = 0; i < n; i++) {
        printf("%s%" PRId32, i ? "," : "", v[i]);
    }
}

static void print_message(const bp_message_t *m)
{
    int32_t wide[BP_MAX_JOINTS];
    switch (m->type) {
    case BP_HELLO: printf("Hello version=%u", m->u.version); break;
    case BP_ENABLE: printf("Enable"); break;
    case BP_DISABLE: printf("Disable"); break;
    case BP_SET_WATCHDOG: printf("SetWatchdog timeout_ms=%u", m->u.timeout_ms); break;
    case BP_CLEAR_FAULT: printf("ClearFault"); break;
    case BP_PING: printf("Ping token=%" PRIu32, m->u.token); break;
    case BP_SET_GRIPPER_FORCE: printf("SetGripperForce force_cn=%u", m->u.force_cn); break;
    case BP_POLL: printf("Poll"); break;
    case BP_GET_TIMING: printf("GetTiming"); break;
    case BP_TIMING:
        printf("Timing clock_hz=%" PRIu32 " tick_max=%" PRIu32 " tick_mean=%" PRIu32
               " exchange_max=%" PRIu32 " exchange_mean=%" PRIu32, m->u.timing.clock_hz,
               m->u.timing.tick_max, m->u.timing.tick_mean, m->u.timing.exchange_max,
               m->u.timing.exchange_mean);
        break;
    case BP_PONG: printf("Pong token=%" PRIu32, m->u.token); break;
    case BP_ACK:
        printf("Ack request=%u result=%u status=%u", m->u.ack.request, m->u.ack.result,
               m->u.ack.status);
        break;
    case BP_NAK: printf("Nak request=%u reason=%u", m->u.nak.request, m->u.nak.reason); break;
    case BP_COMMAND: {
        const bp_command_t *c = &m->u.command;
        for (size_t i = 0; i < c->n; i++) {
            wide[i] = c->torque_mnm[i];
        }
        printf("Command seq=%u", c->seq);
        list_i32("torque_mnm", wide, c->n);
        printf(" gripper=%u", c->gripper);
        break;
    }
    case BP_IDENTITY: {
        const bp_identity_t *id = &m->u.identity;
        printf("Identity version=%u capabilities=%u max_rate_hz=%u firmware=%" PRIu32 " uid=",
               id->version, id->capabilities, id->max_rate_hz, id->firmware);
        for (size_t i = 0; id->version == BP_VERSION && i < BP_UID_BYTES; i++) {
            printf("%02x", id->uid[i]);
        }
        printf(" gripper_full_opening_10um=%u gripper_force_limit_cn=%u reset_cause=%u"
               " counts_per_rev=", id->gripper_full_opening_10um, id->gripper_force_limit_cn,
               id->reset_cause);
        for (size_t i = 0; i < id->n; i++) {
            printf("%s%" PRIu32, i ? "," : "", id->counts_per_rev[i]);
        }
        for (size_t i = 0; i < id->n; i++) {
            wide[i] = id->torque_limit_mnm[i];
        }
        list_i32("torque_limit_mnm", wide, id->n);
        break;
    }
    case BP_STATE: {
        const bp_state_t *s = &m->u.state;
        printf("State seq=%u time_us=%" PRIu32, s->seq, s->time_us);
        list_i32("counts", s->counts, s->n);
        list_i32("impulse_unms", s->impulse_unms, s->n);
        printf(" gripper_opening_10um=%u gripper_force_cn=%d status=%u rx_errors=%u",
               s->gripper_opening_10um, s->gripper_force_cn, s->status, s->rx_errors);
        break;
    }
    default: printf("?"); break;
    }
}

static size_t parse_hex(const char *line, uint8_t *out, size_t cap)
{
    size_t n = 0;
    unsigned int byte = 0;
    int digits = 0;
    for (const char *p = line; *p && n < cap; p++) {
        if (!isxdigit((unsigned char)*p)) {
            continue;
        }
        byte = (byte << 4) | (unsigned int)(isdigit((unsigned char)*p) ? *p - '0'
                                                : tolower((unsigned char)*p) - 'a' + 10);
        if (++digits == 2) {
            out[n++] = (uint8_t)byte;
            byte = 0;
            digits = 0;
        }
    }
    return n;
}

int main(void)
{
    static char line[4096];
    static const char *const WHY[] = {"", "", "cobs", "length", "crc"};
    while (fgets(line, sizeof line, stdin) != NULL) {
        uint8_t frame[2048];
        size_t len = parse_hex(line, frame, sizeof frame);
        if (len > 0 && frame[len - 1] == 0u) {
            len--;                                   /* the delimiter */
        }
        bp_message_t m;
        bp_frame_result_t r = bp_decode_chunk(frame, len, &m);
        if (r == BP_FRAME_MESSAGE) {
            printf("MESSAGE ");
            print_message(&m);
            uint8_t again[BP_MAX_FRAME];
            size_t n = bp_encode(&m, again);
            printf("\nFRAME");
            for (size_t i = 0; i < n; i++) {
                printf(" %02x", again[i]);
            }
            printf("\n");
        } else if (r == BP_FRAME_UNUSABLE) {
            printf("UNUSABLE request=%u reason=%u\n", m.u.nak.request, m.u.nak.reason);
        } else {
            printf("DISCARDED %s\n", WHY[r]);
        }
        fflush(stdout);
    }
    return 0;
}
