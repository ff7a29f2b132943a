import os
from pathlib import Path

import numpy as np
import pytest

from autarep_hw import RobotModel, load_robot

DATA = Path(__file__).parent / "data"

# emulators of the C board started by the tests run its ASan + UBSan build (sim_backend/c_board)
os.environ["AUTAREP_FIRMWARE_SANITIZE"] = "1"


@pytest.fixture
def autarep() -> RobotModel:
    return load_robot("autarep")


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(1234)


def random_pose(robot: RobotModel, rng: np.random.Generator) -> np.ndarray:
    return rng.uniform(robot.lower, robot.upper)


@pytest.fixture(autouse=True)
def latch_files_in_tmp(tmp_path_factory: pytest.TempPathFactory,
                       monkeypatch: pytest.MonkeyPatch) -> None:
    """Latched stops of real backends (autarep_hw/latch.py) go to a fresh directory per test,
    never to the user's ~/.local/state (the CLI subprocesses inherit the variable)."""
    monkeypatch.setenv("AUTAREP_STATE_DIR", str(tmp_path_factory.mktemp("state")))
