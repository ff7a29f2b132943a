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


class SlidingMode(Controller):
    name = "smc"
    GAINS: ClassVar[dict[str, float]] = {"lambda": 40.0, "integral": 400.0, "k": 40.0,
                                         "zeta": 30.0, "phi": 0.2}
    CHOICES: ClassVar[dict[str, tuple[str, ...]]] = {"switching": ("sat", "tanh", "sign")}

    def reset(self, q: np.ndarray) -> None:
        super().reset(q)
        g = self.gains
        self.inv_phi = 1.0 / np.maximum(g["phi"], 1e-12)           # [s/rad]
        # accel = q̈_d + λė + Ie + ζS + k·sw, with S expanded: coefficients of ė, e and ∫e
        self.c_e_dot = g["lambda"] + g["zeta"]
        self.c_e = g["integral"] + g["zeta"] * g["lambda"]
        self.c_int = g["zeta"] * g["integral"]
        self.lam, self.i_gain, self.k = g["lambda"], g["integral"], g["k"]

    def torque(self, q: np.ndarray, qd: np.ndarray, q_d: np.ndarray, qd_d: np.ndarray,
               qdd_d: np.ndarray) -> np.ndarray:
        e, e_dot = q_d - q, qd_d - qd
        self.error = e
        s = e_dot + self.lam * e + self.i_gain * self.integral              # S [rad/s]
        mode = self.choices["switching"]
        if mode == "sign":
            switch = np.sign(s)
        elif mode == "sat":
            switch = np.minimum(np.maximum(s * self.inv_phi, -1.0), 1.0)
        else:
            switch = np.tanh(s * self.inv_phi)
        accel = (qdd_d + self.c_e_dot * e_dot + self.c_e * e + self.c_int * self.integral
                 + self.k * switch)
        r = self.robot
        return r.mass_matrix(q).dot(accel) + r.nonlinear_effects(q, qd)   # .dot: cheaper than @
