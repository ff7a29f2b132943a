"""The live loop: one arm kept across starts, holds, switches and stops — the loop the dashboard
drives (``autarep dashboard``), where ``run_loop`` runs one experiment and ends.

Arm states: DISABLED (outputs off; the arm is read for display), RUNNING (following a
reference), HOLD (holding the pose measured when it was asked to), E-STOP (disabled at once
and latched) and FAULT (a safety or link stop: the safe stop of ``stop_arm``, then latched,
with its reason). ``r`` (``reset``) clears E-STOP and FAULT back to DISABLED; every start
re-plans the reference from the pose measured then, never from a set-point of before.

Commands (``apply``) take effect between two periods. Switches of controller, observer and
reference are bumpless (``ControlLaw.switch``): the new law starts from the measured state, and
the torque last written carries over as an offset that decays with ``BUMPLESS_S``.

One period at a time (``step``): in real time the loop sleeps to the period's slot (the
``PeriodClock`` of ``run_loop``, restarted at each enable; late periods are skipped); while
disabled it reads the arm at ``IDLE_HZ`` without spinning. Every ``decimate`` periods a row of
telemetry (t, q_d, q, τ, d̂, the true disturbance on the simulated arm) is kept for ``drain``.
"""

from __future__ import annotations

import contextlib
import dataclasses
import heapq
import math
import time
from collections import deque
from typing import Any, TextIO

import numpy as np

from autarep_hw.backend import Backend, JointState
from autarep_hw.config import ExperimentConfig
from autarep_hw.controllers import KINDS as CONTROLLER_KINDS
from autarep_hw.controllers import Controller
from autarep_hw.errors import AutarepError, BackendError, BackendTimeoutError, LinkLostError
from autarep_hw.experiment import feedforward_friction, model_friction
from autarep_hw.loop import (
    SPIN_S,
    ControlLaw,
    PeriodClock,
    sample_interval,
    stop_action,
    stop_arm,
)
from autarep_hw.observers import KINDS as OBSERVER_KINDS
from autarep_hw.observers import Observer
from autarep_hw.safety import SafetyStop, Supervisor
from autarep_hw.trajectory import (
    Reference,
    Trajectory,
    TrajectorySpec,
    check_step_within_tracking_limit,
    check_within_drive_envelope,
    check_within_soft_limits,
    check_within_speed_limit,
)

STATES = ("DISABLED", "HOLD", "RUNNING", "E-STOP", "FAULT")
REFERENCE_KINDS = ("hold", "step", "sine", "quintic", "ramp")
# the dashboard's references on every joint where the experiment file gives none of the kind
DEFAULT_REFERENCES: dict[str, dict[str, float]] = {
    "hold": {"amplitude_rad": 0.0},
    "step": {"amplitude_rad": 0.1},
    "sine": {"amplitude_rad": 0.2, "frequency_hz": 0.5},
    "quintic": {"amplitude_rad": 0.3, "move_s": 2.0},
    "ramp": {"rate_rad_s": 0.05},
}
RAMP_S = 4.0              # a ramp runs this long [s], then holds where it got to
JOG_RAD = 0.05            # one jog of the selected joint's target [rad]
JOG_S = 0.5               # the move of one jog [s]
HOME_SPEED_RAD_S = 0.5    # the peak speed of the move home [rad/s]
APPROACH_RAD = 0.01       # jog and home targets stay this far inside the soft limits [rad]
IDLE_HZ = 50.0            # reading rate while disabled (no spinning)
JITTER_WINDOW = 1000      # periods the live jitter figure is taken over
HISTOGRAM_US = 20_000     # the session's lateness histogram: 1 µs bins up to this [µs]


class LatenessHistogram:
    """How late the periods of a whole session started [µs], in 1 µs bins (the last bin holds
    everything from HISTOGRAM_US up): a percentile of hours of periods in 160 kB."""

    def __init__(self) -> None:
        self.counts = np.zeros(HISTOGRAM_US + 1, dtype=np.int64)

    def add(self, lateness_us: float) -> None:
        self.counts[min(max(int(lateness_us), 0), HISTOGRAM_US)] += 1

    def percentile(self, p: float) -> float:
        """The p-th percentile [µs] (upper edge of its bin); 0 without periods."""
        total = int(self.counts.sum())
        if total == 0:
            return 0.0
        return float(np.searchsorted(np.cumsum(self.counts), math.ceil(total * p / 100)) + 1)


class LiveLoop:
    """The dashboard's loop on ``backend`` with the experiment ``config`` (its controller,
    observer and reference to start with; its [safety]). ``realtime``: pace on the wall clock
    (always for hardware). ``decimate``: keep every decimate-th period's telemetry row.
    ``journal``: a text file every event is also written to, as it happens (wall-clock time
    [s since the epoch], then the event), so that nothing is lost with the UI."""

    def __init__(self, backend: Backend, config: ExperimentConfig, *, realtime: bool = True,
                 supervisor: Supervisor | None = None, decimate: int = 10,
                 journal: TextIO | None = None) -> None:
        self.backend, self.config = backend, config
        self.realtime = realtime or not backend.lockstep
        self.dt = 1.0 / config.rate_hz
        self.robot = config.robot
        self.model = config.control_robot.clone()
        self.friction = feedforward_friction(config, backend)
        self.known_friction = model_friction(config, backend)
        self.supervisor = supervisor if supervisor is not None else Supervisor(config.safety)
        self.controller_type, self.observer_type = config.controller_type, config.observer_type
        # the file's waypoints path is one more reference to choose (its gripper actions are
        # autarep sim's and run's: the dashboard runs the path alone)
        self.reference_kinds = REFERENCE_KINDS + (
            ("waypoints",) if config.trajectory.kind == "waypoints" else ())
        self.reference_kind = config.trajectory.kind if config.trajectory.kind in \
            self.reference_kinds else "hold"
        self.state = "DISABLED"
        self.reason = self.message = ""
        self.law: ControlLaw | None = None
        self.reference: Reference | None = None
        self.clock: PeriodClock | None = None
        # how long before each deadline the clock spins [s]: SPIN_S, or FIFO_SPIN_S where the
        # loop runs under SCHED_FIFO (its caller sets it, as run_loop does). Spinning 90 % of
        # each period under SCHED_FIFO, a dashboard loop beside a busy core stalled 51.9 ms
        # once (make test): about the 50 ms a second the kernel keeps for the normal class
        self.spin_s = SPIN_S
        self.sample = backend.read()
        n = len(backend.joint_names)
        self.q_d, self.tau, self.d_hat = self.sample.q.copy(), np.zeros(n), np.zeros(n)
        self.saturated = np.zeros(n, dtype=bool)
        self.gripper_open = True            # a gripper powers up with the fingers open
        self.disturbance_on = True
        self.finished = False
        self.decimate = decimate
        self.periods = 0                      # control periods run (enabled)
        self.overruns = self.skipped = 0
        self.events: deque[str] = deque(maxlen=200)
        self.journal = journal
        self.rows: list[list[float]] = []
        self._slot = 0                        # the clock's period slot
        self._new_sample = False
        self._lateness: deque[float] = deque(maxlen=JITTER_WINDOW)
        self.histogram = LatenessHistogram()
        self._rate_mark = (time.perf_counter(), 0)
        self.rate_hz = 0.0

    # -- what it is doing ---------------------------------------------------------------------
    @property
    def enabled(self) -> bool:
        return self.backend.enabled

    def describe(self) -> dict[str, Any]:
        """What does not change during a session: the arm and its limits (lists, SI units)."""
        s = self.config.safety
        return {"backend": self.backend.url, "joints": self.backend.joint_names,
                "lower_rad": (self.robot.lower + s.margin_rad).tolist(),
                "upper_rad": (self.robot.upper - s.margin_rad).tolist(),
                "torque_limit_nm": s.torque_limit.tolist(), "rate_hz": self.config.rate_hz,
                "decimate": self.decimate,
                "has_truth": self.backend.true_disturbance() is not None,
                "controllers": list(CONTROLLER_KINDS), "observers": list(OBSERVER_KINDS),
                "references": list(self.reference_kinds)}

    def status(self) -> dict[str, Any]:
        """The state for a display: arm state and reason, the law, the loop's timing (the rate
        measured over the last 0.5 s, None in lock-step; jitter p99 over the last
        ``JITTER_WINDOW`` periods; overruns and skipped periods since the arm was last
        started), link counters, gripper and disturbance switches, and the last period's
        values."""
        now = time.perf_counter()
        mark_t, mark_periods = self._rate_mark
        if now - mark_t >= 0.5 and self.realtime:
            self.rate_hz = (self.periods - mark_periods) / (now - mark_t)
            self._rate_mark = (now, self.periods)
        # the 1 % latest of the window, without NumPy's percentile (its first call alone takes
        # 7 ms, seven periods; this takes ~30 µs between two periods)
        late = heapq.nlargest(len(self._lateness) // 100 + 1, self._lateness)
        jitter = late[-1] if late else 0.0
        return {"state": self.state, "enabled": self.backend.enabled, "reason": self.reason,
                "message": self.message,
                "controller": self.controller_type, "observer": self.observer_type,
                "reference": self.reference_kind if self.reference is None
                else self.reference.name, "selected_reference": self.reference_kind,
                "rate_hz": round(self.rate_hz, 1) if self.realtime else None,
                "jitter_p99_us": round(jitter, 1),
                "periods": self.periods, "overruns": self.overruns, "skipped": self.skipped,
                "counters": self.backend.counters(), "gripper_open": self.gripper_open,
                "gripper_opening_m": self.sample.gripper_opening_m,
                "gripper_force_n": self.sample.gripper_force_n,
                "disturbance_on": self.disturbance_on, "t": self.sample.t,
                "q_d": self.q_d.tolist(), "q": self.sample.q.tolist(),
                "tau": self.tau.tolist(), "d_hat": self.d_hat.tolist(),
                "saturated": self.saturated.tolist()}

    def timing(self) -> dict[str, float]:
        """The real-time figures: the session's periods run and their start lateness
        p50/p99/max [µs] (from the histogram); overruns and skipped periods since the arm was
        last started."""
        h = self.histogram
        return {"periods": self.periods, "overruns": self.overruns, "skipped": self.skipped,
                "jitter_p50_us": h.percentile(50), "jitter_p99_us": h.percentile(99),
                "jitter_max_us": h.percentile(100)}

    def drain(self) -> tuple[list[list[float]], list[str]]:
        """The telemetry rows and events kept since the last drain. A row is
        [t, q_d (n), q (n), τ (n), d̂ (n), d_true (n, NaN without one)]."""
        rows, events = self.rows, list(self.events)
        self.rows = []
        self.events.clear()
        return rows, events

    def event(self, text: str) -> None:
        """Record an event (and journal it) for the next drain."""
        line = f"{self.sample.t:8.3f} s  {text}"
        self.events.append(line)
        if self.journal is not None:
            self.journal.write(f"{time.time():.6f} {line}\n")
            self.journal.flush()

    # -- one period -----------------------------------------------------------------------------
    def step(self) -> None:
        """One period: the law when enabled (RUNNING, HOLD), a reading when not."""
        if self.law is None:
            if self.realtime:
                time.sleep(1.0 / IDLE_HZ)
            with contextlib.suppress(BackendError):
                self.sample = self.backend.read()
            return
        try:
            self._control_period()
        except SafetyStop as stop:
            self.fail(stop.reason, str(stop))
        except (LinkLostError, BackendTimeoutError) as exc:
            self.fail("link_lost", str(exc))
        except BackendError as exc:
            self.fail("device_fault", f"{type(exc).__name__}: {exc}")

    def _control_period(self) -> None:
        law, supervisor = self.law, self.supervisor
        assert law is not None and self.reference is not None
        if self.clock is not None:
            overruns = self.clock.overruns
            self._slot = self.clock.wait(self._slot)
            self._lateness.append(self.clock.lateness_us[-1])
            self.histogram.add(self.clock.lateness_us[-1])
            self.overruns, self.skipped = self.clock.overruns, self.clock.skipped
            supervisor.period_timing(self.clock.overruns > overruns)
        interval = self.dt
        if self._new_sample:
            self.sample = self.backend.read()
            interval = sample_interval(self.sample.t - law.t_sample, self.dt,
                                       supervisor.safety.max_stall_s)
        self.q_d, tau = law.period(self.sample, interval, self.reference, self._new_sample)
        self._new_sample = True
        self.backend.write(tau)
        self.saturated = np.abs(tau) >= supervisor.safety.torque_limit * (1 - 1e-9)
        self.tau, self.d_hat = tau, law.d_hat
        if self.periods % self.decimate == 0:
            truth = self.backend.true_disturbance()
            self.rows.append([self.sample.t, *self.q_d.tolist(), *self.sample.q.tolist(),
                              *tau.tolist(), *law.d_hat.tolist(),
                              *(truth.tolist() if truth is not None
                                else [math.nan] * len(tau))])
        self.periods += 1
        self._slot += 1

    # -- stops ----------------------------------------------------------------------------------
    def fail(self, reason: str, message: str) -> None:
        """A named stop: latch it, the safe stop of ``stop_arm`` (hold or yield, then disable;
        disable at once where that is the rule), then FAULT — or E-STOP for "estop"."""
        self.supervisor.latch(SafetyStop(reason, message))
        self.event(f"stop: {reason} ({stop_action(reason)}): {message}")
        action, travel = stop_arm(self.backend, self.law, self.supervisor.safety, reason,
                                  self.config.rate_hz, self.realtime)
        self.law = self.reference = self.clock = None
        self.state = "E-STOP" if reason == "estop" else "FAULT"
        self.reason, self.message = reason, message
        moved = "" if travel is None else \
            f", the joints moved at most {np.max(np.abs(travel)) * 1e3:.1f} mrad"
        self.event(f"arm disabled after the {action}{moved}")

    def estop(self) -> None:
        """Outputs off now, latched until ``reset``; again while E-STOP: outputs off again,
        the same stop (a dashboard's key can arrive twice: from its input thread and from its
        binding)."""
        with contextlib.suppress(BackendError):
            self.backend.disable()
        if self.state != "E-STOP":
            self.fail("estop", "E-stop pressed")

    def quit(self) -> None:
        """The safe stop of a completed run (a controlled hold, then disable); the session
        ends."""
        if self.law is not None:
            stop_arm(self.backend, self.law, self.supervisor.safety, "completed",
                     self.config.rate_hz, self.realtime)
        self.law = self.reference = self.clock = None
        if self.state in ("RUNNING", "HOLD"):
            self.state = "DISABLED"
        self.event("quit: arm disabled")
        self.finished = True

    # -- commands -------------------------------------------------------------------------------
    def apply(self, command: str, *args: Any) -> None:
        """Run one command between two periods: start_stop, estop, reset, controller,
        observer, reference, jog (joint index, ±1), home, gripper, disturbance, quit. A
        command the arm's state refuses, or a reference that would leave the soft limits, is
        an event, never an exception."""
        try:
            getattr(self, f"_cmd_{command}")(*args)
        except SafetyStop as stop:
            self.event(f"refused: {stop}")
        except AutarepError as exc:
            self.event(f"refused: {exc}")

    def _cmd_start_stop(self) -> None:
        if self.state in ("E-STOP", "FAULT"):
            self.event(f"{self.state}: reset first (r)")
        elif self.state == "RUNNING":
            self._replan("hold", "hold")
            self.state = "HOLD"
            self.event("hold the measured pose")
        elif self.state == "HOLD":
            self._replan(self.reference_kind, self.reference_kind)
            self.state = "RUNNING"
            self.event(f"run {self.reference_kind}")
        else:
            self._enable()

    def _enable(self) -> None:
        supervisor = self.supervisor
        supervisor.start_run()
        supervisor.safety.check_state(self.backend.read())
        self._plan(self.reference_kind, self.reference_kind, self.backend.read())  # refuse now
        self.backend.enable()
        self.sample = self.backend.read()
        self.law = ControlLaw(self.model, self._controller(), self._observer(), supervisor,
                              self.sample, self.dt, self.friction, self.known_friction)
        self.reference = self._plan(self.reference_kind, self.reference_kind, self.sample)
        self.clock = (PeriodClock(self.dt, supervisor.safety.max_stall_s, keep=1,
                                  spin_s=self.spin_s) if self.realtime else None)
        self._slot, self._new_sample = 0, False
        self.state = "RUNNING"
        self.reason = self.message = ""
        self.event(f"start: {self.controller_type} + {self.observer_type}, "
                    f"{self.reference_kind}")

    def _cmd_estop(self) -> None:
        self.estop()

    def _cmd_reset(self) -> None:
        latched = self.supervisor.reset()
        if self.state in ("E-STOP", "FAULT"):
            self.state = "DISABLED"
        self.reason = self.message = ""
        self.event("reset: " + (f"cleared {latched.reason}" if latched else "nothing latched"))

    def _cmd_controller(self, kind: str | None = None) -> None:
        self.controller_type = kind or _next(CONTROLLER_KINDS, self.controller_type)
        if self.law is not None:
            self.law.switch(controller=self._controller())
        self.event(f"controller → {self.controller_type}")

    def _cmd_observer(self, kind: str | None = None) -> None:
        self.observer_type = kind or _next(OBSERVER_KINDS, self.observer_type)
        if self.law is not None:
            self.law.switch(observer=self._observer())
        self.event(f"observer → {self.observer_type}")

    def _cmd_reference(self, kind: str | None = None) -> None:
        kind = kind or _next(self.reference_kinds, self.reference_kind)
        if kind not in self.reference_kinds:
            self.event(f"reference: no '{kind}' here (the choices: "
                       f"{', '.join(self.reference_kinds)})")
            return
        if self.state == "RUNNING":
            self._replan(kind, kind)
        self.reference_kind = kind
        self.event(f"reference → {kind}")

    def _cmd_jog(self, joint: int, sign: int) -> None:
        if self.law is None or self.reference is None:
            self.event("jog: start the arm first (s)")
            return
        target = self.reference(self.sample.t)[0].copy()
        low, high = self._soft_limits()
        target[joint] = min(max(target[joint] + math.copysign(JOG_RAD, sign), low[joint]),
                            high[joint])
        self._move_to(target, JOG_S, "jog")
        self.event(f"jog {self.backend.joint_names[joint]} → {target[joint]:+.3f} rad")

    def _cmd_home(self) -> None:
        if self.law is None:
            self.event("home: start the arm first (s)")
            return
        low, high = self._soft_limits()
        home = np.minimum(np.maximum(np.zeros_like(low), low), high)
        distance = float(np.max(np.abs(home - self.sample.q)))
        self._move_to(home, max(1.0, 1.875 * distance / HOME_SPEED_RAD_S), "home")
        self.event("home")

    def _cmd_gripper(self) -> None:
        self.backend.set_gripper(0.0 if self.gripper_open else 1.0)
        self.gripper_open = not self.gripper_open
        self.event("gripper " + ("open" if self.gripper_open else "closed"))

    def _cmd_disturbance(self) -> None:
        if not self.backend.set_disturbance_injection(not self.disturbance_on):
            self.event("disturbance: this backend injects none (a real arm's are real)")
            return
        self.disturbance_on = not self.disturbance_on
        self.event("injected disturbance " + ("on" if self.disturbance_on else "off"))

    def _cmd_quit(self) -> None:
        self.quit()

    # -- references -----------------------------------------------------------------------------
    def _soft_limits(self) -> tuple[np.ndarray, np.ndarray]:
        """Where jog and home targets may lie [rad]: APPROACH_RAD inside the soft limits, so
        that the overshoot of a move never trips the joint-limit stop."""
        margin = self.config.safety.margin_rad + APPROACH_RAD
        return self.robot.lower + margin, self.robot.upper - margin

    def _spec(self, kind: str) -> TrajectorySpec:
        """The experiment's own reference of this kind, else the dashboard's default."""
        if kind == self.config.trajectory.kind:
            return self.config.trajectory
        n = len(self.backend.joint_names)
        values = {"amplitude_rad": 0.0, "rate_rad_s": 0.0, "frequency_hz": 0.0,
                  **DEFAULT_REFERENCES[kind]}
        return TrajectorySpec(kind="step" if kind == "hold" else kind,
                              amplitude_rad=np.full(n, values["amplitude_rad"]),
                              rate_rad_s=np.full(n, values["rate_rad_s"]),
                              frequency_hz=np.full(n, values["frequency_hz"]),
                              start_s=0.0, move_s=values.get("move_s", 1.0))

    def _plan(self, kind: str, name: str, state: JointState) -> Reference:
        """A reference of ``kind`` from the pose of ``state``, checked against the soft limits
        and the tracking limit (ConfigError)."""
        spec = self._spec(kind)
        hold_after = RAMP_S if kind == "ramp" else math.inf
        horizon = RAMP_S if kind == "ramp" else self.config.duration_s   # what the checks see
        where = f"reference '{name}'"
        check_within_soft_limits(spec, state.q, self.robot, self.config.safety.margin_rad,
                                 horizon, where)
        check_step_within_tracking_limit(spec, self.config.safety.tracking_error_limit,
                                         self.backend.joint_names, where)
        check_within_speed_limit(spec, self.robot, horizon, where, state.q)
        check_within_drive_envelope(spec, state.q, self.robot, horizon, where)
        return Reference(Trajectory(spec, state.q), state.t, name, hold_after)

    def _replan(self, kind: str, name: str) -> None:
        if self.law is None:
            return
        self.reference = self._plan(kind, name, self.sample)
        self.law.switch()

    def _move_to(self, target: np.ndarray, move_s: float, name: str) -> None:
        """A quintic move from the measured pose to ``target`` [rad] in move_s [s]."""
        spec = dataclasses.replace(self._spec("quintic"), kind="quintic",
                                   amplitude_rad=target - self.sample.q, move_s=move_s)
        check_within_soft_limits(spec, self.sample.q, self.robot, self.config.safety.margin_rad,
                                 move_s, f"reference '{name}'")
        check_within_speed_limit(spec, self.robot, move_s, f"reference '{name}'",
                                 self.sample.q)
        check_within_drive_envelope(spec, self.sample.q, self.robot, move_s,
                                    f"reference '{name}'")
        self.reference = Reference(Trajectory(spec, self.sample.q), self.sample.t, name)
        assert self.law is not None
        self.law.switch()
        self.state = "RUNNING"

    def _controller(self) -> Controller:
        return dataclasses.replace(self.config, controller_type=self.controller_type) \
            .make_controller()

    def _observer(self) -> Observer:
        return dataclasses.replace(self.config, observer_type=self.observer_type).make_observer()


def _next(kinds: tuple[str, ...], current: str) -> str:
    return kinds[(kinds.index(current) + 1) % len(kinds)] if current in kinds else kinds[0]
