"""The ``autarep`` command line. Exit codes: 0 done, 2 bad input, 3 safety/link stop, 130 Ctrl-C."""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
import warnings
from pathlib import Path
from typing import TYPE_CHECKING, Any, TextIO

from autarep_hw import latch
from autarep_hw.errors import AutarepError, ConfigError
from autarep_hw.faces import calibrate as calibrate_face
from autarep_hw.faces.cli_parser import build_parser
from autarep_hw.faces.device_options import device_options
from autarep_hw.sim_backend import emulate_cli
from autarep_hw.stop_reasons import DEVICE_LATCHED, UNLATCHED

if TYPE_CHECKING:       # each command imports what it runs: `--help` and `--version` stay fast
    from autarep_hw.config import ExperimentConfig
    from autarep_hw.experiment import ExperimentResult
    from autarep_hw.faces.tune import Gain


def _config(args: argparse.Namespace) -> ExperimentConfig:
    from autarep_hw.config import default_config, load_config
    overrides = {"controller": args.controller, "observer": args.observer,
                 "duration_s": args.duration, "realtime": args.realtime}
    return (load_config(args.config, **overrides) if args.config
            else default_config(**overrides))


def board_timing_line(counters: dict[str, int], rate_hz: float) -> str:
    """The board's measurement of itself over the run (GetTiming), against the period."""
    c = counters
    return (f"board ({c['board_clock_hz'] / 1e6:.0f} MHz clock): tick max "
            f"{c['board_tick_max_ns'] / 1e3:.1f} µs, mean {c['board_tick_mean_ns'] / 1e3:.1f} µs; "
            f"a request's handling max {c['board_exchange_max_ns'] / 1e3:.1f} µs, mean "
            f"{c['board_exchange_mean_ns'] / 1e3:.1f} µs; of a {1e6 / rate_hz:.0f} µs period")


def _print_run(result: ExperimentResult) -> None:
    from autarep_hw.sim_backend.scene import REACH_M
    s = result.summary
    pct = ", ".join(f"{j} {v:.3f}" if v is not None else f"{j} -"
                    for j, v in zip(s["joints"], s["max_error_pct"], strict=True))
    print(f"{s['controller']}+{s['observer']} on {s['backend']}: {s['stop_reason']} after "
          f"{s['cycles']} cycles; max error % [{pct}]; real-time factor {s['real_time_factor']}")
    if s["scheduling"] is not None:
        print(f"real time ({s['scheduling']}): period jitter p50 "
              f"{s['period_jitter_p50_us']:.0f} µs, p99 {s['period_jitter_p99_us']:.0f} µs, "
              f"max {s['period_jitter_max_us']:.0f} µs; "
              f"{s['overruns']} overruns, {s['skipped_periods']} periods skipped, longest "
              f"stall {s['longest_stall_ms']:.1f} ms")
    tool = s.get("tool_error_mm")
    if tool is not None and tool["max"] is not None:
        waypoints = tool.get("at_waypoints")
        print(f"tool error: max {tool['max']:.2f} mm, RMS {tool['rms']:.2f} mm"
              + ("" if waypoints is None else "; at the waypoints " + ", ".join(
                  "-" if e is None else f"{e:.2f}" for e in waypoints) + " mm"))
    for number, thing in enumerate(s.get("objects", []), start=1):
        if not thing["held_s"]:
            print(f"object {number} (at {thing['start_m']} m, [[plant.object]] #{number}) was "
                  f"never grasped: the fingers never closed on it with the tool point within "
                  f"{REACH_M * 1e3:g} mm of its grasp point")
    link = {k: v for k, v in s["counters"].items() if not k.startswith("board_")}
    if link:
        print("link: " + ", ".join(f"{k} {v}" for k, v in link.items()))
    if "board_clock_hz" in s["counters"]:
        print(board_timing_line(s["counters"], s["rate_hz"]))
    if s["message"]:
        print(f"stop: {s['message']}")


def cmd_run(args: argparse.Namespace, url: str) -> int:
    from autarep_hw.backend import open_backend
    from autarep_hw.calibration_file import load_calibration
    from autarep_hw.experiment import run_experiment
    from autarep_hw.sim_backend.emulated import check_emulated, emulated
    if args.mcap and args.out is None:
        raise ConfigError("--mcap needs --out DIR (it writes DIR/run.mcap beside the log)")
    config = _config(args)
    calibration = (load_calibration(args.calibration, config.robot.joint_names)
                   if args.calibration else None)
    config = config.with_calibration(calibration, args.calibration or "")
    adapted = config.rate_defaults()
    if adapted is not None:
        print(adapted)
    emulate = getattr(args, "emulate", False)
    options = (config.sim_options() if url == "sim"
               else {"rate_hz": config.rate_hz, "robot": config.robot})
    options.update(device_options(args, url))
    if emulate:
        check_emulated(url)
    board = getattr(args, "board", "python")
    if board != "python" and not (emulate and url.startswith("serial")):
        raise ConfigError(f"--board {board}: only with --backend serial --emulate (the board "
                          "an emulator runs)")
    if board == "qemu":
        from autarep_hw.sim_backend import qemu_board
        qemu_board.check_rate(config)
    # a real arm's latched stop outlives the process (autarep_hw/latch.py), kept under the
    # arm's own ID where it reports one; an emulated device started for this run, and the
    # simulated arm, start fresh
    persistent = url != "sim" and not emulate
    given = url
    with contextlib.ExitStack() as stack:
        if emulate:
            url, started = stack.enter_context(
                emulated(url, config, args.config, getattr(args, "node_ids", None),
                         getattr(args, "bitrate", None), getattr(args, "gripper_node_id", None),
                         board=board))
            print(started)
        backend = stack.enter_context(open_backend(url, calibration=calibration, **options))
        key = latch.latch_key(url, backend.arm_id)
        latched = latch.read_latch(key) if persistent else None
        if latched is not None:
            print(f"autarep: stopped: {latch.whose(url, backend.arm_id)}: a stop is latched "
                  f"since {latched['since']} ({latched['reason']}: {latched['message']}); "
                  f"check the arm, then run autarep reset --backend {given}", file=sys.stderr)
            return 3
        result = run_experiment(config, backend, out_dir=args.out)
    _print_run(result)
    if args.mcap:
        _write_mcap(args.out / "run.mcap", config, result)
    reason = result.summary["stop_reason"]
    if persistent and reason not in UNLATCHED | DEVICE_LATCHED:
        path = latch.write_latch(key, url, reason, result.summary["message"])
        print(f"latched: {latch.whose(url, backend.arm_id)}: {path} "
              f"(autarep reset --backend {given} clears it)")
    return result.exit_code


def _experiment_text(config: ExperimentConfig) -> str:
    import tomli_w
    source = Path(config.source)
    return source.read_text() if source.is_file() else tomli_w.dumps(config.doc)


def _write_mcap(path: Path, config: ExperimentConfig, result: ExperimentResult) -> None:
    from autarep_hw.faces.mcap_log import QUANTITIES, waypoint_targets, write_mcap
    log = result.log
    columns = {name: log.column(name) for name in QUANTITIES if name in log.values}
    write_mcap(path, config.robot, result.summary["joints"], log.column("t"), columns,
               result.summary, _experiment_text(config),
               waypoint_targets(config.robot, config.trajectory.waypoints))
    print(f"wrote {path}")


def cmd_log_convert(args: argparse.Namespace) -> int:
    """log.csv → MCAP, with summary.json beside it where there is one (its experiment file
    gives the robot unless --config says)."""
    from autarep_hw.config import default_config, load_config
    from autarep_hw.faces.mcap_log import read_log_csv, waypoint_targets, write_mcap
    summary_path = args.log_csv.with_name("summary.json")
    try:
        summary = json.loads(summary_path.read_text()) if summary_path.is_file() else None
    except (OSError, json.JSONDecodeError) as exc:
        raise ConfigError(f"{summary_path}: not a readable summary ({exc})") from None
    recorded = (summary or {}).get("config")           # the run's file, where it had one
    if args.config is not None:
        config = load_config(args.config)               # a bad --config is an error, never
    elif recorded is not None and Path(recorded).is_file():     # silently the built-in arm
        config = load_config(recorded)
    else:
        config = default_config()
    t, columns = read_log_csv(args.log_csv, config.robot.joint_names)
    write_mcap(args.mcap, config.robot, config.robot.joint_names, t, columns, summary,
               _experiment_text(config),
               waypoint_targets(config.robot, config.trajectory.waypoints))
    print(f"wrote {args.mcap} ({len(t)} periods)")
    return 0


def cmd_reset(args: argparse.Namespace) -> int:
    """Clear the latched stop of the arm behind ``--backend``: the device is opened (never
    enabled) to read its ID; a latch kept under the URL (a device without an ID) goes too."""
    from autarep_hw.backend import open_backend
    from autarep_hw.config import default_config, load_config
    url = args.backend
    config = load_config(args.config) if args.config else default_config()
    options: dict[str, Any] = ({} if url == "sim"
                                  else {"rate_hz": config.rate_hz, "robot": config.robot})
    try:
        with open_backend(url, **options) as backend:
            arm_id = backend.arm_id
    except AutarepError as exc:
        raise ConfigError(f"autarep reset: cannot read the arm's ID from {url} ({exc}); "
                          "connect and power the arm, then reset it") from None
    cleared = [record for key in dict.fromkeys((latch.latch_key(url, arm_id),
                                                latch.latch_key(url, None)))
               if (record := latch.clear_latch(key)) is not None]
    if not cleared:
        print(f"{latch.whose(url, arm_id)}: nothing latched")
    for record in cleared:
        print(f"{latch.whose(url, arm_id)}: cleared the stop latched since {record['since']} "
              f"({record['reason']}: {record['message']})")
    return 0


def cmd_demo(args: argparse.Namespace) -> int:
    from autarep_hw.config import default_config, load_config
    from autarep_hw.faces import demo
    base = load_config(args.config) if args.config else default_config()
    return demo.run(base, base.source if args.config else demo.BUILT_IN, args.out)


def cmd_reproduce(args: argparse.Namespace) -> int:
    from autarep_hw.faces.reproduce.run import markdown, reproduce
    table = reproduce(args.out, args.workers)
    print(markdown(table))
    print(f"wrote {args.out}/table1.md, table1.json and fig*.png")
    return 0


def cmd_sweep(args: argparse.Namespace) -> int:
    from autarep_hw.config import default_config, load_config
    from autarep_hw.faces.sweep import Variation, dask_executor, sweep
    config = load_config(args.config) if args.config else default_config()
    variations = [Variation.parse(v) for v in args.vary]
    _local_workers_only(args, "sweep")
    executor = dask_executor(args.dask) if args.dask else None
    results = sweep(config, variations, args.seeds, args.out, executor, args.workers)
    print(f"{len(results)} runs; wrote {args.out}/sweep.csv and "
          f"{', '.join('sweep_' + v.name.replace('.', '_') + '.png' for v in variations)}")
    return 0


def _local_workers_only(args: argparse.Namespace, command: str) -> None:
    """--workers counts local processes: an error beside --dask (the cluster has its own)."""
    if args.dask and args.workers:
        raise ConfigError(f"autarep {command}: --workers is for local processes, not with "
                          "--dask (the cluster has its own)")


def cmd_tune(args: argparse.Namespace) -> int:
    from autarep_hw.config import default_config, load_config
    from autarep_hw.faces import tune
    from autarep_hw.faces.jobs import dask_client
    kinds = {"controller": args.controller, "observer": args.observer}
    config = load_config(args.config, **kinds) if args.config else default_config(**kinds)
    scenarios = [config, *(load_config(path, **kinds) for path in args.scenarios)]
    if args.model is not None:
        if not args.model.is_file():
            raise ConfigError(f"--model {args.model}: no such file")
        scenarios = [tune.on_model(s, args.model) for s in scenarios]
    defaults = tune.default_gains(config)
    varied = {g.name: g for g in (tune.Gain.parse(v, defaults) for v in args.vary)}
    gains = [varied.get(g.name, g) for g in defaults]
    _local_workers_only(args, "tune")
    if args.resume and not (args.out / "study.db").is_file():
        raise ConfigError(f"--resume: no study in {args.out} (study.db)")
    args.out.mkdir(parents=True, exist_ok=True)
    with contextlib.ExitStack() as stack:
        if args.dask:
            client = stack.enter_context(dask_client(args.dask))
            executor, batch = client.get_executor(), max(sum(client.nthreads().values()), 1)
        else:
            executor, batch = tune.local_executor(args.workers)
            stack.enter_context(executor)
        return _tune_with(args, config, scenarios, gains, executor, batch)


def _tune_with(args: argparse.Namespace, config: ExperimentConfig,
               scenarios: list[ExperimentConfig], gains: list[Gain], executor: Any,
               batch: int) -> int:
    """``autarep tune``'s search, progress bar and outputs on an open executor."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn

    from autarep_hw.experiment import EXIT_CODES
    from autarep_hw.faces import tune
    from autarep_hw.loop import StopFlag, signals_as_stop
    start = tune.own_values(config, gains)        # trial 0, inside the ranges or not
    columns = (TextColumn("[progress.description]{task.description}"), BarColumn(),
               MofNCompleteColumn(), TextColumn("{task.fields[best]}"))
    flag = StopFlag()          # Ctrl-C, SIGTERM, SIGHUP: stop after the trials running now
    with Progress(*columns, transient=False) as bar, signals_as_stop(flag):
        task = bar.add_task("trials", total=args.trials, best="")

        def show(done: int, total: int, best: tune.Trial | None) -> None:
            text = "" if best is None else (f"lowest error {best.error_pct:.4f} % "
                                            f"(chattering {best.chattering:.0f} N·m/s)")
            bar.update(task, completed=done, best=text)

        study = tune.search(scenarios, gains, start, args.trials, args.out, executor, batch,
                            args.resume, args.seed, show, stop=lambda: flag.pending() is not None)
    done = tune.completed_trials(study, gains)
    choice = tune.write_outputs(config, gains, done, args.pick, args.out, args.model,
                                args.max_error)
    chosen = choice.trial
    failed = len(study.trials) - len(done)
    print(f"{len(done)} trials completed, {failed} failed or unfinished; picked ({args.pick}) "
          f"trial {chosen.number}: max error {chosen.error_pct:.4f} %, chattering "
          f"{chosen.chattering:.1f} N·m/s; wrote {args.out}/pareto.csv, pareto.png, tuned.toml")
    if choice.kept_start is not None:
        print(f"autarep tune: {choice.kept_start}")
    stopped = flag.pending()
    if stopped is None:
        return 0
    print(f"autarep tune: {stopped[1]}; --resume continues the study", file=sys.stderr)
    return EXIT_CODES[stopped[0]]


def cmd_model(args: argparse.Namespace) -> int:
    import numpy as np

    from autarep_hw.model import load_robot
    robot = load_robot(args.robot)
    q, qd = np.zeros(robot.nq), np.zeros(robot.nq)
    np.set_printoptions(precision=4, suppress=True, linewidth=120)
    print(robot)
    print(f"source: {robot.source}")
    print(json.dumps({"lower_rad": robot.lower.tolist(), "upper_rad": robot.upper.tolist(),
                      "torque_limit_nm": robot.torque_limit.tolist(),
                      "armature_kgm2": robot.pin_model.armature.tolist()}))
    print("M(0) [kg·m²] =\n", robot.mass_matrix(q))
    print("g(0) [N·m] =", robot.gravity(q))
    print("C(0, 0) q̇ =", robot.coriolis_matrix(q, qd) @ qd)
    return 0


def _print_warning(message: Warning | str, category: type[Warning], filename: str, lineno: int,
                   file: TextIO | None = None, line: str | None = None) -> None:
    print(f"autarep: warning: {message}", file=sys.stderr)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    with warnings.catch_warnings():     # a warning is one line, as errors are
        warnings.showwarning = _print_warning
        return _run_command(args)


def _run_command(args: argparse.Namespace) -> int:
    try:
        if args.command == "sim":
            return cmd_run(args, "sim")
        if args.command == "run":
            return cmd_run(args, args.backend)
        if args.command == "demo":
            return cmd_demo(args)
        if args.command == "reproduce":
            return cmd_reproduce(args)
        if args.command == "dashboard":
            from autarep_hw.faces.dashboard.command import cmd_dashboard
            return cmd_dashboard(args)
        if args.command == "teach":
            from autarep_hw.faces.teach import cmd_teach
            return cmd_teach(args)
        if args.command == "reset":
            return cmd_reset(args)
        if args.command == "sweep":
            return cmd_sweep(args)
        if args.command == "tune":
            return cmd_tune(args)
        if args.command == "emulate":
            return emulate_cli.run(args)
        if args.command == "calibrate":
            return calibrate_face.run(args)
        if args.command == "log":
            return cmd_log_convert(args)
        if args.command == "bench":
            from autarep_hw.faces.bench import run as bench_module
            return bench_module.main(args.quick, args.json, args.figures)
        return cmd_model(args)
    except ConfigError as exc:
        print(f"autarep: error: {exc}", file=sys.stderr)
        return 2
    except AutarepError as exc:
        print(f"autarep: stopped: {type(exc).__name__}: {exc}", file=sys.stderr)
        return 3
    except KeyboardInterrupt:
        print("autarep: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
