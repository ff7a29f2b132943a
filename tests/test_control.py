"""Controllers, observers, compensation sign, saturation and the loop, on the simulated arm."""

import copy
import math
import time

import numpy as np
import pytest

from autarep_hw import load_robot, open_backend, run_experiment
from autarep_hw.config import default_config, from_dict
from autarep_hw.experiment import worst_error_pct
from autarep_hw.loop import Snapshot
from autarep_hw.safety import SafetyStop

IDEAL_PLANT = {"coulomb_nm": 0.0, "viscous_nm_s": 0.0, "encoder_counts_per_rev": 0,
               "drive": "ideal"}


def experiment(controller: str, observer: str = "none", *, plant=None, disturbance=None,
               trajectory=None, duration: float = 2.0, extra=None):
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


def step_observer_log(observer: str, d: float = 1.0, t_step: float = 0.5):
    """Arm held at home by CTC on an exact, ideal plant; a step d on the elbow at t_step."""
    amplitude = [0.0, 0.0, d, 0.0, 0.0]
    cfg = experiment("ctc", observer, plant=IDEAL_PLANT | {"mass_scale": 1.0},
                     trajectory={"type": "step", "amplitude_rad": 0.0},
                     disturbance=[{"type": "step", "amplitude_nm": amplitude,
                                   "start_s": t_step}], duration=1.0)
    # no compensation of d̂ here would hide the observer; it still sees the applied torque
    return run_experiment(cfg).log


@pytest.mark.parametrize("observer", ["paper", "ndob", "momentum"])
def test_observer_recovers_a_step_with_first_order_shape(observer: str) -> None:
    log = step_observer_log(observer)
    t, d_hat = log.column("t"), log.column("d_hat")[:, 2]
    before = t < 0.5
    assert np.abs(log.column("d_hat")[before]).max() < 0.02    # ≈ 0 with no disturbance
    bandwidth = 2 * math.pi * 40.0
    after = t >= 0.5
    ts = t[after] - 0.5
    expected = 1.0 - np.exp(-bandwidth * ts)
    # first order with the configured bandwidth, within a period or two of delay
    late = ts > 0.05
    np.testing.assert_allclose(d_hat[after][late], 1.0, atol=0.02)
    i63 = int(np.argmax(d_hat[after] >= 1 - math.exp(-1)))
    assert ts[i63] == pytest.approx(1 / bandwidth, abs=2.5e-3)
    assert np.abs(d_hat[after] - expected).max() < 0.25


def test_compensation_cancels_the_disturbance_with_the_right_sign() -> None:
    robot = load_robot("autarep")
    d = np.array([0.5, 2.0, 1.0, 0.3, 0.1])
    cfg = experiment("pbc", "momentum", plant=IDEAL_PLANT | {"mass_scale": 1.0},
                     trajectory={"type": "step", "amplitude_rad": 0.0},
                     disturbance=[{"type": "step", "amplitude_nm": d.tolist()}], duration=1.0)
    log = run_experiment(cfg).log
    q, tau = log.column("q")[-1], log.column("tau")[-1]
    np.testing.assert_allclose(log.column("d_hat")[-1], d, atol=1e-3)
    # at rest the applied torque is g(q) − d: the observer's estimate is subtracted
    np.testing.assert_allclose(tau, robot.gravity(q) - d, atol=2e-3)
    np.testing.assert_allclose(q, 0.0, atol=1e-4)


def test_disturbance_observer_improves_tracking_under_disturbance() -> None:
    base = default_config().override(duration_s=3.0)
    for controller in ("smc", "pbc"):
        without = worst_error_pct(run_experiment(base.override(controller=controller,
                                                               observer="none")).summary)
        for observer in ("paper", "ndob", "momentum"):
            cfg = base.override(controller=controller, observer=observer)
            with_do = worst_error_pct(run_experiment(cfg).summary)
            assert with_do * 2 < without, (controller, observer, with_do, without)


def test_saturation_is_handled_and_observer_sees_applied_torque() -> None:
    cfg = experiment("ctc", "momentum", trajectory={"type": "step", "amplitude_rad": 0.8},
                     duration=1.5, plant={"mass_scale": 1.0})
    result = run_experiment(cfg)
    tau = result.log.column("tau")
    limit = load_robot("autarep").torque_limit
    assert np.all(np.abs(tau) <= limit + 1e-12)
    assert np.any(np.isclose(np.abs(tau), limit))             # it did saturate
    err = result.log.column("d_hat") - result.log.column("d_true")
    saturated = np.isclose(np.abs(tau[:, 1]), limit[1])
    # while the shoulder is saturated the estimate still follows the true disturbance
    assert np.abs(err[saturated, 1]).mean() < 0.5
    assert result.summary["stop_reason"] == "completed"


def test_realtime_mode_skips_late_periods_and_counts_them() -> None:
    cfg = experiment("pbc", duration=0.6, extra={"loop": {"duration_s": 0.6, "rate_hz": 500.0,
                                                          "realtime": True}})
    slept = []

    def stall(snapshot: Snapshot) -> None:
        if snapshot.k == 100 and not slept:
            slept.append(True)
            time.sleep(0.02)           # ten periods' slots pass once
    start = time.perf_counter()
    result = run_experiment(cfg, on_period=stall)
    wall = time.perf_counter() - start
    s = result.summary
    assert s["stop_reason"] == "completed"
    # skipped, not replayed: every slot is either run or counted as skipped, and the run ends
    # on time instead of 20 ms late
    assert s["skipped_periods"] >= 9 and s["cycles"] + s["skipped_periods"] == 300
    assert s["longest_stall_ms"] >= 18.0
    assert 0.55 < wall < 1.5                                      # real time, not as fast
    assert s["overruns"] >= 1
    assert s["period_jitter_p50_us"] < 1000                      # loose: a shared machine
    assert 0.5 < s["real_time_factor"] < 1.2


def test_a_stall_longer_than_the_bound_is_a_named_stop(tmp_path) -> None:
    cfg = experiment("pbc", duration=1.0, extra={"loop": {"duration_s": 1.0, "realtime": True},
                                                 "safety": {"max_stall_s": 0.03}})

    def stall(snapshot: Snapshot) -> None:
        if snapshot.k == 200:
            time.sleep(0.06)
    result = run_experiment(cfg, on_period=stall, out_dir=tmp_path)
    assert result.summary["stop_reason"] == "overrun" and result.exit_code == 3
    assert "max_stall_s = 30 ms" in result.summary["message"]
    rows = (tmp_path / "log.csv").read_text().splitlines()
    # the stall was in slot 200; a loaded machine may have skipped a few slots before it
    s = result.summary
    assert len(rows) == 1 + s["cycles"] and 200 <= s["cycles"] + s["skipped_periods"] <= 202


def test_fault_mid_run_stops_safely_and_keeps_the_log(tmp_path) -> None:
    cfg = experiment("pbc", duration=2.0)
    arm = open_backend("sim", **cfg.sim_options())

    def fail(snapshot: Snapshot) -> None:
        if snapshot.k == 700:
            arm.plant.q[1] = float("nan")                 # the shoulder encoder breaks
    result = run_experiment(cfg, arm, out_dir=tmp_path, on_period=fail)
    assert result.summary["stop_reason"] == "nonfinite"
    assert result.exit_code == 3 and not arm.enabled
    lines = (tmp_path / "log.csv").read_text().splitlines()
    # the sample taken at the end of period 700 was still good; 701 carries the NaN
    assert len(lines) == 1 + 702 == 1 + result.summary["cycles"]
    header, last = lines[0].split(","), lines[-1].split(",")
    assert all(v != "nan" for name, v in zip(header, last, strict=True) if name.startswith("q"))
    arm.close()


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


def test_sample_intervals_are_snapped_zeroed_or_refused() -> None:
    from autarep_hw.loop import sample_interval
    assert sample_interval(0.001 + 3e-16, 0.001, 0.05) == 0.001       # rounding of summed doubles
    assert sample_interval(0.0013, 0.001, 0.05) == 0.0013             # measured, as it was
    assert sample_interval(0.0, 0.001, 0.05) == 0.0                   # the same sample again
    with pytest.raises(SafetyStop, match=r"80\.0 ms between two samples") as stop:
        sample_interval(0.08, 0.001, 0.05)
    assert stop.value.reason == "overrun"
    with pytest.raises(SafetyStop) as stop:
        sample_interval(-0.002, 0.001, 0.05)
    assert stop.value.reason == "nonfinite"


@pytest.mark.parametrize("kind", ["momentum", "ndob", "paper"])
def test_observers_integrate_the_measured_interval(kind) -> None:
    """A moving arm sampled at irregular intervals (0.5 … 3 ms, as a stalled host sees it)
    under a constant disturbance: given the measured intervals, each observer recovers it; given
    the nominal period instead, it does not (so the test can tell the two apart)."""
    from autarep_hw.observers import observer_class
    from autarep_hw.sim_backend.plant import build_plant
    robot = load_robot("autarep")
    d = np.array([0.5, -1.0, 0.4, 0.2, 0.05])
    rng = np.random.default_rng(3)
    intervals = rng.uniform(0.0005, 0.003, 1500)
    q0 = np.array([0.0, 0.3, 0.5, 0.0, 0.0])
    estimates = {}
    for measured in (True, False):
        plant = build_plant(robot, {"coulomb_nm": 0.0, "viscous_nm_s": 0.0, "q0": q0.tolist(),
                                    "drive": "ideal"},
                            [{"type": "step", "amplitude_nm": d.tolist()}], "test")
        observer = observer_class(kind)(robot, 1e-3, {})
        model = robot.clone()
        d_hat = observer.reset(model.terms(plant.q.copy(), plant.v.copy()))

        def track(t: float, q: np.ndarray, v: np.ndarray) -> np.ndarray:
            """A PD towards q0 + 0.3 sin(2π t) on every joint, with gravity compensation."""
            return (robot.gravity(q) + 40.0 * (q0 + 0.3 * math.sin(2 * math.pi * t) - q)
                    - 4.0 * v)
        tau, errors = track(0.0, plant.q, plant.v), []
        for h in intervals:
            plant.step(tau, h)
            terms = model.terms(plant.q.copy(), plant.v.copy())
            d_hat = observer.update(terms, tau, h if measured else 1e-3)
            tau = track(plant.t, plant.q, plant.v)
            errors.append(np.abs(d_hat - d).max())
        estimates[measured] = max(errors[len(errors) // 2:])     # worst over the second half
    assert estimates[True] < 0.05 * np.abs(d).max()
    assert estimates[False] > 3 * estimates[True]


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


@pytest.mark.parametrize("kind", ["momentum", "ndob", "paper"])
def test_a_long_interval_does_not_make_an_observer_swing(kind) -> None:
    """Skipped periods and lost frames make intervals of 5–45 ms (up to max_stall_s): at 40 Hz
    K_O·Δt reaches 11, where the momentum observer's forward-Euler step overshot a constant
    disturbance several times over and flipped its sign from one sample to the next (a loaded
    host's run stopped as a collision). Every observer's step is exact or implicit for any Δt:
    at rest under a constant d, each estimate moves monotonically towards d and never past it."""
    from autarep_hw.observers import observer_class
    robot = load_robot("autarep")
    q = np.array([0.0, 0.3, 0.5, 0.0, 0.0])
    terms = robot.terms(q, np.zeros(5))
    d = np.array([0.5, -1.0, 0.4, 0.2, 0.05])
    observer = observer_class(kind)(robot, 1e-3, {})
    observer.reset(terms)
    previous = np.zeros(5)
    for dt in (0.001, 0.045, 0.02, 0.001, 0.03, 0.005):
        # at rest the drives give g − d: the arm holds still, the model sees d
        d_hat = observer.update(terms, terms.gravity - d, dt)
        assert np.all(np.abs(d_hat - d) <= np.abs(previous - d) + 1e-9), (dt, d_hat)
        assert np.all(np.sign(d_hat) == np.sign(d)), (dt, d_hat)
        previous = d_hat
    assert np.allclose(previous, d, rtol=0.01)
