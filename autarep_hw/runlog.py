"""The run log: one row per control period, kept in memory and streamed to ``log.csv``.

Header: ``t`` [s], then per joint ``q_d_<joint>``, ``q_<joint>`` [rad], ``qd_<joint>`` [rad/s],
``tau_<joint>`` [N·m, the command written], ``d_hat_<joint>`` [N·m]; on the simulated arm also
``d_true_<joint>`` [N·m] (the lumped disturbance the plant applied). Rows are flushed to disk
every ``flush_rows`` periods, at least every ``FLUSH_S`` of run time, so a run that stops early
— or is killed with SIGKILL — leaves a log whose every complete line is a valid row
(``flush_rows_for`` in simulated time; ``REALTIME_FLUSH_ROWS`` in real time, where formatting
500 rows at once took 4 ms here, a stall, and 10 rows take 0.1 ms). ``close`` fsyncs the file.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import IO

import numpy as np

FLUSH_S = 0.1                   # the longest stretch of run time not yet on disk [s]
REALTIME_FLUSH_ROWS = 10
QUANTITIES = ("q_d", "q", "qd", "tau", "d_hat")


def flush_rows_for(rate_hz: float) -> int:
    """Periods per flush at ``rate_hz`` [Hz] so that at most FLUSH_S of a run is unwritten."""
    return max(1, int(FLUSH_S * rate_hz))


def header(joints: list[str], with_truth: bool) -> list[str]:
    names = ["t"]
    for j in joints:
        names += [f"{qty}_{j}" for qty in QUANTITIES]
    if with_truth:
        names += [f"d_true_{j}" for j in joints]
    return names


class RunLog:
    """Up to ``capacity`` periods: ``t`` of shape (capacity,) and one (capacity, n) array per
    quantity (filled row by row: one contiguous copy per quantity and period)."""

    def __init__(self, joints: list[str], capacity: int, with_truth: bool,
                 path: Path | None = None, flush_rows: int = 100) -> None:
        self.n = len(joints)
        self.flush_rows = flush_rows
        self.columns = header(joints, with_truth)
        quantities = QUANTITIES + (("d_true",) if with_truth else ())
        self.t = np.zeros(capacity)
        self.values = {name: np.zeros((capacity, self.n)) for name in quantities}
        self.count = 0
        self._flushed = 0
        self._file: IO[str] | None = None
        if path is not None:
            self._file = path.open("w")
            self._file.write(",".join(self.columns) + "\n")
            self._file.flush()

    def append(self, t: float, q_d: np.ndarray, q: np.ndarray, qd: np.ndarray, tau: np.ndarray,
               d_hat: np.ndarray, d_true: np.ndarray | None) -> None:
        k, v = self.count, self.values
        self.t[k] = t
        v["q_d"][k], v["q"][k], v["qd"][k], v["tau"][k], v["d_hat"][k] = q_d, q, qd, tau, d_hat
        if d_true is not None and "d_true" in v:
            v["d_true"][k] = d_true
        self.count = k + 1
        if self.count - self._flushed >= self.flush_rows:
            self.flush()

    def table(self, start: int = 0, stop: int | None = None) -> np.ndarray:
        """Rows ``start:stop`` in the column order of the header, shape (rows, len(columns))."""
        stop = self.count if stop is None else stop
        per_joint = np.stack([self.values[name][start:stop] for name in QUANTITIES], axis=2)
        parts = [self.t[start:stop, None], per_joint.reshape(stop - start, -1)]
        if "d_true" in self.values:
            parts.append(self.values["d_true"][start:stop])
        return np.hstack(parts)

    def flush(self) -> None:
        if self._file is not None and self.count > self._flushed:
            np.savetxt(self._file, self.table(self._flushed, self.count), delimiter=",",
                       fmt="%.9g")
            self._file.flush()
        self._flushed = self.count

    def close(self) -> None:
        self.flush()
        if self._file is not None:
            os.fsync(self._file.fileno())
            self._file.close()
            self._file = None

    def column(self, quantity: str) -> np.ndarray:
        """All logged values of one quantity ("t", "q", "d_hat", "d_true", …): shape (rows,) for
        "t", (rows, n) otherwise."""
        if quantity == "t":
            return self.t[: self.count]
        return self.values[quantity][: self.count]
