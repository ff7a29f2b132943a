"""The paper's disturbance observer (eq. 25–26): inverse dynamics on a measured q̈, then a low-pass.

    q̈_k ≈ (q̇_k − q̇_{k−1}) / Δt_k                (Δt_k: the measured time between the samples)
    τ̂  = M(q)q̈ + C(q, q̇)q̇ + g(q)             (eq. 25, on the nominal model)
    d̂  = LPF(τ̂ − τ_applied)                   (eq. 26; first order, cut-off ``cutoff_hz``,
                                                discretised exactly for a held input over Δt_k)

Double differentiation of encoder counts makes q̈ noisy: the cut-off trades noise for bandwidth.
Parameter: cutoff_hz [Hz] (per joint).
"""

from __future__ import annotations

import math
from typing import ClassVar

import numpy as np

from autarep_hw.model import DynamicsTerms
from autarep_hw.observers import Observer


class PaperObserver(Observer):
    name = "paper"
    PARAMS: ClassVar[dict[str, float]] = {"cutoff_hz": 40.0}
    BANDWIDTHS = ("cutoff_hz",)

    def reset(self, terms: DynamicsTerms) -> np.ndarray:
        self.alpha = self._alpha(self.dt)                               # at the nominal period
        self.qd_prev = terms.qd           # terms are read-only: keeping the array is safe
        self.d_hat = np.zeros(self.robot.nq)
        return self.d_hat

    def _alpha(self, dt: float) -> np.ndarray:
        return 1.0 - np.exp(-2 * math.pi * self.params["cutoff_hz"] * dt)

    def update(self, terms: DynamicsTerms, tau_applied: np.ndarray, dt: float) -> np.ndarray:
        qdd = (terms.qd - self.qd_prev) * (1.0 / dt)
        self.qd_prev = terms.qd
        raw = terms.mass.dot(qdd) + terms.nonlinear - tau_applied     # eq. 25 − τ
        alpha = self.alpha if dt == self.dt else self._alpha(dt)
        self.d_hat = self.d_hat + alpha * (raw - self.d_hat)        # a new array each period
        return self.d_hat
