"""The calibration file: how raw encoder angles become joint angles (TOML, versioned).

    version = 1
    robot = "autarep"                 # informative
    [joint.waist]
    encoder_offset_rad = 0.1234       # raw angle at joint angle 0 [rad]
    direction = 1                     # +1 or −1: raw angle grows with (+1) or against the joint
    # … one table per joint, all joints of the robot

joint angle q = direction · (raw − encoder_offset_rad), joint velocity = direction · raw velocity
(the inverse of the simulated plant's raw = direction · q + encoder_offset_rad). The calibration
routine writes this file; ``autarep run --calibration FILE`` and
``open_backend(url, calibration=…)`` apply it.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from autarep_hw import schema
from autarep_hw.errors import ConfigError

VERSION = 1


@dataclass(frozen=True)
class Calibration:
    """Per-joint encoder offset [rad] and direction (±1), arrays of shape (n,)."""

    encoder_offset_rad: np.ndarray
    direction: np.ndarray

    def joint_angle(self, raw: np.ndarray) -> np.ndarray:
        return self.direction * (raw - self.encoder_offset_rad)

    def joint_velocity(self, raw_velocity: np.ndarray) -> np.ndarray:
        return self.direction * raw_velocity


def load_calibration(path: str | Path, joint_names: list[str]) -> Calibration:
    """Read and validate a calibration file for a robot with these joints (in order)."""
    path = Path(path)
    doc = schema.read_toml(path, "calibration file")
    schema.check_keys(doc, ("version", "robot", "joint"), str(path))
    version = doc.get("version")
    if version != VERSION:
        raise ConfigError(f"{path}: key 'version' must be {VERSION} (this autarep-hw reads "
                          f"calibration files of version {VERSION}), got {version!r}")
    joints = schema.as_table(doc.get("joint", {}), f"{path}: [joint]")
    schema.check_keys(joints, joint_names, f"{path}: [joint]")
    offsets, directions = [], []
    for name in joint_names:
        where = f"{path}: [joint.{name}]"
        if name not in joints:
            raise ConfigError(f"{where}: missing (every joint needs its calibration)")
        table = schema.as_table(joints[name], where)
        schema.check_keys(table, ("encoder_offset_rad", "direction"), where)
        for key in ("encoder_offset_rad", "direction"):
            if key not in table:
                raise ConfigError(f"{where}: missing key '{key}'")
        offsets.append(schema.number(table["encoder_offset_rad"], "encoder_offset_rad", where))
        direction = schema.number(table["direction"], "direction", where)
        if direction not in (-1.0, 1.0):
            raise ConfigError(f"{where}: key 'direction' must be 1 or -1, got {direction:g}")
        directions.append(direction)
    return Calibration(np.array(offsets), np.array(directions))
