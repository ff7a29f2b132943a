"""The delay margin: max tracking error against the sample-to-torque delay, 0 … 2 periods.

A bench has a delay between sampling the encoders and the torque taking effect (USB, the board,
the computation): a fraction of a period up to about one. On the simulated arm ``[plant]
delay_s`` is that delay; the control laws and observers do not know it. This sweeps it over the
Table 1 scenario for SMC and PBC without and with each DO, in ``STEPS`` steps of a quarter
period. The zero-delay end is Table 1 itself (same scenario, same runs).
"""

from __future__ import annotations

import copy
from typing import Any

from autarep_hw import metrics
from autarep_hw.config import default_config
from autarep_hw.jobs import Job, JobResult

CONTROLLERS = ("smc", "pbc")
OBSERVERS = ("none", "paper", "ndob", "momentum")
DELAY_PERIODS = tuple(i / 4 for i in range(9))          # 0, 0.25, … 2 periods


def jobs() -> list[Job]:
    base = default_config()
    period = 1.0 / base.rate_hz
    out = []
    for controller in CONTROLLERS:
        for observer in OBSERVERS:
            for periods in DELAY_PERIODS:
                doc = copy.deepcopy(base.doc)
                doc["controller"] = {"type": controller}
                doc["observer"] = {"type": observer}
                doc.setdefault("plant", {})["delay_s"] = periods * period
                out.append(Job(doc, f"delay {controller}+{observer} {periods}", (),
                               {"controller": controller, "observer": observer,
                                "delay_periods": periods}))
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
