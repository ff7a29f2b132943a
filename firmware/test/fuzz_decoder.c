/* The receiver and the board fed a million frames: intact ones, and ones with bits flipped,
 * cut short, replaced by garbage or run over-long. Built with the sanitizers (make sanitize):
 * a crash or a sanitizer report ends the process non-zero. Prints one summary line and exits 1
 * when a damaged frame was accepted, an intact one was not, or a discard was miscounted.
 *
 *     fuzz_decoder [frames] [seed]
 */
#include <inttypes.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "../core/board.h"
#include "../hal/host/hal_host.h"
#include "../boards/autarep.h"

static uint64_t rng_state;

static uint32_t next_u32(void)   /* xorshift64*: reproducible from the seed */
{
    rng_state ^= rng_state >> 12;
    rng_state ^= rng_state << 25;
    rng_state ^= rng_state >> 27;
    return (uint32_t)((rng_state * 2685821657736338717ull) >> 32);
}

static uint32_t below(uint32_t n) { return next_u32() % n; }

static const uint8_t TYPES[] = {
    BP_HELLO, BP_ENABLE, BP_DISABLE, BP_SET_WATCHDOG, BP_CLEAR_FAULT, BP_PING,
    BP_SET_GRIPPER_FORCE, BP_COMMAND, BP_POLL, BP_ACK, BP_IDENTITY, BP_PONG, BP_STATE, BP_NAK,
    BP_GET_TIMING, BP_TIMING,
};

static void random_message(bp_message_t *m)
{
    memset(m, 0, sizeof *m);
    m->type = TYPES[below(sizeof TYPES)];
    uint8_t n = (uint8_t)(1u + below(BP_MAX_JOINTS));
    m->u.token = next_u32();           /* Hello, SetWatchdog, Ping, … take their bytes of it */
    switch (m->type) {
    case BP_COMMAND:
        m->u.command.seq = (uint16_t)next_u32();
        m->u.command.n = below(4) ? 5u : n;
        for (size_t i = 0; i < m->u.command.n; i++) {
            m->u.command.torque_mnm[i] = (int16_t)(next_u32() & 0xFFFFu);
        }
        m->u.command.gripper = (uint16_t)next_u32();
        break;
    case BP_IDENTITY:
        m->u.identity.version = BP_VERSION;
        m->u.identity.n = n;
        m->u.identity.firmware = next_u32();
        m->u.identity.reset_cause = (uint8_t)next_u32();
        for (size_t i = 0; i < n; i++) {
            m->u.identity.counts_per_rev[i] = next_u32();
            m->u.identity.torque_limit_mnm[i] = (uint16_t)next_u32();
        }
        break;
    case BP_STATE:
        m->u.state.n = n;
        m->u.state.time_us = next_u32();
        for (size_t i = 0; i < n; i++) {
            m->u.state.counts[i] = (int32_t)(next_u32() & 0x7FFFFFFFu) - 0x40000000;
            m->u.state.impulse_unms[i] = (int32_t)(next_u32() & 0x7FFFFFFFu) - 0x40000000;
        }
        m->u.state.status = (uint16_t)next_u32();
        break;
    case BP_SET_WATCHDOG: case BP_HELLO: case BP_SET_GRIPPER_FORCE:
        m->u.token &= 0xFFFFu;
        break;
    case BP_TIMING:
        m->u.timing = (bp_timing_t){next_u32(), next_u32(), next_u32(), next_u32(), next_u32()};
        break;
    case BP_ACK: case BP_NAK: case BP_PING: case BP_PONG:
        break;
    default:
        m->u.token = 0;
        break;
    }
}

/* The host HAL's board, fed the same bytes: the handlers under the sanitizers too. */
static bridge_hal_t hal;
static bridge_t board;

static void feed_board(const uint8_t *data, size_t len)
{
    hal.now_us += 1000u;
    bridge_receive(&board, data, len);
    bridge_tick(&board, true);
    hal.tx_len = 0;
}

int main(int argc, char **argv)
{
    long frames = argc > 1 ? atol(argv[1]) : 1000000L;
    rng_state = argc > 2 ? strtoull(argv[2], NULL, 0) : 0x5EEDull;
    if (!bridge_init(&board, &AUTAREP_BOARD, &hal)) {
        return 2;
    }
    bp_receiver_t rx;
    bp_receiver_init(&rx);
    long intact = 0, intact_accepted = 0, damaged = 0, wrong_accepted = 0, miscounted = 0;
    long kinds[5] = {0};   /* flipped, truncated, garbage, overlong, intact */
    static uint8_t stream[2048];
    for (long k = 0; k < frames; k++) {
        bp_message_t sent;
        uint8_t frame[BP_MAX_FRAME];
        random_message(&sent);
        size_t len = bp_encode(&sent, frame);
        size_t n = 0;
        stream[n++] = 0u;                       /* a lone delimiter: start afresh */
        uint32_t kind = below(8) < 4 ? 4u : below(4);
        int expect_errors = -1;                 /* -1: at least one */
        switch (kind) {
        case 0:                                 /* 1 … 3 bits flipped */
            memcpy(stream + n, frame, len);
            for (uint32_t f = 0, flips = 1u + below(3); f < flips; f++) {
                size_t at = n + below((uint32_t)len - 1u);
                stream[at] = (uint8_t)(stream[at] ^ (1u << below(8)));
            }
            if (memcmp(stream + n, frame, len) == 0) {
                stream[n] ^= 1u;                /* two flips of one bit undid each other */
            }
            n += len;
            break;
        case 1: {                               /* cut short, the delimiter kept */
            size_t keep = below((uint32_t)len - 1u);
            memcpy(stream + n, frame, keep);
            n += keep;
            stream[n++] = 0u;
            expect_errors = keep > 0 ? 1 : 0;
            break;
        }
        case 2:                                 /* garbage, zeros and all */
            for (uint32_t g = 0, count = 1u + below(300); g < count; g++) {
                stream[n++] = (uint8_t)next_u32();
            }
            stream[n++] = 0u;
            break;
        case 3:                                 /* an over-long run, then the frame */
            for (uint32_t g = 0, count = 256u + below(600); g < count; g++) {
                stream[n++] = (uint8_t)(1u + below(255));
            }
            stream[n++] = 0u;
            memcpy(stream + n, frame, len);
            n += len;
            expect_errors = 1;
            break;
        default:                                /* intact */
            memcpy(stream + n, frame, len);
            n += len;
            expect_errors = 0;
            break;
        }
        uint16_t errors_before = rx.rx_errors;
        long accepted = 0, accepted_as_sent = 0;
        for (size_t i = 0; i < n; i++) {
            bp_message_t got;
            if (bp_receive_byte(&rx, stream[i], &got) == BP_RX_MESSAGE) {
                uint8_t again[BP_MAX_FRAME];
                size_t again_len = bp_encode(&got, again);
                accepted++;
                accepted_as_sent += again_len == len && memcmp(again, frame, len) == 0;
            }
        }
        int errors = rx.rx_errors - errors_before;
        if (rx.rx_errors > 60000u) {
            rx.rx_errors = 0;                   /* keep the count from saturating */
        }
        bool intact_expected = kind == 4u || kind == 3u;
        if (intact_expected) {
            intact++;
            intact_accepted += accepted == 1 && accepted_as_sent == 1;
            wrong_accepted += accepted - accepted_as_sent;
        } else {
            damaged++;
            wrong_accepted += accepted;
        }
        if ((expect_errors >= 0 && errors != expect_errors) ||
            (expect_errors < 0 && errors < 1 && accepted == 0 && kind != 2u)) {
            miscounted++;
        }
        kinds[kind]++;
        feed_board(stream, n);
        if (hal.tx_overflow != 0u) {
            fprintf(stderr, "tx overflow\n");
            return 1;
        }
    }
    printf("frames=%ld intact=%ld intact_accepted=%ld damaged=%ld wrong_accepted=%ld "
           "miscounted=%ld flipped=%ld truncated=%ld garbage=%ld overlong=%ld\n",
           frames, intact, intact_accepted, damaged, wrong_accepted, miscounted, kinds[0],
           kinds[1], kinds[2], kinds[3]);
    return (wrong_accepted == 0 && miscounted == 0 && intact_accepted == intact) ? 0 : 1;
}
