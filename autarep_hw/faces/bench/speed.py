"""The bench's speed cells: one control step against Pinocchio's floor and a peer (Robotics
Toolbox), the simulated plant's period, the CLI as a user runs it, the sweep's throughput.

Timings are medians of individually timed calls after a warm-up; ratios are formed from figures
of the same run (docs/benchmarks.md)."""

from __future__ import annotations

import re
import statistics
import subprocess
import sys
import time
import tomllib
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from autarep_hw.config import EXAMPLES, default_config
from autarep_hw.controllers import KINDS as CONTROLLERS
from autarep_hw.controllers import Controller, controller_class
from autarep_hw.experiment import run_experiment
from autarep_hw.model import RobotModel, built_in_path, load_robot
from autarep_hw.observers import KINDS as OBSERVERS
from autarep_hw.observers import Observer, observer_class


def median_us(call: Callable[[], object], repeats: int, warmup: int = 200) -> float:
    return interleaved_medians_us({"call": call}, repeats, rounds=1, warmup=warmup)["call"]


def interleaved_medians_us(calls: dict[str, Callable[[], object]], repeats: int,
                           rounds: int = 20, warmup: int = 200) -> dict[str, float]:
    """Median µs of ``repeats`` individually timed calls of each entry, taken in ``rounds``
    round-robin blocks: a burst of load on this shared machine then falls on every entry
    alike instead of on whichever was being timed, so ratios between entries stay fair."""
    clock = time.perf_counter_ns
    samples: dict[str, list[int]] = {name: [] for name in calls}
    for call in calls.values():
        for _ in range(warmup):
            call()
    block = max(repeats // rounds, 1)
    for _ in range(rounds):
        for name, call in calls.items():
            times = samples[name]
            for _ in range(block):
                start = clock()
                call()
                times.append(clock() - start)
    return {name: round(statistics.median(times) / 1000.0, 3) for name, times in samples.items()}


def poses(n: int, count: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Realistic states to time on: (count, n) positions [rad] and velocities [rad/s]."""
    rng = np.random.default_rng(seed)
    return rng.uniform(-1.0, 1.0, (count, n)), rng.normal(0.0, 1.0, (count, n))


def full_step(robot: RobotModel, controller: Controller, observer: Observer, qs: np.ndarray,
              qds: np.ndarray) -> Callable[[], np.ndarray]:
    """One period's work of the pair on the next of the given states, as the loop does it:
    evaluate the model (``terms``), observe, control, compensate, commit."""
    model = robot.clone()
    zero = np.zeros(qs.shape[1])
    free = np.zeros(qs.shape[1], dtype=bool)
    observer.reset(model.terms(qs[0], qds[0]))
    state = {"k": 0}

    def step() -> np.ndarray:
        k = state["k"] = (state["k"] + 1) % len(qs)
        terms = model.terms(qs[k], qds[k])
        d_hat = observer.update(terms, zero, 1e-3)
        tau = controller.torque(terms, zero, zero, zero) - d_hat
        controller.commit(free, 1e-3)
        return tau

    return step


def control_steps() -> dict[str, Callable[[], np.ndarray]]:
    """One full step of each controller + observer, keyed "smc+momentum" etc."""
    robot = load_robot("autarep")
    qs, qds = poses(robot.nq, 64)
    return {f"{c}+{o}": full_step(robot, controller_class(c)(robot, 1e-3),
                                  observer_class(o)(robot, 1e-3), qs, qds)
            for c in CONTROLLERS for o in OBSERVERS}


# The Pinocchio calls of one period: the shared terms (RobotModel.terms), plus the NDOB's ABA.
TERMS_CALLS = ("crba", "coriolis", "gravity")


OBSERVER_CALLS = {"none": (), "paper": (), "ndob": ("aba",), "momentum": ()}


def pinocchio_calls(names: tuple[str, ...]) -> Callable[[], None]:
    """The named Pinocchio calls, made alone on the same states as the steps."""
    robot = load_robot("autarep")
    model, data = robot.pin_model, robot.data
    qs, qds = poses(robot.nq, 64)
    calls: dict[str, Callable[[np.ndarray, np.ndarray], object]] = {
        "crba": lambda q, v: pin.crba(model, data, q),
        "coriolis": lambda q, v: pin.computeCoriolisMatrix(model, data, q, v),
        "gravity": lambda q, v: pin.computeGeneralizedGravity(model, data, q),
        "aba": lambda q, v: pin.aba(model, data, q, v, v),
    }
    state = {"k": 0}

    def run() -> None:
        k = state["k"] = (state["k"] + 1) % 64
        for name in names:
            calls[name](qs[k], qds[k])

    return run


def step_timings(repeats: int) -> dict[str, Any]:
    """Every control step, the floor (crba + computeCoriolisMatrix + computeGeneralizedGravity)
    and each observer's own Pinocchio calls (the shared terms plus its own; the controllers
    make none of their own), timed interleaved in one pool."""
    own = {f"own:{o}": pinocchio_calls(TERMS_CALLS + OBSERVER_CALLS[o]) for o in OBSERVERS}
    medians = interleaved_medians_us({**control_steps(), **own}, repeats)
    steps = {k: v for k, v in medians.items() if not k.startswith("own:")}
    own_by_pair = {pair: medians[f"own:{pair.split('+')[1]}"] for pair in steps}
    return {"steps": steps, "floor": medians["own:none"], "own": own_by_pair}


def toolbox_robot() -> Any:
    """The built-in arm's DH file as a Robotics Toolbox DHRobot (armature as Jm with G = 1)."""
    import roboticstoolbox as rtb

    doc = tomllib.loads(built_in_path("autarep", ".toml").read_text())
    links = []
    for link in doc["link"]:
        ixx, iyy, izz, ixy, iyz, ixz = link["inertia"]
        links.append(rtb.RevoluteDH(
            d=link["d"], a=link["a"], alpha=link["alpha"], offset=link.get("theta_offset", 0.0),
            m=link["mass"], r=link["com"], I=[ixx, iyy, izz, ixy, iyz, ixz],
            Jm=link.get("armature", 0.0), G=1.0, qlim=[link["lower"], link["upper"]]))
    return rtb.DHRobot(links, name="autarep", gravity=doc.get("gravity", [0.0, 0.0, -9.81]))


def peer_step(repeats: int) -> tuple[float | None, float | None]:
    """The SMC law with the toolbox's inertia/coriolis/gravload; and the largest difference of
    its M, C q̇, g from ours [SI] (a check that both compute the same arm)."""
    try:
        peer = toolbox_robot()
    except ImportError:
        return None, None
    robot = load_robot("autarep")
    smc = controller_class("smc")(robot, 1e-3)
    g = smc.gains
    qs, qds = poses(robot.nq, 16)
    diff = 0.0
    for q, qd in zip(qs, qds, strict=True):
        diff = max(diff, float(np.abs(peer.inertia(q) - robot.mass_matrix(q)).max()),
                   float(np.abs(peer.coriolis(q, qd) @ qd - robot.coriolis_matrix(q, qd) @ qd)
                         .max()), float(np.abs(peer.gravload(q) - robot.gravity(q)).max()))
    state = {"k": 0}
    zero = np.zeros(robot.nq)

    def step() -> np.ndarray:
        k = state["k"] = (state["k"] + 1) % 16
        q, qd = qs[k], qds[k]
        e, e_dot = zero - q, zero - qd
        s = e_dot + g["lambda"] * e
        accel = g["lambda"] * e_dot + g["integral"] * e + g["k"] * np.clip(s / g["phi"], -1, 1) \
            + g["zeta"] * s
        return peer.inertia(q) @ accel + peer.coriolis(q, qd) @ qd + peer.gravload(q)

    return round(median_us(step, max(repeats // 50, 20), warmup=5), 3), diff


def plant_period(repeats: int) -> dict[str, float]:
    """Plant time of one 1 kHz period on the default scenario's arm (friction, two disturbance
    entries, quantised encoders), held by gravity compensation so it stays off its stops:
    the plant step alone, and the whole ``write`` (step + encoder + velocity estimate)."""
    from autarep_hw.sim_backend.backend import SimBackend

    config = default_config()
    arm = SimBackend(**config.sim_options())
    arm.enable()
    hold = config.robot.gravity(arm.plant.q)
    plant = arm.plant
    start = (plant.q.copy(), plant.v.copy(), plant.t)

    def step() -> None:
        plant.q, plant.v, plant.t = start
        plant.step(hold, 1e-3)

    def write() -> None:
        plant.q, plant.v, plant.t = start
        arm.write(hold)

    result = interleaved_medians_us({"step_us": step, "write_us": write}, repeats)
    arm.close()
    return result


def autarep_command() -> list[str]:
    """The ``autarep`` console script a user runs (beside this interpreter), else ``python -m``."""
    script = Path(sys.executable).with_name("autarep")
    return [str(script)] if script.exists() else [sys.executable, "-m", "autarep_hw.faces.cli"]


REAL_TIME_FACTOR = re.compile(r"real-time factor ([0-9.]+)")


def ideal_drive_example() -> Path:
    """The default scenario on the ideal drive (a torque source), as shipped."""
    return EXAMPLES / "ideal_drive.toml"


def cli_processes(runs: int) -> dict[str, Any]:
    """What a user waits for: the wall time [s] of whole ``autarep --version`` and ``autarep
    sim`` processes (the default 6 s scenario, and the same on the ideal drive), and the
    real-time factor each sim prints (its loop's); medians of ``runs``, the commands
    interleaved so they see the same machine."""
    command = autarep_command()
    kinds = {"version": ["--version"], "sim": ["sim"],
             "ideal_sim": ["sim", "--config", str(ideal_drive_example())]}
    wall: dict[str, list[float]] = {kind: [] for kind in kinds}
    factors: dict[str, list[float]] = {"sim": [], "ideal_sim": []}
    for _ in range(runs):
        for kind, args in kinds.items():
            start = time.perf_counter()
            done = subprocess.run([*command, *args], capture_output=True, text=True, check=True)
            wall[kind].append(time.perf_counter() - start)
            if kind in factors:
                match = REAL_TIME_FACTOR.search(done.stdout)
                if match is None:
                    raise RuntimeError(f"autarep {' '.join(args)} printed no real-time factor: "
                                       f"{done.stdout!r}")
                factors[kind].append(float(match.group(1)))
    return {"version_s": round(statistics.median(wall["version"]), 3),
            "sim_s": round(statistics.median(wall["sim"]), 3),
            "sim_real_time_factor": statistics.median(factors["sim"]),
            "ideal_sim_s": round(statistics.median(wall["ideal_sim"]), 3),
            "ideal_sim_real_time_factor": statistics.median(factors["ideal_sim"]),
            "runs": runs}


def sweep_throughput(points: int, repeats: int) -> dict[str, Any]:
    """Runs per second of a whole ``autarep sweep`` process on the default scenario with 2 local
    processes (``points`` mass scales, each run with and without the DO), beside one run's
    time in this process (``run_experiment``, the default scenario and the ideal drive) and
    the real-time factor that is; medians of ``repeats``, interleaved. The executor's overhead
    per run: 2 × the sweep's wall time / its runs − one run's time (process start-up, imports
    in each worker, pickling, the CSV and figure, the CLI's own start-up)."""
    import tempfile

    from autarep_hw.config import load_config
    configs = {"dc_servo": default_config(), "ideal": load_config(ideal_drive_example())}
    for config in configs.values():
        run_experiment(config.override(duration_s=0.2))           # warm: imports, caches
    single: dict[str, list[float]] = {kind: [] for kind in configs}
    sweep_s: list[float] = []
    runs = 2 * points
    with tempfile.TemporaryDirectory() as out:
        sweep = [*autarep_command(), "sweep", "--workers", "2", "--vary",
                 f"plant.mass_scale=0.9:1.2:{points}", "--out", out]
        for _ in range(repeats):
            for kind, config in configs.items():
                start = time.perf_counter()
                run_experiment(config)
                single[kind].append(time.perf_counter() - start)
            start = time.perf_counter()
            subprocess.run(sweep, capture_output=True, text=True, check=True)
            sweep_s.append(time.perf_counter() - start)
    one = {kind: statistics.median(times) for kind, times in single.items()}
    wall = statistics.median(sweep_s)
    duration = configs["dc_servo"].duration_s
    return {"run_s": {kind: round(t, 4) for kind, t in one.items()},
            "run_experiment_real_time_factor": {kind: round(duration / t, 2)
                                                for kind, t in one.items()},
            "sweep_runs": runs, "sweep_workers": 2, "sweep_s": round(wall, 3),
            "sweep_runs_per_s": round(runs / wall, 2),
            "one_process_runs_per_s": round(1.0 / one["dc_servo"], 2),
            "executor_overhead_s_per_run": round(2 * wall / runs - one["dc_servo"], 4),
            "repeats": repeats}


def tune_throughput(trials: int, repeats: int) -> dict[str, Any]:
    """Trials per second of a whole ``autarep tune --trials trials`` process on the default
    scenario with 1 and with 2 local processes (``--workers``), medians of ``repeats``,
    interleaved: the whole command (start-up, the study in SQLite, the front's figure and
    tuned.toml included), as a user runs it."""
    import tempfile
    wall: dict[int, list[float]] = {1: [], 2: []}
    for _ in range(repeats):
        for workers, times in wall.items():
            with tempfile.TemporaryDirectory() as out:
                command = [*autarep_command(), "tune", "--trials", str(trials), "--workers",
                           str(workers), "--out", out]
                start = time.perf_counter()
                subprocess.run(command, capture_output=True, text=True, check=True)
                times.append(time.perf_counter() - start)
    return {"trials": trials, "repeats": repeats,
            **{f"workers_{w}_s": round(statistics.median(t), 2) for w, t in wall.items()},
            **{f"workers_{w}_trials_per_s": round(trials / statistics.median(t), 2)
               for w, t in wall.items()}}


def ratios(steps: dict[str, float], floor: float, own: dict[str, float],
           peer: float | None) -> dict[str, Any]:
    """The derived figures from the timings [µs] of one run: the slowest control step over the
    Pinocchio floor, each step over its own Pinocchio calls, the peer's step over ours (SMC +
    momentum observer; None without the peer). Each > 1 means "slower than"."""
    return {
        "slowest_step_over_floor": round(max(steps.values()) / floor, 2),
        "step_over_own_calls": {k: round(v / own[k], 2) for k, v in steps.items() if own[k] > 0},
        "peer_over_smc_momentum": None if peer is None else round(peer / steps["smc+momentum"],
                                                                  1),
    }
