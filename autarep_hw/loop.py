"""The control loop: a fixed period, each period read → observe → control → safety → write → log
(control includes ``commit``: the controller learns which joints the clamp saturated). The model
is evaluated once per period at the measured state (``RobotModel.terms``: M, C, g) and the same
terms go to the observer and the controller.

Simulated time runs as fast as the code allows; real time paces each period on the wall clock
(sleep, then spin for the last ``SPIN_S``), measures every period, and counts overruns (a period
that started after its deadline had already passed by a whole period; the schedule then restarts
from now instead of bursting to catch up). Any fault ends the run with a named safe stop: the
backend is disabled, and the log kept so far stays readable.
"""

from __future__ import annotations

import contextlib
import signal
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field

import numpy as np

from autarep_hw.backend import Backend, JointState
from autarep_hw.controllers import Controller
from autarep_hw.errors import BackendError, BackendTimeoutError, LinkLostError
from autarep_hw.model import RobotModel
from autarep_hw.observers import Observer
from autarep_hw.runlog import RunLog
from autarep_hw.safety import Safety, SafetyStop
from autarep_hw.trajectory import Trajectory

# time.sleep on the shared VM this was tuned on wakes late by 160 µs (median), 270 µs (p99) and
# up to ~2 ms; spinning the last 0.9 ms keeps all but the worst wake-ups out of the period
# (1 kHz period jitter p99 over 8 runs of 3 s: 0.1–109 µs, against 5–525 µs with 0.4 ms).
# The cost: at 1 kHz the loop keeps one core busy.
SPIN_S = 0.0009
INTERRUPTED = "interrupted by the user (Ctrl-C)"


class WallClockPacer:
    """Starts each period on the wall clock: sleep until ``SPIN_S`` before the deadline, then
    spin. A period that starts more than a whole period late is an overrun: counted, and the
    schedule restarts from now. Measured periods [µs] are kept for the jitter figures."""

    def __init__(self, dt: float) -> None:
        self.dt = dt
        self.deadline = time.perf_counter()
        self.last_start: float | None = None
        self.overruns = 0
        self.period_us: list[float] = []

    def wait(self) -> None:
        now = time.perf_counter()
        if now - self.deadline > self.dt:
            self.overruns += 1
            self.deadline = now
        else:
            remaining = self.deadline - now
            if remaining > SPIN_S:
                time.sleep(remaining - SPIN_S)
            while time.perf_counter() < self.deadline:
                pass
            now = time.perf_counter()
        if self.last_start is not None:
            self.period_us.append((now - self.last_start) * 1e6)
        self.last_start = now
        self.deadline += self.dt


@dataclass
class LoopResult:
    cycles: int = 0
    stop_reason: str = "completed"
    message: str = ""
    overruns: int = 0
    period_us: list[float] = field(default_factory=list)
    wall_s: float = 0.0

    def jitter_us(self, percentile: float, period_s: float) -> float:
        """Percentile of |measured period − nominal period| [µs]; 0 without measurements."""
        if not self.period_us:
            return 0.0
        dev = np.abs(np.array(self.period_us) - period_s * 1e6)
        return float(np.percentile(dev, percentile))


@dataclass
class Snapshot:
    """What a watcher (dashboard, progress) sees after each period."""

    k: int
    t: float
    state: JointState
    q_d: np.ndarray
    tau: np.ndarray
    d_hat: np.ndarray


@contextlib.contextmanager
def interrupt_as_flag() -> Iterator[Callable[[], bool]]:
    """While the loop runs in the main thread, Ctrl-C (SIGINT) sets a flag instead of raising
    KeyboardInterrupt wherever the code happens to be (mid log write, mid serial frame); the loop
    checks the flag once per period. Yields the check."""
    flag = threading.Event()
    if threading.current_thread() is not threading.main_thread():
        yield flag.is_set
        return
    previous = signal.signal(signal.SIGINT, lambda signum, frame: flag.set())
    try:
        yield flag.is_set
    finally:
        signal.signal(signal.SIGINT, previous)


def run_loop(backend: Backend, robot: RobotModel, controller: Controller, observer: Observer,
             trajectory: Trajectory, safety: Safety, log: RunLog, *, rate_hz: float,
             cycles: int, realtime: bool, first_state: JointState,
             on_period: Callable[[Snapshot], None] | None = None) -> LoopResult:
    """Run ``cycles`` periods; returns how it ended. The backend is disabled on every exit.
    ``robot`` is the nominal model (the loop evaluates its own clone)."""
    dt = 1.0 / rate_hz
    model = robot.clone()
    result = LoopResult()
    tau_prev = np.zeros(len(backend.joint_names))
    wall_start = time.perf_counter()
    pacer = WallClockPacer(dt) if realtime else None
    with interrupt_as_flag() as interrupted:
        try:
            backend.enable()
            state = first_state
            controller.reset(state.q)
            terms = model.terms(state.q, state.qd)
            d_hat = observer.reset(terms)
            for k in range(cycles):
                if interrupted():
                    result.stop_reason, result.message = "interrupted", INTERRUPTED
                    break
                if pacer is not None:
                    pacer.wait()
                t = k * dt
                if k > 0:
                    state = backend.read()
                safety.check_state(state)
                if k > 0:
                    terms = model.terms(state.q, state.qd)
                    d_hat = observer.update(terms, tau_prev)
                q_d, qd_d, qdd_d = trajectory(t)
                tau_ctrl = controller.torque(terms, q_d, qd_d, qdd_d)
                tau, saturated = safety.clamp(tau_ctrl - d_hat)
                controller.commit(saturated)
                safety.check_tracking(q_d, state.q)
                backend.write(tau)
                tau_prev = tau
                log.append(t, q_d, state.q, state.qd, tau, d_hat, backend.true_disturbance())
                result.cycles = k + 1
                if on_period is not None:
                    on_period(Snapshot(k, t, state, q_d, tau, d_hat))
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
            if pacer is not None:
                result.overruns, result.period_us = pacer.overruns, pacer.period_us
            try:
                if not backend.closed:
                    backend.disable()
            except BackendError:
                pass        # the link is gone; the device's own watchdog takes over
            log.flush()
    return result
