from pathlib import Path

import numpy as np
import pytest

from autarep_hw import RobotModel, load_robot

DATA = Path(__file__).parent / "data"


@pytest.fixture
def autarep() -> RobotModel:
    return load_robot("autarep")


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(1234)


def random_pose(robot: RobotModel, rng: np.random.Generator) -> np.ndarray:
    return rng.uniform(robot.lower, robot.upper)
