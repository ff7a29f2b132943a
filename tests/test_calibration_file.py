"""The calibration file maps raw encoder angles to joint angles, on any backend."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from autarep_hw import open_backend, run_experiment
from autarep_hw.calibration_file import load_calibration
from autarep_hw.config import default_config
from autarep_hw.errors import ConfigError
from autarep_hw.experiment import worst_error_pct
from tests.hil import emulator

JOINTS = ["waist", "shoulder", "elbow", "wrist_pitch", "wrist_roll"]
OFFSETS = [0.4, -1.1, 0.25, 2.0, -0.3]
DIRECTIONS = [1, -1, 1, -1, 1]


def write_calibration(path: Path, offsets=OFFSETS, directions=DIRECTIONS) -> Path:
    text = "version = 1\nrobot = \"autarep\"\n"
    for name, off, d in zip(JOINTS, offsets, directions, strict=True):
        text += f"[joint.{name}]\nencoder_offset_rad = {off}\ndirection = {d}\n"
    path.write_text(text)
    return path


PLANT = {"encoder_offset_rad": OFFSETS, "direction": DIRECTIONS, "q0": [0.1, 0.2, -0.1, 0, 0]}


def test_calibration_turns_raw_angles_into_joint_angles(tmp_path: Path) -> None:
    cal = load_calibration(write_calibration(tmp_path / "cal.toml"), JOINTS)
    with open_backend("sim", plant=PLANT) as raw, \
            open_backend("sim", plant=PLANT, calibration=cal) as calibrated:
        assert np.abs(raw.read().q - PLANT["q0"]).max() > 0.5          # raw is not the joint
        np.testing.assert_allclose(calibrated.read().q, PLANT["q0"], atol=1e-4)
        for arm in (raw, calibrated):
            arm.enable()
            for _ in range(200):
                arm.write(np.zeros(5))
        np.testing.assert_allclose(calibrated.read().q, calibrated.true_state().q, atol=1e-4)
        # the velocity changes sign with the direction too
        np.testing.assert_allclose(calibrated.read().qd, calibrated.true_state().qd, atol=0.05)


def test_a_run_needs_its_calibration(tmp_path: Path) -> None:
    cfg = default_config().override(duration_s=2.0)
    doc_plant = {**cfg.doc.get("plant", {}), **PLANT}
    options = {**cfg.sim_options(), "plant": doc_plant}
    cal = load_calibration(write_calibration(tmp_path / "cal.toml"), JOINTS)
    with open_backend("sim", calibration=cal, **options) as arm:
        good = run_experiment(cfg, arm).summary
    assert good["stop_reason"] == "completed" and worst_error_pct(good) < 0.5
    # without it the raw angles put the wrist pitch at 2.0 rad: refused before the arm moves
    with open_backend("sim", **options) as arm, \
            pytest.raises(ConfigError, match=r"joint 'wrist_pitch' starts at 2\.0"):
        run_experiment(cfg, arm)


def test_serial_backend_applies_it_over_the_pty(tmp_path: Path) -> None:
    cal_path = write_calibration(tmp_path / "cal.toml", [0.0] * 5, [1, -1, 1, 1, 1])
    cal = load_calibration(cal_path, JOINTS)
    with emulator("--lockstep") as (_, port), \
            open_backend(f"serial:{port}") as raw, \
            open_backend(f"serial:{port}", calibration=cal) as calibrated:
        q_raw, q_cal = raw.read().q, calibrated.read().q
        np.testing.assert_allclose(q_cal, q_raw * np.array([1, -1, 1, 1, 1]), atol=1e-9)


def test_cli_run_with_calibration(tmp_path: Path) -> None:
    cal = write_calibration(tmp_path / "cal.toml", [0.0] * 5, [1] * 5)
    out = subprocess.run([sys.executable, "-m", "autarep_hw.faces.cli", "run", "--backend", "sim",
                          "--duration", "1.2", "--calibration", str(cal), "--out",
                          str(tmp_path / "o")], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert json.loads((tmp_path / "o" / "summary.json").read_text())["cycles"] == 1200


@pytest.mark.parametrize(("edit", "message"), [
    (lambda t: t.replace("version = 1", "version = 5"),
     "key 'version' must be one of [1, 2, 3, 4]"),
    (lambda t: t.replace("version = 1", "version = 3").replace(
        "direction = -1", "direction = -1\ncollision_residual_transient_nm = 2.0", 1),
     "unknown key 'collision_residual_transient_nm'"),   # the transient bound is version 4's
    (lambda t: t.replace("direction = -1", "direction = -1\ncoulomb_nm = 0.4", 1),
     "unknown key 'coulomb_nm'"),             # friction is a version-2 key
    (lambda t: t.replace("direction = -1", "direction = 2", 1), "'direction' must be 1 or -1"),
    (lambda t: t.replace("[joint.elbow]", "[joint.elbw]"), "unknown key 'elbw'"),
    (lambda t: t.replace("encoder_offset_rad = 0.25\n", ""), "[joint.elbow]: missing key"),
])
def test_bad_calibration_file_names_file_and_key(tmp_path: Path, edit, message) -> None:
    path = write_calibration(tmp_path / "cal.toml")
    path.write_text(edit(path.read_text()))
    with pytest.raises(ConfigError) as info:
        load_calibration(path, JOINTS)
    assert message in str(info.value) and str(path) in str(info.value)
    out = subprocess.run([sys.executable, "-m", "autarep_hw.faces.cli", "run", "--backend", "sim",
                          "--calibration", str(path)], capture_output=True, text=True, timeout=60)
    assert out.returncode == 2 and len(out.stderr.strip().splitlines()) == 1
