"""The tool's pose and inverse kinematics for the five-joint arm, on the Pinocchio model.

A five-joint arm (waist, shoulder, elbow, wrist pitch, wrist roll) places its tool point
anywhere in reach, but it cannot choose the approach's azimuth: the approach axis (the tool
frame's z) lies in the vertical plane through the waist axis and the tool. So a tool pose is
five numbers: the position p [m] in the base frame, and

    pitch = atan2(−a_z, |a_xy|)      the approach below the horizontal [rad]: 0 level,
                                     +π/2 straight down (a = the tool frame's z axis)
    roll  = atan2(a·(h × b), h·b)    the tool's turn about the approach [rad], b = the tool
                                     frame's y axis, h = (sin φ, −cos φ, 0) the horizontal
                                     normal of that plane, φ = atan2(p_y, p_x): 0 with every
                                     joint at 0, and the wrist roll's angle there

``solve`` finds the joint angles of a pose by damped least squares on these five numbers
(their Jacobian by central differences of the model's forward kinematics), kept inside the
joint limits, from several starts (then seeded random ones, RANDOM_STARTS); the solution
nearest the seed wins. A pose it cannot reach
within POSITION_TOL_M and ANGLE_TOL_RAD is None: the caller names it. The azimuth φ is the
tool point's, so a pose folded back over the base (the tool behind the waist axis) is described
as facing the other way, and the descent may not find it: tool poses are for the work in front
of the arm; joint-angle waypoints reach everywhere.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from autarep_hw.model import RobotModel

POSITION_TOL_M = 1e-6
ANGLE_TOL_RAD = 1e-6
DAMPING = 1e-3                 # λ of the damped least squares [in the task's units]
MAX_ITERATIONS = 100
STEP_RAD = 1e-6                # the central differences' step
RANDOM_STARTS = 16             # uniform in the limits, tried when the structured starts fail


@dataclass(frozen=True)
class ToolPose:
    """Position [m] (3,) in the base frame, pitch and roll [rad] as the module defines them."""

    position: np.ndarray
    pitch_rad: float
    roll_rad: float

    def vector(self) -> np.ndarray:
        """(x, y, z, pitch, roll), shape (5,)."""
        return np.array([*self.position, self.pitch_rad, self.roll_rad])


def tool_pose(robot: RobotModel, q: np.ndarray) -> ToolPose:
    """The tool's pose at joint angles q [rad], shape (n,)."""
    placement = robot.tool_placement(q)
    p, rotation = placement.translation, placement.rotation
    a, b = rotation[:, 2], rotation[:, 1]
    phi = math.atan2(p[1], p[0])
    h = np.array([math.sin(phi), -math.cos(phi), 0.0])
    pitch = math.atan2(-a[2], math.hypot(a[0], a[1]))
    roll = math.atan2(float(a @ np.cross(h, b)), float(h @ b))
    return ToolPose(p.copy(), pitch, roll)


def tool_positions(robot: RobotModel, q: np.ndarray) -> np.ndarray:
    """The tool point [m] at each row of q (rows, n): shape (rows, 3); about 2 µs a row."""
    model, data, frame = robot.pin_model, robot.data, robot.tool_frame_id()
    out = np.empty((len(q), 3))
    for i, row in enumerate(q):
        pin.forwardKinematics(model, data, row)
        out[i] = pin.updateFramePlacement(model, data, frame).translation
    return out


def _wrap(angle: np.ndarray) -> np.ndarray:
    return (angle + math.pi) % (2 * math.pi) - math.pi


def _residual(robot: RobotModel, q: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Pose error (x, y, z [m], pitch, roll [rad]) at q, angles wrapped to (−π, π]."""
    error = tool_pose(robot, q).vector() - target
    error[3:] = _wrap(error[3:])
    return error


def _converged(error: np.ndarray) -> bool:
    return bool(np.all(np.abs(error[:3]) <= POSITION_TOL_M)
                and np.all(np.abs(error[3:]) <= ANGLE_TOL_RAD))


def _descend(robot: RobotModel, q: np.ndarray, target: np.ndarray) -> np.ndarray | None:
    """Damped least squares from q, inside [lower, upper]; the solution or None."""
    lower, upper = robot.lower, robot.upper
    for _ in range(MAX_ITERATIONS):
        error = _residual(robot, q, target)
        if _converged(error):
            return q
        jacobian = np.empty((5, robot.nq))
        for j in range(robot.nq):
            step = np.zeros(robot.nq)
            step[j] = STEP_RAD
            jacobian[:, j] = (_residual(robot, q + step, target)
                              - _residual(robot, q - step, target)) / (2 * STEP_RAD)
        jjt = jacobian @ jacobian.T + DAMPING**2 * np.eye(5)
        q = np.clip(q - jacobian.T @ np.linalg.solve(jjt, error), lower, upper)
    return q if _converged(_residual(robot, q, target)) else None


def solve(robot: RobotModel, pose: ToolPose, seed: np.ndarray) -> np.ndarray | None:
    """Joint angles [rad] (n,) that put the tool at ``pose``, inside the joint limits: the
    descent from ``seed`` [rad] where it arrives (the pose nearest the previous one's), else the
    solution nearest the seed of those from elbow-up and elbow-down starts facing the pose and
    facing away from it (reaching over the top), else from seeded random starts; None where none
    reaches it."""
    target = pose.vector()
    from_seed = _descend(robot, np.clip(seed, robot.lower, robot.upper), target)
    if from_seed is not None:
        return from_seed
    azimuth = math.atan2(pose.position[1], pose.position[0])
    starts = []
    for waist in (azimuth, _wrap(np.array(azimuth + math.pi)).item()):
        for bend in (0.8, -0.8):                       # elbow one way, then the other
            start = np.zeros(robot.nq)
            start[0], start[2] = waist, bend
            starts.append(np.clip(start, robot.lower, robot.upper))
    found = [q for q in (_descend(robot, s, target) for s in starts) if q is not None]
    rng = np.random.default_rng(0)
    for _ in range(RANDOM_STARTS if not found else 0):
        q = _descend(robot, rng.uniform(robot.lower, robot.upper), target)
        if q is not None:
            found.append(q)
            break
    if not found:
        return None
    return min(found, key=lambda q: float(np.abs(q - seed).max()))
