"""Helpers for hardware-in-the-loop tests: the bridge emulator as a child process on a pty,
with the board the ``board`` fixture of the HIL tests chose (``BOARD``: "python" or "c", the
firmware's C core; its ASan + UBSan build, as AUTAREP_FIRMWARE_SANITIZE=1 of conftest asks)."""

import contextlib
import os
import resource
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from autarep_hw.experiment import ExperimentResult
from autarep_hw.metrics import away_from_stalls
from autarep_hw.sim_backend.emulate_cli import BOARDS, emulator_env, start_on_pty

__all__ = ["BOARDS", "assert_tracks_like_the_simulation", "board_args", "child_env",
           "emulate_command", "emulator", "fifo_permitted"]

BOARD = "python"          # set per test by the HIL tests' ``board`` fixture


def fifo_permitted(priority: int) -> bool:
    """Whether this process may run under SCHED_FIFO at ``priority`` (autarep_hw.scheduling):
    as root, or with an rtprio limit of at least it."""
    return os.geteuid() == 0 or resource.getrlimit(resource.RLIMIT_RTPRIO)[0] >= priority


def board_args() -> list[str]:
    """``--board`` for an emulator (or ``autarep run --emulate``) of this test's board."""
    return ["--board", BOARD]


def child_env() -> dict[str, str] | None:
    """The environment of an emulator process started without ``start_on_pty`` (a TCP one),
    as ``start_on_pty`` gives its own (``emulator_env``)."""
    return emulator_env(BOARD)


def emulate_command(*extra: str) -> list[str]:
    """``autarep emulate serial …`` for this test's board, as a child process's argv."""
    return [sys.executable, "-m", "autarep_hw.faces.cli", "emulate", "serial", *extra,
            *board_args()]


@contextlib.contextmanager
def emulator(*extra: str, config: Path | None = None) -> Iterator[tuple[subprocess.Popen, str]]:
    child, port = start_on_pty(config, [*extra, *board_args()])
    try:
        yield child, port
    finally:
        child.kill()
        child.wait(timeout=5)


def assert_tracks_like_the_simulation(result: ExperimentResult, simulated_pct: float,
                                      amplitude_rad: float) -> None:
    """A real-time run's worst joint's |q_d − q| [% of ``amplitude_rad``] within 5 × the same
    experiment's simulated error (``simulated_pct``) + 0.5 %, scored away from this machine's
    stalls (``away_from_stalls``; at least a quarter of the rows left to score). The room is
    for a loaded CI machine (a fresh-clone CI run of the CAN test skipped 145 of 1500
    periods: 0.15 % against 0.056 % simulated; two cores busy here: 0.14–0.35 %); the bugs
    these tests guard against (a reference lagging the arm's clock) gave 3–8 %. The
    quiet-machine target, 2 × + 0.1 %, is `autarep bench`'s (docs/benchmarks.md)."""
    summary = result.summary
    assert summary["stop_reason"] == "completed", summary["message"]
    t = result.log.column("t")
    error = np.abs(result.log.column("q_d") - result.log.column("q")).max(axis=1) \
        / amplitude_rad * 100
    away = away_from_stalls(t)
    assert away.sum() > 0.25 * len(t), summary["skipped_periods"]
    assert error[away].max() <= 5 * simulated_pct + 0.5, \
        (error[away].max(), simulated_pct, summary["skipped_periods"])
