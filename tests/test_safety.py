"""The safety layer (autarep_hw/safety.py). The checks: every one stops with its named reason
and joint, and the fast every-period checks agree with the NumPy definition of "within limits"
on any input. The supervisor on the simulated arm: each limit trips with its named reason, every
stop ends with its stop action, a latched stop needs a reset and the next run starts from the
measured pose, collisions are detected (and the default scenarios raise no false alarm), and the
real-time overrun bounds hold."""


import copy
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from autarep_hw import open_backend, run_experiment
from autarep_hw.backend import JointState, Status
from autarep_hw.config import default_config, from_dict, load_config
from autarep_hw.errors import ConfigError
from autarep_hw.joint_loops import all_within, state_within_limits
from autarep_hw.loop import stop_action
from autarep_hw.model import load_robot
from autarep_hw.safety import Safety, SafetyStop, Supervisor
from autarep_hw.stop_reasons import DISABLE_AT_ONCE, STOP_REASONS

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
    assert state_within_limits(q, qd, q_prev, dt, interval, lower, upper, v_max) \
        is expected_state
    with np.errstate(invalid="ignore", over="ignore"):
        assert all_within(q - qd, SAFETY.tracking_error_limit) is expected_tracking


def test_checks_take_read_only_and_strided_arrays_as_a_backend_may_return_them() -> None:
    q = np.frombuffer(np.array([0.1, 0.2, 0.0, 0.0, 0.0]).tobytes())   # read-only, as from bytes
    qd = np.zeros(10)[::2]                                               # a strided view
    assert not q.flags.writeable and not qd.flags.c_contiguous
    SAFETY.check_state(JointState(0.0, q, qd, Status(enabled=True)))
    SAFETY.check_tracking(q, qd)
    fast = np.frombuffer(np.array([0.0, 0.0, 0.0, 0.0, 9.0]).tobytes())
    assert stop_of(lambda: SAFETY.check_state(JointState(0.0, q, fast, Status(True))))[0] \
        == "velocity_limit"


# the supervisor on the simulated arm

BASE = default_config().doc
IMPACT = {"type": "impact", "joint": "elbow", "amplitude_nm": 12.0, "start_s": 1.5,
          "duration_s": 0.1}


def doc_with(*, safety=None, impact=None, duration_s=2.0, **tables) -> dict:
    doc = copy.deepcopy(BASE)
    doc["loop"] = {**doc.get("loop", {}), "duration_s": duration_s}
    doc["safety"] = safety or {}
    if impact is not None:
        doc["disturbance"] = doc["disturbance"] + [impact]
    doc.update(tables)
    return doc


@pytest.mark.parametrize(("safety", "impact", "reason", "joint"), [
    ({"velocity_limit_rad_s": 3.0}, None, "velocity_limit", "wrist_roll"),
    ({"tracking_error_limit_rad": 0.6, "collision_threshold_nm": False,
      "velocity_limit_rad_s": 100.0},
     {**IMPACT, "joint": "shoulder", "amplitude_nm": -60.0, "duration_s": 0.5},
     "tracking_error", "shoulder"),
    ({"collision_threshold_nm": False, "tracking_error_limit_rad": 3.0,
      "velocity_limit_rad_s": 100.0},
     {**IMPACT, "joint": "waist", "amplitude_nm": 20.0, "duration_s": 0.5}, "joint_limit",
     "waist"),
    ({}, IMPACT, "collision", "elbow"),
])
def test_each_limit_trips_with_its_reason_and_the_arm_is_stopped(safety, impact, reason,
                                                                   joint) -> None:
    result = run_experiment(from_dict(doc_with(safety=safety, impact=impact)))
    s = result.summary
    assert s["stop_reason"] == reason and f"'{joint}'" in s["message"], s["message"]
    assert result.exit_code == 3
    assert s["stop_action"] == stop_action(reason) != "disable"
    assert s["stop_travel_rad"] is not None and len(s["stop_travel_rad"]) == 5


def test_a_joint_about_to_leave_its_limits_is_stopped_one_period_early() -> None:
    safety = Safety.from_dict({}, load_robot("autarep"))
    from autarep_hw.backend import JointState, Status
    q = np.zeros(5)
    q[0] = safety.soft_upper[0] - 0.001                 # 1 mrad inside, moving out at 2 rad/s
    state = JointState(0.0, q, np.array([2.0, 0, 0, 0, 0]), Status(enabled=True))
    with pytest.raises(SafetyStop, match="would leave its soft limits within one period"):
        safety.check_state(state, None, 1e-3)
    safety.check_state(state, None, 1e-4)               # at 10 kHz it is still a period away


def test_a_glitched_sample_is_a_velocity_stop_before_any_torque_follows() -> None:
    supervisor = Supervisor(Safety.from_dict({}, load_robot("autarep")))
    from autarep_hw.backend import JointState, Status
    still = JointState(0.0, np.zeros(5), np.zeros(5), Status(enabled=True))
    supervisor.start_run()
    supervisor.check_state(still, 1e-3, 1e-3)
    glitch = JointState(1e-3, np.array([0, 0, 0, 0, 0.051]), np.zeros(5), Status(enabled=True))
    with pytest.raises(SafetyStop, match=r"'wrist_roll' moved 51.0 mrad in 1.00 ms"):
        supervisor.check_state(glitch, 1e-3, 1e-3)


def test_the_step_check_allows_for_a_late_sample_times_uncertainty() -> None:
    """A CAN sample stamped before its SYNC's send (``t_uncertainty_s``: the send took that
    long) may have been taken that much later: a step the velocity limit allows over the
    interval plus the uncertainty passes; over the interval alone, or beyond both, it stops."""
    safety = Safety.from_dict({}, load_robot("autarep"))
    v_max = float(safety.velocity_limit[4])

    def step(moved: float, uncertainty: float) -> None:
        supervisor = Supervisor(safety)
        supervisor.start_run()
        supervisor.check_state(JointState(0.0, np.zeros(5), np.zeros(5), Status(enabled=True)),
                               1e-3, 1e-3)
        supervisor.check_state(JointState(1e-3, np.array([0, 0, 0, 0, moved]), np.zeros(5),
                                          Status(enabled=True), t_uncertainty_s=uncertainty),
                               1e-3, 1e-3)

    within = 0.99 * v_max * 1.5e-3                    # 1 ms + 0.5 ms of uncertainty
    step(within, 0.5e-3)
    with pytest.raises(SafetyStop, match="faster than its velocity limit"):
        step(within, 0.0)
    with pytest.raises(SafetyStop, match="faster than its velocity limit"):
        step(1.02 * v_max * 1.5e-3, 0.5e-3)


def test_torque_rate_limit_and_its_anti_windup_flag() -> None:
    robot = load_robot("autarep")
    supervisor = Supervisor(Safety.from_dict({"torque_rate_limit_nm_s": 1000.0}, robot))
    supervisor.start_run()
    tau, limited = supervisor.command(np.array([5.0, 0.5, 0, 0, 0]), 1e-3)   # from zero
    np.testing.assert_allclose(tau, [1.0, 0.5, 0, 0, 0])            # 1000 N·m/s × 1 ms
    assert limited.tolist() == [True, False, False, False, False]
    tau, _ = supervisor.command(np.array([5.0, 0.5, 0, 0, 0]), 2e-3)
    assert tau[0] == pytest.approx(3.0)                              # + 2 N·m in 2 ms
    default = Safety.from_dict({}, robot)
    np.testing.assert_allclose(default.rate_limit, 500.0 * robot.torque_limit)


def test_overrun_bounds_in_a_row_and_as_a_share_of_the_window() -> None:
    robot = load_robot("autarep")
    in_a_row = Supervisor(Safety.from_dict({"max_consecutive_overruns": 3}, robot))
    in_a_row.start_run()
    for late in (True, True, False, True, True):     # never three in a row
        in_a_row.period_timing(late)
    with pytest.raises(SafetyStop, match="3 periods in a row started late"):
        in_a_row.period_timing(True)
    share = Supervisor(Safety.from_dict({"max_overrun_share": 0.1, "overrun_window": 20,
                                         "max_consecutive_overruns": 5}, robot))
    share.start_run()
    for i in range(40):                               # every 10th period late: 5 %, fine
        share.period_timing(i % 10 == 0)
    with pytest.raises(SafetyStop, match=r"3 of the last 20 periods started late"):
        for _ in range(3):
            share.period_timing(True)
            share.period_timing(False)


@pytest.mark.timing
def test_a_loop_too_slow_for_its_rate_is_an_overrun_stop_in_real_time() -> None:
    config = default_config().override(duration_s=0.2, realtime=True, rate_hz=50_000.0)
    summary = run_experiment(config).summary
    assert summary["stop_reason"] == "overrun", summary["message"]
    assert "in a row started late" in summary["message"] or "of the last" in summary["message"]


def test_a_latched_stop_needs_a_reset_and_the_next_run_starts_where_the_arm_is() -> None:
    """A collision latches: the next run on the same arm refuses to start without moving it;
    after reset() it starts, and its reference begins at the pose measured then (the arm was
    left where the stop put it), never at a stale set-point."""
    config = from_dict(doc_with(impact=IMPACT))
    supervisor = Supervisor(config.safety)
    with open_backend("sim", **config.sim_options()) as arm:
        first = run_experiment(config, arm, supervisor=supervisor).summary
        assert first["stop_reason"] == "collision" and supervisor.latched is not None
        where = arm.read().q
        refused = run_experiment(config, arm, supervisor=supervisor)
        assert refused.summary["stop_reason"] == "latched" and refused.log.count == 0
        assert "reset it on purpose" in refused.summary["message"]
        np.testing.assert_array_equal(arm.read().q, where)          # nothing moved
        assert supervisor.reset() is not None and supervisor.latched is None
        again = run_experiment(config.override(duration_s=0.5), arm, supervisor=supervisor)
    assert again.summary["stop_reason"] == "completed"
    start = again.log.column("q")[0]                     # where the stop left the arm
    assert np.abs(start - where).max() < 1e-3 and np.abs(start).max() > 0.1
    # the step reference (0.5 rad on every joint) is anchored there, not at the first run's
    # start pose or its set-point
    np.testing.assert_allclose(again.log.column("q_d")[0], start + 0.5, atol=1e-3)


def test_the_users_own_stops_do_not_latch() -> None:
    supervisor = Supervisor(default_config().safety)
    for reason in ("completed", "interrupted", "terminated"):
        supervisor.latch(SafetyStop(reason, ""))
    assert supervisor.latched is None


def test_every_stop_reason_has_an_action_and_an_exit_code() -> None:
    for reason, (_, code) in STOP_REASONS.items():
        assert code == {"completed": 0, "interrupted": 130, "terminated": 143}.get(reason, 3)
        action = stop_action(reason)
        assert action == ("disable" if reason in DISABLE_AT_ONCE else action)


def test_collision_detection_delay_and_no_false_alarm_on_the_default_scenarios() -> None:
    """The default threshold (0.9 τmax) on every observer and both laws: the default scenarios'
    own disturbances (up to 0.3 τmax injected, mass ×1.1, friction) never trip it; a 12 N·m
    pulse on the elbow (1.2 τmax) is caught within 20 ms: measured 14–16 ms on the DC-servo arm,
    whose gear loses up to 0.3 × the torque the law answers with and so takes that much of the
    pulse (the ideal drive's: 5–7 ms; a 14 N·m pulse: 5–7 ms)."""
    for name in ("default.toml", "fig8_fig9_disturbance.toml", "sine_realtime.toml"):
        for controller in ("smc", "pbc"):
            for observer in ("paper", "ndob", "momentum"):
                config = load_config(default_config().source.replace("default.toml", name))
                s = run_experiment(config.override(controller=controller, observer=observer)
                                   ).summary
                assert s["stop_reason"] == "completed", (name, controller, observer, s["message"])
    for observer in ("paper", "ndob", "momentum"):
        result = run_experiment(from_dict(doc_with(impact=IMPACT, observer={"type": observer})))
        assert result.summary["stop_reason"] == "collision"
        delay_s = result.log.column("t")[-1] - IMPACT["start_s"]
        assert 0.0 <= delay_s <= 0.020, (observer, delay_s)


def test_collision_threshold_without_an_observer_is_refused() -> None:
    with pytest.raises(ConfigError, match="collision_threshold_nm needs a disturbance observer"):
        from_dict(doc_with(safety={"collision_threshold_nm": 5.0}, observer={"type": "none"}))
    from_dict(doc_with(observer={"type": "none"}))       # the default threshold: just inactive


def test_the_stop_action_keeps_the_arm_where_outputs_off_would_let_it_fall() -> None:
    """docs/safety.md's figures: after a completed run and after a velocity stop mid-step the
    hold moves no joint more than 10 mrad, where cutting the outputs of an unbraked arm would
    let them fall and swing by more than 0.3 rad in the same 0.2 s."""
    from autarep_hw.faces.bench.stops import stop_travel
    travel = stop_travel()
    for name in ("completed", "velocity_limit (mid-step)"):
        held = np.abs(travel[name]["with_action_mrad"]).max()
        fallen = np.abs(travel[name]["outputs_off_unbraked_mrad"]).max()
        assert travel[name]["action"] == "hold" and held < 10.0 and fallen > 300.0, travel[name]
    collision = travel["collision (elbow)"]
    assert collision["action"] == "yield" and collision["with_action_mrad"][2] > 100.0


def test_an_estop_request_disables_at_once_and_latches() -> None:
    """What the dashboard's E-stop key will do: a StopFlag request "estop" from outside the
    loop (here from the period callback) ends the run in that period with the outputs off at
    once (no hold) and a latch that the next run respects."""
    from autarep_hw.loop import StopFlag
    config = default_config().override(duration_s=1.0)
    supervisor, flag = Supervisor(config.safety), StopFlag()

    def press(snapshot) -> None:
        if snapshot.k == 300:
            flag.request("estop", "E-stop pressed")
    result = run_experiment(config, on_period=press, supervisor=supervisor, stop_flag=flag)
    s = result.summary
    assert s["stop_reason"] == "estop" and s["stop_action"] == "disable"
    assert s["cycles"] == 301 and s["stop_travel_rad"] is None and result.exit_code == 3
    assert supervisor.latched is not None and supervisor.latched.reason == "estop"
    assert run_experiment(config, supervisor=supervisor).summary["stop_reason"] == "latched"
