"""Step "collision": the collision residual's envelope over collision-free motion, and the
per-joint bound a run checks it against (``[safety] collision_residual_nm``; docs/safety.md).

The motion is the experiment's own — its controller, observer and reference, from the pose the
arm is in — run on the arm with every collision check off, since the bound has to ride over
what that law does on that arm (a chattering SMC makes a wider envelope than a boundary layer).
The check needs no observer of the law's: the residual has its own (autarep_hw.collision).
Per joint the envelope is max |r| over the run (after the residual is armed), and

    bound = max(MARGIN × envelope, FLOOR_FRAC × τmax)

MARGIN covers what one run did not show (noise, a slightly different pose, a loaded host); the
floor is the smallest sudden load change the check reports: below it a load is left to the
disturbance observer, which compensates it (the examples' test disturbances are 10 % steps on a
20 % sine of τmax, and must not stop the arm).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from autarep_hw.backend import Backend
from autarep_hw.config import ExperimentConfig
from autarep_hw.experiment import run_experiment
from autarep_hw.loop import Snapshot

MARGIN = 2.0
FLOOR_FRAC = 0.15


@dataclass(frozen=True)
class CollisionEnvelope:
    """Per joint [N·m], shape (n,): the largest |residual| seen and the bound written."""

    envelope_nm: np.ndarray
    bound_nm: np.ndarray
    samples: int
    stop_reason: str


def measuring_only(config: ExperimentConfig) -> ExperimentConfig:
    """``config`` with the check of d̂ off and the residual's bound +inf: the residual is kept
    and reported each period, and never stops the run (its envelope is what is measured)."""
    quiet = config.with_tables(safety={**config.doc.get("safety", {}),
                                       "collision_threshold_nm": False,
                                       "collision_residual_nm": False})
    unbounded = np.full(config.robot.nq, np.inf)
    return replace(quiet, safety=replace(quiet.safety, collision_residual=unbounded))


def measure_collision_envelope(backend: Backend, config: ExperimentConfig) -> CollisionEnvelope:
    """Run ``config``'s experiment on ``backend`` (joint angles: a calibration applied) and
    record the collision residual each period once armed."""
    envelope = np.zeros(config.robot.nq)
    samples = 0

    def watch(snapshot: Snapshot) -> None:
        nonlocal envelope, samples
        if snapshot.residual is not None and snapshot.armed:
            envelope = np.maximum(envelope, np.abs(snapshot.residual))
            samples += 1

    result = run_experiment(measuring_only(config), backend, on_period=watch)
    bound = np.maximum(MARGIN * envelope, FLOOR_FRAC * config.robot.torque_limit)
    return CollisionEnvelope(envelope, bound, samples, result.summary["stop_reason"])
