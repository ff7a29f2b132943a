"""The bench's link cells: the serial bridge over a pty (round trip, the highest rate) and the
CAN bus with five emulated CiA 402 drives (exchange, the highest rate, the frames per period)."""

from __future__ import annotations

import itertools
import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from autarep_hw.config import ExperimentConfig, default_config
from autarep_hw.experiment import run_experiment
from autarep_hw.faces.bench import lost_frames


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
