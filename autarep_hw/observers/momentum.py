"""Generalised-momentum observer (De Luca et al.; Haddadin, De Luca, Albu-Schäffer, T-RO 2017).

    p = M(q)q̇,   ṗ = τ + d + Cᵀ(q, q̇)q̇ − g(q)      (uses Ṁ = C + Cᵀ, Christoffel C)
    r = K_O [p − p(0) − ∫(τ + Cᵀq̇ − g + r) dt]   ⇒   ṙ = K_O (d − r)

a decoupled first-order filter of d per joint: no q̈, no M⁻¹. Discrete: the integral advances by
one period with the previous period's torque and state (forward Euler), stable for K_O·Δt < 2.
Parameter: bandwidth_hz [Hz] (per joint), K_O = 2π·bandwidth_hz.
"""

from __future__ import annotations

import math
from typing import ClassVar

import numpy as np

from autarep_hw.observers import Observer


class MomentumObserver(Observer):
    name = "momentum"
    PARAMS: ClassVar[dict[str, float]] = {"bandwidth_hz": 40.0}

    def _beta(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """Cᵀ(q, q̇)q̇ − g(q) [N·m] (Christoffel C: Pinocchio's computeCoriolisMatrix)."""
        r = self.robot
        return qd.dot(r.coriolis_matrix(q, qd)) - r.gravity(q)        # q̇ᵀC = (Cᵀq̇)ᵀ

    def reset(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        self.k_o = 2 * math.pi * self.params["bandwidth_hz"]
        self.p0 = self.robot.mass_matrix(q) @ qd
        self.integral = np.zeros(self.robot.nq)
        self.beta_prev = self._beta(q, qd)
        self.d_hat = np.zeros(self.robot.nq)
        return self.d_hat

    def update(self, q: np.ndarray, qd: np.ndarray, tau_applied: np.ndarray) -> np.ndarray:
        self.integral += self.dt * (tau_applied + self.beta_prev + self.d_hat)
        p = self.robot.mass_matrix(q).dot(qd)
        self.d_hat = self.k_o * (p - self.p0 - self.integral)     # a new array each period
        self.beta_prev = self._beta(q, qd)
        return self.d_hat
