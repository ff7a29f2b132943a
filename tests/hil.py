"""Helpers for hardware-in-the-loop tests: the bridge emulator as a child process on a pty,
with the board the ``board`` fixture of the HIL tests chose (``BOARD``: "python" or "c", the
firmware's C core; its ASan + UBSan build, as AUTAREP_FIRMWARE_SANITIZE=1 of conftest asks)."""

import contextlib
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

from autarep_hw.metrics import away_from_stalls
from autarep_hw.sim_backend.emulate_cli import BOARDS, emulator_env, start_on_pty

__all__ = ["BOARDS", "away_from_stalls", "board_args", "child_env", "emulate_command",
           "emulator"]

BOARD = "python"          # set per test by the HIL tests' ``board`` fixture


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
