/* What the STM32 target's main loop and its joint HALs use besides core/hal.h. */
#ifndef BRIDGE_HAL_STM32_H
#define BRIDGE_HAL_STM32_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#include "../../core/hal.h"

extern bridge_hal_t stm32_hal;

void stm32_init(void);                   /* clocks, the host USART, SysTick, the IWDG */
bool stm32_take_tick(void);              /* true once for each 1 ms SysTick since the last */
bool stm32_take_byte(uint8_t *byte);     /* the host link's next received byte, if any */
void stm32_kick_watchdog(void);
/* Sleep until an interrupt unless a received byte waits (on the chip, power; in QEMU, the
 * host's CPU for the emulator's own I/O). */
void stm32_wait_for_interrupt(void);

/* The joints' side of the board (joints_nucleo.c on the NUCLEO; joints_plant_link.c in QEMU,
 * the simulated arm over the plant link): set up once, then run once a tick before the core's. */
void stm32_joints_init(uint8_t n);   /* n: the board's joints */
void stm32_joints_tick(void);

/* The interrupt handlers (the vector table in startup.c names them). */
void SysTick_Handler(void);
void USART2_IRQHandler(void);
void TIM8_BRK_TIM12_IRQHandler(void);

#endif
