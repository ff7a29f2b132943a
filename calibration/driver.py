"""The calibration routines' own loop on a backend that reports raw encoder angles.

Before calibration the host knows neither where a joint's zero is nor which way its encoder
counts. The driver keeps its current estimate of both (``direction``, ``offset``: joint angle
q = direction · (raw − offset)) — at the start the arm is assumed to rest near the model's home
pose q = 0 (the pose the simulated arm starts in; on a bench: put the arm there by hand), so
the offset starts as the first raw reading — and improves it as the steps find out more.

Every period the torque is the model's gravity at the estimated pose, a ``feedforward`` (zero
unless a step sets it), plus, per joint, one of:
a **hold** (PD with an integral, gains in acceleration units × the joint's inertia), a
**velocity** loop (PI, its output clamped at the step's torque limit), a **pulse** (a given
torque) or nothing. The whole command is clamped to the robot's torque limits. The loop aborts
(``CalibrationAbort``, outputs off) on a device fault, a non-finite reading, a joint faster
than ``max_speed_rad_s``, a stop request (Ctrl-C) or a lost link; in real time it paces
itself with the loop's ``PeriodClock``.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import TypeVar

import numpy as np

from autarep_hw.backend import Backend, JointState
from autarep_hw.errors import BackendError, BackendTimeoutError, ConfigError, LinkLostError
from autarep_hw.loop import PeriodClock, StopFlag
from autarep_hw.model import RobotModel
from autarep_hw.safety import SafetyStop

HOLD_HZ = 4.0            # bandwidth of the position hold [Hz]
HOLD_DAMPING = 1.0
HOLD_INTEGRAL_HZ = 0.5   # the hold's integral corner [Hz]: takes out the gravity model's error
VELOCITY_HZ = 8.0        # bandwidth of the velocity loop [Hz]
VELOCITY_INTEGRAL_HZ = 2.0


Result = TypeVar("Result")


def each_joint(driver: Driver, joints: list[int], routine: Callable[[Driver, int], Result],
               progress: Callable[[str, float], None] | None = None) -> dict[int, Result]:
    """``routine(driver, j)`` for each joint in order, reporting (joint name, fraction done)
    after each; the results by joint index."""
    results = {}
    for done, j in enumerate(joints):
        results[j] = routine(driver, j)
        if progress is not None:
            progress(driver.robot.joint_names[j], (done + 1) / len(joints))
    return results


def link_torque(robot: RobotModel, motor: np.ndarray, velocity: np.ndarray) -> np.ndarray:
    """The torque [N·m] the gears pass on to the links when the motors give ``motor`` [N·m]
    at joint velocities ``velocity`` [rad/s] (same shapes, (n,) or (N, n)): less the loss
    (1 − η)·|τ| against the motion, η the robot file's (the DC-servo drive's model)."""
    return motor - (1.0 - robot.drive.efficiency()) * np.abs(motor) * np.sign(velocity)


class CalibrationAbort(Exception):
    """The routine stopped with the outputs off; ``reason`` is a stop reason
    (autarep_hw.stop_reasons), e.g. "device_fault", "interrupted"."""

    def __init__(self, reason: str, message: str) -> None:
        super().__init__(message)
        self.reason = reason


@dataclass
class JointMode:
    """What one joint does this period: "hold" (at ``target`` [rad]), "velocity" (``speed``
    [rad/s], output within ± ``torque_limit`` [N·m]), "pulse" (``torque`` [N·m]) or "free"."""

    kind: str = "free"
    target: float = 0.0
    speed: float = 0.0
    torque: float = 0.0
    torque_limit: float = math.inf


class Driver:
    """One arm under calibration: ``period()`` runs one control period with the joints'
    modes and returns the new raw state; the estimates ``direction`` and ``offset`` [rad]
    (shape (n,)) map raw angles to joint angles."""

    def __init__(self, backend: Backend, robot: RobotModel, rate_hz: float, stop: StopFlag,
                 max_speed_rad_s: float = 2.0) -> None:
        if backend.calibration is not None:
            raise ConfigError(f"{backend.url}: calibrate a backend opened without a calibration "
                              "(it must see raw angles)")
        self.backend, self.robot, self.stop = backend, robot, stop
        self.dt = 1.0 / rate_hz
        self.max_speed_rad_s = max_speed_rad_s
        n = robot.nq
        self.modes = [JointMode() for _ in range(n)]
        self.direction = np.ones(n)
        self.state = backend.read()
        self.offset = self.state.q.copy()
        self.inertia = np.diag(robot.mass_matrix(np.zeros(n))).copy()
        self.integral = np.zeros(n)
        self.tau = np.zeros(n)           # the command of the last period [N·m]
        self.feedforward = np.zeros(n)   # added to every period's torque [N·m]
        self.t = 0.0                     # time since the driver started [s], on the samples
        self._t0 = self.state.t
        self._clock: PeriodClock | None = None
        self._slot = 0

    # -- estimates ------------------------------------------------------------------------------
    def q(self, state: JointState | None = None) -> np.ndarray:
        """Joint angles [rad] of ``state`` (default: the last) by the current estimates."""
        s = self.state if state is None else state
        return self.direction * (s.q - self.offset)

    def qd(self) -> np.ndarray:
        """Joint velocities [rad/s] of the last state."""
        return self.direction * self.state.qd

    # -- the loop -------------------------------------------------------------------------------
    def start(self) -> None:
        """Enable, every joint floating on the gravity model (a hold needs the encoder's
        direction: with the wrong one it pushes away)."""
        self._check_status(self.backend.read())
        self.backend.enable()
        self.state = self.backend.read()
        self.modes = [JointMode() for _ in self.modes]
        self._clock = None if self.backend.lockstep else PeriodClock(self.dt, 0.5, keep=1)

    def finish(self) -> None:
        """Outputs off (never raises)."""
        with contextlib.suppress(BackendError):
            self.backend.disable()

    def period(self) -> JointState:
        """One period with the present modes; raises CalibrationAbort."""
        requested = self.stop.pending()
        if requested is not None:
            raise CalibrationAbort(*requested)
        try:
            if self._clock is not None:
                self._slot = self._clock.wait(self._slot) + 1
            self.tau = self._torque()
            self.backend.write(self.tau)
            state = self.backend.read()
        except SafetyStop as stop:
            raise CalibrationAbort(stop.reason, str(stop)) from None
        except (LinkLostError, BackendTimeoutError) as exc:
            raise CalibrationAbort("link_lost", str(exc)) from None
        except BackendError as exc:
            raise CalibrationAbort("device_fault", f"{type(exc).__name__}: {exc}") from None
        self._check_status(state)
        self.state = state
        self.t = state.t - self._t0
        return state

    def run(self, seconds: float) -> None:
        for _ in range(max(1, round(seconds / self.dt))):
            self.period()

    def _check_status(self, state: JointState) -> None:
        if state.status.faults:
            raise CalibrationAbort("device_fault", f"{self.backend.url}: device fault "
                                   f"{', '.join(state.status.faults)} {state.status.message}")
        if not (np.all(np.isfinite(state.q)) and np.all(np.isfinite(state.qd))):
            raise CalibrationAbort("nonfinite", f"{self.backend.url}: non-finite reading")
        fast = np.abs(state.qd) > self.max_speed_rad_s
        if fast.any():
            j = int(np.argmax(fast))
            raise CalibrationAbort("velocity_limit", f"joint '{self.robot.joint_names[j]}' at "
                                   f"{state.qd[j]:+.2f} rad/s, beyond the routine's "
                                   f"{self.max_speed_rad_s:g} rad/s")

    def _torque(self) -> np.ndarray:
        q, qd, dt = self.q(), self.qd(), self.dt
        tau = self.robot.gravity(q) + self.feedforward
        for j, mode in enumerate(self.modes):
            m = self.inertia[j]
            if mode.kind == "hold":
                w = 2 * math.pi * HOLD_HZ
                error = mode.target - q[j]
                self.integral[j] += error * dt
                tau[j] += m * (w * w * (error + 2 * math.pi * HOLD_INTEGRAL_HZ * self.integral[j])
                               - 2 * HOLD_DAMPING * w * qd[j])
            elif mode.kind == "velocity":
                w = 2 * math.pi * VELOCITY_HZ
                error = mode.speed - qd[j]
                u = m * w * (error + 2 * math.pi * VELOCITY_INTEGRAL_HZ * self.integral[j])
                if abs(u) < mode.torque_limit:         # anti-windup: integrate while unsaturated
                    self.integral[j] += error * dt
                tau[j] += min(max(u, -mode.torque_limit), mode.torque_limit)
            elif mode.kind == "pulse":
                tau[j] += mode.torque
        limit = self.robot.torque_limit
        return np.minimum(np.maximum(tau, -limit), limit)

    # -- modes ----------------------------------------------------------------------------------
    def hold(self, j: int, target: float | None = None) -> None:
        """Hold joint j at ``target`` [rad] (default: where it is), keeping its integral when
        it was already holding."""
        was_holding = self.modes[j].kind == "hold"
        self.modes[j] = JointMode("hold", target=float(self.q()[j] if target is None
                                                      else target))
        if not was_holding:
            self.integral[j] = 0.0

    def velocity(self, j: int, speed: float, torque_limit: float) -> None:
        if self.modes[j].kind != "velocity":
            self.integral[j] = 0.0
        self.modes[j] = JointMode("velocity", speed=speed, torque_limit=torque_limit)

    def pulse(self, j: int, torque: float) -> None:
        self.modes[j] = JointMode("pulse", torque=torque)

    def move_to(self, j: int, target: float, speed: float, settle_s: float = 0.3) -> None:
        """A velocity-limited move of joint j to ``target`` [rad] (trapezoid at ``speed``
        [rad/s], 2 rad/s² each way), then ``settle_s`` of hold there."""
        start = float(self.q()[j])
        distance = target - start
        accel = 2.0
        ramp_s = speed / accel
        cruise_s = max(abs(distance) - speed * ramp_s, 0.0) / speed
        if cruise_s == 0.0:
            ramp_s = math.sqrt(abs(distance) / accel)
        total = 2 * ramp_s + cruise_s
        sign = math.copysign(1.0, distance)
        t0 = self.t
        self.hold(j, start)            # its integral starts afresh after another mode's
        mode = self.modes[j]
        while self.t - t0 < total:
            s = self.t - t0
            if s < ramp_s:
                travelled = 0.5 * accel * s * s
            elif s < ramp_s + cruise_s:
                travelled = 0.5 * accel * ramp_s**2 + speed * (s - ramp_s)
            else:
                r = total - s
                travelled = abs(distance) - 0.5 * accel * r * r
            mode.target = start + sign * min(travelled, abs(distance))
            self.period()
        mode.target = target
        self.run(settle_s)
