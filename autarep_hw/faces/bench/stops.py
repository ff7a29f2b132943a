"""The bench's stop cells: how far a joint travels under a held full torque, and in each stop
(the stop action against outputs off, unbraked) on the simulated arm."""

from __future__ import annotations

from typing import Any

import numpy as np

from autarep_hw.config import default_config
from autarep_hw.experiment import run_experiment

HELD_TORQUE_POSES = ([0.0, 0.0, 0.0, 0.0, 0.0], [0.5, -0.7, 0.8, 0.5, 0.5])


def held_torque_travel(hold_ms: tuple[int, ...] = (10, 20, 30, 50, 100)) -> dict[str, Any]:
    """How far [mrad] each joint of the simulated arm moves, worst case, while the bridge holds
    the last torque until its watchdog trips: every joint at ± its torque limit from rest, at
    home and at a bent pose (nominal friction). The figure the default watchdog is chosen by."""
    from autarep_hw.backend import open_backend
    from autarep_hw.sim_backend.backend import SimBackend

    robot = default_config().robot
    travel = {}
    for ms in hold_ms:
        worst = np.zeros(robot.nq)
        for sign in (1.0, -1.0):
            for q0 in HELD_TORQUE_POSES:
                with open_backend("sim", robot=robot, plant={"q0": q0}) as arm:
                    assert isinstance(arm, SimBackend)
                    arm.enable()
                    for _ in range(ms):                     # 1 kHz: one period a millisecond
                        arm.write(sign * robot.torque_limit)
                    moved = np.abs(arm.true_state().q - np.array(q0))
                worst = np.maximum(worst, moved)
        travel[str(ms)] = [round(float(v) * 1e3, 1) for v in worst]
    return {"joints": robot.joint_names, "mrad_after_ms": travel}


STOP_CASES: dict[str, tuple[dict[str, Any], list[dict[str, Any]]]] = {
    # name: ([safety] overrides, extra [[disturbance]] entries) on the default scenario
    "completed": ({}, []),
    "velocity_limit (mid-step)": ({"velocity_limit_rad_s": 3.0}, []),
    "collision (elbow)": ({}, [{"type": "impact", "joint": "elbow", "amplitude_nm": 12.0,
                                "start_s": 3.0, "duration_s": 0.1}]),
}


def stop_travel() -> dict[str, Any]:
    """How far each joint of the simulated arm moves [mrad] in the ``stop_hold_s`` after a
    stop: with the stop action (hold, or yield after a collision), and with the outputs off at
    once on an arm without brakes (the plant run on with zero torque for as long)."""
    from autarep_hw.backend import open_backend
    from autarep_hw.config import from_dict
    from autarep_hw.sim_backend.backend import SimBackend

    base = default_config().doc
    out: dict[str, Any] = {}
    for name, (safety, extra) in STOP_CASES.items():
        doc = {**base, "safety": safety, "disturbance": base["disturbance"] + extra}
        config = from_dict(doc)
        summary = run_experiment(config).summary
        at_once = from_dict({**doc, "safety": {**safety, "stop_hold_s": 0.0}})
        with open_backend("sim", **at_once.sim_options()) as arm:
            assert isinstance(arm, SimBackend)
            run_experiment(at_once, arm)
            plant, start = arm.plant, arm.plant.q.copy()
            for _ in range(round(config.safety.stop_hold_s * config.rate_hz)):
                plant.step(np.zeros(plant.n), 1.0 / config.rate_hz)
            fall = plant.q - start
        out[name] = {"stop_reason": summary["stop_reason"], "action": summary["stop_action"],
                     "with_action_mrad": [round(v * 1e3, 1) for v in summary["stop_travel_rad"]],
                     "outputs_off_unbraked_mrad": [round(float(v) * 1e3, 1) for v in fall]}
    return out
