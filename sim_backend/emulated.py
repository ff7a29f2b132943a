"""``--emulate``: the emulated device behind a backend URL, for the length of one command."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from pathlib import Path

import can

from autarep_hw.config import ExperimentConfig
from autarep_hw.errors import ConfigError

EMULATED_SCHEMES = ("serial", "can")


def check_emulated(url: str) -> None:
    """ConfigError unless ``url`` names something ``emulated`` can stand in for."""
    scheme, _, address = url.partition(":")
    if scheme not in EMULATED_SCHEMES:
        raise ConfigError(f"--emulate needs --backend serial or can:<interface>:<channel>, got "
                          f"'{url}'")
    if scheme == "can":
        interface, _, channel = address.partition(":")
        if interface not in can.VALID_INTERFACES or not channel:
            raise ConfigError(f"--emulate: backend '{url}': give a python-can interface and a "
                              "channel, e.g. can:virtual:arm")


@contextlib.contextmanager
def emulated(url: str, config: ExperimentConfig, config_path: Path | None = None,
             node_ids: tuple[int, ...] | None = None, bitrate: int | None = None,
             gripper_node_id: int | None = None, board: str = "python"
             ) -> Iterator[tuple[str, str]]:
    """Yield (the URL to open, what was started): for ``serial`` the bridge board as a child
    process on a new pty (its arm from ``config_path``, the built-in one without it); for
    ``can:<interface>:<channel>`` CiA 402 drives on that bus in this process (python-can's
    ``virtual`` bus only connects buses of one process), their arm from ``config``, with
    ``node_ids`` (default 1–5) and the gripper's drive at ``gripper_node_id`` (default 6; 0:
    none), their frames taking their wire time at ``bitrate`` (None: an ideal bus). ``board``:
    the serial board's logic, "python" or "c" (``autarep emulate serial --board``). Stopped on
    exit."""
    check_emulated(url)
    scheme, _, address = url.partition(":")
    if scheme == "serial":
        from autarep_hw.sim_backend.emulate_cli import start_on_pty
        child, port = start_on_pty(config_path, ["--board", board])
        try:
            yield f"serial:{port}", f"bridge emulator ({board} board) on {port} (pid {child.pid})"
        finally:
            child.kill()
            child.wait()
        return
    from autarep_hw.drivers.can_backend import DEFAULT_GRIPPER_NODE_ID, DEFAULT_NODE_IDS
    from autarep_hw.sim_backend.can_drives import EmulatedDrives
    interface, _, channel = address.partition(":")
    try:
        drives = EmulatedDrives(
            config, channel, interface=interface, node_ids=node_ids or DEFAULT_NODE_IDS,
            bitrate=bitrate,
            gripper_node_id=DEFAULT_GRIPPER_NODE_ID if gripper_node_id is None else gripper_node_id)
    except (can.CanError, OSError, ValueError) as exc:
        raise ConfigError(f"--emulate: backend '{url}': cannot open the bus: {exc}") from None
    try:
        wire = f"{bitrate} bit/s" if bitrate else "an ideal bus"
        joints = drives.drives[:drives.n]
        gripper = (f", the gripper's {drives.drives[-1].node.id}"
                   if len(drives.drives) > drives.n else ", no gripper")
        yield url, (f"{len(joints)} emulated CiA 402 drives on {interface} channel "
                    f"'{channel}' (node IDs {', '.join(str(x.node.id) for x in joints)}"
                    f"{gripper}; {wire})")
    finally:
        drives.stop()
