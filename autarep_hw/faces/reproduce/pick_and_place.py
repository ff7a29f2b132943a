"""Pick and place with a payload the observer takes up (Fig. 14 and pick_and_place.json).

``examples/pick_and_place.toml`` — a 0.5 kg block picked up, carried 0.3 m across and set down
by a tool-space waypoint path — without a DO and with each of the three, on the simulated arm
(which carries the block; the laws' model does not know it). For each run: the tool's error
[mm] at each waypoint, its max while carrying (from the grasp done to the release), and the
observer's d̂ on the shoulder and elbow before, while and after carrying (the mean over each
phase, N·m), and d̂'s step as the fingers take the block.
"""

from __future__ import annotations

import copy
import tomllib
from typing import Any

import numpy as np

from autarep_hw import kinematics
from autarep_hw.config import EXAMPLES, ExperimentConfig, load_config
from autarep_hw.faces.jobs import Job, JobResult

EXAMPLE = "pick_and_place.toml"
OBSERVERS = ("none", "paper", "ndob", "momentum")
COLUMNS = ("t", "q_d", "q", "d_hat")
GRASP, LIFT, SET_DOWN = 1, 2, 4            # the waypoints (from 0) where it grasps, lifts, lets go


def config() -> ExperimentConfig:
    return load_config(EXAMPLES / EXAMPLE)


def jobs() -> list[Job]:
    base = tomllib.loads((EXAMPLES / EXAMPLE).read_text())
    out = []
    for observer in OBSERVERS:
        doc = copy.deepcopy(base)
        doc["observer"] = {"type": observer}
        out.append(Job(doc, f"examples/{EXAMPLE} with observer {observer}", COLUMNS,
                       {"observer": observer}))
    return out


def phases(result: JobResult, spec_config: ExperimentConfig) -> dict[str, tuple[float, float]]:
    """(start, end) [s] of "before" (the path to the block), "carrying" (grasped to let go)
    and "after" (from the release's waypoint to the end) on the run's own clock."""
    arrivals = spec_config.trajectory.arrivals() + np.array(result.summary["waypoint_waits_s"])
    end = float(result.columns["t"][-1])
    return {"before": (0.0, float(arrivals[GRASP])),
            "carrying": (float(arrivals[GRASP] + result.summary["waypoint_waits_s"][LIFT]
                               - result.summary["waypoint_waits_s"][GRASP]),
                         float(arrivals[SET_DOWN])),
            "after": (float(arrivals[SET_DOWN + 1]), end)}


def row(result: JobResult, spec_config: ExperimentConfig) -> dict[str, Any]:
    c, s = result.columns, result.summary
    robot = spec_config.robot
    error_mm = np.linalg.norm(kinematics.tool_positions(robot, c["q"])
                              - kinematics.tool_positions(robot, c["q_d"]), axis=1) * 1e3
    spans = phases(result, spec_config)
    out: dict[str, Any] = {"observer": result.job.tag["observer"],
                           "stop_reason": s["stop_reason"],
                           "at_waypoints_mm": s["tool_error_mm"]["at_waypoints"]}
    # d̂'s step as the fingers take the block, the arm at rest at the pick spot: the mean over
    # the wait's first 100 ms (the fingers still open) against 50–150 ms after the grasp (in
    # its hold; the observers' 4–5 ms time constants long passed)
    grasped_at = spans["carrying"][0]
    waited_from = grasped_at - (s["waypoint_waits_s"][LIFT] - s["waypoint_waits_s"][GRASP])

    def mean_d_hat(start: float, end: float) -> np.ndarray:
        inside = (c["t"] >= start) & (c["t"] < end)
        return np.asarray(c["d_hat"][inside][:, 1:3].mean(axis=0))

    step = mean_d_hat(grasped_at + 0.05, grasped_at + 0.15) - mean_d_hat(waited_from,
                                                                          waited_from + 0.1)
    out["grasp_step_d_hat_shoulder_elbow_nm"] = [round(float(v), 3) for v in step]
    for name, (start, end) in spans.items():
        inside = (c["t"] >= start) & (c["t"] <= end)
        out[f"{name}_max_mm"] = round(float(error_mm[inside].max()), 4)
        out[f"{name}_d_hat_shoulder_elbow_nm"] = [round(float(v), 3) for v in
                                                  c["d_hat"][inside][:, 1:3].mean(axis=0)]
    return out


def table(results: list[JobResult]) -> dict[str, Any]:
    """{"rows": [one per observer], "carrying_ratio": {observer: its carrying max ÷ none's},
    "phases_s": {…}}."""
    spec_config = config()
    rows = [row(r, spec_config) for r in results]
    without = next(r for r in rows if r["observer"] == "none")["carrying_max_mm"]
    return {"example": f"examples/{EXAMPLE}", "rows": rows,
            "carrying_ratio": {r["observer"]: round(r["carrying_max_mm"] / without, 4)
                               for r in rows},
            "phases_s": {k: [round(a, 3), round(b, 3)]
                         for k, (a, b) in phases(results[-1], spec_config).items()}}
