/* The bridge board's behaviour (docs/protocol.md): the state machine, the watchdog, fault
 * latching and ClearFault, sampling, the running torque impulse, torque limits and clipping,
 * the gripper's force-limited position loop. No heap: the caller owns the bridge_t. */
#ifndef BRIDGE_BOARD_H
#define BRIDGE_BOARD_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#include "hal.h"
#include "protocol.h"

#define BRIDGE_FIRMWARE_VERSION 0x01000000u   /* 0xMMmmpppp: 1.0.0 */

/* What a board is: fixed at build (a target's board_config) or by an emulator at start. */
typedef struct {
    uint8_t n;                                    /* joints, 1 … BP_MAX_JOINTS */
    uint8_t capabilities;                         /* BP_CAP_* */
    uint16_t max_rate_hz;                         /* Identity's exchanges a second (§3) */
    uint16_t identity_version;                    /* BP_VERSION (an emulator may claim
                                                     another, to test a host's refusal) */
    uint32_t counts_per_rev[BP_MAX_JOINTS];
    uint16_t torque_limit_mnm[BP_MAX_JOINTS];     /* each joint's clip, ≤ 32767 */
    uint16_t gripper_full_opening_10um;           /* the opening at the set-point 65535 */
    uint16_t gripper_force_limit_cn;              /* the stall force: SetGripperForce's clip,
                                                     ≤ 32767 (State's i16) */
    uint16_t gripper_force_cn;                    /* the grasp force at power-up */
    float gripper_kp_n_per_m;                     /* the position loop: closing force … */
    float gripper_kd_n_s_per_m;                   /* … = kp (w − w_set) + kd ẇ */
} bridge_config_t;

typedef struct {
    bridge_config_t cfg;
    bridge_hal_t *hal;
    bp_receiver_t rx;
    bool enabled;
    bool torque_clipped;                           /* of the latest valid Command */
    uint16_t faults;                               /* latched status bits, FAULT_LATCHED … */
    uint16_t watchdog_ms;
    uint32_t last_command_us;                      /* the watchdog's timer: Enable, Command */
    uint32_t last_tick_us;
    int16_t setpoint_mnm[BP_MAX_JOINTS];           /* clipped, held until the next Command */
    int64_t impulse_unms[BP_MAX_JOINTS];           /* ∫τ dt, exact (§3): whole µN·m·s … */
    int32_t impulse_rem_unm_us[BP_MAX_JOINTS];     /* … + this [µN·m·µs], in [0, 10⁶) */
    uint8_t reset_cause;                           /* BP_RESET_*, from the HAL at power-up */
    int32_t gripper_target_um;
    int32_t gripper_last_um;                       /* the opening and the time the gripper's */
    uint32_t gripper_last_us;                      /* speed was last measured from */
    float gripper_rate_m_s;                        /* the opening's speed [m/s] */
    uint16_t gripper_grasp_cn;
    uint8_t frame[BP_MAX_FRAME];                   /* the reply being sent */
} bridge_t;

/* Power-up: disabled, no fault (BOARD_RESET latched if the HAL says the board reset itself), the
 * default watchdog, the gripper's set-point its opening.
 * Returns false (and the board stays unusable) for a config outside the protocol. */
bool bridge_init(bridge_t *b, const bridge_config_t *cfg, bridge_hal_t *hal);

/* The control tick (≥ 1 kHz): integrates each joint's torque since the last tick, latches the
 * fault causes present, runs the watchdog (unless run_watchdog is false: an emulator catching up
 * time its process did not run) and the gripper's loop. */
void bridge_tick(bridge_t *b, bool run_watchdog);

/* Received bytes (any split): every intact request is answered through hal_uart_write. */
void bridge_receive(bridge_t *b, const uint8_t *data, size_t len);

/* The status bits now (§4). */
uint16_t bridge_status(const bridge_t *b);

#endif
