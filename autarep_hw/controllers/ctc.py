"""Computed-torque control (baseline): τ = M(q)(q̈_d + K_d ė + K_p e) + C(q, q̇)q̇ + g(q).

Gains: kp [1/s²], kd [1/s]. Defaults place both error poles at −20 rad/s (kp = ω², kd = 2ω).
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from autarep_hw.controllers import Controller


class ComputedTorque(Controller):
    name = "ctc"
    GAINS: ClassVar[dict[str, float]] = {"kp": 400.0, "kd": 40.0}

    def torque(self, q: np.ndarray, qd: np.ndarray, q_d: np.ndarray, qd_d: np.ndarray,
               qdd_d: np.ndarray) -> np.ndarray:
        accel = qdd_d + self.gains["kd"] * (qd_d - qd) + self.gains["kp"] * (q_d - q)
        r = self.robot
        return r.mass_matrix(q).dot(accel) + r.nonlinear_effects(q, qd)
