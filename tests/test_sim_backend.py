"""The simulated arm behaves like a geared DC-servo arm: physics, measurement, options."""

import math

import numpy as np
import pytest

from autarep_hw import load_robot
from autarep_hw.backend import open_backend
from autarep_hw.errors import ConfigError
from tests.conftest import DATA

IDEAL = {"coulomb_nm": 0.0, "viscous_nm_s": 0.0, "encoder_counts_per_rev": 0}


def run(arm, tau, steps: int) -> None:
    for _ in range(steps):
        arm.write(tau(arm) if callable(tau) else tau)


def test_energy_is_conserved_without_friction_or_torque() -> None:
    with open_backend("sim", robot=str(DATA / "zero_gravity.toml"), plant=IDEAL) as arm:
        arm.enable()
        run(arm, np.array([0.2, -0.3, 0.2]), 20)       # set it moving, then let go
        e0 = arm.energy()
        assert e0 > 1e-4
        run(arm, np.zeros(3), 5000)                     # 5 s at 1 kHz
        assert abs(arm.energy() - e0) / e0 < 1e-3
        q = arm.true_state().q
        assert np.all(q > arm.plant.true.lower) and np.all(q < arm.plant.true.upper)
        assert np.abs(arm.true_state().qd).max() > 0.01     # still moving


def test_energy_is_conserved_while_falling_under_gravity() -> None:
    with open_backend("sim", plant=IDEAL | {"q0": [0.0, 0.05, 0.0, 0.0, 0.0]}) as arm:
        arm.enable()
        plant, e0 = arm.plant, arm.plant.energy()
        lower, upper = plant.true.lower, plant.true.upper
        energies = []
        while np.all(plant.q > lower) and np.all(plant.q < upper) and len(energies) < 5000:
            energies.append(plant.energy())
            arm.write(np.zeros(5))
        assert len(energies) > 200                      # it fell for a while before a stop
        assert np.abs(plant.v).max() > 3.0              # … and fast
        assert abs(energies[-1] - e0) / abs(e0) < 1e-3  # the last period before contact


def test_arm_falls_under_gravity_and_gravity_compensation_holds_it() -> None:
    robot = load_robot("autarep")
    q0 = [0.2, 0.3, 0.4, 0.2, 0.0]
    with open_backend("sim", plant={"q0": q0, "coulomb_nm": 0.0}) as arm:
        arm.enable()
        u0 = arm.plant.true.potential_energy(np.array(q0))
        run(arm, np.zeros(5), 300)
        assert np.abs(arm.read().q - q0).max() > 0.3      # the elbow drops
        assert arm.plant.true.potential_energy(arm.plant.q) < u0 - 0.5
    with open_backend("sim", plant={"q0": q0, "coulomb_nm": 0.0}) as arm:
        arm.enable()
        run(arm, lambda a: robot.gravity(a.plant.q), 2000)
        np.testing.assert_allclose(arm.read().q, q0, atol=1e-4)


def test_disturbance_step_on_waist_accelerates_by_d_over_m11() -> None:
    robot = load_robot("autarep")
    d = 0.5
    options = {"plant": IDEAL, "disturbance": [{"type": "step", "amplitude_nm": [d, 0, 0, 0, 0]}]}
    with open_backend("sim", **options) as arm:
        arm.enable()
        hold = robot.gravity(np.zeros(5))
        run(arm, hold, 100)                              # 0.1 s
        t = arm.plant.t
        expected = 0.5 * d / robot.mass_matrix(np.zeros(5))[0, 0] * t**2
        assert arm.plant.q[0] == pytest.approx(expected, rel=2e-2)
        np.testing.assert_allclose(arm.true_disturbance()[0], d, atol=1e-2)


def test_hard_stop_stops_the_joint() -> None:
    with open_backend("sim", plant={"q0": [2.4, 0, 0, 0, 0]}) as arm:
        arm.enable()
        upper = arm.plant.true.upper[0]
        run(arm, np.array([5.0, 0, 0, 0, 0]), 1500)
        assert arm.plant.q[0] > upper                        # pressed into the stop …
        assert arm.plant.q[0] < upper + 0.02                 # … which gives only a little
        assert abs(arm.plant.v[0]) < 1e-2


def test_torque_saturates_at_the_limit() -> None:
    with open_backend("sim") as arm:
        arm.enable()
        arm.write(np.array([100.0, 0, 0, 0, -100.0]))
        np.testing.assert_allclose(arm.plant.tau_applied[[0, 4]], [10.0, -1.0])


def test_quantisation_shows() -> None:
    cpr = 4096
    with open_backend("sim", plant={"encoder_counts_per_rev": cpr, "q0": [0.3, 0, 0, 0, 0]}) as arm:
        q = arm.read().q
        counts = q / (2 * math.pi) * cpr
        np.testing.assert_allclose(counts, np.round(counts), atol=1e-9)
        assert q[0] != 0.3 and abs(q[0] - 0.3) < 2 * math.pi / cpr


def test_encoder_offset_and_direction() -> None:
    plant = IDEAL | {"q0": [0.3, 0.1, 0, 0, 0], "encoder_offset_rad": [1.0, 0, 0, 0, 0],
                     "direction": [-1, 1, 1, 1, 1]}
    with open_backend("sim", plant=plant) as arm:
        np.testing.assert_allclose(arm.read().q[:2], [-0.3 + 1.0, 0.1])


def test_same_seed_same_readings() -> None:
    def readings(seed: int) -> np.ndarray:
        options = {"plant": {"seed": seed, "noise_rad": 1e-4},
                   "disturbance": [{"type": "noise", "amplitude_nm": 0.2}]}
        with open_backend("sim", **options) as arm:
            arm.enable()
            out = []
            for _ in range(200):
                arm.write(np.zeros(5))
                out.append(arm.read().q)
            return np.array(out)
    np.testing.assert_array_equal(readings(7), readings(7))
    assert not np.array_equal(readings(7), readings(8))


JOINTS = ["waist", "shoulder", "elbow", "wrist_pitch", "wrist_roll"]


def test_disturbance_shapes() -> None:
    from autarep_hw.sim_backend.disturbance import Disturbance
    rng = np.random.default_rng(0)
    sine = Disturbance.from_dict({"type": "sine", "amplitude_nm": 2.0, "frequency_hz": 1.0,
                                  "start_s": 1.0}, JOINTS, "d")
    assert sine.value(0.5, rng)[0] == 0.0
    assert sine.value(1.25, rng)[0] == pytest.approx(2.0)
    chirp = Disturbance.from_dict({"type": "chirp", "amplitude_nm": 1.0, "frequency_hz": 1.0,
                                   "end_frequency_hz": 3.0, "sweep_s": 2.0}, JOINTS, "d")
    # instantaneous frequency f0 + (f1 − f0) t / T: phase at t = 2 s is 2π(2 + 2) → sin = 0
    assert chirp.value(2.0, rng)[0] == pytest.approx(0.0, abs=1e-9)
    noise = Disturbance.from_dict({"type": "noise", "amplitude_nm": 0.5}, JOINTS, "d")
    samples = np.array([noise.value(0.0, rng) for _ in range(4000)])
    assert samples.std() == pytest.approx(0.5, rel=0.05)
    impact = Disturbance.from_dict({"type": "impact", "joint": "elbow", "amplitude_nm": 6.0,
                                    "start_s": 1.0, "duration_s": 0.05}, JOINTS, "d")
    assert impact.value(1.02, rng).tolist() == [0.0, 0.0, 6.0, 0.0, 0.0]
    assert not impact.value(0.99, rng).any() and not impact.value(1.05, rng).any()
    with pytest.raises(ConfigError, match="key 'joint' must be one of waist"):
        Disturbance.from_dict({"type": "impact", "joint": "knee", "amplitude_nm": 1.0,
                               "duration_s": 0.1}, JOINTS, "d")


@pytest.mark.parametrize(("options", "message"), [
    ({"plant": {"mass_scal": 1.1}}, "unknown key 'mass_scal'"),
    ({"plant": {"mass_scale": -1}}, "'mass_scale' must be > 0"),
    ({"plant": {"q0": [0, 0, 9, 0, 0]}}, "elbow = 9.0 rad is outside"),
    ({"plant": {"direction": [1, 1, 2, 1, 1]}}, "'direction' must be"),
    ({"disturbance": [{"type": "sine", "amplitude_nm": 1}]}, "missing key 'frequency_hz'"),
    ({"disturbance": [{"type": "kick", "amplitude_nm": 1}]}, "'type' must be one of"),
    ({"rate_hz": 0}, "'rate_hz' must be > 0"),
])
def test_bad_options_name_the_key(options, message) -> None:
    with pytest.raises(ConfigError, match=message):
        open_backend("sim", **options)


def test_unknown_scheme_is_named() -> None:
    with pytest.raises(ConfigError, match="unknown scheme 'ethercat'"):
        open_backend("ethercat:eth0")
    with pytest.raises(TypeError):
        open_backend("sim", colour="red")


@pytest.mark.parametrize("delay_periods", [0.0, 0.4, 1.0, 1.7])
def test_a_delayed_command_takes_effect_delay_s_after_it_is_written(delay_periods) -> None:
    """Zero-gravity arm at rest: a torque written at t = 0 and zero afterwards gives the waist a
    momentum J·ω = τ·(one period), whenever it acts; it starts acting delay_s later."""
    dt = 1e-3
    delay = delay_periods * dt
    plant = {**IDEAL, "delay_s": delay}
    with open_backend("sim", robot=str(DATA / "zero_gravity.toml"), plant=plant) as arm:
        arm.enable()
        t_moving = None
        arm.write(np.array([0.5, 0.0, 0.0]))
        for k in range(1, 6):
            if t_moving is None and arm.true_state().qd[0] != 0.0:
                t_moving = (k - 1) * dt          # it moved during the step ending at k·dt
            arm.write(np.zeros(3))
        inertia = arm.plant.true.mass_matrix(np.zeros(3))[0, 0]
        assert arm.true_state().qd[0] == pytest.approx(0.5 * dt / inertia, rel=1e-6)
    assert t_moving is not None and t_moving <= delay < t_moving + dt


def test_zero_delay_is_the_undelayed_arm_exactly() -> None:
    tau = np.array([1.0, -2.0, 0.5, 0.3, 0.1])
    runs = []
    for plant in ({}, {"delay_s": 0.0}):
        with open_backend("sim", plant=plant) as arm:
            arm.enable()
            run(arm, tau, 50)
            runs.append(arm.true_state().q)
    np.testing.assert_array_equal(runs[0], runs[1])


@pytest.mark.parametrize(("objects", "match"), [
    ([{"position_m": [0.3, 0.0, 0.1], "width_m": 0.03}], r"object 1: missing key 'mass_kg'"),
    ([{"position_m": [0.3, 0.0], "width_m": 0.03, "mass_kg": 0.5}],
     r"object 1: key 'position_m' needs 3 values"),
    ([{"position_m": [0.3, 0.0, 0.1], "width_m": 0.08, "mass_kg": 0.5}],
     r"object 1: key 'width_m': 0.08 m does not fit between the fingers"),
    ([{"position_m": [0.3, 0.0, 0.1], "width_m": 0.03, "mass_kg": 0.5, "colour": "red"}],
     r"object 1: unknown key 'colour'"),
])
def test_a_bad_object_is_an_error_naming_it_and_its_key(objects, match) -> None:
    from autarep_hw.errors import ConfigError
    from autarep_hw.sim_backend.plant import build_plant
    with pytest.raises(ConfigError, match=match):
        build_plant(load_robot("autarep"), {"object": objects}, [], "exp.toml")
    with pytest.raises(ConfigError, match=r"\[\[plant.object\]\] and gripper_object_width_m"):
        build_plant(load_robot("autarep"), {"gripper_object_width_m": 0.02, "object": [
            {"position_m": [0.3, 0.0, 0.1], "width_m": 0.03, "mass_kg": 0.5}]}, [], "exp.toml")
