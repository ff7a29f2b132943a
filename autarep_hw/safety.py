"""The safety supervisor between control law and backend (``[safety]``; docs/safety.md).

``Safety`` is the validated ``[safety]`` table and the pure checks; ``Supervisor`` is the state a
run needs on top (the previous sample and torque, the overrun window) and the **latch**: every
stop other than the user's own (Ctrl-C, SIGTERM) latches, and a latched supervisor refuses to
start another run until ``reset()`` is called on purpose (API; ``autarep reset``; the
dashboard's key). The loop asks, each period, in order: device faults, non-finite measurement,
soft joint limits ([lower + margin, upper − margin], now and predicted one period ahead), the
velocity limit (the estimate, and the raw step between two samples, which is where an encoder
glitch shows), then the collision threshold on the observer's estimate, then the command:
non-finite guard, clamp to ± torque_limit_frac × each joint's limit, torque-rate limit; then the
tracking-error limit; and in real time at most ``max_consecutive_overruns`` overruns in a row
and ``max_overrun_share`` of the last ``overrun_window`` periods. Any failed check raises
``SafetyStop`` with a reason from the summary's ``stop_reason`` list.

The every-period question "is everything within its limits?" is one plain loop over the
joints' floats (about 1.5 µs at n = 5); only when the answer is no do the NumPy checks below work
out which limit and which joint.
"""

from __future__ import annotations

import collections
import math
from collections.abc import Mapping
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np

from autarep_hw import joint_loops, schema
from autarep_hw.backend import JointState
from autarep_hw.model import RobotModel
from autarep_hw.stop_reasons import UNLATCHED

KEYS = ("soft_limit_margin_rad", "velocity_limit_rad_s", "torque_limit_frac",
        "torque_rate_limit_nm_s", "tracking_error_limit_rad", "collision_threshold_nm",
        "collision_residual_nm", "collision_residual_transient_nm",
        "max_stall_s", "max_consecutive_overruns", "max_overrun_share", "overrun_window",
        "stop_hold_s", "stop_damping_hz")
# a joint faster than this many times its drive's no-load speed is not being driven by its motor
# (a fall, a collision, a slipping gear, an encoder glitch): the default velocity limit where
# the robot file gives the drives, 20 rad/s where it does not. Gravity and the coupled joints can
# carry a joint past its no-load speed; the examples' scenarios (both laws) peak at 0.95 × (the
# shoulder on the Table 1 step, measured)
DRIVE_SPEED_MARGIN = 1.5
VELOCITY_LIMIT_RAD_S = 20.0


def default_velocity_limit(robot: RobotModel) -> np.ndarray:
    """[safety] velocity_limit_rad_s when the file does not set it [rad/s], shape (n,):
    DRIVE_SPEED_MARGIN × each joint's no-load speed (the robot file's), at most 20 rad/s."""
    no_load = robot.drive.no_load_speed_rad_s
    if no_load is None:
        return np.full(robot.nq, VELOCITY_LIMIT_RAD_S)
    return np.minimum(DRIVE_SPEED_MARGIN * no_load, VELOCITY_LIMIT_RAD_S)
# a shared machine deschedules a process for 10–20 ms now and then; the loop rides that out
# (skipping the periods, keeping time by the clock) and stops beyond this; the servo bridge's own
# watchdog (30 ms by default: docs/protocol.md §6) acts first on the bench
DEFAULT_MAX_STALL_S = 0.05
# a loop that cannot keep its rate shows a third to a half of its periods late (the HIL bench at
# 2–3 kHz over a pty: 34–49 %); a loaded but working machine 3–5 % (two test suites at once on
# two cores: 5.1 %, with tracking as good as ever)
DEFAULT_MAX_OVERRUN_SHARE = 0.2
# the full range ±τmax crossed in no less than 4 ms: above every example's command (at most
# 384 τmax/s in the default scenario, 1589 τmax/s at the start of fig3's SMC step)
DEFAULT_TORQUE_RATE_PER_S = 500.0
# a disturbance estimate beyond 90 % of a joint's torque limit is a collision (or a frozen
# encoder, or a jammed joint): the examples stay below 42 %, and a load that large would leave
# the motor nothing to control with anyway (docs/safety.md)
DEFAULT_COLLISION_FRAC = 0.9

class SafetyStop(Exception):
    """A named safe stop: ``reason`` is one of summary.json's ``stop_reason`` values."""

    def __init__(self, reason: str, message: str) -> None:
        super().__init__(message)
        self.reason = reason


def collision_threshold(value: Any, robot: RobotModel, where: str) -> np.ndarray | None:
    """``collision_threshold_nm``: absent → DEFAULT_COLLISION_FRAC × each joint's torque limit;
    ``false`` → off (None); a positive scalar or one per joint [N·m]."""
    if value is None:
        return DEFAULT_COLLISION_FRAC * robot.torque_limit
    if value is False:
        return None
    return schema.per_joint(value, "collision_threshold_nm", where, robot.nq, positive=True)


@dataclass(frozen=True)
class Safety:
    """The ``[safety]`` table: limits (arrays of shape (n,)) and the pure checks that use them."""

    joint_names: list[str]
    soft_lower: np.ndarray                       # [rad]
    soft_upper: np.ndarray                       # [rad]
    margin_rad: float
    velocity_limit: np.ndarray                   # [rad/s]
    torque_limit: np.ndarray                     # [N·m]
    tracking_error_limit: np.ndarray             # [rad]
    max_stall_s: float = DEFAULT_MAX_STALL_S     # longest tolerated real-time stall [s]
    torque_rate_limit: np.ndarray | None = None  # [N·m/s]; None: DEFAULT_TORQUE_RATE_PER_S·τmax
    collision_threshold: np.ndarray | None = None   # [N·m]; None: collision detection off
    # the bound on the collision residual (autarep_hw.collision) [N·m]; None: not checked
    collision_residual: np.ndarray | None = None
    # its bound in a transient (autarep_hw.collision.CollisionResidual.track) [N·m]; None: the same
    collision_residual_transient: np.ndarray | None = None
    max_consecutive_overruns: int = 10
    max_overrun_share: float = DEFAULT_MAX_OVERRUN_SHARE
    overrun_window: int = 1000                   # [periods]
    stop_hold_s: float = 0.2                     # damped hold before disabling [s]
    stop_damping_hz: float = 5.0                 # the hold's damping bandwidth [Hz]

    @classmethod
    def from_dict(cls, table: Mapping[str, Any], robot: RobotModel,
                  where: str = "[safety]") -> Safety:
        table = schema.as_table(table, where)
        schema.check_keys(table, KEYS, where)
        n = robot.nq

        def per_joint(key: str, default: Any) -> np.ndarray:
            return schema.per_joint(table.get(key, default), key, where, n, positive=True)

        def number(key: str, default: float, **kw: Any) -> float:
            return schema.number(table.get(key, default), key, where, **kw)

        margin = number("soft_limit_margin_rad", 0.05, minimum=0.0)
        frac = number("torque_limit_frac", 1.0, positive=True)
        if frac > 1.0:
            raise schema.ConfigError(f"{where}: key 'torque_limit_frac' must be ≤ 1, got {frac}")
        share = number("max_overrun_share", DEFAULT_MAX_OVERRUN_SHARE, positive=True)
        if share > 1.0:
            raise schema.ConfigError(f"{where}: key 'max_overrun_share' must be ≤ 1, got {share}")
        residual, transient = residual_bounds(table, robot, where)
        return cls(
            joint_names=robot.joint_names,
            soft_lower=robot.lower + margin,
            soft_upper=robot.upper - margin,
            margin_rad=margin,
            velocity_limit=per_joint("velocity_limit_rad_s",
                                     default_velocity_limit(robot).tolist()),
            torque_limit=frac * robot.torque_limit,
            tracking_error_limit=per_joint("tracking_error_limit_rad", 1.0),
            max_stall_s=number("max_stall_s", DEFAULT_MAX_STALL_S, positive=True),
            torque_rate_limit=per_joint("torque_rate_limit_nm_s",
                                        list(DEFAULT_TORQUE_RATE_PER_S * robot.torque_limit)),
            collision_threshold=collision_threshold(table.get("collision_threshold_nm"), robot,
                                                    where),
            collision_residual=residual,
            collision_residual_transient=transient,
            max_consecutive_overruns=schema.integer(table.get("max_consecutive_overruns", 10),
                                                    "max_consecutive_overruns", where, minimum=1),
            max_overrun_share=share,
            overrun_window=schema.integer(table.get("overrun_window", 1000), "overrun_window",
                                          where, minimum=1),
            stop_hold_s=number("stop_hold_s", 0.2, minimum=0.0),
            stop_damping_hz=number("stop_damping_hz", 5.0, positive=True),
        )

    @cached_property
    def rate_limit(self) -> np.ndarray:
        """The torque-rate limit [N·m/s], shape (n,)."""
        return (self.torque_rate_limit if self.torque_rate_limit is not None
                else DEFAULT_TORQUE_RATE_PER_S * self.torque_limit)

    @cached_property
    def collision_bound(self) -> np.ndarray:
        """The collision threshold [N·m], shape (n,); +inf with collision detection off."""
        return (self.collision_threshold if self.collision_threshold is not None
                else np.full(len(self.joint_names), math.inf))

    def _first(self, mask: np.ndarray) -> str:
        return self.joint_names[int(np.flatnonzero(mask)[0])]

    def check_state(self, state: JointState, q_prev: np.ndarray | None = None, dt: float = 0.0,
                    interval: float = 0.0) -> None:
        """The measurement: faults, finite, soft limits now and dt [s] ahead, the velocity
        estimate, and (with q_prev, the previous sample interval [s] before) the raw step."""
        prev = state.q if q_prev is None else q_prev
        step_time = interval if q_prev is not None else 0.0
        if not state.status.faults and joint_loops.state_within_limits(
                state.q, state.qd, prev, dt, step_time, self.soft_lower, self.soft_upper,
                self.velocity_limit):
            return                      # the common case: one pass, no search
        if state.status.faults:
            raise SafetyStop("device_fault", f"device fault: {', '.join(state.status.faults)} "
                             f"{state.status.message}".strip())
        if not (np.all(np.isfinite(state.q)) and np.all(np.isfinite(state.qd))):
            raise SafetyStop("nonfinite", "non-finite measurement")
        outside = (state.q < self.soft_lower) | (state.q > self.soft_upper)
        if outside.any():
            raise SafetyStop("joint_limit", f"joint '{self._first(outside)}' left its soft "
                             "limits")
        ahead = state.q + state.qd * dt
        leaving = (ahead < self.soft_lower) | (ahead > self.soft_upper)
        if leaving.any():
            j = int(np.flatnonzero(leaving)[0])
            raise SafetyStop("joint_limit", f"joint '{self.joint_names[j]}' would leave its soft "
                             f"limits within one period (q = {state.q[j]:.4f} rad, "
                             f"q̇ = {state.qd[j]:.3f} rad/s)")
        fast = np.abs(state.qd) > self.velocity_limit
        if fast.any():
            raise SafetyStop("velocity_limit", f"joint '{self._first(fast)}' exceeds its "
                             "velocity limit")
        step = np.abs(state.q - prev)
        j = int(np.argmax(step - self.velocity_limit * step_time))
        raise SafetyStop("velocity_limit", f"joint '{self.joint_names[j]}' moved "
                         f"{step[j] * 1e3:.1f} mrad in {step_time * 1e3:.2f} ms, faster than its "
                         "velocity limit (an encoder glitch, or a jump)")

    def check_tracking(self, q_d: np.ndarray, q: np.ndarray) -> None:
        """Reference q_d and measured q [rad], shape (n,)."""
        if joint_loops.all_within(q_d - q, self.tracking_error_limit):
            return
        within = np.abs(q_d - q) <= self.tracking_error_limit
        raise SafetyStop("tracking_error", f"joint '{self._first(~within)}' tracking error "
                         "exceeds its limit")

    def check_collision(self, d_hat: np.ndarray) -> None:
        """The observer's disturbance estimate d̂ [N·m], shape (n,), against
        ``collision_threshold_nm`` (off when None)."""
        if self.collision_threshold is None or joint_loops.all_within(d_hat, self.collision_bound):
            return                      # the common case: nothing near a collision
        _stop_beyond(d_hat, self.collision_threshold, self.joint_names,
                     "disturbance estimate", "collision_threshold_nm")

    def residual_bound(self, transient: bool) -> tuple[np.ndarray, str]:
        """The collision residual's bound [N·m], shape (n,), in the phase given (True: a
        transient; autarep_hw.collision), and the key that sets it."""
        assert self.collision_residual is not None
        if transient and self.collision_residual_transient is not None:
            return self.collision_residual_transient, "collision_residual_transient_nm"
        return self.collision_residual, "collision_residual_nm"

    def check_collision_residual(self, residual: np.ndarray, transient: bool) -> None:
        """The collision residual r [N·m], shape (n,) (autarep_hw.collision), against its
        bound in the phase given (``residual_bound``)."""
        bound, key = self.residual_bound(transient)
        _stop_beyond(residual, bound, self.joint_names, "collision residual", key)


def residual_bounds(table: Mapping[str, Any], robot: RobotModel, where: str
                    ) -> tuple[np.ndarray | None, np.ndarray | None]:
    """``collision_residual_nm`` and ``collision_residual_transient_nm`` [N·m], shape (n,)
    each (None: absent or false). The transient bound needs the other, and is at least it."""
    def bound(key: str) -> np.ndarray | None:
        value = table.get(key)
        return (None if value in (None, False)
                else schema.per_joint(value, key, where, robot.nq, positive=True))
    tracking, transient = bound("collision_residual_nm"), bound("collision_residual_transient_nm")
    if transient is None:
        return tracking, None
    if tracking is None:
        raise schema.ConfigError(f"{where}: key 'collision_residual_transient_nm' needs "
                                 "'collision_residual_nm' (the bound while the arm tracks)")
    if np.any(transient < tracking):
        j = int(np.flatnonzero(transient < tracking)[0])
        raise schema.ConfigError(f"{where}: key 'collision_residual_transient_nm' must be at "
                                 f"least 'collision_residual_nm' on every joint, got "
                                 f"{transient[j]:g} < {tracking[j]:g} on "
                                 f"{robot.joint_names[j]}")
    return tracking, transient


def _stop_beyond(value: np.ndarray, bound: np.ndarray, joints: list[str], what: str,
                 key: str) -> None:
    """SafetyStop("collision") naming the first joint whose |value| [N·m] is beyond its
    bound, shape (n,) each; nothing when none is."""
    over = np.abs(value) > bound
    if over.any():
        j = int(np.flatnonzero(over)[0])
        raise SafetyStop("collision", f"joint '{joints[j]}': {what} {value[j]:+.2f} N·m beyond "
                         f"{key} = {bound[j]:g}")


class Supervisor:
    """One arm's supervisor across runs: the latch, and each run's state (the previous sample,
    the previous torque for the rate limit, the real-time overrun window)."""

    def __init__(self, safety: Safety) -> None:
        self.safety = safety
        self.latched: SafetyStop | None = None
        self._q_prev: np.ndarray | None = None
        self._t_uncertainty_prev = 0.0           # the previous sample's [s]
        self.last_command = np.zeros(len(safety.joint_names))   # [N·m], as last written
        self._none_limited = np.zeros(len(safety.joint_names), dtype=bool)
        self._none_limited.flags.writeable = False
        self._consecutive = 0
        self._window: collections.deque[bool] = collections.deque(maxlen=safety.overrun_window)
        self._window_overruns = 0

    # -- the latch ----------------------------------------------------------------------------
    def latch(self, stop: SafetyStop) -> None:
        """Latch a stop (the first one stays: it is the cause)."""
        if self.latched is None and stop.reason not in UNLATCHED:
            self.latched = stop

    def reset(self) -> SafetyStop | None:
        """Clear the latch on purpose; returns what was latched."""
        latched, self.latched = self.latched, None
        return latched

    def start_run(self) -> None:
        """Before enabling: refuse while latched; forget the previous run's samples. The rate
        limit starts from zero torque (enabling zeroes the set-points)."""
        if self.latched is not None:
            raise SafetyStop("latched", f"a stop is latched ({self.latched.reason}: "
                             f"{self.latched}); reset it on purpose first")
        n = len(self.safety.joint_names)
        self._q_prev = None
        self._t_uncertainty_prev = 0.0
        self.last_command = np.zeros(n)
        self._consecutive = 0
        self._window.clear()
        self._window_overruns = 0

    # -- each period --------------------------------------------------------------------------
    def check_state(self, state: JointState, dt: float, interval: float) -> None:
        """The sample of this period (interval [s] after the previous one, dt [s] the period).
        The raw step since the previous sample is held to the velocity limit over the interval
        plus both samples' time uncertainty (``JointState.t_uncertainty_s``): a host preempted
        while sending CAN's SYNC stamps the sample early, and the true interval may be longer."""
        slack = self._t_uncertainty_prev + state.t_uncertainty_s
        self.safety.check_state(state, self._q_prev, dt, interval + slack)
        self._q_prev, self._t_uncertainty_prev = state.q, state.t_uncertainty_s

    def command(self, tau: np.ndarray, interval: float) -> tuple[np.ndarray, np.ndarray]:
        """The torque to write [N·m] from the requested one, shape (n,): non-finite guard,
        clamp to ± the torque limit, and at most ``rate_limit × interval`` from the previous
        command; and which joints were limited (bool, shape (n,), for anti-windup)."""
        safety = self.safety
        command = np.empty(len(tau))        # kept as last_command: a new array each period
        limited = joint_loops.limit_command(tau, self.last_command, safety.torque_limit,
                                            safety.rate_limit, interval, command)
        if limited < 0:
            raise SafetyStop("nonfinite", "non-finite torque command")
        self.last_command = command
        return command, (command != tau) if limited else self._none_limited

    def period_timing(self, overran: bool) -> None:
        """Real time: whether this period started more than a period late. Too many in a row, or
        too large a share of the last window, is the stop "overrun"."""
        s = self.safety
        self._consecutive = self._consecutive + 1 if overran else 0
        if len(self._window) == self._window.maxlen and self._window[0]:
            self._window_overruns -= 1
        self._window.append(overran)
        self._window_overruns += overran
        if self._consecutive >= s.max_consecutive_overruns:
            raise SafetyStop("overrun", f"{self._consecutive} periods in a row started late, "
                             f"[safety] max_consecutive_overruns = {s.max_consecutive_overruns}")
        if self._window_overruns > s.max_overrun_share * s.overrun_window:
            raise SafetyStop("overrun", f"{self._window_overruns} of the last "
                             f"{len(self._window)} periods started late, more than "
                             f"[safety] max_overrun_share = {s.max_overrun_share:g} of "
                             f"overrun_window = {s.overrun_window}")
