"""Joint velocity from sampled encoder positions, the same on the simulated arm and on hardware.

Backward difference of successive positions, then a first-order low-pass (discrete, exact for a
held input): v_k = v_{k−1} + α (Δq_k/Δt − v_{k−1}), α = 1 − exp(−2π f_c Δt).
"""

from __future__ import annotations

import math

import numpy as np

DEFAULT_CUTOFF_HZ = 200.0


class VelocityEstimator:
    """Filtered finite-difference velocity [rad/s] of positions q [rad], shape (n,)."""

    def __init__(self, n: int, rate_hz: float, cutoff_hz: float = DEFAULT_CUTOFF_HZ) -> None:
        self.dt = 1.0 / rate_hz
        self.alpha = 1.0 - math.exp(-2.0 * math.pi * cutoff_hz * self.dt)
        self._q_prev: np.ndarray | None = None
        self._v = np.zeros(n)

    def reset(self, q: np.ndarray) -> None:
        """Start from rest at position q (the first sample carries no velocity)."""
        self._q_prev = np.array(q, dtype=float)
        self._v[:] = 0.0

    def update(self, q: np.ndarray) -> np.ndarray:
        """Feed the position of a new period; returns the velocity estimate (a new array)."""
        if self._q_prev is None:
            self.reset(q)
            return self._v.copy()
        raw = (q - self._q_prev) / self.dt
        self._v += self.alpha * (raw - self._v)
        self._q_prev[:] = q
        return self._v.copy()
