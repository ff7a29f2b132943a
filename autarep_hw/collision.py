"""The collision residual: the part of the external torque that a collision makes and the arm's
own motion does not (docs/safety.md, "Collision detection").

A disturbance estimate d̂ carries everything the rigid-body model leaves out: an external
contact, but also the friction and the gear's load-dependent loss, the mass mismatch, a
scenario's own slow loads. A threshold on the control observer's d̂ must sit above all of them
(the default 0.9 τmax), which lets a person be pushed hard before the arm stops. The residual is
the collision detector of the literature (De Luca; Haddadin, De Luca, Albu-Schäffer, T-RO 2017):
a generalised-momentum observer of its own (BANDWIDTH_HZ: the same whichever observer the law
uses, or none), with what is known and what is slow taken out:

    d̂_c   = the momentum observer's estimate at BANDWIDTH_HZ (autarep_hw.observers.momentum)
    k_j   = −(F_c,j·tanh(q̇_j/ε) + F_v,j·q̇_j) − (1 − η_j)·|τ_j|·tanh(q̇_j/ε)     (ε = 0.02 rad/s)
    k̂     = k through the observer's own first-order filter
    r     = d̂_c − k̂ − b                                  (the residual, per joint [N·m])
    b     ← b + (1 − e^{−Δt/T_b})·r                       (the slow baseline, T_b = BASELINE_S)

F_c, F_v: the friction the calibration measured (else the robot file's nominal), η the robot
file's gear efficiency, τ the torque that acted (the backend's, else the last command). The
baseline follows what changes slower than T_b — a load carried, a mass error at a pose, a
scenario's 1 Hz disturbance, a drift — so r answers to a change of the external torque within
a few of the observer's time constants: a contact. ``[safety] collision_residual_nm`` (per
joint; ``autarep calibrate --steps collision`` measures it) bounds |r|; the check is armed
ARM_S after the run starts (the observer converges from zero in its first periods). A slow,
sustained push (a clamp closing over seconds) passes the baseline: the check of the control
observer's d̂ itself (``collision_threshold_nm``) stays for it.

What the model leaves out of a fast motion does not change slower than T_b: a 10 % mass error
is 10 % of M·q̈, and q̈ changes within milliseconds while a step is taken up (on the default
scenario's step the residual reaches 0.11–0.13 τmax on the shoulder and elbow there, 0.04–0.05
once the arm tracks). So the run is in one of two phases (``track``): **transient** while
some joint is more than TRACKING_BAND_RAD from its reference, and TRANSIENT_HOLD_S after, when
``collision_residual_transient_nm`` bounds r (where set); **tracking** otherwise, when
``collision_residual_nm`` does. A contact while the arm tracks is caught before it pushes a
joint out of the band: a 0.3 τmax pulse moves the default scenario's arm at rest by 0.2–0.3
mrad in its first 20 ms.
"""

from __future__ import annotations

import math

import numpy as np

from autarep_hw.model import DynamicsTerms, RobotModel
from autarep_hw.observers.momentum import MomentumObserver

# the residual's observer: a 4 ms time constant. At 100 Hz the velocity's quantisation noise
# doubled the envelope at rest (0.04 → 0.09 τmax on the default scenario's arm)
BANDWIDTH_HZ = 40.0
# T_b [s]: 5 × the observer's time constant, so a step of the external torque shows in r at
# 0.67 of its size (its peak, 8 ms after the onset); at 50 ms (0.80) the examples' own test
# disturbances (a 0.1 τmax step on a 0.2 τmax 1 Hz sine) came through above the bound
BASELINE_S = 0.02
ARM_S = 0.1             # the check starts this long after the run's first sample [s]
SMOOTHING_RAD_S = 0.02  # ε of the friction and gear-loss model (as the simulated arm's)
# the tracking phase's band [rad]: 80 × the largest tracking error of the default scenario's arm
# at rest (0.12 mrad), 1/50 of its step
TRACKING_BAND_RAD = 0.01
# the transient phase lasts this long after the last error beyond the band [s]: 5 × T_b, for
# the residual's filters to let the motion's own r go
TRANSIENT_HOLD_S = 5 * BASELINE_S


class CollisionResidual:
    """r = d̂_c − k̂ − b per joint [N·m], shape (n,), updated at every new sample."""

    def __init__(self, robot: RobotModel, dt: float,
                 friction: tuple[np.ndarray, np.ndarray] | None = None) -> None:
        """dt [s]: the nominal period; ``friction``: (Coulomb [N·m], viscous [N·m·s/rad]),
        shape (n,) each, as ``experiment.model_friction`` gives it (the calibration's where
        measured); None: the robot file's nominal."""
        drive = robot.drive
        self.coulomb, self.viscous = (friction if friction is not None
                                      else (drive.coulomb_nm, drive.viscous_nm_s))
        self.loss = 1.0 - drive.efficiency()
        self.observer = MomentumObserver(robot, dt, {"bandwidth_hz": BANDWIDTH_HZ})
        self.k_o = 2 * math.pi * BANDWIDTH_HZ
        n = robot.nq
        self.known = np.zeros(n)
        self.baseline = np.zeros(n)
        self.residual = np.zeros(n)
        self.age_s = 0.0                       # time since the first sample [s]
        self.transient = False                 # the phase (``track``)
        self._outside_at = -math.inf           # age_s when the error was last beyond the band

    def reset(self, terms: DynamicsTerms) -> None:
        """Start at a sample (``RobotModel.terms`` of it)."""
        self.observer.reset(terms)
        self.known = np.zeros_like(self.known)
        self.baseline = np.zeros_like(self.baseline)
        self.residual = np.zeros_like(self.residual)
        self.age_s = 0.0
        self.transient = False
        self._outside_at = -math.inf

    def known_disturbance(self, qd: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """k [N·m], shape (n,): the friction and the gear's loss at q̇ [rad/s] under τ [N·m]."""
        sign = np.tanh(qd / SMOOTHING_RAD_S)
        return -(self.coulomb * sign + self.viscous * qd) - self.loss * np.abs(tau) * sign

    def update(self, terms: DynamicsTerms, tau_applied: np.ndarray, dt: float) -> np.ndarray:
        """A new sample dt [s] > 0 after the previous (its ``terms``), the torque that acted
        over the interval [N·m], shape (n,); returns r (a new array)."""
        d_hat = self.observer.update(terms, tau_applied, dt)
        self.known = self.known - math.expm1(-self.k_o * dt) * (
            self.known_disturbance(terms.qd, tau_applied) - self.known)
        self.residual = d_hat - self.known - self.baseline     # against the baseline so far
        self.baseline = self.baseline - math.expm1(-dt / BASELINE_S) * self.residual
        self.age_s += dt
        return self.residual

    def track(self, error: np.ndarray) -> bool:
        """The phase at the latest sample from its tracking error q_d − q [rad], shape (n,):
        True (transient) while some joint is beyond TRACKING_BAND_RAD and TRANSIENT_HOLD_S
        after, False (tracking) otherwise."""
        if float(np.max(np.abs(error))) > TRACKING_BAND_RAD:
            self._outside_at = self.age_s
        self.transient = self.age_s - self._outside_at <= TRANSIENT_HOLD_S
        return self.transient

    @property
    def armed(self) -> bool:
        return self.age_s >= ARM_S
