"""Step "direction": which way each joint's encoder counts.

Joint by joint (the most gravity-loaded first, while the others hold or float), a torque pulse
pattern +A for T, −A for 2T, +A for T (no net impulse: the joint ends near where it began) on
top of the model's gravity; the encoder's sign is the sign of the raw angle's change over the
first +A phase. A = PULSE_SHARE × the torque limit, large against friction and the gravity
model's error (on the built-in arm at least 2.5× the nominal Coulomb friction and 7× a 10 %
gravity error). Once a joint's direction is known it is held (the hold needs it).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from autarep_hw.calibration.driver import Driver, each_joint

PULSE_SHARE = 0.15
PULSE_S = 0.04


@dataclass(frozen=True)
class DirectionResult:
    """Per joint: the sign (+1, −1) and the raw motion over the first phase [rad]."""

    direction: int
    raw_motion_rad: float


def find_directions(driver: Driver, joints: list[int],
                    progress: Callable[[str, float], None] | None = None
                    ) -> dict[int, DirectionResult]:
    """Find the encoder direction of each joint in ``joints`` (indices); the others keep the
    driver's present estimate."""
    robot = driver.robot
    gravity = np.abs(robot.gravity(np.zeros(robot.nq)))
    order = sorted(joints, key=lambda j: -gravity[j])
    for j in order:
        driver.modes[j].kind = "free"
    return each_joint(driver, order, direction_of, progress)


def direction_of(driver: Driver, j: int) -> DirectionResult:
    """The pulse pattern on joint j (the others as they are), then hold it."""
    amplitude = PULSE_SHARE * float(driver.robot.torque_limit[j])
    start = float(driver.state.q[j])
    driver.pulse(j, amplitude)
    driver.run(PULSE_S)
    moved = float(driver.state.q[j]) - start
    driver.pulse(j, -amplitude)
    driver.run(2 * PULSE_S)
    driver.pulse(j, amplitude)
    driver.run(PULSE_S)
    direction = 1 if moved > 0 else -1
    driver.direction[j] = direction
    driver.hold(j)
    driver.run(0.1)
    return DirectionResult(direction, moved)
