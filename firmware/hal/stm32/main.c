/* The bridge board on an STM32F4: one loop runs both the core's tick (one per SysTick) and its
 * receiver (every byte the USART interrupt queued), so the two never run at once; the joints'
 * side runs before each tick (it samples what the tick reads); the independent watchdog is
 * kicked by the tick, so a hung loop resets the MCU (outputs off). With nothing to do the loop
 * sleeps until the next interrupt. */
#include "../../boards/autarep.h"
#include "../../core/board.h"
#include "hal_stm32.h"

static bridge_t board;

int main(void)
{
    stm32_init();
    bridge_config_t cfg = AUTAREP_BOARD;
#ifdef BRIDGE_TARGET_QEMU
    /* QEMU's USART takes one byte per round trip between its I/O thread and the CPU (~60 µs):
     * a request and its answer took 1.0–1.7 ms (p50–p90, measured), so claim what it carries */
    cfg.max_rate_hz = 200u;
#endif
    stm32_joints_init(cfg.n);
    if (!bridge_init(&board, &cfg, &stm32_hal)) {
        for (;;) {
        }
    }
    for (;;) {
        uint8_t byte;
        while (stm32_take_byte(&byte)) {
            bridge_receive(&board, &byte, 1u);
        }
        if (stm32_take_tick()) {
            stm32_joints_tick();
            bridge_tick(&board, true);
            stm32_kick_watchdog();
        } else {
            stm32_wait_for_interrupt();      /* a byte or the next tick */
        }
    }
}
