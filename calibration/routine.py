"""``calibrate(backend, robot, steps=…)``: the steps in order on one arm, with the outputs off
at the end and on any abort; the result the CLI prints and writes."""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from autarep_hw.backend import Backend
from autarep_hw.calibration.collision import CollisionEnvelope, measure_collision_envelope
from autarep_hw.calibration.direction import DirectionResult, find_directions
from autarep_hw.calibration.driver import CalibrationAbort, Driver
from autarep_hw.calibration.dynamics import (
    DynamicsResult,
    exciting_motions,
    identify,
    record_motions,
)
from autarep_hw.calibration.friction import FrictionResult, measure_friction
from autarep_hw.calibration.homing import HomingResult, home_joints
from autarep_hw.calibration_file import FRICTION_KEYS, Calibration
from autarep_hw.config import ExperimentConfig
from autarep_hw.errors import ConfigError
from autarep_hw.loop import StopFlag, collector_frozen
from autarep_hw.model import RobotModel

STEPS = ("direction", "homing", "friction", "dynamics", "collision")
DEFAULT_STEPS = ("direction", "homing", "friction")

# (step, the joint just done, fraction of the step done) → None
Progress = Callable[[str, str, float], None]


@dataclass
class CalibrationResult:
    """What the steps found, per joint index; the time each step took, simulated (on the
    samples' clock) and wall [s]."""

    robot: RobotModel
    backend_url: str
    joints: list[int]
    steps: tuple[str, ...]
    direction: dict[int, DirectionResult] = field(default_factory=dict)
    homing: dict[int, HomingResult] = field(default_factory=dict)
    friction: dict[int, FrictionResult] = field(default_factory=dict)
    dynamics: DynamicsResult | None = None
    collision: CollisionEnvelope | None = None
    timing: dict[str, tuple[float, float]] = field(default_factory=dict)
    start_raw: np.ndarray = field(default_factory=lambda: np.zeros(0))   # raw angles at start

    def calibration(self, base: Calibration | None = None) -> Calibration:
        """The calibration file's content. Joints homed now: the offset and direction found;
        friction where measured now. The other joints keep ``base`` (an earlier file's);
        without one, the direction found and the offset of the start pose (the arm was
        assumed to start at q = 0 — ``not_homed`` lists them), and no friction."""
        n = self.robot.nq
        offset = self.start_raw.copy() if base is None else base.encoder_offset_rad.copy()
        direction = np.ones(n) if base is None else base.direction.copy()
        if base is None:
            for j, d in self.direction.items():
                direction[j] = d.direction
        for j, h in self.homing.items():
            offset[j], direction[j] = h.encoder_offset_rad, h.direction
        columns = {}
        for key in FRICTION_KEYS:
            earlier = getattr(base, key) if base is not None else None
            columns[key] = np.full(n, np.nan) if earlier is None else earlier.astype(float)
        for j, f in self.friction.items():
            for key, value in zip(FRICTION_KEYS, (f.coulomb_nm, f.viscous_nm_s, f.residual_nm,
                                                  f.samples), strict=True):
                columns[key][j] = value
        kept = {key: None if np.all(np.isnan(v)) else v for key, v in columns.items()}
        bound, transient = ((self.collision.bound_nm, self.collision.transient_bound_nm)
                            if self.collision is not None else
                            (base.collision_residual_nm, base.collision_residual_transient_nm)
                            if base is not None else (None, None))
        return Calibration(offset, direction, kept["coulomb_nm"], kept["viscous_nm_s"],
                           kept["friction_residual_nm"], kept["friction_samples"],
                           collision_residual_nm=bound,
                           collision_residual_transient_nm=transient)

    def not_homed(self, base: Calibration | None) -> list[str]:
        """Joints whose offset in ``calibration(base)`` is only the start-pose assumption."""
        if base is not None:
            return []
        return [self.robot.joint_names[j] for j in range(self.robot.nq) if j not in self.homing]


def calibrate(backend: Backend, robot: RobotModel, *, steps: Sequence[str] = DEFAULT_STEPS,
              joints: Sequence[str] | None = None, rate_hz: float | None = None,
              progress: Progress | None = None, stop: StopFlag | None = None,
              experiment: ExperimentConfig | None = None,
              base: Calibration | None = None) -> CalibrationResult:
    """Run ``steps`` (of STEPS, in that order) on ``joints`` (names; default all) of the arm
    behind ``backend`` (opened without a calibration: raw angles), which starts at rest near
    the model's home pose q = 0. The direction step runs on every joint (0.3 s of pulses):
    the joints not calibrated are held where they are, and a hold needs the direction.
    Step "collision" runs ``experiment`` (its law and reference) last, on joint angles from
    the steps before or from ``base`` (an earlier file's), and measures the collision
    residual's envelope (calibration/collision.py). Raises CalibrationAbort (the outputs off)
    on a fault, a limit or a stop request; ConfigError for unknown steps or joints."""
    unknown = [s for s in steps if s not in STEPS]
    if unknown:
        raise ConfigError(f"--steps: unknown step(s) {', '.join(unknown)} (available: "
                          f"{', '.join(STEPS)})")
    names = list(joints) if joints else list(robot.joint_names)
    missing = [name for name in names if name not in robot.joint_names]
    if missing:
        raise ConfigError(f"--joints: unknown joint(s) {', '.join(missing)} (the robot has "
                          f"{', '.join(robot.joint_names)})")
    ordered = tuple(s for s in STEPS if s in steps)
    driven = tuple(s for s in ordered if s != "collision")
    if ("homing" in ordered or "friction" in ordered) and "direction" not in ordered:
        raise ConfigError("--steps: homing and friction need the direction step first")
    for later in ("friction", "dynamics"):
        if later in ordered and "homing" not in ordered:
            raise ConfigError(f"--steps: {later} needs homing first (it runs over known "
                              "angles)")
    if "dynamics" in ordered and joints and set(joints) != set(robot.joint_names):
        raise ConfigError("--steps dynamics identifies the whole arm: leave out --joints")
    if "collision" in ordered:
        if experiment is None:
            raise ConfigError("--steps collision runs an experiment: give its config")
        if "homing" not in ordered and base is None:
            raise ConfigError("--steps collision runs the experiment on joint angles: add the "
                              "homing step, or update an existing --out FILE that has them")
    indices = [robot.joint_names.index(name) for name in names]
    result = CalibrationResult(robot, backend.url, indices, ordered,
                               start_raw=backend.read().q.copy())
    driver = Driver(backend, robot, rate_hz or backend.rate_hz, stop or StopFlag())
    routines = {"direction": find_directions, "homing": home_joints,
                "friction": measure_friction}
    motions = exciting_motions(robot) if "dynamics" in ordered else None
    recordings = None
    realtime = not backend.lockstep
    try:
        with collector_frozen(realtime):    # no 24 ms collection pass mid-motion
            driver.start()
            for step in driven:
                t_sim, t_wall = driver.t, time.perf_counter()
                report = (None if progress is None
                          else (lambda joint, fraction, s=step: progress(s, joint, fraction)))
                if step == "dynamics" and motions is not None:
                    recordings = record_motions(
                        driver, motions, None if progress is None
                        else (lambda fraction: progress("dynamics", "all joints", fraction)))
                else:
                    # every joint's direction: holding the joints not calibrated needs it too
                    on = list(range(robot.nq)) if step == "direction" else indices
                    setattr(result, step, routines[step](driver, on, report))
                result.timing[step] = (driver.t - t_sim, time.perf_counter() - t_wall)
    finally:
        driver.finish()
    if "collision" in ordered and experiment is not None:
        t_wall = time.perf_counter()
        backend.calibration = result.calibration(base)
        try:
            result.collision = measure_collision_envelope(backend, experiment)
        finally:
            backend.calibration = None
        if result.collision.stop_reason != "completed":
            raise CalibrationAbort(result.collision.stop_reason, "the collision step's run "
                                   f"stopped ({result.collision.stop_reason}) before its end")
        result.timing["collision"] = (experiment.duration_s, time.perf_counter() - t_wall)
    if recordings is not None:                 # the arm is off: take the time it takes
        measured = result.calibration()         # friction measured, else the nominal
        result.dynamics = identify(robot, recordings, measured.coulomb_nm,
                                   measured.viscous_nm_s)
    return result
