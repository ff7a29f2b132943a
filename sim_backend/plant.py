"""The "true" arm of the simulation: the robot model changed by the ``[plant]`` table.

    M_p(q) q̈ + C_p(q, q̇) q̇ + g_p(q) = sat(τ) + τ_dist(t) − f(q̇) + τ_stop(q, q̇)

- M_p, C_p, g_p: the model with link masses/inertias × ``mass_scale`` (armature unchanged).
- sat: each joint's torque limit. f(q̇) = coulomb·tanh(q̇ / 0.02 rad/s) + viscous·q̇ (Coulomb
  friction smoothed over ±0.02 rad/s so the 1 kHz RK4 step stays stable at zero speed).
- τ_stop: mechanical stops at the joint limits, a one-sided spring-damper whose stiffness is set
  per joint from its inertia at q0 for a 40 Hz contact mode (ζ = 0.7), so the stop is stiff but
  resolved by the integrator at 1 kHz.
- Integration: one classical RK4 step per control period with τ and τ_dist held (zero-order
  hold, like a PWM amplifier updated once per period). RK4 keeps the energy drift of the
  frictionless arm far below 0.1 % over 5 s at 1 kHz (tests/test_sim_backend.py).

The lumped disturbance the nominal model sees, d_true = M(q)q̈ + C(q,q̇)q̇ + g(q) − sat(τ) with the
true q̈ at the start of the period, is kept so observers can be scored.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import pinocchio as pin

from autarep_hw import schema
from autarep_hw.model import RobotModel
from sim_backend.disturbance import Disturbance, total

FRICTION_SMOOTHING_RAD_S = 0.02
STOP_FREQUENCY_HZ = 40.0
STOP_DAMPING_RATIO = 0.7

PLANT_KEYS = ("mass_scale", "coulomb_nm", "viscous_nm_s", "encoder_counts_per_rev",
              "encoder_offset_rad", "direction", "q0", "seed", "noise_rad")


@dataclass(frozen=True)
class PlantParams:
    """How the simulated arm differs from the model. Arrays have shape (n,).

    Defaults: nominal masses (scale 1), the robot file's nominal friction and encoder counts,
    zero encoder offset, direction +1, q0 = 0 (home), seed 0, no measurement noise.
    ``encoder_counts_per_rev = 0`` means an ideal (unquantised) encoder.
    """

    mass_scale: np.ndarray
    coulomb_nm: np.ndarray
    viscous_nm_s: np.ndarray
    encoder_counts_per_rev: np.ndarray
    encoder_offset_rad: np.ndarray
    direction: np.ndarray
    q0: np.ndarray
    seed: int
    noise_rad: np.ndarray

    @classmethod
    def from_dict(cls, table: Mapping[str, Any], robot: RobotModel,
                  where: str = "[plant]") -> PlantParams:
        table = schema.as_table(table, where)
        schema.check_keys(table, PLANT_KEYS, where)
        n = robot.nq

        def get(key: str, default: Any, **kw: Any) -> np.ndarray:
            return schema.per_joint(table.get(key, default), key, where, n, **kw)

        cpr = table.get("encoder_counts_per_rev", [int(c) for c in
                                                   robot.drive.encoder_counts_per_rev])
        cpr_list = cpr if isinstance(cpr, list) else [cpr] * n
        counts = np.array([schema.integer(c, "encoder_counts_per_rev", where, minimum=0)
                           for c in cpr_list])
        if counts.shape != (n,):
            raise schema.ConfigError(f"{where}: key 'encoder_counts_per_rev' needs {n} values")
        direction = get("direction", 1.0)
        if not np.all(np.isin(direction, (-1.0, 1.0))):
            raise schema.ConfigError(f"{where}: key 'direction' must be +1 or -1 per joint")
        q0 = get("q0", 0.0)
        outside = np.flatnonzero((q0 < robot.lower) | (q0 > robot.upper))
        if outside.size:
            j = outside[0]
            raise schema.ConfigError(f"{where}: key 'q0': {robot.joint_names[j]} = {q0[j]} rad "
                                     f"is outside [{robot.lower[j]}, {robot.upper[j]}]")
        return cls(
            mass_scale=get("mass_scale", 1.0, positive=True),
            coulomb_nm=get("coulomb_nm", list(robot.drive.coulomb_nm), minimum=0.0),
            viscous_nm_s=get("viscous_nm_s", list(robot.drive.viscous_nm_s), minimum=0.0),
            encoder_counts_per_rev=counts,
            encoder_offset_rad=get("encoder_offset_rad", 0.0),
            direction=direction,
            q0=q0,
            seed=schema.integer(table.get("seed", 0), "seed", where, minimum=0),
            noise_rad=get("noise_rad", 0.0, minimum=0.0),
        )


class ArmPlant:
    """State (q [rad], v [rad/s], t [s]) of the true arm and its RK4 step.

    The step works on x = [q, v] (shape (2n,)) with in-place NumPy operations: at n = 5 every
    NumPy call costs about as much as Pinocchio's ABA itself, so fewer calls is faster.
    """

    def __init__(self, robot: RobotModel, params: PlantParams,
                 disturbances: list[Disturbance]) -> None:
        self.nominal = robot.clone()
        self.true = robot.with_mass_scale(params.mass_scale)
        self.params = params
        self.disturbances = disturbances
        self.rng = np.random.default_rng(params.seed)
        self.n = n = robot.nq
        self.x = np.concatenate([params.q0.astype(float), np.zeros(n)])
        self.t = 0.0
        self.torque_limit = robot.torque_limit.copy()
        self.d_true = np.zeros(n)
        self.tau_applied = np.zeros(n)
        m_diag = np.diag(self.true.mass_matrix(params.q0))
        omega = 2 * math.pi * STOP_FREQUENCY_HZ
        self._stop_k = m_diag * omega**2                         # N·m/rad
        self._stop_c = 2 * STOP_DAMPING_RATIO * m_diag * omega   # N·m·s/rad
        self._model, self._data = self.true.pin_model, self.true.data
        self._lower, self._upper = self.true.lower, self.true.upper
        self._inv_smoothing = 1.0 / FRICTION_SMOOTHING_RAD_S
        self._neg_coulomb, self._neg_viscous = -params.coulomb_nm, -params.viscous_nm_s
        cpr = params.encoder_counts_per_rev.astype(float)
        self._counts_per_rad = cpr / (2 * math.pi)
        self._rad_per_count = np.where(cpr > 0, 2 * math.pi / np.maximum(cpr, 1.0), 0.0)
        self._quantised = cpr > 0
        self._noisy = bool(np.any(params.noise_rad > 0))

    @property
    def q(self) -> np.ndarray:
        """True joint angles [rad], shape (n,) (a view of the state)."""
        return self.x[: self.n]

    @property
    def v(self) -> np.ndarray:
        """True joint velocities [rad/s], shape (n,) (a view of the state)."""
        return self.x[self.n :]

    def _derivative(self, x: np.ndarray, tau_in: np.ndarray) -> np.ndarray:
        """ẋ = [v, q̈] at x under input torque tau_in [N·m] plus friction and stops."""
        n = self.n
        q, v = x[:n], x[n:]
        tau = np.tanh(v * self._inv_smoothing)
        tau *= self._neg_coulomb
        tau += self._neg_viscous * v
        tau += tau_in
        penetration = np.maximum(q, self._lower)
        np.minimum(penetration, self._upper, out=penetration)
        penetration -= q                   # > 0 below the lower stop, < 0 above the upper one
        if penetration.any():
            side = np.sign(penetration)    # the stop only pushes the joint out, never pulls
            tau += side * np.maximum(side * (self._stop_k * penetration - self._stop_c * v), 0.0)
        out = np.empty(2 * n)
        out[:n] = v
        out[n:] = pin.aba(self._model, self._data, q, v, tau)
        return out

    def step(self, tau: np.ndarray, dt: float) -> None:
        """Hold tau [N·m] (saturated here) and the disturbance for dt [s]; advance the state."""
        tau_sat = np.minimum(np.maximum(tau, -self.torque_limit), self.torque_limit)
        tau_in = tau_sat + total(self.disturbances, self.t, self.rng, self.n) \
            if self.disturbances else tau_sat
        x = self.x
        k1 = self._derivative(x, tau_in)
        n = self.n
        self.d_true = self.nominal.inverse_dynamics(x[:n], x[n:], k1[n:]) - tau_sat
        self.tau_applied = tau_sat
        k2 = self._derivative(x + (0.5 * dt) * k1, tau_in)
        k3 = self._derivative(x + (0.5 * dt) * k2, tau_in)
        k4 = self._derivative(x + dt * k3, tau_in)
        k2 += k3
        k2 *= 2.0
        k1 += k2
        k1 += k4
        k1 *= dt / 6.0
        self.x = x + k1
        self.t += dt

    def encoder_angle(self) -> np.ndarray:
        """Raw encoder angle [rad] = direction·q + offset, quantised and with noise."""
        p = self.params
        raw = p.direction * self.q + p.encoder_offset_rad
        if self._noisy:
            raw += p.noise_rad * self.rng.standard_normal(self.n)
        if not self._quantised.any():
            return raw
        quantised = np.floor(raw * self._counts_per_rad) * self._rad_per_count
        return quantised if self._quantised.all() else np.where(self._quantised, quantised, raw)

    def energy(self) -> float:
        """Total mechanical energy T + U [J] of the true arm."""
        return self.true.kinetic_energy(self.q, self.v) + self.true.potential_energy(self.q)
