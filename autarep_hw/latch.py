"""A hardware arm's latched stop across processes: ``autarep run`` on a real backend writes one
when a run ends with a stop the host detected (a limit, a collision, an overrun; not Ctrl-C or
SIGTERM, and not a device fault or a lost link, which the board latches itself until
``--clear-faults``), refuses to start while it is there, and ``autarep reset --backend URL``
clears it — the command-line form of ``Supervisor.reset()``, so nobody restarts an arm that has
just hit something without saying so.

One small JSON file per backend URL in ``$AUTAREP_STATE_DIR`` (default
``$XDG_STATE_HOME/autarep``, i.e. ``~/.local/state/autarep``). The simulated arm starts fresh in
every process and keeps no latch file.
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


def latch_path(url: str) -> Path:
    return state_dir() / (re.sub(r"[^A-Za-z0-9._-]", "_", url) + ".json")


def read_latch(url: str) -> dict[str, Any] | None:
    """The latched stop of ``url`` ({"reason", "message", "since"}), or None."""
    path = latch_path(url)
    try:
        latched: dict[str, Any] = json.loads(path.read_text())
    except FileNotFoundError:
        return None
    except (OSError, ValueError):
        return {"reason": "unknown", "message": f"unreadable latch file {path}", "since": ""}
    return latched


def write_latch(url: str, reason: str, message: str) -> Path:
    path = latch_path(url)
    path.parent.mkdir(parents=True, exist_ok=True)
    record = {"url": url, "reason": reason, "message": message,
              "since": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
    write_atomically(path, json.dumps(record, indent=2) + "\n")
    return path


def clear_latch(url: str) -> dict[str, Any] | None:
    """Remove the latch of ``url``; returns what was latched (None: nothing was)."""
    latched = read_latch(url)
    latch_path(url).unlink(missing_ok=True)
    return latched
