/* The bridge board on an STM32F4 (docs/firmware.md, "Where the work runs"). The safety work —
 * the joints' sampling, the core's tick (fault latching, the protocol watchdog, the gripper's
 * loop) and the IWDG's kick — runs in SysTick's interrupt, so nothing the host sends can delay
 * it. The main loop runs the core's receiver on the bytes the USART interrupt queued, one byte
 * at a time with the tick masked (the two never run at once, core/hal.h), a bounded number a
 * pass, and only while the transmit ring has room for the longest reply; then it sleeps until
 * the next interrupt. */
#include "../../boards/autarep.h"
#include "../../core/board.h"
#include "hal_stm32.h"

#define BYTES_PER_PASS 64u               /* then the loop's heartbeat (the IWDG's condition) */

static bridge_t board;

static void tick_work(void)
{
    stm32_joints_tick();
    bridge_tick(&board, true);
}

static void receive_pass(void)
{
    uint8_t byte;
    for (unsigned i = 0; i < BYTES_PER_PASS && stm32_tx_room() >= BP_MAX_FRAME &&
                         stm32_take_byte(&byte); i++) {
        stm32_mask_tick(true);            /* first: the QEMU build's cycles are the tick's
                                             clock, which the tick must not change meanwhile */
        uint32_t frames = stm32_frames_queued(), start = stm32_cycles();
        bridge_receive(&board, &byte, 1u);
        if (stm32_frames_queued() != frames) {            /* this byte ended a request */
            stm32_record_exchange(stm32_cycles() - start);
        }
        stm32_mask_tick(false);
    }
}

void stm32_board_start(void)
{
    stm32_init();
    bridge_config_t cfg = AUTAREP_BOARD;
#ifdef BRIDGE_TARGET_QEMU
    /* QEMU's USART takes one byte per round trip between its I/O thread and the CPU (~60 µs):
     * a request and its answer took 1.0–1.7 ms (p50–p90, measured), so claim what it carries */
    cfg.max_rate_hz = 200u;
#endif
    bool lockstep = stm32_joints_lockstep();
    if (lockstep) {                       /* the host waits for each State: no rate to claim */
        cfg.capabilities |= BP_CAP_LOCKSTEP;
        cfg.max_rate_hz = 5000u;
    }
    stm32_joints_init(&cfg);
    if (!bridge_init(&board, &cfg, &stm32_hal)) {
        for (;;) {                        /* a build's config outside the protocol: outputs off,
                                             the IWDG resets the chip over and over */
        }
    }
    stm32_start_tick(lockstep ? NULL : tick_work);   /* lock-step: the core ticks per period */
}

void stm32_board_pass(void)
{
    stm32_main_loop_passed();
    receive_pass();
    stm32_main_loop_sleep();
}

#ifndef STM32_REGISTER_MODEL
int main(void)
{
    stm32_board_start();
    for (;;) {
        stm32_board_pass();
    }
}
#endif
