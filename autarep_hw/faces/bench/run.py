"""``autarep bench``: performance figures, each beside its floor or its peer, measured in one run.

Timings are medians of individually timed calls after a warm-up; ratios are formed from figures
of the same run. See docs/benchmarks.md for what limits each figure.
"""

from __future__ import annotations

import json
import math
import os
import platform
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from autarep_hw.faces.bench import firmware, lost_frames
from autarep_hw.faces.bench.links import can_bus, hil
from autarep_hw.faces.bench.period_budget import period_budget
from autarep_hw.faces.bench.realtime import dashboard_loop_timing, loop_jitter, realtime_tracking
from autarep_hw.faces.bench.report import report
from autarep_hw.faces.bench.speed import (
    cli_processes,
    peer_step,
    plant_period,
    ratios,
    step_timings,
    sweep_throughput,
    tune_throughput,
)
from autarep_hw.faces.bench.stops import held_torque_travel, stop_travel
from autarep_hw.faces.mcap_log import mcap_cost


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
        "tune_speed": tune_throughput(4 if quick else 40, 1 if quick else 3),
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
        "core_exchange": firmware.core_exchange(20000 if quick else 200000),
        "board_exchange": firmware.board_exchanges(500 if quick else 5000),
        "memory": firmware.static_memory(),
        "closed_loop": firmware.closed_loop_boards(QUICK_RUN_S if quick else 2.0)}
    live = dashboard_loop_timing(QUICK_RUN_S if quick else 5.0, 1 if quick else 3)
    result["headless_loop_jitter_p99_us"] = live["headless"]["jitter_p99_us"]
    result["dashboard_loop_jitter_p99_us"] = live["dashboard"]["jitter_p99_us"]
    result["dashboard_loop"] = live
    result["held_torque_travel"] = held_torque_travel()
    result["stop_travel"] = stop_travel()
    result["lost_frames"] = (lost_frames.drop_robustness(1, QUICK_RUN_S, ("sine_realtime",),
                                                         ("smc",))
                             if quick else lost_frames.drop_robustness(10))
    result["loaded_host"] = (lost_frames.loaded_host(1, (0, 1), QUICK_RUN_S, ("smc",)) if quick
                             else lost_frames.loaded_host(3))
    # the same cells with the loop and the board in the normal class ([loop] priority = 0)
    result["loaded_host_normal_class"] = (
        lost_frames.loaded_host(1, (0, 1), QUICK_RUN_S, ("smc",), priority=0) if quick
        else lost_frames.loaded_host(3, priority=0))
    result["collision_detection"] = collision_detection(quick, figures)
    result["machine"] = machine()
    result["quick"] = quick
    return result


def collision_detection(quick: bool, figures: Path | None) -> dict[str, Any]:
    """Detection delay against pulse size with the calibrated bound (and its figure in
    ``figures``), and the false-alarm matrix (autarep_hw.faces.bench.collision)."""
    import tempfile

    from autarep_hw.faces.bench import collision as cf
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


def main(quick: bool, json_path: Path | None, figures: Path | None = None) -> int:
    result = run(quick, figures)
    print(report(result))
    if json_path is not None:
        json_path.parent.mkdir(parents=True, exist_ok=True)
        json_path.write_text(json.dumps(result, indent=2) + "\n")
    return 0 if all(math.isfinite(v) for v in result["control_step_us"].values()) else 1
