"""Control laws: pure functions of the measured state and the reference, arrays in, arrays out.

Each controller gets the robot model at construction (and clones its own Pinocchio Data) and the
control period dt [s]. ``torque(terms, q_d, qd_d, qdd_d)`` returns τ_ctrl [N·m], shape (n,), from
the measured state and the model evaluated there (``terms``: q, q̇, M, C, g of this period, shared
with the observer) and the reference q_d [rad], q̇_d [rad/s], q̈_d [rad/s²];
``commit(saturated, dt)`` then tells it which joints' *applied* torque (after DO compensation and
the safety clamp) sat at its limit, and advances the integral of the others by the measured time
dt [s] since the previous sample (anti-windup on what the
arm really got, not on τ_ctrl — with a DO cancelling most of the load, τ_ctrl can be small while
the applied torque is saturated).
Sign convention everywhere: tracking error e = q_d − q, ė = q̇_d − q̇.

Gains are in *acceleration units* and act inside M(q)[…] (or, for PID, are multiplied by each
joint's nominal inertia M_ii at the start pose), so one set of numbers suits a 20 N·m shoulder and
a 1 N·m wrist roll alike.

The defaults follow the period: ``defaults(dt)`` is ``GAINS`` where the period does not limit
them, and a law whose loop gain times Δt would pass what a sampled loop with one period of delay
carries scales its fast gains down below a break rate its module names (docs/rates.md). A gain the
experiment file sets is used as set, at any rate.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from autarep_hw import schema

if TYPE_CHECKING:     # not at run time: `autarep --help` lists the kinds without Pinocchio
    from autarep_hw.model import DynamicsTerms, RobotModel


class Controller(ABC):
    """Base: gains from a table (defaults in ``GAINS``), an integral with anti-windup."""

    GAINS: ClassVar[dict[str, float]] = {}
    CHOICES: ClassVar[dict[str, tuple[str, ...]]] = {}
    name: ClassVar[str] = ""

    def __init__(self, robot: RobotModel, dt: float, gains: Mapping[str, Any] | None = None,
                 where: str = "[controller]") -> None:
        table = dict(gains or {})
        schema.check_keys(table, set(self.GAINS) | set(self.CHOICES), where)
        self.robot = robot.clone()
        self.dt = dt
        self.gains = {k: schema.per_joint(table.get(k, v), k, where, robot.nq, minimum=0.0)
                      for k, v in self.defaults(dt).items()}
        self.choices = {k: schema.choice(table.get(k, v[0]), k, where, v)
                        for k, v in self.CHOICES.items()}
        self.integral = np.zeros(robot.nq)     # ∫e dt [rad·s]
        self.error = np.zeros(robot.nq)        # e of the last torque() call [rad]
        self.reset(np.zeros(robot.nq))

    @classmethod
    def defaults(cls, dt: float) -> dict[str, float]:
        """The default gains at the control period dt [s] (the keys of ``GAINS``)."""
        return dict(cls.GAINS)

    def reset(self, q: np.ndarray) -> None:
        """Start a run from pose q [rad]: clear the integral."""
        self.integral[:] = 0.0

    def commit(self, saturated: np.ndarray, dt: float) -> None:
        """After the torque of this period was applied: integrate the last error over dt [s]
        (the measured time since the previous sample) on every joint whose applied torque was
        not at its limit (``saturated``: bool, shape (n,)) — conditional-integration
        anti-windup."""
        np.add(self.integral, self.error * dt, out=self.integral, where=~saturated)

    def describe(self) -> dict[str, Any]:
        """Gains as plain lists, for summary.json and table1.json."""
        return {"type": self.name, **{k: v.tolist() for k, v in self.gains.items()},
                **self.choices}

    @abstractmethod
    def torque(self, terms: DynamicsTerms, q_d: np.ndarray, qd_d: np.ndarray,
               qdd_d: np.ndarray) -> np.ndarray: ...


def controller_class(kind: str) -> type[Controller]:
    from autarep_hw.controllers.ctc import ComputedTorque
    from autarep_hw.controllers.pbc import PassivityBased
    from autarep_hw.controllers.pid import PIDGravity
    from autarep_hw.controllers.smc import SlidingMode
    classes: dict[str, type[Controller]] = {"smc": SlidingMode, "pbc": PassivityBased,
                                            "ctc": ComputedTorque, "pid": PIDGravity}
    return classes[kind]


KINDS = ("smc", "pbc", "ctc", "pid")
