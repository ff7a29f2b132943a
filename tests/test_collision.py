"""The collision residual (autarep_hw.collision) and step "collision" of the calibration
(calibration/collision.py): a 0.3 τmax pulse is caught within 20 ms with the bound the step
writes, and the examples do not stop for a collision that is not there (docs/safety.md)."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from autarep_hw.calibration.collision import FLOOR_FRAC, measuring_only
from autarep_hw.calibration_file import load_calibration
from autarep_hw.collision import TRACKING_BAND_RAD, TRANSIENT_HOLD_S, CollisionResidual
from autarep_hw.config import default_config
from autarep_hw.errors import ConfigError
from autarep_hw.experiment import run_experiment
from autarep_hw.faces.bench import collision as cf
from autarep_hw.model import load_robot


def test_the_residual_is_the_change_of_an_unknown_torque_not_the_torque() -> None:
    """At rest with no disturbance r stays ≈ 0; an external step shows at about 0.67 of its
    size 8 ms after its onset and is gone again into the baseline 0.1 s later."""
    robot = load_robot("autarep")
    residual = CollisionResidual(robot, 0.001)
    q, qd = np.zeros(5), np.zeros(5)
    terms = robot.terms(q, qd)
    residual.reset(terms)
    gravity = terms.gravity                       # the drives hold the arm: τ = g
    for _ in range(200):
        r = residual.update(terms, gravity, 0.001)
    assert np.abs(r).max() < 1e-9 and residual.armed
    step = np.array([0.0, 0.0, 3.0, 0.0, 0.0])   # 3 N·m pushes the elbow; still at rest
    trace = [residual.update(terms, gravity - step, 0.001)[2] for _ in range(120)]
    assert max(trace) == pytest.approx(0.67 * 3.0, rel=0.05)
    assert 6 <= int(np.argmax(trace)) <= 10 and abs(trace[-1]) < 0.02 * 3.0


def test_the_phase_is_transient_while_a_joint_is_off_its_reference_and_a_while_after() -> None:
    robot = load_robot("autarep")
    residual = CollisionResidual(robot, 0.001)
    terms = robot.terms(np.zeros(5), np.zeros(5))
    residual.reset(terms)
    near = np.array([0.0, 0.9, 0.0, -0.9, 0.0]) * TRACKING_BAND_RAD
    off = np.array([0.0, 0.0, -1.1, 0.0, 0.0]) * TRACKING_BAND_RAD
    assert residual.track(near) is False
    residual.update(terms, terms.gravity, 0.001)
    assert residual.track(off) is True
    phases = []
    for _ in range(round(TRANSIENT_HOLD_S / 0.001) + 5):
        residual.update(terms, terms.gravity, 0.001)
        phases.append(residual.track(near))
    held = phases.index(False)       # back within the band: transient for the hold, then not
    assert held == pytest.approx(TRANSIENT_HOLD_S / 0.001, abs=1) and not any(phases[held:])
    residual.reset(terms)
    assert residual.transient is False


@pytest.mark.parametrize(("safety", "message"), [
    ({"collision_residual_transient_nm": 3.0}, "needs 'collision_residual_nm'"),
    ({"collision_residual_nm": 2.0, "collision_residual_transient_nm": [3, 3, 1, 3, 3]},
     "at least 'collision_residual_nm' on every joint, got 1 < 2 on elbow"),
])
def test_a_transient_bound_needs_the_tracking_one_below_it(safety: dict, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        default_config().with_tables(safety=safety)


def test_the_collision_step_measures_an_experiment_that_sets_both_bounds() -> None:
    """Its run checks neither: the file's own bounds are what it is there to replace."""
    config = default_config().with_tables(safety={"collision_residual_nm": 2.0,
                                                  "collision_residual_transient_nm": 3.0})
    quiet = measuring_only(config).safety
    assert quiet.collision_residual_transient is None and quiet.collision_threshold is None
    assert np.all(np.isinf(quiet.collision_residual))


@pytest.mark.parametrize("scenario,start_s", [("sine_realtime", 2.5), ("default", 3.3)])
def test_a_third_of_tau_max_for_50_ms_is_caught_within_20_ms(scenario: str, start_s: float
                                                            ) -> None:
    """On the moving reference and on the default scenario's step on every joint, both with
    the nominal model (10 % lighter than the arm): that step's own residual needs a bound of
    0.23–0.25 τmax on the shoulder and elbow while it is taken up, the transient phase's; the
    pulse comes once the arm tracks, where the bound is the floor (docs/safety.md)."""
    config = cf.variant(scenario, "smc", "momentum", "dc_servo")
    bound, transient = cf.calibrated_bounds(config)
    limits = config.robot.torque_limit
    assert np.all(bound >= FLOOR_FRAC * limits - 1e-12) and np.all(transient >= bound)
    for joint in cf.PULSE_JOINTS:
        j = config.robot.joint_names.index(joint)
        delay = cf.pulse_delay(config, (bound, transient), joint, 0.3 * float(limits[j]),
                               start_s)
        assert delay is not None and delay <= cf.DELAY_TARGET_S, (joint, delay)
    # with those bounds the scenario's own test signals (a 0.1 τmax step on a 0.2 τmax sine in
    # the default) are no collision
    s = run_experiment(cf.calibrated(config, (bound, transient))).summary
    assert s["stop_reason"] == "completed", s["message"]


def test_no_false_alarm_over_laws_observers_and_drives() -> None:
    """A share of the bench's matrix (autarep bench runs all of it): each calibrated on
    itself, then run with its test signals."""
    result = cf.false_alarms(scenarios=("default", "sine_realtime", "fig3_smc_step_waist"),
                             observers=("paper", "momentum"), drives=("dc_servo", "ideal"))
    assert result["runs"] == 3 * 2 * 2 * 2 and result["met"], result


def test_calibrate_writes_the_bound_and_run_uses_it(tmp_path: Path) -> None:
    def autarep(*args: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run([sys.executable, "-m", "autarep_hw.faces.cli", *args],
                              capture_output=True, text=True, timeout=300)
    cal = tmp_path / "cal.toml"
    done = autarep("calibrate", "--backend", "sim", "--steps", "direction,homing,collision",
                   "--out", str(cal))
    assert done.returncode == 0, done.stderr
    assert "collision residual over the experiment" in done.stdout
    written = load_calibration(cal, load_robot("autarep").joint_names)
    bound, transient = written.collision_residual_nm, written.collision_residual_transient_nm
    assert bound is not None and np.all(bound >= 0.15 * load_robot("autarep").torque_limit
                                        - 1e-6)
    assert transient is not None and np.all(transient >= bound)
    # the collision step alone takes its angles from the existing file
    again = autarep("calibrate", "--backend", "sim", "--steps", "collision", "--out", str(cal))
    assert again.returncode == 0, again.stderr
    # a run with it checks the residual; a pulse the default threshold (0.9 τmax) lets pass
    # stops it, and the message names the bound
    exp = tmp_path / "push.toml"
    exp.write_text(Path(cf.EXAMPLES / "sine_realtime.toml").read_text() +
                   '\n[[disturbance]]\ntype = "impact"\njoint = "elbow"\namplitude_nm = 4.0\n'
                   'start_s = 2.0\nduration_s = 0.05\n')
    pushed = autarep("run", "--backend", "sim", "--config", str(exp), "--calibration", str(cal))
    assert pushed.returncode == 3 and "collision residual" in pushed.stdout, pushed.stdout
    assert "beyond collision_residual_nm" in pushed.stdout
    unchecked = autarep("run", "--backend", "sim", "--config", str(exp))
    assert unchecked.returncode == 0, unchecked.stdout
