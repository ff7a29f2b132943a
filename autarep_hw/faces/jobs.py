"""Independent runs on any ``concurrent.futures`` executor (local processes or Dask).

A job is a plain experiment document (a dict as read from TOML), so it pickles cheaply and each
worker builds its own model, controller and simulated arm. The result carries the summary and
the logged columns the caller asked for.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from concurrent.futures import Executor, ProcessPoolExecutor
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from autarep_hw.config import from_dict
from autarep_hw.errors import ConfigError
from autarep_hw.experiment import run_experiment


@dataclass(frozen=True)
class Job:
    doc: dict[str, Any]
    source: str = "<job>"
    columns: tuple[str, ...] = ()          # log columns to return: "t", "q", "tau", "d_hat" …
    tag: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class JobResult:
    job: Job
    summary: dict[str, Any]
    columns: dict[str, np.ndarray]


def run_job(job: Job) -> JobResult:
    """Run one job in this process (the function workers execute)."""
    result = run_experiment(from_dict(job.doc, job.source))
    return JobResult(job, result.summary, {c: result.log.column(c).copy() for c in job.columns})


def run_jobs(jobs: Sequence[Job], executor: Executor | None = None,
             workers: int | None = None) -> list[JobResult]:
    """Run all jobs, in order of the input, on ``executor``, else on ``workers`` local
    processes (default: one per core; never more than there are jobs)."""
    if executor is not None:
        return list(executor.map(run_job, jobs))
    wanted = workers if workers is not None else os.cpu_count() or 1
    with ProcessPoolExecutor(max_workers=min(wanted, len(jobs) or 1)) as pool:
        return list(pool.map(run_job, jobs))


def dask_client(address: str) -> Any:
    """A client of the Dask distributed scheduler at ``address`` (the ``dask`` extra);
    ConfigError when it is not installed or not reachable."""
    try:
        from distributed import Client
    except ImportError:
        raise ConfigError("--dask needs the optional extra: pip install 'autarep-hw[dask]'") \
            from None
    try:
        return Client(address, timeout=10)
    except OSError as exc:
        raise ConfigError(f"--dask {address}: cannot reach the scheduler: {exc}") from None
