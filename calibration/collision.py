"""Step "collision": the collision residual's envelope over collision-free motion, and the
per-joint bounds a run checks it against (``[safety] collision_residual_nm`` while the arm
tracks its reference, ``collision_residual_transient_nm`` in a transient; docs/safety.md).

The motion is the experiment's own — its controller, observer and reference, from the pose the
arm is in — run on the arm with every collision check off, since the bound has to ride over
what that law does on that arm (a chattering SMC makes a wider envelope than a boundary layer).
The check needs no observer of the law's: the residual has its own (autarep_hw.collision).
Per joint the envelopes are max |r| over the run's periods in each phase (after the residual is
armed; autarep_hw.collision.CollisionResidual.track), and

    tracking bound  = max(MARGIN × envelope while tracking, FLOOR_FRAC × τmax)
    transient bound = max(MARGIN × envelope over the whole run, tracking bound)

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
    """Per joint [N·m], shape (n,): the largest |residual| seen while the arm tracked and over
    the whole run, and the bounds written (tracking, transient); the periods of each phase."""

    envelope_nm: np.ndarray
    transient_envelope_nm: np.ndarray
    bound_nm: np.ndarray
    transient_bound_nm: np.ndarray
    samples: int
    transient_samples: int
    stop_reason: str


def measuring_only(config: ExperimentConfig) -> ExperimentConfig:
    """``config`` with the check of d̂ off and the residual's bound +inf: the residual is kept
    and reported each period, and never stops the run (its envelope is what is measured)."""
    quiet = config.with_tables(safety={**config.doc.get("safety", {}),
                                       "collision_threshold_nm": False,
                                       "collision_residual_nm": False,
                                       "collision_residual_transient_nm": False})
    unbounded = np.full(config.robot.nq, np.inf)
    return replace(quiet, safety=replace(quiet.safety, collision_residual=unbounded))


def measure_collision_envelope(backend: Backend, config: ExperimentConfig) -> CollisionEnvelope:
    """Run ``config``'s experiment on ``backend`` (joint angles: a calibration applied) and
    record the collision residual each period once armed, by phase."""
    n = config.robot.nq
    envelope = {False: np.zeros(n), True: np.zeros(n)}     # by phase: transient or not
    samples = {False: 0, True: 0}

    def watch(snapshot: Snapshot) -> None:
        if snapshot.residual is not None and snapshot.armed:
            phase = snapshot.transient
            envelope[phase] = np.maximum(envelope[phase], np.abs(snapshot.residual))
            samples[phase] += 1

    result = run_experiment(measuring_only(config), backend, on_period=watch)
    whole = np.maximum(envelope[False], envelope[True])
    bound = np.maximum(MARGIN * envelope[False], FLOOR_FRAC * config.robot.torque_limit)
    return CollisionEnvelope(envelope[False], whole, bound, np.maximum(MARGIN * whole, bound),
                             samples[False], samples[True], result.summary["stop_reason"])
