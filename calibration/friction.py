"""Step "friction": Coulomb and viscous friction per joint from constant-velocity passes.

Joint by joint (the others hold at q = 0), passes both ways at each of SPEEDS_RAD_S over the
same window of positions (WINDOW_RAD wide, centred in the joint's range). Over a pass at
constant speed v the applied torque is gravity + friction (no acceleration; a joint moving alone
has no Coriolis torque of its own), so with τ̄₊, τ̄₋ the mean torques over the window going up
and down — the same positions, the same gravity, whatever the gravity model's error —

    (τ̄₊ − τ̄₋) / 2 = F_c + F_v · v

and F_c, F_v are the least-squares line through the speeds, with its residual RMS. The torque
is the link's: the applied (motor-side) torque less what the gear loses, (1 − η)·|τ| against
the motion with the robot file's efficiency η (1 where it gives none). Without that the
DC-servo arm's loss on the gravity torque, which does not cancel between the two directions,
took the shoulder's and the elbow's Coulomb to 1.5 and 1.7 × the truth.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from autarep_hw.calibration.driver import Driver, each_joint, link_torque

SPEEDS_RAD_S = (0.3, 0.6, 1.0)
WINDOW_RAD = 0.5
RUN_UP_RAD = 0.15         # beyond each end of the window: the speed settles there
FRICTION_SHARE = 0.6      # the velocity loop's torque limit, share of the joint's limit


@dataclass(frozen=True)
class FrictionResult:
    """Per joint: Coulomb [N·m], viscous [N·m·s/rad], the fit's residual RMS [N·m], and the
    half-differences per speed."""

    coulomb_nm: float
    viscous_nm_s: float
    residual_nm: float
    samples: int
    speeds_rad_s: tuple[float, ...]
    half_difference_nm: tuple[float, ...]


def measure_friction(driver: Driver, joints: list[int],
                     progress: Callable[[str, float], None] | None = None
                     ) -> dict[int, FrictionResult]:
    return each_joint(driver, joints, friction_of, progress)


def friction_of(driver: Driver, j: int) -> FrictionResult:
    robot = driver.robot
    centre = 0.5 * float(robot.lower[j] + robot.upper[j])
    low, high = centre - WINDOW_RAD / 2, centre + WINDOW_RAD / 2
    limit = FRICTION_SHARE * float(robot.torque_limit[j])
    halves, samples = [], 0
    driver.move_to(j, low - RUN_UP_RAD, 1.0)
    for speed in SPEEDS_RAD_S:
        up, n_up = _pass(driver, j, speed, low, high, limit)
        down, n_down = _pass(driver, j, -speed, low, high, limit)
        halves.append(0.5 * (up - down))
        samples += n_up + n_down
    driver.move_to(j, 0.0, 1.0)
    speeds = np.array(SPEEDS_RAD_S)
    design = np.column_stack([np.ones_like(speeds), speeds])
    (coulomb, viscous), *_ = np.linalg.lstsq(design, np.array(halves), rcond=None)
    residual = float(np.sqrt(np.mean((design @ [coulomb, viscous] - halves) ** 2)))
    return FrictionResult(float(coulomb), float(viscous), residual, samples,
                          SPEEDS_RAD_S, tuple(float(h) for h in halves))


def _pass(driver: Driver, j: int, speed: float, low: float, high: float,
          torque_limit: float) -> tuple[float, int]:
    """Run joint j at ``speed`` through [low, high] [rad] from the run-up beyond one end to
    the run-up beyond the other; the mean torque [N·m] the gear passes on to the link over the
    window and the samples in it."""
    end = high + RUN_UP_RAD if speed > 0 else low - RUN_UP_RAD
    torques = []
    driver.velocity(j, speed, torque_limit)
    while (end - float(driver.q()[j])) * speed > 0:
        driver.period()
        q = float(driver.q()[j])
        applied = driver.state.tau_applied
        if low <= q <= high:
            motor = driver.tau if applied is None else applied
            torques.append(float(link_torque(driver.robot, motor, np.full_like(motor, speed))[j]))
    driver.hold(j)
    driver.run(0.2)
    return float(np.mean(torques)), len(torques)
