"""Real-time scheduling for the code that keeps time: the control loop in real time, and an
emulated board (it stands in for hardware with a CPU of its own).

In Linux's normal class a process shares each CPU fairly with every other process that wants it:
with two CPU-bound processes (``yes > /dev/null``) beside a 1 kHz run over the real-time bridge
emulator on a 2-core machine, the loop skips a tenth of its periods or more, and SMC's tracking
misses its real-time bound. Under SCHED_FIFO a thread runs whenever it is ready, ahead of every
thread of the normal class, so those processes take only the time it leaves (``autarep bench``,
``loaded_host`` against ``loaded_host_normal_class``; docs/safety.md, "A loaded host").

Asking for SCHED_FIFO needs a privilege: root, CAP_SYS_NICE, or an RLIMIT_RTPRIO of at least
the priority (``@realtime - rtprio 40`` in /etc/security/limits.d/, the set-up libfranka and
ros2_control document). Without it the code runs in the normal class and ``fifo_priority``
says why. The default priority, 40, stays below the kernel's interrupt threads (SCHED_FIFO 50
on a PREEMPT_RT kernel), which carry the serial port's and the CAN adapter's data.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator

DEFAULT_PRIORITY = 40
MAX_PRIORITY = 99
NORMAL = "the normal class"
FIFO = "SCHED_FIFO"


def granted(got: str) -> bool:
    """Whether ``got`` (what ``fifo_priority`` yielded) says the thread runs under SCHED_FIFO."""
    return got.startswith(f"{FIFO} ")


@contextlib.contextmanager
def fifo_priority(priority: int, own_cpu: bool = False) -> Iterator[str]:
    """While inside, the calling thread runs under SCHED_FIFO at ``priority`` (1 … 99); yields
    what it got: ``"SCHED_FIFO 40"``, or ``"the normal class: …why…"`` when the system refused
    or cannot (no SCHED_FIFO on the platform; a single CPU, which a loop that spins to its
    deadline would take from every other process). ``own_cpu``: the thread was pinned to a CPU
    of its own and the machine's others are left to everything else (the dashboard's loop
    process), so its affinity of one CPU is not the machine's. ``priority`` 0: not asked,
    ``"the normal class"``. On exit the thread's previous policy and priority are back."""
    if priority == 0:
        yield NORMAL
        return
    if not hasattr(os, "sched_setscheduler"):
        yield f"{NORMAL}: this platform has no SCHED_FIFO"
        return
    if len(os.sched_getaffinity(0)) < 2 and not own_cpu:
        yield f"{NORMAL}: one CPU, which SCHED_FIFO {priority} would take from every other process"
        return
    policy, param = os.sched_getscheduler(0), os.sched_getparam(0)
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except PermissionError:
        yield (f"{NORMAL}: SCHED_FIFO {priority} needs root, CAP_SYS_NICE or an rtprio limit "
               f"≥ {priority} (docs/safety.md, \"A loaded host\")")
        return
    try:
        yield f"{FIFO} {priority}"
    finally:
        os.sched_setscheduler(0, policy, param)
