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
# process, QEMU, the bench) run alone under pytest-xdist (`make test`: -n 2): no other test runs
# while one of them does, and it has every core — the conditions it has under a plain `pytest`.
# Every other test runs beside the other worker's, each pinned to its worker's own core (the
# processes it starts too). A test elsewhere joins the timing tests with @pytest.mark.timing;
# one of their files that runs only in lock-step (the emulator's and the host's time are the
# Commands) leaves them with @pytest.mark.lockstep.
TIMING_FILES = frozenset({"test_hil.py", "test_can.py", "test_dashboard.py", "test_bench.py",
                          "test_qemu.py"})
ALL_CORES = frozenset(os.sched_getaffinity(0))


def is_timing(item: pytest.Item) -> bool:
    if item.get_closest_marker("timing") is not None:
        return True
    return item.path.name in TIMING_FILES and item.get_closest_marker("lockstep") is None


@pytest.hookimpl(wrapper=True)
def pytest_runtest_protocol(item: pytest.Item, nextitem: pytest.Item | None) -> object:
    """Under xdist, around the whole of a test (fixtures included): a timing test takes the
    workers' lock exclusively (it waits for the test running beside it, and the next waits for
    it), any other test shares it; a turnstile in front keeps a waiting timing test from being
    overtaken. Then the cores: every one for a timing test, else the worker's own."""
    run = os.environ.get("PYTEST_XDIST_TESTRUNUID")
    worker = os.environ.get("PYTEST_XDIST_WORKER")
    if run is None or worker is None:
        return (yield)
    folder = Path(tempfile.gettempdir()) / f"autarep-tests-{run}"
    folder.mkdir(exist_ok=True)
    timing = is_timing(item)
    with (folder / "turnstile").open("a") as turnstile, (folder / "machine").open("a") as machine:
        fcntl.flock(turnstile, fcntl.LOCK_EX)
        fcntl.flock(machine, fcntl.LOCK_EX if timing else fcntl.LOCK_SH)
        fcntl.flock(turnstile, fcntl.LOCK_UN)
        cores = sorted(ALL_CORES)
        own = cores[int(worker.removeprefix("gw")) % len(cores)]
        os.sched_setaffinity(0, ALL_CORES if timing else {own})
        try:
            return (yield)
        finally:
            fcntl.flock(machine, fcntl.LOCK_UN)
