import fcntl
import os
import tempfile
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
# process, QEMU, the bench) run as they do under a plain `pytest`: one after the other, with no
# other test beside them. Under pytest-xdist (`make test`: -n 2 --dist loadgroup) they form one
# group that one worker runs in a row while holding the workers' lock exclusively; every other
# test shares the lock, so the two workers run those side by side before and after the group.
# A test elsewhere joins the group with @pytest.mark.timing; one of its files' tests that runs
# only in lock-step (the emulator's and the host's time are the Commands) leaves it with
# @pytest.mark.lockstep.
TIMING_FILES = frozenset({"test_hil.py", "test_can.py", "test_dashboard.py", "test_bench.py",
                          "test_qemu.py"})


def is_timing(item: pytest.Item) -> bool:
    if item.get_closest_marker("timing") is not None:
        return True
    return item.path.name in TIMING_FILES and item.get_closest_marker("lockstep") is None


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    for item in items:
        if is_timing(item):
            item.add_marker(pytest.mark.xdist_group("timing"))


class WorkersLock:
    """The lock the xdist workers of one run share (flock on files in the temp folder): held
    exclusively across a run of timing tests, shared by any other test; a turnstile in front,
    so a worker waiting to take it exclusively is not overtaken by the other's next test."""

    def __init__(self, run: str) -> None:
        folder = Path(tempfile.gettempdir()) / f"autarep-tests-{run}"
        folder.mkdir(exist_ok=True)
        self.turnstile = (folder / "turnstile").open("a")
        self.machine = (folder / "machine").open("a")
        self.exclusive = False

    def take(self, exclusive: bool) -> None:
        fcntl.flock(self.turnstile, fcntl.LOCK_EX)
        fcntl.flock(self.machine, fcntl.LOCK_EX if exclusive else fcntl.LOCK_SH)
        fcntl.flock(self.turnstile, fcntl.LOCK_UN)
        self.exclusive = exclusive

    def release(self) -> None:
        fcntl.flock(self.machine, fcntl.LOCK_UN)
        self.exclusive = False

    def close(self) -> None:
        self.turnstile.close()
        self.machine.close()


_LOCK: list[WorkersLock] = []


@pytest.hookimpl(wrapper=True)
def pytest_runtest_protocol(item: pytest.Item, nextitem: pytest.Item | None) -> object:
    """Around the whole of each test (its fixtures too), under xdist: a timing test holds the
    lock exclusively from the first of a row of timing tests to the last; any other test shares
    it for its own duration."""
    run = os.environ.get("PYTEST_XDIST_TESTRUNUID")
    if run is None:
        return (yield)
    if not _LOCK:
        _LOCK.append(WorkersLock(run))
    lock = _LOCK[0]
    timing = is_timing(item)
    if not (timing and lock.exclusive):
        lock.take(exclusive=timing)
    try:
        return (yield)
    finally:
        if not (timing and nextitem is not None and is_timing(nextitem)):
            lock.release()


def pytest_sessionfinish(session: pytest.Session) -> None:
    while _LOCK:
        _LOCK.pop().close()
