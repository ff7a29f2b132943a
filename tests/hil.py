"""Helpers for hardware-in-the-loop tests: the bridge emulator as a child process on a pty."""

import contextlib
import subprocess
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from sim_backend.emulate_cli import start_on_pty


@contextlib.contextmanager
def emulator(*extra: str, config: Path | None = None) -> Iterator[tuple[subprocess.Popen, str]]:
    child, port = start_on_pty(config, list(extra))
    try:
        yield child, port
    finally:
        child.kill()
        child.wait(timeout=5)


def away_from_stalls(t: np.ndarray, start_s: float = 1.0, after_s: float = 0.3) -> np.ndarray:
    """The rows of a run's log times ``t`` [s] from ``start_s`` on (where the max error is
    scored) that are not within ``after_s`` after a gap of more than 10 ms in the samples: a
    stall of this shared machine, during which the arm ran on under the held torque (what a
    stall does is tested on its own, tests/test_hil.py's SIGSTOP test). Without a stall: every
    row from ``start_s``."""
    stalls = t[1:][np.diff(t) > 0.010]
    return (t >= start_s) & ~np.any((t[:, None] >= stalls) & (t[:, None] < stalls + after_s),
                                    axis=1)
