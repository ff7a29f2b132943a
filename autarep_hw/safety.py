"""The safety layer between control law and backend (``[safety]``), and the named safe stop.

``max_stall_s`` bounds a real-time stall (the loop checks it; see autarep_hw/loop.py). Checks
each period, in order: device faults, non-finite measurement, soft joint limits
([lower + margin, upper − margin]), velocity limit, tracking-error limit; then the command is
checked for non-finite values and clamped to ± torque_limit_frac × each joint's torque limit.
Any failed check raises ``SafetyStop`` with a reason from the summary's ``stop_reason`` list.

The every-period question "is everything within its limits?" is one plain loop over the
joints' floats (at n = 5 about 1 µs, less than two NumPy calls); only when the answer is no do
the NumPy checks below work out which limit and which joint, in the order above.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np

from autarep_hw import schema
from autarep_hw.backend import JointState
from autarep_hw.model import RobotModel

KEYS = ("soft_limit_margin_rad", "velocity_limit_rad_s", "torque_limit_frac",
        "tracking_error_limit_rad", "max_stall_s")
# a shared machine deschedules a process for 10–20 ms now and then; the loop rides that out
# (skipping the periods, keeping time by the clock) and stops beyond this; the servo bridge's own
# watchdog (30 ms by default: docs/protocol.md §6) acts first on the bench
DEFAULT_MAX_STALL_S = 0.05


def state_within_limits(q: np.ndarray, qd: np.ndarray, lower: tuple[float, ...],
                        upper: tuple[float, ...], velocity_limit: tuple[float, ...]) -> bool:
    """True when every joint has lower ≤ q ≤ upper [rad] and |q̇| ≤ velocity_limit [rad/s];
    False as soon as one has not, or is NaN. q, qd: shape (n,); the limits: n floats."""
    for x, v, lo, up, v_max in zip(q.tolist(), qd.tolist(), lower, upper, velocity_limit,
                                   strict=True):
        if not (lo <= x <= up and abs(v) <= v_max):
            return False
    return True


def tracking_within_limit(q_d: np.ndarray, q: np.ndarray, limit: tuple[float, ...]) -> bool:
    """True when every joint has |q_d − q| ≤ limit [rad]; False otherwise or on NaN."""
    for a, b, lim in zip(q_d.tolist(), q.tolist(), limit, strict=True):  # noqa: SIM110 (a
        # generator costs a call per joint: this runs every period)
        if not abs(a - b) <= lim:
            return False
    return True


class SafetyStop(Exception):
    """A named safe stop: ``reason`` is one of summary.json's ``stop_reason`` values."""

    def __init__(self, reason: str, message: str) -> None:
        super().__init__(message)
        self.reason = reason


@dataclass(frozen=True)
class Safety:
    """Limits (arrays of shape (n,)) and the checks that use them."""

    joint_names: list[str]
    soft_lower: np.ndarray
    soft_upper: np.ndarray
    margin_rad: float
    velocity_limit: np.ndarray
    torque_limit: np.ndarray
    tracking_error_limit: np.ndarray
    max_stall_s: float = DEFAULT_MAX_STALL_S    # longest tolerated real-time stall [s]

    @classmethod
    def from_dict(cls, table: Mapping[str, Any], robot: RobotModel,
                  where: str = "[safety]") -> Safety:
        table = schema.as_table(table, where)
        schema.check_keys(table, KEYS, where)
        n = robot.nq
        margin = schema.number(table.get("soft_limit_margin_rad", 0.05), "soft_limit_margin_rad",
                               where, minimum=0.0)
        frac = schema.number(table.get("torque_limit_frac", 1.0), "torque_limit_frac", where,
                             positive=True)
        if frac > 1.0:
            raise schema.ConfigError(f"{where}: key 'torque_limit_frac' must be ≤ 1, got {frac}")
        return cls(
            joint_names=robot.joint_names,
            soft_lower=robot.lower + margin,
            soft_upper=robot.upper - margin,
            margin_rad=margin,
            velocity_limit=schema.per_joint(table.get("velocity_limit_rad_s", 20.0),
                                            "velocity_limit_rad_s", where, n, positive=True),
            torque_limit=frac * robot.torque_limit,
            tracking_error_limit=schema.per_joint(table.get("tracking_error_limit_rad", 1.0),
                                                  "tracking_error_limit_rad", where, n,
                                                  positive=True),
            max_stall_s=schema.number(table.get("max_stall_s", DEFAULT_MAX_STALL_S),
                                      "max_stall_s", where, positive=True),
        )

    @cached_property
    def _state_limits(self) -> tuple[tuple[float, ...], ...]:
        """(soft lower, soft upper, velocity limit) as float tuples, for the per-period check."""
        return (tuple(self.soft_lower.tolist()), tuple(self.soft_upper.tolist()),
                tuple(self.velocity_limit.tolist()))

    @cached_property
    def _tracking_limit(self) -> tuple[float, ...]:
        return tuple(self.tracking_error_limit.tolist())

    def _first(self, mask: np.ndarray) -> str:
        return self.joint_names[int(np.flatnonzero(mask)[0])]

    def check_state(self, state: JointState) -> None:
        if not state.status.faults and state_within_limits(
                state.q, state.qd, *self._state_limits):
            return                      # the common case: one pass, no search
        if state.status.faults:
            raise SafetyStop("device_fault", f"device fault: {', '.join(state.status.faults)} "
                             f"{state.status.message}".strip())
        if not (np.all(np.isfinite(state.q)) and np.all(np.isfinite(state.qd))):
            raise SafetyStop("nonfinite", "non-finite measurement")
        outside = (state.q < self.soft_lower) | (state.q > self.soft_upper)
        if outside.any():
            j = self._first(outside)
            raise SafetyStop("joint_limit", f"joint '{j}' left its soft limits")
        fast = np.abs(state.qd) > self.velocity_limit
        if fast.any():
            raise SafetyStop("velocity_limit", f"joint '{self._first(fast)}' exceeds its "
                             "velocity limit")

    def check_tracking(self, q_d: np.ndarray, q: np.ndarray) -> None:
        """Reference q_d and measured q [rad], shape (n,)."""
        if tracking_within_limit(q_d, q, self._tracking_limit):
            return
        within = np.abs(q_d - q) <= self.tracking_error_limit
        raise SafetyStop("tracking_error", f"joint '{self._first(~within)}' tracking error "
                         "exceeds its limit")

    def clamp(self, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Command [N·m] clamped to the torque limits, and which joints the clamp changed (bool,
        shape (n,): the joints whose applied torque sits at its limit). Non-finite → SafetyStop."""
        if not math.isfinite(tau.sum()):
            raise SafetyStop("nonfinite", "non-finite torque command")
        clamped = np.minimum(np.maximum(tau, -self.torque_limit), self.torque_limit)
        return clamped, clamped != tau
