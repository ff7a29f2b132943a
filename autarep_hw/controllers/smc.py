"""Sliding-mode control, paper eq. 14–15, with the stabilising sign and gains inside M(q).

    S = ė + λe + I∫e                                        [rad/s]
    τ = M(q)[q̈_d + λė + I e + k·sw(S/φ) + ζS] + C(q, q̇)q̇ + g(q)

With e = q_d − q the closed loop is Ṡ = −k·sw(S/φ) − ζS − M⁻¹d: the switching and reaching terms
enter with a plus sign (eq. 15 prints a minus, which pushes the wrong way for this S; see
control-notes.md). sw = sign (the paper, chatters), sat or tanh (boundary layer φ).

Gains: lambda [1/s], integral [1/s²], k [rad/s²], zeta [1/s], phi [rad/s].

Defaults at the period Δt: inside the boundary layer Ṡ = −a·S with a = ζ + k/φ (230 1/s with
the shipped gains). Sampled, with the torque of sample k acting until sample k + 1 and ė a
backward difference, S obeys about S⁺ = S − aΔt·S⁻ (z² − z + aΔt = 0): stable for aΔt < 1,
ringing on the way there. ``defaults`` scales ζ and k together so that aΔt ≤ MAX_REACHING_STEP:
the shipped gains down to 329 Hz, 0.61 × at 200 Hz, 0.30 × at 100 Hz. λ and the integral (poles
at 20 rad/s, 0.2 of a period at 100 Hz) and φ stay: the boundary layer's width is set against
S's encoder quantisation, which a longer period only lowers (one count per period is
Δq/Δt rad/s of ė). docs/rates.md has the measurements behind MAX_REACHING_STEP.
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
    # aΔt at most this (a = ζ + k/φ): a grid at 100 and 200 Hz (both scenarios of docs/rates.md,
    # the three observers) put the smallest errors at aΔt 0.6–0.8; from 1.0 runs chatter and stop
    MAX_REACHING_STEP = 0.7

    @classmethod
    def defaults(cls, dt: float) -> dict[str, float]:
        gains = dict(cls.GAINS)
        reaching = gains["zeta"] + gains["k"] / gains["phi"]                 # a [1/s]
        scale = min(1.0, cls.MAX_REACHING_STEP / (reaching * dt))
        gains["zeta"] *= scale
        gains["k"] *= scale
        return gains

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
