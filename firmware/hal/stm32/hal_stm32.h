/* What the STM32 target's main loop and its joint HALs use besides core/hal.h. */
#ifndef BRIDGE_HAL_STM32_H
#define BRIDGE_HAL_STM32_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#include "../../core/board.h"
#include "../../core/hal.h"

extern bridge_hal_t stm32_hal;

/* main.c: power-up to the first tick, then one pass of the receive loop (main runs it forever;
 * the host-side tests, STM32_REGISTER_MODEL, which have no main, one pass at a time). */
void stm32_board_start(void);
void stm32_board_pass(void);

/* What the fault handler leaves in .noinit RAM for the next boot (hal_stm32.c). */
#define STM32_FAULT_MARK 0xFA17C0DEu
extern volatile uint32_t stm32_fault_mark;

/* The clocks, the reset cause (read once, then cleared), the brown-out level, the interrupt
 * priorities, the host USART, the IWDG (started: from here on a hung tick or loop resets). */
void stm32_init(void);
bool stm32_hse_running(void);            /* false: the PLL runs from the HSI (docs/firmware.md) */

/* The safety work: `work` runs in SysTick's interrupt at 1 kHz from now on, and the IWDG is
 * kicked there while the main loop also passes (stm32_main_loop_passed). */
typedef void (*stm32_tick_fn)(void);
void stm32_start_tick(stm32_tick_fn work);
void stm32_main_loop_passed(void);
/* Mask the tick's interrupt (the USART's and the current sense's still run) while the main
 * loop runs the core's receiver: the two never run at once (core/hal.h). */
void stm32_mask_tick(bool masked);
/* Sleep until an interrupt unless a received byte waits that there is room to answer. */
void stm32_main_loop_sleep(void);

bool stm32_take_byte(uint8_t *byte);     /* the host link's next received byte, if any */
size_t stm32_tx_room(void);              /* bytes the transmit ring can take now */
uint32_t stm32_rx_overflows(void);       /* bytes a full receive ring dropped since boot */
void stm32_kick_watchdog(void);

/* The board's measurement of itself (GetTiming): a cycle count at CORE_HZ, the replies written
 * so far, and one request's handling [cycles] (the tick's own is measured in its interrupt). */
uint32_t stm32_cycles(void);
uint32_t stm32_frames_queued(void);
void stm32_record_exchange(uint32_t cycles);

/* The joints' side of the board (joints_nucleo.c on the NUCLEO; joints_plant_link.c in QEMU,
 * the simulated arm over the plant link): set up once with every output off, then run once a
 * tick before the core's. The config gives the joint count, counts per revolution and the
 * torque limits (the drives' stall torques). */
void stm32_joints_init(const bridge_config_t *cfg);
void stm32_joints_tick(void);
/* True for an emulated arm that advances one period per Command (the QEMU build's plant link
 * in lock-step); the board then claims BP_CAP_LOCKSTEP and runs no tick of its own. */
bool stm32_joints_lockstep(void);
#ifdef BRIDGE_TARGET_QEMU
/* The QEMU build in lock-step: the arm's clock [µs] (true), else false (SysTick's clock). */
bool stm32_plant_clock_us(uint32_t *now_us);
#endif

/* Every fault exception (startup.c's vectors): the outputs made safe with register writes
 * alone (no stack: it may be what failed), the mark left for the next boot, then wait for the
 * IWDG to reset the chip. */
void Fault_Handler(void);

/* The interrupt handlers (the vector table in startup.c names them). */
void SysTick_Handler(void);
void USART2_IRQHandler(void);
void TIM8_BRK_TIM12_IRQHandler(void);

#endif
