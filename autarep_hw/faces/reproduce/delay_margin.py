"""The delay margin: max tracking error against the sample-to-torque delay, 0 … 2 periods.

A bench has a delay between sampling the encoders and the torque taking effect (USB, the board,
the computation): a fraction of a period up to about one. On the simulated arm ``[plant]
delay_s`` is that delay; the control laws and observers do not know it. This reruns the Table 1
runs (SMC and PBC without and with each DO) at each delay of ``DELAY_PERIODS``, quarter-period
steps. The zero-delay end must equal Table 1 (the reproduce test checks it). Collision detection
is off in these runs: they measure the laws, not the supervisor (with it on, measured, SMC and
PBC with the NDOB at 1.75 periods and more, and SMC with the momentum DO at 2 periods, stop as
"collision": the delayed observers' estimates pass 0.9 × τmax).
"""

from __future__ import annotations

import copy
from typing import Any

from autarep_hw import metrics
from autarep_hw.config import default_config
from autarep_hw.faces.jobs import Job, JobResult

DELAY_PERIODS = tuple(i / 4 for i in range(9))          # 0, 0.25, … 2 periods


def jobs(table_jobs: list[Job]) -> list[Job]:
    """Each of the Table 1 jobs again at each delay, tagged with ``delay_periods``."""
    period = 1.0 / default_config().rate_hz
    out = []
    for job in table_jobs:
        for periods in DELAY_PERIODS:
            doc = copy.deepcopy(job.doc)
            doc.setdefault("plant", {})["delay_s"] = periods * period
            doc["safety"] = {**doc.get("safety", {}), "collision_threshold_nm": False}
            out.append(Job(doc, f"{job.source}, delay {periods} periods", (),
                           {**job.tag, "delay_periods": periods}))
    return out


def table(results: list[JobResult]) -> dict[str, Any]:
    """{"delay_periods": [...], "rate_hz": …, "runs": {"smc+momentum": [max error %, …], …},
    "stable": {…: bool per delay}, "ratio_at_one_period": {…: error(1 period) / error(0)}}."""
    base = default_config()
    runs: dict[str, list[float]] = {}
    stable: dict[str, list[bool]] = {}
    for r in results:
        key = f"{r.job.tag['controller']}+{r.job.tag['observer']}"
        runs.setdefault(key, []).append(round(metrics.worst(r.summary["max_error_pct"]), 6))
        stable.setdefault(key, []).append(r.summary["stop_reason"] == "completed")
    one = DELAY_PERIODS.index(1.0)
    return {"delay_periods": list(DELAY_PERIODS), "rate_hz": base.rate_hz,
            "scenario": "examples/default.toml with [plant] delay_s = periods / rate_hz",
            "runs": runs, "stable": stable,
            "ratio_at_one_period": {k: round(v[one] / v[0], 3) for k, v in runs.items()}}
