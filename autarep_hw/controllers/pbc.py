"""Passivity-based control, Slotine–Li (paper eq. 16–20 in the standard form of the notes).

    q̇_r = q̇_d + λe,  q̈_r = q̈_d + λė,  s = q̇ − q̇_r = −(ė + λe)
    τ = M(q) q̈_r + C(q, q̇) q̇_r + g(q) − K_d s,   K_d = kd · diag(M(q))

V = ½ sᵀMs gives V̇ = −sᵀK_d s with the Christoffel C (Ṁ − 2C skew). K_d is diagonal positive, so
the proof holds; scaling it by diag(M) makes one kd [1/s] right for every joint.

Gains: lambda [1/s], kd [1/s].

Defaults at the period Δt: the error obeys ṡ ≈ −kd·s, sampled with one period of delay
(s⁺ = s − kd·Δt·s⁻), and ``defaults`` keeps kd·Δt ≤ MAX_DAMPING_STEP: the shipped kd down to
250 Hz, 80 at 200 Hz, 40 at 100 Hz. λ (30 1/s, 0.3 of a period at 100 Hz) stays.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from autarep_hw.controllers import Controller
from autarep_hw.model import DynamicsTerms


class PassivityBased(Controller):
    name = "pbc"
    GAINS: ClassVar[dict[str, float]] = {"lambda": 30.0, "kd": 100.0}
    # kd·Δt at most this: a grid at 100 and 200 Hz (docs/rates.md) put the smallest errors at
    # kd·Δt 0.35–0.5; at 1.0 (100 Hz, the shipped kd) the runs stop on collision or track 10 %
    MAX_DAMPING_STEP = 0.4

    @classmethod
    def defaults(cls, dt: float) -> dict[str, float]:
        gains = dict(cls.GAINS)
        gains["kd"] = min(gains["kd"], cls.MAX_DAMPING_STEP / dt)
        return gains

    def torque(self, terms: DynamicsTerms, q_d: np.ndarray, qd_d: np.ndarray,
               qdd_d: np.ndarray) -> np.ndarray:
        lam, kd = self.gains["lambda"], self.gains["kd"]
        e, e_dot = q_d - terms.q, qd_d - terms.qd
        qd_r = qd_d + lam * e
        qdd_r = qdd_d + lam * e_dot
        s = terms.qd - qd_r
        m = terms.mass
        return m.dot(qdd_r) + terms.coriolis.dot(qd_r) + terms.gravity - kd * m.diagonal() * s
