/* The core linked against the stub HAL: proves it needs nothing but hal.h (make stub). */
#include "hal_stub.h"

#include "../../core/board.h"

static bridge_t board;
static bridge_hal_t hal;

int main(void)
{
    bridge_config_t cfg = {.n = 5, .capabilities = BP_CAP_TORQUE, .max_rate_hz = 1000,
                           .identity_version = BP_VERSION,
                           .counts_per_rev = {1, 1, 1, 1, 1}};
    if (!bridge_init(&board, &cfg, &hal)) {
        return 1;
    }
    static const uint8_t poll[] = {0x06, 0x11, 0x7f, 0xcf, 0xb2, 0xb8, 0x00};
    bridge_receive(&board, poll, sizeof poll);
    bridge_tick(&board, true);
    return 0;
}
