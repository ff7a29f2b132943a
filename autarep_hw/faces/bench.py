"""``autarep bench``: performance figures, each beside its floor or its peer, measured in one run.

Timings are medians of individually timed calls after a warm-up; ratios are formed from figures
of the same run. See docs/benchmarks.md for what limits each figure.
"""

from __future__ import annotations

import itertools
import json
import math
import os
import platform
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

from autarep_hw.config import ExperimentConfig, default_config
from autarep_hw.controllers import KINDS as CONTROLLERS
from autarep_hw.controllers import Controller, controller_class
from autarep_hw.experiment import run_experiment
from autarep_hw.faces import firmware_figures, lost_frames
from autarep_hw.faces.mcap_log import mcap_cost
from autarep_hw.faces.period_budget import period_budget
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
# the live loop's UI timeout in the bench [s]: a starved UI is measured, not a ui_lost stop
BENCH_UI_TIMEOUT_S = 5.0


def ideal_drive_example() -> Path:
    """The default scenario on the ideal drive (a torque source), as shipped."""
    return lost_frames.EXAMPLES / "ideal_drive.toml"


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


HELD_TORQUE_POSES = ([0.0, 0.0, 0.0, 0.0, 0.0], [0.5, -0.7, 0.8, 0.5, 0.5])


def held_torque_travel(hold_ms: tuple[int, ...] = (10, 20, 30, 50, 100)) -> dict[str, Any]:
    """How far [mrad] each joint of the simulated arm moves, worst case, while the bridge holds
    the last torque until its watchdog trips: every joint at ± its torque limit from rest, at
    home and at a bent pose (nominal friction). The figure the default watchdog is chosen by."""
    from autarep_hw.backend import open_backend
    from autarep_hw.sim_backend.backend import SimBackend

    robot = default_config().robot
    travel = {}
    for ms in hold_ms:
        worst = np.zeros(robot.nq)
        for sign in (1.0, -1.0):
            for q0 in HELD_TORQUE_POSES:
                with open_backend("sim", robot=robot, plant={"q0": q0}) as arm:
                    assert isinstance(arm, SimBackend)
                    arm.enable()
                    for _ in range(ms):                     # 1 kHz: one period a millisecond
                        arm.write(sign * robot.torque_limit)
                    moved = np.abs(arm.true_state().q - np.array(q0))
                worst = np.maximum(worst, moved)
        travel[str(ms)] = [round(float(v) * 1e3, 1) for v in worst]
    return {"joints": robot.joint_names, "mrad_after_ms": travel}


STOP_CASES: dict[str, tuple[dict[str, Any], list[dict[str, Any]]]] = {
    # name: ([safety] overrides, extra [[disturbance]] entries) on the default scenario
    "completed": ({}, []),
    "velocity_limit (mid-step)": ({"velocity_limit_rad_s": 3.0}, []),
    "collision (elbow)": ({}, [{"type": "impact", "joint": "elbow", "amplitude_nm": 12.0,
                                "start_s": 3.0, "duration_s": 0.1}]),
}


def stop_travel() -> dict[str, Any]:
    """How far each joint of the simulated arm moves [mrad] in the ``stop_hold_s`` after a
    stop: with the stop action (hold, or yield after a collision), and with the outputs off at
    once on an arm without brakes (the plant run on with zero torque for as long)."""
    from autarep_hw.backend import open_backend
    from autarep_hw.config import from_dict
    from autarep_hw.sim_backend.backend import SimBackend

    base = default_config().doc
    out: dict[str, Any] = {}
    for name, (safety, extra) in STOP_CASES.items():
        doc = {**base, "safety": safety, "disturbance": base["disturbance"] + extra}
        config = from_dict(doc)
        summary = run_experiment(config).summary
        at_once = from_dict({**doc, "safety": {**safety, "stop_hold_s": 0.0}})
        with open_backend("sim", **at_once.sim_options()) as arm:
            assert isinstance(arm, SimBackend)
            run_experiment(at_once, arm)
            plant, start = arm.plant, arm.plant.q.copy()
            for _ in range(round(config.safety.stop_hold_s * config.rate_hz)):
                plant.step(np.zeros(plant.n), 1.0 / config.rate_hz)
            fall = plant.q - start
        out[name] = {"stop_reason": summary["stop_reason"], "action": summary["stop_action"],
                     "with_action_mrad": [round(v * 1e3, 1) for v in summary["stop_travel_rad"]],
                     "outputs_off_unbraked_mrad": [round(float(v) * 1e3, 1) for v in fall]}
    return out


def loop_jitter(duration_s: float) -> dict[str, float]:
    summary = run_experiment(default_config().override(duration_s=duration_s, realtime=True,
                                                       controller="pbc")).summary
    return {"p50_us": summary["period_jitter_p50_us"], "p99_us": summary["period_jitter_p99_us"],
            "max_us": summary["period_jitter_max_us"], "overruns": summary["overruns"],
            "cycles": summary["cycles"]}


def live_loop_timing(duration_s: float, ui: str) -> dict[str, Any]:
    """The dashboard's live loop at 1 kHz in its own process on the simulated arm, running
    the default experiment for ``duration_s`` of wall time, read at 10 Hz by ``ui``: a bare
    client (receive, heartbeat, sleep: "headless"), the dashboard itself drawing every poll
    ("dashboard": ``App.run_test`` at 140×45: Textual's headless driver lays out and renders
    each frame, it only writes no bytes to a terminal), or the dashboard also serving the
    loop to Foxglove with a client subscribed to every channel ("foxglove", as
    ``--foxglove``). The loop on a core of its own and this process on the others, as
    ``autarep dashboard`` runs them. The loop process's own figures over the whole session
    (and, for "foxglove", the messages the client received)."""
    import asyncio
    import tempfile

    import tomli_w

    from autarep_hw.faces.dashboard.app import Dashboard
    from autarep_hw.faces.dashboard.foxglove_live import PROTOCOL, FoxgloveClient, FoxgloveLive
    from autarep_hw.faces.dashboard.loop_process import LoopProcess, LoopSpec, dedicated_cpus
    cpus, own = dedicated_cpus(), os.sched_getaffinity(0)
    if cpus is not None:                 # as `autarep dashboard` does
        os.sched_setaffinity(0, cpus[1])
    # the default experiment riding out this machine's stalls, so that a stall is measured
    # rather than ending the run (a fresh clone's first run stopped after 143 periods)
    doc = default_config().doc
    doc = {**doc, "safety": {**doc.get("safety", {}), "max_stall_s": 0.5,
                             "max_consecutive_overruns": 1_000_000, "max_overrun_share": 1.0,
                             "collision_threshold_nm": False}}
    directory = tempfile.TemporaryDirectory()
    config = Path(directory.name) / "tolerant.toml"
    config.write_text(tomli_w.dumps(doc))
    # and riding out a UI starved of the CPU: with a core busy the drawing dashboard went
    # without a heartbeat past the default 0.5 s, the loop stopped as ui_lost and its "bye",
    # read by the UI, never reached this function (a loaded make test, once)
    spec = LoopSpec(config_path=config, ui_timeout_s=BENCH_UI_TIMEOUT_S)
    link = LoopProcess(spec, cpu=cpus[0] if cpus is not None else None)
    live = FoxgloveLive(default_config().robot, "127.0.0.1", 0) if ui == "foxglove" else None
    received = 0
    try:
        hello = link.wait_hello()
        if ui != "headless":
            app = Dashboard(link, hello, publisher=live)

            async def draw() -> None:
                async with app.run_test(size=(140, 45)) as pilot:
                    await pilot.pause(duration_s)

            async def draw_and_subscribe() -> None:
                nonlocal received
                import aiohttp
                assert live is not None
                async with app.run_test(size=(140, 45)), aiohttp.ClientSession() as session, \
                        session.ws_connect(f"ws://127.0.0.1:{live.port}",
                                           protocols=(PROTOCOL,)) as ws:
                    client = FoxgloveClient(ws, timeout_s=5.0)
                    await client.subscribe("/joint_states", "/tf", "/robot_description", "/log")
                    end = time.monotonic() + duration_s
                    while time.monotonic() < end:
                        await client.receive_one()
                    received = sum(len(m) for m in client.messages.values())
            asyncio.run(draw() if live is None else draw_and_subscribe())
        else:
            link.send("start_stop")
            end = time.monotonic() + duration_s
            while time.monotonic() < end:
                link.receive()
                link.send("heartbeat")
                time.sleep(0.1)
        link.send("quit")
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline:
            for message in link.receive():
                if message[0] == "bye":
                    timing: dict[str, Any] = message[2]
                    periods = max(timing["periods"], 1)
                    timing["overruns_per_1000"] = round(1000 * timing["overruns"] / periods, 3)
                    timing["stop_reason"] = message[1]["reason"] or "completed"
                    if live is not None:
                        timing["foxglove_messages"] = received
                    return timing
            time.sleep(0.02)
        seen = app.status if ui != "headless" else {}
        raise RuntimeError("the loop process did not report its timing ("
                           f"{link.dead or 'its process alive'}; the UI saw state "
                           f"{seen.get('state')}, reason {seen.get('reason')})")
    finally:
        link.close()
        if live is not None:
            live.close()
        os.sched_setaffinity(0, own)
        directory.cleanup()


def dashboard_loop_timing(duration_s: float, pairs: int) -> dict[str, Any]:
    """Headless against the dashboard drawing and against the dashboard serving Foxglove as
    well, ``pairs`` times interleaved (headless, dashboard, foxglove, headless, …) in the same
    bench run, so that a noisy phase of the machine falls on all; the medians of each figure,
    and every run. The target: the dashboard's p99, with or without Foxglove, within 1.5× +
    50 µs of headless, its overruns at most headless + 1 per 1000 periods (medians)."""
    runs: dict[str, list[dict[str, Any]]] = {"headless": [], "dashboard": [], "foxglove": []}
    for _ in range(pairs):
        for ui, measured in runs.items():
            measured.append(live_loop_timing(duration_s, ui))
    out: dict[str, Any] = {}
    for name, measured in runs.items():
        out[name] = {key: statistics.median(r[key] for r in measured)
                     for key in ("periods", "jitter_p50_us", "jitter_p99_us", "jitter_max_us",
                                 "overruns_per_1000")}
        out[name]["stop_reason"] = ("completed" if all(r["stop_reason"] == "completed"
                                                       for r in measured)
                                    else next(r["stop_reason"] for r in measured
                                              if r["stop_reason"] != "completed"))
        out[name]["runs"] = measured
    out["foxglove"]["messages_median"] = statistics.median(
        r["foxglove_messages"] for r in runs["foxglove"])
    head = out["headless"]
    out["met"] = head["stop_reason"] == "completed" and all(
        ui["stop_reason"] == "completed"
        and ui["jitter_p99_us"] <= 1.5 * head["jitter_p99_us"] + 50
        and ui["overruns_per_1000"] <= head["overruns_per_1000"] + 1
        for ui in (out["dashboard"], out["foxglove"]))
    return out


def hil(round_trips: int, rates: list[float], rate_run_s: float) -> dict[str, Any]:
    """Round trip Command → State over a pty to the real-time emulator (the Python board and
    the C core), and the highest loop rate with < 1 % overruns (a fresh Python board per
    rate, each from the same start)."""
    from autarep_hw.backend import open_backend
    from autarep_hw.drivers import protocol as p
    from autarep_hw.sim_backend.emulate_cli import start_on_pty

    rtt = {}
    for board in ("python", "c"):
        child, port = start_on_pty(None, ["--board", board])
        try:
            with open_backend(f"serial:{port}") as arm:
                rtt[board] = timed_exchanges(arm, round_trips)
        finally:
            child.kill()
            child.wait()
    # a pty has no wire limit: the emulator is told to accept the rates tried
    highest = highest_rate(rates, rate_run_s, lambda config: lost_frames.run_over_emulator(
        config, ["--max-rate-hz", str(int(max(rates)))]).summary)
    frame_bytes = p.cycle_bytes(5)
    return {"round_trip": rtt["python"], "round_trip_c_board": rtt["c"],
            "max_rate_hz": highest["max_rate_hz"], "rates": highest["rates"],
            "bytes_per_cycle": frame_bytes, "wire_time_at_1Mbaud_us": frame_bytes * 10}


def timed_exchanges(arm: Any, count: int) -> dict[str, Any]:
    """Enable ``arm`` and time ``count`` periods' exchanges with the device (a zero-torque
    ``write`` and the ``read`` after it) [µs]: p50, p99, and the link's timeouts."""
    arm.enable()
    zero = np.zeros(len(arm.joint_names))
    times = []
    for _ in range(count):
        start = time.perf_counter_ns()
        arm.write(zero)
        arm.read()
        times.append((time.perf_counter_ns() - start) / 1000.0)
    arm.disable()
    times.sort()
    return {"p50_us": round(times[len(times) // 2], 1),
            "p99_us": round(times[int(len(times) * 0.99)], 1),
            "timeouts": arm.counters()["timeouts"]}


def highest_rate(rates: list[float], run_s: float,
                 run: Callable[[ExperimentConfig], dict[str, Any]]) -> dict[str, Any]:
    """The highest of ``rates`` [Hz] at which ``run`` (the summary of the default experiment
    with PBC for ``run_s`` at that rate, on a fresh device) completes with < 1 % overruns,
    and what each rate gave."""
    best, tried = 0.0, {}
    for rate in rates:
        s = run(default_config().override(duration_s=run_s, rate_hz=rate, controller="pbc"))
        share = s["overruns"] / max(s["cycles"], 1)
        tried[str(int(rate))] = {"overrun_share": round(share, 4), "stop_reason": s["stop_reason"],
                                 "timeouts": s["counters"]["timeouts"]}
        if s["stop_reason"] == "completed" and share < 0.01:
            best = max(best, rate)
    return {"max_rate_hz": best, "rates": tried}


def run_on_can_drives(config: ExperimentConfig, bitrate: int | None) -> dict[str, Any]:
    """The summary of one run of ``config`` over fresh emulated real-time CAN drives; their
    frames on an ideal bus, or taking their wire time at ``bitrate``."""
    from autarep_hw.backend import open_backend
    from autarep_hw.sim_backend.can_drives import EmulatedDrives

    channel = f"bench-{int(config.rate_hz)}-{bitrate}"
    with EmulatedDrives(config, channel, bitrate=bitrate), \
            open_backend(f"can:virtual:{channel}", rate_hz=config.rate_hz,
                         bitrate=bitrate) as arm:
        return run_experiment(config, arm).summary


def can_bus(exchanges: int, rates: list[float], wire_rates: list[float],
            rate_run_s: float) -> dict[str, Any]:
    """The CAN backend on emulated real-time drives on python-can's virtual bus (in this
    process, as ``--emulate`` runs them): one period's exchange (RPDOs, SYNC, every TPDO) p50 /
    p99; the highest loop rate with < 1 % overruns on an ideal bus (``rates``) and with the
    frames' wire time at 1 Mbit/s (``wire_rates``); and, from the trace of a lock-step run, the
    frames and bits of one period against docs/can.md's count."""
    import tempfile

    import can

    from autarep_hw.backend import open_backend
    from autarep_hw.drivers import cia402
    from autarep_hw.drivers.can_backend import GRIPPER_SYNC_EVERY
    from autarep_hw.sim_backend.can_drives import EmulatedDrives

    config = default_config()
    with EmulatedDrives(config, "bench-exchange"), \
            open_backend("can:virtual:bench-exchange", watchdog_ms=500) as arm:
        exchange = timed_exchanges(arm, exchanges)
    ideal = highest_rate(rates, rate_run_s, lambda config: run_on_can_drives(config, None))
    wire = highest_rate(wire_rates, rate_run_s,
                        lambda config: run_on_can_drives(config, 1_000_000))
    with tempfile.TemporaryDirectory() as tmp:
        trace = str(Path(tmp) / "bus.blf")
        short = default_config().override(duration_s=0.5)
        with EmulatedDrives(short, "bench-trace", lockstep=True), \
                open_backend("can:virtual:bench-trace", trace=trace,
                             reply_timeout_s=0.1) as arm:
            run_experiment(short, arm)
        frames = list(can.LogReader(trace))
    syncs = [i for i, f in enumerate(frames) if f.arbitration_id == 0x80]
    # the periods of the run: from one SYNC to the next, the SDO traffic of the stop left out
    periods = [frames[a:b] for a, b in itertools.pairwise(syncs[1:])]
    counts = sorted(len(period) for period in periods)
    bits = sorted(sum(cia402.frame_bits(f.dlc) for f in period) for period in periods)
    # the joints' 16 frames every period, the gripper's two TPDOs every 10th (can_backend)
    every = GRIPPER_SYNC_EVERY
    return {"exchange": exchange, "max_rate_hz": ideal["max_rate_hz"], "rates": ideal["rates"],
            "max_rate_at_1Mbit_wire_hz": wire["max_rate_hz"], "rates_at_1Mbit_wire": wire["rates"],
            "frames_per_period_median": counts[len(counts) // 2],
            "bits_per_period_median": bits[len(bits) // 2],
            "bits_per_period_mean": round(sum(bits) / len(bits), 1),
            "bits_per_period_computed": cia402.period_bits(5, False, True, every),
            "bits_per_period_worst_case": cia402.period_bits(5, True, True, every),
            "max_rate_at_1Mbit_hz": math.floor(cia402.max_rate_hz(5, 1_000_000, True, every))}


TRACKING_CASES = (("smc", 1000.0), ("smc", 500.0), ("pbc", 1000.0), ("pbc", 500.0))


def realtime_tracking(duration_s: float,
                      cases: tuple[tuple[str, float], ...] = TRACKING_CASES) -> dict[str, Any]:
    """Max error % of the moving-reference example (examples/sine_realtime.toml) on the
    simulated arm and over the real-time bridge emulator on a pty, side by side: each
    (controller, rate [Hz]) of ``cases`` with the momentum DO. Targets: HIL ≤ 2 × simulated
    + 0.1; the C core's board, run right after, ≤ 1.2 × the Python board's."""
    from autarep_hw.config import load_config
    from autarep_hw.experiment import worst_error_pct

    path = lost_frames.EXAMPLES / "sine_realtime.toml"
    out = {}
    for controller, rate in cases:
        config = load_config(path).override(controller=controller, rate_hz=rate,
                                            duration_s=duration_s)
        simulated = worst_error_pct(run_experiment(config).summary)
        s = lost_frames.run_over_emulator(config).summary
        hil_pct = worst_error_pct(s)
        c = lost_frames.run_over_emulator(config, ["--board", "c"]).summary
        c_pct = worst_error_pct(c)
        out[f"{controller}+momentum@{int(rate)}"] = {
            "simulated_pct": round(simulated, 3),
            # a run that stopped early has no error over the window (NaN: not JSON)
            "hil_pct": round(hil_pct, 3) if math.isfinite(hil_pct) else None,
            "bound_pct": round(2 * simulated + 0.1, 3),
            "met": s["stop_reason"] == "completed" and hil_pct <= 2 * simulated + 0.1,
            "stop_reason": s["stop_reason"], "skipped_periods": s["skipped_periods"],
            "longest_stall_ms": s["longest_stall_ms"],
            # the firmware's C core as the board, right after: within 1.2× of the above
            "c_board_pct": round(c_pct, 3) if math.isfinite(c_pct) else None,
            "c_board_stop_reason": c["stop_reason"],
            "c_board_met": (c["stop_reason"] == "completed" and math.isfinite(hil_pct)
                            and c_pct <= 1.2 * hil_pct)}
    return out


def machine() -> dict[str, Any]:
    model = platform.processor() or platform.machine()
    cpuinfo = Path("/proc/cpuinfo")
    if cpuinfo.exists():
        for line in cpuinfo.read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    return {"cores": os.cpu_count(), "cpu": model, "python": platform.python_version(),
            "numpy": np.__version__, "pinocchio": pin.__version__,
            "platform": platform.platform()}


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


# ``autarep bench --quick`` (the test suite's run of every part): real-time runs of 1.5 s (the
# error is scored from 1 s on) and one case of each part where the full bench sweeps several
# (SMC where the full one runs both laws: the same code with another law, 11 s less);
# its figures say that every part runs, not how well (the committed bench is the full one)
QUICK_RUN_S = 1.5


def run(quick: bool, figures: Path | None = None) -> dict[str, Any]:
    repeats = 2000 if quick else 20000
    timings = step_timings(repeats)
    steps, floor, own = timings["steps"], timings["floor"], timings["own"]
    peer, peer_diff = peer_step(repeats)
    result: dict[str, Any] = {
        "control_step_us": steps,
        "pinocchio_floor_us": floor,
        "peer_step_us": {"roboticstoolbox": peer},
        "own_pinocchio_calls_us": own,
        **ratios(steps, floor, own, peer),
        "peer_model_max_difference": peer_diff,
        "cli": cli_processes(3 if quick else 11),
        "sim_speed": sweep_throughput(2 if quick else 10, 1 if quick else 5),
        "plant_period_us": plant_period(repeats),
        "period_budget": period_budget(1.0 if quick else 6.0),
        "mcap": mcap_cost(1.0 if quick else 6.0),
    }
    jitter = loop_jitter(1.0 if quick else 3.0)
    result["loop_jitter_p99_us"] = jitter["p99_us"]
    result["loop_jitter"] = jitter
    hil_result = hil(500 if quick else 5000, [1000.0] if quick else
                     [1000.0, 1500.0, 2000.0, 3000.0], 0.5 if quick else 2.0)
    result["hil_round_trip_p99_us"] = hil_result["round_trip"]["p99_us"]
    result["hil_max_rate_hz"] = hil_result["max_rate_hz"]
    result["hil"] = hil_result
    can_result = can_bus(500 if quick else 5000, [1000.0] if quick else
                         [250.0, 500.0, 750.0, 1000.0, 1250.0],
                         [400.0] if quick else [250.0, 333.0, 400.0, 500.0],
                         0.5 if quick else 2.0)
    result["can_exchange_p99_us"] = can_result["exchange"]["p99_us"]
    result["can_max_rate_hz"] = can_result["max_rate_hz"]
    result["can"] = can_result
    result["realtime_tracking"] = (realtime_tracking(QUICK_RUN_S, (("smc", 1000.0),))
                                   if quick else realtime_tracking(4.0))
    result["firmware"] = {
        "core_exchange": firmware_figures.core_exchange(20000 if quick else 200000),
        "board_exchange": firmware_figures.board_exchanges(500 if quick else 5000),
        "memory": firmware_figures.static_memory(),
        "closed_loop": firmware_figures.closed_loop_boards(QUICK_RUN_S if quick else 2.0)}
    live = dashboard_loop_timing(QUICK_RUN_S if quick else 5.0, 1 if quick else 3)
    result["headless_loop_jitter_p99_us"] = live["headless"]["jitter_p99_us"]
    result["dashboard_loop_jitter_p99_us"] = live["dashboard"]["jitter_p99_us"]
    result["dashboard_loop"] = live
    result["held_torque_travel"] = held_torque_travel()
    result["stop_travel"] = stop_travel()
    result["lost_frames"] = (lost_frames.drop_robustness(1, QUICK_RUN_S, ("sine_realtime",),
                                                         ("smc",))
                             if quick else lost_frames.drop_robustness(10))
    result["loaded_host"] = (lost_frames.loaded_host(1, (1,), QUICK_RUN_S, ("smc",)) if quick
                             else lost_frames.loaded_host(3))
    # the same cells with the loop and the board in the normal class ([loop] priority = 0)
    result["loaded_host_normal_class"] = (
        lost_frames.loaded_host(1, (1,), QUICK_RUN_S, ("smc",), priority=0) if quick
        else lost_frames.loaded_host(3, priority=0))
    result["collision_detection"] = collision_detection(quick, figures)
    result["machine"] = machine()
    result["quick"] = quick
    return result


def collision_detection(quick: bool, figures: Path | None) -> dict[str, Any]:
    """Detection delay against pulse size with the calibrated bound (and its figure in
    ``figures``), and the false-alarm matrix (autarep_hw.faces.collision_figures)."""
    import tempfile

    from autarep_hw.faces import collision_figures as cf
    with tempfile.TemporaryDirectory() as workdir:
        identified = None if quick else cf.identified_model(Path(workdir))
        delays = cf.detection(identified, (0.3,) if quick else
                              (0.15, 0.2, 0.25, 0.3, 0.4, 0.5, 0.7, 0.9))
    if figures is not None:
        figures.mkdir(parents=True, exist_ok=True)
        cf.plot(delays, figures / "collision_detection.png")
    matrix = (cf.false_alarms(("default",), ("smc",), ("momentum",), ("dc_servo",)) if quick
              else cf.false_alarms())
    return {"delays": delays, "false_alarms": matrix}


def report(result: dict[str, Any]) -> str:
    steps, cli = result["control_step_us"], result["cli"]
    lines = ["control step (observe + control + compensate), median µs:"]
    lines += [f"  {name:<16} {us:8.2f}" for name, us in steps.items()]
    peer = result["peer_step_us"]["roboticstoolbox"]
    lines += [f"Pinocchio floor (crba + Coriolis + gravity): {result['pinocchio_floor_us']:.2f} µs"
              f" → slowest step {result['slowest_step_over_floor']}× the floor",
              "step / its own Pinocchio calls: worst "
              f"{max(result['step_over_own_calls'].values())}× "
              f"({max(result['step_over_own_calls'], key=result['step_over_own_calls'].get)})",
              "Robotics Toolbox SMC step: " + ("not installed (pip install '.[bench]')"
                                               if peer is None else
                                               f"{peer:.1f} µs → "
                                               f"{result['peer_over_smc_momentum']}× slower"),
              f"autarep --version: {cli['version_s']:.2f} s; autarep sim (6 s at 1 kHz): "
              f"{cli['sim_s']:.2f} s of wall time, {cli['sim_real_time_factor']:.1f}× real time; "
              f"the ideal drive {cli['ideal_sim_real_time_factor']:.1f}×; run_experiment "
              f"{result['sim_speed']['run_experiment_real_time_factor']['dc_servo']:.1f}× "
              f"(ideal {result['sim_speed']['run_experiment_real_time_factor']['ideal']:.1f}×); "
              f"autarep sweep --workers 2: {result['sim_speed']['sweep_runs_per_s']:.1f} runs/s "
              f"against {result['sim_speed']['one_process_runs_per_s']:.1f} in one process "
              f"(executor {result['sim_speed']['executor_overhead_s_per_run']:.3f} s per run); "
              f"plant step {result['plant_period_us']['step_us']:.1f} µs, whole write "
              f"{result['plant_period_us']['write_us']:.1f} µs per period",
              "one period of autarep sim, µs: " + ", ".join(
                  f"{part} {us:.1f}" for part, us in result["period_budget"]["parts_us"].items())
              + f"; whole {result['period_budget']['period_us']:.1f} = "
              f"{result['period_budget']['period_over_floor']}× the Pinocchio floor",
              f"real-time loop at 1 kHz: jitter p99 {result['loop_jitter_p99_us']:.0f} µs, "
              f"{result['loop_jitter']['overruns']} overruns in "
              f"{result['loop_jitter']['cycles']} periods",
              f"HIL over a pty: round trip p99 {result['hil_round_trip_p99_us']:.0f} µs, "
              f"max rate with < 1 % overruns {result['hil_max_rate_hz']:.0f} Hz, "
              f"{result['hil']['bytes_per_cycle']} bytes per cycle",
              f"CAN (5 emulated CiA 402 drives, virtual bus): exchange p99 "
              f"{result['can_exchange_p99_us']:.0f} µs, max rate with < 1 % overruns "
              f"{result['can_max_rate_hz']:.0f} Hz (frames with their wire time at 1 Mbit/s: "
              f"{result['can']['max_rate_at_1Mbit_wire_hz']:.0f} Hz); trace: "
              f"{result['can']['frames_per_period_median']} frames, "
              f"{result['can']['bits_per_period_median']} bits per period (median), "
              f"{result['can']['bits_per_period_mean']:.0f} on average (computed "
              f"{result['can']['bits_per_period_computed']:.0f} with the gripper's TPDOs "
              f"every 10th, worst case {result['can']['bits_per_period_worst_case']:.0f}: at "
              f"most {result['can']['max_rate_at_1Mbit_hz']} Hz at 1 Mbit/s)",
              "worst travel under a held full torque [mrad, max over joints]: " + ", ".join(
                  f"{ms} ms {max(v):.0f}"
                  for ms, v in result["held_torque_travel"]["mrad_after_ms"].items()),
              "travel in the stop [mrad, max over joints], stop action vs outputs off "
              "(unbraked): " + "; ".join(
                  f"{name} {max(map(abs, r['with_action_mrad'])):.1f} vs "
                  f"{max(map(abs, r['outputs_off_unbraked_mrad'])):.0f}"
                  for name, r in result["stop_travel"].items()),
              "moving reference (examples/sine_realtime.toml), max error %, simulated → "
              "real-time HIL (target ≤ 2× + 0.1):"]
    lines += [f"  {name:<20} {r['simulated_pct']:.3f} → "
              f"{'-' if r['hil_pct'] is None else format(r['hil_pct'], '.3f')}  "
              f"({'met' if r['met'] else 'NOT met'}; {r['skipped_periods']} periods skipped, "
              f"{r['stop_reason']}); C board "
              f"{'-' if r['c_board_pct'] is None else format(r['c_board_pct'], '.3f')} "
              f"(≤ 1.2× the Python board's: {'met' if r['c_board_met'] else 'NOT met'})"
              for name, r in result["realtime_tracking"].items()]
    fw = result["firmware"]
    lines += [f"firmware C core: a Command exchange {fw['core_exchange']['p50_us']:.2f} µs p50 / "
              f"{fw['core_exchange']['p99_us']:.2f} µs p99 alone (-O2, this machine); as an "
              f"emulated board's receive, C {fw['board_exchange']['c']['p50_us']:.1f} / "
              f"{fw['board_exchange']['c']['p99_us']:.1f} µs against Python "
              f"{fw['board_exchange']['python']['p50_us']:.1f} / "
              f"{fw['board_exchange']['python']['p99_us']:.1f} µs; HIL round trip p99 C "
              f"{result['hil']['round_trip_c_board']['p99_us']:.0f} µs; memory (-Os): flash "
              f"{fw['memory']['flash_bytes']} B, static RAM {fw['memory']['static_ram_bytes']} B "
              f"+ the board's state {fw['memory']['board_state_bytes']} B"]
    loop = fw["closed_loop"]
    lines += [f"closed loop, {loop['example']} for {loop['duration_s']:g} s, max error %: "
              f"simulated {loop['simulated_pct']:.3f}; " + "; ".join(
                  f"{board} board " + (loop[board]["skipped"] if "skipped" in loop[board] else
                                       f"{loop[board]['max_error_pct']} "
                                       f"({loop[board]['stop_reason']})")
                  for board in ("python", "c", "qemu"))]
    live = result["dashboard_loop"]
    lines += ["live loop at 1 kHz in its own process, jitter p99 / overruns per 1000 periods, "
              "runs interleaved (target: dashboard ≤ 1.5× headless + 50 µs, ≤ headless + 1):"]
    lines += [f"  {name:<9} {live[name]['jitter_p99_us']:.0f} µs / "
              f"{live[name]['overruns_per_1000']:.2f} (median of {len(live[name]['runs'])}: "
              + ", ".join(f"{r['jitter_p99_us']:.0f} µs / {r['overruns_per_1000']:.2f}"
                          for r in live[name]["runs"]) + ")"
              for name in ("headless", "dashboard", "foxglove")]
    lines += [f"  {'met' if live['met'] else 'NOT met'}"]
    lines += ["lost frames (1 % in one direction) over the real-time emulator, worst of the "
              "runs: error / the lossless run's (target ≤ 1.2), d̂'s jump at a gap / its "
              "p99.9 elsewhere (target ≤ 1.5; in brackets over the whole run, with the "
              "observer's start), stops:"]
    lines += [f"  {name:<34} {r['error_ratio']:.2f}  {r['worst_jump_ratio']:.2f} "
              f"({r['worst_jump_ratio_whole_run']:.2f})  "
              f"{r['stops']}  ({'met' if r['met'] else 'NOT met'})"
              for name, r in result["lost_frames"].items()]
    lines += ["a loaded host (CPU-bound processes beside the loop), sine_realtime: completed "
              "within 2× simulated + 0.1 %, or overrun; never a stop that blames the arm:"]
    for key, label in (("loaded_host", "default priority"),
                       ("loaded_host_normal_class", "[loop] priority = 0")):
        lines += [f"  {name:<14} {label}, {', '.join(r['scheduling'])}: {r['stops']} errors "
                  f"{r['errors_pct']} (bound {r['bound_pct']}; "
                  f"{'met' if r['met'] else 'NOT met'})" for name, r in result[key].items()]
    col = result["collision_detection"]
    lines += ["collision residual, calibrated bound: detection delay [ms] per pulse size "
              "[τmax] (- not caught):"]
    lines += [f"  {name:<34} bound {r['bound_frac']:.3f} τmax tracking, "
              f"{r['transient_bound_frac']:.3f} in transients: " + ", ".join(
        f"{f:g} {'-' if d is None else format(d, '.0f')}"
        for f, d in zip(r["fractions_of_tau_max"], r["delay_ms"], strict=True))
        for name, r in col["delays"].items()]
    matrix = col["false_alarms"]
    lines += [f"  false alarms: {len(matrix['false_alarms'])} in {matrix['runs']} runs "
              f"(examples × laws × observers × drives, each calibrated on itself); other "
              f"stops: {len(matrix['other_stops'])}"]
    return "\n".join(lines)


def main(quick: bool, json_path: Path | None, figures: Path | None = None) -> int:
    result = run(quick, figures)
    print(report(result))
    if json_path is not None:
        json_path.parent.mkdir(parents=True, exist_ok=True)
        json_path.write_text(json.dumps(result, indent=2) + "\n")
    return 0 if all(math.isfinite(v) for v in result["control_step_us"].values()) else 1
