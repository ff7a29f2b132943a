"""The ``autarep`` command line's parser: every command, its options and their checks (each
option that takes a number says which numbers)."""
from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

from autarep_hw import __version__
from autarep_hw.controllers import KINDS as CONTROLLERS
from autarep_hw.faces import calibrate as calibrate_face
from autarep_hw.observers import KINDS as OBSERVERS
from autarep_hw.sim_backend import emulate_cli

if TYPE_CHECKING:       # each command imports what it runs: `--help` and `--version` stay fast
    pass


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


EMULATE_HELP = ("with --backend serial: start the bridge emulator on a pty and use it; with "
                "--backend can:…: emulated CiA 402 drives on that bus")


def _live_options(parser: argparse.ArgumentParser) -> None:
    """The options of a live session on a backend: `autarep dashboard` and `autarep teach`."""
    parser.add_argument("--backend", default="sim", metavar="URL",
                        help="sim (default: the simulated arm, running at once), serial:PORT or "
                        "can:INTERFACE:CHANNEL")
    parser.add_argument("--emulate", action="store_true", help=EMULATE_HELP)
    parser.add_argument("--config", type=Path, help="experiment file (TOML); default: built-in")
    parser.add_argument("--controller", choices=CONTROLLERS, help="the controller to start with")
    parser.add_argument("--observer", choices=OBSERVERS, help="the observer to start with")
    parser.add_argument("--calibration", type=Path, metavar="FILE",
                        help="calibration file: raw encoder angles → joint angles")
    parser.add_argument("--journal", type=Path, metavar="FILE",
                        help="append every event (starts, stops and their reasons, switches) to "
                        "FILE as it happens")
    parser.add_argument("--ui-timeout", type=_positive, metavar="S",
                        help="stop the arm (ui_lost) when the dashboard has not been heard from "
                        "for S seconds while it is enabled (default 0.5; a slow or busy "
                        "machine, e.g. a browser on the arm's computer, may need more)")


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
    run.add_argument("--emulate", action="store_true", help=EMULATE_HELP)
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
    _live_options(dash)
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
    teach = sub.add_parser("teach", help="the dashboard with keys that store waypoints (w: the "
                           "pose, x: the gripper); writes them as an experiment file")
    teach.add_argument("--out", type=Path, required=True, metavar="FILE",
                       help="the experiment file to write (TOML) when the session ends")
    _live_options(teach)
    teach.set_defaults(web=False, foxglove=None, host=None, port=None)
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
    tune.add_argument("--pick", choices=("improve", "knee", "error", "chattering"),
                      default="improve",
                      help="the front's point tuned.toml gets (default improve: the knee of "
                      "the points that beat the configuration's gains on both objectives, "
                      "else those gains; knee, error, chattering: on the whole front)")
    tune.add_argument("--max-error", type=_positive, metavar="PCT",
                      help="pick only among the points with max error ≤ PCT")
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


def _node_ids(text: str) -> tuple[int, ...]:
    try:
        return tuple(int(part) for part in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"node IDs are integers separated by commas, got "
                                         f"{text!r}") from None
