/* The HAL on an STM32F4: the clock from SysTick, the UART (USART2: the NUCLEO's ST-LINK virtual
 * COM port) with an interrupt-fed receive ring, the unique ID, the independent watchdog.
 *
 * Built twice from these sources (docs/firmware.md): for the NUCLEO-F446RE, and with
 * BRIDGE_TARGET_QEMU for QEMU's netduinoplus2 (STM32F405), which differs only where QEMU models
 * nothing or models differently: no RCC (the clock is QEMU's 168 MHz; a wait on a ready bit would
 * hang), no GPIO, no IWDG, no UID region (reading it would fault: the board reports no UID), and
 * a USART whose TXE never comes back (the QEMU build writes without waiting for it).
 *
 * Not here yet (issue 25): the encoder timers, the PWM outputs, the current-sense ADC, the
 * brakes and the E-stop input; until then the joints' functions report zeros and drive nothing,
 * and Identity does not claim measured torque. */
#include <string.h>

#include "../../core/hal.h"
#include "../../core/protocol.h"
#include "hal_stm32.h"
#include "stm32f4.h"

struct bridge_hal {
    int unused;
};

bridge_hal_t stm32_hal;

#ifdef BRIDGE_TARGET_QEMU
#define CORE_HZ 168000000u               /* QEMU's netduinoplus2 SYSCLK */
#else
#define CORE_HZ 16000000u                /* the HSI after reset (the PLL: to come) */
#endif
#define TICK_HZ 1000u
#define RX_RING 512u                     /* a power of two */

static volatile uint32_t tick_ms;
static volatile uint32_t ticks_pending;
static volatile uint8_t rx_ring[RX_RING];
static volatile uint32_t rx_head;        /* written by the USART interrupt */
static uint32_t rx_tail;                 /* read by the main loop */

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

void stm32_init(void)
{
#ifndef BRIDGE_TARGET_QEMU
    RCC_AHB1ENR |= RCC_AHB1ENR_GPIOAEN;
    RCC_APB1ENR |= RCC_APB1ENR_USART2EN;
    /* PA2, PA3: alternate function 7 (USART2) */
    GPIO_MODER(GPIOA_BASE) = (GPIO_MODER(GPIOA_BASE) & ~(0xFu << 4)) | (0xAu << 4);
    GPIO_AFRL(GPIOA_BASE) = (GPIO_AFRL(GPIOA_BASE) & ~(0xFFu << 8)) | (0x77u << 8);
#endif
    /* 2 Mbaud from 16 MHz with 8× oversampling: USARTDIV = 16 MHz / (8 × 2 Mbaud) = 1.0 */
    USART_BRR(USART2_BASE) = 1u << 4;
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

void stm32_kick_watchdog(void)
{
#ifndef BRIDGE_TARGET_QEMU
    IWDG_KR = 0xAAAAu;
#endif
}

/* ---- core/hal.h ------------------------------------------------------------------------ */

uint32_t hal_now_us(bridge_hal_t *hal)
{
    (void)hal;
    uint32_t ms, down;
    do {                                  /* a SysTick between the two reads: read again */
        ms = tick_ms;
        down = SYST_CVR;
    } while (ms != tick_ms);
    return ms * 1000u + (SYST_RVR - down) / (CORE_HZ / 1000000u);
}

void hal_read_encoders(bridge_hal_t *hal, int32_t *counts, uint8_t n)
{
    (void)hal;
    memset(counts, 0, (size_t)n * sizeof *counts);
}

void hal_read_torque_unm(bridge_hal_t *hal, int32_t *torque_unm, uint8_t n)
{
    (void)hal;
    memset(torque_unm, 0, (size_t)n * sizeof *torque_unm);
}

void hal_set_joint_outputs(bridge_hal_t *hal, bool on, const int16_t *torque_mnm, uint8_t n)
{
    (void)hal; (void)on; (void)torque_mnm; (void)n;
}

int32_t hal_gripper_opening_um(bridge_hal_t *hal) { (void)hal; return 0; }
int32_t hal_gripper_force_mn(bridge_hal_t *hal) { (void)hal; return 0; }

void hal_set_gripper_output(bridge_hal_t *hal, bool on, int32_t force_mn)
{
    (void)hal; (void)on; (void)force_mn;
}

uint16_t hal_fault_inputs(bridge_hal_t *hal) { (void)hal; return 0u; }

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
