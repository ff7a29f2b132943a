"""The experiments the loop, controller and observer tests run: the simulated arm, a step,
optionally an ideal plant (no friction, exact encoders, a torque source)."""

from autarep_hw.config import ExperimentConfig, from_dict

IDEAL_PLANT = {"coulomb_nm": 0.0, "viscous_nm_s": 0.0, "encoder_counts_per_rev": 0,
               "drive": "ideal"}


def experiment(controller: str, observer: str = "none", *, plant=None, disturbance=None,
               trajectory=None, duration: float = 2.0, extra=None) -> ExperimentConfig:
    doc = {"controller": {"type": controller}, "observer": {"type": observer},
           "trajectory": trajectory or {"type": "step", "amplitude_rad": 0.2},
           "plant": plant if plant is not None else {}, "disturbance": disturbance or [],
           "loop": {"duration_s": duration}}
    if doc["plant"].get("drive") == "ideal":
        # a torque source moves faster than the robot file's drives: the supervisor's velocity
        # limit (by default 1.5 × their no-load speeds) as before the DC-servo drive
        doc["safety"] = {"velocity_limit_rad_s": 20.0}
    doc.update(extra or {})
    return from_dict(doc, "test")
