"""What lost frames and a loaded host do to a run over the real-time bridge emulator on a pty
(``autarep bench``; docs/safety.md, "A lost frame").

A lost frame — a Command on its way to the board, or a State on its way back — is a longer
interval between two samples, and skipped periods on a host that cannot keep time are too: the
targets are that neither ends a run with a stop that blames the arm, that tracking stays within
1.2× of the same run without losses, and that the disturbance estimate d̂ jumps no more across
a gap than elsewhere (its largest jump at a gap, over the joints, at most 1.5× the 99.9th
percentile of its jumps away from gaps, over the joints), both scored where the error is: from
1 s after the reference starts. The whole run's jump ratio is reported beside it.
"""

from __future__ import annotations

import contextlib
import subprocess
from collections import Counter
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from autarep_hw import metrics
from autarep_hw.config import EXAMPLES, ExperimentConfig, default_config, load_config
from autarep_hw.experiment import ExperimentResult, run_experiment, worst_error_pct
from autarep_hw.metrics import away_from_stalls, estimate_jumps_at_gaps

SCENARIOS = {"default": None, "sine_realtime": EXAMPLES / "sine_realtime.toml"}
DROP_RATE = 0.01
DIRECTIONS = {"host_to_board": "--drop-rate", "board_to_host": "--drop-reply-rate"}
ERROR_RATIO_TARGET = 1.2
JUMP_RATIO_TARGET = 1.5
# stops that say the host could not keep time (or was asked to stop), not that the arm did
# something: what a loaded host may end with
HOST_STOPS = ("completed", "overrun")


def scenario(name: str, controller: str, duration_s: float | None = None) -> ExperimentConfig:
    path = SCENARIOS[name]
    base = load_config(path) if path is not None else default_config()
    return base.override(controller=controller, duration_s=duration_s)


def run_over_emulator(config: ExperimentConfig, emulator_args: list[str] | None = None,
                      **options: Any) -> ExperimentResult:
    """One run of ``config`` over a fresh real-time bridge emulator on a pty whose arm is
    ``config``'s file (``emulator_args``: more ``autarep emulate serial`` options;
    ``options``: the serial backend's)."""
    from autarep_hw.backend import open_backend
    from autarep_hw.sim_backend.emulate_cli import start_on_pty

    path = Path(config.source)
    child, port = start_on_pty(path if path.is_file() else None, emulator_args)
    try:
        with open_backend(f"serial:{port}", rate_hz=config.rate_hz, robot=config.robot,
                          **options) as arm:
            return run_experiment(config, arm)
    finally:
        child.kill()
        child.wait()


def figures(result: ExperimentResult, config: ExperimentConfig) -> dict[str, Any]:
    """A run's stop, worst max error % — scored away from this machine's own stalls
    (``metrics.away_from_stalls``, as the real-time tests do: a stall holds the torque for
    10–20 ms whether frames are lost or not) — and d̂'s jumps across lost frames against
    elsewhere, scored where the error is (from ``metrics.WINDOW_AFTER_START_S`` after the
    reference starts) and over the whole run (``*_whole_run``: with the observer's first
    periods after its reset, where d̂ converges by up to 2–3 N·m a period and a gap spans
    three of them)."""
    log, s = result.log, result.summary
    t = log.t[:log.count]
    d_hat = log.values["d_hat"][:log.count]
    spec = config.trajectory
    window_s = spec.start_s + metrics.WINDOW_AFTER_START_S
    dt = 1.0 / s["rate_hz"]
    gaps, at_gap, away = estimate_jumps_at_gaps(t, d_hat, dt, from_s=window_s)
    all_gaps, at_gap_all, away_all = estimate_jumps_at_gaps(t, d_hat, dt)
    rows = away_from_stalls(t, start_s=window_s)
    pct, _ = metrics.tracking(t[rows], log.values["q_d"][:log.count][rows],
                              log.values["q"][:log.count][rows],
                              spec.reference_amplitude(config.duration_s), spec.start_s)
    scored = metrics.worst(pct)
    return {"stop_reason": s["stop_reason"], "message": s["message"],
            "max_error_pct": round(scored, 4), "summary_error_pct": round(worst_error_pct(s), 4),
            "gaps": gaps, "gaps_whole_run": all_gaps,
            "jump_ratio": round(float(at_gap / max(away, 1e-9)), 3),
            "jump_at_gap_nm": round(at_gap, 3), "jump_p999_away_nm": round(away, 3),
            "jump_ratio_whole_run": round(float(at_gap_all / max(away_all, 1e-9)), 3),
            "timeouts": s["counters"].get("timeouts", 0) if s["counters"] else 0,
            "skipped_periods": s["skipped_periods"], "overruns": s["overruns"],
            "jitter_p99_us": s["period_jitter_p99_us"], "scheduling": s["scheduling"]}


def drop_robustness(runs: int, duration_s: float | None = None,
                    scenarios: tuple[str, ...] = tuple(SCENARIOS),
                    controllers: tuple[str, ...] = ("smc", "pbc")) -> dict[str, Any]:
    """Per scenario (of SCENARIOS) × law (of ``controllers``) × direction: one run without
    losses, then ``runs``
    runs with DROP_RATE of the frames lost in that direction, each run losing other frames
    (``--link-seed`` 1 … runs); the stops, the worst error against the lossless run's, the
    worst jump at a gap against the p99.9 elsewhere."""
    out: dict[str, Any] = {}
    for name in scenarios:
        for controller in controllers:
            config = scenario(name, controller, duration_s)
            clean = figures(run_over_emulator(config), config)
            for direction, flag in DIRECTIONS.items():
                lossy = [figures(run_over_emulator(config, [flag, str(DROP_RATE),
                                                            "--link-seed", str(seed)]), config)
                         for seed in range(1, runs + 1)]
                worst_error = max(r["max_error_pct"] for r in lossy)
                jump_ratio = max(r["jump_ratio"] for r in lossy)
                whole_run = max(r["jump_ratio_whole_run"] for r in lossy)
                stops = Counter(r["stop_reason"] for r in lossy)
                out[f"{name}/{controller}/{direction}"] = {
                    "runs": runs, "stops": dict(stops),
                    "clean_error_pct": clean["max_error_pct"],
                    "worst_error_pct": worst_error,
                    "error_ratio": round(worst_error / clean["max_error_pct"], 3),
                    "worst_jump_ratio": round(jump_ratio, 3),
                    "worst_jump_ratio_whole_run": round(whole_run, 3),
                    "gaps_per_run": round(sum(r["gaps"] for r in lossy) / runs, 1),
                    "gaps_per_run_whole_run": round(sum(r["gaps_whole_run"] for r in lossy)
                                                    / runs, 1),
                    "met": (stops == Counter({"completed": runs})
                            and worst_error <= ERROR_RATIO_TARGET * clean["max_error_pct"]
                            and jump_ratio <= JUMP_RATIO_TARGET)}
    return out


@contextlib.contextmanager
def cpu_hogs(count: int) -> Iterator[None]:
    """``count`` CPU-bound processes (``yes > /dev/null``) for the length of the block."""
    hogs = [subprocess.Popen(["yes"], stdout=subprocess.DEVNULL) for _ in range(count)]
    try:
        yield
    finally:
        for hog in hogs:
            hog.kill()
            hog.wait()


def loaded_host(runs: int, hogs: tuple[int, ...] = (0, 1, 2), duration_s: float | None = None,
                controllers: tuple[str, ...] = ("smc", "pbc"),
                priority: int | None = None) -> dict[str, Any]:
    """``examples/sine_realtime.toml`` (each law of ``controllers`` with the momentum DO) with
    ``hogs`` CPU-bound processes beside the loop (0: the quiet machine, the cells' baseline):
    each run completes within the real-time tracking bound (2 × the simulated error + 0.1 %) or
    stops as ``overrun``, never with a stop that blames the arm. ``priority``: the loop's and
    the emulated board's SCHED_FIFO priority (None: the default, as a user gets it; 0: the
    normal class); each cell says what the loop got (``scheduling``), and each run's skipped
    periods, overruns and start-lateness p99 [µs] (docs/realtime.md)."""
    out: dict[str, Any] = {}
    board = [] if priority is None else ["--priority", str(priority)]
    for controller in controllers:
        config = scenario("sine_realtime", controller, duration_s)
        if priority is not None:
            config = config.with_tables(loop={**config.doc.get("loop", {}), "priority": priority})
        bound = 2 * worst_error_pct(run_experiment(config).summary) + 0.1
        for count in hogs:
            with cpu_hogs(count):
                results = [figures(run_over_emulator(config, board), config)
                           for _ in range(runs)]
            ok = [r["stop_reason"] == "overrun" or (r["stop_reason"] == "completed"
                                                     and r["max_error_pct"] <= bound)
                  for r in results]
            out[f"{controller}/{count}_busy"] = {
                "bound_pct": round(bound, 3), "stops": dict(Counter(r["stop_reason"]
                                                                    for r in results)),
                "errors_pct": [r["max_error_pct"] for r in results],
                "periods": round(config.duration_s * config.rate_hz),
                "skipped_periods": [r["skipped_periods"] for r in results],
                "overruns": [r["overruns"] for r in results],
                "jitter_p99_us": [r["jitter_p99_us"] for r in results],
                "scheduling": sorted({r["scheduling"] for r in results}),
                "messages": [r["message"] for r in results if r["message"]],
                "met": all(ok)}
    return out
