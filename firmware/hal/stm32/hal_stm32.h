/* What the STM32 target's main loop and its joint HALs use besides core/hal.h. */
#ifndef BRIDGE_HAL_STM32_H
#define BRIDGE_HAL_STM32_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#include "../../core/hal.h"

extern bridge_hal_t stm32_hal;

/* A USART's interrupt-fed receive ring: the interrupt writes head, the main loop reads tail. */
#define STM32_RX_RING 512u                /* a power of two */
typedef struct {
    volatile uint8_t bytes[STM32_RX_RING];
    volatile uint32_t head;
    uint32_t tail;
} stm32_rx_ring_t;

extern stm32_rx_ring_t stm32_host_rx;    /* USART2: the host link */

void stm32_init(void);                   /* clocks, the host USART, SysTick, the IWDG */
bool stm32_take_tick(void);
uint32_t stm32_ms_since(uint32_t ms);    /* the ticks [ms] since the tick count ms (0: since boot) */              /* true once for each 1 ms SysTick since the last */
bool stm32_take_byte(stm32_rx_ring_t *ring, uint8_t *byte);   /* the next byte, if any */
void stm32_kick_watchdog(void);
/* Sleep until an interrupt unless ring has a byte: the main loop's and the plant link's idle
 * (on the chip, power; in QEMU, the host's CPU for the emulator's own I/O). */
void stm32_wait_for_interrupt(const stm32_rx_ring_t *ring);
/* Set up a USART at 2 Mbaud, 8N1, receiving into ring through its interrupt (irq). */
void stm32_usart_init(uint32_t base, uint32_t irq);
void stm32_usart_receive(uint32_t base, stm32_rx_ring_t *ring);   /* from its interrupt */
void stm32_usart_write(uint32_t base, const uint8_t *data, size_t len);

/* The joints' side of the board (joints_nucleo.c on the NUCLEO; joints_plant_link.c in QEMU,
 * the simulated arm over the plant link): set up once, then run once a tick before the core's. */
void stm32_joints_init(uint8_t n);   /* n: the board's joints */
void stm32_joints_tick(void);

/* The interrupt handlers (the vector table in startup.c names them). */
void SysTick_Handler(void);
void USART2_IRQHandler(void);
void TIM8_BRK_TIM12_IRQHandler(void);

#endif
