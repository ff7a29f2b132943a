"""The backend options a command line gives (``--watchdog-ms``, ``--node-ids`` …) and which
backends take each: shared by ``autarep run`` and ``autarep calibrate``."""
from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

from autarep_hw.errors import ConfigError

if TYPE_CHECKING:       # each command imports what it runs: `--help` and `--version` stay fast
    pass


# the options of the run command that only some backends take: option → the URL schemes
DEVICE_OPTIONS = {"clear_faults": ("serial", "can"), "watchdog_ms": ("serial", "can"),
                  "reply_timeout_ms": ("serial", "can"), "trace": ("can",),
                  "node_ids": ("can",), "bitrate": ("can",), "gripper_node_id": ("can",)}


def device_options(args: argparse.Namespace, url: str) -> dict[str, object]:
    """The backend options given on the command line (ConfigError for one the backend of
    ``url`` does not take)."""
    options: dict[str, object] = {}
    scheme = url.partition(":")[0]
    for key, schemes in DEVICE_OPTIONS.items():
        value = getattr(args, key, None)
        if value is None or value is False:
            continue
        if scheme not in schemes:
            flag = "--" + key.replace("_", "-")
            raise ConfigError(f"{flag} needs --backend {' or '.join(schemes)}, got '{url}'")
        if key == "reply_timeout_ms":              # the backends take seconds
            options["reply_timeout_s"] = value / 1000.0
        else:
            options[key] = str(value) if isinstance(value, Path) else value
    return options
