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
}


def trajectory(kind: str, **changes: object) -> Trajectory:
    return Trajectory(TrajectorySpec.from_dict({**TABLES[kind], **changes}, ROBOT), Q0)


@pytest.mark.parametrize("kind", ["ramp", "sine", "quintic"])
def test_velocity_and_acceleration_are_the_positions_derivatives(kind: str) -> None:
    ref, h = trajectory(kind), 1e-6
    for t in (0.6, 1.0, 1.7, 2.4):
        q_minus, qd_minus, _ = ref(t - h)
        q_plus, qd_plus, _ = ref(t + h)
        _, qd, qdd = ref(t)
        assert np.allclose((q_plus - q_minus) / (2 * h), qd, atol=1e-6), t
        assert np.allclose((qd_plus - qd_minus) / (2 * h), qdd, atol=1e-4), t


@pytest.mark.parametrize("kind", ["step", "ramp", "sine", "quintic"])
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
