/* The board's hardware, as the core sees it: what each target (firmware/hal/<target>/)
 * implements. Units are SI multiples named in each function; joints are indexed 0 … n−1 as in
 * Identity. The core calls these from the context it is called from (docs/firmware.md):
 * bridge_tick from the control-tick interrupt, bridge_receive from the main loop, never both at
 * once (the target masks the tick while bridge_receive runs, or runs both from one loop). */
#ifndef BRIDGE_HAL_H
#define BRIDGE_HAL_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#include "protocol.h"

/* A target's own state (registers, an emulator's plant link); opaque to the core. */
typedef struct bridge_hal bridge_hal_t;

/* The board's clock [µs] from an arbitrary epoch; wraps at 2^32, never goes backwards. */
uint32_t hal_now_us(bridge_hal_t *hal);

/* Latch and read the encoder counters (quadrature ×4, after the gearbox), i32 wrapping. */
void hal_read_encoders(bridge_hal_t *hal, int32_t *counts, uint8_t n);

/* Each joint's motor torque [µN·m, joint side] from its current (current × torque constant ×
 * gear ratio): the mean over the latest tick (or since the previous call). Called at each tick
 * and at each sample (a State's impulse runs to its sample); a board without current sensing
 * (no BP_CAP_TORQUE_MEASURED) is never asked. */
void hal_read_torque_unm(bridge_hal_t *hal, int32_t *torque_unm, uint8_t n);

/* The joints' H-bridges: on, each at its torque [mN·m, joint side, already clipped]; off, the
 * windings short-circuited (dynamic braking) and every holding brake engaged. */
void hal_set_joint_outputs(bridge_hal_t *hal, bool on, const int16_t *torque_mnm, uint8_t n);

/* The gripper: the opening between the fingers [µm] and the motor's closing force [mN, from
 * its current; negative while it opens]. */
int32_t hal_gripper_opening_um(bridge_hal_t *hal);
int32_t hal_gripper_force_mn(bridge_hal_t *hal);

/* The gripper motor: on, closing with force_mn [mN] (negative opens); off, unpowered (its lead
 * screw holds the fingers). */
void hal_set_gripper_output(bridge_hal_t *hal, bool on, int32_t force_mn);

/* The fault causes present now, as status bits: BP_OVERCURRENT (a motor current above its
 * limit) and BP_DRIVER_FAULT (an H-bridge's fault line, the supply). */
uint16_t hal_fault_inputs(bridge_hal_t *hal);

/* The MCU's factory unique ID (STM32: the 96 bits at UID_BASE in address order); zeros: none. */
void hal_read_uid(bridge_hal_t *hal, uint8_t uid[12]);

/* Why the board last started, BP_RESET_* (protocol.h): anything but BP_RESET_POWER_ON (a
 * watchdog, the fault handler, a brown-out) comes up with BP_BOARD_RESET latched. */
uint8_t hal_reset_cause(bridge_hal_t *hal);

/* The board's own timing since the previous call (GetTiming, §3), then restarted: the control
 * tick's work and a request's handling, max and mean, in cycles of timing->clock_hz; a board
 * that does not measure itself sets clock_hz (and the rest) to 0. */
void hal_take_timing(bridge_hal_t *hal, bp_timing_t *timing);

/* Queue bytes for the UART; returns once they are queued (the reply deadline counts from the
 * request's delimiter to the first byte on the wire). */
void hal_uart_write(bridge_hal_t *hal, const uint8_t *data, size_t len);

/* Emulators only (BP_CAP_LOCKSTEP): advance the emulated arm one control period with the
 * outputs as set; returns when the arm (encoders, currents, clock) is one period on. A target
 * never reports lockstep and never has this called. */
void hal_lockstep_period(bridge_hal_t *hal);

#endif
