"""The "true" arm of the simulation: the robot model changed by the ``[plant]`` table.

    M_p(q) q̈ + C_p(q, q̇) q̇ + g_p(q) = sat(τ) + τ_dist(t) − f(q̇) + τ_stop(q, q̇)

- M_p, C_p, g_p: the model with link masses/inertias × ``mass_scale`` (armature unchanged).
- sat: each joint's torque limit. f(q̇) = coulomb·tanh(q̇ / 0.02 rad/s) + viscous·q̇ (Coulomb
  friction smoothed over ±0.02 rad/s so the 1 kHz midpoint step stays stable at zero speed).
- τ_stop: mechanical stops at the joint limits, a one-sided spring-damper whose stiffness is set
  per joint from its inertia at q0 for a 40 Hz contact mode (ζ = 0.7), so the stop is stiff but
  resolved by the integrator at 1 kHz.
- Backlash (``[plant] backlash_rad``, per joint; default the robot file's ``backlash_rad``, 0 =
  none, as in the built-in file): a dead zone between the motor and the link. After the torque
  reverses, the rotor (its armature, joint side)
  travels the gap under its own torque and nothing reaches the link until it meets the other
  flank (a plastic impact). The rotor's inertia stays lumped with the link meanwhile (a few ms).
  The encoder sits on the motor shaft: it reads q + the rotor's place in the gap.
- The gripper (``autarep_hw.sim_backend.gripper``): its own motor, position loop and object contact.
- Integration: one explicit midpoint (RK2) step on Pinocchio's ABA per control period, τ and
  τ_dist held (zero-order hold, like a PWM amplifier updated once per period). Measured on the
  frictionless arm at 1 kHz: relative energy drift 8e-8 over a 0.5 s fall at up to 7 rad/s and
  1e-11 over 5 s of free motion (RK4 gives 1e-12 at twice the cost; the target is 1e-3; see
  tests/test_sim_backend.py). The stop (ωΔt = 0.25) and the smoothed Coulomb term
  (λΔt ≤ 0.7 on the built-in arm) sit well inside the method's stability region.

The lumped disturbance the nominal model sees, d_true = M(q)q̈ + C(q,q̇)q̇ + g(q) − sat(τ) with the
true q̈ at the start of the period, is kept so observers can be scored.
"""

from __future__ import annotations

import collections
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pinocchio as pin

from autarep_hw import joint_loops, schema
from autarep_hw.model import RobotModel
from autarep_hw.sim_backend.disturbance import Disturbance, total
from autarep_hw.sim_backend.gripper import GRIPPER_KEYS, Gripper, GripperParams
from autarep_hw.sim_backend.scene import Scene, SceneObject, parse_objects

STOP_FREQUENCY_HZ = 40.0
STOP_DAMPING_RATIO = 0.7

PLANT_KEYS = ("mass_scale", "coulomb_nm", "viscous_nm_s", "encoder_counts_per_rev",
              "encoder_offset_rad", "direction", "q0", "seed", "noise_rad", "delay_s",
              "drive", "no_load_speed_rad_s", "gear_efficiency", "backlash_rad",
              "object", *GRIPPER_KEYS)
DRIVES = ("ideal", "dc_servo")


@dataclass(frozen=True)
class PlantParams:
    """How the simulated arm differs from the model. Arrays have shape (n,).

    Defaults: nominal masses (scale 1), the robot file's nominal friction and encoder counts,
    zero encoder offset, direction +1, q0 = 0 (home), seed 0, no measurement noise.
    ``encoder_counts_per_rev = 0`` means an ideal (unquantised) encoder.
    """

    mass_scale: np.ndarray
    coulomb_nm: np.ndarray
    viscous_nm_s: np.ndarray
    encoder_counts_per_rev: np.ndarray
    encoder_offset_rad: np.ndarray
    direction: np.ndarray
    q0: np.ndarray
    seed: int
    noise_rad: np.ndarray
    delay_s: float = 0.0          # a command takes effect this long after it is written [s]
    # "ideal": a torque source clamped at the torque limit; "dc_servo": the limit is the
    # current limit, the torque available in the direction of motion falls linearly to zero at
    # the no-load speed, and the gear loses (1 − η) of the transmitted torque as friction
    drive: str = "ideal"
    no_load_speed_rad_s: np.ndarray | None = None     # at the joint [rad/s]
    gear_efficiency: np.ndarray | None = None
    backlash_rad: np.ndarray | None = None        # the gear's play at the joint [rad]; None: 0
    gripper: GripperParams = field(default_factory=GripperParams)
    objects: tuple[SceneObject, ...] = ()     # [[plant.object]]: what the arm can pick up

    @classmethod
    def from_dict(cls, table: Mapping[str, Any], robot: RobotModel,
                  where: str = "[plant]") -> PlantParams:
        table = schema.as_table(table, where)
        schema.check_keys(table, PLANT_KEYS, where)
        n = robot.nq

        def get(key: str, default: Any, **kw: Any) -> np.ndarray:
            return schema.per_joint(table.get(key, default), key, where, n, **kw)

        cpr = table.get("encoder_counts_per_rev", [int(c) for c in
                                                   robot.drive.encoder_counts_per_rev])
        cpr_list = cpr if isinstance(cpr, list) else [cpr] * n
        counts = np.array([schema.integer(c, "encoder_counts_per_rev", where, minimum=0)
                           for c in cpr_list])
        if counts.shape != (n,):
            raise schema.ConfigError(f"{where}: key 'encoder_counts_per_rev' needs {n} values")
        direction = get("direction", 1.0)
        if not np.all(np.isin(direction, (-1.0, 1.0))):
            raise schema.ConfigError(f"{where}: key 'direction' must be +1 or -1 per joint")
        q0 = get("q0", 0.0)
        outside = np.flatnonzero((q0 < robot.lower) | (q0 > robot.upper))
        if outside.size:
            j = outside[0]
            raise schema.ConfigError(f"{where}: key 'q0': {robot.joint_names[j]} = {q0[j]} rad "
                                     f"is outside [{robot.lower[j]}, {robot.upper[j]}]")
        return cls(
            mass_scale=get("mass_scale", 1.0, positive=True),
            coulomb_nm=get("coulomb_nm", list(robot.drive.coulomb_nm), minimum=0.0),
            viscous_nm_s=get("viscous_nm_s", list(robot.drive.viscous_nm_s), minimum=0.0),
            encoder_counts_per_rev=counts,
            encoder_offset_rad=get("encoder_offset_rad", 0.0),
            direction=direction,
            q0=q0,
            seed=schema.integer(table.get("seed", 0), "seed", where, minimum=0),
            noise_rad=get("noise_rad", 0.0, minimum=0.0),
            delay_s=schema.number(table.get("delay_s", 0.0), "delay_s", where, minimum=0.0),
            backlash_rad=get("backlash_rad", 0.0 if robot.drive.backlash_rad is None
                             else list(robot.drive.backlash_rad), minimum=0.0),
            gripper=GripperParams.from_plant(table, where),
            objects=_objects(table, robot, where),
            **_drive(table, robot, where),
        )


def _objects(table: Mapping[str, Any], robot: RobotModel, where: str
             ) -> tuple[SceneObject, ...]:
    """[[plant.object]]: objects need the robot's tool frame and a gripper without its own
    fixed object (gripper_object_width_m)."""
    objects = parse_objects(table.get("object"), GripperParams().max_opening_m, where)
    if objects and robot.tool_frame is None:
        raise schema.ConfigError(f"{where}: [[plant.object]] needs a robot with a tool frame "
                                 "(a DH file's last link; a URDF link named 'tool')")
    if objects and table.get("gripper_object_width_m", 0.0):
        raise schema.ConfigError(f"{where}: [[plant.object]] and gripper_object_width_m: give "
                                 "one (the objects say what is between the fingers where)")
    return objects


def _drive(table: Mapping[str, Any], robot: RobotModel, where: str) -> dict[str, Any]:
    """[plant] drive, no_load_speed_rad_s and gear_efficiency (defaults: the robot file's).
    The drive is "dc_servo" where the robot file gives every joint's no-load speed (the
    built-in one does), else "ideal"."""
    d = robot.drive
    described = d.no_load_speed_rad_s is not None and bool(np.all(np.isfinite(
        d.no_load_speed_rad_s)))
    drive = schema.choice(table.get("drive", "dc_servo" if described else "ideal"), "drive",
                          where, DRIVES)
    speed = table.get("no_load_speed_rad_s",
                      None if d.no_load_speed_rad_s is None else list(d.no_load_speed_rad_s))
    efficiency = table.get("gear_efficiency",
                           None if d.gear_efficiency is None else list(d.gear_efficiency))
    if drive == "ideal":
        return {"drive": drive}
    if speed is None or np.any(np.isinf(np.asarray(speed, dtype=float))):
        raise schema.ConfigError(f"{where}: drive = \"dc_servo\" needs each joint's no-load "
                                 "speed: key 'no_load_speed_rad_s', or gear_ratio and "
                                 "motor_no_load_speed_rad_s in the robot file")
    n = robot.nq
    eta = schema.per_joint(1.0 if efficiency is None else efficiency, "gear_efficiency", where,
                           n, positive=True)
    if np.any(eta > 1.0):
        raise schema.ConfigError(f"{where}: key 'gear_efficiency' must be in (0, 1]")
    return {"drive": drive,
            "no_load_speed_rad_s": schema.per_joint(speed, "no_load_speed_rad_s", where, n,
                                                    positive=True),
            "gear_efficiency": eta}


class AppliedTorqueMean:
    """The mean of the torque an arm's drives gave [N·m], shape (n,), between two samples, as
    a device reports it from its motor currents: ``add`` after each stretch the plant advanced,
    ``take`` at a sample (it starts the next interval)."""

    def __init__(self, n: int) -> None:
        self._integral = np.zeros(n)        # ∫τ dt [N·m·s] since the last sample
        self._interval_s = 0.0

    def add(self, plant: ArmPlant, dt: float) -> None:
        """The plant just advanced dt [s] with ``plant.tau_applied``."""
        self._integral += plant.tau_applied * dt
        self._interval_s += dt

    def take(self, plant: ArmPlant) -> np.ndarray:
        """The mean since the last ``take`` (the last stretch's torque where no time passed)."""
        mean = (self._integral / self._interval_s if self._interval_s > 0
                else plant.tau_applied.copy())
        self._integral = np.zeros_like(self._integral)
        self._interval_s = 0.0
        return mean


class ArmPlant:
    """State (q [rad], v [rad/s], t [s]) of the true arm and its midpoint step.

    At n = 5 each NumPy call costs a fifth to a half of Pinocchio's ABA, so the step is written
    with as few calls as it needs, and the per-joint drive, gear, friction and stop torques are
    compiled loops (``autarep_hw.joint_loops``) into arrays made once.
    """

    def __init__(self, robot: RobotModel, params: PlantParams,
                 disturbances: list[Disturbance]) -> None:
        self.nominal = robot.clone()
        self.true = robot.with_mass_scale(params.mass_scale)
        self.params = params
        self.disturbances = disturbances
        self.inject = True              # False: the [[disturbance]] entries are switched off
        self.rng = np.random.default_rng(params.seed)
        self.n = n = robot.nq
        self.q = params.q0.astype(float).copy()     # [rad]
        self.v = np.zeros(n)                         # [rad/s]
        self.t = 0.0
        self.torque_limit = robot.torque_limit.copy()
        self.d_true = np.zeros(n)
        self.tau_applied = np.zeros(n)
        self.delay_s = params.delay_s
        self._dc_servo = params.drive == "dc_servo"
        # the ideal drive is the DC-servo envelope at an infinite no-load speed: ± the limit
        self._no_load = (params.no_load_speed_rad_s.astype(float) if self._dc_servo
                         and params.no_load_speed_rad_s is not None else np.full(n, math.inf))
        self._losses = (None if not self._dc_servo or params.gear_efficiency is None
                        else 1.0 - params.gear_efficiency)
        # commands written but not yet in effect: (time they take effect [s], torque [N·m])
        self._pending: collections.deque[tuple[float, np.ndarray]] = collections.deque()
        m_diag = np.diag(self.true.mass_matrix(params.q0))
        omega = 2 * math.pi * STOP_FREQUENCY_HZ
        # per joint (rows): Coulomb [N·m], viscous [N·m·s/rad], the stops' lower and upper
        # angle [rad], stiffness [N·m/rad] and damping [N·m·s/rad] (joint_loops.joint_torque)
        self._joints = np.ascontiguousarray(np.column_stack((
            params.coulomb_nm, params.viscous_nm_s, self.true.lower, self.true.upper,
            m_diag * omega**2, 2 * STOP_DAMPING_RATIO * m_diag * omega)), dtype=float)
        self._joint_in = np.zeros(n)       # the torque into ABA [N·m] (joint_torque's output)
        self._model, self._data = self.true.pin_model, self.true.data
        self.scene: Scene | None = None
        if params.objects:             # a payload changes the plant's model: its own copy
            self._model = self._model.copy()
            self._data = self._model.createData()
            assert self.true.tool_frame is not None
            self.scene = Scene(params.objects, self._model, self._data, self.true.tool_frame)
        cpr = params.encoder_counts_per_rev.astype(float)
        self._counts_per_rad = cpr / (2 * math.pi)
        self._rad_per_count = np.where(cpr > 0, 2 * math.pi / np.maximum(cpr, 1.0), 0.0)
        self._noisy = bool(np.any(params.noise_rad > 0))
        self._no_noise = np.zeros(n)
        self.gripper = Gripper(params.gripper)
        self._gripper_powered = True
        # backlash: the rotor's place in the gap (relative to the link) [rad] and its rate
        self._play = (None if params.backlash_rad is None or not np.any(params.backlash_rad > 0)
                      else 0.5 * params.backlash_rad)
        self.gap = np.zeros(n)
        self._gap_rate = np.zeros(n)
        self._rotor_inertia = np.maximum(self.true.pin_model.armature.copy(), 1e-6)

    def _accel(self, q: np.ndarray, v: np.ndarray, tau_in: np.ndarray) -> np.ndarray:
        """q̈ [rad/s²] at (q, v) under input torque tau_in [N·m] plus friction and stops."""
        joint_loops.joint_torque(q, v, tau_in, self._joints, self._joint_in)
        return pin.aba(self._model, self._data, q, v, self._joint_in)

    def step(self, tau: np.ndarray, dt: float, gripper_powered: bool = True) -> None:
        """Write tau [N·m] (saturated here) and advance the state by dt [s] (the gripper's
        drive on, unless ``gripper_powered`` is False: the outputs are off). Without a delay tau
        acts over the whole step; with ``delay_s`` it takes effect delay_s after now, and until
        then the torque written before it acts (the step is split where a command takes
        effect), as a sample-to-torque delay on the bench would."""
        self._gripper_powered = gripper_powered
        tau_sat = np.empty(self.n)          # kept (tau_applied, the pending commands): a new one
        joint_loops.drive_clamp(np.ascontiguousarray(tau, dtype=float), self.v,
                                self.torque_limit, self._no_load, tau_sat)
        if self.delay_s == 0.0:
            self._hold_for(tau_sat, dt)
            return
        self._pending.append((self.t + self.delay_s, tau_sat))
        end = self.t + dt
        while True:
            while self._pending and self._pending[0][0] <= self.t + 1e-12:
                self.tau_applied = self._pending.popleft()[1]
            until = min(self._pending[0][0], end) if self._pending else end
            if until - self.t > 1e-12:
                self._hold_for(self.tau_applied, until - self.t)
            if until >= end - 1e-12:
                self.t = end
                return

    def envelope(self) -> tuple[np.ndarray, np.ndarray]:
        """The drive's torque range (low, high) [N·m], each shape (n,), at the present speed
        (``joint_loops.drive_envelope``; the ideal drive: ± the torque limit)."""
        low, high = np.empty(self.n), np.empty(self.n)
        joint_loops.drive_envelope(self.v, self.torque_limit, self._no_load, low, high)
        return low, high

    def _motor_torque(self, tau: np.ndarray, v: np.ndarray) -> np.ndarray:
        """What the gear passes on [N·m] of the saturated torque tau at v [rad/s]."""
        if self._losses is None:
            return tau
        motor = np.empty(self.n)
        joint_loops.gear_output(tau, v, self._losses, motor)
        return motor

    def _hold_for(self, tau_sat: np.ndarray, dt: float) -> None:
        """Hold the saturated torque tau_sat [N·m] and the disturbance for dt [s]: one midpoint
        step."""
        motor = self._motor_torque(tau_sat, self.v)
        if self._play is not None:
            motor = self._through_backlash(motor, dt)
        tau_in = motor + total(self.disturbances, self.t, self.rng, self.n) \
            if self.disturbances and self.inject else motor
        q, v = self.q, self.v
        if self.scene is not None:
            self.gripper.object_width_m = self.scene.width_between_fingers(q)
        a1 = self._accel(q, v, tau_in)
        self.d_true = self.nominal.inverse_dynamics(q, v, a1) - tau_sat
        self.tau_applied = tau_sat
        # new arrays each step: the state's arrays are handed out (true_state, the measurement)
        n = self.n
        q_mid, v_mid, q_end, v_end = np.empty(n), np.empty(n), np.empty(n), np.empty(n)
        joint_loops.advance(q, v, v, a1, 0.5 * dt, q_mid, v_mid)
        a_mid = self._accel(q_mid, v_mid, tau_in)
        joint_loops.advance(q, v, v_mid, a_mid, dt, q_end, v_end)
        self.q, self.v = q_end, v_end
        self.gripper.step(dt, self._gripper_powered)
        if self.scene is not None:
            self.scene.after_step(q_end, self.gripper.contact_force(), self.gripper.opening_m,
                                  self.t + dt)
        self.t += dt

    def _through_backlash(self, motor: np.ndarray, dt: float) -> np.ndarray:
        """The torque [N·m], shape (n,), that reaches the links when the motors give ``motor``
        for dt [s]: all of it where the rotor presses on the flank its torque points to,
        nothing where it is crossing the gap (advanced here, semi-implicit Euler)."""
        assert self._play is not None
        play = self._play
        engaged = ((self.gap >= play) & (motor > 0)) | ((self.gap <= -play) & (motor < 0))
        free = ~engaged & (play > 0)
        self._gap_rate = np.where(free, self._gap_rate + dt * motor / self._rotor_inertia, 0.0)
        gap = self.gap + dt * self._gap_rate
        hit = free & (np.abs(gap) >= play)
        self.gap = np.clip(gap, -play, play)
        self._gap_rate[hit] = 0.0
        return np.where(free, 0.0, motor)

    def hold(self, dt: float) -> None:
        """Brakes engaged for dt [s]: every joint held still where it is; time passes."""
        self.v = np.zeros(self.n)
        self.tau_applied = np.zeros(self.n)
        self.gripper.step(dt, powered=False)
        self.t += dt

    def encoder_angle(self) -> np.ndarray:
        """Raw encoder angle [rad] = direction·(q + the rotor's place in the backlash gap) + offset,
        quantised and with noise (the encoder is on the motor shaft)."""
        p = self.params
        shaft = self.q if self._play is None else self.q + self.gap
        noise = (p.noise_rad * self.rng.standard_normal(self.n) if self._noisy
                 else self._no_noise)
        out = np.empty(self.n)
        joint_loops.encoder_reading(shaft, p.direction, p.encoder_offset_rad, noise,
                                    self._counts_per_rad, self._rad_per_count, out)
        return out

    def energy(self) -> float:
        """Total mechanical energy T + U [J] of the true arm."""
        return self.true.kinetic_energy(self.q, self.v) + self.true.potential_energy(self.q)


def plant_tables(robot: RobotModel, plant: Mapping[str, Any] | None, disturbance: Any,
                 where: str) -> tuple[PlantParams, list[Disturbance]]:
    """A ``[plant]`` table and a ``[[disturbance]]`` list, validated (errors name ``where``);
    what an experiment file's loader calls (``autarep_hw.backend.check_sim_tables``)."""
    params = PlantParams.from_dict(plant or {}, robot, f"{where}: [plant]")
    if not isinstance(disturbance or [], list):
        raise schema.ConfigError(f"{where}: [[disturbance]] must be an array of tables")
    entries = [Disturbance.from_dict(d, robot.joint_names, f"{where}: [[disturbance]] #{i + 1}")
               for i, d in enumerate(disturbance or [])]
    return params, entries


def build_plant(robot: RobotModel, plant: Mapping[str, Any] | None,
                disturbance: Any, where: str) -> ArmPlant:
    """The true arm from a ``[plant]`` table and a ``[[disturbance]]`` list (validated here;
    errors name ``where``)."""
    return ArmPlant(robot, *plant_tables(robot, plant, disturbance, where))
