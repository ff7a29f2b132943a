import os
import warnings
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
# process, QEMU, the bench) run one after the other, at the machine's normal priority. Under
# pytest-xdist (`make test`: -n 2 --dist loadgroup) they form one group, which xdist hands whole
# to one worker, first (its largest unit of work). The other worker runs the rest beside it in
# Linux's idle scheduling class (SCHED_IDLE, inherited by every process it starts): it gets only
# the CPU time no other process wants, and a waking process of a timing test preempts it at
# once, so a timing test meets the machine it would meet alone (a run of the group beside tests
# of the normal class failed three timing tests in three runs with one core busy, 07c0060). A
# test elsewhere joins the group with @pytest.mark.timing; one of its files' tests that runs
# only in lock-step (the emulator's and the host's time are the Commands) leaves it with
# @pytest.mark.lockstep.
TIMING_FILES = frozenset({"test_hil.py", "test_can.py", "test_dashboard.py", "test_bench.py",
                          "test_qemu.py"})


def is_timing(item: pytest.Item) -> bool:
    """Whether ``item`` runs in the timing group (in a row, at the normal priority)."""
    if item.get_closest_marker("timing") is not None:
        return True
    return item.path.name in TIMING_FILES and item.get_closest_marker("lockstep") is None


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    for item in items:
        if is_timing(item):
            item.add_marker(pytest.mark.xdist_group("timing"))


_WORKER_CLASS: list[int] = []       # the scheduling policy this xdist worker took at its first test


@pytest.hookimpl(tryfirst=True)
def pytest_runtest_setup(item: pytest.Item) -> None:
    """Under xdist, at a worker's first test: a worker that does not start with the timing
    group runs all its tests in the idle class. A timing test reaching that worker anyway (xdist
    moved the group after a worker crashed) goes back to the normal class where the system
    allows it (root; RLIMIT_NICE), else it runs there with a warning."""
    if os.environ.get("PYTEST_XDIST_WORKER") is None:
        return
    timing = is_timing(item)
    if not _WORKER_CLASS:
        _WORKER_CLASS.append(os.SCHED_OTHER if timing else os.SCHED_IDLE)
        if not timing:
            os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))
    elif timing and _WORKER_CLASS[0] == os.SCHED_IDLE:
        try:
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
            _WORKER_CLASS[0] = os.SCHED_OTHER
        except PermissionError:
            warnings.warn(f"{item.nodeid} runs in the idle scheduling class: its timing is not "
                          "protected from the other worker's tests", stacklevel=1)
