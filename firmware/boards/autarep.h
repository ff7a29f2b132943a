/* The AUTAREP arm's 5-joint board: the robot file's counts per revolution and torque limits,
 * the gripper's full opening, stall force, power-up grasp force and loop gains. What the STM32
 * target is built with and the test tools run the core with (an emulator takes its own from
 * the robot file it is given). */
#ifndef BRIDGE_BOARDS_AUTAREP_H
#define BRIDGE_BOARDS_AUTAREP_H

#include "../core/board.h"

static const bridge_config_t AUTAREP_BOARD = {
    .n = 5,
    .capabilities = BP_CAP_TORQUE | BP_CAP_GRIPPER | BP_CAP_TORQUE_MEASURED,
    .max_rate_hz = 1612,
    .identity_version = BP_VERSION,
    .counts_per_rev = {307200, 614400, 409600, 204800, 122880},
    .torque_limit_mnm = {10000, 20000, 10000, 4000, 1000},
    .gripper_full_opening_10um = 6000,
    .gripper_force_limit_cn = 3000,
    .gripper_force_cn = 2000,
    .gripper_kp_n_per_m = 3000.0f,
    .gripper_kd_n_s_per_m = 60.0f,
};

#endif
