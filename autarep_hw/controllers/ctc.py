"""Computed-torque control (baseline): τ = M(q)(q̈_d + K_d ė + K_p e) + C(q, q̇)q̇ + g(q).

Gains: kp [1/s²], kd [1/s]. Defaults place both error poles at −20 rad/s (kp = ω², kd = 2ω).
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from autarep_hw.controllers import Controller
from autarep_hw.model import DynamicsTerms


class ComputedTorque(Controller):
    name = "ctc"
    GAINS: ClassVar[dict[str, float]] = {"kp": 400.0, "kd": 40.0}

    def torque(self, terms: DynamicsTerms, q_d: np.ndarray, qd_d: np.ndarray,
               qdd_d: np.ndarray) -> np.ndarray:
        accel = qdd_d + self.gains["kd"] * (qd_d - terms.qd) + self.gains["kp"] * (q_d - terms.q)
        return terms.mass.dot(accel) + terms.nonlinear
