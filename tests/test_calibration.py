"""The calibration routines against simulated arms whose truth they never read (only this test
reads ``backend.plant``), over the serial emulator on a pty, and their aborts."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from autarep_hw.backend import open_backend
from autarep_hw.calibration.driver import CalibrationAbort
from autarep_hw.calibration.routine import calibrate
from autarep_hw.calibration_file import load_calibration
from autarep_hw.config import from_dict
from autarep_hw.loop import StopFlag
from autarep_hw.sim_backend import emulate_cli

JOINTS = ["waist", "shoulder", "elbow", "wrist_pitch", "wrist_roll"]
# two arms unlike the model's defaults: large offsets, reversed encoders, other friction and
# link masses; the second is the kind of held-out arm. Both on the default DC-servo
# drive, whose gear loses 20 % (η = 0.8, the robot file's, which the routine takes into account)
ARMS = {
    "offsets+reversed": {"encoder_offset_rad": [0.3, -0.2, 0.1, 0.5, -1.0],
                         "direction": [1, -1, 1, -1, 1], "mass_scale": 1.1},
    "held-out": {"encoder_offset_rad": [2.0, 1.2, -0.7, -2.5, 0.05],
                 "direction": [-1, 1, -1, -1, -1], "mass_scale": 1.2, "seed": 3,
                 "coulomb_nm": [0.8, 1.5, 0.9, 0.35, 0.1],
                 "viscous_nm_s": [0.5, 1.0, 0.7, 0.2, 0.05]},
}


def check_against_truth(result, plant) -> None:
    truth = plant.params
    for j, name in enumerate(JOINTS):
        h, f = result.homing[j], result.friction[j]
        assert result.direction[j].direction == h.direction == truth.direction[j], name
        assert abs(h.encoder_offset_rad - truth.encoder_offset_rad[j]) < 2e-3, name
        assert abs(h.span_error) < 0.01 and not h.scale_suspect, name
        assert abs(f.coulomb_nm / truth.coulomb_nm[j] - 1) < 0.10, (name, f)
        assert abs(f.viscous_nm_s / truth.viscous_nm_s[j] - 1) < 0.15, (name, f)


@pytest.mark.parametrize("arm", ARMS)
def test_every_step_on_simulated_arms_finds_the_truth(arm: str) -> None:
    config = from_dict({"plant": ARMS[arm]}, f"<{arm}>")
    with open_backend("sim", **config.sim_options()) as backend:
        result = calibrate(backend, config.robot)
        assert not backend.enabled                     # outputs off at the end
        check_against_truth(result, backend.plant)
    cal = result.calibration()
    np.testing.assert_allclose(cal.encoder_offset_rad, ARMS[arm]["encoder_offset_rad"],
                               atol=2e-3)
    assert set(result.timing) == {"direction", "homing", "friction"}


def test_friction_is_the_links_only_with_the_gears_loss_taken_out() -> None:
    """The held-out arm through a lossless gear (drive "ideal") while the robot file says
    η = 0.8: the routine takes out a loss that is not there, and its Coulomb falls short where
    gravity loads the gear (elbow: a third of the truth) — the friction step is as good as the
    robot file's efficiency; the offsets do not depend on it."""
    config = from_dict({"plant": {**ARMS["held-out"], "drive": "ideal"}}, "<lossless gear>")
    with open_backend("sim", **config.sim_options()) as backend:
        result = calibrate(backend, config.robot)
        truth = backend.plant.params
    for j in range(5):
        assert abs(result.homing[j].encoder_offset_rad - truth.encoder_offset_rad[j]) < 2e-3
    assert result.friction[2].coulomb_nm < 0.5 * truth.coulomb_nm[2]


def test_the_cli_writes_a_file_that_makes_the_arm_track(tmp_path: Path) -> None:
    """`autarep calibrate` on the held-out arm, then `autarep run --calibration` on it: the
    reference is planned and tracked in joint angles (without the file the raw angles put
    the shoulder outside its limits before the arm moves)."""
    arm = tmp_path / "arm.toml"
    arm.write_text("[plant]\n" + "\n".join(f"{k} = {v!r}" for k, v in ARMS["held-out"].items()))
    out = tmp_path / "cal.toml"
    cli = [sys.executable, "-m", "autarep_hw.faces.cli"]
    done = subprocess.run([*cli, "calibrate", "--backend", "sim", "--config", str(arm),
                           "--out", str(out)], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert "wrote" in done.stdout and "Coulomb" in done.stdout and "not homed" not in done.stdout
    cal = load_calibration(out, JOINTS)
    assert cal.coulomb_nm is not None and cal.friction_samples is not None
    np.testing.assert_allclose(cal.coulomb_nm, ARMS["held-out"]["coulomb_nm"], rtol=0.1)
    run = [*cli, "run", "--backend", "sim", "--config", str(arm), "--duration", "2"]
    assert subprocess.run(run, capture_output=True, text=True, timeout=120).returncode == 2
    tracked = subprocess.run([*run, "--calibration", str(out)], capture_output=True, text=True,
                             timeout=120)
    assert tracked.returncode == 0 and "completed" in tracked.stdout, tracked.stderr


def test_one_joint_over_the_serial_emulator(tmp_path: Path) -> None:
    """The same routine through the real serial driver to the emulated board in lock-step: one
    joint (the others held), all three steps (~30 s of the arm's time, a few of the machine's).
    Real time is not the subject here; the fault test below runs it on the board's clock."""
    arm = tmp_path / "arm.toml"
    arm.write_text("[plant]\n" + "\n".join(f"{k} = {v!r}" for k, v in ARMS["held-out"].items()))
    config = from_dict({"plant": ARMS["held-out"]}, str(arm))
    emulator, port = emulate_cli.start_on_pty(arm, ["--lockstep"])
    try:
        with open_backend(f"serial:{port}", rate_hz=config.rate_hz, robot=config.robot) \
                as backend:
            assert backend.lockstep
            result = calibrate(backend, config.robot, joints=["wrist_roll"])
            assert not backend.enabled
    finally:
        emulator.kill()
        emulator.wait()
    j = 4
    assert result.homing[j].direction == -1 and list(result.homing) == [j]
    assert abs(result.homing[j].encoder_offset_rad - 0.05) < 2e-3
    assert abs(result.friction[j].coulomb_nm / 0.1 - 1) < 0.10
    assert abs(result.friction[j].viscous_nm_s / 0.05 - 1) < 0.15
    assert [result.direction[k].direction for k in range(5)] == [-1, 1, -1, -1, -1]


@pytest.mark.timing
def test_a_fault_mid_homing_disables_and_writes_nothing(tmp_path: Path) -> None:
    arm = tmp_path / "arm.toml"
    arm.write_text("[plant]\nencoder_offset_rad = 0.2\n")
    emulator, port = emulate_cli.start_on_pty(arm, ["--fault-after", "3"])
    out = tmp_path / "cal.toml"
    try:
        # a 200 ms reply timeout: a stall of this shared machine is not the link lost (three
        # 10 ms timeouts ended it as link_lost once under the full suite)
        done = subprocess.run([sys.executable, "-m", "autarep_hw.faces.cli", "calibrate",
                               "--backend", f"serial:{port}", "--config", str(arm),
                               "--joints", "waist", "--out", str(out),
                               "--reply-timeout-ms", "200"],
                              capture_output=True, text=True, timeout=120)
    finally:
        emulator.kill()
        emulator.wait()
    assert done.returncode == 3, done.stdout + done.stderr
    assert "device_fault" in done.stderr and "outputs are off" in done.stderr
    assert not out.exists()


def test_a_stop_request_aborts_with_the_outputs_off() -> None:
    """What Ctrl-C does inside: the stop flag, checked every period."""
    config = from_dict({"plant": ARMS["offsets+reversed"]}, "<t>")
    flag = StopFlag()

    def stop_in_homing(step: str, joint: str, fraction: float) -> None:
        if step == "homing":
            flag.request("interrupted", "interrupted by the user (Ctrl-C)")
    with open_backend("sim", **config.sim_options()) as backend:
        with pytest.raises(CalibrationAbort) as abort:
            calibrate(backend, config.robot, progress=stop_in_homing, stop=flag)
        assert abort.value.reason == "interrupted" and not backend.enabled


def test_ctrl_c_is_exit_130_and_no_file(tmp_path: Path) -> None:
    out = tmp_path / "cal.toml"
    child = subprocess.Popen([sys.executable, "-m", "autarep_hw.faces.cli", "calibrate",
                              "--backend", "serial", "--emulate", "--out", str(out)],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    time.sleep(3.0)                       # started, in the direction or homing step
    child.send_signal(signal.SIGINT)
    _, stderr = child.communicate(timeout=60)
    assert child.returncode == 130, stderr
    assert "interrupted" in stderr and not out.exists()


@pytest.mark.parametrize(("args", "message"), [
    (["--steps", "homing,wobble"], "unknown step(s) wobble"),
    (["--joints", "knee"], "unknown joint(s) knee"),
    (["--steps", "friction"], "need the direction step first"),
    (["--emulate"], "--emulate needs --backend serial"),
])
def test_bad_calibrate_arguments_are_one_line_and_exit_2(tmp_path: Path, args, message) -> None:
    done = subprocess.run([sys.executable, "-m", "autarep_hw.faces.cli", "calibrate",
                           "--backend", "sim", "--out", str(tmp_path / "c.toml"), *args],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 2 and message in done.stderr, done.stderr
    assert done.stderr.count("\n") == 1 and not (tmp_path / "c.toml").exists()


ARM_115 = {"mass_scale": 1.15, "encoder_offset_rad": [0.3, -0.2, 0.1, 0.5, -1.0],
           "direction": [1, -1, 1, -1, 1]}
SINE_NO_DO = """
[controller]
type = "smc"
{extra}
[observer]
type = "none"
[trajectory]
type = "sine"
amplitude_rad = 0.3
frequency_hz = 0.5
[plant]
mass_scale = 1.15
encoder_offset_rad = [0.3, -0.2, 0.1, 0.5, -1.0]
direction = [1, -1, 1, -1, 1]
"""


def test_identification_on_a_heavier_arm(tmp_path: Path) -> None:
    """Link masses ×1.15 on the DC-servo arm: the identified model predicts the held-out
    motion's torques at least 3× better than the nominal (measured: ~102×; 4.3× before the
    gear's loss was taken out of the measured torques), its file loads with the dynamics of
    the estimate, and SMC without a DO on it with the friction feed-forward tracks at least
    2× better than on the nominal model without (measured: 0.181 % against 0.707 %)."""
    config = from_dict({"plant": ARM_115}, "<heavier>")
    with open_backend("sim", **config.sim_options()) as backend:
        result = calibrate(backend, config.robot,
                           steps=("direction", "homing", "friction", "dynamics"))
    dyn = result.dynamics
    assert dyn is not None and dyn.rank < dyn.columns
    assert np.sqrt(np.mean(dyn.validation_rms_nm ** 2)) \
        <= np.sqrt(np.mean(dyn.nominal_rms_nm ** 2)) / 3, dyn
    from autarep_hw.calibration.dynamics import PER_LINK, _regressor, write_robot_file
    from autarep_hw.model import load_robot
    robot_file = tmp_path / "cal.robot.toml"
    write_robot_file(robot_file, dyn, config.robot, "identified in a test")
    identified = load_robot(robot_file)
    data = config.robot.pin_model.createData()
    rng = np.random.default_rng(0)
    n = config.robot.nq
    for _ in range(5):
        q, qd, qdd = rng.normal(size=(3, n))
        estimate = _regressor(config.robot, data, q, qd, qdd)[:, :PER_LINK * n + n] \
            @ dyn.theta[:PER_LINK * n + n]
        np.testing.assert_allclose(identified.inverse_dynamics(q, qd, qdd), estimate,
                                   atol=1e-6)
    np.testing.assert_allclose(identified.drive.coulomb_nm, dyn.theta[-2 * n:-n], atol=1e-6)
    cal_file = tmp_path / "cal.toml"
    from autarep_hw.calibration_file import write_calibration
    write_calibration(cal_file, result.calibration(), JOINTS, "autarep", "sim", robot_file.name)
    assert load_calibration(cal_file, JOINTS).identified_robot == robot_file
    errors = {}
    for name, extra in [("nominal", ""),
                        ("identified+ff", f'model = "{robot_file}"\nfriction_feedforward = true')]:
        experiment = tmp_path / f"{name}.toml"
        experiment.write_text(SINE_NO_DO.format(extra=extra))
        done = subprocess.run([sys.executable, "-m", "autarep_hw.faces.cli", "run", "--backend",
                               "sim", "--config", str(experiment), "--calibration",
                               str(cal_file), "--out", str(tmp_path / name)],
                              capture_output=True, text=True, timeout=120)
        assert done.returncode == 0, done.stderr
        import json
        summary = json.loads((tmp_path / name / "summary.json").read_text())
        errors[name] = max(summary["max_error_pct"])
    print(errors)
    assert errors["identified+ff"] * 2 <= errors["nominal"], errors


@pytest.mark.filterwarnings("ignore::autarep_hw.errors.RobotFileWarning")   # Puma's links
@pytest.mark.parametrize(("controller", "message"), [
    ({"model": "tests/data/puma560.toml"}, "key 'model'"),      # six joints, the arm has five
    ({"friction_feedforward": "yes"}, "friction_feedforward"),
])
def test_controller_model_and_feedforward_are_checked(controller, message) -> None:
    from autarep_hw.errors import ConfigError
    root = Path(__file__).parents[1]
    table = {k: (str(root / v) if k == "model" else v) for k, v in controller.items()}
    with pytest.raises(ConfigError, match=message):
        from_dict({"controller": table}, "<t>")


def test_friction_feedforward_leaves_the_observer_less_and_never_doubles() -> None:
    """The moving-reference example (momentum DO): the feed-forward takes friction off what
    the observer must estimate (its d̂ RMS drops on every joint) and the tracking is no
    worse — the observer is given the law's torque without the feed-forward, so the two do
    not cancel the friction twice (before that fix the error grew 0.094 → 0.817 %)."""
    from autarep_hw.config import load_config
    from autarep_hw.experiment import run_experiment, worst_error_pct
    config = load_config(Path(__file__).parents[1] / "autarep_hw" / "examples"
                         / "sine_realtime.toml")
    out = {}
    for ff in (False, True):
        doc = {**config.doc, "controller": {**config.doc.get("controller", {}),
                                            "friction_feedforward": ff}}
        result = run_experiment(from_dict(doc, config.source))
        t, d_hat = result.log.column("t"), result.log.column("d_hat")
        out[ff] = (worst_error_pct(result.summary),
                   np.sqrt(np.mean(d_hat[t >= 1.0] ** 2, axis=0)))
    assert out[True][0] <= out[False][0], out
    assert np.all(out[True][1] < out[False][1]), out
