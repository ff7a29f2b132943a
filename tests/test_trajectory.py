"""The references (autarep_hw/trajectory.py): each kind's q_d, q̇_d and q̈_d are consistent (the
derivatives are the position's, checked by finite differences), start at the measured pose,
hold before start_s and on the joints not listed, and the quintic meets its boundary
conditions; a Reference re-times and freezes a trajectory."""

from __future__ import annotations

import math

import numpy as np
import pytest

from autarep_hw.errors import ConfigError
from autarep_hw.model import load_robot
from autarep_hw.trajectory import Reference, Trajectory, TrajectorySpec

ROBOT = load_robot("autarep")
Q0 = np.array([0.1, -0.2, 0.3, 0.0, 0.5])
TABLES = {
    "step": {"type": "step", "amplitude_rad": 0.4, "start_s": 0.5},
    "ramp": {"type": "ramp", "rate_rad_s": [0.1, -0.2, 0.3, 0.0, 0.05], "start_s": 0.5},
    "sine": {"type": "sine", "amplitude_rad": 0.3, "frequency_hz": 0.8, "start_s": 0.5},
    "quintic": {"type": "quintic", "amplitude_rad": -0.6, "move_s": 2.0, "start_s": 0.5},
    "waypoints": {"type": "waypoints", "start_s": 0.5, "waypoint": [
        {"joints_rad": [0.3, -0.4, 0.6, 0.2, 0.0], "move_s": 1.0, "hold_s": 0.2},
        {"tool_m": [0.30, 0.10, 0.15], "pitch_rad": math.pi / 2, "speed_rad_s": 1.0},
        {"joints_rad": [0.0, 0.0, 0.0, 0.0, 0.0], "move_s": 1.5}]},
}


def trajectory(kind: str, **changes: object) -> Trajectory:
    return Trajectory(TrajectorySpec.from_dict({**TABLES[kind], **changes}, ROBOT), Q0)


@pytest.mark.parametrize("kind", ["ramp", "sine", "quintic", "waypoints"])
def test_velocity_and_acceleration_are_the_positions_derivatives(kind: str) -> None:
    ref, h = trajectory(kind), 1e-6
    for t in (0.6, 1.0, 1.7, 2.4):
        q_minus, qd_minus, _ = ref(t - h)
        q_plus, qd_plus, _ = ref(t + h)
        _, qd, qdd = ref(t)
        assert np.allclose((q_plus - q_minus) / (2 * h), qd, atol=1e-6), t
        assert np.allclose((qd_plus - qd_minus) / (2 * h), qdd, atol=1e-4), t


@pytest.mark.parametrize("kind", ["step", "ramp", "sine", "quintic", "waypoints"])
def test_every_kind_holds_the_start_pose_before_start_s(kind: str) -> None:
    q, qd, qdd = trajectory(kind)(0.49)
    assert np.array_equal(q, Q0) and not qd.any() and not qdd.any()


def test_the_quintic_leaves_and_arrives_at_rest_and_stays() -> None:
    ref = trajectory("quintic")
    q, qd, qdd = ref(0.5)
    assert np.allclose(q, Q0) and np.allclose(qd, 0) and np.allclose(qdd, 0)
    q, qd, qdd = ref(2.5 - 1e-12)
    assert np.allclose(q, Q0 - 0.6) and np.allclose(qd, 0, atol=1e-9)
    q, qd, qdd = ref(10.0)
    assert np.allclose(q, Q0 - 0.6) and not qd.any() and not qdd.any()
    _, qd_mid, qdd_mid = ref(1.5)                       # the middle: fastest, no acceleration
    assert np.allclose(qd_mid, -0.6 * 1.875 / 2.0) and np.allclose(qdd_mid, 0, atol=1e-12)


def test_a_step_and_a_sine_have_their_amplitude_and_period() -> None:
    q, _, _ = trajectory("step")(0.5)
    assert np.allclose(q - Q0, 0.4)
    sine = trajectory("sine")
    quarter = 0.5 + 1 / (4 * 0.8)
    assert np.allclose(sine(quarter)[0] - Q0, 0.3)
    assert np.allclose(sine(0.5 + 1 / 0.8)[0], Q0, atol=1e-12)


def test_joints_not_listed_hold_and_per_joint_values_follow_the_listed_order() -> None:
    ref = trajectory("ramp", joints=["elbow", "waist"], rate_rad_s=[0.3, 0.1])
    q, qd, _ = ref(1.5)
    assert np.allclose(qd, [0.1, 0.0, 0.3, 0.0, 0.0])
    assert np.allclose(q - Q0, [0.1, 0.0, 0.3, 0.0, 0.0])
    spec = ref.spec
    assert np.allclose(spec.reference_amplitude(2.5), [0.2, 0.0, 0.6, 0.0, 0.0])
    low, high = spec.extremes(2.5)
    assert np.allclose(low, 0.0) and np.allclose(high, [0.2, 0.0, 0.6, 0.0, 0.0])


@pytest.mark.parametrize(("changes", "match"), [
    ({"type": "spiral"}, "type"),
    ({"joints": ["elbow", "elbow"]}, "distinct joint names"),
    ({"joints": ["knee"]}, "distinct joint names"),
    ({"amplitude_rad": [0.1, 0.2, 0.3]}, "one value per listed joint"),
    ({"move_s": 0.0}, "move_s"),
    ({"frequency_hz": 1.0}, "unknown key 'frequency_hz'"),
])
def test_bad_tables_are_errors_that_name_the_key(changes: dict[str, object], match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        TrajectorySpec.from_dict({**TABLES["quintic"], **changes}, ROBOT, "[trajectory]")


def test_a_reference_is_the_trajectory_from_t0_and_holds_after_its_time() -> None:
    traj = trajectory("sine")
    ref = Reference(traj, t0=10.0, name="sine", hold_after_s=1.0)
    for a, b in zip(ref(10.7), traj(0.7), strict=True):
        assert np.allclose(a, b, atol=1e-12)
    q_hold, qd_hold, qdd_hold = ref(50.0)
    assert np.allclose(q_hold, traj(1.0)[0]) and not qd_hold.any() and not qdd_hold.any()
    assert math.isinf(Reference(traj, 0.0).hold_after_s)


def test_waypoints_are_reached_at_rest_in_order_and_the_last_is_held() -> None:
    """Each waypoint at its arrival, with zero velocity and acceleration (so both are
    continuous across it), the tool pose's angles solved to put the tool where it was asked;
    the speed-given segment's fastest joint peaks at that speed; after the last, it holds."""
    from autarep_hw import kinematics
    spec = TrajectorySpec.from_dict(TABLES["waypoints"], ROBOT)
    ref = Trajectory(spec, Q0)
    arrivals = spec.arrivals()
    assert arrivals[0] == pytest.approx(1.5) and spec.segment_starts()[1] == pytest.approx(1.7)
    for waypoint, arrival in zip(spec.waypoints, arrivals, strict=True):
        q, qd, qdd = ref(float(arrival))
        assert np.allclose(q, waypoint.q, atol=1e-12)
        assert np.allclose(qd, 0, atol=1e-9) and np.allclose(qdd, 0, atol=1e-6)
    tool = spec.waypoints[1]
    assert tool.tool is not None
    assert kinematics.tool_pose(ROBOT, tool.q).position == pytest.approx([0.30, 0.10, 0.15],
                                                                          abs=1e-6)
    middle = float(spec.segment_starts()[1] + tool.move_s / 2)
    assert np.abs(ref(middle)[1]).max() == pytest.approx(1.0)          # speed_rad_s
    q, qd, _ = ref(float(arrivals[-1]) + 5.0)
    assert np.allclose(q, 0) and not qd.any()
    # the metric's denominator: the span the path covers per joint
    assert spec.reference_amplitude(10.0)[0] == pytest.approx(
        max(w.q[0] for w in spec.waypoints) - min(w.q[0] for w in spec.waypoints))


@pytest.mark.parametrize(("waypoint", "match"), [
    ({"tool_m": [0.9, 0.0, 0.2], "move_s": 1.0},
     r"waypoint 2: the tool pose tool_m = \[0.9, 0.0, 0.2\] m, .* is out of reach"),
    ({"joints_rad": [0.0, 0.0, 2.5, 0.0, 0.0], "move_s": 1.0},
     r"waypoint 2: joint 'elbow' at 2.5 rad is outside its limits \[-2, 2\] rad"),
    ({"joints_rad": [0.0, 0.0, 0.0, 0.0, 0.0], "tool_m": [0.3, 0, 0.2], "move_s": 1.0},
     r"waypoint 2: give joints_rad .* or tool_m .*, one of the two"),
    ({"joints_rad": [0.0, 0.0, 0.0, 0.0, 0.0]}, r"waypoint 2: needs move_s"),
    ({"joints_rad": [0.0] * 5, "move_s": 1.0, "wait_s": 1.0},
     r"waypoint 2: unknown key 'wait_s'"),
])
def test_a_bad_waypoint_is_an_error_that_names_it(waypoint, match) -> None:
    table = {"type": "waypoints",
             "waypoint": [{"joints_rad": [0.1, 0.0, 0.0, 0.0, 0.0], "move_s": 1.0}, waypoint]}
    with pytest.raises(ConfigError, match=match):
        TrajectorySpec.from_dict(table, ROBOT, "exp.toml: [trajectory]")
    with pytest.raises(ConfigError, match=r"the first waypoint needs move_s"):
        TrajectorySpec.from_dict({"type": "waypoints", "waypoint": [
            {"joints_rad": [0.1, 0.0, 0.0, 0.0, 0.0], "speed_rad_s": 1.0}]}, ROBOT)


def test_a_waypoint_too_fast_or_inside_the_margin_is_named_before_the_arm_moves() -> None:
    from autarep_hw.trajectory import check_within_soft_limits, check_within_speed_limit
    fast = TrajectorySpec.from_dict({"type": "waypoints", "waypoint": [
        {"joints_rad": [0.1, 0.0, 0.0, 0.0, 0.0], "move_s": 2.0},
        {"joints_rad": [0.1, 1.2, 0.0, 0.0, 0.0], "move_s": 0.2}]}, ROBOT)
    with pytest.raises(ConfigError, match=r"\[trajectory\] waypoint 2: joint 'shoulder' would "
                       r"move at up to 11.25 rad/s, .* give the segment at least 0.96 s"):
        check_within_speed_limit(fast, ROBOT, 5.0, "[trajectory]", np.zeros(5))
    edge = TrajectorySpec.from_dict({"type": "waypoints", "waypoint": [
        {"joints_rad": [0.0, 1.48, 0.0, 0.0, 0.0], "move_s": 2.0}]}, ROBOT)
    with pytest.raises(ConfigError, match=r"waypoint 1: joint 'shoulder' at 1.480 rad is "
                       r"outside its soft limits"):
        check_within_soft_limits(edge, np.zeros(5), ROBOT, 0.05, 5.0)
