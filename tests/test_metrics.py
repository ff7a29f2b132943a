"""The metrics and every derived column of Table 1 against values computed by hand on synthetic
rows (no simulation: these pin the definitions of the README, not the controllers)."""

import math

import numpy as np
import pytest

from autarep_hw import metrics
from autarep_hw.config import default_config
from autarep_hw.faces.jobs import Job, JobResult
from autarep_hw.faces.reproduce import run as reproduce
from autarep_hw.sim_backend.disturbance import Disturbance

T = np.array([0.0, 0.5, 1.0, 1.5, 2.0])


def test_tracking_metric_by_hand() -> None:
    """Two joints with amplitudes 0.5 and 0.1 rad, a third that holds; the window is t ≥ 1 s
    (rows 2–4), so the large error at t = 0.5 s does not count."""
    q_d = np.zeros((5, 3))
    q = np.array([[0, 0, 0], [0.4, 0.09, 0], [0.01, 0.002, 0], [-0.02, 0.001, 0],
                  [0.005, -0.004, 0.0]])
    max_pct, rms = metrics.tracking(T, q_d, q, np.array([0.5, 0.1, 0.0]), start_s=0.0)
    assert max_pct[0] == pytest.approx(0.02 / 0.5 * 100)          # 4 %, of its own amplitude
    assert max_pct[1] == pytest.approx(0.004 / 0.1 * 100)         # 4 %, not 0.004 / 0.5
    assert max_pct[2] is None
    assert rms[0] == pytest.approx(math.sqrt((0.01**2 + 0.02**2 + 0.005**2) / 3))
    assert rms[1] == pytest.approx(math.sqrt((0.002**2 + 0.001**2 + 0.004**2) / 3))
    assert metrics.worst([None, 3.0, 4.5]) == 4.5
    # the window follows start_s: with the step at t = 0.5 s only t ≥ 1.5 s counts
    late, _ = metrics.tracking(T, q_d, q, np.array([0.5, 0.1, 0.0]), start_s=0.5)
    assert late[0] == pytest.approx(0.02 / 0.5 * 100) and late[1] == pytest.approx(4.0)


def test_settling_chattering_and_observer_rms_by_hand() -> None:
    q_d = np.full((5, 1), 1.0)
    q = np.array([[0.0], [0.9], [0.97], [0.99], [1.0]])          # 2 % band: in from row 3
    assert metrics.settling_time(T, q_d, q, np.array([1.0]), 0.0) == pytest.approx(1.5)
    never = q.copy()
    never[-1] = 0.5
    assert metrics.settling_time(T, q_d, never, np.array([1.0]), 0.0) is None
    tau = np.array([[0.0, 1.0], [2.0, 1.0], [1.0, 3.0]])
    assert metrics.chattering(tau, 2.0) == pytest.approx([(2 + 1) / 2, (0 + 2) / 2])
    assert metrics.rms_torque(tau) == pytest.approx([math.sqrt(5 / 3), math.sqrt(11 / 3)])
    d_hat, d_true = np.array([[9.0], [9.0], [1.0], [2.0], [3.0]]), np.zeros((5, 1))
    assert metrics.observer_rms(T, d_hat, d_true, 0.0) == pytest.approx([math.sqrt(14 / 3)])


def synthetic_result(controller: str, observer: str, worst_pct: float) -> JobResult:
    n = 5
    t = np.arange(0.0, 2.0, 0.5)
    q_d = np.full((t.size, n), 0.5)
    q = np.array([[0.0] * n, [0.45] * n, [0.5] * n, [0.5] * n])
    tau = np.array([[1.0] * n, [3.0] * n, [2.0] * n, [2.0] * n])
    summary = {"controller": controller, "observer": observer,
               "max_error_pct": [worst_pct / 2, worst_pct, None, 0.0, worst_pct / 4],
               "rms_error_rad": [0.001, 0.003, None, 0.0, 0.002],
               # a simulated arm's: with d̂ = 0 without an observer
               "observer_rms_error_nm": [0.2, 0.5, 0.1, 0, 0],
               "stop_reason": "completed", "gains": {}}
    job = Job({}, "synthetic", (), {"controller": controller, "observer": observer})
    return JobResult(job, summary, {"t": t, "q_d": q_d, "q": q, "tau": tau})


def test_table_columns_by_hand() -> None:
    worst = {("smc", "none"): 2.0, ("smc", "paper"): 0.5, ("smc", "ndob"): 0.4,
             ("smc", "momentum"): 0.25, ("pbc", "none"): 9.0, ("pbc", "paper"): 1.0,
             ("pbc", "ndob"): 0.9, ("pbc", "momentum"): 0.3}
    results = [synthetic_result(c, o, v) for (c, o), v in worst.items()]
    table = reproduce.table(results)
    assert table["smc"]["without_do"] == 2.0 and table["smc"]["with_do"] == 0.25
    assert table["smc"]["improvement"] == 8.0                    # without / with: 2 / 0.25
    assert table["pbc"]["improvement"] == 30.0                   # 9 / 0.3
    assert table["pbc"]["with_paper"] == 1.0 and table["pbc"]["with_ndob"] == 0.9
    row = next(r for r in table["rows"] if (r["controller"], r["observer"]) == ("smc", "paper"))
    assert row["max_error_pct"] == 0.5 and row["rms_error_rad"] == 0.003
    assert row["observer_rms_error_nm"] == 0.5
    # every joint at 0.5 rad from t = 1 s on; the step size of the default scenario is 0.5
    step = default_config().trajectory.reference_amplitude(6.0)[0]
    assert step == 0.5
    assert row["settling_time_s"] == pytest.approx(1.0)
    assert row["rms_torque_nm"] == pytest.approx(math.sqrt((1 + 9 + 4 + 4) / 4), abs=1e-4)
    # total variation per joint (2 + 1 + 0) over the 6 s run, summed over the 5 joints
    assert row["chattering_nm_per_s"] == pytest.approx(5 * 3 / 6.0)
    none_row = next(r for r in table["rows"] if r["observer"] == "none")
    assert none_row["observer_rms_error_nm"] is None
    assert none_row["estimate_rms_error_nm"] == row["estimate_rms_error_nm"] == 0.5


def test_chirp_phase_at_a_point_where_the_half_shows() -> None:
    """f(t) = f0 + k t with k = (f1 − f0)/T: phase 2π(f0 t + ½ k t²). At f0 = 0, f1 = 1 Hz,
    T = 1 s, t = 0.5 s the phase is 2π·0.125 (sin = 0.7071); without the ½ it would be 2π·0.25
    (sin = 1). After the sweep the frequency stays at f1."""
    chirp = Disturbance("chirp", np.array([1.0]), 0.0, math.inf, 0.0, 1.0, 1.0)
    rng = np.random.default_rng(0)
    assert chirp.value(0.5, rng)[0] == pytest.approx(math.sin(2 * math.pi * 0.125))
    # at t = 1.25 s: 0.5 cycles swept, then 0.25 s at 1 Hz → phase 2π·0.75
    assert chirp.value(1.25, rng)[0] == pytest.approx(math.sin(2 * math.pi * 0.75))


def test_estimate_jumps_at_gaps_by_hand() -> None:
    """Samples 1 ms apart; the row at 3 ms repeats the 2 ms sample (a lost frame: the next
    sample comes 2 ms later); a 5 ms skip without a repeated row (a stalled host) is in
    neither set. d̂ on two joints; a jump is the larger joint's |Δd̂|. Scored from 4 ms on,
    the early gap and its jump are out, and so are the regular jumps before."""
    t = np.array([0.0, 0.001, 0.002, 0.002, 0.004, 0.005, 0.010, 0.011, 0.012, 0.012, 0.014])
    d = np.array([[0.0, 0.0], [0.1, -0.3], [0.2, -0.3], [0.2, -0.3], [2.0, -0.3],
                  [2.1, -0.3], [9.0, -0.3], [9.0, -0.1], [9.05, -0.1], [9.05, -0.1],
                  [9.05, 0.4]])
    gaps, at_gap, p999 = metrics.estimate_jumps_at_gaps(t, d, 0.001)
    regular = [0.3, 0.1, 0.1, 0.2, 0.05]     # the jumps between samples 1 ms apart
    assert gaps == 2 and at_gap == pytest.approx(1.8)
    assert p999 == pytest.approx(np.percentile(regular, 99.9))
    gaps, at_gap, p999 = metrics.estimate_jumps_at_gaps(t, d, 0.001, from_s=0.004 + 1e-9)
    assert gaps == 1 and at_gap == pytest.approx(0.5)
    assert p999 == pytest.approx(np.percentile([0.1, 0.2, 0.05], 99.9))
