"""``autarep dashboard``: the loop in its own process behind the terminal dashboard, or the same
served to one browser at a time (``--web``), with live telemetry for Foxglove (``--foxglove``)."""
from __future__ import annotations

import argparse
import math
import shlex
import sys
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING

from autarep_hw.errors import ConfigError

if TYPE_CHECKING:       # each command imports what it runs: `--help` and `--version` stay fast
    from autarep_hw.faces.dashboard.foxglove_live import FoxgloveLive
    from autarep_hw.faces.teach import Teacher
    from autarep_hw.model import RobotModel


def cmd_dashboard(args: argparse.Namespace, teacher: Teacher | None = None) -> int:
    """The dashboard on a backend; the loop runs in its own process. The simulated arm and an
    emulated board start running at once; a real arm waits for `s`. With ``teacher``: the
    teach session's dashboard (``autarep_hw.faces.teach``), storing into it."""
    from autarep_hw.faces.dashboard.app import Dashboard
    from autarep_hw.faces.dashboard.loop_process import (
        LoopProcess,
        LoopSpec,
        keep_off_the_loops_core,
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
    cpus = keep_off_the_loops_core()  # the loop gets a core of its own; this process, the others
    publisher = foxglove_server(config.robot, args.host, args.foxglove)
    link = LoopProcess(spec, cpu=cpus[0] if cpus is not None else None)
    try:
        hello = link.wait_hello()
        if teacher is None:
            app = Dashboard(link, hello, autostart=spec.autostart, publisher=publisher)
        else:
            from autarep_hw.faces.teach import TeachDashboard
            app = TeachDashboard(teacher, link, hello, autostart=spec.autostart,
                                 publisher=publisher)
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
    from autarep_hw.faces.dashboard.loop_process import keep_off_the_loops_core
    # the server (a page load: 57–112 ms of the loop's core here) and the apps it starts stay
    # off the core each session's loop gets
    keep_off_the_loops_core()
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
