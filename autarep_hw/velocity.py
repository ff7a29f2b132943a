"""Joint velocity from sampled encoder positions, the same on the simulated arm and on hardware.

Backward difference of successive positions, then a first-order low-pass (discrete, exact for a
held input): v_k = v_{k−1} + α (Δq_k/Δt_k − v_{k−1}), α = 1 − exp(−2π f_c Δt_k). Δt_k is the
nominal period, or the time between the two samples when the device timestamps them.
"""

from __future__ import annotations

import math

import numpy as np

from autarep_hw import joint_loops

DEFAULT_CUTOFF_HZ = 200.0


class VelocityEstimator:
    """Filtered finite-difference velocity [rad/s] of positions q [rad], shape (n,)."""

    def __init__(self, n: int, rate_hz: float, cutoff_hz: float = DEFAULT_CUTOFF_HZ) -> None:
        self.dt = 1.0 / rate_hz
        self.cutoff_hz = cutoff_hz
        self.alpha = 1.0 - math.exp(-2.0 * math.pi * cutoff_hz * self.dt)
        self._q_prev: np.ndarray | None = None
        self._v = np.zeros(n)

    def reset(self, q: np.ndarray) -> None:
        """Start from rest at position q (the first sample carries no velocity)."""
        self._q_prev = np.array(q, dtype=float)
        self._v = np.zeros_like(self._q_prev)

    def update(self, q: np.ndarray, dt: float | None = None) -> np.ndarray:
        """Feed a new position sample taken dt [s] after the previous one (default: the nominal
        period); returns the velocity estimate (a new array). dt ≤ 0 (the same sample again)
        leaves the estimate as it is."""
        if self._q_prev is None:
            self.reset(q)
            return self._v.copy()
        if dt is None:
            dt, alpha = self.dt, self.alpha
        elif dt <= 0.0:
            return self._v.copy()
        else:
            alpha = 1.0 - math.exp(-2.0 * math.pi * self.cutoff_hz * dt)
        v = np.empty_like(self._v)
        joint_loops.filtered_velocity(q, self._q_prev, self._v, alpha, 1.0 / dt, v)
        self._v = v
        return v                        # a new array each sample, never mutated afterwards
