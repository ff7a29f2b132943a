"""PID with gravity compensation (baseline): τ = J (K_p e + K_i ∫e + K_d ė) + g(q).

J = diag(M(q_start)), each joint's nominal inertia at the start pose [kg·m²], so the gains are in
acceleration units: kp [1/s²], ki [1/s³], kd [1/s]. Defaults place the three poles of each
decoupled joint at −15 rad/s (kd = 3ω, kp = 3ω², ki = ω³). Anti-windup by conditional integration.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from autarep_hw.controllers import Controller
from autarep_hw.model import DynamicsTerms


class PIDGravity(Controller):
    name = "pid"
    GAINS: ClassVar[dict[str, float]] = {"kp": 675.0, "ki": 3375.0, "kd": 45.0}

    def reset(self, q: np.ndarray) -> None:
        super().reset(q)
        self.inertia = np.diag(self.robot.mass_matrix(q))

    def torque(self, terms: DynamicsTerms, q_d: np.ndarray, qd_d: np.ndarray,
               qdd_d: np.ndarray) -> np.ndarray:
        g = self.gains
        e = self.error = q_d - terms.q
        accel = g["kp"] * e + g["ki"] * self.integral + g["kd"] * (qd_d - terms.qd)
        return self.inertia * accel + terms.gravity
