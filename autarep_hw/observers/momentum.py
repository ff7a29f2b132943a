"""Generalised-momentum observer (De Luca et al.; Haddadin, De Luca, Albu-Schäffer, T-RO 2017).

    p = M(q)q̇,   ṗ = τ + d + Cᵀ(q, q̇)q̇ − g(q)      (uses Ṁ = C + Cᵀ, Christoffel C)
    r = K_O [p − p(0) − ∫(τ + Cᵀq̇ − g + r) dt]   ⇒   ṙ = K_O (d − r)

a decoupled first-order filter of d per joint: no q̈, no M⁻¹. Discrete, over the measured
interval Δt between two samples: the momentum balance gives the mean disturbance the interval
saw, d_Δ = (p_k − p_{k−1})/Δt − τ̄ − β_{k−1} (τ̄ the mean torque that acted over the interval,
β = Cᵀq̇ − g at the previous sample), and the filter takes it exactly for a held input:

    r_k = r_{k−1} + (1 − e^{−K_O Δt}) (d_Δ − r_{k−1})

which is the integral form above with forward Euler's K_O·Δt replaced by 1 − e^{−K_O·Δt}: the
same for a short Δt, and stable for any — a lost frame or skipped periods make a 5–45 ms
interval, where K_O·Δt passed 2 and the Euler step swung d̂ from one sign to the other
(docs/safety.md, "A lost frame, a stalled host"). Parameter: bandwidth_hz [Hz] (per joint),
K_O = 2π·bandwidth_hz; the default 46 Hz gives at 1 kHz the gain (0.251) the Euler step had
with its former default of 40 Hz, so Table 1 keeps its figures.
"""

from __future__ import annotations

import math
from typing import ClassVar

import numpy as np

from autarep_hw.model import DynamicsTerms
from autarep_hw.observers import Observer


class MomentumObserver(Observer):
    name = "momentum"
    PARAMS: ClassVar[dict[str, float]] = {"bandwidth_hz": 46.0}
    BANDWIDTHS = ("bandwidth_hz",)

    @staticmethod
    def _beta(terms: DynamicsTerms) -> np.ndarray:
        """Cᵀ(q, q̇)q̇ − g(q) [N·m] (Christoffel C)."""
        return terms.qd.dot(terms.coriolis) - terms.gravity        # q̇ᵀC = (Cᵀq̇)ᵀ

    def _gain(self, dt: float) -> np.ndarray:
        """1 − e^{−K_O·Δt}, shape (n,) (or a scalar)."""
        return -np.expm1(-self.k_o * dt)

    def reset(self, terms: DynamicsTerms) -> np.ndarray:
        self.k_o = 2 * math.pi * np.asarray(self.params["bandwidth_hz"], dtype=float)
        self.gain = self._gain(self.dt)                      # at the nominal period
        self.p_prev = terms.mass.dot(terms.qd)
        self.beta_prev = self._beta(terms)
        self.d_hat = np.zeros(self.robot.nq)
        return self.d_hat

    def update(self, terms: DynamicsTerms, tau_applied: np.ndarray, dt: float) -> np.ndarray:
        p = terms.mass.dot(terms.qd)
        d_interval = (p - self.p_prev) * (1.0 / dt) - tau_applied - self.beta_prev
        gain = self.gain if dt == self.dt else self._gain(dt)
        self.d_hat = self.d_hat + gain * (d_interval - self.d_hat)   # a new array each period
        self.p_prev = p
        self.beta_prev = self._beta(terms)
        return self.d_hat
