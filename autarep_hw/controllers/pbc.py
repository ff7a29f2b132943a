"""Passivity-based control, Slotine–Li (paper eq. 16–20 in the standard form of the notes).

    q̇_r = q̇_d + λe,  q̈_r = q̈_d + λė,  s = q̇ − q̇_r = −(ė + λe)
    τ = M(q) q̈_r + C(q, q̇) q̇_r + g(q) − K_d s,   K_d = kd · diag(M(q))

V = ½ sᵀMs gives V̇ = −sᵀK_d s with the Christoffel C (Ṁ − 2C skew). K_d is diagonal positive, so
the proof holds; scaling it by diag(M) makes one kd [1/s] right for every joint.

Gains: lambda [1/s], kd [1/s].
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from autarep_hw.controllers import Controller
from autarep_hw.model import DynamicsTerms


class PassivityBased(Controller):
    name = "pbc"
    GAINS: ClassVar[dict[str, float]] = {"lambda": 30.0, "kd": 100.0}

    def torque(self, terms: DynamicsTerms, q_d: np.ndarray, qd_d: np.ndarray,
               qdd_d: np.ndarray) -> np.ndarray:
        lam, kd = self.gains["lambda"], self.gains["kd"]
        e, e_dot = q_d - terms.q, qd_d - terms.qd
        qd_r = qd_d + lam * e
        qdd_r = qdd_d + lam * e_dot
        s = terms.qd - qd_r
        m = terms.mass
        return m.dot(qdd_r) + terms.coriolis.dot(qd_r) + terms.gravity - kd * m.diagonal() * s
