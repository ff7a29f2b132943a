"""``autarep calibrate``: run the calibration routines on a backend, with a progress bar per
step (rich), a one-screen report, and the calibration file written only when every step
finished. Exit codes as for a run: 0 done, 2 bad input, 3 stopped (outputs off, no file),
130 Ctrl-C (no file)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from autarep_hw.stop_reasons import STOP_REASONS

if TYPE_CHECKING:
    from autarep_hw.calibration.routine import CalibrationResult
    from autarep_hw.config import ExperimentConfig


def add_parser(sub: argparse._SubParsersAction) -> None:
    cal = sub.add_parser("calibrate", help="find encoder offsets, directions and friction")
    cal.add_argument("--backend", required=True, metavar="URL",
                     help="sim, serial:PORT or can:INTERFACE:CHANNEL")
    cal.add_argument("--emulate", action="store_true",
                     help="with --backend serial: start the bridge emulator on a pty and use "
                     "it; with --backend can:…: emulated CiA 402 drives on that bus")
    cal.add_argument("--config", type=Path, help="experiment file: the robot, the rate and "
                     "(simulated arm, emulator) the true arm in [plant]")
    cal.add_argument("--out", type=Path, required=True, metavar="FILE",
                     help="the calibration file to write (TOML, version 3); with --joints an "
                     "existing FILE is updated on those joints only, and --steps collision "
                     "without homing takes its angles from an existing FILE")
    cal.add_argument("--joints", metavar="NAME,…", help="only these joints (default: all)")
    cal.add_argument("--steps", default="direction,homing,friction", metavar="STEP,…",
                     help="of direction, homing, friction, dynamics, collision (default: the "
                     "first three; dynamics also writes FILE's stem + .robot.toml; collision "
                     "runs --config's experiment and writes each joint's collision bound)")
    cal.add_argument("--watchdog-ms", type=int, metavar="MS",
                     help="with --backend serial or can: the device's watchdog (default 30)")
    cal.add_argument("--reply-timeout-ms", type=float, metavar="MS",
                     help="with --backend serial or can: how long to wait for the device's "
                     "reply each period (default 10; 100 against a lock-step emulator)")


def run(args: argparse.Namespace) -> int:
    import tempfile

    import tomli_w

    from autarep_hw.config import default_config, from_dict, load_config
    from autarep_hw.sim_backend.emulated import emulated
    config = load_config(args.config) if args.config else default_config()
    if not args.emulate:
        return _calibrate(args, config, args.backend)
    # the arm is [robot] and [plant]; the experiment's [[disturbance]] entries are test signals
    # (the default's are 20 % of each joint's torque limit), not part of the arm
    arm_doc = {key: value for key, value in config.doc.items() if key != "disturbance"}
    with tempfile.TemporaryDirectory() as workdir:
        arm_file = Path(workdir) / "arm.toml"
        arm_file.write_text(tomli_w.dumps(arm_doc))
        arm = from_dict(arm_doc, str(arm_file), config.robot)
        with emulated(args.backend, arm, arm_file) as (url, _):
            return _calibrate(args, config, url)


def _calibrate(args: argparse.Namespace, config: ExperimentConfig, url: str) -> int:
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    from autarep_hw.backend import open_backend
    from autarep_hw.calibration.driver import CalibrationAbort
    from autarep_hw.calibration.dynamics import write_robot_file
    from autarep_hw.calibration.routine import calibrate
    from autarep_hw.calibration_file import load_calibration, write_calibration
    from autarep_hw.faces.device_options import device_options
    from autarep_hw.loop import StopFlag, signals_as_stop
    steps = [s.strip() for s in args.steps.split(",") if s.strip()]
    joints = [j.strip() for j in args.joints.split(",")] if args.joints else None
    angles_from_file = "collision" in steps and "homing" not in steps
    base = (load_calibration(args.out, config.robot.joint_names)
            if args.out.exists() and (joints or angles_from_file) else None)
    options = ({**config.sim_options(), "disturbance": []} if url == "sim"
               else {"rate_hz": config.rate_hz, "robot": config.robot})
    options.update(device_options(args, url))
    flag = StopFlag()
    with open_backend(url, **options) as backend, signals_as_stop(flag), \
            Progress(TextColumn("{task.description:<28}"), BarColumn(),
                     TextColumn("{task.fields[joint]:<12}"), TimeElapsedColumn(),
                     auto_refresh=False) as bars:
        # redrawn when a joint is done, never from rich's own thread: that thread holds the
        # interpreter while it draws, and the loop beside it must not wait in real time
        tasks = {step: bars.add_task(step, total=1.0, joint="", start=False)
                 for step in steps}

        def advance(step: str, joint: str, fraction: float) -> None:
            bars.start_task(tasks[step])
            bars.update(tasks[step], completed=fraction, joint=joint, refresh=True)
        try:
            result = calibrate(backend, config.robot, steps=steps, joints=joints,
                               rate_hz=config.rate_hz, progress=advance, stop=flag,
                               experiment=config, base=base)
        except CalibrationAbort as abort:
            bars.stop()
            print(f"autarep: stopped: {abort.reason}: {abort}; the outputs are off, "
                  f"{args.out} not written", file=sys.stderr)
            return STOP_REASONS.get(abort.reason, ("", 3))[1]
    print(report(result))
    identified = None
    if result.dynamics is not None:
        robot_file = args.out.with_name(args.out.stem + ".robot.toml")
        write_robot_file(robot_file, result.dynamics, config.robot,
                         f"identified by autarep calibrate on {url} from {config.robot.source}")
        identified = robot_file.name
        print(f"wrote {robot_file} (try it: [controller] model = \"{robot_file}\")")
    write_calibration(args.out, result.calibration(base), config.robot.joint_names,
                      Path(config.robot.source).stem, url, identified)
    not_homed = result.not_homed(base)
    print(f"wrote {args.out}" + (f" (updated: {', '.join(joints or [])})" if base else "")
          + (f"; not homed, offset from the start pose q = 0: {', '.join(not_homed)}"
             if not_homed else ""))
    return 0


def report(result: CalibrationResult) -> str:
    """One screen: per joint what each step found, with its residual; the time per step."""
    names = result.robot.joint_names
    lines = [f"{'joint':<12} {'dir':>4} {'offset rad':>11} {'span err %':>10} "
             f"{'Coulomb N·m':>12} {'viscous N·m·s':>14} {'fit RMS N·m':>12}"]
    for j in result.joints:
        d, h, f = result.direction.get(j), result.homing.get(j), result.friction.get(j)
        direction = h.direction if h else (d.direction if d else None)
        lines.append(
            f"{names[j]:<12} {'' if direction is None else f'{direction:+d}':>4} "
            f"{'' if h is None else f'{h.encoder_offset_rad:+.5f}':>11} "
            f"{'' if h is None else f'{h.span_error * 100:+.3f}':>10} "
            f"{'' if f is None else f'{f.coulomb_nm:.4f}':>12} "
            f"{'' if f is None else f'{f.viscous_nm_s:.4f}':>14} "
            f"{'' if f is None else f'{f.residual_nm:.1e}':>12}")
    suspects = [names[j] for j, h in result.homing.items() if h.scale_suspect]
    if suspects:
        lines.append(f"span off by more than 1 % (counts per radian?): {', '.join(suspects)}")
    dyn = result.dynamics
    if dyn is not None:
        lines.append(f"dynamics: {dyn.rank} base parameters of {dyn.columns} columns; "
                     f"projected to a rigid body: {', '.join(dyn.projected) or 'none'}")
        lines.append("  torque prediction RMS on the held-out motion [N·m], identified / "
                     "nominal: " + ", ".join(
                         f"{names[j]} {dyn.validation_rms_nm[j]:.4f} / {dyn.nominal_rms_nm[j]:.4f}"
                         for j in range(len(names))) + f"  ({dyn.improvement:.1f}× better)")
    col = result.collision
    if col is not None:
        from autarep_hw.calibration.collision import FLOOR_FRAC, MARGIN
        lines.append(f"collision residual over the experiment ({col.samples} periods tracking, "
                     f"{col.transient_samples} in transients), envelope → bound (×{MARGIN:g}, "
                     f"at least {FLOOR_FRAC:g} τmax) [N·m], tracking / transient: " + ", ".join(
                         f"{names[j]} {col.envelope_nm[j]:.3f} → {col.bound_nm[j]:.3f} / "
                         f"{col.transient_envelope_nm[j]:.3f} → {col.transient_bound_nm[j]:.3f}"
                         for j in range(len(names))))
    lines.append("time per step, on the arm's clock / wall: " + "; ".join(
        f"{step} {sim:.1f} s / {wall:.1f} s" for step, (sim, wall) in result.timing.items()))
    return "\n".join(lines)
