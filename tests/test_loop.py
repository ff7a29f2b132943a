"""The loop and run_experiment (autarep_hw/loop.py, experiment.py): the compensation's sign, the
observers' benefit, saturation, real-time skipping and stalls, a fault mid-run, sample
intervals."""

import json
import time
from pathlib import Path

import numpy as np
import pytest

from autarep_hw import load_robot, open_backend, run_experiment
from autarep_hw.config import default_config
from autarep_hw.experiment import worst_error_pct
from autarep_hw.loop import PeriodClock, Snapshot
from autarep_hw.safety import SafetyStop
from tests.scenarios import IDEAL_PLANT, experiment


def test_compensation_cancels_the_disturbance_with_the_right_sign() -> None:
    robot = load_robot("autarep")
    d = np.array([0.5, 2.0, 1.0, 0.3, 0.1])
    cfg = experiment("pbc", "momentum", plant=IDEAL_PLANT | {"mass_scale": 1.0},
                     trajectory={"type": "step", "amplitude_rad": 0.0},
                     disturbance=[{"type": "step", "amplitude_nm": d.tolist()}], duration=1.0)
    log = run_experiment(cfg).log
    q, tau = log.column("q")[-1], log.column("tau")[-1]
    np.testing.assert_allclose(log.column("d_hat")[-1], d, atol=1e-3)
    # at rest the applied torque is g(q) − d: the observer's estimate is subtracted
    np.testing.assert_allclose(tau, robot.gravity(q) - d, atol=2e-3)
    np.testing.assert_allclose(q, 0.0, atol=1e-4)


def test_disturbance_observer_improves_tracking_under_disturbance() -> None:
    base = default_config().override(duration_s=3.0)
    for controller in ("smc", "pbc"):
        without = worst_error_pct(run_experiment(base.override(controller=controller,
                                                               observer="none")).summary)
        for observer in ("paper", "ndob", "momentum"):
            cfg = base.override(controller=controller, observer=observer)
            with_do = worst_error_pct(run_experiment(cfg).summary)
            assert with_do * 2 < without, (controller, observer, with_do, without)


def test_saturation_is_handled_and_observer_sees_applied_torque() -> None:
    cfg = experiment("ctc", "momentum", trajectory={"type": "step", "amplitude_rad": 0.8},
                     duration=1.5, plant={"mass_scale": 1.0})
    result = run_experiment(cfg)
    tau = result.log.column("tau")
    limit = load_robot("autarep").torque_limit
    assert np.all(np.abs(tau) <= limit + 1e-12)
    assert np.any(np.isclose(np.abs(tau), limit))             # it did saturate
    err = result.log.column("d_hat") - result.log.column("d_true")
    saturated = np.isclose(np.abs(tau[:, 1]), limit[1])
    # while the shoulder is saturated the estimate still follows the true disturbance
    assert np.abs(err[saturated, 1]).mean() < 0.5
    assert result.summary["stop_reason"] == "completed"


@pytest.mark.timing
def test_realtime_mode_skips_late_periods_and_counts_them() -> None:
    cfg = experiment("pbc", duration=0.6, extra={"loop": {"duration_s": 0.6, "rate_hz": 500.0,
                                                          "realtime": True}})
    slept = []

    def stall(snapshot: Snapshot) -> None:
        if snapshot.k == 100 and not slept:
            slept.append(True)
            time.sleep(0.02)           # ten periods' slots pass once
    start = time.perf_counter()
    result = run_experiment(cfg, on_period=stall)
    wall = time.perf_counter() - start
    s = result.summary
    assert s["stop_reason"] == "completed"
    # skipped, not replayed: every slot is either run or counted as skipped, and the run ends
    # on time instead of 20 ms late
    assert s["skipped_periods"] >= 9 and s["cycles"] + s["skipped_periods"] == 300
    assert s["longest_stall_ms"] >= 18.0
    assert 0.55 < wall < 1.5                                      # real time, not as fast
    assert s["overruns"] >= 1
    assert s["period_jitter_p50_us"] < 1000                      # loose: a shared machine
    assert 0.5 < s["real_time_factor"] < 1.2


def test_a_stall_across_the_end_of_the_run_counts_only_the_runs_slots() -> None:
    """Slot 3 of a 5-period run found 5.5 periods late: slots 3 and 4 are skipped, and the
    clock says the run is over (slot 5), not that 5 slots passed (seen on CI: cycles + skipped
    = 1501 of a 1500-period run)."""
    clock = PeriodClock(0.001, max_stall_s=1.0)
    clock.start -= 0.0085                          # slot 3 was due 5.5 ms ago
    assert clock.wait(3, end=5) == 5
    assert clock.skipped == 2 and clock.overruns == 1
    clock = PeriodClock(0.001, max_stall_s=1.0)
    clock.start -= 0.0085
    assert clock.wait(3) == 8 and clock.skipped == 5       # a run without an end: all counted


@pytest.mark.timing
def test_a_stall_longer_than_the_bound_is_a_named_stop(tmp_path) -> None:
    cfg = experiment("pbc", duration=1.0, extra={"loop": {"duration_s": 1.0, "realtime": True},
                                                 "safety": {"max_stall_s": 0.03}})

    def stall(snapshot: Snapshot) -> None:
        if snapshot.k == 200:
            time.sleep(0.06)
    result = run_experiment(cfg, on_period=stall, out_dir=tmp_path)
    assert result.summary["stop_reason"] == "overrun" and result.exit_code == 3
    assert "max_stall_s = 30 ms" in result.summary["message"]
    rows = (tmp_path / "log.csv").read_text().splitlines()
    # the stall was in slot 200; a loaded machine may have skipped a few slots before it
    s = result.summary
    assert len(rows) == 1 + s["cycles"] and 200 <= s["cycles"] + s["skipped_periods"] <= 202


def test_fault_mid_run_stops_safely_and_keeps_the_log(tmp_path) -> None:
    cfg = experiment("pbc", duration=2.0)
    arm = open_backend("sim", **cfg.sim_options())

    def fail(snapshot: Snapshot) -> None:
        if snapshot.k == 700:
            arm.plant.q[1] = float("nan")                 # the shoulder encoder breaks
    result = run_experiment(cfg, arm, out_dir=tmp_path, on_period=fail)
    assert result.summary["stop_reason"] == "nonfinite"
    assert result.exit_code == 3 and not arm.enabled
    lines = (tmp_path / "log.csv").read_text().splitlines()
    # the sample taken at the end of period 700 was still good; 701 carries the NaN
    assert len(lines) == 1 + 702 == 1 + result.summary["cycles"]
    header, last = lines[0].split(","), lines[-1].split(",")
    assert all(v != "nan" for name, v in zip(header, last, strict=True) if name.startswith("q"))
    arm.close()


def test_sample_intervals_are_snapped_zeroed_or_refused() -> None:
    from autarep_hw.loop import sample_interval
    assert sample_interval(0.001 + 3e-16, 0.001, 0.05) == 0.001       # rounding of summed doubles
    assert sample_interval(0.0013, 0.001, 0.05) == 0.0013             # measured, as it was
    assert sample_interval(0.0, 0.001, 0.05) == 0.0                   # the same sample again
    with pytest.raises(SafetyStop, match=r"80\.0 ms between two samples") as stop:
        sample_interval(0.08, 0.001, 0.05)
    assert stop.value.reason == "overrun"
    with pytest.raises(SafetyStop) as stop:
        sample_interval(-0.002, 0.001, 0.05)
    assert stop.value.reason == "nonfinite"


def pick_and_place(with_block: bool = True):
    """examples/pick_and_place.toml (grasp at waypoint 2, let go at 5), with its block or with
    nothing to pick up."""
    import tomllib
    from pathlib import Path

    from autarep_hw.config import from_dict
    path = Path(__file__).parents[1] / "autarep_hw" / "examples" / "pick_and_place.toml"
    doc = tomllib.loads(path.read_text())
    if not with_block:
        del doc["plant"]["object"]
    return from_dict(doc, str(path))


def test_the_path_waits_for_the_grasp_and_the_release_then_goes_on() -> None:
    """The gripper in the sequence (autarep_hw.sequence): at waypoint 2 the fingers close on
    the 30 mm block until they squeeze it with 0.9 × 8 N, at 5 they open; the path waits for
    each (waypoint_waits_s grows there and only there), every later waypoint is reached that
    much later, and the tool's error at each, taken at the real arrivals, stays below 1 mm."""
    result = run_experiment(pick_and_place())
    summary = result.summary
    assert summary["stop_reason"] == "completed", summary["message"]
    waits = summary["waypoint_waits_s"]
    assert waits[0] == waits[1] == 0.0                 # nothing to wait for before the grasp
    assert 0.05 < waits[2] < 3.0 and waits[2] == waits[3] == waits[4]   # the grasp's wait
    assert waits[5] > waits[4] and waits[6] == waits[5]                 # the release's
    assert all(e < 1.0 for e in summary["tool_error_mm"]["at_waypoints"])
    # the reference held still while the gripper closed: no motion between its command and
    # the wait's end
    t, q_d = result.log.column("t"), result.log.column("q_d")
    arrival = float(pick_and_place().trajectory.arrivals()[1])
    held = (t >= arrival) & (t <= arrival + waits[2])
    assert np.ptp(q_d[held], axis=0).max() < 1e-9


def test_a_grasp_with_nothing_to_grasp_is_the_named_stop_gripper() -> None:
    config = pick_and_place(with_block=False)
    summary = run_experiment(config).summary
    assert summary["stop_reason"] == "gripper"
    assert summary["message"].startswith("waypoint 2: the gripper was not closed on the object")
    assert "nothing between them?" in summary["message"]
    arrival = float(config.trajectory.arrivals()[1])
    stopped_s = summary["cycles"] / config.rate_hz
    assert arrival + 3.0 <= stopped_s < arrival + 3.1     # gripper_timeout_s = 3


def test_an_object_the_fingers_never_reach_is_said_at_the_end(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Issue 42: a block placed where the path's grasp is not (0.4 m from it): the fingers
    close on nothing — the gripper stop at waypoint 2 — and the run's last lines say the block
    was never grasped; summary.json's ``objects`` has no hold for it."""
    import tomllib

    import tomli_w

    from autarep_hw.faces.cli import main
    path = Path(__file__).parents[1] / "autarep_hw" / "examples" / "pick_and_place.toml"
    doc = tomllib.loads(path.read_text())
    doc["plant"]["object"][0]["position_m"] = [0.30, 0.25, 0.08]
    config = tmp_path / "elsewhere.toml"
    config.write_text(tomli_w.dumps(doc))
    assert main(["sim", "--config", str(config), "--out", str(tmp_path / "out")]) == 3
    printed = capsys.readouterr().out
    assert ("object 1 (at [0.3, 0.25, 0.08] m, [[plant.object]] #1) was never grasped: the "
            "fingers never closed on it with the tool point within 10 mm of its grasp point"
            in printed)
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["stop_reason"] == "gripper" and summary["objects"][0]["held_s"] == []


def test_the_arm_carries_the_block_and_sets_it_down_where_the_path_does() -> None:
    """[[plant.object]] (sim_backend/scene.py): grasped, the block's mass is the simulated arm's
    own — the plant's model gains it, the laws' model is untouched, and the true disturbance on
    the shoulder steps by about m·g·r at the pick spot (0.5 kg at 0.335 m: 1.65 N·m) —;
    released at waypoint 5 it lies where the tool point was, 0.3 m from where it lay."""
    config = pick_and_place()
    arm = open_backend("sim", **config.sim_options())
    result = run_experiment(config, arm)
    assert result.summary["stop_reason"] == "completed"
    scene = arm.plant.scene
    assert scene is not None and scene.held is None
    assert scene.positions[0] == pytest.approx([0.30, 0.15, 0.08], abs=1e-3)
    (block,) = result.summary["objects"]              # summary.json says the same
    assert block["start_m"] == [0.30, -0.15, 0.08]
    assert block["position_m"] == pytest.approx(scene.positions[0].tolist(), abs=1e-6)
    (grasped_s, released_s), = block["held_s"]
    assert 0.0 < grasped_s < released_s < config.duration_s
    assert scene.model.inertias[scene.joint].mass == pytest.approx(scene.body.mass)
    laws_body = config.control_robot.pin_model.inertias[scene.joint].mass
    assert laws_body == pytest.approx(scene.body.mass / 1.10)        # mass_scale 1.10, no block
    t, d_true = result.log.column("t"), result.log.column("d_true")
    waits = result.summary["waypoint_waits_s"]
    grasped = float(config.trajectory.arrivals()[1]) + waits[2]
    before = d_true[(t > grasped - waits[2]) & (t < grasped - waits[2] + 0.1), 1].mean()
    after = d_true[(t > grasped + 0.05) & (t < grasped + 0.15), 1].mean()
    assert after - before == pytest.approx(-0.5 * 9.81 * 0.335, rel=0.15)
