"""Nonlinear disturbance observer (Chen et al., IEEE TIE 2000; n-DOF: Mohammadi et al., CEP 2013).

    d̂ = z + p(q̇),  p = X⁻¹q̇,  ż = −L z + L (C q̇ + g − τ − p),  L = X⁻¹ M⁻¹(q)

so that d/dt d̂ = L (d − d̂) without any q̈. Here X⁻¹ = 2π·bandwidth_hz·diag(M(q_start)) (diagonal,
positive), which gives every joint the same convergence rate ≈ 2π·bandwidth_hz at the start pose.
(The notes' scalar X⁻¹ = ½(ξ + 2βσ)I would give a 1 N·m wrist a rate fifty times its shoulder's.)

Discrete step, implicit Euler (stable for any LΔt):
    z⁺ = (I + LΔt)⁻¹ [z + LΔt w],   w = C q̇ + g − τ − p
Since (I + LΔt) = (M + ΔtX⁻¹) M⁻¹, this is exactly
    z⁺ = w + M (M + ΔtX⁻¹)⁻¹ (z − w),
and M + ΔtX⁻¹ is the mass matrix of the same arm with armature increased by Δt·X⁻¹: one ABA on
that augmented model (zero velocity, zero gravity) applies its inverse. No M⁻¹, no solve. Δt is
the measured time between samples; the augmented armature is re-set when it differs from the
last one (in lockstep, never).
Parameter: bandwidth_hz [Hz] (per joint).
"""

from __future__ import annotations

import math
from typing import ClassVar

import numpy as np
import pinocchio as pin

from autarep_hw.model import DynamicsTerms
from autarep_hw.observers import Observer


class NonlinearObserver(Observer):
    name = "ndob"
    PARAMS: ClassVar[dict[str, float]] = {"bandwidth_hz": 40.0}
    BANDWIDTHS = ("bandwidth_hz",)

    def reset(self, terms: DynamicsTerms) -> np.ndarray:
        self.x_inv = 2 * math.pi * self.params["bandwidth_hz"] * terms.mass.diagonal()  # [N·m·s]
        augmented = self.robot.pin_model.copy()
        augmented.gravity = pin.Motion.Zero()
        self._augmented, self._augmented_data = augmented, augmented.createData()
        self._set_step(self.dt)
        self._zero = np.zeros(self.robot.nq)
        self.z = -self.x_inv * terms.qd
        self.d_hat = np.zeros(self.robot.nq)
        return self.d_hat.copy()

    def _set_step(self, dt: float) -> None:
        """Armature of the augmented model for a step of dt [s]: M + Δt·X⁻¹."""
        self._augmented.armature = self.robot.pin_model.armature + dt * self.x_inv
        self._step_dt = dt

    def update(self, terms: DynamicsTerms, tau_applied: np.ndarray, dt: float) -> np.ndarray:
        if dt != self._step_dt:
            self._set_step(dt)
        p = self.x_inv * terms.qd
        w = terms.nonlinear - tau_applied - p
        y = pin.aba(self._augmented, self._augmented_data, terms.q, self._zero, self.z - w)
        self.z = w + terms.mass.dot(y)
        self.d_hat = self.z + p                 # a new array each period
        return self.d_hat
