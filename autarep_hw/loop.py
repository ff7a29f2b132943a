"""The control loop: each period read → observe → control → safety → write → log (control
includes ``commit``: the controller learns which joints the clamp saturated). The model is
evaluated once per period at the measured state (``RobotModel.terms``: M, C, g) and the same
terms go to the observer and the controller.

Time is the sample's own: each period uses the time at which its measurement was taken
(``JointState.t``, the device's clock where there is one) for the reference and the log, and the
measured interval since the previous sample for the observer and the controller's integral. In
lockstep (the simulated arm) that is the period count times the period; in real time it is what
the clock says, so a period stretched by a stall is integrated as long as it really was and the
reference never lags the arm. The observer is given the torque that acted over that interval:
``JointState.tau_applied`` where the backend reports it (the servo bridge latches each sample as
a Command starts, so it is the command before the last), else the last command written. Paired
with the wrong command, a one-period sample-to-torque delay costs the observers dearly (SMC +
momentum DO, 0.3 rad sine at 500 Hz on the simulated arm with [plant] delay_s = 2 ms: 2.6 % max
error unpaired, 0.34 % paired; 0.10 % without the delay).

Real time (``PeriodClock``): period k is due at start + k·Δt; the loop sleeps, then spins for
the last ``SPIN_S`` (``FIFO_SPIN_S`` under SCHED_FIFO). A period that is more than a whole
period late is an overrun: the periods whose slots have passed are skipped (never replayed in a
burst; counted in ``skipped``) and the loop carries on at the slot it is in. A stall longer
than ``[safety] max_stall_s`` — measured on the host's clock, or as the time between two
samples on the device's — is the named stop ``overrun``, and so are too many late periods in a
row or in a window (the supervisor's bounds).

Every run ends with a safe stop (``stop_arm``; docs/safety.md), also a completed one: a
controlled hold of the pose, or a yield after a collision, for ``[safety] stop_hold_s``, then
the outputs off — at once when the arm can no longer be commanded. The supervisor latches every
stop but the user's own; the log kept so far stays readable. Ctrl-C, SIGTERM and SIGHUP, and a
``StopFlag`` request from another thread, end the run between two periods.
"""

from __future__ import annotations

import collections
import contextlib
import gc
import math
import signal
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from autarep_hw.backend import Backend, JointState
from autarep_hw.collision import CollisionResidual
from autarep_hw.controllers import Controller
from autarep_hw.errors import BackendError, BackendTimeoutError, LinkLostError
from autarep_hw.model import RobotModel
from autarep_hw.observers import Observer
from autarep_hw.runlog import RunLog
from autarep_hw.safety import Safety, SafetyStop, Supervisor
from autarep_hw.scheduling import fifo_priority, granted
from autarep_hw.sequence import GripperSequence
from autarep_hw.stop_reasons import DISABLE_AT_ONCE
from autarep_hw.trajectory import Reference, Trajectory

# time.sleep on the shared VM this was tuned on wakes late by 160 µs (median), 270 µs (p99) and
# up to ~2 ms; spinning the last 0.9 ms keeps all but the worst wake-ups out of the period
# (1 kHz period jitter p99 over 8 runs of 3 s: 0.1–109 µs, against 5–525 µs with 0.4 ms).
# The cost: at 1 kHz the loop keeps one core busy.
SPIN_S = 0.0009
# under SCHED_FIFO (autarep_hw.scheduling) a 0.5 ms sleep woke late by 15–29 µs (median), 33–64 µs
# (p99), 121–360 µs at most (3000 sleeps, quiet and with two CPU-bound processes beside it): a
# shorter spin keeps the loop's share of its core far from the kernel's real-time throttle
# (95 % of each second by default), which would stall a loop that spins 90 % of each period
FIFO_SPIN_S = 0.0004
# the time constant [s] with which a switch's torque offset decays (ControlLaw.switch): short
# against the motion, long against a period
BUMPLESS_S = 0.1
# the friction feed-forward's sign(q̇_d), smoothed over this speed [rad/s]: a reference that
# comes to rest does not flip a Coulomb torque on and off
FEEDFORWARD_SMOOTHING_RAD_S = 0.01
# a measured interval this close to the nominal period is the nominal period: below any device
# clock's resolution (the servo bridge counts µs), it is the rounding of summed doubles
SAME_PERIOD_S = 1e-7
INTERRUPTED = "interrupted by the user (Ctrl-C)"


class PeriodClock:
    """The real-time schedule: period k is due at ``start + k·dt`` [s, perf_counter].

    ``wait(k, end)`` returns the period to run now: k itself, after sleeping until it is due;
    or, when k's slot (and maybe more) has already passed by more than a whole period, the
    period whose slot it is now — the passed ones are skipped and counted, one overrun per
    event. Slots at or past ``end`` (the run's length in periods) are not the run's: a stall
    across the end counts only the run's own slots, and returns ``end``.
    A stall longer than ``max_stall_s`` raises ``SafetyStop("overrun")``. ``lateness_us`` keeps
    how late each period started after its slot [µs], for the jitter figures (the last
    ``keep`` periods; all without). ``spin_s``: how long before each deadline it stops sleeping
    and spins [s].
    """

    def __init__(self, dt: float, max_stall_s: float, keep: int | None = None,
                 spin_s: float = SPIN_S) -> None:
        self.dt = dt
        self.max_stall_s = max_stall_s
        self.spin_s = spin_s
        self.start = time.perf_counter()
        self.overruns = 0
        self.skipped = 0
        self.longest_stall_s = 0.0
        self.lateness_us: collections.deque[float] = collections.deque(maxlen=keep)

    def wait(self, k: int, end: int | None = None) -> int:
        due = self.start + k * self.dt
        now = time.perf_counter()
        late = now - due
        if late > self.dt:
            self.longest_stall_s = max(self.longest_stall_s, late)
            if late > self.max_stall_s:
                raise SafetyStop("overrun", f"the loop stalled for {late * 1e3:.1f} ms, longer "
                                 f"than [safety] max_stall_s = {self.max_stall_s * 1e3:g} ms")
            passed = int(late // self.dt)
            if end is not None:
                passed = min(passed, end - k)
            self.overruns += 1
            self.skipped += passed
            k += passed
            due += passed * self.dt
        else:
            remaining = due - now
            if remaining > self.spin_s:
                time.sleep(remaining - self.spin_s)
            while time.perf_counter() < due:
                pass
            now = time.perf_counter()
        self.lateness_us.append((now - due) * 1e6)
        return k


@dataclass
class LoopResult:
    """How a run ended. ``cycles``: periods run (logged); ``skipped``: periods skipped after
    overruns; ``lateness_us``: how late each period started after its slot [µs] (real time)."""

    cycles: int = 0
    stop_reason: str = "completed"
    message: str = ""
    overruns: int = 0
    skipped: int = 0
    longest_stall_s: float = 0.0
    lateness_us: list[float] = field(default_factory=list)
    wall_s: float = 0.0
    stop_action: str = "none"              # "hold", "yield", "disable" or "none" (stop_arm)
    stop_travel_rad: np.ndarray | None = None       # each joint's motion during the stop [rad]
    # in real time, the class the loop ran in (autarep_hw.scheduling.fifo_priority: e.g.
    # "SCHED_FIFO 40", or "the normal class: …why…"); None in lock-step
    scheduling: str | None = None

    def jitter_us(self, percentile: float) -> float:
        """Percentile of the periods' start lateness [µs]; 0 without measurements."""
        if not self.lateness_us:
            return 0.0
        return float(np.percentile(np.array(self.lateness_us), percentile))


@dataclass
class Snapshot:
    """What a watcher (dashboard, progress) sees after each period: k the period's slot,
    t [s] the measured time of its sample since the run's first; the collision residual
    [N·m] where the run keeps one (``[safety] collision_residual_nm``), with ``armed`` and
    its phase (``transient``: autarep_hw.collision)."""

    k: int
    t: float
    state: JointState
    q_d: np.ndarray
    tau: np.ndarray
    d_hat: np.ndarray
    residual: np.ndarray | None = None
    armed: bool = False
    transient: bool = False


class StopFlag:
    """A stop asked for from outside the loop (a signal, the dashboard's keys): the loop checks
    it once per period and ends the run with the reason given. Thread-safe; the first request
    wins."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._request: tuple[str, str] | None = None

    def request(self, reason: str, message: str) -> None:
        with self._lock:
            if self._request is None:
                self._request = (reason, message)

    def pending(self) -> tuple[str, str] | None:
        return self._request


# signal → (stop_reason, message); SIGHUP (the terminal went away) is treated like SIGTERM
SIGNAL_STOPS = {signal.SIGINT: ("interrupted", INTERRUPTED),
                signal.SIGTERM: ("terminated", "terminated by SIGTERM"),
                signal.SIGHUP: ("terminated", "terminated by SIGHUP")}


@contextlib.contextmanager
def signals_as_stop(flag: StopFlag) -> Iterator[None]:
    """While the loop runs in the main thread, Ctrl-C (SIGINT), SIGTERM and SIGHUP request a
    safe stop on ``flag`` instead of raising or killing wherever the code happens to be (mid log
    write, mid serial frame); the loop checks the flag once per period."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    def handler(signum: int, _frame: object) -> None:
        flag.request(*SIGNAL_STOPS[signal.Signals(signum)])

    previous: dict[signal.Signals, Any] = {signum: signal.signal(signum, handler)
                                           for signum in SIGNAL_STOPS}
    try:
        yield
    finally:
        for signum, old in previous.items():
            signal.signal(signum, old)


@contextlib.contextmanager
def collector_frozen(frozen: bool) -> Iterator[None]:
    """With ``frozen``: collect once, then move every object into the collector's permanent
    generation for the run (``gc.freeze``), so no collection pass has to walk the ~100 000
    objects the imports left — measured here, a full pass over them takes 24 ms and a
    generation-1 pass 0.6 ms, both far beyond a period's slack. Objects made during the run are
    still collected."""
    if not frozen:
        yield
        return
    gc.collect()
    gc.freeze()
    try:
        yield
    finally:
        gc.unfreeze()


class ControlLaw:
    """One period of the control law, shared by a run, its controlled stop and the live loop
    (``autarep_hw.session``): the model at the measured state, the observer (when there is a
    new sample), the controller on the reference, the supervisor's command limits, anti-windup.
    Keeps the last terms and d̂.

    ``friction`` ([controller] friction_feedforward): the friction of the reference's velocity
    q̇_d, F_c·tanh(q̇_d / FEEDFORWARD_SMOOTHING_RAD_S) + F_v·q̇_d, is added to the command, and
    taken out of the torque the observer is given: the friction model is part of the plant
    model then, and the observer estimates only what it leaves (else the two would cancel the
    friction twice).

    With ``[safety] collision_residual_nm`` the law keeps the collision residual
    (``autarep_hw.collision``), ``known_friction`` its friction model (Coulomb [N·m],
    viscous [N·m·s/rad]; None: the robot file's nominal).

    Bumpless switching (``switch``): a new controller, observer or reference takes over between
    two periods from the measured state, and the difference between the torque it asks for and
    the torque last written is carried as an offset that decays with ``BUMPLESS_S``, so the
    torque does not jump."""

    def __init__(self, model: RobotModel, controller: Controller, observer: Observer,
                 supervisor: Supervisor, state: JointState, dt: float,
                 friction: tuple[np.ndarray, np.ndarray] | None = None,
                 known_friction: tuple[np.ndarray, np.ndarray] | None = None) -> None:
        self.model, self.controller, self.observer = model, controller, observer
        self.supervisor, self.dt = supervisor, dt
        self.friction = friction                      # (Coulomb [N·m], viscous [N·m·s/rad])
        self.feedforward: np.ndarray | None = None    # the last friction feed-forward [N·m]
        controller.reset(state.q)
        self.terms = model.terms(state.q, state.qd)
        self.d_hat = observer.reset(self.terms)
        self.residual: CollisionResidual | None = None
        if supervisor.safety.collision_residual is not None:
            self.residual = CollisionResidual(model, dt, known_friction)
            self.residual.reset(self.terms)
        self.t_sample = state.t                       # the last sample observed [s]
        self.offset: np.ndarray | None = None         # the bumpless offset [N·m], shape (n,)
        self._take_over = False

    def switch(self, controller: Controller | None = None,
               observer: Observer | None = None) -> None:
        """From the next period on, use this controller and/or observer (started at the last
        sample) — or, with neither, the same law on a new reference — taking over bumplessly
        from the torque last written."""
        if controller is not None:
            controller.reset(self.terms.q)
            self.controller = controller
        if observer is not None:
            self.d_hat = observer.reset(self.terms)
            self.observer = observer
        self._take_over = True

    def observe(self, state: JointState, interval: float) -> None:
        """A new sample, interval [s] after the previous one (0: the same sample again)."""
        if interval > 0.0:
            self.t_sample = state.t
            self.terms = self.model.terms(state.q, state.qd)
            applied = (self.supervisor.last_command if state.tau_applied is None
                       else state.tau_applied)
            seen = applied if self.feedforward is None else applied - self.feedforward
            self.d_hat = self.observer.update(self.terms, seen, interval)  # the law's own τ
            if self.residual is not None:
                self.residual.update(self.terms, applied, interval)

    def command(self, q_d: np.ndarray, qd_d: np.ndarray, qdd_d: np.ndarray,
                interval: float) -> np.ndarray:
        """The torque to write [N·m] for this reference, within the supervisor's limits."""
        tau_req = self.controller.torque(self.terms, q_d, qd_d, qdd_d) - self.d_hat
        if self.friction is not None:
            coulomb, viscous = self.friction
            self.feedforward = coulomb * np.tanh(qd_d / FEEDFORWARD_SMOOTHING_RAD_S) \
                + viscous * qd_d
            tau_req = tau_req + self.feedforward
        if self._take_over:
            self.offset, self._take_over = self.supervisor.last_command - tau_req, False
        if self.offset is not None:
            tau_req = tau_req + self.offset
            self.offset = self.offset * math.exp(-interval / BUMPLESS_S)
        tau, limited = self.supervisor.command(tau_req, interval)
        self.controller.commit(limited, interval)
        return tau

    def period(self, state: JointState, interval: float, reference: Reference,
               new_sample: bool) -> tuple[np.ndarray, np.ndarray]:
        """The checks and the law for one period on ``state`` (``new_sample``: observe it
        first), interval [s] after the previous sample: returns (q_d, τ) [rad, N·m], τ for
        the caller to write. Raises SafetyStop."""
        self.supervisor.check_state(state, self.dt, interval)
        if new_sample:
            self.observe(state, interval)
        safety = self.supervisor.safety
        safety.check_collision(self.d_hat)
        q_d, qd_d, qdd_d = reference(state.t)
        if self.residual is not None:
            transient = self.residual.track(q_d - state.q)
            if self.residual.armed:
                safety.check_collision_residual(self.residual.residual, transient)
        tau = self.command(q_d, qd_d, qdd_d, interval)
        safety.check_tracking(q_d, state.q)
        return q_d, tau


def run_loop(backend: Backend, robot: RobotModel, controller: Controller, observer: Observer,
             trajectory: Trajectory, supervisor: Supervisor, log: RunLog, *, rate_hz: float,
             cycles: int, realtime: bool,
             on_period: Callable[[Snapshot], None] | None = None,
             stop_flag: StopFlag | None = None,
             friction: tuple[np.ndarray, np.ndarray] | None = None,
             known_friction: tuple[np.ndarray, np.ndarray] | None = None,
             priority: int = 0, sequence: GripperSequence | None = None) -> LoopResult:
    """Run the periods 0 … cycles − 1 (in real time some may be skipped); returns how it ended.
    Every exit ends with the safe stop (``stop_arm``) and every stop but the user's own latches
    ``supervisor``; a latched supervisor refuses to start. ``robot`` is the model the laws use
    (the loop evaluates its own clone); ``friction``: a friction feed-forward, and
    ``known_friction`` the friction model of the collision residual (ControlLaw). In real time
    the loop, its safe stop included, runs under SCHED_FIFO at ``priority`` where the system
    allows it (``autarep_hw.scheduling``; 0: the normal class). ``sequence``: the gripper
    actions of a waypoints reference (``autarep_hw.sequence``), advanced before each period's
    command.
    The first period starts from the state read right after enabling."""
    dt = 1.0 / rate_hz
    model = robot.clone()
    safety = supervisor.safety
    result = LoopResult()
    flag = stop_flag if stop_flag is not None else StopFlag()
    wall_start = time.perf_counter()
    law: ControlLaw | None = None
    with signals_as_stop(flag), collector_frozen(realtime), \
            fifo_priority(priority if realtime else 0) as scheduling:
        result.scheduling = scheduling if realtime else None
        clock: PeriodClock | None = None
        try:
            supervisor.start_run()
            # never enable an arm that is faulted or outside its limits
            safety.check_state(backend.read())
            backend.enable()
            state = backend.read()
            law = ControlLaw(model, controller, observer, supervisor, state, dt, friction,
                             known_friction)
            # the schedule starts now: enabling (two round trips on the bridge) is not a stall
            spin = FIFO_SPIN_S if granted(scheduling) else SPIN_S
            clock = PeriodClock(dt, safety.max_stall_s, spin_s=spin) if realtime else None
            t_first = state.t
            reference = Reference(trajectory, t_first)
            interval = dt                  # the first period integrates one nominal period
            k = 0                          # this period's slot
            while k < cycles:
                requested = flag.pending()
                if requested is not None:
                    result.stop_reason, result.message = requested
                    break
                if clock is not None:
                    overruns = clock.overruns
                    k = clock.wait(k, cycles)
                    if k >= cycles:
                        break
                    # a period late because the device's reply is missing is the link's: its
                    # own bound names it link_lost (at 1 kHz the overrun rule came first)
                    supervisor.period_timing(clock.overruns > overruns
                                             and not backend.replies_missing)
                if result.cycles > 0:
                    state = backend.read()
                    interval = sample_interval(state.t - law.t_sample, dt,
                                               safety.max_stall_s)
                if sequence is not None:
                    sequence.advance(state, reference, interval, backend)
                q_d, tau = law.period(state, interval, reference, result.cycles > 0)
                t = law.t_sample - t_first
                backend.write(tau)
                log.append(t, q_d, state.q, state.qd, tau, law.d_hat, backend.true_disturbance())
                result.cycles += 1
                if on_period is not None:
                    residual = law.residual
                    on_period(Snapshot(k, t, state, q_d, tau, law.d_hat,
                                       None if residual is None else residual.residual,
                                       residual is not None and residual.armed,
                                       residual is not None and residual.transient))
                k += 1
        except SafetyStop as stop:
            result.stop_reason, result.message = stop.reason, str(stop)
        except (LinkLostError, BackendTimeoutError) as exc:
            result.stop_reason, result.message = "link_lost", str(exc)
        except BackendError as exc:        # a device fault, or the device refused the command
            result.stop_reason, result.message = "device_fault", f"{type(exc).__name__}: {exc}"
        except KeyboardInterrupt:          # outside the main thread Ctrl-C still raises
            result.stop_reason, result.message = "interrupted", INTERRUPTED
        finally:
            result.wall_s = time.perf_counter() - wall_start
            if clock is not None:
                result.overruns, result.skipped = clock.overruns, clock.skipped
                result.longest_stall_s = clock.longest_stall_s
                result.lateness_us = list(clock.lateness_us)
            log.flush()
            supervisor.latch(SafetyStop(result.stop_reason, result.message))
            result.stop_action, result.stop_travel_rad = stop_arm(
                backend, law, safety, result.stop_reason, rate_hz, realtime)
    return result


def stop_action(reason: str) -> str:
    """What the safe stop does after ``reason`` (docs/safety.md): "disable" at once when the arm
    can no longer be commanded or measured, or the user asked for exactly that; "yield" after a
    collision (the joints that hit something give way, the others hold) or a non-finite value
    (every joint gives way: the law's state is not trusted); else "hold" (a controlled stop)."""
    if reason in DISABLE_AT_ONCE:
        return "disable"
    return "yield" if reason in ("collision", "nonfinite") else "hold"


def yielding_joints(reason: str, law: ControlLaw, safety: Safety) -> np.ndarray:
    """Which joints give way during the stop (bool, shape (n,)): after a collision those whose
    disturbance estimate is beyond the threshold, after a non-finite value all, else none."""
    n = len(law.d_hat)
    if reason == "nonfinite":
        return np.ones(n, dtype=bool)
    hit = np.zeros(n, dtype=bool)
    if reason == "collision" and safety.collision_threshold is not None:
        hit |= np.abs(law.d_hat) > safety.collision_threshold
    if reason == "collision" and law.residual is not None and safety.collision_residual is not None:
        hit |= np.abs(law.residual.residual) > safety.residual_bound(law.residual.transient)[0]
    return hit


def stop_arm(backend: Backend, law: ControlLaw | None, safety: Safety, reason: str, rate_hz: float,
             realtime: bool) -> tuple[str, np.ndarray | None]:
    """The safe stop at the end of every run, for an arm that falls under gravity: for
    ``stop_hold_s`` each joint either **holds** — the run's own controller and observer on a
    reference frozen at the pose measured at the stop (the observer keeps cancelling the load)
    — or **yields** (``yielding_joints``) — τ = g(q) − K q̇, K = 2π·stop_damping_hz·diag M(q), no
    position feedback and no disturbance estimate; within the torque limits; then disable.
    Returns the action ("hold", "yield", "disable"; "none": the backend was closed) and how far
    each joint moved during it [rad] (None without one). Never raises a BackendError (on a lost
    link the device's own watchdog takes over)."""
    if backend.closed:
        return "none", None
    action = stop_action(reason)
    travel = None
    if law is None or not backend.enabled or safety.stop_hold_s <= 0.0:
        action = "disable"
    with contextlib.suppress(BackendError):
        if law is not None and action != "disable":
            travel = _stop_motion(backend, law, safety, yielding_joints(reason, law, safety),
                                  rate_hz, realtime)
    with contextlib.suppress(BackendError):
        backend.disable()
    return (action if travel is not None else "disable"), travel


def _stop_motion(backend: Backend, law: ControlLaw, safety: Safety, yielding: np.ndarray,
                 rate_hz: float, realtime: bool) -> np.ndarray | None:
    """``stop_hold_s`` of the stop at ``rate_hz``, the ``yielding`` joints giving way; how far
    each joint moved [rad], or None when the measurement is unusable (not finite, or a device
    fault)."""
    dt = 1.0 / rate_hz
    kd = 2.0 * math.pi * safety.stop_damping_hz
    clock = PeriodClock(dt, math.inf) if realtime else None
    start = backend.read().q.copy()
    zero = np.zeros_like(start)
    for k in range(round(safety.stop_hold_s * rate_hz)):
        if clock is not None:
            clock.wait(k)
        state = backend.read()
        if state.status.faults or not (np.all(np.isfinite(state.q))
                                       and np.all(np.isfinite(state.qd))):
            return None
        if yielding.all():
            terms = law.model.terms(state.q, state.qd)
        else:
            interval = max(state.t - law.t_sample, 0.0)
            law.observe(state, interval)
            terms = law.terms
            tau = law.command(start, zero, zero, interval)
        if yielding.any():
            give_way = terms.gravity - kd * terms.mass.diagonal() * state.qd
            give_way = np.minimum(np.maximum(give_way, -safety.torque_limit), safety.torque_limit)
            tau = give_way if yielding.all() else np.where(yielding, give_way, tau)
        backend.write(tau)
    return backend.read().q - start


def sample_interval(measured: float, dt: float, max_stall_s: float) -> float:
    """The time [s] between two samples as the laws integrate it: the nominal period when the
    measurement is that within ``SAME_PERIOD_S``; 0 for the same sample again. Longer than
    ``max_stall_s`` (the arm ran that long on one held command): SafetyStop("overrun")."""
    if abs(measured - dt) < SAME_PERIOD_S:
        return dt
    if not math.isfinite(measured) or measured < 0.0:
        raise SafetyStop("nonfinite", f"the device clock went backwards or is not finite "
                         f"({measured!r} s between samples)")
    if measured > max_stall_s:
        raise SafetyStop("overrun", f"{measured * 1e3:.1f} ms between two samples, longer than "
                         f"[safety] max_stall_s = {max_stall_s * 1e3:g} ms")
    return measured
