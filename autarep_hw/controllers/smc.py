"""Sliding-mode control, paper eq. 14–15, with the stabilising sign and gains inside M(q).

    S = ė + λe + I∫e                                        [rad/s]
    τ = M(q)[q̈_d + λė + I e + k·sw(S/φ) + ζS] + C(q, q̇)q̇ + g(q)

With e = q_d − q the closed loop is Ṡ = −k·sw(S/φ) − ζS − M⁻¹d: the switching and reaching terms
enter with a plus sign (eq. 15 prints a minus, which pushes the wrong way for this S; see
control-notes.md). sw = sign (the paper, chatters), sat or tanh (boundary layer φ).

Gains: lambda [1/s], integral [1/s²], k [rad/s²], zeta [1/s], phi [rad/s].
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from autarep_hw.controllers import Controller
from autarep_hw.model import DynamicsTerms


class SlidingMode(Controller):
    name = "smc"
    GAINS: ClassVar[dict[str, float]] = {"lambda": 40.0, "integral": 400.0, "k": 40.0,
                                         "zeta": 30.0, "phi": 0.2}
    CHOICES: ClassVar[dict[str, tuple[str, ...]]] = {"switching": ("sat", "tanh", "sign")}

    def reset(self, q: np.ndarray) -> None:
        super().reset(q)
        g = self.gains
        self.lam, self.i_gain, self.zeta, self.k = g["lambda"], g["integral"], g["zeta"], g["k"]
        self.neg_k = -self.k
        self.inv_phi = 1.0 / np.maximum(g["phi"], 1e-12)           # [s/rad]
        self.k_over_phi = self.k * self.inv_phi                    # slope of k·sat(S/φ) [1/s]

    def torque(self, terms: DynamicsTerms, q_d: np.ndarray, qd_d: np.ndarray,
               qdd_d: np.ndarray) -> np.ndarray:
        e, e_dot = q_d - terms.q, qd_d - terms.qd
        self.error = e
        s = e_dot + self.lam * e + self.i_gain * self.integral              # S [rad/s]
        mode = self.choices["switching"]
        if mode == "sat":                                                   # k·sw(S/φ)
            switch = np.minimum(np.maximum(s * self.k_over_phi, self.neg_k), self.k)
        elif mode == "tanh":
            switch = self.k * np.tanh(s * self.inv_phi)
        else:
            switch = self.k * np.sign(s)
        accel = qdd_d + self.lam * e_dot + self.i_gain * e + self.zeta * s + switch
        return terms.mass.dot(accel) + terms.nonlinear     # .dot: cheaper than @
