"""Joint references q_d(t), q̇_d(t), q̈_d(t) [rad, rad/s, rad/s²], each of shape (n,).

Every reference is relative to the pose measured when the run starts (``q_start``), so a run
never begins with a jump. Joints not listed in ``joints`` hold ``q_start``. Before ``start_s``
every joint holds ``q_start``.

- step:    q_start + A·H(t − start_s)                                   (``amplitude_rad``)
- ramp:    q_start + r·(t − start_s)                                     (``rate_rad_s``)
- sine:    q_start + A·sin(2π f (t − start_s))              (``amplitude_rad``, ``frequency_hz``)
- quintic: q_start + A·(10τ³ − 15τ⁴ + 6τ⁵), τ = (t − start_s)/T ∈ [0, 1]
                                                            (``amplitude_rad``, ``move_s`` = T)
- waypoints: absolute poses in order (``[[trajectory.waypoint]]``), each joint angles
  (``joints_rad``) or a tool pose (``tool_m``, ``pitch_rad``, ``roll_rad``: autarep_hw.kinematics,
  solved before the run), reached by the quintic above from the previous one (the first from
  q_start) in ``move_s`` — or, after the first, in the time that makes the segment's fastest
  joint peak at ``speed_rad_s`` (T = 1.875·max|Δq| / speed) — then held ``hold_s``; after the
  last the arm holds it. Velocity and acceleration are zero at every waypoint, so both are
  continuous along the path.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from autarep_hw import kinematics, schema
from autarep_hw.errors import ConfigError, RobotFileError
from autarep_hw.kinematics import ToolPose
from autarep_hw.model import RobotModel

KINDS = ("step", "ramp", "sine", "quintic", "waypoints")
_KEYS = {
    "step": {"type", "joints", "amplitude_rad", "start_s"},
    "ramp": {"type", "joints", "rate_rad_s", "start_s"},
    "sine": {"type", "joints", "amplitude_rad", "frequency_hz", "start_s"},
    "quintic": {"type", "joints", "amplitude_rad", "move_s", "start_s"},
    "waypoints": {"type", "waypoint", "start_s"},
}
WAYPOINT_KEYS = ("joints_rad", "tool_m", "pitch_rad", "roll_rad", "move_s", "speed_rad_s",
                 "hold_s", "gripper", "grasp_force_n", "gripper_timeout_s")
GRIPPER_ACTIONS = ("close", "open")
# how long a waypoint's gripper action may take [s]: the simulated gripper's end-to-end stroke
# at no load is 1.5 s
GRIPPER_TIMEOUT_S = 3.0
# the gripper's closing force at its current limit [N] (assumed for AUTAREP's DME33-driven
# fingers; the simulated gripper's, sim_backend/gripper.py): a grasp force above it is never
# reached
GRIPPER_STALL_FORCE_N = 30.0
# a quintic's peak speed is this many times its mean speed (at τ = ½: 30/16)
QUINTIC_PEAK = 1.875


def move_time_s(travel_rad: float, speed_rad_s: float) -> float:
    """A quintic segment's duration [s] whose farthest-moving joint, travelling travel_rad
    [rad], peaks at speed_rad_s [rad/s] (at least 1 ms)."""
    return max(QUINTIC_PEAK * travel_rad / speed_rad_s, 1e-3)


@dataclass(frozen=True)
class Waypoint:
    """One pose of a waypoints reference: joint angles q [rad] (n,), reached in move_s [s]
    from the previous one, held hold_s [s]; ``tool``: the tool pose it was solved from (None
    for joint angles); ``gripper``: "close" (with ``grasp_force_n`` [N]) or "open" on arrival,
    waited for up to ``gripper_timeout_s`` [s] (autarep_hw.sequence), or None."""

    q: np.ndarray
    move_s: float
    hold_s: float
    tool: ToolPose | None = None
    gripper: str | None = None
    grasp_force_n: float | None = None
    gripper_timeout_s: float = GRIPPER_TIMEOUT_S


def _waypoint(table: Any, index: int, previous: np.ndarray | None, robot: RobotModel,
              where: str) -> Waypoint:
    """Waypoint ``index`` (from 1) of ``[[trajectory.waypoint]]``; ``previous``: the last one's
    angles (None for the first, which starts where the arm is)."""
    here = f"{where} waypoint {index}"
    table = schema.as_table(table, here)
    schema.check_keys(table, WAYPOINT_KEYS, here)
    tool = None
    if ("joints_rad" in table) == ("tool_m" in table):
        raise ConfigError(f"{here}: give joints_rad (joint angles) or tool_m (a tool pose), "
                          "one of the two")
    if "joints_rad" in table:
        if "pitch_rad" in table or "roll_rad" in table:
            raise ConfigError(f"{here}: pitch_rad and roll_rad go with tool_m")
        q = schema.per_joint(table["joints_rad"], "joints_rad", here, robot.nq)
        if not isinstance(table["joints_rad"], list):
            raise ConfigError(f"{here}: key 'joints_rad' needs {robot.nq} values (one per "
                              f"joint)")
        for j, name in enumerate(robot.joint_names):
            if not robot.lower[j] <= q[j] <= robot.upper[j]:
                raise ConfigError(f"{here}: joint '{name}' at {q[j]:g} rad is outside its "
                                  f"limits [{robot.lower[j]:g}, {robot.upper[j]:g}] rad")
    else:
        position = table["tool_m"]
        if not isinstance(position, list) or len(position) != 3:
            raise ConfigError(f"{here}: key 'tool_m' needs 3 values (x, y, z [m] in the base "
                              f"frame), got {position!r}")
        tool = ToolPose(np.array([schema.number(v, "tool_m", here) for v in position]),
                        schema.number(table.get("pitch_rad", math.pi / 2), "pitch_rad", here),
                        schema.number(table.get("roll_rad", 0.0), "roll_rad", here))
        seed = previous if previous is not None else np.zeros(robot.nq)
        try:
            found = kinematics.solve(robot, tool, seed)
        except RobotFileError as exc:
            raise ConfigError(f"{here}: {exc}") from None
        if found is None:
            raise ConfigError(f"{here}: the tool pose tool_m = {tool.position.tolist()} m, "
                              f"pitch {tool.pitch_rad:g} rad, roll {tool.roll_rad:g} rad is out "
                              "of reach: no joint angles within the limits put the tool there")
        q = found
    if "move_s" in table and "speed_rad_s" in table:
        raise ConfigError(f"{here}: give move_s or speed_rad_s, not both")
    if "speed_rad_s" in table:
        if previous is None:
            raise ConfigError(f"{here}: the first waypoint needs move_s (its segment starts "
                              "where the arm is, known only when the run starts)")
        speed = schema.number(table["speed_rad_s"], "speed_rad_s", here, positive=True)
        move_s = move_time_s(float(np.abs(q - previous).max()), speed)
    else:
        if "move_s" not in table:
            raise ConfigError(f"{here}: needs move_s [s] (or, after the first, speed_rad_s)")
        move_s = schema.number(table["move_s"], "move_s", here, positive=True)
    hold_s = schema.number(table.get("hold_s", 0.0), "hold_s", here, minimum=0.0)
    gripper = table.get("gripper")
    force = None
    if gripper is not None:
        gripper = schema.choice(gripper, "gripper", here, GRIPPER_ACTIONS)
        if gripper == "close":
            if "grasp_force_n" not in table:
                raise ConfigError(f"{here}: gripper = \"close\" needs grasp_force_n [N]")
            force = schema.number(table["grasp_force_n"], "grasp_force_n", here, positive=True)
            stall = GRIPPER_STALL_FORCE_N
            if force > stall:
                raise ConfigError(f"{here}: grasp_force_n = {force:g} N is above the gripper's "
                                  f"stall force of {stall:g} N (its current limit): it would "
                                  "never be reached")
    if gripper != "close" and "grasp_force_n" in table:
        raise ConfigError(f"{here}: grasp_force_n goes with gripper = \"close\"")
    if gripper is None and "gripper_timeout_s" in table:
        raise ConfigError(f"{here}: gripper_timeout_s goes with gripper")
    timeout = schema.number(table.get("gripper_timeout_s", GRIPPER_TIMEOUT_S),
                            "gripper_timeout_s", here, positive=True)
    return Waypoint(q, move_s, hold_s, tool, gripper, force, timeout)


def _waypoints(table: Mapping[str, Any], robot: RobotModel, where: str) -> tuple[Waypoint, ...]:
    rows = table.get("waypoint")
    if not isinstance(rows, list) or not rows:
        raise ConfigError(f"{where}: type = \"waypoints\" needs at least one "
                          "[[trajectory.waypoint]] table")
    out: list[Waypoint] = []
    for index, row in enumerate(rows, start=1):
        out.append(_waypoint(row, index, out[-1].q if out else None, robot, where))
    return tuple(out)


@dataclass(frozen=True)
class TrajectorySpec:
    """A validated ``[trajectory]`` table; arrays of shape (n,), zero on joints that hold."""

    kind: str
    amplitude_rad: np.ndarray
    rate_rad_s: np.ndarray
    frequency_hz: np.ndarray
    start_s: float
    move_s: float
    waypoints: tuple[Waypoint, ...] = ()

    @classmethod
    def from_dict(cls, table: Mapping[str, Any], robot: RobotModel,
                  where: str = "[trajectory]") -> TrajectorySpec:
        table = schema.as_table(table, where)
        kind = schema.choice(table.get("type", "step"), "type", where, KINDS)
        schema.check_keys(table, _KEYS[kind], where)
        n = robot.nq
        joints = table.get("joints", robot.joint_names)
        if (not isinstance(joints, list) or not all(j in robot.joint_names for j in joints)
                or len(set(joints)) != len(joints)):
            raise ConfigError(f"{where}: key 'joints' must list distinct joint names from "
                              f"{robot.joint_names}, got {joints!r}")
        moving = np.array([name in joints for name in robot.joint_names])

        def get(key: str, default: float, **kw: Any) -> np.ndarray:
            value = table.get(key, default)
            if isinstance(value, list) and len(value) != n:
                if len(value) != len(joints):
                    raise ConfigError(f"{where}: key '{key}' needs one value per listed joint "
                                      f"({len(joints)}) or per robot joint ({n}), "
                                      f"got {len(value)}")
                listed = dict(zip(joints, value, strict=True))     # in the order of `joints`
                value = [listed.get(name, 0.0) for name in robot.joint_names]
            return np.where(moving, schema.per_joint(value, key, where, n, **kw), 0.0)

        return cls(
            kind=kind,
            amplitude_rad=get("amplitude_rad", 0.5),
            rate_rad_s=get("rate_rad_s", 0.1),
            frequency_hz=get("frequency_hz", 0.5, minimum=0.0),
            start_s=schema.number(table.get("start_s", 0.0), "start_s", where, minimum=0.0),
            move_s=schema.number(table.get("move_s", 1.0), "move_s", where, positive=True),
            waypoints=_waypoints(table, robot, where) if kind == "waypoints" else (),
        )

    def segment_starts(self) -> np.ndarray:
        """When each waypoint's segment starts [s], and (last) when the last hold ends: shape
        (len(waypoints) + 1,)."""
        steps = [w.move_s + w.hold_s for w in self.waypoints]
        return self.start_s + np.concatenate([[0.0], np.cumsum(steps)])

    def has_gripper_actions(self) -> bool:
        return any(w.gripper is not None for w in self.waypoints)

    def arrivals(self) -> np.ndarray:
        """When the reference reaches each waypoint [s], shape (len(waypoints),)."""
        starts = self.segment_starts()[:-1]
        return starts + np.array([w.move_s for w in self.waypoints])

    def reference_amplitude(self, duration_s: float) -> np.ndarray:
        """Size of the commanded motion per joint [rad] (step size, sine amplitude, ramp travel);
        zero on joints that hold. The denominator of ``max_error_pct``."""
        if self.kind == "ramp":
            return np.abs(self.rate_rad_s) * max(duration_s - self.start_s, 0.0)
        if self.kind == "waypoints":      # the span of the poses: what the path covers
            poses = np.array([w.q for w in self.waypoints])
            span = poses.max(axis=0) - poses.min(axis=0)
            return np.where(span > 1e-6, span, 0.0)       # a joint the solver left in place
        return np.abs(self.amplitude_rad)

    def extremes(self, duration_s: float) -> tuple[np.ndarray, np.ndarray]:
        """Lowest and highest offset from q_start the reference reaches in [0, duration_s]."""
        if self.kind == "ramp":
            end = self.rate_rad_s * max(duration_s - self.start_s, 0.0)
            return np.minimum(end, 0.0), np.maximum(end, 0.0)
        if self.kind == "sine":
            a = np.abs(self.amplitude_rad)
            return -a, a
        if self.kind == "waypoints":             # absolute poses: check_within_soft_limits
            return np.zeros_like(self.amplitude_rad), np.zeros_like(self.amplitude_rad)
        return np.minimum(self.amplitude_rad, 0.0), np.maximum(self.amplitude_rad, 0.0)


class Trajectory:
    """A TrajectorySpec anchored at the measured start pose q_start [rad], shape (n,)."""

    def __init__(self, spec: TrajectorySpec, q_start: np.ndarray) -> None:
        self.spec = spec
        self.q_start = np.array(q_start, dtype=float)
        # a waypoints reference's segments: when each starts [s], its start pose and its travel
        self._starts: list[float] = []
        self._segments: list[tuple[np.ndarray, np.ndarray, float]] = []
        if spec.kind == "waypoints":
            self._starts = spec.segment_starts()[:-1].tolist()
            begin = self.q_start
            for waypoint in spec.waypoints:
                self._segments.append((begin, waypoint.q - begin, waypoint.move_s))
                begin = waypoint.q

    def __call__(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        s = self.spec
        n = self.q_start.shape[0]
        tau = t - s.start_s
        if tau < 0:
            return self.q_start.copy(), np.zeros(n), np.zeros(n)
        if s.kind == "step":
            return self.q_start + s.amplitude_rad, np.zeros(n), np.zeros(n)
        if s.kind == "ramp":
            return self.q_start + s.rate_rad_s * tau, s.rate_rad_s.copy(), np.zeros(n)
        if s.kind == "sine":
            w = 2 * math.pi * s.frequency_hz
            sin, cos = np.sin(w * tau), np.cos(w * tau)
            a = s.amplitude_rad
            return self.q_start + a * sin, a * w * cos, -a * w * w * sin
        if s.kind == "waypoints":
            return self._along_waypoints(t)
        return _quintic(self.q_start, s.amplitude_rad, tau, s.move_s)

    def _along_waypoints(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        i = bisect.bisect_right(self._starts, t) - 1           # t ≥ start_s: i ≥ 0
        begin, travel, move_s = self._segments[i]
        return _quintic(begin, travel, t - self._starts[i], move_s)


def _quintic(begin: np.ndarray, amplitude: np.ndarray, tau: float, move_s: float
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """begin + A·(10x³ − 15x⁴ + 6x⁵), x = τ/T ∈ [0, 1], and its first two derivatives."""
    x = min(tau / move_s, 1.0)
    shape = 10 * x**3 - 15 * x**4 + 6 * x**5
    rate = (30 * x**2 - 60 * x**3 + 30 * x**4) / move_s if x < 1 else 0.0
    accel = (60 * x - 180 * x**2 + 120 * x**3) / move_s**2 if x < 1 else 0.0
    return begin + amplitude * shape, amplitude * rate, amplitude * accel


class Reference:
    """A trajectory started at ``t0`` [s] on the sample clock: ``reference(t)`` is
    ``trajectory(t − t0)``, frozen at its pose of ``hold_after_s`` (zero velocity and
    acceleration) from then on. ``name`` says what it is ("step", "jog" …)."""

    def __init__(self, trajectory: Trajectory, t0: float, name: str = "",
                 hold_after_s: float = math.inf) -> None:
        self.trajectory, self.t0, self.name = trajectory, t0, name
        self.hold_after_s = hold_after_s

    def __call__(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        elapsed = t - self.t0
        if elapsed <= self.hold_after_s:
            return self.trajectory(elapsed)
        q_d = self.trajectory(self.hold_after_s)[0]
        return q_d, np.zeros_like(q_d), np.zeros_like(q_d)


def check_within_soft_limits(spec: TrajectorySpec, q_start: np.ndarray, robot: RobotModel,
                             margin_rad: float, duration_s: float,
                             where: str = "[trajectory]") -> None:
    """Reject a reference that leaves [lower + margin, upper − margin] before the arm moves (a
    waypoint that does is named: the path between two waypoints stays between them)."""
    low, high = spec.extremes(duration_s)
    lowest, highest = q_start + low, q_start + high
    for j, name in enumerate(robot.joint_names):
        lo, hi = robot.lower[j] + margin_rad, robot.upper[j] - margin_rad
        if not lo - 1e-12 <= q_start[j] <= hi + 1e-12:
            raise ConfigError(f"{where}: joint '{name}' starts at {q_start[j]:.3f} rad, outside "
                              f"its soft limits [{lo:.3f}, {hi:.3f}] rad (resting on a stop?): "
                              "move it inside before a run")
        for index, waypoint in enumerate(spec.waypoints, start=1):
            if not lo - 1e-12 <= waypoint.q[j] <= hi + 1e-12:
                raise ConfigError(f"{where} waypoint {index}: joint '{name}' at "
                                  f"{waypoint.q[j]:.3f} rad is outside its soft limits "
                                  f"[{lo:.3f}, {hi:.3f}] rad ([safety] soft_limit_margin_rad "
                                  f"inside the joint limits)")
        if lowest[j] < lo - 1e-12 or highest[j] > hi + 1e-12:
            raise ConfigError(f"{where}: joint '{name}' would reach "
                              f"[{lowest[j]:.3f}, {highest[j]:.3f}] rad, outside its soft "
                              f"limits [{lo:.3f}, {hi:.3f}] rad")


# a reference may ask a joint for at most this share of its drive's no-load speed: there the
# motor has a quarter of its torque left for accelerating, holding and friction
SPEED_SHARE = 0.75


def peak_speed(spec: TrajectorySpec, duration_s: float) -> np.ndarray:
    """The reference's highest speed per joint [rad/s], shape (n,); a step's is 0 (its speed
    is the controller's: the tracking-limit check bounds it)."""
    if spec.kind == "sine":
        return np.abs(spec.amplitude_rad) * 2 * math.pi * spec.frequency_hz
    if spec.kind == "ramp":
        return np.abs(spec.rate_rad_s) if duration_s > spec.start_s else np.zeros_like(
            spec.rate_rad_s)
    if spec.kind == "quintic":
        return 1.875 * np.abs(spec.amplitude_rad) / spec.move_s
    return np.zeros_like(spec.amplitude_rad)


def check_within_speed_limit(spec: TrajectorySpec, robot: RobotModel, duration_s: float,
                             where: str = "[trajectory]",
                             q_start: np.ndarray | None = None) -> None:
    """Reject a reference faster than SPEED_SHARE of a joint's no-load speed (the robot file's
    drive data; no check where it has none), before the arm moves; a waypoints reference's
    segments each (the first from ``q_start`` [rad], where given), naming the waypoint."""
    no_load = robot.drive.no_load_speed_rad_s
    if no_load is None:
        return
    previous = q_start
    for index, waypoint in enumerate(spec.waypoints, start=1):
        if previous is not None:
            segment = QUINTIC_PEAK * np.abs(waypoint.q - previous) / waypoint.move_s
            j = int(np.argmax(segment / no_load))
            if segment[j] > SPEED_SHARE * no_load[j]:
                slowest = QUINTIC_PEAK * abs(waypoint.q[j] - previous[j]) / (
                    SPEED_SHARE * no_load[j])
                raise ConfigError(f"{where} waypoint {index}: joint '{robot.joint_names[j]}' "
                                  f"would move at up to {segment[j]:.2f} rad/s, more than "
                                  f"{SPEED_SHARE:g} of its drive's no-load speed "
                                  f"{no_load[j]:.2f} rad/s: give the segment at least "
                                  f"{slowest:.2f} s (move_s)")
        previous = waypoint.q
    speed = peak_speed(spec, duration_s)
    for j, name in enumerate(robot.joint_names):
        if speed[j] > SPEED_SHARE * no_load[j]:
            raise ConfigError(f"{where}: joint '{name}' would move at up to {speed[j]:.2f} "
                              f"rad/s, more than {SPEED_SHARE:g} of its drive's no-load speed "
                              f"{no_load[j]:.2f} rad/s (the robot file): the drive cannot "
                              "follow it; slow the reference")


# the share of the torque a drive can give at the reference's speed that the reference's own
# torque (the model's, friction and the gear's loss included) may take: the rest is the law's,
# for disturbances, model error and the tracking error
TORQUE_SHARE = 0.8
ENVELOPE_CHECK_STEP_S = 0.01


def envelope_check_times(spec: TrajectorySpec, duration_s: float) -> np.ndarray:
    """When to evaluate a reference's torque [s]: every ENVELOPE_CHECK_STEP_S over what is not
    a repeat of itself (a step: before and after it; a sine: its slowest joint's one cycle; a
    quintic: its move; a ramp: all of ``duration_s``), so that the check costs a few ms even
    for a long run (it runs between two periods when the dashboard switches references)."""
    if spec.kind == "step":
        return np.array([0.0, min(spec.start_s, duration_s)])
    end = duration_s
    if spec.kind == "sine":
        moving = spec.frequency_hz[spec.frequency_hz > 0]
        if moving.size:
            end = min(end, spec.start_s + 1.0 / float(moving.min()))
    elif spec.kind == "quintic":
        end = min(end, spec.start_s + spec.move_s)
    elif spec.kind == "waypoints":
        end = min(end, float(spec.segment_starts()[-1]))
    return np.arange(0.0, end + 1e-9, ENVELOPE_CHECK_STEP_S)


def check_within_drive_envelope(spec: TrajectorySpec, q_start: np.ndarray, robot: RobotModel,
                                duration_s: float, where: str = "[trajectory]") -> None:
    """Reject a reference whose own torque the drives cannot give, before the arm moves: along
    it (at ``envelope_check_times`` of ``duration_s`` [s], from ``q_start`` [rad]) the model's
    inverse dynamics plus the robot file's friction, through the gear (÷ η when motoring,
    × η when braking), against TORQUE_SHARE of what a DC servo gives at that speed (the torque
    limit, falling linearly to 0 at the no-load speed when motoring). No check where the robot
    file gives no drive data."""
    drive = robot.drive
    if drive.no_load_speed_rad_s is None or not np.all(np.isfinite(drive.no_load_speed_rad_s)):
        return
    eta = drive.efficiency()
    trajectory = Trajectory(spec, q_start)
    times = envelope_check_times(spec, duration_s)
    samples = [trajectory(float(t)) for t in times]
    qd = np.array([sample[1] for sample in samples])                       # (T, n)
    tau = (np.array([robot.inverse_dynamics(*sample) for sample in samples])
           + drive.coulomb_nm * np.sign(qd) + drive.viscous_nm_s * qd)
    motoring = tau * qd > 0
    needed = np.where(motoring, np.abs(tau) / eta, np.abs(tau) * eta)
    share = np.where(motoring, np.maximum(1.0 - np.abs(qd) / drive.no_load_speed_rad_s, 0.0),
                     1.0)
    available = TORQUE_SHARE * robot.torque_limit * share
    short = np.argwhere(needed > available)
    if short.size:
        k, j = (int(v) for v in short[0])
        raise ConfigError(f"{where}: joint '{robot.joint_names[j]}' would need "
                          f"{needed[k, j]:.2f} N·m from its drive at t = {times[k]:.2f} s "
                          f"({abs(qd[k, j]):.2f} rad/s), more than the {available[k, j]:.2f} "
                          f"N·m it can give there ({TORQUE_SHARE:g} of its "
                          f"{robot.torque_limit[j]:g} N·m limit at that speed; the robot "
                          "file's drive): slow or shrink the reference")


def check_step_within_tracking_limit(spec: TrajectorySpec, limit_rad: np.ndarray,
                                     joint_names: list[str], where: str) -> None:
    """A step starts as a tracking error of its own size: reject one the safety layer would stop
    at once (``[safety] tracking_error_limit_rad``), before the arm moves."""
    if spec.kind != "step":
        return
    for j, name in enumerate(joint_names):
        if abs(spec.amplitude_rad[j]) >= limit_rad[j]:
            raise ConfigError(f"{where}: joint '{name}': a step of {spec.amplitude_rad[j]:g} rad "
                              f"starts as a tracking error of that size, at or above [safety] "
                              f"tracking_error_limit_rad = {limit_rad[j]:g}; raise the limit or "
                              "use type = \"quintic\"")
