"""The live loop (autarep_hw/session.py) on the simulated arm in lock-step: states, bumpless
switches, E-stop, reset and re-planning, refusals, quit."""

from __future__ import annotations

import numpy as np
import pytest

from autarep_hw.backend import open_backend
from autarep_hw.config import default_config, from_dict
from autarep_hw.session import APPROACH_RAD, LatenessHistogram, LiveLoop


def live_loop(doc: dict | None = None) -> LiveLoop:
    config = from_dict(doc, "<test>") if doc is not None else default_config()
    return LiveLoop(open_backend("sim", **config.sim_options()), config, realtime=False)


def run(live: LiveLoop, periods: int) -> None:
    for _ in range(periods):
        live.step()


def test_start_hold_run_and_quit_leave_the_arm_disabled() -> None:
    live = live_loop()
    assert live.state == "DISABLED" and not live.backend.enabled
    live.apply("start_stop")
    assert live.state == "RUNNING" and live.backend.enabled
    run(live, 1500)
    assert np.max(np.abs(live.sample.q - 0.5)) < 2e-3          # the default 0.5 rad step
    live.apply("start_stop")
    held = live.sample.q.copy()
    assert live.state == "HOLD" and live.status()["reference"] == "hold"
    run(live, 500)
    np.testing.assert_allclose(live.q_d, held)                  # holds the measured pose
    live.apply("start_stop")
    assert live.state == "RUNNING"
    live.apply("quit")
    assert live.finished and not live.backend.enabled and live.state == "DISABLED"


# a sine on every joint, a constant load to estimate, an ideal encoder: the torque changes
# smoothly between periods (before the switch at most 0.6 % of the limit), so a switch's jump
# stands out
SMOOTH = {"plant": {"encoder_counts_per_rev": 0, "mass_scale": 1.1},
          "disturbance": [{"type": "step", "amplitude_nm": [1.0, 2.0, 1.0, 0.4, 0.1]}],
          "trajectory": {"type": "sine", "amplitude_rad": 0.2, "frequency_hz": 0.5}}


@pytest.mark.parametrize(("command", "differs"), [
    (("controller", "pbc"), False), (("controller", "ctc"), False),
    (("controller", "pid"), True), (("observer", "ndob"), True), (("observer", "none"), True),
    (("observer", "paper"), True), (("reference", "hold"), True),
    (("reference", "quintic"), True)])
def test_switches_are_bumpless(command: tuple[str, str], differs: bool) -> None:
    """A switch between two periods: the torque the arm gets changes by less than 3 % of its
    limit per period, where the new law asked at once for 4–14 % of it more (the offset it
    carries over, decaying): PID's, a new observer's (d̂ starts from 0, or drops out), a new
    reference's (from the measured pose). SMC, PBC and CTC agree closely on this motion."""
    live = live_loop(SMOOTH)
    live.apply("start_stop")
    run(live, 2500)
    limit = live.config.safety.torque_limit
    live.apply(*command)
    jumps = []
    for _ in range(20):
        tau = live.tau.copy()
        live.step()
        jumps.append(float(np.max(np.abs(live.tau - tau) / limit)))
        if len(jumps) == 1:
            law = live.law
            assert law is not None and law.offset is not None
            carried = float(np.max(np.abs(law.offset) / limit))
    assert live.state == "RUNNING" and live.status()[command[0]] == command[1]
    assert max(jumps) < 0.03, (command, jumps)
    assert (carried > 2 * max(jumps) and carried > 0.03) == differs, (command, carried)


def test_estop_disables_at_once_and_latches_until_reset_then_replans() -> None:
    live = live_loop()
    live.apply("start_stop")
    run(live, 800)
    live.apply("estop")
    assert not live.backend.enabled and live.state == "E-STOP"   # before the next period
    assert live.status()["reason"] == "estop"
    live.apply("start_stop")
    assert live.state == "E-STOP" and not live.backend.enabled
    live.apply("reset")
    assert live.state == "DISABLED" and live.supervisor.latched is None
    live.apply("reference", "quintic")
    live.apply("start_stop")
    assert live.state == "RUNNING" and live.reference is not None
    np.testing.assert_array_equal(live.reference.trajectory.q_start, live.sample.q)
    live.step()
    np.testing.assert_allclose(live.q_d, live.sample.q, atol=1e-12)   # no stale set-point


def test_a_safety_stop_is_a_latched_fault_with_its_reason() -> None:
    live = live_loop({"trajectory": {"type": "sine", "amplitude_rad": 0.3,
                                     "frequency_hz": 0.5},
                      "safety": {"tracking_error_limit_rad": 0.01},
                      "controller": {"type": "pid"}, "observer": {"type": "none"}})
    live.apply("start_stop")
    run(live, 3000)
    assert live.state == "FAULT" and live.status()["reason"] == "tracking_error"
    assert not live.backend.enabled
    live.apply("start_stop")
    assert live.state == "FAULT"
    live.apply("reset")
    assert live.state == "DISABLED"


def test_references_beyond_the_soft_limits_are_refused_and_the_arm_keeps_running() -> None:
    live = live_loop({"trajectory": {"type": "quintic", "amplitude_rad": 1.0, "move_s": 2.0}})
    live.apply("start_stop")
    run(live, 2500)                                     # at 1.0 rad on every joint
    live.apply("reference", "quintic")                  # another 1.0: the shoulder's upper
    live.drain()                                        # limit is 1.45
    live.apply("reference", "quintic")
    events = live.drain()[1]
    assert any("refused" in e and "shoulder" in e for e in events), events
    assert live.state == "RUNNING" and live.backend.enabled
    for _ in range(20):                                 # jog the shoulder up to its limit
        live.apply("jog", 1, +1)
        run(live, 600)
    upper = live.robot.upper[1] - live.config.safety.margin_rad - APPROACH_RAD
    assert live.state == "RUNNING"
    # the target stops at the limit; the arm settles on it (within a few encoder counts of
    # 10 µrad: 9 µrad over it on the DC-servo arm)
    assert abs(live.q_d[1] - upper) < 1e-9 and live.sample.q[1] < upper + 1e-4


def test_jog_home_gripper_and_disturbance() -> None:
    live = live_loop()
    live.apply("jog", 0, +1)
    assert "start the arm first" in live.drain()[1][-1]
    live.apply("start_stop")
    run(live, 1000)
    live.apply("jog", 2, -1)
    run(live, 800)
    assert abs(live.q_d[2] - 0.45) < 1e-9 and live.status()["reference"] == "jog"
    live.apply("home")
    run(live, 4000)
    assert np.max(np.abs(live.sample.q)) < 2e-3
    assert live.status()["gripper_open"] and live.status()["gripper_opening_m"] == 0.06
    live.apply("gripper")                               # close: on nothing, to 0 in ~1.5 s
    run(live, 2000)
    status = live.status()
    assert not status["gripper_open"] and live.backend.plant.gripper.target_m == 0.0
    assert status["gripper_opening_m"] < 1e-3 and status["gripper_force_n"] is not None
    live.apply("disturbance")
    assert not live.backend.plant.inject and not live.status()["disturbance_on"]


def test_telemetry_rows_and_lateness_histogram() -> None:
    live = live_loop()
    live.apply("start_stop")
    run(live, 100)
    rows, events = live.drain()
    assert len(rows) == 10 and len(rows[0]) == 1 + 5 * 5 and events
    assert live.drain() == ([], [])
    histogram = LatenessHistogram()
    for us in [1.0] * 98 + [50.0, 30_000.0]:
        histogram.add(us)
    assert histogram.percentile(50) == 2.0 and histogram.percentile(99) == 51.0
    assert histogram.percentile(100) == 20_001.0


def test_a_waypoints_file_is_the_dashboards_waypoints_reference() -> None:
    """examples/waypoints.toml in the live loop: the file's path is one more reference, the
    one the session starts on; at waypoint 2's arrival (3.3 s) the tool is where that waypoint
    puts it; a reference the session does not have is an event, not an error."""
    from pathlib import Path

    from autarep_hw import kinematics
    from autarep_hw.config import load_config
    config = load_config(Path(__file__).parents[1] / "autarep_hw" / "examples" / "waypoints.toml")
    live = LiveLoop(open_backend("sim", **config.sim_options()), config, realtime=False)
    assert live.describe()["references"][-1] == "waypoints" and live.reference_kind == "waypoints"
    live.apply("start_stop")
    for _ in range(3300):
        live.step()
    status = live.status()
    assert status["state"] == "RUNNING" and status["reference"] == "waypoints"
    tool = kinematics.tool_pose(config.robot, np.array(status["q"])).position
    assert tool == pytest.approx([0.30, -0.15, 0.08], abs=1e-3)
    live.apply("reference", "bogus")
    assert "reference: no 'bogus' here" in live.drain()[1][-1]
    assert "waypoints" not in LiveLoop(open_backend("sim"), default_config(),
                                       realtime=False).describe()["references"]
