"""``autarep emulate serial --pty | --url socket://HOST:PORT``: the bridge board as a process."""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import threading
from pathlib import Path
from typing import IO, TYPE_CHECKING

from autarep_hw.errors import ConfigError
from autarep_hw.scheduling import DEFAULT_PRIORITY, MAX_PRIORITY, fifo_priority

BOARDS = ("python", "c")                 # the boards on the simulated arm
CLI_BOARDS = (*BOARDS, "qemu")           # … and the ARM binary in QEMU, the arm on its plant link
# the options of the emulated boards themselves — their link's faults, what their Identity
# claims (all false-y by default); the ARM binary in QEMU is the firmware itself and takes none.
# The arm's faults (an encoder glitch or freeze, the drivers' fault line, no brakes) and
# lock-step (the arm then steps one period per Command) are the arm's, on every board.
BOARD_ONLY = ("max_rate_hz", "drop_rate", "drop_reply_rate", "link_seed", "uid",
              "no_current_sense", "clock_start_us", "corrupt_rate", "delay_ms", "stop_after",
              "delay_spike_ms", "delay_spike_every", "protocol_version", "priority",
              "reset_cause")
# --reset-cause's names for Identity's reset causes (drivers/protocol.py RESET_CAUSES)
RESET_CAUSE_NAMES = {"power-on": 0, "watchdog": 1, "fault-handler": 2, "brown-out": 3,
                     "software": 4, "low-power": 5}

if TYPE_CHECKING:
    from autarep_hw.sim_backend.bridge_emulator import EmulatedBoard, FaultInjection


def add_parser(sub: argparse._SubParsersAction) -> None:
    em = sub.add_parser("emulate", help="emulate the servo-bridge board (pty or TCP)")
    em.add_argument("device", choices=["serial"], help="what to emulate")
    where = em.add_mutually_exclusive_group(required=True)
    where.add_argument("--pty", action="store_true", help="serve on a new pseudo-terminal; "
                       "prints 'PTY /dev/pts/N' first")
    where.add_argument("--url", metavar="socket://HOST:PORT", help="serve TCP for pyserial")
    em.add_argument("--config", type=Path, help="the arm: [plant], [[disturbance]], [loop]")
    em.add_argument("--board", choices=CLI_BOARDS, default="python",
                    help="whose logic answers: 'python' (sim_backend.bridge_emulator), 'c' "
                    "(the firmware's C core, firmware/, built on first use) or 'qemu' (the "
                    "STM32 binary in QEMU, the arm on its plant link; --pty only)")
    em.add_argument("--lockstep", action="store_true",
                    help="advance one period per Command instead of on the wall clock")
    em.add_argument("--priority", type=int, default=DEFAULT_PRIORITY, metavar="N",
                    help="on the wall clock, the board runs under SCHED_FIFO at N, 1 … 99, "
                    "where the system allows it, else in the normal class (default "
                    f"{DEFAULT_PRIORITY}; 0: the normal class): a board has a CPU of its own, "
                    "an emulated one shares the host's (docs/safety.md, \"A loaded host\")")
    em.add_argument("--no-brake", action="store_true",
                    help="an unbraked arm: with the outputs off it falls onto its stops "
                    "(default: holding brakes keep it still)")
    em.add_argument("--max-rate-hz", type=int, metavar="HZ",
                    help="the exchanges a second the board claims in Identity (default: what "
                    "it can at 2 Mbaud with the 200 µs reply deadline, 1612 Hz for 5 joints; "
                    "5000 with --lockstep)")
    em.add_argument("--drop-rate", type=float, default=0.0, metavar="R",
                    help="share of the host's frames lost on the way to the board")
    em.add_argument("--drop-reply-rate", type=float, default=0.0, metavar="R",
                    help="share of the board's replies lost on the way to the host (the board "
                    "acted on the request)")
    em.add_argument("--link-seed", type=int, metavar="N",
                    help="the seed of which frames --drop-rate, --drop-reply-rate and "
                    "--corrupt-rate hit (default: the arm's [plant] seed + 1, the same frames "
                    "in every run)")
    em.add_argument("--uid", metavar="HEX", help="the board's 96-bit unique ID, 24 hex digits "
                    "(default: a fresh random one per process, as every board has its own)")
    em.add_argument("--clock-start-us", type=int, default=0, metavar="US",
                    help="the board's clock at power-up, 0 … 4294967295 µs (default 0): a "
                    "board whose clock wraps mid-run")
    em.add_argument("--no-current-sense", action="store_true",
                    help="a board without current sensing: State's torque integrates the "
                    "set-points, and Identity says so")
    em.add_argument("--corrupt-rate", type=float, default=0.0, metavar="R")
    em.add_argument("--delay-ms", type=float, default=0.0, metavar="MS")
    em.add_argument("--stop-after", type=float, metavar="S", help="stop answering after S s")
    em.add_argument("--fault-after", type=float, metavar="S", help="latch a fault after S s")
    em.add_argument("--fault-persists", action="store_true",
                    help="with --fault-after: the fault's cause stays (ClearFault is refused)")
    em.add_argument("--glitch-at", type=float, metavar="S",
                    help="one State at S s with a joint's counts off by --glitch-counts")
    em.add_argument("--glitch-counts", type=int, default=1000, metavar="N")
    em.add_argument("--glitch-joint", default="waist", metavar="NAME")
    em.add_argument("--freeze-encoder-at", type=float, metavar="S",
                    help="from S s on the counts stop changing (a frozen encoder)")
    em.add_argument("--delay-spike-ms", type=float, default=0.0, metavar="MS",
                    help="every --delay-spike-every S, one reply MS later")
    em.add_argument("--delay-spike-every", type=float, metavar="S")
    em.add_argument("--reset-cause", choices=list(RESET_CAUSE_NAMES), default="power-on",
                    help="come up as a board that reset itself so (Identity's reset_cause; "
                    "BOARD_RESET latched until ClearFault; default power-on)")
    em.add_argument("--protocol-version", type=int, default=None, help=argparse.SUPPRESS)
    # what "given" means for a board-only option: a value other than the parser's default
    # (`--link-seed 0` is given; a flag left off is not)
    em.set_defaults(board_only_defaults={name: em.get_default(name) for name in BOARD_ONLY})


def faults_from(args: argparse.Namespace) -> FaultInjection:
    from autarep_hw.sim_backend.bridge_emulator import FaultInjection
    for name in ("drop_rate", "drop_reply_rate", "corrupt_rate"):
        value = getattr(args, name)
        if not 0.0 <= value <= 1.0:
            raise ConfigError(f"--{name.replace('_', '-')} must be in [0, 1], got {value}")
    if args.delay_ms < 0:
        raise ConfigError(f"--delay-ms must be ≥ 0, got {args.delay_ms}")
    if args.link_seed is not None and args.link_seed < 0:
        raise ConfigError(f"--link-seed must be ≥ 0, got {args.link_seed}")
    extra = {} if args.protocol_version is None else {"protocol_version": args.protocol_version}
    if args.delay_spike_ms < 0:
        raise ConfigError(f"--delay-spike-ms must be ≥ 0, got {args.delay_spike_ms}")
    return FaultInjection(args.drop_rate, args.drop_reply_rate, args.corrupt_rate,
                          args.delay_ms / 1000.0,
                          args.stop_after, args.fault_after, args.fault_persists,
                          glitch_at_s=args.glitch_at, glitch_counts=args.glitch_counts,
                          glitch_joint=args.glitch_joint, freeze_at_s=args.freeze_encoder_at,
                          spike_every_s=args.delay_spike_every, spike_ms=args.delay_spike_ms,
                          link_seed=args.link_seed,
                          reset_cause=RESET_CAUSE_NAMES[args.reset_cause], **extra)


def uid_from(text: str | None) -> bytes | None:
    """``--uid HEX`` as the board's 12 bytes (None: not given)."""
    if text is None:
        return None
    try:
        uid = bytes.fromhex(text)
    except ValueError:
        uid = b""
    if len(uid) != 12:
        raise ConfigError(f"--uid must be 24 hex digits (96 bits), got {text!r}")
    return uid


def run(args: argparse.Namespace) -> int:
    from autarep_hw.config import default_config, load_config
    config = load_config(args.config) if args.config else default_config()
    if args.glitch_joint not in config.robot.joint_names:
        raise ConfigError(f"--glitch-joint must be one of {', '.join(config.robot.joint_names)}, "
                          f"got {args.glitch_joint!r}")
    if args.board == "qemu":
        if not args.pty:
            raise ConfigError("--board qemu: serves on a pty only (--pty)")
        given = [name for name, default in args.board_only_defaults.items()
                 if getattr(args, name) != default]
        if given:
            raise ConfigError(f"--board qemu: --{given[0].replace('_', '-')} is an emulated "
                              "board's; the ARM binary is the firmware itself (boards python "
                              "and c take it)")
        from autarep_hw.sim_backend import qemu_board
        return qemu_board.serve(config, faults_from(args), brake=not args.no_brake,
                                lockstep=args.lockstep)
    from autarep_hw.sim_backend.bridge_emulator import make_board
    if not 0 <= args.clock_start_us < 2**32:
        raise ConfigError(f"--clock-start-us must be in 0 … 4294967295, got {args.clock_start_us}")
    if args.max_rate_hz is not None and not 1 <= args.max_rate_hz <= 65535:
        raise ConfigError(f"--max-rate-hz must be in 1 … 65535, got {args.max_rate_hz}")
    if not 0 <= args.priority <= MAX_PRIORITY:
        raise ConfigError(f"--priority must be in 0 … {MAX_PRIORITY}, got {args.priority}")
    board = make_board(args.board, config, lockstep=args.lockstep, faults=faults_from(args),
                       brake=not args.no_brake, max_rate_hz=args.max_rate_hz,
                       uid=uid_from(args.uid), current_sense=not args.no_current_sense,
                       clock_start_us=args.clock_start_us)
    try:
        with fifo_priority(0 if args.lockstep else args.priority):
            serve(board, args)
    except KeyboardInterrupt:
        return 130
    return 0


def serve(board: EmulatedBoard, args: argparse.Namespace) -> None:
    """Serve ``board`` on a new pty (``--pty``) or on TCP (``--url``)."""
    from autarep_hw.sim_backend.bridge_emulator import serve_pty, serve_socket
    if args.pty:
        serve_pty(board)
        return
    scheme, _, address = args.url.partition("://")
    host, _, port = address.rpartition(":")
    if scheme != "socket" or not host or not port.isdigit():
        raise ConfigError(f"--url {args.url}: expected socket://HOST:PORT")
    serve_socket(board, host, int(port))


def emulator_env(board: str) -> dict[str, str] | None:
    """For an emulator process of ``board``: a C board is built here first (a compiler's
    absence is this process's one-line error); with AUTAREP_FIRMWARE_SANITIZE=1 it runs the
    sanitizer build, whose runtimes the returned environment preloads. None: this process's."""
    if board != "c":
        return None
    from autarep_hw.sim_backend import c_board
    sanitize = os.environ.get(c_board.SANITIZE_ENV) == "1"
    c_board.build_firmware("sanitize" if sanitize else "host")
    return {**os.environ, **c_board.sanitizer_env()} if sanitize else None


def start_on_pty(config_path: Path | None = None,
                 extra: list[str] | None = None) -> tuple[subprocess.Popen[str], str]:
    """Start ``autarep emulate serial --pty`` as a child process; returns it and the pty path.
    A C board (``--board c`` in ``extra``) is prepared by ``emulator_env``."""
    extra = extra or []
    board = extra[extra.index("--board") + 1] if "--board" in extra[:-1] else "python"
    env = emulator_env(board)
    cmd = [sys.executable, "-m", "autarep_hw.faces.cli", "emulate", "serial", "--pty",
           *(["--config", str(config_path)] if config_path else []), *extra]
    # its own session: a Ctrl-C in the terminal stops the host's loop (which then kills the
    # emulator), not the emulator first — the run ends "interrupted", not "link_lost"
    child = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                             start_new_session=True, env=env)
    assert child.stdout is not None and child.stderr is not None
    said: list[str] = []
    threading.Thread(target=_relay, args=(child.stderr, said), daemon=True).start()
    line = child.stdout.readline().strip()
    if not line.startswith("PTY "):
        try:
            child.wait(timeout=5)
        except subprocess.TimeoutExpired:
            child.kill()
        child.stderr.close()
        why = said[-1].removeprefix("autarep: error: ") if said else f"said {line!r}"
        raise ConfigError(f"the bridge emulator did not start: {why}")
    return child, line[4:]


def _relay(stream: IO[str], said: list[str]) -> None:
    """Copy the emulator's standard error to this process's, keeping its lines (the reason a
    child that did not start gives)."""
    try:
        for line in stream:
            said.append(line.rstrip("\n"))
            sys.stderr.write(line)
    except ValueError:                    # closed by start_on_pty: the child has ended
        pass
