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


# The tests whose subject is time (real-time loops, emulators on a pty, the dashboard's loop
# process, QEMU, the bench) run one after the other. Under pytest-xdist (`make test`: -n 2
# --dist loadgroup) they form one group that one worker runs in a row, while the other worker
# runs the rest beside it, one test at a time: a test that depends on timing must hold with one
# core busy (the project's rule), and under `make test` that busy core is the other worker. A
# test that keeps more than one core busy itself (@pytest.mark.multicore: a pool of local
# processes, a Dask cluster of them) joins the group, so a timing test never has two busy cores
# beside it. A test elsewhere joins the group with @pytest.mark.timing; one of its files' tests
# that runs only in lock-step (the emulator's and the host's time are the Commands) leaves it
# with @pytest.mark.lockstep.
TIMING_FILES = frozenset({"test_hil.py", "test_can.py", "test_dashboard.py", "test_bench.py",
                          "test_qemu.py"})


def is_timing(item: pytest.Item) -> bool:
    """Whether ``item`` runs in the timing group (one at a time, beside one other test)."""
    if item.get_closest_marker("timing") is not None \
            or item.get_closest_marker("multicore") is not None:
        return True
    return item.path.name in TIMING_FILES and item.get_closest_marker("lockstep") is None


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    for item in items:
        if is_timing(item):
            item.add_marker(pytest.mark.xdist_group("timing"))
