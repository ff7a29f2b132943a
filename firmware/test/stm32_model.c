/* The STM32F4 target's HAL on the host: the peripherals' registers as memory this library maps
 * at their reference-manual addresses (the UID page, the APB/AHB1 peripherals, the Cortex-M
 * system space), owned by the test (tests/test_stm32_hal.py, through ctypes). The few
 * behaviours the HAL relies on are modelled here — BSRR's set/reset into ODR, the RCC's ready
 * bits, PRIMASK and BASEPRI, WFI, the halt at the end of the fault handler, a cycle counter that
 * advances with each pin write — and the rest by the
 * test: an ADC result, an encoder counter, RXNE/TXE and the data register.
 *
 * Built with STM32_REGISTER_MODEL (firmware/Makefile, `make model`): the same hal/stm32 sources
 * as the NUCLEO build, with the instructions of cortex_m.h and the halt as these functions. Each
 * test loads its own copy of the library (fresh static state); the first maps the registers,
 * the later ones find them mapped and zero them: a power-on. */
#define _GNU_SOURCE
#include <errno.h>
#include <setjmp.h>
#include <stdlib.h>
#include <string.h>
#include <sys/mman.h>

#include "../hal/stm32/cortex_m.h"
#include "../hal/stm32/hal_stm32.h"
#include "../hal/stm32/stm32f4.h"

static const struct {
    uintptr_t base;
    size_t len;
} REGIONS[] = {
    {0x1FFF7000u, 0x1000u},               /* the system memory's page with the UID */
    {0x40000000u, 0x24000u},              /* APB1, APB2, AHB1: timers … GPIO, RCC, flash */
    {0xE0000000u, 0x10000u},              /* the Cortex-M's private peripherals: SysTick, NVIC, SCB */
};
#define MAPPED_ENV "AUTAREP_STM32_MODEL_MAPPED"
/* The model's cycle counter: the DWT's CYCCNT advances only with the work the test can count,
 * this many cycles a pin write (so a tick's and a request's measured cycles are known). */
#define MODEL_CYCLES_PER_PIN_WRITE 10u

/* What the test reads and sets. */
int model_mapped;                         /* 1: the registers are there (else nothing may run) */
int model_hse_present = 1;                /* 0: the HSE never becomes ready (no MCO) */
uint32_t model_primask;                   /* 1: interrupts masked (cpsid i) */
uint32_t model_basepri;
uint32_t model_wfi_count;                 /* WFIs executed */
uint32_t model_masked_wfi_count;          /* … with PRIMASK set (as the sleep must: it wakes) */
uint32_t model_bsrr_sets[4];              /* GPIOA–D: every pin ever set high (the test clears) */

int model_call_fault_handler(void);
void model_usart_receive(const uint8_t *data, size_t len);
size_t model_usart_transmit(uint8_t *out, size_t max);

__attribute__((constructor)) static void map_registers(void)
{
    int first = getenv(MAPPED_ENV) == NULL;
    for (size_t i = 0; i < sizeof REGIONS / sizeof REGIONS[0]; i++) {
        void *base = (void *)REGIONS[i].base;
        if (!first) {
            memset(base, 0, REGIONS[i].len);
            continue;
        }
        void *p = mmap(base, REGIONS[i].len, PROT_READ | PROT_WRITE,
                       MAP_PRIVATE | MAP_ANONYMOUS | MAP_FIXED_NOREPLACE, -1, 0);
        if (p != base) {
            if (p != MAP_FAILED) {
                munmap(p, REGIONS[i].len);   /* a kernel without MAP_FIXED_NOREPLACE */
            }
            return;
        }
    }
    setenv(MAPPED_ENV, "1", 1);
    model_mapped = 1;
}

void stm32_model_bsrr_written(uint32_t base)
{
    uint32_t v = GPIO_BSRR(base);
    GPIO_ODR(base) = (GPIO_ODR(base) & ~(v >> 16)) | (v & 0xFFFFu);   /* set wins (RM0390
                                                                         §7.4.7) */
    GPIO_BSRR(base) = 0u;                 /* write-only: reads 0 */
    model_bsrr_sets[(base - GPIOA_BASE) / 0x400u & 3u] |= v & 0xFFFFu;
    DWT_CYCCNT += MODEL_CYCLES_PER_PIN_WRITE;
}

void stm32_model_spin(void)
{
    if ((RCC_CR & RCC_CR_HSEON) && model_hse_present) {
        RCC_CR |= RCC_CR_HSERDY;
    }
    if (RCC_CR & RCC_CR_PLLON) {
        RCC_CR |= RCC_CR_PLLRDY;
    }
    RCC_CFGR = (RCC_CFGR & ~RCC_CFGR_SWS_MASK) | ((RCC_CFGR & 3u) << 2);
    FLASH_SR &= ~FLASH_SR_BSY;
}

void irq_disable(void) { model_primask = 1u; }
void irq_enable(void) { model_primask = 0u; }
void set_basepri(uint32_t priority) { model_basepri = priority; }

void wait_for_interrupt(void)
{
    model_wfi_count++;
    if (model_primask) {
        model_masked_wfi_count++;
    }
}

static jmp_buf *halt_to;

void stm32_model_halt(void)
{
    if (halt_to == NULL) {
        abort();                          /* a halt outside model_call_fault_handler */
    }
    longjmp(*halt_to, 1);
}

/* Run the fault handler as the CPU would on a fault; 1 when it ended in its halt (waiting for
 * the IWDG), 0 if it returned (it must not). */
int model_call_fault_handler(void)
{
    jmp_buf here;
    halt_to = &here;
    if (setjmp(here) == 0) {
        Fault_Handler();
        halt_to = NULL;
        return 0;
    }
    halt_to = NULL;
    return 1;
}

/* Bytes arriving at USART2, one receive interrupt each (RXNE with the byte in DR). */
void model_usart_receive(const uint8_t *data, size_t len)
{
    for (size_t i = 0; i < len; i++) {
        USART_DR(USART2_BASE) = data[i];
        USART_SR(USART2_BASE) = USART_SR_RXNE;
        USART2_IRQHandler();
    }
    USART_SR(USART2_BASE) = 0u;
}

/* The transmitter's next bytes, up to max (the wire's time for that many): one TXE interrupt
 * each while the HAL keeps TXEIE on; a byte is what the handler wrote to DR. */
size_t model_usart_transmit(uint8_t *out, size_t max)
{
    size_t n = 0;
    while (n < max && (USART_CR1(USART2_BASE) & USART_CR1_TXEIE)) {
        USART_DR(USART2_BASE) = 0xFFFFFFFFu;     /* no byte written yet */
        USART_SR(USART2_BASE) = USART_SR_TXE;
        USART2_IRQHandler();
        if (USART_DR(USART2_BASE) != 0xFFFFFFFFu) {
            out[n++] = (uint8_t)USART_DR(USART2_BASE);
        }
    }
    USART_SR(USART2_BASE) = 0u;
    return n;
}
