"""Run metrics, as defined in the README.

- ``max_error_pct[j]`` = max over t ≥ start_s + 1 s of |q_d − q| / A_j × 100, A_j the reference
  amplitude (step size, sine amplitude, ramp travel); null on joints that do not move.
- ``rms_error_rad[j]`` = RMS of q_d − q over the same window.
- ``observer_rms_error_nm[j]`` = RMS of d̂ − d_true over the same window (simulated arm only).
- ``tool_error_mm`` = the tool point's distance from where the reference puts it [mm], both
  through the model's forward kinematics (of q and of q_d): max and RMS over the same window,
  and for a waypoints reference at each waypoint's arrival, from the waypoint's own target.
"""

from __future__ import annotations

import math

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


def tool_error(t: np.ndarray, p_d: np.ndarray, p: np.ndarray, start_s: float
               ) -> tuple[float, float]:
    """(max, RMS) over the window of |p − p_d| [mm]; positions (rows, 3) [m]."""
    window = _window(t, start_s)
    if not window.any():
        return math.nan, math.nan
    distance = np.linalg.norm(p[window] - p_d[window], axis=1) * 1e3
    return float(distance.max()), float(np.sqrt(np.mean(distance**2)))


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


def away_from_stalls(t: np.ndarray, start_s: float = 1.0, after_s: float = 0.3) -> np.ndarray:
    """The rows of a run's log times ``t`` [s] from ``start_s`` on (where the max error is
    scored) that are not within ``after_s`` after a gap of more than 10 ms in the samples: a
    stall of this shared machine, during which the arm ran on under the held torque (what a
    stall does is tested on its own, tests/test_hil.py's SIGSTOP test). Without a stall: every
    row from ``start_s``."""
    stalls = t[1:][np.diff(t) > 0.010]
    return (t >= start_s) & ~np.any((t[:, None] >= stalls) & (t[:, None] < stalls + after_s),
                                    axis=1)


def estimate_jumps_at_gaps(t: np.ndarray, d_hat: np.ndarray, dt: float,
                           from_s: float = -math.inf) -> tuple[int, float, float]:
    """How the disturbance estimate moves across a lost frame: (lost frames, the largest jump
    of d̂ [N·m] across one, the 99.9th percentile of the jumps between regular samples [N·m]),
    over the jumps that end at or after ``from_s`` [s] (both sets; default: the whole run).
    t (rows,): each logged period's sample time [s]; d_hat (rows, n). A lost frame leaves a
    period without a sample (its row repeats the previous sample's time); a jump is the largest
    |Δd̂| over the joints between two successive samples. Samples more than 1.5 dt [s] apart
    without a lost frame between them (periods a stalled host skipped: the loaded-host target's,
    not this one's) are in neither set. A lost frame is a longer interval, not a disturbance:
    the jump across one should be no larger than the jumps elsewhere."""
    new = np.r_[True, np.diff(t) > 0]
    rows = np.flatnonzero(new)
    jumps = np.max(np.abs(np.diff(d_hat[rows], axis=0)), axis=1)
    scored = t[rows][1:] >= from_s
    lost = (np.diff(rows) > 1) & scored
    regular = ~lost & scored & (np.diff(t[rows]) <= 1.5 * dt)
    return (int(lost.sum()), float(jumps[lost].max()) if lost.any() else 0.0,
            float(np.percentile(jumps[regular], 99.9)) if regular.any() else 0.0)
