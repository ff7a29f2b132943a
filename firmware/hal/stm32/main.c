/* The bridge board on an STM32F4: one loop runs both the core's tick (one per SysTick) and its
 * receiver (every byte the USART interrupt queued), so the two never run at once; the
 * independent watchdog is kicked by the tick, so a hung loop resets the MCU (outputs off). */
#include "../../boards/autarep.h"
#include "../../core/board.h"
#include "hal_stm32.h"

static bridge_t board;

int main(void)
{
    stm32_init();
    bridge_config_t cfg = AUTAREP_BOARD;
    cfg.capabilities &= (uint8_t)~BP_CAP_TORQUE_MEASURED;    /* no current sensing yet */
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
            bridge_tick(&board, true);
            stm32_kick_watchdog();
        }
    }
}
