"""The run log: one row per control period, kept in memory and streamed to ``log.csv``.

Header: ``t`` [s], then per joint ``q_d_<joint>``, ``q_<joint>`` [rad], ``qd_<joint>`` [rad/s],
``tau_<joint>`` [N·m, the command written], ``d_hat_<joint>`` [N·m]; on the simulated arm also
``d_true_<joint>`` [N·m] (the lumped disturbance the plant applied). Rows are flushed to disk
every ``FLUSH_ROWS`` periods, so a run that stops early leaves a readable log.
"""

from __future__ import annotations

from pathlib import Path
from typing import IO

import numpy as np

FLUSH_ROWS = 500
QUANTITIES = ("q_d", "q", "qd", "tau", "d_hat")


def header(joints: list[str], with_truth: bool) -> list[str]:
    names = ["t"]
    for j in joints:
        names += [f"{qty}_{j}" for qty in QUANTITIES]
    if with_truth:
        names += [f"d_true_{j}" for j in joints]
    return names


class RunLog:
    """Rows of shape (1 + 5n [+ n],) for up to ``capacity`` periods."""

    def __init__(self, joints: list[str], capacity: int, with_truth: bool,
                 path: Path | None = None) -> None:
        self.n = len(joints)
        self.columns = header(joints, with_truth)
        self.rows = np.zeros((capacity, len(self.columns)))
        self.count = 0
        self._flushed = 0
        self._with_truth = with_truth
        self._file: IO[str] | None = None
        if path is not None:
            self._file = path.open("w")
            self._file.write(",".join(self.columns) + "\n")
            self._file.flush()

    def append(self, t: float, q_d: np.ndarray, q: np.ndarray, qd: np.ndarray, tau: np.ndarray,
               d_hat: np.ndarray, d_true: np.ndarray | None) -> None:
        row = self.rows[self.count]
        row[0] = t
        block = row[1 : 1 + 5 * self.n].reshape(self.n, 5)
        block[:, 0], block[:, 1], block[:, 2], block[:, 3], block[:, 4] = q_d, q, qd, tau, d_hat
        if self._with_truth and d_true is not None:
            row[1 + 5 * self.n :] = d_true
        self.count += 1
        if self.count - self._flushed >= FLUSH_ROWS:
            self.flush()

    def flush(self) -> None:
        if self._file is not None and self.count > self._flushed:
            np.savetxt(self._file, self.rows[self._flushed : self.count], delimiter=",",
                       fmt="%.9g")
            self._file.flush()
        self._flushed = self.count

    def close(self) -> None:
        self.flush()
        if self._file is not None:
            self._file.close()
            self._file = None

    def column(self, quantity: str) -> np.ndarray:
        """All logged values of one quantity ("q", "d_hat", "d_true", …), shape (rows, n)."""
        data = self.rows[: self.count]
        if quantity == "t":
            return data[:, 0]
        if quantity == "d_true":
            return data[:, 1 + 5 * self.n :]
        k = QUANTITIES.index(quantity)
        return data[:, 1 : 1 + 5 * self.n].reshape(-1, self.n, 5)[:, :, k]
