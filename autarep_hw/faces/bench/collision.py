"""Collision detection measured (``autarep bench``; docs/figures/collision_detection.png;
docs/safety.md): how fast a pulse of each size is caught with the bounds that
``autarep calibrate --steps collision`` writes, and whether any example stops for a collision
that is not there.

Each configuration is calibrated on itself, as a user does (the collision step on the quiet arm:
the experiment without its [[disturbance]] test signals, calibration/collision.py), then run:
with its test signals (no false alarm allowed), and with a pulse of ``duration_s`` on one joint
(caught when the run stops as ``collision``; the delay is the stop's sample time after the
pulse's start).
"""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

import numpy as np

from autarep_hw.backend import open_backend
from autarep_hw.calibration.collision import measure_collision_envelope
from autarep_hw.config import EXAMPLES, ExperimentConfig, from_dict, load_config
from autarep_hw.experiment import run_experiment

# the false-alarm matrix's scenarios: every example the paper's figures and Table 1 use
SCENARIOS = ("default", "sine_realtime", "fig3_smc_step_waist", "fig4a_smc_ramp_elbow",
             "fig4b_smc_sine_wrist", "fig5_pbc_step_shoulder", "fig6a_pbc_sine_elbow",
             "fig6b_pbc_ramp_wrist", "fig8_fig9_disturbance")
PULSE_S = 0.05
PULSE_JOINTS = ("shoulder", "elbow")
DELAY_TARGET_S = 0.02


def variant(name: str, controller: str, observer: str, drive: str,
            model: Path | None = None) -> ExperimentConfig:
    """An example with the given law, observer and drive ("dc_servo" or "ideal"; the ideal
    drive with examples/ideal_drive.toml's velocity limit: a torque source outruns the robot
    file's drives); ``model``: the laws' robot file ([controller] model), e.g. one
    identified by ``autarep calibrate --steps …,dynamics``."""
    base = load_config(EXAMPLES / f"{name}.toml")
    doc = copy.deepcopy(base.doc)
    doc["plant"] = {**doc.get("plant", {}), "drive": drive}
    if model is not None:
        doc["controller"] = {**doc.get("controller", {}), "model": str(model)}
    if drive == "ideal":
        ideal = load_config(EXAMPLES / "ideal_drive.toml").doc["safety"]
        doc["safety"] = {**doc.get("safety", {}), **ideal}
    return from_dict(doc, base.source, types={"controller": controller, "observer": observer})


Bounds = tuple[np.ndarray, np.ndarray]     # (tracking, transient) [N·m], shape (n,) each


def calibrated_bounds(config: ExperimentConfig) -> Bounds:
    """The bounds the collision step finds for ``config`` on the simulated arm without the
    experiment's test signals."""
    quiet = config.with_tables(disturbance=[])
    with open_backend("sim", **quiet.sim_options()) as arm:
        found = measure_collision_envelope(arm, quiet)
    return found.bound_nm, found.transient_bound_nm


def calibrated(config: ExperimentConfig, bounds: Bounds) -> ExperimentConfig:
    """``config`` checking the collision residual against ``bounds``, as ``--calibration``."""
    return config.with_collision_residual(bounds[0].tolist(), "calibration",
                                          bounds[1].tolist())


def pulse_delay(config: ExperimentConfig, bounds: Bounds, joint: str, amplitude_nm: float,
                start_s: float) -> float | None:
    """How long after its start a pulse of ``amplitude_nm`` on ``joint`` stops the run as a
    collision [s]; None: not caught."""
    pulse = {"type": "impact", "joint": joint, "amplitude_nm": amplitude_nm,
             "start_s": start_s, "duration_s": PULSE_S}
    run = config.with_tables(disturbance=[*config.doc.get("disturbance", []), pulse])
    result = run_experiment(calibrated(run, bounds))
    if result.summary["stop_reason"] != "collision":
        return None
    return float(result.log.t[result.log.count - 1] - start_s)


def identified_model(workdir: Path) -> Path:
    """The robot file ``autarep calibrate --backend sim --steps direction,homing,friction,
    dynamics`` identifies from the simulated arm (its masses × 1.1 of the nominal)."""
    import subprocess
    import sys
    out = workdir / "identified.toml"
    subprocess.run([sys.executable, "-m", "autarep_hw.faces.cli", "calibrate", "--backend",
                    "sim", "--steps", "direction,homing,friction,dynamics", "--out", str(out)],
                   check=True, capture_output=True, text=True)
    return out.with_name(out.stem + ".robot.toml")


def detection(identified: Path | None = None,
              fractions: tuple[float, ...] = (0.15, 0.2, 0.25, 0.3, 0.4, 0.5, 0.7, 0.9)
              ) -> dict[str, Any]:
    """Detection delay [ms] (None: not caught) of a PULSE_S pulse of each fraction of τmax on
    the shoulder and the elbow, SMC + momentum, on the moving reference of
    examples/sine_realtime.toml (pulse at 2.5 s) and on the default scenario's step (at
    3.3 s), with the nominal model and (given ``identified``) with the identified one, each
    with the bound its own collision step finds."""
    cases: list[tuple[str, str, float, Path | None]] = [
        ("sine_realtime", "sine_realtime", 2.5, None), ("default", "default", 3.3, None)]
    if identified is not None:
        cases.append(("default, identified model", "default", 3.3, identified))
    out: dict[str, Any] = {}
    for label, name, start_s, model in cases:
        config = variant(name, "smc", "momentum", "dc_servo", model)
        bounds = calibrated_bounds(config)
        bound = bounds[0]
        limits = config.robot.torque_limit
        for joint in PULSE_JOINTS:
            j = config.robot.joint_names.index(joint)
            delays = [pulse_delay(config, bounds, joint, f * float(limits[j]), start_s)
                      for f in fractions]
            at_target = delays[fractions.index(0.3)] if 0.3 in fractions else None
            out[f"{label}/{joint}"] = {
                "fractions_of_tau_max": list(fractions),
                "delay_ms": [None if d is None else round(d * 1e3, 1) for d in delays],
                "bound_nm": round(float(bound[j]), 3),
                "bound_frac": round(float(bound[j] / limits[j]), 3),
                "transient_bound_frac": round(float(bounds[1][j] / limits[j]), 3),
                "met": at_target is not None and at_target <= DELAY_TARGET_S}
    return out


def false_alarms(scenarios: tuple[str, ...] = SCENARIOS,
                 controllers: tuple[str, ...] = ("smc", "pbc"),
                 observers: tuple[str, ...] = ("paper", "ndob", "momentum"),
                 drives: tuple[str, ...] = ("dc_servo", "ideal")) -> dict[str, Any]:
    """Each combination calibrated on itself, then run with its test signals: the stops
    (anything but ``completed`` is listed; a collision is a false alarm)."""
    runs, alarms, other = 0, [], []
    for name in scenarios:
        for controller in controllers:
            for observer in observers:
                for drive in drives:
                    config = variant(name, controller, observer, drive)
                    s = run_experiment(calibrated(config, calibrated_bounds(config))).summary
                    runs += 1
                    tag = f"{name}/{controller}+{observer}/{drive}"
                    if s["stop_reason"] == "collision":
                        alarms.append(f"{tag}: {s['message']}")
                    elif s["stop_reason"] != "completed":
                        other.append(f"{tag}: {s['stop_reason']}")
    return {"runs": runs, "false_alarms": alarms, "other_stops": other,
            "met": not alarms and not other}


def plot(result: dict[str, Any], path: Path) -> None:
    """Detection delay against pulse size, one line per scenario and joint, each bound as a
    vertical mark (PNG)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(7, 4))
    colours = [f"C{k}" for k in range(len(result))]
    for (name, r), colour in zip(result.items(), colours, strict=True):
        fractions = np.array(r["fractions_of_tau_max"])
        delays = np.array([np.nan if d is None else d for d in r["delay_ms"]], dtype=float)
        ax.plot(fractions, delays, "o-", color=colour, label=f"{name} (bound "
                f"{r['bound_frac']:.2f} τmax tracking, {r['transient_bound_frac']:.2f} "
                "in transients)")
        ax.axvline(r["bound_frac"], color=colour, linestyle=":", linewidth=1)
    ax.axhline(DELAY_TARGET_S * 1e3, color="k", linestyle="--", linewidth=1,
               label="target: 20 ms")
    ax.set_xlabel(f"pulse size [τmax], {PULSE_S * 1e3:.0f} ms long")
    ax.set_ylabel("detection delay [ms] (missing: not caught)")
    ax.set_title("Collision residual, SMC + momentum DO, DC-servo arm, calibrated bounds")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
