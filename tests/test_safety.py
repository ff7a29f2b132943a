"""The safety layer: every check stops with its named reason and joint, and the fast
every-period checks agree with the NumPy definition of "within limits" on any input."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from autarep_hw.backend import JointState, Status
from autarep_hw.model import load_robot
from autarep_hw.safety import (
    Safety,
    SafetyStop,
    Supervisor,
    state_within_limits,
    tracking_within_limit,
)

ROBOT = load_robot("autarep")
SAFETY = Safety.from_dict({"velocity_limit_rad_s": 2.0, "tracking_error_limit_rad": 0.5}, ROBOT)


def state(q: list[float], qd: list[float] | None = None,
          faults: tuple[str, ...] = ()) -> JointState:
    return JointState(0.0, np.array(q, dtype=float), np.array(qd or [0.0] * 5, dtype=float),
                      Status(enabled=True, faults=faults))


def stop_of(call) -> tuple[str, str]:
    with pytest.raises(SafetyStop) as info:
        call()
    return info.value.reason, str(info.value)


def test_a_state_inside_every_limit_passes() -> None:
    SAFETY.check_state(state([0.1, -0.2, 0.3, 0.0, 1.0], [1.9, -1.9, 0.0, 0.0, 0.0]))
    SAFETY.check_tracking(np.full(5, 0.49), np.zeros(5))


@pytest.mark.parametrize(("q", "qd", "faults", "reason", "joint"), [
    ([0, 0, 0, 0, 0], None, ("watchdog",), "device_fault", "watchdog"),
    ([0, math.nan, 0, 0, 0], None, (), "nonfinite", ""),
    ([0, 0, 0, 0, 0], [0, 0, math.inf, 0, 0], (), "nonfinite", ""),
    ([0, 0, 0, 0, ROBOT.upper[4] - 0.01], None, (), "joint_limit", "wrist_roll"),
    ([0, ROBOT.lower[1] + 0.01, 0, 0, 0], None, (), "joint_limit", "shoulder"),
    ([0, 0, 0, 0, 0], [0, 0, -2.5, 0, 0], (), "velocity_limit", "elbow"),
])
def test_each_check_names_its_reason_and_joint(q, qd, faults, reason, joint) -> None:
    got, message = stop_of(lambda: SAFETY.check_state(state(q, qd, faults)))
    assert got == reason and joint in message


def test_tracking_error_names_the_joint_also_for_nan() -> None:
    reason, message = stop_of(lambda: SAFETY.check_tracking(np.array([0, 0, 0, 0.6, 0]),
                                                            np.zeros(5)))
    assert reason == "tracking_error" and "wrist_pitch" in message
    reason, message = stop_of(lambda: SAFETY.check_tracking(np.zeros(5),
                                                            np.array([0, math.nan, 0, 0, 0])))
    assert reason == "tracking_error" and "shoulder" in message


def test_clamp_reports_the_joints_it_changed() -> None:
    limit = SAFETY.torque_limit
    supervisor = Supervisor(Safety.from_dict({"torque_rate_limit_nm_s": 1e9}, ROBOT))
    supervisor.start_run()
    tau, saturated = supervisor.command(np.array([limit[0] * 2, -limit[1] * 2, 0.5, 0.0, 0.1]),
                                        1e-3)
    np.testing.assert_array_equal(tau[:2], [limit[0], -limit[1]])
    np.testing.assert_array_equal(saturated, [True, True, False, False, False])
    assert stop_of(lambda: supervisor.command(np.array([0, 0, math.nan, 0, 0]), 1e-3))[0] \
        == "nonfinite"


def test_torque_limit_frac_scales_the_clamp_in_a_run() -> None:
    """[safety] torque_limit_frac = 0.4: the clamp sits at 0.4 × each joint's limit, and a run
    whose law asks for more than that never writes more (a 1 rad step saturates at once)."""
    from autarep_hw.config import default_config, from_dict
    from autarep_hw.experiment import run_experiment
    half = Safety.from_dict({"torque_limit_frac": 0.4}, ROBOT)
    np.testing.assert_allclose(half.torque_limit, 0.4 * ROBOT.torque_limit)
    supervisor = Supervisor(Safety.from_dict({"torque_limit_frac": 0.4,
                                              "torque_rate_limit_nm_s": 1e9}, ROBOT))
    supervisor.start_run()
    tau, saturated = supervisor.command(ROBOT.torque_limit.copy(), 1e-3)
    np.testing.assert_allclose(tau, 0.4 * ROBOT.torque_limit)
    assert saturated.all()
    config = default_config()
    doc = {**config.doc, "safety": {"torque_limit_frac": 0.4}}
    result = run_experiment(from_dict(doc).override(duration_s=0.3))
    applied = np.abs(result.log.column("tau")).max(axis=0)
    assert np.all(applied <= 0.4 * ROBOT.torque_limit + 1e-12)
    assert np.any(applied >= 0.4 * ROBOT.torque_limit - 1e-9)     # the clamp was reached


values = st.floats(allow_nan=True, allow_infinity=True, width=64) | st.floats(-3.0, 3.0)
vectors = st.lists(values, min_size=5, max_size=5).map(np.array)


@settings(deadline=None, max_examples=300)
@given(vectors, vectors, vectors, st.sampled_from([0.0, 1e-3, 0.05]))
def test_fast_checks_agree_with_numpy(q: np.ndarray, qd: np.ndarray, q_prev: np.ndarray,
                                      interval: float) -> None:
    lower, upper, v_max = SAFETY.soft_lower, SAFETY.soft_upper, SAFETY.velocity_limit
    dt = 1e-3
    with np.errstate(invalid="ignore", over="ignore"):
        ahead = q + qd * dt
        expected_state = bool(np.all((lower <= q) & (q <= upper) & (lower <= ahead)
                                     & (ahead <= upper) & (np.abs(qd) <= v_max)
                                     & (np.abs(q - q_prev) <= v_max * interval)))
        expected_tracking = bool(np.all(np.abs(q - qd) <= SAFETY.tracking_error_limit))
    limits = (tuple(lower.tolist()), tuple(upper.tolist()), tuple(v_max.tolist()))
    assert state_within_limits(q, qd, q_prev.tolist(), dt, interval, *limits) is expected_state
    assert tracking_within_limit(q, qd, tuple(SAFETY.tracking_error_limit.tolist())) \
        is expected_tracking


def test_checks_take_read_only_and_strided_arrays_as_a_backend_may_return_them() -> None:
    q = np.frombuffer(np.array([0.1, 0.2, 0.0, 0.0, 0.0]).tobytes())   # read-only, as from bytes
    qd = np.zeros(10)[::2]                                               # a strided view
    assert not q.flags.writeable and not qd.flags.c_contiguous
    SAFETY.check_state(JointState(0.0, q, qd, Status(enabled=True)))
    SAFETY.check_tracking(q, qd)
    fast = np.frombuffer(np.array([0.0, 0.0, 0.0, 0.0, 9.0]).tobytes())
    assert stop_of(lambda: SAFETY.check_state(JointState(0.0, q, fast, Status(True))))[0] \
        == "velocity_limit"
