/* Reset and the vector table of an STM32F4 (Cortex-M4F): .data copied from flash, .bss zeroed,
 * the FPU enabled, then main. The symbols come from the linker script (stm32f446re.ld, stm32f405rg.ld). */
#include <stdint.h>

#include "hal_stm32.h"
#include "stm32f4.h"

extern uint32_t _sidata, _sdata, _edata, _sbss, _ebss, _estack;
int main(void);
void Reset_Handler(void);
void Default_Handler(void);

/* A handler a build does not define (the QEMU build has no TIM12 interrupt) is the default
 * one: an interrupt nobody enabled never comes. */
void TIM8_BRK_TIM12_IRQHandler(void) __attribute__((weak, alias("Default_Handler")));

void Default_Handler(void)
{
    for (;;) {
    }
}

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

/* 16 system exceptions, then the IRQs up to TIM8_BRK_TIM12 (43). */
__attribute__((section(".isr_vector"), used))
static const vector_t VECTORS[16 + TIM8_BRK_TIM12_IRQ + 1] = {
    [0] = (vector_t)(uintptr_t)&_estack,
    [1] = Reset_Handler,
    [2] = Default_Handler,                   /* NMI */
    [3] = Default_Handler,                   /* HardFault */
    [4] = Default_Handler,                   /* MemManage */
    [5] = Default_Handler,                   /* BusFault */
    [6] = Default_Handler,                   /* UsageFault */
    [11] = Default_Handler,                  /* SVCall */
    [14] = Default_Handler,                  /* PendSV */
    [15] = SysTick_Handler,
    [16 + USART2_IRQ] = USART2_IRQHandler,
    [16 + TIM8_BRK_TIM12_IRQ] = TIM8_BRK_TIM12_IRQHandler,
};
