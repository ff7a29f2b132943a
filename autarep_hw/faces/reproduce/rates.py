"""What a rate costs: max tracking error against the loop rate, 100 … 1000 Hz (Fig. 13).

A lab PC may not hold 1 kHz, a CAN bus carries 200–595 Hz, the QEMU board 200 Hz. This runs
the default experiment (a 0.5 rad step) and ``examples/moving_sines.toml`` (a sine on every
joint) at each rate of ``RATES``, SMC and PBC, without a DO and with each, on the defaults that
rate gets (docs/rates.md: the laws' fast gains and the observers' bandwidths follow the period
below their break rates) and with the supervisor as shipped: collision detection on. A run
that stops is recorded with its reason; the target is none, and at 200 Hz at most 5 × the 1 kHz
error (the ratio of the periods).
"""

from __future__ import annotations

import copy
import tomllib
from typing import Any

from autarep_hw import metrics
from autarep_hw.config import EXAMPLES
from autarep_hw.faces.jobs import Job, JobResult

RATES = (100.0, 200.0, 500.0, 1000.0)
SCENARIOS = {"default": "default.toml", "moving": "moving_sines.toml"}
CONTROLLERS = ("smc", "pbc")
OBSERVERS = ("none", "paper", "ndob", "momentum")


def jobs() -> list[Job]:
    """One job per scenario, law, observer and rate, tagged with all four."""
    out = []
    for scenario, name in SCENARIOS.items():
        base = tomllib.loads((EXAMPLES / name).read_text())
        for controller in CONTROLLERS:
            for observer in OBSERVERS:
                for rate in RATES:
                    doc = copy.deepcopy(base)
                    doc["controller"] = {"type": controller}
                    doc["observer"] = {"type": observer}
                    doc["loop"] = {**doc.get("loop", {}), "rate_hz": rate}
                    out.append(Job(doc, f"examples/{name} {controller}+{observer} at {rate:g} Hz",
                                   (), {"scenario": scenario, "controller": controller,
                                        "observer": observer, "rate_hz": rate}))
    return out


def table(results: list[JobResult]) -> dict[str, Any]:
    """{"rates_hz": [...], "runs": {"default smc+momentum": [max error % per rate], …},
    "stops": {…: [stop_reason per rate]}, "ratio_200_to_1000": {…: error(200) / error(1000)}}."""
    runs: dict[str, list[float]] = {}
    stops: dict[str, list[str]] = {}
    for r in results:
        tag = r.job.tag
        key = f"{tag['scenario']} {tag['controller']}+{tag['observer']}"
        runs.setdefault(key, []).append(round(metrics.worst(r.summary["max_error_pct"]), 6))
        stops.setdefault(key, []).append(r.summary["stop_reason"])
    at_200, at_1000 = RATES.index(200.0), RATES.index(1000.0)
    return {"rates_hz": list(RATES),
            "scenarios": {k: f"examples/{v}" for k, v in SCENARIOS.items()},
            "runs": runs, "stops": stops,
            "ratio_200_to_1000": {k: round(v[at_200] / v[at_1000], 3) for k, v in runs.items()}}
