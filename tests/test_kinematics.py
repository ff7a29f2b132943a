"""The tool's pose and the inverse kinematics on the Pinocchio model (autarep_hw/kinematics.py)."""

import math

import numpy as np
import pytest

from autarep_hw import kinematics
from autarep_hw.model import load_robot


@pytest.fixture(scope="module")
def robot():
    return load_robot("autarep")


def test_the_tool_pose_at_zero_and_its_angles(robot) -> None:
    """q = 0: upper arm up, forearm and tool level along x — the tool point at the base height
    + 0.22 m, 0.22 + 0.155 m out, approach level (pitch 0), roll 0; the wrist roll's angle is
    the roll, and a wrist pitched down by 0.4 rad is a pitch of 0.4."""
    pose = kinematics.tool_pose(robot, np.zeros(5))
    assert pose.position == pytest.approx([0.375, 0.0, 0.605], abs=1e-12)
    assert pose.pitch_rad == pytest.approx(0.0, abs=1e-12)
    assert pose.roll_rad == pytest.approx(0.0, abs=1e-12)
    assert kinematics.tool_pose(robot, np.array([0.0, 0, 0, 0, 0.3])).roll_rad == \
        pytest.approx(0.3)
    assert abs(kinematics.tool_pose(robot, np.array([0.0, 0, 0, 0.4, 0])).pitch_rad) == \
        pytest.approx(0.4)


def test_solve_finds_the_pose_of_random_joint_angles(robot) -> None:
    """Poses made by the model itself from angles inside the limits (0.8 of the range), the
    tool at least 0.1 m out in front of the waist axis (folded back over the base, the
    pose's azimuth flips: the module's docstring): solve puts the tool there within 1 µm and
    1 µrad, inside the limits."""
    rng = np.random.default_rng(7)
    tried = 0
    while tried < 30:
        q = rng.uniform(0.8 * robot.lower, 0.8 * robot.upper)
        pose = kinematics.tool_pose(robot, q)
        if pose.position[:2] @ np.array([math.cos(q[0]), math.sin(q[0])]) < 0.1:
            continue
        tried += 1
        found = kinematics.solve(robot, pose, np.zeros(5))
        assert found is not None, q
        assert np.all(found >= robot.lower) and np.all(found <= robot.upper)
        again = kinematics.tool_pose(robot, found)
        assert again.position == pytest.approx(pose.position, abs=1e-6)
        assert math.remainder(again.pitch_rad - pose.pitch_rad, 2 * math.pi) == \
            pytest.approx(0.0, abs=1e-6)
        assert math.remainder(again.roll_rad - pose.roll_rad, 2 * math.pi) == \
            pytest.approx(0.0, abs=1e-6)


def test_a_pose_out_of_reach_has_no_solution(robot) -> None:
    far = kinematics.ToolPose(np.array([0.9, 0.0, 0.2]), 0.0, 0.0)      # reach ≈ 0.6 m
    assert kinematics.solve(robot, far, np.zeros(5)) is None


def test_the_solution_nearest_the_seed_is_kept(robot) -> None:
    """Two nearby poses: the second from the first's solution moves every joint a little
    (the path between waypoints stays short), not to another branch."""
    down = kinematics.ToolPose(np.array([0.3, 0.0, 0.15]), math.pi / 2, 0.0)
    first = kinematics.solve(robot, down, np.zeros(5))
    assert first is not None
    beside = kinematics.ToolPose(np.array([0.3, 0.05, 0.15]), math.pi / 2, 0.0)
    second = kinematics.solve(robot, beside, first)
    assert second is not None and np.abs(second - first).max() < 0.3

