"""Helpers for hardware-in-the-loop tests: the bridge emulator as a child process on a pty."""

import contextlib
import subprocess
from collections.abc import Iterator
from pathlib import Path

from autarep_hw.metrics import away_from_stalls
from sim_backend.emulate_cli import start_on_pty

__all__ = ["away_from_stalls", "emulator"]


@contextlib.contextmanager
def emulator(*extra: str, config: Path | None = None) -> Iterator[tuple[subprocess.Popen, str]]:
    child, port = start_on_pty(config, list(extra))
    try:
        yield child, port
    finally:
        child.kill()
        child.wait(timeout=5)
