"""The control laws (autarep_hw/controllers/) on the simulated arm: each converges, the
boundary layer does not chatter, anti-windup follows the applied torque, and each model-based
law on its own reference is the inverse dynamics."""

import copy

import numpy as np
import pytest

from autarep_hw import load_robot, run_experiment
from autarep_hw.config import default_config, from_dict
from autarep_hw.experiment import worst_error_pct
from tests.scenarios import IDEAL_PLANT, experiment


@pytest.mark.parametrize("controller", ["smc", "pbc", "ctc", "pid"])
def test_each_controller_converges_on_a_step(controller: str) -> None:
    result = run_experiment(experiment(controller, plant=IDEAL_PLANT))
    assert result.summary["stop_reason"] == "completed"
    q, q_d = result.log.column("q"), result.log.column("q_d")
    np.testing.assert_allclose(q[-1], q_d[-1], atol=2e-3)
    assert np.abs(q[0] - q_d[0]).max() == pytest.approx(0.2)   # it really had to move


def test_smc_sign_switching_chatters_more_than_boundary_layer() -> None:
    def total_variation(switching: str) -> float:
        cfg = experiment("smc", extra={"controller": {"type": "smc", "switching": switching}})
        tau = run_experiment(cfg).log.column("tau")
        return float(np.abs(np.diff(tau, axis=0)).sum())
    assert total_variation("sign") > 3 * total_variation("sat")


def test_anti_windup_follows_the_applied_torque_not_the_control_law() -> None:
    """Coulomb friction as large as the wrist roll's torque limit: the DO's compensation keeps
    τ_ctrl small while the applied torque saturates. Integrating on τ_ctrl wound the SMC integral
    up (13.8 % error with the DO, worse than without); on the applied torque it does not."""
    base = default_config()
    doc = copy.deepcopy(base.doc)
    doc["plant"]["coulomb_nm"] = 1.0
    # a torque source: through the DC-servo drive's gear (η = 0.7) the roll's 1 N·m could not
    # move against 1 N·m of friction at all
    doc["plant"]["drive"] = "ideal"
    doc["loop"]["duration_s"] = 4.0
    # friction as large as a torque limit is a load past the default collision threshold; the
    # ideal drive's step is faster than the drives' speed (examples/ideal_drive.toml)
    doc["safety"] = {"collision_threshold_nm": False, "velocity_limit_rad_s": 20.0}
    with_do = run_experiment(from_dict(doc, "friction")).summary
    doc["observer"] = {"type": "none"}
    without = run_experiment(from_dict(doc, "friction")).summary
    assert with_do["stop_reason"] == without["stop_reason"] == "completed"
    assert worst_error_pct(with_do) < 0.5
    assert worst_error_pct(with_do) * 5 < worst_error_pct(without)


@pytest.mark.parametrize("robot_name", ["autarep", "tests/data/textbook_standard.toml"])
@pytest.mark.parametrize("kind", ["smc", "pbc", "ctc"])
def test_model_based_law_on_its_reference_is_inverse_dynamics(kind: str, robot_name: str) -> None:
    """On the reference (e = ė = ∫e = 0) every feedback term vanishes and a model-based law is
    the inverse dynamics M q̈_d + C q̇_d q̇_d + g (RNEA, computed independently of the law's
    M, C, g), at random states with large velocities where a missing C q̇ shows."""
    from autarep_hw.controllers import controller_class
    robot = load_robot(robot_name)
    rng = np.random.default_rng(11)
    law = controller_class(kind)(robot, 1e-3)
    for _ in range(20):
        q = rng.uniform(robot.lower, robot.upper)
        qd, qdd = rng.normal(0.0, 4.0, robot.nq), rng.normal(0.0, 10.0, robot.nq)
        law.reset(q)
        tau = law.torque(robot.terms(q, qd), q, qd, qdd)
        np.testing.assert_allclose(tau, robot.inverse_dynamics(q, qd, qdd), rtol=1e-9,
                                   atol=1e-9)
