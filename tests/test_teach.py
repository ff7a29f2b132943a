"""Teach and replay (autarep_hw/faces/teach.py): the teach dashboard's keys store the measured
pose and the gripper's state into waypoints, the file they make loads and replays on the
simulated arm to the taught poses; a session without a waypoint writes nothing."""

from __future__ import annotations

import asyncio
from pathlib import Path

import numpy as np
import pytest

from autarep_hw.config import load_config
from autarep_hw.errors import ConfigError
from autarep_hw.experiment import run_experiment
from autarep_hw.faces.dashboard.loop_process import LoopProcess, LoopSpec
from autarep_hw.faces.teach import (
    FIRST_MOVE_MIN_S,
    TEACH_GRASP_FORCE_N,
    TEACH_HOLD_S,
    TEACH_SPEED_RAD_S,
    TeachDashboard,
    Teacher,
)
from tests.test_dashboard import TOLERANT, UI_TIMEOUT_S, until

# the simulated gripper closes on a 30 mm object wherever it closes, so a taught close grasps
BASE = TOLERANT + "\n[plant]\ngripper_object_width_m = 0.03\n"


def test_the_document_is_the_base_with_the_taught_path() -> None:
    teacher = Teacher()
    teacher.start_q = np.zeros(5)
    teacher.pose([0.3, 0.0, 0.0, 0.0, 0.0])
    teacher.gripper([0.3, 0.0, 0.0, 0.0, 0.0], closed=True)       # at the last waypoint
    teacher.gripper([0.3, 0.2, 0.0, 0.0, 0.0], closed=False)      # the same one, now "open"
    teacher.pose([0.3, 0.2, 0.1, 0.0, 0.0])
    base = {"controller": {"type": "pbc"}, "loop": {"rate_hz": 500.0}}
    doc = teacher.document(base)
    assert doc["controller"] == {"type": "pbc"} and doc["loop"]["rate_hz"] == 500.0
    first, second = doc["trajectory"]["waypoint"]
    assert first == {"joints_rad": [0.3, 0.0, 0.0, 0.0, 0.0], "move_s": FIRST_MOVE_MIN_S,
                     "hold_s": TEACH_HOLD_S, "gripper": "open"}
    assert second == {"joints_rad": [0.3, 0.2, 0.1, 0.0, 0.0],
                      "speed_rad_s": TEACH_SPEED_RAD_S, "hold_s": TEACH_HOLD_S}
    # 1 s margin + 2 s + 0.5 hold + 1.5 gripper stroke + 1.875·0.2/0.5 s + 0.5 hold
    assert doc["loop"]["duration_s"] == pytest.approx(1 + 2 + 0.5 + 1.5 + 0.75 + 0.5)
    with pytest.raises(ConfigError, match="no waypoint taught"):
        Teacher().document(base)


def test_a_teach_session_writes_a_file_that_replays_to_the_taught_poses(tmp_path: Path) -> None:
    """On the simulated arm: jog the waist, `w`; jog the shoulder, `w`, `g` (the fingers close
    on the object), `x`; `q`. The file has the two measured poses and the close; replayed, the
    path reaches each within 1 mm of the tool's taught place and completes (the grasp made)."""
    config = tmp_path / "base.toml"
    config.write_text(BASE)
    link = LoopProcess(LoopSpec(config_path=config, ui_timeout_s=UI_TIMEOUT_S))
    teacher = Teacher()
    app = TeachDashboard(teacher, link, link.wait_hello())

    async def drive() -> None:
        async with app.run_test(size=(140, 45)) as pilot:
            await until(pilot, lambda: app.status.get("state") == "RUNNING", "RUNNING")
            await pilot.press("plus", "plus")
            await until(pilot, lambda: app.status["reference"] == "jog", "jog")
            await pilot.pause(1.0)
            await pilot.press("w")
            await pilot.press("j", "plus", "plus", "plus")
            await pilot.pause(1.5)
            await pilot.press("w", "g")
            await until(pilot, lambda: app.status["gripper_open"] is False, "the close")
            await pilot.pause(1.0)
            await pilot.press("x", "q")
            await until(pilot, lambda: app.loop_ended, "the loop's safe stop")

    try:
        asyncio.run(drive())
    finally:
        link.close()
    assert [w.gripper for w in teacher.waypoints] == [None, "close"]
    first, second = (w.q for w in teacher.waypoints)
    assert first[0] > 0.05 and second[1] > first[1] + 0.05       # the jogs
    task = tmp_path / "task.toml"
    said = teacher.write(task, load_config(config).doc)
    assert said.startswith(f"wrote {task}: 2 waypoints")
    replay = load_config(task)
    assert replay.trajectory.waypoints[1].grasp_force_n == TEACH_GRASP_FORCE_N
    assert np.allclose(replay.trajectory.waypoints[1].q, second, atol=1e-6)
    summary = run_experiment(replay).summary
    assert summary["stop_reason"] == "completed", summary["message"]
    assert all(e < 1.0 for e in summary["tool_error_mm"]["at_waypoints"])


def test_autarep_teach_into_a_directory_is_one_line_and_exit_2_before_any_session(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """(A session without a waypoint is a ConfigError too: the first test.)"""
    from autarep_hw.faces.cli import main
    assert main(["teach", "--out", str(tmp_path)]) == 2
    assert "is a directory; give a file name" in capsys.readouterr().err
