"""Step "homing": each joint into both of its mechanical stops, slowly, torque-limited.

The robot file's ``lower``/``upper`` are the stops. Joint by joint (the others hold), a
velocity-controlled approach: FAST_RAD_S until APPROACH_RAD before where the stop should be,
then SLOW_RAD_S; the stop is reached when the joint stalls — speed under STALL_RAD_S with the
velocity loop's torque at its limit (HOMING_SHARE × the joint's torque limit on top of the
gravity model, divided by the gear's efficiency from the robot file: the gear loses (1 − η) of
what the motor gives) for STALL_S. The raw angles at the two stops give the encoder offset (their
midpoint is the midpoint of [lower, upper]; the contact force is the same both ways, so the
stops' give cancels), the direction (as a check of step "direction") and the span: its
difference from upper − lower is a counts-per-radian error, reported beyond 1 %. Then the
joint moves to q = 0 and holds.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from autarep_hw.calibration.driver import CalibrationAbort, Driver, each_joint

FAST_RAD_S = 1.2
SLOW_RAD_S = 0.15
APPROACH_RAD = 0.25
STALL_RAD_S = 0.02
STALL_S = 0.15
HOMING_SHARE = 0.25
SPAN_TOLERANCE = 0.01


@dataclass(frozen=True)
class HomingResult:
    """Per joint: the raw angles at the stops [rad], the offset [rad] and direction found,
    and the measured span against the model's (relative error)."""

    raw_lower_rad: float
    raw_upper_rad: float
    encoder_offset_rad: float
    direction: int
    span_rad: float
    span_error: float

    @property
    def scale_suspect(self) -> bool:
        return abs(self.span_error) > SPAN_TOLERANCE


def home_joints(driver: Driver, joints: list[int],
                progress: Callable[[str, float], None] | None = None) -> dict[int, HomingResult]:
    return each_joint(driver, joints, home_joint, progress)


def home_joint(driver: Driver, j: int) -> HomingResult:
    robot = driver.robot
    lower, upper = float(robot.lower[j]), float(robot.upper[j])
    limit = HOMING_SHARE * float(robot.torque_limit[j]) / float(robot.drive.efficiency()[j])
    raw_lower = _into_stop(driver, j, lower, -1.0, limit)
    # now the lower stop is known: the upper one is expected a span further
    driver.offset[j] = raw_lower - driver.direction[j] * lower
    raw_upper = _into_stop(driver, j, upper, +1.0, limit)
    direction = 1 if raw_upper > raw_lower else -1
    span = abs(raw_upper - raw_lower)
    offset = 0.5 * (raw_lower + raw_upper) - direction * 0.5 * (lower + upper)
    driver.direction[j], driver.offset[j] = direction, offset
    driver.move_to(j, 0.0, FAST_RAD_S)
    return HomingResult(raw_lower, raw_upper, offset, direction, span,
                        span / (upper - lower) - 1.0)


def _into_stop(driver: Driver, j: int, stop: float, sign: float, torque_limit: float) -> float:
    """Drive joint j towards ``stop`` [rad] (``sign`` the way) until it stalls; the raw angle
    there [rad]. Aborts when no stall comes within a generous time."""
    name = driver.robot.joint_names[j]
    span = float(driver.robot.upper[j] - driver.robot.lower[j])
    deadline = driver.t + 2 * span / SLOW_RAD_S
    stalled_since: float | None = None
    while True:
        remaining = sign * (stop - float(driver.q()[j]))
        speed = FAST_RAD_S if remaining > APPROACH_RAD else SLOW_RAD_S
        driver.velocity(j, sign * speed, torque_limit)
        driver.period()
        slow = abs(float(driver.qd()[j])) < STALL_RAD_S
        pushing = abs(float(driver.tau[j] - driver.robot.gravity(driver.q())[j])) \
            >= 0.9 * torque_limit
        if slow and pushing:
            stalled_since = driver.t if stalled_since is None else stalled_since
            if driver.t - stalled_since >= STALL_S:
                return float(driver.state.q[j])
        else:
            stalled_since = None
        if driver.t > deadline:
            raise CalibrationAbort("tracking_error", f"homing joint '{name}': no stop found "
                                   f"within {2 * span / SLOW_RAD_S:.0f} s (is it free to move? "
                                   f"does it start near q = 0?)")
        if math.isnan(remaining):
            raise CalibrationAbort("nonfinite", f"homing joint '{name}': non-finite angle")
