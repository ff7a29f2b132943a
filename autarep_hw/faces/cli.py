"""The ``autarep`` command line. Exit codes: 0 done, 2 bad input, 3 safety/link stop, 130 Ctrl-C."""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import shlex
import sys
import warnings
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Any, TextIO

from autarep_hw import __version__, latch
from autarep_hw.controllers import KINDS as CONTROLLERS
from autarep_hw.errors import AutarepError, ConfigError
from autarep_hw.faces import calibrate as calibrate_face
from autarep_hw.observers import KINDS as OBSERVERS
from autarep_hw.sim_backend import emulate_cli
from autarep_hw.stop_reasons import DEVICE_LATCHED, UNLATCHED

if TYPE_CHECKING:       # each command imports what it runs: `--help` and `--version` stay fast
    from autarep_hw.config import ExperimentConfig
    from autarep_hw.experiment import ExperimentResult
    from autarep_hw.faces.dashboard.foxglove_live import FoxgloveLive
    from autarep_hw.faces.tune import Gain
    from autarep_hw.model import RobotModel


def _positive(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {text}")
    return value


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be ≥ 1, got {text}")
    return value


def _add_run_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", type=Path, help="experiment file (TOML); default: the built-in "
                   "Table 1 scenario")
    p.add_argument("--controller", choices=CONTROLLERS, help="override [controller] type")
    p.add_argument("--observer", choices=OBSERVERS, help="override [observer] type")
    p.add_argument("--duration", type=_positive, metavar="S", help="override [loop] duration_s")
    p.add_argument("--realtime", action="store_true", default=None,
                   help="pace the loop on the wall clock")
    p.add_argument("--out", type=Path, metavar="DIR", help="write DIR/log.csv and summary.json")
    p.add_argument("--mcap", action="store_true",
                   help="with --out: also DIR/run.mcap (Foxglove, PlotJuggler), written after "
                   "the run")
    p.add_argument("--calibration", type=Path, metavar="FILE",
                   help="calibration file: raw encoder angles → joint angles")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="autarep", description="SMC/PBC with disturbance observers for the AUTAREP arm.")
    parser.add_argument("--version", action="version", version=f"autarep {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    sim = sub.add_parser("sim", help="run an experiment on the simulated arm")
    _add_run_options(sim)
    run = sub.add_parser("run", help="run an experiment on a backend (sim, serial:PORT, …)")
    run.add_argument("--backend", required=True, metavar="URL",
                     help="sim; serial:PORT (any pyserial URL: /dev/ttyACM0, socket://h:p …); "
                     "can:INTERFACE:CHANNEL (python-can: can:socketcan:can0, can:virtual:arm)")
    run.add_argument("--emulate", action="store_true",
                     help="with --backend serial: start the bridge emulator on a pty and use "
                     "it; with --backend can:…: emulated CiA 402 drives on that bus")
    run.add_argument("--board", choices=emulate_cli.CLI_BOARDS, default="python",
                     help="with --backend serial --emulate: the board, 'python' or 'c' (the "
                     "firmware's C core, built on first use) on the simulated arm, or 'qemu' "
                     "(the STM32 binary in QEMU, the simulated arm on its plant link)")
    run.add_argument("--watchdog-ms", type=int, metavar="MS",
                     help="with --backend serial: the board's watchdog (10 … 1000; default 30, "
                     "docs/protocol.md §6); with can: the drives' deadline for the next RPDO")
    run.add_argument("--clear-faults", action="store_true",
                     help="with --backend serial or can: clear a fault the device has latched "
                     "before enabling (check the arm and the cause first)")
    run.add_argument("--reply-timeout-ms", type=_positive, metavar="MS",
                     help="with --backend serial or can: how long to wait for the device's "
                     "reply each period (default 10; 100 against a lock-step emulator); three "
                     "missed in a row are link_lost")
    run.add_argument("--trace", type=Path, metavar="FILE",
                     help="with --backend can: record every frame to FILE (.asc, .blf, .log …: "
                     "python-can's writer for the extension; replay with python -m can.player)")
    run.add_argument("--node-ids", type=_node_ids, metavar="ID,…",
                     help="with --backend can: the drives' node IDs in joint order (default "
                     "1,2,3,4,5)")
    run.add_argument("--gripper-node", dest="gripper_node_id", type=int, metavar="ID",
                     help="with --backend can: the gripper drive's node ID (default 6; 0: no "
                     "gripper on the bus)")
    run.add_argument("--bitrate", type=int, metavar="BIT/S",
                     help="with --backend can: the bus's bitrate (default 1000000; none on "
                     "virtual); the loop rate must fit it (docs/can.md); with --emulate the "
                     "emulated drives' frames take their time on the wire at it")
    _add_run_options(run)
    demo = sub.add_parser("demo", help="SMC and PBC without and with a DO; print a table")
    demo.add_argument("--config", type=Path, help="scenario file; default: built-in")
    demo.add_argument("--out", type=Path, metavar="DIR", help="write each run under DIR")
    dash = sub.add_parser("dashboard", help="watch and drive the arm live (terminal UI)")
    dash.add_argument("--backend", default="sim", metavar="URL",
                      help="sim (default: the simulated arm, running at once), serial:PORT or "
                      "can:INTERFACE:CHANNEL")
    dash.add_argument("--emulate", action="store_true",
                      help="with --backend serial: start the bridge emulator on a pty and use "
                      "it; with --backend can:…: emulated CiA 402 drives on that bus")
    dash.add_argument("--config", type=Path, help="experiment file (TOML); default: built-in")
    dash.add_argument("--controller", choices=CONTROLLERS, help="the controller to start with")
    dash.add_argument("--observer", choices=OBSERVERS, help="the observer to start with")
    dash.add_argument("--calibration", type=Path, metavar="FILE",
                      help="calibration file: raw encoder angles → joint angles")
    dash.add_argument("--journal", type=Path, metavar="FILE",
                      help="append every event (starts, stops and their reasons, switches) to "
                      "FILE as it happens")
    dash.add_argument("--ui-timeout", type=_positive, metavar="S",
                      help="stop the arm (ui_lost) when the dashboard has not been heard from "
                      "for S seconds while it is enabled (default 0.5; a slow or busy "
                      "machine, e.g. a browser on the arm's computer, may need more)")
    dash.add_argument("--web", action="store_true",
                      help="serve the dashboard to a browser (textual-serve) instead of this "
                      "terminal: one session at a time")
    dash.add_argument("--foxglove", type=int, nargs="?", const=8765, metavar="PORT",
                      help="also serve the live loop to Foxglove over its WebSocket protocol "
                      "(default port 8765)")
    dash.add_argument("--host",
                      help="with --web or --foxglove: the address to listen on (default "
                      "localhost; 0.0.0.0 opens it to the network)")
    dash.add_argument("--port", type=int, help="with --web: the port (default 8000)")
    emulate_cli.add_parser(sub)
    calibrate_face.add_parser(sub)
    reset = sub.add_parser("reset", help="clear a real arm's latched stop, on purpose")
    reset.add_argument("--backend", required=True, metavar="URL",
                       help="the backend of the stopped run, e.g. serial:/dev/ttyACM0 (opened, "
                       "never enabled, to read the arm's ID)")
    reset.add_argument("--config", type=Path, help="the arm's experiment file (its robot), "
                       "when it is not the built-in one")
    rep = sub.add_parser("reproduce",
                         help="the paper's Table 1, Figures 3–12 and the delay margin")
    rep.add_argument("--out", type=Path, required=True, metavar="DIR")
    rep.add_argument("--workers", type=_positive_int, metavar="N",
                     help="local processes (default: one per core)")
    sw = sub.add_parser("sweep", help="robustness sweep over parameters, with/without DO")
    sw.add_argument("--config", type=Path, help="experiment file; default: built-in scenario")
    sw.add_argument("--vary", action="append", required=True, metavar="TABLE.KEY=START:STOP:N",
                    help="a parameter to vary (repeatable), e.g. plant.mass_scale=0.7:1.4:15")
    sw.add_argument("--seeds", type=int, default=1, metavar="N", help="plant seeds per point")
    sw.add_argument("--out", type=Path, required=True, metavar="DIR")
    sw.add_argument("--dask", metavar="ADDRESS", help="run on a Dask scheduler (tcp://host:port)")
    sw.add_argument("--workers", type=_positive_int, metavar="N",
                    help="local processes (default: one per core)")
    tune = sub.add_parser("tune", help="find gains: tracking error against chattering (Optuna)")
    tune.add_argument("--config", type=Path, help="experiment file; default: built-in scenario")
    tune.add_argument("--out", type=Path, required=True, metavar="DIR",
                      help="pareto.csv, pareto.png, tuned.toml and the study (study.db)")
    tune.add_argument("--controller", choices=CONTROLLERS, help="the law to tune (default: "
                      "the file's)")
    tune.add_argument("--observer", choices=OBSERVERS, help="the observer to tune with "
                      "(default: the file's)")
    tune.add_argument("--trials", type=_positive_int, default=200, metavar="N",
                      help="trials in all (default 200; a resumed study's count)")
    tune.add_argument("--vary", action="append", default=[], metavar="GAIN=LO:HI",
                      help="a gain's range, e.g. controller.smc.lambda=5:120 (repeatable; "
                      "default ÷8 … ×8 of the law's built-in value, for every gain)")
    tune.add_argument("--scenarios", type=Path, nargs="+", default=[], metavar="FILE",
                      help="more experiment files each trial runs (worst one counts)")
    tune.add_argument("--model", type=Path, metavar="FILE",
                      help="an identified robot file (autarep calibrate): tune on the arm it "
                      "describes; tuned.toml then controls with it")
    tune.add_argument("--pick", choices=("knee", "error", "chattering"), default="knee",
                      help="the front's point tuned.toml gets (default: the knee)")
    tune.add_argument("--resume", action="store_true", help="continue DIR's study")
    tune.add_argument("--dask", metavar="ADDRESS", help="run on a Dask scheduler (tcp://host:port)")
    tune.add_argument("--workers", type=_positive_int, metavar="N",
                      help="local processes (default: one per core): the trials run N at a "
                      "time, so the search a seed gives depends on N")
    tune.add_argument("--seed", type=int, default=0, help="the sampler's seed (default 0)")
    bench = sub.add_parser("bench", help="performance figures beside their floor and a peer")
    bench.add_argument("--quick", action="store_true",
                       help="fewer repetitions and cases, real-time runs of 1.5 s (a smoke "
                       "run: every part runs; its figures are not the bench's)")
    bench.add_argument("--json", type=Path, metavar="FILE", help="write the figures as JSON")
    bench.add_argument("--figures", type=Path, metavar="DIR",
                       help="also draw the figures that come from bench runs into DIR "
                       "(collision_detection.png)")
    log = sub.add_parser("log", help="convert a run's log.csv (to MCAP)")
    log_sub = log.add_subparsers(dest="log_command", required=True, metavar="ACTION")
    convert = log_sub.add_parser("convert", help="log.csv → run.mcap (Foxglove, PlotJuggler)")
    convert.add_argument("log_csv", type=Path, metavar="LOG.csv")
    convert.add_argument("mcap", type=Path, metavar="OUT.mcap")
    convert.add_argument("--config", type=Path, help="the run's experiment file (its robot); "
                         "default: summary.json's beside the log, else the built-in one")
    model = sub.add_parser("model", help="print a robot model and its dynamics at a pose")
    model.add_argument("robot", nargs="?", default="autarep", help="autarep, .urdf or DH .toml")
    return parser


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
    link = {k: v for k, v in s["counters"].items() if not k.startswith("board_")}
    if link:
        print("link: " + ", ".join(f"{k} {v}" for k, v in link.items()))
    if "board_clock_hz" in s["counters"]:
        print(board_timing_line(s["counters"], s["rate_hz"]))
    if s["message"]:
        print(f"stop: {s['message']}")


# the options of the run command that only some backends take: option → the URL schemes
DEVICE_OPTIONS = {"clear_faults": ("serial", "can"), "watchdog_ms": ("serial", "can"),
                  "reply_timeout_ms": ("serial", "can"), "trace": ("can",),
                  "node_ids": ("can",), "bitrate": ("can",), "gripper_node_id": ("can",)}


def device_options(args: argparse.Namespace, url: str) -> dict[str, object]:
    """The backend options given on the command line (ConfigError for one the backend of
    ``url`` does not take)."""
    options: dict[str, object] = {}
    scheme = url.partition(":")[0]
    for key, schemes in DEVICE_OPTIONS.items():
        value = getattr(args, key, None)
        if value is None or value is False:
            continue
        if scheme not in schemes:
            flag = "--" + key.replace("_", "-")
            raise ConfigError(f"{flag} needs --backend {' or '.join(schemes)}, got '{url}'")
        if key == "reply_timeout_ms":              # the backends take seconds
            options["reply_timeout_s"] = value / 1000.0
        else:
            options[key] = str(value) if isinstance(value, Path) else value
    return options


def _node_ids(text: str) -> tuple[int, ...]:
    try:
        return tuple(int(part) for part in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"node IDs are integers separated by commas, got "
                                         f"{text!r}") from None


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
    from autarep_hw.faces.mcap_log import QUANTITIES, write_mcap
    log = result.log
    columns = {name: log.column(name) for name in QUANTITIES if name in log.values}
    write_mcap(path, config.robot, result.summary["joints"], log.column("t"), columns,
               result.summary, _experiment_text(config))
    print(f"wrote {path}")


def cmd_log_convert(args: argparse.Namespace) -> int:
    """log.csv → MCAP, with summary.json beside it where there is one (its experiment file
    gives the robot unless --config says)."""
    from autarep_hw.config import default_config, load_config
    from autarep_hw.faces.mcap_log import read_log_csv, write_mcap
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
               _experiment_text(config))
    print(f"wrote {args.mcap} ({len(t)} periods)")
    return 0


def cmd_dashboard(args: argparse.Namespace) -> int:
    """The dashboard on a backend; the loop runs in its own process. The simulated arm and an
    emulated board start running at once; a real arm waits for `s`."""
    from autarep_hw.faces.dashboard.app import Dashboard
    from autarep_hw.faces.dashboard.loop_process import (
        LoopProcess,
        LoopSpec,
        dedicated_cpus,
        load_spec_config,
    )
    if not args.web and args.port is not None:
        raise ConfigError("autarep dashboard: --port needs --web")
    if not args.web and args.foxglove is None and args.host is not None:
        raise ConfigError("autarep dashboard: --host needs --web or --foxglove")
    if args.host is None:
        args.host = "localhost"
    if args.port is None:
        args.port = 8000
    for port, option in ((args.port, "--port"), (args.foxglove, "--foxglove")):
        if port is not None and not 0 < port < 65536:
            raise ConfigError(f"autarep dashboard: {option} {port} is not a TCP port "
                              "(1–65535)")
    if args.ui_timeout is not None and not math.isfinite(args.ui_timeout):
        raise ConfigError("autarep dashboard: --ui-timeout must be finite (the arm stops "
                          "when the dashboard stops answering)")
    url = args.backend
    spec = LoopSpec(backend_url=url, config_path=args.config, controller=args.controller,
                    observer=args.observer, calibration=args.calibration,
                    journal=args.journal,
                    **({} if args.ui_timeout is None else {"ui_timeout_s": args.ui_timeout}))
    config = load_spec_config(spec)            # bad input: one line and exit 2, before any UI
    if args.emulate:
        from autarep_hw.sim_backend.emulated import check_emulated
        check_emulated(url)
    # the emulated device starts in the loop's process (a virtual CAN bus is one process's)
    spec = replace(spec, emulate=args.emulate, autostart=url == "sim" or args.emulate,
                   persistent_latch=url != "sim" and not args.emulate)
    if args.web:
        return serve_dashboard(args)
    cpus = dedicated_cpus()
    if cpus is not None:          # the loop gets a core of its own; this process, the others
        os.sched_setaffinity(0, cpus[1])
    publisher = foxglove_server(config.robot, args.host, args.foxglove)
    link = LoopProcess(spec, cpu=cpus[0] if cpus is not None else None)
    try:
        hello = link.wait_hello()
        app = Dashboard(link, hello, autostart=spec.autostart, publisher=publisher)
        app.run()
        code = app.return_code
    finally:
        link.close()
        if publisher is not None:
            publisher.close()
    return code if code is not None else 0


def foxglove_server(robot: RobotModel, host: str, port: int | None) -> FoxgloveLive | None:
    """``--foxglove PORT``'s server (None without it); a port it cannot take is a ConfigError."""
    if port is None:
        return None
    from autarep_hw.faces.dashboard import web
    from autarep_hw.faces.dashboard.foxglove_live import FoxgloveLive
    web.warn_if_open(host, port, "the live telemetry (Foxglove)")
    try:
        return FoxgloveLive(robot, host, port)
    except OSError as exc:
        raise ConfigError(f"autarep dashboard --foxglove: cannot listen on {host}:{port} "
                          f"({exc})") from None


def serve_dashboard(args: argparse.Namespace) -> int:
    """``autarep dashboard --web``: the same dashboard (these arguments without --web, --host
    and --port) served to one browser at a time (``autarep_hw.faces.dashboard.web``)."""
    from autarep_hw.faces.dashboard import web
    command = [sys.executable, "-m", "autarep_hw.faces.cli", "dashboard",
               "--backend", args.backend, *(["--emulate"] if args.emulate else [])]
    for option in ("config", "controller", "observer", "calibration", "journal", "foxglove",
                   "ui_timeout"):
        value = getattr(args, option)
        if value is not None:
            command += [f"--{option.replace('_', '-')}",
                        str(value.resolve() if isinstance(value, Path) else value)]
    if args.foxglove is not None:
        command += ["--host", args.host]
    try:
        web.serve(shlex.join(command), args.host, args.port)
    except OSError as exc:
        raise ConfigError(f"autarep dashboard --web: cannot listen on {args.host}:{args.port} "
                          f"({exc.strerror or exc})") from None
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
    from autarep_hw.faces.reproduce import markdown, reproduce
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
    chosen = tune.write_outputs(config, gains, done, args.pick, args.out, args.model)
    failed = len(study.trials) - len(done)
    print(f"{len(done)} trials completed, {failed} failed or unfinished; picked ({args.pick}) "
          f"trial {chosen.number}: max error {chosen.error_pct:.4f} %, chattering "
          f"{chosen.chattering:.1f} N·m/s; wrote {args.out}/pareto.csv, pareto.png, tuned.toml")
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
            return cmd_dashboard(args)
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
            from autarep_hw.faces import bench as bench_module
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
