"""Disturbance observers: estimate the lumped input-side disturbance d [N·m], shape (n,),

    M(q)q̈ + C(q, q̇)q̇ + g(q) = τ + d,   d = τ_d − f(q̇) + model error,

so the loop cancels it with τ = τ_ctrl − d̂. Pure: ``reset(terms)`` at the first period, then
``update(terms, tau_applied, dt)`` at every later sample with that sample's measured state and the
model evaluated there (``terms``: q, q̇, M, C, g, shared with the controller), the torque that
acted on the arm since the previous sample (after saturation), and the measured time dt [s]
between the two samples (the nominal period in lockstep; in real time the device's clock, so an
interval stretched by a stall is integrated as long as it really was). The returned d̂ is a new
array each period that the observer never mutates afterwards (callers must not mutate it
either). Gains act per joint with the same bandwidth, so observers compare fairly.

The default bandwidth follows the period: at most 1/(2π·Δt), i.e. K·Δt ≤ 1 with K = 2π·bandwidth
(``MAX_BANDWIDTH_STEP``): the estimate's time constant no shorter than one period. Each observer
is stable alone at any K·Δt (exact or implicit discretisation), but its estimate is fed back one
period late through the law (τ = τ_ctrl − d̂), and that loop rings and swings d̂ towards the
collision bound once K·Δt passes about 1.5 (at 200 Hz the momentum observer's 46 Hz is 1.45;
docs/rates.md has the measurements). At 1 kHz the cap is 159 Hz, above every default.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from autarep_hw import schema

# K·Δt at most this for a default bandwidth (K = 2π·bandwidth [rad/s], Δt the period [s])
MAX_BANDWIDTH_STEP = 1.0

if TYPE_CHECKING:     # not at run time: `autarep --help` lists the kinds without Pinocchio
    from autarep_hw.model import DynamicsTerms, RobotModel


class Observer(ABC):
    """Base: validated parameters from a table (defaults in ``PARAMS``)."""

    PARAMS: ClassVar[dict[str, float]] = {}
    # the keys of PARAMS that are a bandwidth [Hz], capped by the period in ``defaults``
    BANDWIDTHS: ClassVar[tuple[str, ...]] = ()
    name: ClassVar[str] = ""

    @classmethod
    def defaults(cls, dt: float) -> dict[str, float]:
        """The default parameters at the sample period dt [s]: ``PARAMS`` with each bandwidth
        at most MAX_BANDWIDTH_STEP / (2π·dt) [Hz]."""
        cap = MAX_BANDWIDTH_STEP / (2 * math.pi * dt)
        return {k: min(v, cap) if k in cls.BANDWIDTHS else v for k, v in cls.PARAMS.items()}

    def __init__(self, robot: RobotModel, dt: float, params: Mapping[str, Any] | None = None,
                 where: str = "[observer]") -> None:
        table = dict(params or {})
        schema.check_keys(table, set(self.PARAMS), where)
        self.robot = robot.clone()
        self.dt = dt
        self.params = {k: schema.per_joint(table.get(k, v), k, where, robot.nq, positive=True)
                       for k, v in self.defaults(dt).items()}
        self.d_hat = np.zeros(robot.nq)

    def describe(self) -> dict[str, Any]:
        return {"type": self.name, **{k: v.tolist() for k, v in self.params.items()}}

    @abstractmethod
    def reset(self, terms: DynamicsTerms) -> np.ndarray:
        """Start at the measured state of ``terms``; returns d̂ = 0."""

    @abstractmethod
    def update(self, terms: DynamicsTerms, tau_applied: np.ndarray, dt: float) -> np.ndarray:
        """New estimate d̂ [N·m] from this sample's state, the torque applied since the previous
        sample and the time dt [s] > 0 between the two."""


class NoObserver(Observer):
    name = "none"

    def reset(self, terms: DynamicsTerms) -> np.ndarray:
        return self.d_hat

    def update(self, terms: DynamicsTerms, tau_applied: np.ndarray, dt: float) -> np.ndarray:
        return self.d_hat


KINDS = ("none", "paper", "ndob", "momentum")


def observer_class(kind: str) -> type[Observer]:
    from autarep_hw.observers.momentum import MomentumObserver
    from autarep_hw.observers.ndob import NonlinearObserver
    from autarep_hw.observers.paper import PaperObserver
    classes: dict[str, type[Observer]] = {"none": NoObserver, "paper": PaperObserver,
                                          "ndob": NonlinearObserver, "momentum": MomentumObserver}
    return classes[kind]
