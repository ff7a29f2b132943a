"""The paper's disturbance observer (eq. 25–26): inverse dynamics on a measured q̈, then a low-pass.

    q̈_k ≈ (q̇_k − q̇_{k−1}) / Δt
    τ̂  = M(q)q̈ + C(q, q̇)q̇ + g(q)             (eq. 25, RNEA on the nominal model)
    d̂  = LPF(τ̂ − τ_applied)                   (eq. 26; first order, cut-off ``cutoff_hz``)

Double differentiation of encoder counts makes q̈ noisy: the cut-off trades noise for bandwidth.
Parameter: cutoff_hz [Hz] (per joint).
"""

from __future__ import annotations

import math
from typing import ClassVar

import numpy as np

from autarep_hw.observers import Observer


class PaperObserver(Observer):
    name = "paper"
    PARAMS: ClassVar[dict[str, float]] = {"cutoff_hz": 40.0}

    def reset(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        self.alpha = 1.0 - np.exp(-2 * math.pi * self.params["cutoff_hz"] * self.dt)
        self.qd_prev = np.array(qd, dtype=float)
        self.d_hat = np.zeros_like(self.qd_prev)
        return self.d_hat

    def update(self, q: np.ndarray, qd: np.ndarray, tau_applied: np.ndarray) -> np.ndarray:
        qdd = (qd - self.qd_prev) / self.dt
        self.qd_prev = np.array(qd, dtype=float)
        raw = self.robot.inverse_dynamics(q, qd, qdd) - tau_applied
        self.d_hat = self.d_hat + self.alpha * (raw - self.d_hat)   # a new array each period
        return self.d_hat
