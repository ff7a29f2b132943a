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
    bridge_config_t cfg = {.n = 5,
                           .capabilities = BP_CAP_TORQUE | BP_CAP_GRIPPER | BP_CAP_TORQUE_MEASURED,
                           .max_rate_hz = 1612, .identity_version = BP_VERSION,
                           .counts_per_rev = {307200, 614400, 409600, 204800, 122880},
                           .torque_limit_mnm = {10000, 20000, 10000, 4000, 1000},
                           .gripper_full_opening_10um = 6000, .gripper_force_limit_cn = 3000,
                           .gripper_force_cn = 2000, .gripper_kp_n_per_m = 3000.0f,
                           .gripper_kd_n_s_per_m = 60.0f};
    double *times = malloc((size_t)count * sizeof *times);
    if (times == NULL || count < 1 || !bridge_init(&board, &cfg, &hal)) {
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
