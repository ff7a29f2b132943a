"""Denavit–Hartenberg robot files (TOML) → Pinocchio model.

Schema (DESIGN.md): top-level ``convention`` ("standard" | "modified"), optional ``gravity``
[m/s², 3], optional ``name``/``assumption`` notes, and one ``[[link]]`` table per revolute joint
with ``name, a [m], alpha [rad], d [m], theta_offset [rad], mass [kg], com [m, 3],
inertia [kg·m², Ixx Iyy Izz Ixy Iyz Ixz about the COM], armature [kg·m²], lower, upper [rad],
torque_limit [N·m]``; optional per link ``coulomb_nm``, ``viscous_nm_s`` (nominal friction),
``encoder_counts_per_rev``, the DC-servo drive's ``gear_ratio``, ``motor_no_load_speed_rad_s``
(at the motor; the joint's is it / the ratio) and ``gear_efficiency``, and an ``assumption``
note. COM and inertia are expressed in link
frame i of the chosen convention, as in Corke's Robotics Toolbox.

Standard DH (Corke ``DHRobot``): ⁱ⁻¹Tᵢ = Rz(θᵢ) Tz(dᵢ) Tx(aᵢ) Rx(αᵢ); joint i turns about z_{i−1}.
Modified DH (Corke ``RevoluteMDH``, Craig): ⁱ⁻¹Tᵢ = Rx(αᵢ) Tx(aᵢ) Rz(θᵢ) Tz(dᵢ), with link i
holding α_{i−1}, a_{i−1}; joint i turns about zᵢ.  θᵢ = qᵢ + theta_offsetᵢ in both.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from autarep_hw.errors import RobotFileError, RobotFileWarning
from autarep_hw.schema import read_toml

# the frame of the tool point: the last link's frame (a DH file) or a URDF link of this name
TOOL_FRAME = "tool"

_REQUIRED_LINK_KEYS = ("name", "a", "alpha", "d", "mass", "com", "inertia", "lower", "upper",
                       "torque_limit")
_OPTIONAL_LINK_KEYS = {"theta_offset": 0.0, "armature": 0.0, "coulomb_nm": 0.0,
                       "viscous_nm_s": 0.0, "encoder_counts_per_rev": 0, "assumption": "",
                       "gear_ratio": 0.0, "motor_no_load_speed_rad_s": 0.0,
                       "gear_efficiency": 1.0, "backlash_rad": 0.0}
_TOP_KEYS = {"convention", "gravity", "link", "name", "assumption"}


@dataclass(frozen=True)
class DriveParams:
    """Per-joint drive facts a rigid-body model does not carry. Arrays of shape (n,)."""

    coulomb_nm: np.ndarray
    viscous_nm_s: np.ndarray
    encoder_counts_per_rev: np.ndarray
    # the DC-servo drive (optional per link): gear ratio N (0: not given), the joint's no-load
    # speed = the motor's / N [rad/s] (inf: not given), the gear's efficiency η ∈ (0, 1]
    gear_ratio: np.ndarray | None = None
    no_load_speed_rad_s: np.ndarray | None = None
    gear_efficiency: np.ndarray | None = None
    backlash_rad: np.ndarray | None = None         # the gear's play at the joint [rad]; 0: none

    def efficiency(self) -> np.ndarray:
        """η per joint, shape (n,): 1 (a lossless gear) where the file gives none."""
        return (np.ones_like(self.coulomb_nm) if self.gear_efficiency is None
                else self.gear_efficiency)


def _number(path: Path, where: str, key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise RobotFileError(f"{path}: {where}: key '{key}' must be a finite number, got {value!r}")
    return float(value)


def _vector(path: Path, where: str, key: str, value: Any, size: int) -> np.ndarray:
    if not isinstance(value, list) or len(value) != size:
        raise RobotFileError(f"{path}: {where}: key '{key}' must be a list of {size} numbers")
    return np.array([_number(path, where, key, v) for v in value])


def check_inertia(path: Path, link: str, mass: float, inertia: np.ndarray) -> None:
    """Raise RobotFileError naming ``link`` unless mass ≥ 0 [kg] and the 3×3 inertia [kg·m²] is
    symmetric positive semi-definite (textbook and vendor models have massless links and
    degenerate inertias, and Pinocchio takes them). A physical rigid body also satisfies the
    triangle inequality of its principal moments (I₁ + I₂ ≥ I₃); breaking it is a
    RobotFileWarning, not an error, since such models are published (Corke's Puma 560, link 1)."""
    if mass < 0.0:
        raise RobotFileError(f"{path}: link '{link}': mass must be ≥ 0, got {mass}")
    scale = max(1.0, float(np.abs(inertia).max()))
    if not np.allclose(inertia, inertia.T, rtol=0.0, atol=1e-12 * scale):
        raise RobotFileError(f"{path}: link '{link}': inertia is not symmetric")
    moments = np.linalg.eigvalsh(inertia)           # ascending
    if moments[0] < -1e-12 * scale:
        raise RobotFileError(f"{path}: link '{link}': inertia is not positive semi-definite "
                             f"(principal moment {moments[0]:.3g} kg·m²)")
    if moments[0] + moments[1] < moments[2] - 1e-12 * scale:
        warnings.warn(f"{path}: link '{link}': principal moments "
                      f"({', '.join(f'{m:.3g}' for m in moments)}) kg·m² break the triangle "
                      "inequality I1 + I2 ≥ I3 (no rigid body has them); loaded as written",
                      RobotFileWarning, stacklevel=2)


def _inertia_matrix(i: np.ndarray) -> np.ndarray:
    ixx, iyy, izz, ixy, iyz, ixz = i
    return np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])


def link_frame(convention: str, a: float, alpha: float, d: float) -> pin.SE3:
    """Link frame i in joint i's frame (after the joint's rotation): Tz(d)·Tx(a)·Rx(α) in the
    standard convention, the identity in the modified one (link i's frame is joint i's). A
    link's COM and inertia in the file are in this frame."""
    if convention == "standard":
        return _translation(0, 0, d) * _translation(a, 0, 0) * _rx(alpha)
    return pin.SE3.Identity()


def _rx(alpha: float) -> pin.SE3:
    return pin.SE3(pin.utils.rotate("x", alpha), np.zeros(3))


def _rz(theta: float) -> pin.SE3:
    return pin.SE3(pin.utils.rotate("z", theta), np.zeros(3))


def _translation(x: float, y: float, z: float) -> pin.SE3:
    return pin.SE3(np.eye(3), np.array([x, y, z]))


def load_dh(path: Path) -> tuple[pin.Model, DriveParams]:
    """Read a DH TOML file and build the Pinocchio model (revolute RZ joints) and drive facts."""
    doc = read_toml(path, "robot file", RobotFileError)
    unknown = set(doc) - _TOP_KEYS
    if unknown:
        raise RobotFileError(f"{path}: unknown key '{sorted(unknown)[0]}'")
    convention = doc.get("convention")
    if convention not in ("standard", "modified"):
        raise RobotFileError(f"{path}: key 'convention' must be \"standard\" or \"modified\"")
    gravity = _vector(path, "top level", "gravity", doc.get("gravity", [0.0, 0.0, -9.81]), 3)
    links = doc.get("link")
    if not isinstance(links, list) or not links:
        raise RobotFileError(f"{path}: needs at least one [[link]] table")

    model = pin.Model()
    model.name = str(doc.get("name", path.stem))
    model.gravity = pin.Motion(np.concatenate([gravity, np.zeros(3)]))
    parent, after_parent = 0, pin.SE3.Identity()   # placement of link frame i−1 in parent joint
    coulomb, viscous, counts = [], [], []
    ratios, no_load, efficiency, backlash = [], [], [], []
    for index, link in enumerate(links):
        name = link.get("name", f"#{index + 1}") if isinstance(link, dict) else f"#{index + 1}"
        where = f"link '{name}'"
        if not isinstance(link, dict):
            raise RobotFileError(f"{path}: {where}: must be a table")
        for key in _REQUIRED_LINK_KEYS:
            if key not in link:
                raise RobotFileError(f"{path}: {where}: missing key '{key}'")
        extra = set(link) - set(_REQUIRED_LINK_KEYS) - set(_OPTIONAL_LINK_KEYS)
        if extra:
            raise RobotFileError(f"{path}: {where}: unknown key '{sorted(extra)[0]}'")
        values = {k: link.get(k, default) for k, default in _OPTIONAL_LINK_KEYS.items()}
        a, alpha, d = (_number(path, where, k, link[k]) for k in ("a", "alpha", "d"))
        offset = _number(path, where, "theta_offset", values["theta_offset"])
        mass = _number(path, where, "mass", link["mass"])
        com = _vector(path, where, "com", link["com"], 3)
        inertia = _inertia_matrix(_vector(path, where, "inertia", link["inertia"], 6))
        check_inertia(path, str(name), mass, inertia)
        armature = _number(path, where, "armature", values["armature"])
        lower, upper = (_number(path, where, k, link[k]) for k in ("lower", "upper"))
        torque_limit = _number(path, where, "torque_limit", link["torque_limit"])
        if armature < 0 or torque_limit <= 0 or lower >= upper:
            raise RobotFileError(f"{path}: {where}: needs armature ≥ 0, torque_limit > 0 and "
                                 "lower < upper")
        cpr = values["encoder_counts_per_rev"]
        if isinstance(cpr, bool) or not isinstance(cpr, int) or cpr < 0:
            raise RobotFileError(f"{path}: {where}: key 'encoder_counts_per_rev' must be an "
                                 "integer ≥ 0")
        ratio = _number(path, where, "gear_ratio", values["gear_ratio"])
        motor_speed = _number(path, where, "motor_no_load_speed_rad_s",
                              values["motor_no_load_speed_rad_s"])
        eta = _number(path, where, "gear_efficiency", values["gear_efficiency"])
        if ratio < 0 or motor_speed < 0 or not 0 < eta <= 1:
            raise RobotFileError(f"{path}: {where}: needs gear_ratio ≥ 0, "
                                 "motor_no_load_speed_rad_s ≥ 0 and 0 < gear_efficiency ≤ 1")
        if (motor_speed > 0) != (ratio > 0):
            raise RobotFileError(f"{path}: {where}: motor_no_load_speed_rad_s and gear_ratio "
                                 "come together (the joint's no-load speed is their quotient)")
        ratios.append(ratio)
        no_load.append(motor_speed / ratio if ratio > 0 else math.inf)
        efficiency.append(eta)
        backlash.append(_number(path, where, "backlash_rad", values["backlash_rad"]))
        if backlash[-1] < 0:
            raise RobotFileError(f"{path}: {where}: backlash_rad must be ≥ 0")
        coulomb.append(_number(path, where, "coulomb_nm", values["coulomb_nm"]))
        viscous.append(_number(path, where, "viscous_nm_s", values["viscous_nm_s"]))
        counts.append(cpr)
        if coulomb[-1] < 0 or viscous[-1] < 0:
            raise RobotFileError(f"{path}: {where}: friction must be ≥ 0")

        frame = link_frame(convention, a, alpha, d)
        if convention == "standard":
            joint_placement = after_parent * _rz(offset)
        else:
            joint_placement = (after_parent * _rx(alpha) * _translation(a, 0, 0)
                               * _translation(0, 0, d) * _rz(offset))
        joint_id = model.addJoint(parent, pin.JointModelRZ(), joint_placement, str(name),
                                  np.array([torque_limit]), np.array([100.0]),
                                  np.array([lower]), np.array([upper]))
        body = pin.Inertia(mass, com, inertia)
        model.appendBodyToJoint(joint_id, frame.act(body), pin.SE3.Identity())
        model.armature[joint_id - 1] = armature
        parent, after_parent = joint_id, frame
    # the last link's frame is the tool point (its z axis the approach): the frame TOOL_FRAME
    model.addFrame(pin.Frame(TOOL_FRAME, parent, after_parent, pin.FrameType.OP_FRAME))
    drive = DriveParams(np.array(coulomb), np.array(viscous), np.array(counts, dtype=np.int64),
                        np.array(ratios), np.array(no_load), np.array(efficiency),
                        np.array(backlash))
    return model, drive
