#include "hal_host.h"

#include <string.h>

uint32_t hal_now_us(bridge_hal_t *hal) { return hal->now_us; }

void hal_read_encoders(bridge_hal_t *hal, int32_t *counts, uint8_t n)
{
    if (hal->read_encoders != NULL) {
        hal->read_encoders(counts, n);
    } else {
        memcpy(counts, hal->counts, (size_t)n * sizeof *counts);
    }
}

void hal_read_torque_unm(bridge_hal_t *hal, int32_t *torque_unm, uint8_t n)
{
    memcpy(torque_unm, hal->torque_unm, (size_t)n * sizeof *torque_unm);
}

void hal_set_joint_outputs(bridge_hal_t *hal, bool on, const int16_t *torque_mnm, uint8_t n)
{
    hal->joint_outputs_on = on ? 1u : 0u;
    if (on) {
        memcpy(hal->torque_mnm, torque_mnm, (size_t)n * sizeof *torque_mnm);
    } else {
        memset(hal->torque_mnm, 0, sizeof hal->torque_mnm);
    }
}

int32_t hal_gripper_opening_um(bridge_hal_t *hal) { return hal->gripper_opening_um; }

int32_t hal_gripper_force_mn(bridge_hal_t *hal) { return hal->gripper_force_mn; }

void hal_set_gripper_output(bridge_hal_t *hal, bool on, int32_t force_mn)
{
    hal->gripper_output_on = on ? 1u : 0u;
    hal->gripper_force_cmd_mn = on ? force_mn : 0;
}

uint16_t hal_fault_inputs(bridge_hal_t *hal) { return hal->fault_inputs; }

void hal_read_uid(bridge_hal_t *hal, uint8_t uid[12]) { memcpy(uid, hal->uid, BP_UID_BYTES); }

uint8_t hal_reset_cause(bridge_hal_t *hal) { return hal->reset_cause; }

/* The emulators do not measure the core: their time is the host's, not a board's. */
void hal_take_timing(bridge_hal_t *hal, bp_timing_t *timing)
{
    (void)hal;
    memset(timing, 0, sizeof *timing);
}

void hal_uart_write(bridge_hal_t *hal, const uint8_t *data, size_t len)
{
    size_t room = HOST_TX_CAPACITY - hal->tx_len;
    size_t take = len < room ? len : room;
    memcpy(hal->tx + hal->tx_len, data, take);
    hal->tx_len += (uint32_t)take;
    hal->tx_overflow += (uint32_t)(len - take);
}

void hal_lockstep_period(bridge_hal_t *hal)
{
    if (hal->lockstep_period != NULL) {
        hal->lockstep_period();
    }
}

size_t host_sizeof_hal(void) { return sizeof(bridge_hal_t); }
size_t host_sizeof_board(void) { return sizeof(bridge_t); }
size_t host_sizeof_config(void) { return sizeof(bridge_config_t); }
