"""Where one period of ``autarep sim`` goes: each part of the loop timed inside one ordinary run
of the default scenario, beside the Pinocchio calls the part makes timed alone.

The parts are timed by wrapping their methods on the classes for the run (no second copy of the
loop): the simulated arm's ``_write`` (the plant's step, then its encoders and the velocity
estimate) and ``read`` (the sample handed to the loop), the model terms, the controller (law
and anti-windup commit), the observer, the supervisor's checks and command limits, the
reference, the run log. What is left of the period is the loop's own bookkeeping. Each
wrapper's own cost (measured on a method that does nothing) is taken out of its part."""

from __future__ import annotations

import contextlib
import time
from collections import defaultdict
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np
import pinocchio as pin

from autarep_hw.backend import Backend
from autarep_hw.config import ExperimentConfig, default_config
from autarep_hw.model import RobotModel
from autarep_hw.runlog import RunLog
from autarep_hw.safety import Safety, Supervisor
from autarep_hw.trajectory import Reference

# part → the Pinocchio calls it makes each period (on the model it uses)
PINOCCHIO_CALLS = {"plant": ("aba", "aba", "rnea"), "model terms": ("crba", "coriolis",
                                                                     "gravity")}


@contextlib.contextmanager
def timed_methods(methods: dict[str, list[tuple[type, str]]],
                  spent_ns: dict[str, int], calls: dict[str, int]) -> Iterator[None]:
    """While inside: every call of each (class, method) adds its time to ``spent_ns[part]``
    (a call inside another timed one counts for both) and counts in ``calls[part]``."""
    originals = []
    for part, targets in methods.items():
        for cls, name in targets:
            originals.append((cls, name, cls.__dict__.get(name)))    # None: inherited
            setattr(cls, name, _timed(getattr(cls, name), part, spent_ns, calls))
    try:
        yield
    finally:
        for cls, name, original in reversed(originals):
            if original is None:
                delattr(cls, name)
            else:
                setattr(cls, name, original)


def _timed(method: Callable[..., Any], part: str, spent_ns: dict[str, int],
           calls: dict[str, int]) -> Callable[..., Any]:
    clock = time.perf_counter_ns

    def wrapper(*args: Any, **kwargs: Any) -> Any:
        start = clock()
        try:
            return method(*args, **kwargs)
        finally:
            spent_ns[part] += clock() - start
            calls[part] += 1
    return wrapper


def wrapper_cost_ns(repeats: int = 20000) -> float:
    """A timed wrapper's own cost per call [ns]: around a method that does nothing."""
    class Empty:
        def nothing(self) -> None:
            return None

    spent: dict[str, int] = defaultdict(int)
    calls: dict[str, int] = defaultdict(int)
    empty = Empty()
    samples = []
    for _ in range(5):
        with timed_methods({"x": [(Empty, "nothing")]}, spent, calls):
            start = time.perf_counter_ns()
            for _ in range(repeats):
                empty.nothing()
            wrapped = time.perf_counter_ns() - start
        start = time.perf_counter_ns()
        for _ in range(repeats):
            empty.nothing()
        samples.append((wrapped - (time.perf_counter_ns() - start)) / repeats)
    return float(np.median(samples))


def pinocchio_alone_us(robot: RobotModel, names: tuple[str, ...], repeats: int = 5000) -> float:
    """The named Pinocchio calls made alone, one after the other, at the scenario's states
    [µs, median of the sums]."""
    model, data = robot.pin_model, robot.data
    rng = np.random.default_rng(0)
    qs = rng.uniform(robot.lower, robot.upper, (64, robot.nq))
    vs = rng.uniform(-1.0, 1.0, (64, robot.nq))
    calls: dict[str, Callable[[np.ndarray, np.ndarray], object]] = {
        "crba": lambda q, v: pin.crba(model, data, q),
        "coriolis": lambda q, v: pin.computeCoriolisMatrix(model, data, q, v),
        "gravity": lambda q, v: pin.computeGeneralizedGravity(model, data, q),
        "aba": lambda q, v: pin.aba(model, data, q, v, v),
        "rnea": lambda q, v: pin.rnea(model, data, q, v, v),
    }
    times = []
    for k in range(repeats):
        q, v = qs[k % 64], vs[k % 64]
        start = time.perf_counter_ns()
        for name in names:
            calls[name](q, v)
        times.append(time.perf_counter_ns() - start)
    return float(np.median(times[200:])) / 1e3


def period_budget(duration_s: float = 6.0, config: ExperimentConfig | None = None
                  ) -> dict[str, Any]:
    """µs per period of each part over one run of ``config`` (default: the default scenario
    for ``duration_s``), the bookkeeping left, the Pinocchio calls of each part alone, and the
    whole period over the Pinocchio floor (the model terms' three calls)."""
    from autarep_hw.experiment import run_experiment
    from autarep_hw.sim_backend.backend import SimBackend

    config = config if config is not None else default_config().override(duration_s=duration_s)
    controller, observer = type(config.make_controller()), type(config.make_observer())
    methods: dict[str, list[tuple[type, str]]] = {
        "plant": [(SimBackend, "_write")],
        "measurement": [(Backend, "read")],
        "model terms": [(RobotModel, "terms")],
        "controller": [(controller, "torque"), (controller, "commit")],
        "observer": [(observer, "update")],
        "supervisor": [(Supervisor, "check_state"), (Supervisor, "command"),
                       (Supervisor, "period_timing"), (Safety, "check_collision"),
                       (Safety, "check_tracking")],
        "trajectory": [(Reference, "__call__")],
    }
    overhead_ns = wrapper_cost_ns()
    spent: dict[str, int] = defaultdict(int)
    calls: dict[str, int] = defaultdict(int)
    periods = round(config.duration_s * config.rate_hz)
    # the window: from the first period's log row to the last's, so neither the set-up before
    # the run nor the safe stop after it counts (the log takes one row a period)
    marks: list[tuple[int, dict[str, int], dict[str, int]]] = []
    append = RunLog.__dict__["append"]

    def append_and_mark(log: RunLog, *args: Any) -> None:
        append(log, *args)
        if log.count in (1, periods):
            marks.append((time.perf_counter_ns(), dict(spent), dict(calls)))

    RunLog.append = _timed(append_and_mark, "log", spent, calls)   # type: ignore[method-assign]
    try:
        with timed_methods(methods, spent, calls):
            result = run_experiment(config)
    finally:
        RunLog.append = append                                      # type: ignore[method-assign]
    if result.loop.cycles != periods or len(marks) != 2:
        raise RuntimeError(f"the budget's run ended early: {result.summary['stop_reason']}")
    (t0, spent0, calls0), (t1, spent1, calls1) = marks
    window = periods - 1

    def per_period_us(part: str) -> float:
        ns = spent1.get(part, 0) - spent0.get(part, 0)
        wrappers_ns = (calls1.get(part, 0) - calls0.get(part, 0)) * overhead_ns
        return (ns - wrappers_ns) / window / 1e3

    parts = {part: per_period_us(part) for part in (*methods, "log")}
    # the whole period as a run without the wrappers would take it
    wrapper_calls = sum(calls1.values()) - sum(calls0.values())
    whole_us = ((t1 - t0) - wrapper_calls * overhead_ns) / window / 1e3
    parts["loop bookkeeping"] = whole_us - sum(parts.values())
    floor = pinocchio_alone_us(config.robot, PINOCCHIO_CALLS["model terms"])
    pinocchio = {part: pinocchio_alone_us(config.robot, names)
                 for part, names in PINOCCHIO_CALLS.items()}
    return {
        "scenario": f"the default scenario, {config.duration_s:g} s at {config.rate_hz:g} Hz, "
                    f"{config.controller_type} + {config.observer_type}",
        "periods": periods,
        "period_us": round(whole_us, 2),
        "parts_us": {part: round(us, 2) for part, us in parts.items()},
        "pinocchio_calls": {part: list(names) for part, names in PINOCCHIO_CALLS.items()},
        "pinocchio_alone_us": {part: round(us, 2) for part, us in pinocchio.items()},
        "floor_us": round(floor, 2),
        "period_over_floor": round(whole_us / floor, 1),
        "wrapper_overhead_ns": round(overhead_ns, 1),
        "real_time_factor": round(1e6 / config.rate_hz / whole_us, 2),
    }
