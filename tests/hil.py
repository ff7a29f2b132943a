"""Helpers for hardware-in-the-loop tests: the bridge emulator as a child process on a pty."""

import contextlib
import subprocess
from collections.abc import Iterator
from pathlib import Path

from sim_backend.emulate_cli import start_on_pty

# The host's reply timeout for lock-step runs whose subject is not the link's timing. A lock-step
# board stands still while it waits, so a slow reply costs nothing; but with the driver's 10 ms
# default, three replies in a row held up by a stall of this shared machine (the emulator is
# another process) end a run as link_lost — seen once in CI on a 3 s tracking run. The link's
# bound has its own tests, with its own timeouts.
LOCKSTEP_REPLY_TIMEOUT_S = 0.1


@contextlib.contextmanager
def emulator(*extra: str, config: Path | None = None) -> Iterator[tuple[subprocess.Popen, str]]:
    child, port = start_on_pty(config, list(extra))
    try:
        yield child, port
    finally:
        child.kill()
        child.wait(timeout=5)
