"""Generalised-momentum observer (De Luca et al.; Haddadin, De Luca, Albu-Schäffer, T-RO 2017).

    p = M(q)q̇,   ṗ = τ + d + Cᵀ(q, q̇)q̇ − g(q)      (uses Ṁ = C + Cᵀ, Christoffel C)
    r = K_O [p − p(0) − ∫(τ + Cᵀq̇ − g + r) dt]   ⇒   ṙ = K_O (d − r)

a decoupled first-order filter of d per joint: no q̈, no M⁻¹. Discrete: the integral advances by
the measured interval Δt with the previous sample's torque and state (forward Euler), stable for
K_O·Δt < 2 (at 40 Hz: Δt < 8 ms; a longer stall is a named stop before it gets here).
Parameter: bandwidth_hz [Hz] (per joint), K_O = 2π·bandwidth_hz.
"""

from __future__ import annotations

import math
from typing import ClassVar

import numpy as np

from autarep_hw.model import DynamicsTerms
from autarep_hw.observers import Observer


class MomentumObserver(Observer):
    name = "momentum"
    PARAMS: ClassVar[dict[str, float]] = {"bandwidth_hz": 40.0}

    @staticmethod
    def _beta(terms: DynamicsTerms) -> np.ndarray:
        """Cᵀ(q, q̇)q̇ − g(q) [N·m] (Christoffel C)."""
        return terms.qd.dot(terms.coriolis) - terms.gravity        # q̇ᵀC = (Cᵀq̇)ᵀ

    def reset(self, terms: DynamicsTerms) -> np.ndarray:
        self.k_o = 2 * math.pi * self.params["bandwidth_hz"]
        self.p0 = terms.mass.dot(terms.qd)
        self.integral = np.zeros(self.robot.nq)
        self.beta_prev = self._beta(terms)
        self.d_hat = np.zeros(self.robot.nq)
        return self.d_hat

    def update(self, terms: DynamicsTerms, tau_applied: np.ndarray, dt: float) -> np.ndarray:
        self.integral += dt * (tau_applied + self.beta_prev + self.d_hat)
        p = terms.mass.dot(terms.qd)
        self.d_hat = self.k_o * (p - self.p0 - self.integral)     # a new array each period
        self.beta_prev = self._beta(terms)
        return self.d_hat
