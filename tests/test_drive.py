"""The simulated arm's DC-servo drive ([plant] drive = "dc_servo"): the speed envelope, the
stall torque, the gear's load-dependent loss, and the ideal drive it replaces."""

from __future__ import annotations

import numpy as np
import pytest

from autarep_hw.config import from_dict
from autarep_hw.errors import ConfigError
from autarep_hw.model import load_robot
from autarep_hw.sim_backend.plant import build_plant

ROLL = 4          # the wrist roll: no gravity on it at q = 0
LOSSLESS = {"coulomb_nm": 0.0, "viscous_nm_s": 0.0, "encoder_counts_per_rev": 0}


def plant(**overrides):
    return build_plant(load_robot("autarep"), {"drive": "dc_servo", **overrides}, [], "<test>")


def full_torque_on(arm, j: int, seconds: float, dt: float = 1e-3) -> list[float]:
    """Command +limit on joint j, gravity compensated on the others; speeds of j [rad/s]."""
    speeds = []
    for _ in range(round(seconds / dt)):
        tau = arm.nominal.gravity(arm.q)
        tau[j] = arm.torque_limit[j]
        arm.step(tau, dt)
        speeds.append(float(arm.v[j]))
    return speeds


def test_the_robot_file_gives_each_joint_its_drive() -> None:
    """No-load speed = the motor's / N; the armature is the rotor's inertia (1.4e-6 kg·m²,
    assumed) × N²; the encoder on the motor shaft counts 2048 per motor revolution, so 2048·N
    per joint revolution; no backlash given (0)."""
    robot = load_robot("autarep")
    drive = robot.drive
    ratio = np.array([150, 300, 200, 100, 60])
    np.testing.assert_allclose(drive.no_load_speed_rad_s, 942.0 / ratio)
    np.testing.assert_allclose(drive.gear_efficiency, 0.8)
    np.testing.assert_allclose(drive.gear_ratio, ratio)
    np.testing.assert_allclose(robot.pin_model.armature, 1.4e-6 * ratio**2)
    np.testing.assert_array_equal(drive.encoder_counts_per_rev, 2048 * ratio)
    np.testing.assert_array_equal(drive.backlash_rad, 0.0)


def test_no_load_speed_is_reached_and_not_exceeded_under_full_torque() -> None:
    start = [0.0, 0.0, 0.0, 0.0, -2.5]              # room to run: the roll's range is ±2.9
    arm = plant(**LOSSLESS, gear_efficiency=1.0, q0=start)
    v_nl = float(arm.params.no_load_speed_rad_s[ROLL])
    speeds = full_torque_on(arm, ROLL, 0.4)      # time constant M·v_nl/τ_max ≈ 0.1 s
    assert max(speeds) <= v_nl * (1 + 1e-3)
    assert speeds[-1] > 0.99 * v_nl
    ideal = build_plant(load_robot("autarep"), {**LOSSLESS, "q0": start, "drive": "ideal"}, [],
                        "<ideal>")
    assert max(full_torque_on(ideal, ROLL, 0.4)) > 2 * v_nl     # a torque source does not


def test_stall_torque_is_the_limit_and_half_speed_gives_half() -> None:
    arm = plant(**LOSSLESS, gear_efficiency=1.0)
    limit, v_nl = arm.torque_limit[ROLL], arm.params.no_load_speed_rad_s[ROLL]
    low, high = arm.envelope()
    assert high[ROLL] == limit and low[ROLL] == -limit                     # at rest
    arm.v[ROLL] = 0.5 * v_nl
    low, high = arm.envelope()
    assert high[ROLL] == pytest.approx(0.5 * limit)                       # motoring
    assert low[ROLL] == -limit                                            # braking: all of it
    tau = np.zeros(5)
    tau[ROLL] = 10 * limit
    arm.step(tau, 1e-4)                       # the envelope at the step's start speed
    assert arm.tau_applied[ROLL] == pytest.approx(0.5 * limit)


def test_the_gear_loss_is_friction_that_grows_with_the_load() -> None:
    """With η = 0.8 the true disturbance the model sees (d_true: the drive loss is in it, as
    friction is) is −0.2·|τ| against the motion, at a quarter and at half load alike."""
    losses = []
    for load in (0.25, 0.5):
        arm = plant(**LOSSLESS)
        arm.v[ROLL] = 0.1                     # moving, far below the no-load speed
        tau = arm.nominal.gravity(arm.q)
        tau[ROLL] = load * arm.torque_limit[ROLL]
        arm.step(tau, 1e-4)
        losses.append(-arm.d_true[ROLL])
    np.testing.assert_allclose(losses, 0.2 * np.array([0.25, 0.5]) * 1.0, rtol=0.02)


def test_energy_is_conserved_with_all_losses_off() -> None:
    """Unpowered, frictionless, η = 1: falling under gravity the arm keeps its energy until
    it meets a stop (as the ideal drive's test in test_sim_backend.py)."""
    arm = plant(**LOSSLESS, gear_efficiency=1.0, q0=[0.0, 0.05, 0.0, 0.0, 0.0])
    start, energies = arm.energy(), []
    while np.all(arm.q > arm.true.lower) and np.all(arm.q < arm.true.upper) \
            and len(energies) < 5000:
        energies.append(arm.energy())
        arm.step(np.zeros(5), 1e-3)
    assert len(energies) > 200 and np.abs(arm.v).max() > 3.0
    assert abs(energies[-1] - start) / abs(start) < 1e-3


def test_the_ideal_switch_and_bad_values() -> None:
    ideal = build_plant(load_robot("autarep"), {"drive": "ideal"}, [], "<t>")
    assert ideal.params.drive == "ideal" and ideal.params.no_load_speed_rad_s is None
    with pytest.raises(ConfigError, match="drive"):
        from_dict({"plant": {"drive": "hydraulic"}}, "<t>")
    with pytest.raises(ConfigError, match="gear_efficiency"):
        from_dict({"plant": {"drive": "dc_servo", "gear_efficiency": 1.2}}, "<t>")


def test_the_default_scenario_runs_on_the_dc_servo_arm_its_default() -> None:
    """The default arm has the DC-servo drive. Its amplifier reports the torque it gave
    (JointState.tau_applied), so the DO does not mistake the speed envelope for a disturbance
    (without that the 0.5 rad step ended in a false collision stop): SMC + momentum DO, max
    error 0.052 %, as on the ideal drive; the joints keep below their no-load speeds (the
    shoulder peaks at 0.93 ×), and the supervisor's default velocity limit is 1.5 × them."""
    from autarep_hw.config import default_config
    from autarep_hw.experiment import run_experiment, worst_error_pct
    config = default_config()
    assert build_plant(config.robot, config.doc["plant"], [], "<d>").params.drive == "dc_servo"
    result = run_experiment(config)
    assert result.summary["stop_reason"] == "completed"
    assert worst_error_pct(result.summary) < 0.1
    speeds = np.abs(result.log.column("qd")).max(axis=0)
    no_load = config.robot.drive.no_load_speed_rad_s
    assert no_load is not None and np.all(speeds < no_load)
    np.testing.assert_allclose(config.safety.velocity_limit, np.minimum(1.5 * no_load, 20.0))


def test_references_the_drives_cannot_follow_are_refused_before_the_arm_moves() -> None:
    """Too fast: a 0.5 rad sine at 0.8 Hz asks the shoulder for 2.51 rad/s, more than 0.75 of
    its drive's no-load speed 942/300 = 3.14 rad/s. Too strong: a 0.4 rad sine of the elbow at
    1.2 Hz is within that (3.02 of 4.71 rad/s), but lifting the forearm at that speed needs
    5.35 N·m of its drive (through the gear), where it gives 0.8 × 10 × (1 − 3.02/4.71)."""
    from autarep_hw.experiment import run_experiment
    fast = from_dict({"trajectory": {"type": "sine", "amplitude_rad": 0.5,
                                     "frequency_hz": 0.8}}, "<fast>")
    with pytest.raises(ConfigError, match=r"joint 'shoulder' would move at up to 2\.51 rad/s"):
        run_experiment(fast)
    strong = from_dict({"trajectory": {"type": "sine", "joints": ["elbow"],
                                       "amplitude_rad": 0.4, "frequency_hz": 1.2}}, "<strong>")
    with pytest.raises(ConfigError, match=r"joint 'elbow' would need 5\.35 N·m from its drive "
                                          r"at t = 0\.00 s \(3\.02 rad/s\), more than the 2\.88"):
        run_experiment(strong)


def test_backlash_is_a_dead_zone_on_reversal() -> None:
    """10 mrad of play on the roll: after the torque reverses nothing reaches the link until
    the rotor has crossed the gap (√(2·b·J/τ) = 22 ms here), and the motor-shaft encoder reads
    the rotor's side of the gap; without play the link feels the reversal at once."""
    def reversal(backlash: float) -> tuple[np.ndarray, float]:
        arm = plant(**LOSSLESS, drive="ideal", backlash_rad=[0, 0, 0, 0, backlash])
        accelerations = []
        for k in range(200):
            tau = arm.nominal.gravity(arm.q)
            tau[ROLL] = 0.2 if k < 100 else -0.2
            before = arm.v[ROLL]
            arm.step(tau, 1e-3)
            accelerations.append((arm.v[ROLL] - before) / 1e-3)
        return np.array(accelerations), float(arm.encoder_angle()[ROLL] - arm.q[ROLL])
    rigid, _ = reversal(0.0)
    play, shaft_minus_link = reversal(0.01)
    full = 0.2 / load_robot("autarep").mass_matrix(np.zeros(5))[ROLL, ROLL]
    assert np.all(np.abs(rigid[100:] + full) < 0.02 * full)          # at once
    dead = np.flatnonzero(np.abs(play[100:]) < 1e-9)
    assert 15 <= dead.size <= 30 and dead[0] == 0                    # ≈ 22 ms of nothing
    assert play[-1] == pytest.approx(rigid[-1], rel=0.02)            # then all of it again
    assert shaft_minus_link == pytest.approx(-0.005)                 # on the other flank
    with pytest.raises(ConfigError, match="backlash_rad"):
        from_dict({"plant": {"backlash_rad": -0.001}}, "<t>")


def test_the_robot_file_may_give_backlash_and_the_plant_takes_it(tmp_path) -> None:
    from autarep_hw.model import built_in_path
    text = built_in_path("autarep", ".toml").read_text()
    robot_file = tmp_path / "arm.toml"
    robot_file.write_text(text.replace('assumption = "roll stage and gripper 0.35 kg; gear 1:60"',
                                       'assumption = "roll"\nbacklash_rad = 0.004'))
    robot = load_robot(str(robot_file))
    np.testing.assert_allclose(robot.drive.backlash_rad, [0, 0, 0, 0, 0.004])
    arm = build_plant(robot, {}, [], "<t>")
    assert arm.params.backlash_rad is not None and arm.params.backlash_rad[ROLL] == 0.004
    assert build_plant(robot, {"backlash_rad": 0.0}, [], "<t>")._play is None


def test_the_gripper_closes_on_an_object_and_reports_the_set_force() -> None:
    """A 30 mm object, a 12 N grasp: the fingers stop at it (squeezing it by 12 N / 3 kN/m =
    4 mm), and the force from the motor current, in JointState, is within 10 % of the set one,
    as is the object's true push."""
    from autarep_hw.sim_backend.backend import SimBackend
    with SimBackend(plant={"gripper_object_width_m": 0.03}) as arm:
        arm.enable()
        first = arm.read()
        assert first.gripper_opening_m == pytest.approx(0.06)          # power-up: open
        arm.set_gripper(0.0, force_n=12.0)
        for _ in range(3000):
            arm.write(arm.plant.nominal.gravity(arm.plant.q))
        held = arm.read()
        assert held.gripper_opening_m == pytest.approx(0.026, abs=0.5e-3)
        assert held.gripper_force_n == pytest.approx(12.0, rel=0.1)
        assert arm.plant.gripper.contact_force() == pytest.approx(12.0, rel=0.1)
        arm.set_gripper(1.0)
        for _ in range(2000):
            arm.write(arm.plant.nominal.gravity(arm.plant.q))
        assert arm.read().gripper_opening_m == pytest.approx(0.06, abs=0.2e-3)
    with SimBackend() as empty:                                  # nothing between the fingers
        empty.enable()
        empty.set_gripper(0.0)
        for _ in range(2500):
            empty.write(empty.plant.nominal.gravity(empty.plant.q))
        assert empty.read().gripper_opening_m < 0.5e-3
    with pytest.raises(ConfigError, match="gripper_object_width_m"):
        from_dict({"plant": {"gripper_object_width_m": 0.07}}, "<t>")
    with pytest.raises(ConfigError, match="gripper_force_n"):
        from_dict({"plant": {"gripper_force_n": 45.0}}, "<t>")
