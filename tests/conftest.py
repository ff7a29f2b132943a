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
# process, QEMU, the bench): under pytest-xdist (`make test`: -n 2 --dist loadgroup) they run one
# after the other on one worker, with every core; every other test runs on its worker's own
# core (the processes it starts too), so a timing test shares the machine with at most one
# busy core — what a timing test must hold with. A test elsewhere joins them with
# @pytest.mark.timing; one of those files that runs only in lock-step (the emulator's and the
# host's time are the Commands) leaves them with @pytest.mark.lockstep.
SERIAL_FILES = frozenset({"test_hil.py", "test_can.py", "test_dashboard.py", "test_bench.py",
                          "test_qemu.py"})
ALL_CORES = frozenset(os.sched_getaffinity(0))


def is_timing(item: pytest.Item) -> bool:
    if item.get_closest_marker("timing") is not None:
        return True
    return item.path.name in SERIAL_FILES and item.get_closest_marker("lockstep") is None


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    for item in items:
        if is_timing(item):
            item.add_marker(pytest.mark.xdist_group("serial"))


@pytest.hookimpl(tryfirst=True)
def pytest_runtest_setup(item: pytest.Item) -> None:
    """Before the test's fixtures: its worker's own core, or every core for a timing test."""
    worker = os.environ.get("PYTEST_XDIST_WORKER")
    if worker is None or len(ALL_CORES) < 2:
        return
    cores = sorted(ALL_CORES)
    own = cores[int(worker.removeprefix("gw")) % len(cores)]
    os.sched_setaffinity(0, ALL_CORES if is_timing(item) else {own})
