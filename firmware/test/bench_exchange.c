/* The core's time per Command exchange on this machine: a 5-joint board on the host HAL
 * receives a Command frame and sends its State (bridge_receive, nothing else). Prints
 * "p50_us=… p99_us=… exchanges=… board_bytes=…".
 *
 *     bench_exchange [exchanges]
 */
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

#include "../core/board.h"
#include "../hal/host/hal_host.h"
#include "../boards/autarep.h"

static bridge_hal_t hal;
static bridge_t board;

static int compare(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

static double now_s(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)t.tv_sec + (double)t.tv_nsec * 1e-9;
}

int main(int argc, char **argv)
{
    long count = argc > 1 ? atol(argv[1]) : 200000L;
    double *times = malloc((size_t)count * sizeof *times);
    if (times == NULL || count < 1 || !bridge_init(&board, &AUTAREP_BOARD, &hal)) {
        return 2;
    }
    bp_message_t enable = {.type = BP_ENABLE};
    uint8_t frame[BP_MAX_FRAME];
    bridge_receive(&board, frame, bp_encode(&enable, frame));
    bp_message_t command = {.type = BP_COMMAND};
    command.u.command.n = 5;
    for (long k = 0; k < count; k++) {
        command.u.command.seq = (uint16_t)k;
        command.u.command.torque_mnm[k % 5] = (int16_t)(k % 20000 - 10000);
        size_t len = bp_encode(&command, frame);
        hal.now_us += 1000u;
        hal.counts[k % 5] += 3;
        hal.tx_len = 0;
        bridge_tick(&board, true);
        double start = now_s();
        bridge_receive(&board, frame, len);
        times[k] = now_s() - start;
    }
    qsort(times, (size_t)count, sizeof *times, compare);
    printf("p50_us=%.3f p99_us=%.3f exchanges=%ld board_bytes=%zu\n",
           times[count / 2] * 1e6, times[count * 99 / 100] * 1e6, count, sizeof board);
    free(times);
    return hal.tx_len > 0 ? 0 : 1;
}
