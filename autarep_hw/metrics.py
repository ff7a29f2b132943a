"""Run metrics, as defined in the README.

- ``max_error_pct[j]`` = max over t ≥ start_s + 1 s of |q_d − q| / A_j × 100, A_j the reference
  amplitude (step size, sine amplitude, ramp travel); null on joints that do not move.
- ``rms_error_rad[j]`` = RMS of q_d − q over the same window.
- ``observer_rms_error_nm[j]`` = RMS of d̂ − d_true over the same window (simulated arm only).
"""

from __future__ import annotations

import numpy as np

WINDOW_AFTER_START_S = 1.0


def _window(t: np.ndarray, start_s: float) -> np.ndarray:
    return t >= start_s + WINDOW_AFTER_START_S - 1e-9


def tracking(t: np.ndarray, q_d: np.ndarray, q: np.ndarray, amplitude: np.ndarray,
             start_s: float) -> tuple[list[float | None], list[float | None]]:
    """(max_error_pct, rms_error_rad), one entry per joint; arrays (rows, n), amplitude (n,)."""
    window = _window(t, start_s)
    n = q.shape[1]
    if not window.any():
        return [None] * n, [None] * n
    err = np.abs(q_d[window] - q[window])
    max_pct: list[float | None] = [float(err[:, j].max() / amplitude[j] * 100)
                                   if amplitude[j] > 0 else None for j in range(n)]
    rms: list[float | None] = [float(v) for v in np.sqrt(np.mean(err**2, axis=0))]
    return max_pct, rms


def observer_rms(t: np.ndarray, d_hat: np.ndarray, d_true: np.ndarray,
                 start_s: float) -> list[float] | None:
    window = _window(t, start_s)
    if not window.any():
        return None
    return [float(v) for v in np.sqrt(np.mean((d_hat[window] - d_true[window]) ** 2, axis=0))]


def worst(values: list[float | None]) -> float:
    """Max over joints, ignoring nulls (the paper's single-number metric)."""
    present = [v for v in values if v is not None]
    return max(present) if present else float("nan")


def settling_time(t: np.ndarray, q_d: np.ndarray, q: np.ndarray, amplitude: np.ndarray,
                  start_s: float, band_pct: float = 2.0) -> float | None:
    """Time [s] after start_s from which every moving joint stays within band_pct % of its
    amplitude until the end of the run; None if it never settles."""
    moving = amplitude > 0
    if not moving.any():
        return None
    err_pct = (np.abs(q_d - q)[:, moving] / amplitude[moving] * 100).max(axis=1)
    outside = np.flatnonzero(err_pct > band_pct)
    if outside.size == 0:
        return 0.0
    last = outside[-1]
    if last + 1 >= t.size:
        return None
    return float(t[last + 1] - start_s)


def rms_torque(tau: np.ndarray) -> list[float]:
    """RMS of each joint's torque [N·m] over the run; tau has shape (rows, n)."""
    return [float(v) for v in np.sqrt(np.mean(tau**2, axis=0))]


def chattering(tau: np.ndarray, duration_s: float) -> list[float]:
    """Total variation of each joint's torque per second [N·m/s]: Σ|τ_{k+1} − τ_k| / T."""
    return [float(v) for v in np.abs(np.diff(tau, axis=0)).sum(axis=0) / duration_s]


def estimate_jumps_at_gaps(t: np.ndarray, d_hat: np.ndarray, dt: float
                           ) -> tuple[int, float, float]:
    """How the disturbance estimate moves where samples are missing: (gaps, the largest jump
    of d̂ [N·m] across a gap, the 99.9th percentile of the jumps elsewhere [N·m]). t (rows,):
    each logged period's sample time [s]; d_hat (rows, n). A gap is a sample after a period
    that had none (its row repeats the sample's time: a lost frame) or one more than 1.5 dt
    [s] after the previous (skipped periods); a jump is the largest |Δd̂| over the joints
    between two successive samples. A lost frame is a longer interval, not a disturbance:
    the jump at a gap should be no larger than the jumps elsewhere (an interval of 3 periods
    honestly moves d̂ by up to 3 periods' change of the true disturbance, so not much
    smaller either)."""
    new = np.r_[True, np.diff(t) > 0]
    rows = np.flatnonzero(new)
    jumps = np.max(np.abs(np.diff(d_hat[rows], axis=0)), axis=1)
    gap = (np.diff(rows) > 1) | (np.diff(t[rows]) > 1.5 * dt)
    away = jumps[~gap]
    return (int(gap.sum()), float(jumps[gap].max()) if gap.any() else 0.0,
            float(np.percentile(away, 99.9)) if away.size else 0.0)
