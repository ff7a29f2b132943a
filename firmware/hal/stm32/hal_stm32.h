/* What the STM32 target's main loop uses of its HAL besides core/hal.h. */
#ifndef BRIDGE_HAL_STM32_H
#define BRIDGE_HAL_STM32_H

#include <stdbool.h>
#include <stdint.h>

#include "../../core/hal.h"

extern bridge_hal_t stm32_hal;

void stm32_init(void);
bool stm32_take_tick(void);              /* true once for each 1 ms SysTick since the last */
bool stm32_take_byte(uint8_t *byte);     /* the next received byte, if any */
void stm32_kick_watchdog(void);

/* The interrupt handlers (the vector table in startup.c names them). */
void SysTick_Handler(void);
void USART2_IRQHandler(void);

#endif
