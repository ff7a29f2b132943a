"""The disturbance observers (autarep_hw/observers/): a step is recovered with the configured
first-order shape, the measured interval is integrated, and a long interval does not make an
observer swing."""

import math

import numpy as np
import pytest

from autarep_hw import load_robot, run_experiment
from tests.scenarios import IDEAL_PLANT, experiment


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
