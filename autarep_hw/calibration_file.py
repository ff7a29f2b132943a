"""The calibration file: how raw encoder angles become joint angles, and each joint's measured
friction and collision bounds (TOML, versioned). ``autarep calibrate`` writes version 4;
versions 1 to 3 still load.

    version = 4
    robot = "autarep"                 # informative
    backend = "sim"                   # informative: where it was measured
    date = "2026-12-14T09:40:00Z"     # informative
    [joint.waist]
    encoder_offset_rad = 0.1234       # raw angle at joint angle 0 [rad]
    direction = 1                     # +1 or −1: raw angle grows with (+1) or against the joint
    coulomb_nm = 0.41                 # optional (version 2): Coulomb friction [N·m]
    viscous_nm_s = 0.29               #   viscous friction [N·m·s/rad]
    friction_residual_nm = 0.003      #   the fit's residual RMS [N·m]
    friction_samples = 5400           #   samples the fit used
    collision_residual_nm = 1.5       # optional (version 3): the collision residual's bound
                                      #   [N·m] while the arm tracks, from step "collision"
                                      #   (autarep_hw.collision)
    collision_residual_transient_nm = 2.5   # optional (version 4): its bound in a transient
    # … one table per joint, all joints of the robot
    identified_robot = "cal.robot.toml"   # optional (version 2, at the top): the identified
                                      # robot file of step "dynamics", relative to this file

joint angle q = direction · (raw − encoder_offset_rad), joint velocity = direction · raw velocity
(the inverse of the simulated plant's raw = direction · q + encoder_offset_rad).
``autarep run --calibration FILE`` and ``open_backend(url, calibration=…)`` apply the angles;
the run also takes the collision bounds into ``[safety] collision_residual_nm``.
"""

from __future__ import annotations

import datetime
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from autarep_hw import schema
from autarep_hw.atomic_file import write_atomically
from autarep_hw.errors import ConfigError

VERSION = 4
VERSIONS = (1, 2, 3, 4)
FRICTION_KEYS = ("coulomb_nm", "viscous_nm_s", "friction_residual_nm", "friction_samples")
COLLISION_KEYS = ("collision_residual_nm", "collision_residual_transient_nm")
# the optional per-joint keys of each version (beside the offset and direction)
MEASURED_KEYS = {1: (), 2: FRICTION_KEYS, 3: (*FRICTION_KEYS, COLLISION_KEYS[0]),
                 4: (*FRICTION_KEYS, *COLLISION_KEYS)}


@dataclass(frozen=True)
class Calibration:
    """Per-joint encoder offset [rad] and direction (±1), arrays of shape (n,); the measured
    friction and the collision residual's bounds [N·m] where there are (arrays of shape (n,),
    NaN on joints not measured; None when no joint was)."""

    encoder_offset_rad: np.ndarray
    direction: np.ndarray
    coulomb_nm: np.ndarray | None = None
    viscous_nm_s: np.ndarray | None = None
    friction_residual_nm: np.ndarray | None = None
    friction_samples: np.ndarray | None = None
    identified_robot: Path | None = None     # the identified robot file (absolute)
    collision_residual_nm: np.ndarray | None = None
    collision_residual_transient_nm: np.ndarray | None = None

    def joint_angle(self, raw: np.ndarray) -> np.ndarray:
        return self.direction * (raw - self.encoder_offset_rad)

    def joint_velocity(self, raw_velocity: np.ndarray) -> np.ndarray:
        return self.direction * raw_velocity


def load_calibration(path: str | Path, joint_names: list[str]) -> Calibration:
    """Read and validate a calibration file (version 1 to 4) for a robot with these joints
    (in order)."""
    path = Path(path)
    doc = schema.read_toml(path, "calibration file")
    schema.check_keys(doc, ("version", "robot", "backend", "date", "joint", "identified_robot")
                      if doc.get("version") in (2, 3, 4) else ("version", "robot", "joint"),
                      str(path))
    version = doc.get("version")
    if version not in VERSIONS:
        raise ConfigError(f"{path}: key 'version' must be one of {list(VERSIONS)} (this "
                          f"autarep-hw reads calibration files of those versions), "
                          f"got {version!r}")
    joints = schema.as_table(doc.get("joint", {}), f"{path}: [joint]")
    schema.check_keys(joints, joint_names, f"{path}: [joint]")
    keys = ("encoder_offset_rad", "direction", *MEASURED_KEYS[version])
    columns: dict[str, list[float]] = {key: [] for key in keys}
    for name in joint_names:
        where = f"{path}: [joint.{name}]"
        if name not in joints:
            raise ConfigError(f"{where}: missing (every joint needs its calibration)")
        table = schema.as_table(joints[name], where)
        schema.check_keys(table, keys, where)
        for key in ("encoder_offset_rad", "direction"):
            if key not in table:
                raise ConfigError(f"{where}: missing key '{key}'")
        direction = schema.number(table["direction"], "direction", where)
        if direction not in (-1.0, 1.0):
            raise ConfigError(f"{where}: key 'direction' must be 1 or -1, got {direction:g}")
        columns["direction"].append(direction)
        columns["encoder_offset_rad"].append(
            schema.number(table["encoder_offset_rad"], "encoder_offset_rad", where))
        for key in keys[2:]:
            columns[key].append(schema.number(table[key], key, where, minimum=0.0,
                                              positive=key in COLLISION_KEYS)
                                if key in table else np.nan)
    friction = {key: np.array(columns[key]) for key in keys[2:]
                if not np.all(np.isnan(columns[key]))}
    identified = doc.get("identified_robot")
    if identified is not None and not isinstance(identified, str):
        raise ConfigError(f"{path}: key 'identified_robot' must be a file name, "
                          f"got {identified!r}")
    return Calibration(np.array(columns["encoder_offset_rad"]), np.array(columns["direction"]),
                       **friction,
                       identified_robot=None if identified is None else path.parent / identified)


def write_calibration(path: str | Path, calibration: Calibration, joint_names: list[str],
                      robot: str, backend: str, identified_robot: str | None = None) -> None:
    """Write a version-4 file atomically (a temporary file, fsynced, renamed): a reader sees
    the old file or the new one, never half of one."""
    import tomli_w
    joints = {}
    for j, name in enumerate(joint_names):
        table: dict[str, float | int] = {
            "encoder_offset_rad": round(float(calibration.encoder_offset_rad[j]), 9),
            "direction": int(calibration.direction[j])}
        for key in MEASURED_KEYS[VERSION]:
            values = getattr(calibration, key)
            if values is not None and np.isfinite(values[j]):
                table[key] = (int(values[j]) if key == "friction_samples"
                              else round(float(values[j]), 6))
        joints[name] = table
    now = datetime.datetime.now(datetime.UTC).replace(microsecond=0)
    doc: dict[str, object] = {"version": VERSION, "robot": robot, "backend": backend,
                              "date": now.isoformat().replace("+00:00", "Z")}
    if identified_robot is not None:
        doc["identified_robot"] = identified_robot
    doc["joint"] = joints
    write_atomically(Path(path), tomli_w.dumps(doc))
