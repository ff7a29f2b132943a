/* The host HAL: the core built for Linux, its hardware an emulated arm in another program
 * (sim_backend/c_board.py fills the inputs, calls the core, reads the outputs and the bytes to
 * send). Each field mirrors one HAL function of core/hal.h, in the same units. */
#ifndef BRIDGE_HAL_HOST_H
#define BRIDGE_HAL_HOST_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#include "../../core/board.h"

#define HOST_TX_CAPACITY 16384u

struct bridge_hal {
    /* inputs: the emulator sets these before it calls the core */
    uint32_t now_us;
    int32_t counts[BP_MAX_JOINTS];             /* unless read_encoders is set */
    int32_t torque_unm[BP_MAX_JOINTS];         /* mean since the previous tick */
    int32_t gripper_opening_um;
    int32_t gripper_force_mn;
    uint16_t fault_inputs;
    uint8_t uid[BP_UID_BYTES];
    uint8_t reset_cause;                       /* BP_RESET_*, read once at bridge_init */
    /* outputs: the core sets these */
    uint8_t joint_outputs_on;
    uint8_t gripper_output_on;
    int16_t torque_mnm[BP_MAX_JOINTS];
    int32_t gripper_force_cmd_mn;
    /* the UART's bytes to send, since the emulator last took them */
    uint32_t tx_len;
    uint32_t tx_overflow;                      /* bytes that did not fit (a bug if not 0) */
    uint8_t tx[HOST_TX_CAPACITY];
    /* called, where set: to latch the counters at the moment the core samples them (an
     * emulated encoder's noise and faults are drawn per sample) … */
    void (*read_encoders)(int32_t *counts, uint8_t n);
    /* … and, with BP_CAP_LOCKSTEP, to advance the emulated arm one period */
    void (*lockstep_period)(void);
};

/* Sizes, so that a binding can check its mirror of each struct. */
size_t host_sizeof_hal(void);
size_t host_sizeof_board(void);
size_t host_sizeof_config(void);

#endif
