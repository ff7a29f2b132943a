/* Reset and the vector table of an STM32F4 (Cortex-M4F): .data copied from flash, .bss zeroed
 * (.noinit, the fault handler's mark for the next boot, is neither), the FPU enabled, then main.
 * The symbols come from the linker script (stm32f446re.ld, stm32f405rg.ld).
 *
 * Every fault exception — NMI, HardFault, MemManage, BusFault, UsageFault — and every interrupt
 * nobody enabled goes to Fault_Handler: the joints' file's (joints_nucleo.c: the outputs off with
 * register writes alone), or, in a build without motors (QEMU's), the weak one here. */
#include <stdint.h>

#include "cortex_m.h"
#include "hal_stm32.h"
#include "stm32f4.h"

extern uint32_t _sidata, _sdata, _edata, _sbss, _ebss, _estack;
int main(void);
void Reset_Handler(void);
void Default_Handler(void);

__attribute__((weak)) void Fault_Handler(void)
{
    irq_disable();
    stm32_fault_mark = STM32_FAULT_MARK;
    STM32_HALT();
}

void Default_Handler(void) { Fault_Handler(); }

/* A handler a build does not define (the QEMU build has no TIM12 interrupt) is the default
 * one: an interrupt nobody enabled never comes. */
void TIM8_BRK_TIM12_IRQHandler(void) __attribute__((weak, alias("Default_Handler")));

void Reset_Handler(void)
{
    uint32_t *src = &_sidata;
    for (uint32_t *dst = &_sdata; dst < &_edata;) {
        *dst++ = *src++;
    }
    for (uint32_t *dst = &_sbss; dst < &_ebss;) {
        *dst++ = 0u;
    }
    SCB_CPACR |= 0xFu << 20;                 /* CP10, CP11: full access to the FPU */
    __asm__ volatile("dsb\n\tisb");
    (void)main();
    for (;;) {
    }
}

typedef void (*vector_t)(void);

/* 16 system exceptions, then the IRQs up to TIM8_BRK_TIM12 (43); an entry left 0 would jump to
 * address 0 (a HardFault): each is named. */
#define IRQS (TIM8_BRK_TIM12_IRQ + 1u)
#define D Default_Handler
__attribute__((section(".isr_vector"), used))
static const vector_t VECTORS[16 + IRQS] = {
    (vector_t)(uintptr_t)&_estack, Reset_Handler,
    Fault_Handler,                           /* NMI */
    Fault_Handler,                           /* HardFault */
    Fault_Handler,                           /* MemManage */
    Fault_Handler,                           /* BusFault */
    Fault_Handler,                           /* UsageFault */
    0, 0, 0, 0,                              /* reserved */
    D,                                       /* SVCall */
    D,                                       /* DebugMonitor */
    0,                                       /* reserved */
    D,                                       /* PendSV */
    SysTick_Handler,
    D, D, D, D, D, D, D, D, D, D, D, D, D, D, D, D, D, D, D, D,    /* IRQ 0–19 */
    D, D, D, D, D, D, D, D, D, D, D, D, D, D, D, D, D, D,          /* IRQ 20–37 */
    USART2_IRQHandler,                                             /* IRQ 38 */
    D, D, D, D,                                                    /* IRQ 39–42 */
    TIM8_BRK_TIM12_IRQHandler,                                     /* IRQ 43 */
};
#undef D
_Static_assert(sizeof VECTORS / sizeof VECTORS[0] == 16u + 44u, "the vector table's length");
