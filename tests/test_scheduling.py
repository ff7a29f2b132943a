"""autarep_hw.scheduling: SCHED_FIFO for the code that keeps time, where the system allows it,
and a reason where it does not."""

import os
import resource
import subprocess
import sys

from autarep_hw.scheduling import NORMAL, fifo_priority, granted
from tests.hil import fifo_permitted

PRIORITY = 10


def test_priority_zero_leaves_the_normal_class() -> None:
    before = os.sched_getscheduler(0)
    with fifo_priority(0) as got:
        assert got == NORMAL and os.sched_getscheduler(0) == before and not granted(got)


def test_fifo_inside_and_the_previous_class_after_or_the_reason() -> None:
    """Where permitted (root here) the thread is SCHED_FIFO at the priority inside and back in
    its class after; where not, it stays in its class and the text says what it needs."""
    before, param = os.sched_getscheduler(0), os.sched_getparam(0).sched_priority
    with fifo_priority(PRIORITY) as got:
        inside = os.sched_getscheduler(0), os.sched_getparam(0).sched_priority
    assert (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority) == (before, param)
    if fifo_permitted(PRIORITY):
        assert got == f"SCHED_FIFO {PRIORITY}" and inside == (os.SCHED_FIFO, PRIORITY)
        assert granted(got)
    else:
        assert got.startswith(f"{NORMAL}: SCHED_FIFO {PRIORITY} needs root")
        assert inside == (before, param) and not granted(got)


def test_without_the_privilege_the_normal_class_and_why() -> None:
    """A process that may not (rtprio limit 0; root without CAP_SYS_NICE, through util-linux's
    setpriv) stays in the normal class and is told what it needs."""
    def no_rtprio() -> None:
        resource.setrlimit(resource.RLIMIT_RTPRIO, (0, 0))
    without_cap = (["setpriv", "--inh-caps=-sys_nice", "--bounding-set=-sys_nice"]
                   if os.geteuid() == 0 else [])
    code = ("from autarep_hw.scheduling import fifo_priority\n"
            "import os\n"
            f"with fifo_priority({PRIORITY}) as got:\n"
            "    print(got, os.sched_getscheduler(0) == os.SCHED_FIFO)\n")
    done = subprocess.run([*without_cap, sys.executable, "-c", code], capture_output=True,
                          text=True, timeout=60, preexec_fn=no_rtprio)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == (f"{NORMAL}: SCHED_FIFO {PRIORITY} needs root, CAP_SYS_NICE "
                                   f"or an rtprio limit ≥ {PRIORITY} (docs/safety.md, \"A "
                                   "loaded host\") False")


def test_on_one_cpu_the_normal_class() -> None:
    """A loop that spins to its deadline under SCHED_FIFO would take a lone CPU from every
    other process: there it is not asked for."""
    cpus = os.sched_getaffinity(0)
    os.sched_setaffinity(0, {min(cpus)})
    try:
        with fifo_priority(PRIORITY) as got:
            assert os.sched_getscheduler(0) != os.SCHED_FIFO
    finally:
        os.sched_setaffinity(0, cpus)
    assert got.startswith(f"{NORMAL}: one CPU")
