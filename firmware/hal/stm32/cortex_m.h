/* The Cortex-M4 instructions the HAL needs, as functions: on the chip one instruction each
 * (ARMv7-M ARM); in the host build of the HAL (STM32_REGISTER_MODEL, firmware/test/) the test's
 * model implements them, so a test sees when interrupts were masked and when the CPU slept. */
#ifndef BRIDGE_CORTEX_M_H
#define BRIDGE_CORTEX_M_H

#include <stdint.h>

#ifdef STM32_REGISTER_MODEL
void irq_disable(void);
void irq_enable(void);
void set_basepri(uint32_t priority);
void wait_for_interrupt(void);
#else
/* "memory": the compiler neither moves a load or store across these nor keeps a value read
 * before one in a register after it (data shared with an interrupt is read again) */
static inline void irq_disable(void) { __asm__ volatile("cpsid i" ::: "memory"); }
static inline void irq_enable(void) { __asm__ volatile("cpsie i" ::: "memory"); }
/* Mask the interrupts of this priority value and lower urgency (a higher value); 0 unmasks. */
static inline void set_basepri(uint32_t priority)
{
    __asm__ volatile("msr basepri, %0\n\tisb" ::"r"(priority) : "memory");
}
static inline void wait_for_interrupt(void) { __asm__ volatile("dsb\n\twfi" ::: "memory"); }
#endif

#endif
