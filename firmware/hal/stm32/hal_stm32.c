/* The HAL on an STM32F4, the parts every build shares: the clock tree, SysTick's 1 kHz tick and
 * µs clock, the host link (USART2: the NUCLEO's ST-LINK virtual COM port) with an
 * interrupt-fed receive ring, the unique ID, the independent watchdog. The joints' side is
 * joints_nucleo.c (the NUCLEO-F446RE's timers, ADC and pins) or joints_plant_link.c (QEMU).
 *
 * Built twice from these sources (docs/firmware.md): for the NUCLEO-F446RE, and with
 * BRIDGE_TARGET_QEMU for QEMU's netduinoplus2 (STM32F405), which differs only where QEMU models
 * nothing or models differently: no RCC (QEMU's clock is already 168 MHz; a wait on a ready bit
 * would hang), no GPIO, no IWDG, no UID region (reading it would fault: the board reports no
 * UID), and a USART whose TXE never comes back (the QEMU build writes without waiting for it). */
#include <string.h>

#include "../../core/hal.h"
#include "../../core/protocol.h"
#include "hal_stm32.h"
#include "stm32f4.h"

struct bridge_hal {
    int unused;
};

bridge_hal_t stm32_hal;

#define RX_RING 512u                     /* a power of two */
static volatile uint8_t rx_ring[RX_RING];
static volatile uint32_t rx_head;        /* written by the USART interrupt */
static uint32_t rx_tail;                 /* read by the main loop */

static volatile uint32_t tick_ms;
static volatile uint32_t ticks_pending;

void SysTick_Handler(void)
{
    tick_ms++;
    ticks_pending++;
}

void USART2_IRQHandler(void)
{
    while (USART_SR(USART2_BASE) & (USART_SR_RXNE | USART_SR_ORE)) {
        uint8_t byte = (uint8_t)USART_DR(USART2_BASE);     /* reading DR clears RXNE, ORE */
        if (rx_head - rx_tail < RX_RING) {
            rx_ring[rx_head % RX_RING] = byte;
            rx_head++;
        }
    }
}

/* HSI 16 MHz → PLL (M 8, N 168, P 2) → SYSCLK 168 MHz (the F446's ceiling without over-drive);
 * AHB 168, APB1 42 (its timers 84), APB2 84 MHz (its timers 168); flash 5 wait states. */
static void clock_init(void)
{
#ifndef BRIDGE_TARGET_QEMU
    RCC_APB1ENR |= RCC_APB1ENR_PWREN;
    PWR_CR |= PWR_CR_VOS_SCALE1;
    /* M 8 (2 MHz into the VCO), N 168 (336 MHz), P ÷2 (168 MHz), source HSI, Q 7, R 2 */
    RCC_PLLCFGR = 8u | (168u << 6) | (0u << 16) | (7u << 24) | (2u << 28);
    RCC_CR |= RCC_CR_PLLON;
    while (!(RCC_CR & RCC_CR_PLLRDY)) {
    }
    FLASH_ACR = FLASH_ACR_LATENCY_5WS | FLASH_ACR_PRFTEN | FLASH_ACR_ICEN | FLASH_ACR_DCEN;
    RCC_CFGR = RCC_CFGR_PPRE1_DIV4 | RCC_CFGR_PPRE2_DIV2 | RCC_CFGR_SW_PLL;
    while ((RCC_CFGR & RCC_CFGR_SWS_MASK) != RCC_CFGR_SWS_PLL) {
    }
#endif
}

void stm32_init(void)
{
    clock_init();
#ifndef BRIDGE_TARGET_QEMU
    RCC_AHB1ENR |= RCC_AHB1ENR_GPIOAEN;
    RCC_APB1ENR |= RCC_APB1ENR_USART2EN;
    gpio_alternate(GPIOA_BASE, 2u, 7u);  /* PA2 TX, PA3 RX: AF7 (USART2) */
    gpio_alternate(GPIOA_BASE, 3u, 7u);
#endif
    /* 2 Mbaud with 8× oversampling: USARTDIV = 42 MHz (APB1) / (8 × 2 Mbaud) = 2.625 =
     * mantissa 2, fraction 0.625 × 8 = 5 (exact) */
    USART_BRR(USART2_BASE) = (2u << 4) | 5u;
    USART_CR1(USART2_BASE) = USART_CR1_UE | USART_CR1_OVER8 | USART_CR1_TE | USART_CR1_RE |
                             USART_CR1_RXNEIE;
    NVIC_ISER(USART2_IRQ / 32u) = 1u << (USART2_IRQ % 32u);
    SYST_RVR = CORE_HZ / TICK_HZ - 1u;
    SYST_CVR = 0u;
    SYST_CSR = SYST_CSR_ENABLE | SYST_CSR_TICKINT | SYST_CSR_CLKSOURCE;
#ifndef BRIDGE_TARGET_QEMU
    IWDG_KR = 0x5555u;                   /* unlock PR and RLR */
    IWDG_PR = 0u;                        /* LSI 32 kHz / 4: 8 counts a ms */
    IWDG_RLR = 8u * 50u;                 /* 50 ms without a tick: reset, outputs off */
    IWDG_KR = 0xCCCCu;                   /* start */
#endif
}

bool stm32_take_tick(void)
{
    if (ticks_pending == 0u) {
        return false;
    }
    __asm__ volatile("cpsid i");
    ticks_pending--;
    __asm__ volatile("cpsie i");
    return true;
}

bool stm32_take_byte(uint8_t *byte)
{
    if (rx_tail == rx_head) {
        return false;
    }
    *byte = rx_ring[rx_tail % RX_RING];
    rx_tail++;
    return true;
}

void stm32_wait_for_interrupt(void)
{
    /* with interrupts masked, an interrupt that comes between the check and the wfi stays
     * pending and ends the wfi at once; unmasked again, it runs */
    __asm__ volatile("cpsid i" ::: "memory");
    if (rx_tail == rx_head) {
        __asm__ volatile("dsb\n\twfi" ::: "memory");
    }
    __asm__ volatile("cpsie i" ::: "memory");
}

void stm32_kick_watchdog(void)
{
#ifndef BRIDGE_TARGET_QEMU
    IWDG_KR = 0xAAAAu;
#endif
}

/* ---- core/hal.h: the clock, the UID, the host link ------------------------------------- */

uint32_t hal_now_us(bridge_hal_t *hal)
{
    (void)hal;
    uint32_t ms, down;
    bool pending;
    do {                                  /* a SysTick between the reads: read again */
        ms = tick_ms;
        down = SYST_CVR;
        pending = (SCB_ICSR & SCB_ICSR_PENDSTSET) != 0u;
    } while (ms != tick_ms);
    /* the counter reloaded but its interrupt has not run yet (interrupts masked; in QEMU, the
     * CPU held in a semihosting call): that millisecond is not in tick_ms. A counter still near
     * the end of its count was read before that reload. Without this the clock stepped back by
     * a millisecond, the tick's interval wrapped and the torque impulse jumped (seen in QEMU). */
    if (pending && down > SYST_RVR / 2u) {
        ms++;
    }
    return ms * 1000u + (SYST_RVR - down) / (CORE_HZ / 1000000u);
}

void hal_read_uid(bridge_hal_t *hal, uint8_t uid[12])
{
    (void)hal;
#ifdef BRIDGE_TARGET_QEMU
    memset(uid, 0, BP_UID_BYTES);         /* QEMU maps no UID region: the board has none */
#else
    memcpy(uid, (const void *)(uintptr_t)UID_BASE, BP_UID_BYTES);
#endif
}

void hal_uart_write(bridge_hal_t *hal, const uint8_t *data, size_t len)
{
    (void)hal;
    for (size_t i = 0; i < len; i++) {
#ifndef BRIDGE_TARGET_QEMU
        /* QEMU 7.2's USART writes synchronously, clears TXE on a write and sets it again only
         * when DR is read: waiting for it there would hang after the first byte */
        while (!(USART_SR(USART2_BASE) & USART_SR_TXE)) {
        }
#endif
        USART_DR(USART2_BASE) = data[i];
    }
}

void hal_lockstep_period(bridge_hal_t *hal) { (void)hal; }
