"""``open_backend("sim", …)``: the simulated arm behind the Backend interface, in lockstep.

Each ``write(tau)`` holds tau for one control period (1/rate_hz) and advances the plant;
``read()`` returns the measurement of the current period, sampled at t = periods advanced × period
(the same number as the loop's period count, not a sum of periods): the quantised encoder angle
(raw angle = direction·q + encoder_offset_rad, as a board would report before calibration) and
the velocity from ``autarep_hw.velocity`` — the same estimator a hardware backend uses.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from autarep_hw import schema
from autarep_hw.backend import Backend, JointState, Status
from autarep_hw.model import RobotModel, load_robot
from autarep_hw.sim_backend.plant import build_plant
from autarep_hw.velocity import DEFAULT_CUTOFF_HZ, VelocityEstimator

# the simulated arm has no faults: one (immutable) Status per enable state, shared by readings
STATUS = {True: Status(enabled=True), False: Status(enabled=False)}


class SimBackend(Backend):
    """Options: ``rate_hz`` (1000), ``plant`` ({…} as [plant]), ``disturbance`` ([{…}] as
    [[disturbance]]), ``robot`` ("autarep", a path, or a RobotModel), ``velocity_cutoff_hz``."""

    def __init__(self, address: str = "", *, rate_hz: float = 1000.0,
                 plant: Mapping[str, Any] | None = None,
                 disturbance: list[Mapping[str, Any]] | None = None,
                 robot: RobotModel | str = "autarep",
                 velocity_cutoff_hz: float = DEFAULT_CUTOFF_HZ) -> None:
        if address:
            raise schema.ConfigError(f"backend URL 'sim:{address}': the sim backend takes no "
                                     "address (use options)")
        rate_hz = schema.number(rate_hz, "rate_hz", "sim backend", positive=True)
        model = robot if isinstance(robot, RobotModel) else load_robot(robot)
        super().__init__("sim", model.joint_names, model.torque_limit, rate_hz)
        self.plant = build_plant(model, plant, disturbance, "sim backend")
        self.dt = 1.0 / rate_hz
        self.steps = 0                  # periods advanced; the sample time is steps·dt
        self._velocity = VelocityEstimator(model.nq, rate_hz,
                                           schema.number(velocity_cutoff_hz, "velocity_cutoff_hz",
                                                         "sim backend", positive=True))
        self._measure()

    def _measure(self) -> None:
        self._q_meas = self.plant.encoder_angle()
        self._qd_meas = self._velocity.update(self._q_meas)

    def _enable(self) -> None:
        pass

    def _disable(self) -> None:
        pass

    def _read(self) -> JointState:
        # a DC-servo drive's amplifier measures its current: the torque it really gave (within
        # the speed envelope) comes back as tau_applied, as the serial bridge's does
        applied = self.plant.tau_applied.copy() if self.plant.params.drive == "dc_servo" \
            and self.steps > 0 else None
        gripper = self.plant.gripper
        return JointState(self.steps * self.dt, self._q_meas.copy(), self._qd_meas.copy(),
                          STATUS[self._enabled], applied, gripper.opening_m, gripper.force_n)

    def _write(self, tau: np.ndarray) -> None:
        self.plant.step(tau, self.dt)
        self.steps += 1
        self._measure()

    def _set_gripper(self, opening: float, force_n: float | None) -> None:
        self.plant.gripper.command(opening)
        if force_n is not None:
            self.plant.gripper.set_force(force_n)

    def _close(self) -> None:
        pass

    def set_disturbance_injection(self, on: bool) -> bool:
        self.plant.inject = on
        return True

    def true_state(self) -> JointState:
        """The plant's true state (no encoder, no estimator): q [rad], qd [rad/s], t [s]."""
        return JointState(self.plant.t, self.plant.q.copy(), self.plant.v.copy(),
                          STATUS[self._enabled])

    def energy(self) -> float:
        """The true arm's mechanical energy T + U [J] (for conservation checks)."""
        return self.plant.energy()

    def true_disturbance(self) -> np.ndarray:
        """d_true [N·m] of the period just applied (see sim_backend.plant)."""
        return self.plant.d_true.copy()

    def objects(self) -> list[dict[str, Any]] | None:
        scene = self.plant.scene
        return None if scene is None else scene.report()
