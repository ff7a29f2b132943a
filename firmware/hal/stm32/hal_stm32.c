/* The HAL on an STM32F4, the parts every build shares: the clock tree, the reset cause, the
 * brown-out level, the interrupt priorities, SysTick's 1 kHz tick (the safety work runs in its
 * interrupt: docs/firmware.md, "Where the work runs") and µs clock, the host link (USART2: the
 * NUCLEO's ST-LINK virtual COM port) with interrupt-fed receive and transmit rings, the unique
 * ID, the independent watchdog and the board's measurement of itself (the DWT's cycle counter;
 * in QEMU, which models no DWT, the SysTick clock's µs × 168). The joints' side is joints_nucleo.c
 * (the NUCLEO-F446RE's timers, ADC and pins) or joints_plant_link.c (QEMU).
 *
 * Built three times from these sources (docs/firmware.md): for the NUCLEO-F446RE; with
 * BRIDGE_TARGET_QEMU for QEMU's netduinoplus2 (STM32F405), which differs only where QEMU models
 * nothing or models differently: no RCC (QEMU's clock is already 168 MHz; a wait on a ready bit
 * would hang; its reset flags read 0), no GPIO, no IWDG, no flash interface, no DWT, no UID
 * region (reading it would fault: the board reports no UID), and a USART whose TXE interrupt
 * never comes (the QEMU build writes each byte as it is queued); and with STM32_REGISTER_MODEL
 * for the host, against the register model of firmware/test/stm32_model.c (the tests). */
#include <string.h>

#include "../../core/hal.h"
#include "../../core/protocol.h"
#include "cortex_m.h"
#include "hal_stm32.h"
#include "stm32f4.h"

struct bridge_hal {
    int unused;
};

bridge_hal_t stm32_hal;

/* Interrupt priorities (the F4 implements the upper 4 bits; lower is more urgent). The USART
 * must preempt everything: its receiver holds one byte, 5 µs at 2 Mbaud. The tick is the
 * least urgent, so that the main loop can mask it alone (BASEPRI) while the core runs there. */
#define PRIORITY_USART 0x00u
#define PRIORITY_CURRENT_SENSE 0x40u
#define PRIORITY_TICK 0x80u

#define RX_RING 512u                     /* powers of two */
#define TX_RING 512u                     /* two of the longest frames */
static volatile uint8_t rx_ring[RX_RING];
static volatile uint32_t rx_head;        /* written by the USART interrupt */
static volatile uint32_t rx_tail;        /* written by the main loop */
static volatile uint32_t rx_overflows;   /* bytes the full ring dropped */
static volatile uint8_t tx_ring[TX_RING];
static volatile uint32_t tx_head;        /* written by the main loop */
static volatile uint32_t tx_tail;        /* written by the USART interrupt */

static volatile uint32_t tick_ms;
static stm32_tick_fn tick_work;
static volatile uint32_t main_passes;    /* the main loop's heartbeat, for the IWDG's kick */
static uint32_t main_passes_seen;
static volatile uint32_t ticks_without_main;

static uint8_t reset_cause;              /* BP_RESET_*, read once at boot */
static volatile uint32_t frames_queued;  /* replies written (main.c times each request's) */
static struct {
    uint32_t tick_max, tick_sum, ticks;
    uint32_t exchange_max, exchange_sum, exchanges;
} timing;                                /* cycles since the last GetTiming */
static bool hse_running;

/* Where the fault handler leaves its mark for the next boot: RAM that startup.c does not clear
 * (.noinit), so an IWDG reset that follows a fault handler is told apart from a hung loop. */
__attribute__((section(".noinit"))) volatile uint32_t stm32_fault_mark;

/* ---- the reset cause ---------------------------------------------------------------------- */

/* RCC_CSR after a reset: a power-on sets PORRSTF with BORRSTF and PINRSTF, the reset button and
 * the ST-LINK (after flashing) PINRSTF alone; anything else is the board resetting itself. */
static uint8_t cause_of(uint32_t csr, uint32_t mark)
{
    if (csr & RCC_CSR_IWDGRSTF) {
        return mark == STM32_FAULT_MARK ? BP_RESET_FAULT_HANDLER : BP_RESET_WATCHDOG;
    }
    if (csr & RCC_CSR_PORRSTF) {
        return BP_RESET_POWER_ON;
    }
    if (csr & RCC_CSR_BORRSTF) {
        return BP_RESET_BROWN_OUT;
    }
    if (csr & RCC_CSR_WWDGRSTF) {
        return BP_RESET_WATCHDOG;
    }
    if (csr & RCC_CSR_SFTRSTF) {
        return BP_RESET_SOFTWARE;
    }
    if (csr & RCC_CSR_LPWRRSTF) {
        return BP_RESET_LOW_POWER;
    }
    return BP_RESET_POWER_ON;              /* the pin alone, or no flags at all (QEMU) */
}

static void read_reset_cause(void)
{
    reset_cause = cause_of(RCC_CSR, stm32_fault_mark);
    stm32_fault_mark = 0u;
    RCC_CSR |= RCC_CSR_RMVF;              /* the next reset's flags are its own */
}

/* ---- clocks, brown-out, priorities -------------------------------------------------------- */

#define HSE_WAIT 100000u                  /* loop passes (≥ 5 ms at 16 MHz) for HSE to start */

/* The NUCLEO's HSE is the ST-LINK's 8 MHz MCO on OSC_IN (bypass; docs/firmware.md's bring-up
 * checks that solder bridge): PLL M 4 (2 MHz into the VCO), N 168 (336 MHz), P ÷2 → SYSCLK
 * 168 MHz (the F446's ceiling without over-drive), Q 7; AHB 168, APB1 42 (its timers 84), APB2
 * 84 MHz (its timers 168); flash 5 wait states. The 2 Mbaud link needs the crystal's accuracy:
 * the HSI's ±1 % over temperature eats most of a UART's margin. A HSE that does not start falls
 * back to the HSI (M 8), and Identity's firmware field does not change: docs/firmware.md says
 * how to see which one runs (the baud rate error, MCO2). */
static void clock_init(void)
{
#ifndef BRIDGE_TARGET_QEMU
    RCC_APB1ENR |= RCC_APB1ENR_PWREN;
    PWR_CR |= PWR_CR_VOS_SCALE1;
    RCC_CR |= RCC_CR_HSEBYP | RCC_CR_HSEON;
    for (uint32_t i = 0; i < HSE_WAIT && !(RCC_CR & RCC_CR_HSERDY); i++) {
        STM32_SPIN();
    }
    hse_running = (RCC_CR & RCC_CR_HSERDY) != 0u;
    uint32_t source = hse_running ? RCC_PLLCFGR_SRC_HSE | 4u : 8u;
    RCC_PLLCFGR = source | (168u << 6) | (0u << 16) | (7u << 24) | (2u << 28);
    RCC_CR |= RCC_CR_PLLON;
    while (!(RCC_CR & RCC_CR_PLLRDY)) {
        STM32_SPIN();
    }
    FLASH_ACR = FLASH_ACR_LATENCY_5WS | FLASH_ACR_PRFTEN | FLASH_ACR_ICEN | FLASH_ACR_DCEN;
    RCC_CFGR = RCC_CFGR_PPRE1_DIV4 | RCC_CFGR_PPRE2_DIV2 | RCC_CFGR_SW_PLL;
    while ((RCC_CFGR & RCC_CFGR_SWS_MASK) != RCC_CFGR_SWS_PLL) {
        STM32_SPIN();
    }
#endif
}

/* Brown-out reset at level 3 (2.70 V: below it the 168 MHz flash timing is not guaranteed), in
 * the option bytes, written once (the factory default is off). */
static void brown_out_init(void)
{
#ifndef BRIDGE_TARGET_QEMU
    if ((FLASH_OPTCR & FLASH_OPTCR_BOR_LEV_MASK) == 0u) {
        return;                           /* level 3 already */
    }
    FLASH_OPTKEYR = FLASH_OPTKEY1;
    FLASH_OPTKEYR = FLASH_OPTKEY2;
    FLASH_OPTCR &= ~FLASH_OPTCR_BOR_LEV_MASK;
    FLASH_OPTCR |= FLASH_OPTCR_OPTSTRT;
    while (FLASH_SR & FLASH_SR_BSY) {
        STM32_SPIN();
    }
    FLASH_OPTCR |= FLASH_OPTCR_OPTLOCK;
#endif
}

void stm32_init(void)
{
    read_reset_cause();
    clock_init();
    brown_out_init();
#ifndef BRIDGE_TARGET_QEMU
    DEMCR |= DEMCR_TRCENA;               /* the cycle counter, for GetTiming */
    DWT_CYCCNT = 0u;
    DWT_CTRL |= DWT_CTRL_CYCCNTENA;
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
    NVIC_IPR(USART2_IRQ) = PRIORITY_USART;
    NVIC_IPR(TIM8_BRK_TIM12_IRQ) = PRIORITY_CURRENT_SENSE;
    SCB_SHPR3 = (SCB_SHPR3 & 0x00FFFFFFu) | (PRIORITY_TICK << 24);
    NVIC_ISER(USART2_IRQ / 32u) = 1u << (USART2_IRQ % 32u);
#ifndef BRIDGE_TARGET_QEMU
    IWDG_KR = 0x5555u;                   /* unlock PR and RLR */
    IWDG_PR = 0u;                        /* LSI 32 kHz (17–47) / 4: 8 counts a ms */
    IWDG_RLR = 8u * 50u;                 /* 50 ms (34–94) without a kick: reset */
    IWDG_KR = 0xCCCCu;                   /* start */
#endif
}

bool stm32_hse_running(void) { return hse_running; }

/* ---- the tick ----------------------------------------------------------------------------- */

void stm32_start_tick(stm32_tick_fn work)
{
    tick_work = work;
    SYST_RVR = CORE_HZ / TICK_HZ - 1u;
    SYST_CVR = 0u;
    SYST_CSR = SYST_CSR_ENABLE | SYST_CSR_TICKINT | SYST_CSR_CLKSOURCE;
}

uint32_t stm32_cycles(void)
{
#ifdef BRIDGE_TARGET_QEMU
    return hal_now_us(&stm32_hal) * (CORE_HZ / 1000000u);
#else
    return DWT_CYCCNT;
#endif
}

static void add_sample(uint32_t cycles, uint32_t *max, uint32_t *sum, uint32_t *samples)
{
    if (cycles > *max) {
        *max = cycles;
    }
    if (*sum + cycles >= *sum) {          /* saturating: 2^32 cycles are 25 s of work */
        *sum += cycles;
        ++*samples;
    }
}

/* The IWDG is kicked from the tick only while the main loop also runs (it passes at every
 * interrupt, the tick's included): a hung tick or a hung loop both reset the chip. */
#define MAIN_LOOP_SILENT_TICKS 10u

void SysTick_Handler(void)
{
    tick_ms++;                            /* first: the QEMU build's cycles are this clock's */
    uint32_t start = stm32_cycles();
    if (tick_work != NULL) {
        tick_work();
    }
    uint32_t passes = main_passes;
    if (passes != main_passes_seen) {
        main_passes_seen = passes;
        ticks_without_main = 0u;
    } else if (ticks_without_main < MAIN_LOOP_SILENT_TICKS) {
        ticks_without_main++;
    }
    if (ticks_without_main < MAIN_LOOP_SILENT_TICKS) {
        stm32_kick_watchdog();
    }
    add_sample(stm32_cycles() - start, &timing.tick_max, &timing.tick_sum, &timing.ticks);
}

void stm32_record_exchange(uint32_t cycles)
{
    add_sample(cycles, &timing.exchange_max, &timing.exchange_sum, &timing.exchanges);
}

uint32_t stm32_frames_queued(void) { return frames_queued; }

/* Called from bridge_receive, so with the tick masked: the tick's sums are not changing. */
void hal_take_timing(bridge_hal_t *hal, bp_timing_t *t)
{
    (void)hal;
    t->clock_hz = CORE_HZ;
    t->tick_max = timing.tick_max;
    t->tick_mean = timing.ticks ? timing.tick_sum / timing.ticks : 0u;
    t->exchange_max = timing.exchange_max;
    t->exchange_mean = timing.exchanges ? timing.exchange_sum / timing.exchanges : 0u;
    memset(&timing, 0, sizeof timing);
}

void stm32_main_loop_passed(void) { main_passes++; }

void stm32_mask_tick(bool masked) { set_basepri(masked ? PRIORITY_TICK : 0u); }

/* ---- the host link ------------------------------------------------------------------------ */

/* One event a pass (the chip enters again while a flag is still set): a received byte into the
 * ring (reading DR clears RXNE and, after SR was read, ORE), or the next queued byte out. */
void USART2_IRQHandler(void)
{
    uint32_t sr = USART_SR(USART2_BASE);
    if (sr & (USART_SR_RXNE | USART_SR_ORE)) {
        uint8_t byte = (uint8_t)USART_DR(USART2_BASE);
        if (rx_head - rx_tail < RX_RING) {
            rx_ring[rx_head % RX_RING] = byte;
            rx_head++;
        } else {
            rx_overflows++;
        }
    }
    if ((sr & USART_SR_TXE) && (USART_CR1(USART2_BASE) & USART_CR1_TXEIE)) {
        if (tx_tail != tx_head) {
            USART_DR(USART2_BASE) = tx_ring[tx_tail % TX_RING];
            tx_tail++;
        } else {
            USART_CR1(USART2_BASE) &= ~USART_CR1_TXEIE;
        }
    }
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

size_t stm32_tx_room(void) { return TX_RING - (tx_head - tx_tail); }

uint32_t stm32_rx_overflows(void) { return rx_overflows; }

void stm32_main_loop_sleep(void)
{
    /* with interrupts masked, an interrupt that comes between the check and the wfi stays
     * pending and ends the wfi at once; unmasked again, it runs */
    irq_disable();
    if (rx_tail == rx_head || stm32_tx_room() < BP_MAX_FRAME) {
        wait_for_interrupt();
    }
    irq_enable();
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
#ifdef BRIDGE_TARGET_QEMU
    uint32_t arm_us;
    if (stm32_plant_clock_us(&arm_us)) {
        return arm_us;                    /* lock-step: the board's clock is the arm's */
    }
#endif
    uint32_t ms, down;
    bool pending_before, pending_after;
    /* The counter may have reloaded while SysTick's interrupt cannot run (this is the tick's own
     * interrupt, or the main loop with the tick masked; in QEMU a plant-link exchange holds the
     * CPU for a millisecond or more): that millisecond is not in tick_ms yet. The pending bit
     * read on both sides of the counter says which side of the reload the counter was read on;
     * a reload between the two reads, or a tick between them, reads again. (A guess from the
     * counter's value, "just reloaded if above half its count", stepped the clock back by a ms
     * whenever the interrupt waited longer than half a ms: seen in QEMU as a negative tick.) */
    do {
        ms = tick_ms;
        pending_before = (SCB_ICSR & SCB_ICSR_PENDSTSET) != 0u;
        down = SYST_CVR;
        pending_after = (SCB_ICSR & SCB_ICSR_PENDSTSET) != 0u;
    } while (ms != tick_ms || pending_before != pending_after);
    if (pending_before) {
        ms++;                             /* one reload not yet counted (two: a ms is lost) */
    }
    uint32_t now = ms * 1000u + (SYST_RVR - down) / (CORE_HZ / 1000000u);
#ifdef BRIDGE_TARGET_QEMU
    /* QEMU computes the counter from its clock but sets the pending bit from a timer callback
     * its main loop runs later: a counter read just after the reload, before the bit, is a ms
     * behind. Hold the clock at its last value until the bit comes (the contexts that read it,
     * the tick and the main loop with the tick masked, never run at once). Seen as a protocol
     * watchdog trip 0.8 s into a run with a 1 s timeout: an Enable stamped a ms ahead of the
     * next tick. */
    static uint32_t last;
    if (now - last > 0x7FFFFFFFu) {
        now = last;
    }
    last = now;
#endif
    return now;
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

/* A whole frame into the transmit ring, or none of it (main.c starts a request only with room
 * for the longest reply, so none is never the case there). */
void hal_uart_write(bridge_hal_t *hal, const uint8_t *data, size_t len)
{
    (void)hal;
    frames_queued++;
#ifdef BRIDGE_TARGET_QEMU
    /* QEMU 7.2's USART writes synchronously and raises no TXE interrupt: write each byte */
    for (size_t i = 0; i < len; i++) {
        USART_DR(USART2_BASE) = data[i];
    }
#else
    if (len > stm32_tx_room()) {
        return;                           /* never: main.c starts a request only with room */
    }
    for (size_t i = 0; i < len; i++) {
        tx_ring[tx_head % TX_RING] = data[i];
        tx_head++;
    }
    irq_disable();                        /* CR1 is also written by the interrupt */
    USART_CR1(USART2_BASE) |= USART_CR1_TXEIE;
    irq_enable();
#endif
}

uint8_t hal_reset_cause(bridge_hal_t *hal)
{
    (void)hal;
    return reset_cause;
}

