"""``run_experiment(config, backend=None)``: one run of the loop, its metrics and its files."""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from autarep_hw import kinematics, metrics
from autarep_hw.atomic_file import write_atomically
from autarep_hw.backend import Backend, open_backend
from autarep_hw.config import ExperimentConfig
from autarep_hw.loop import LoopResult, Snapshot, StopFlag, run_loop
from autarep_hw.runlog import REALTIME_FLUSH_ROWS, RunLog, flush_rows_for
from autarep_hw.safety import Supervisor
from autarep_hw.sequence import GripperSequence, arrival_delays
from autarep_hw.stop_reasons import STOP_REASONS
from autarep_hw.trajectory import (
    Trajectory,
    check_step_within_tracking_limit,
    check_within_drive_envelope,
    check_within_soft_limits,
    check_within_speed_limit,
)

EXIT_CODES = {reason: code for reason, (_, code) in STOP_REASONS.items()}


@dataclass
class ExperimentResult:
    summary: dict[str, Any]
    log: RunLog
    loop: LoopResult

    @property
    def exit_code(self) -> int:
        return EXIT_CODES[self.summary["stop_reason"]]


def _clean(values: list[float | None] | None) -> list[float | None] | None:
    if values is None:
        return None
    return [None if v is None or not math.isfinite(v) else round(v, 9) for v in values]


def summarise(config: ExperimentConfig, backend: Backend, controller: dict[str, Any],
              observer: dict[str, Any], log: RunLog, loop: LoopResult,
              waits_s: np.ndarray | None = None) -> dict[str, Any]:
    """The summary.json dict of DESIGN.md (plus gains, counters and the stop message);
    ``waits_s``: how much later than planned the reference reached each waypoint [s] (the
    gripper's waits)."""
    t, q_d, q = log.column("t"), log.column("q_d"), log.column("q")
    spec = config.trajectory
    amplitude = spec.reference_amplitude(config.duration_s)
    max_pct, rms = metrics.tracking(t, q_d, q, amplitude, spec.start_s)
    has_truth = backend.true_disturbance() is not None
    obs_rms = (metrics.observer_rms(t, log.column("d_hat"), log.column("d_true"), spec.start_s)
               if has_truth else None)
    simulated_s = (loop.cycles + loop.skipped) / config.rate_hz
    return {
        **({} if config.robot.tool_frame is None else
           {"tool_error_mm": tool_summary(config, t, q_d, q, waits_s)}),
        **({} if not spec.has_gripper_actions() or waits_s is None else
           {"waypoint_waits_s": [round(float(w), 4) for w in waits_s]}),
        **({} if (objects := backend.objects()) is None else {"objects": objects}),
        "controller": config.controller_type,
        "observer": config.observer_type,
        "backend": backend.url,
        "joints": backend.joint_names,
        "rate_hz": config.rate_hz,
        "duration_s": config.duration_s,
        "cycles": loop.cycles,
        "max_error_pct": _clean(max_pct),
        "rms_error_rad": _clean(rms),
        "observer_rms_error_nm": _clean(list(obs_rms)) if obs_rms is not None else None,
        "overruns": loop.overruns,
        "skipped_periods": loop.skipped,
        "longest_stall_ms": round(loop.longest_stall_s * 1e3, 3),
        "period_jitter_p50_us": round(loop.jitter_us(50), 3),
        "period_jitter_p99_us": round(loop.jitter_us(99), 3),
        "period_jitter_max_us": round(loop.jitter_us(100), 3),
        "real_time_factor": round(simulated_s / loop.wall_s, 3) if loop.wall_s > 0 else None,
        "scheduling": loop.scheduling,
        "stop_reason": loop.stop_reason,
        "message": loop.message,
        "stop_action": loop.stop_action,
        "stop_travel_rad": _clean(None if loop.stop_travel_rad is None
                                  else loop.stop_travel_rad.tolist()),
        "metric_window_start_s": spec.start_s + metrics.WINDOW_AFTER_START_S,
        "gains": {"controller": controller, "observer": observer},
        "counters": backend.counters(),
        "config": config.source,
    }


def tool_summary(config: ExperimentConfig, t: np.ndarray, q_d: np.ndarray,
                 q: np.ndarray, waits_s: np.ndarray | None = None) -> dict[str, Any]:
    """summary.json's ``tool_error_mm`` (metrics.py): max and RMS over the metric window [mm],
    and for a waypoints reference the error at each waypoint's arrival (planned, plus
    ``waits_s`` [s]; None after the run's end) from the waypoint's target (its tool pose, or its
    angles' tool point)."""
    robot, spec = config.robot, config.trajectory
    p, p_d = kinematics.tool_positions(robot, q), kinematics.tool_positions(robot, q_d)
    largest, rms = metrics.tool_error(t, p_d, p, spec.start_s)
    out: dict[str, Any] = {"max": _round_mm(largest), "rms": _round_mm(rms)}
    if spec.waypoints:
        at: list[float | None] = []
        waits = waits_s if waits_s is not None else np.zeros(len(spec.waypoints))
        for waypoint, arrival in zip(spec.waypoints, spec.arrivals() + waits, strict=True):
            if len(t) == 0 or arrival > t[-1] + 1e-9:
                at.append(None)
                continue
            row = int(np.searchsorted(t, arrival - 1e-9))
            target = (waypoint.tool.position if waypoint.tool is not None
                      else kinematics.tool_positions(robot, waypoint.q[None, :])[0])
            at.append(_round_mm(float(np.linalg.norm(p[row] - target)) * 1e3))
        out["at_waypoints"] = at
    return out


def _round_mm(value: float) -> float | None:
    return round(value, 4) if math.isfinite(value) else None


def run_experiment(config: ExperimentConfig, backend: Backend | None = None, *,
                   out_dir: str | Path | None = None,
                   on_period: Callable[[Snapshot], None] | None = None,
                   supervisor: Supervisor | None = None,
                   stop_flag: StopFlag | None = None) -> ExperimentResult:
    """Run the experiment on ``backend`` (default: the simulated arm of the config's [plant] and
    [[disturbance]]). With ``out_dir``, streams ``log.csv`` as it runs (flushed at least every
    100 ms of run time) and writes ``summary.json`` atomically at the end — also after a safe
    stop. Raises ConfigError before the arm moves if the reference leaves the soft limits or
    is faster than the drives can follow. A
    backend passed in is left open; one opened here is closed. A backend on its own clock
    (``lockstep`` False: hardware) always runs in real time. ``supervisor``: the arm's safety
    supervisor, kept across runs (default: a new one from [safety]); a latched one refuses to
    start (stop_reason "latched") until reset. ``stop_flag``: ends the run on request."""
    own_backend = backend is None
    arm = backend if backend is not None else open_backend("sim", **config.sim_options())
    out = Path(out_dir) if out_dir is not None else None
    try:
        controller, observer = config.make_controller(), config.make_observer()
        first = arm.read()
        check_within_soft_limits(config.trajectory, first.q, config.robot,
                                 config.safety.margin_rad, config.duration_s,
                                 config.where("trajectory"))
        check_step_within_tracking_limit(config.trajectory, config.safety.tracking_error_limit,
                                         config.robot.joint_names, config.where("trajectory"))
        check_within_speed_limit(config.trajectory, config.robot, config.duration_s,
                                 config.where("trajectory"), first.q)
        check_within_drive_envelope(config.trajectory, first.q, config.robot,
                                    config.duration_s, config.where("trajectory"))
        # (a backend without a gripper: its set_gripper refuses, or the wait runs out)
        sequence = (GripperSequence(config.trajectory)
                    if config.trajectory.has_gripper_actions() else None)
        cycles = round(config.duration_s * config.rate_hz)
        if out is not None:
            out.mkdir(parents=True, exist_ok=True)
        realtime = config.realtime or not arm.lockstep
        log = RunLog(arm.joint_names, cycles, arm.true_disturbance() is not None,
                     out / "log.csv" if out is not None else None,
                     flush_rows=(REALTIME_FLUSH_ROWS if realtime
                                 else flush_rows_for(config.rate_hz)))
        try:
            loop = run_loop(arm, config.control_robot, controller, observer,
                            Trajectory(config.trajectory, first.q),
                            supervisor if supervisor is not None else Supervisor(config.safety),
                            log, rate_hz=config.rate_hz, cycles=cycles, realtime=realtime,
                            on_period=on_period, stop_flag=stop_flag,
                            friction=feedforward_friction(config, arm),
                            known_friction=model_friction(config, arm),
                            priority=config.priority, sequence=sequence)
        finally:
            log.close()
        summary = summarise(config, arm, controller.describe(), observer.describe(), log, loop,
                            arrival_delays(sequence, len(config.trajectory.waypoints)))
        if out is not None:
            write_atomically(out / "summary.json", json.dumps(summary, indent=2) + "\n")
        return ExperimentResult(summary, log, loop)
    finally:
        if own_backend:
            arm.close()


def feedforward_friction(config: ExperimentConfig,
                         backend: Backend) -> tuple[np.ndarray, np.ndarray] | None:
    """With [controller] friction_feedforward: the friction to feed forward (``model_friction``);
    None without the option."""
    return model_friction(config, backend) if config.friction_feedforward else None


def model_friction(config: ExperimentConfig,
                   backend: Backend) -> tuple[np.ndarray, np.ndarray]:
    """The friction the control model knows (Coulomb [N·m], viscous [N·m·s/rad], shape (n,)):
    measured, from the backend's calibration file where it has one, else the control model's
    nominal friction."""
    cal = backend.calibration
    if cal is not None and cal.coulomb_nm is not None and cal.viscous_nm_s is not None:
        drive = config.control_robot.drive
        return (np.where(np.isnan(cal.coulomb_nm), drive.coulomb_nm, cal.coulomb_nm),
                np.where(np.isnan(cal.viscous_nm_s), drive.viscous_nm_s, cal.viscous_nm_s))
    return config.control_robot.drive.coulomb_nm, config.control_robot.drive.viscous_nm_s


def worst_error_pct(summary: dict[str, Any]) -> float:
    """The paper's single number: max over joints of max_error_pct."""
    return metrics.worst(summary["max_error_pct"])

