/* A header-only HAL that does nothing: what a new target starts from, and what proves the core
 * builds with no HAL of its own (make -C firmware stub). Include it in exactly one translation
 * unit of the target; firmware/hal/<target>/ replaces each body with the hardware's. */
#ifndef BRIDGE_HAL_STUB_H
#define BRIDGE_HAL_STUB_H

#include <string.h>

#include "../../core/hal.h"

struct bridge_hal {
    uint32_t now_us;                 /* a target reads its timer instead */
};

uint32_t hal_now_us(bridge_hal_t *hal) { return hal->now_us; }

void hal_read_encoders(bridge_hal_t *hal, int32_t *counts, uint8_t n)
{
    (void)hal;
    memset(counts, 0, (size_t)n * sizeof *counts);       /* TIMx->CNT of each encoder timer */
}

void hal_read_torque_unm(bridge_hal_t *hal, int32_t *torque_unm, uint8_t n)
{
    (void)hal;
    memset(torque_unm, 0, (size_t)n * sizeof *torque_unm);  /* ADC × k_t × gear ratio */
}

void hal_set_joint_outputs(bridge_hal_t *hal, bool on, const int16_t *torque_mnm, uint8_t n)
{
    (void)hal; (void)on; (void)torque_mnm; (void)n;      /* PWM duty and the brake lines */
}

int32_t hal_gripper_opening_um(bridge_hal_t *hal) { (void)hal; return 0; }
int32_t hal_gripper_force_mn(bridge_hal_t *hal) { (void)hal; return 0; }

void hal_set_gripper_output(bridge_hal_t *hal, bool on, int32_t force_mn)
{
    (void)hal; (void)on; (void)force_mn;
}

uint16_t hal_fault_inputs(bridge_hal_t *hal) { (void)hal; return 0; }

void hal_read_uid(bridge_hal_t *hal, uint8_t uid[12])
{
    (void)hal;
    memset(uid, 0, 12);                                  /* no UID: all zeros (§3) */
}

uint8_t hal_reset_cause(bridge_hal_t *hal)
{
    (void)hal;
    return 0;                                            /* RCC_CSR's reset flags */
}

void hal_take_timing(bridge_hal_t *hal, bp_timing_t *timing)
{
    (void)hal;
    memset(timing, 0, sizeof *timing);                   /* the DWT's cycle counter */
}

void hal_uart_write(bridge_hal_t *hal, const uint8_t *data, size_t len)
{
    (void)hal; (void)data; (void)len;
}

void hal_lockstep_period(bridge_hal_t *hal) { (void)hal; }

#endif
