"""The gripper in a waypoints reference: at a waypoint with ``gripper = "close"`` or ``"open"``
the arm arrives, the gripper is commanded, and the reference holds there until the fingers are
done — closed on the object (the reported force at GRASPED_SHARE of ``grasp_force_n``) or
open (at rest, at least OPEN_MIN_M apart) — then holds ``hold_s`` and goes on; not done
within ``gripper_timeout_s`` is the named stop ``gripper`` (nothing to grasp, or something in
the way).

Holding is done on the reference's clock: while the sequence waits, each period's interval is
added to the reference's start (``Reference.t0``), so the reference stays at the waypoint and
the rest of the path comes that much later. ``delays_s`` says by how much at each waypoint
(the summary's errors at the waypoints are taken at the real arrivals).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from autarep_hw.backend import Backend, JointState
from autarep_hw.safety import SafetyStop
from autarep_hw.trajectory import Reference, TrajectorySpec

GRASPED_SHARE = 0.9           # closed on the object: the force at this share of the set-point
OPEN_MIN_M = 0.005            # open: the fingers at least this far apart [m] …
OPEN_REST_S = 0.1             # … and their opening unchanged for this long [s]
OPEN_REST_M = 1e-4            # what "unchanged" means [m]


@dataclass
class _Wait:
    index: int                # the waypoint's number (from 1)
    action: str               # "close" or "open"
    force_n: float | None
    timeout_s: float
    started: float            # the sample time the command went out [s]
    opening_m: float = -1.0   # the opening last seen, and since when
    opening_since: float = 0.0


class GripperSequence:
    """The gripper actions of ``spec``'s waypoints, run against a ``Reference`` of it."""

    def __init__(self, spec: TrajectorySpec) -> None:
        self.spec = spec
        self.arrivals = spec.arrivals().tolist()       # planned, on the reference's clock [s]
        self.next = 0                                  # the next waypoint to arrive at
        self.delay_s = 0.0                             # the wait so far [s]
        self.delays_s: list[float] = []                # the wait before each arrival [s]
        self.wait: _Wait | None = None

    def advance(self, state: JointState, reference: Reference, interval: float,
                backend: Backend) -> None:
        """Before this period's command (sample ``state``, ``interval`` [s] since the last):
        command the gripper on arriving at a waypoint with an action, hold the reference while
        it works; SafetyStop("gripper") when it is not done in time."""
        if self.wait is not None:
            if self._done(self.wait, state):
                self.wait = None
            elif state.t - self.wait.started > self.wait.timeout_s:
                raise SafetyStop("gripper", self._timeout_message(self.wait, state))
            else:
                reference.t0 += interval                # hold: the path waits
                self.delay_s += interval
                return
        waypoints = self.spec.waypoints
        while self.next < len(waypoints) and \
                state.t - reference.t0 >= self.arrivals[self.next] - 1e-9:
            waypoint = waypoints[self.next]
            self.delays_s.append(self.delay_s)
            self.next += 1
            if waypoint.gripper is not None:
                backend.set_gripper(0.0 if waypoint.gripper == "close" else 1.0,
                                    waypoint.grasp_force_n)
                self.wait = _Wait(self.next, waypoint.gripper, waypoint.grasp_force_n,
                                  waypoint.gripper_timeout_s, state.t)
                return

    def _done(self, wait: _Wait, state: JointState) -> bool:
        if state.gripper_opening_m is None or state.gripper_force_n is None:
            return False
        if wait.action == "close":
            assert wait.force_n is not None
            return state.gripper_force_n >= GRASPED_SHARE * wait.force_n
        if abs(state.gripper_opening_m - wait.opening_m) > OPEN_REST_M:
            wait.opening_m, wait.opening_since = state.gripper_opening_m, state.t
            return False
        return (state.gripper_opening_m >= OPEN_MIN_M
                and state.t - wait.opening_since >= OPEN_REST_S)

    @staticmethod
    def _timeout_message(wait: _Wait, state: JointState) -> str:
        opening = state.gripper_opening_m
        seen = ("no gripper reported" if opening is None else
                f"the fingers {opening * 1e3:.1f} mm apart, {state.gripper_force_n or 0.0:.1f} N")
        goal = (f"closed on the object at {GRASPED_SHARE:g} × {wait.force_n:g} N"
                if wait.action == "close" else
                f"open (at rest, at least {OPEN_MIN_M * 1e3:g} mm apart)")
        hint = (" — nothing between them?" if wait.action == "close" and opening is not None
                and opening < OPEN_MIN_M else "")
        return (f"waypoint {wait.index}: the gripper was not {goal} within "
                f"gripper_timeout_s = {wait.timeout_s:g} s ({seen}{hint})")


def arrival_delays(sequence: GripperSequence | None, count: int) -> np.ndarray:
    """The wait before each of ``count`` waypoints' arrival [s] (those not reached: the wait
    so far); zeros without a sequence."""
    if sequence is None:
        return np.zeros(count)
    delays = sequence.delays_s + [sequence.delay_s] * (count - len(sequence.delays_s))
    return np.array(delays[:count])
