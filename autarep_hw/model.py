"""The robot's rigid-body dynamics, τ = M(q) q̈ + C(q, q̇) q̇ + g(q), on Pinocchio.

Every method takes and returns NumPy arrays in SI units: q [rad], qd [rad/s], qdd [rad/s²],
tau [N·m], all of shape (nq,); matrices are (nq, nq). Armature (reflected rotor inertia
J_rotor·N²) is part of M. Each ``RobotModel`` owns one Pinocchio ``Data``: give every
controller, observer and plant its own copy with ``clone()``. Pinocchio's Python bindings
return new arrays (not views of Data), so results are safe to keep (tests/test_model.py).
"""

from __future__ import annotations

from pathlib import Path
from typing import NamedTuple

import numpy as np
import pinocchio as pin

from autarep_hw.dh import TOOL_FRAME, DriveParams, load_dh
from autarep_hw.errors import RobotFileError
from autarep_hw.urdf import load_urdf

BUILT_IN = ("autarep",)


class DynamicsTerms(NamedTuple):
    """The model evaluated at one measured state: what a period's controller and observer share
    (so both see the same M, C, g and each is computed once). q, qd, gravity, nonlinear: shape
    (n,); mass, coriolis: shape (n, n). Treat as read-only."""

    q: np.ndarray           # [rad]
    qd: np.ndarray          # [rad/s]
    mass: np.ndarray        # M(q) [kg·m²], armature included
    coriolis: np.ndarray    # C(q, q̇) [N·m·s/rad], Christoffel form
    gravity: np.ndarray     # g(q) [N·m]
    nonlinear: np.ndarray   # C(q, q̇)q̇ + g(q) [N·m]


class RobotModel:
    """A serial arm of revolute joints with its dynamics (Pinocchio model + its own Data)."""

    def __init__(self, model: pin.Model, drive: DriveParams, source: str) -> None:
        self.pin_model = model
        self.data = model.createData()
        self.drive = drive
        self.source = source
        self.nq: int = model.nq
        self.joint_names: list[str] = [str(n) for n in list(model.names)[1:]]
        self.lower: np.ndarray = model.lowerPositionLimit.copy()
        self.upper: np.ndarray = model.upperPositionLimit.copy()
        self.torque_limit: np.ndarray = model.effortLimit.copy()
        # the tool point's frame (TOOL_FRAME), None where the robot file has none
        self.tool_frame: int | None = (model.getFrameId(TOOL_FRAME)
                                       if model.existFrame(TOOL_FRAME) else None)

    def clone(self) -> RobotModel:
        """Same model, new Pinocchio Data (safe to use beside the original)."""
        return RobotModel(self.pin_model, self.drive, self.source)

    def with_mass_scale(self, scale: np.ndarray) -> RobotModel:
        """Copy with each link's mass and inertia multiplied by scale[i] (shape (nq,)).

        Armature is rotor inertia, not link mass, and is left as it is.
        """
        model = self.pin_model.copy()
        for j in range(1, model.njoints):
            body = model.inertias[j]
            model.inertias[j] = pin.Inertia(body.mass * scale[j - 1], body.lever,
                                            body.inertia * scale[j - 1])
        return RobotModel(model, self.drive, f"{self.source} (mass × {list(scale)})")

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """M(q) [kg·m²], symmetric positive definite, armature included."""
        return pin.crba(self.pin_model, self.data, q)

    def coriolis_matrix(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """C(q, q̇) [N·m·s/rad] in Christoffel form: Ṁ − 2C is skew-symmetric."""
        return pin.computeCoriolisMatrix(self.pin_model, self.data, q, qd)

    def gravity(self, q: np.ndarray) -> np.ndarray:
        """g(q) [N·m] = ∂U/∂q, the torque that holds the arm still."""
        return pin.computeGeneralizedGravity(self.pin_model, self.data, q)

    def terms(self, q: np.ndarray, qd: np.ndarray) -> DynamicsTerms:
        """M, C, g and Cq̇ + g at (q, qd): crba + computeCoriolisMatrix +
        computeGeneralizedGravity."""
        model, data = self.pin_model, self.data
        coriolis = pin.computeCoriolisMatrix(model, data, q, qd)
        gravity = pin.computeGeneralizedGravity(model, data, q)
        return DynamicsTerms(q, qd, pin.crba(model, data, q), coriolis, gravity,
                             coriolis.dot(qd) + gravity)

    def nonlinear_effects(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """C(q, q̇)q̇ + g(q) [N·m] in one RNEA pass (cheaper than forming C)."""
        return pin.nonLinearEffects(self.pin_model, self.data, q, qd)

    def inverse_dynamics(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
        """τ [N·m] = M q̈ + C q̇ + g (RNEA)."""
        return pin.rnea(self.pin_model, self.data, q, qd, qdd)

    def forward_dynamics(self, q: np.ndarray, qd: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """q̈ [rad/s²] = M⁻¹ (τ − C q̇ − g) (ABA)."""
        return pin.aba(self.pin_model, self.data, q, qd, tau)

    def potential_energy(self, q: np.ndarray) -> float:
        """U(q) [J], zero at the base frame's origin height."""
        return float(pin.computePotentialEnergy(self.pin_model, self.data, q))

    def kinetic_energy(self, q: np.ndarray, qd: np.ndarray) -> float:
        """T(q, q̇) = ½ q̇ᵀ M q̇ [J], armature included."""
        return float(0.5 * qd @ self.mass_matrix(q) @ qd)

    def tool_frame_id(self) -> int:
        """The tool frame's index in the Pinocchio model; RobotFileError where the robot file
        has none."""
        if self.tool_frame is None:
            raise RobotFileError(f"{self.source}: no '{TOOL_FRAME}' frame (a DH file's last "
                                 f"link gives one; a URDF needs a link named '{TOOL_FRAME}')")
        return self.tool_frame

    def tool_placement(self, q: np.ndarray) -> pin.SE3:
        """The tool frame in the base frame at q [rad] (position [m], rotation; its z axis is
        the approach). RobotFileError where the robot file has no tool frame."""
        frame = self.tool_frame_id()
        pin.forwardKinematics(self.pin_model, self.data, q)
        return pin.updateFramePlacement(self.pin_model, self.data, frame).copy()

    def __repr__(self) -> str:
        return f"RobotModel({self.pin_model.name!r}, nq={self.nq}, joints={self.joint_names})"


def built_in_path(name: str, suffix: str) -> Path:
    """Path of a robot description shipped in the package (``suffix`` ".toml" or ".urdf")."""
    return Path(__file__).parent / "robots" / f"{name}{suffix}"


def load_robot(name_or_path: str | Path) -> RobotModel:
    """Load ``"autarep"`` (built in), a ``.urdf`` file or a DH ``.toml`` file."""
    text = str(name_or_path)
    path = built_in_path(text, ".toml") if text in BUILT_IN else Path(text)
    if path.suffix == ".urdf":
        model, drive = load_urdf(path)
    elif path.suffix == ".toml":
        model, drive = load_dh(path)
    else:
        raise RobotFileError(f"{text}: not a robot: use 'autarep', a .urdf or a DH .toml file")
    robot = RobotModel(model, drive, str(path))
    # massless links are allowed, but each joint must move some inertia: M(q) invertible
    home = np.clip(np.zeros(robot.nq), robot.lower, robot.upper)
    inertia_seen = np.diag(robot.mass_matrix(home))
    if np.any(inertia_seen <= 0.0):
        joint = robot.joint_names[int(np.argmin(inertia_seen))]
        raise RobotFileError(f"{path}: joint '{joint}' moves no inertia (M(q) is singular): give "
                             "the links after it mass or inertia, or the joint an armature")
    return robot
