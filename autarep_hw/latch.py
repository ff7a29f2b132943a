"""A hardware arm's latched stop across processes: ``autarep run`` on a real backend writes one
when a run ends with a stop the host detected (a limit, a collision, an overrun; not Ctrl-C or
SIGTERM, and not a device fault or a lost link, which the board latches itself until
``--clear-faults``), refuses to start while it is there, and ``autarep reset --backend URL``
clears it — the command-line form of ``Supervisor.reset()``, so nobody restarts an arm that has
just hit something without saying so.

A stop belongs to the arm, not to a port name (pseudo-terminals and USB serial ports are
renamed and reused): the latch is keyed on the arm's own identity where the device reports one
(``Backend.arm_id``: a servo bridge's 96-bit unique ID, the CAN drives' 0x1018 serial numbers),
so a stop latched against one board never refuses another board on the same port, and follows
its board to another port. A device that reports none is keyed on its URL, and the messages say
so. One small JSON file per key in ``$AUTAREP_STATE_DIR`` (default ``$XDG_STATE_HOME/autarep``,
i.e. ``~/.local/state/autarep``). The simulated arm starts fresh in every process and keeps no
latch file.
"""

from __future__ import annotations

import json
import os
import re
import time
from pathlib import Path
from typing import Any

from autarep_hw.atomic_file import write_atomically


def state_dir() -> Path:
    explicit = os.environ.get("AUTAREP_STATE_DIR")
    if explicit:
        return Path(explicit)
    base = os.environ.get("XDG_STATE_HOME") or str(Path.home() / ".local" / "state")
    return Path(base) / "autarep"


def latch_key(url: str, arm_id: str | None) -> str:
    """What a latch is kept under: the arm's own ID, else (a device that reports none) its
    URL."""
    return f"arm:{arm_id}" if arm_id else f"url:{url}"


def whose(url: str, arm_id: str | None) -> str:
    """The latch's owner in words, for messages."""
    if arm_id:
        return f"arm {arm_id} (on {url})"
    return f"{url} (the device reports no unique ID: the stop is kept under the port's name)"


def latch_path(key: str) -> Path:
    return state_dir() / (re.sub(r"[^A-Za-z0-9._-]", "_", key) + ".json")


def read_latch(key: str) -> dict[str, Any] | None:
    """The latched stop kept under ``key`` (``latch_key``): {"reason", "message", "since"}, or
    None."""
    path = latch_path(key)
    try:
        latched: dict[str, Any] = json.loads(path.read_text())
    except FileNotFoundError:
        return None
    except (OSError, ValueError):
        return {"reason": "unknown", "message": f"unreadable latch file {path}", "since": ""}
    return latched


def write_latch(key: str, url: str, reason: str, message: str) -> Path:
    path = latch_path(key)
    path.parent.mkdir(parents=True, exist_ok=True)
    record = {"key": key, "url": url, "reason": reason, "message": message,
              "since": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
    write_atomically(path, json.dumps(record, indent=2) + "\n")
    return path


def clear_latch(key: str) -> dict[str, Any] | None:
    """Remove the latch kept under ``key``; returns what was latched (None: nothing was)."""
    latched = read_latch(key)
    latch_path(key).unlink(missing_ok=True)
    return latched
