"""`autarep bench --quick` runs end to end and writes every key of the contract (no timing
thresholds here: speed is judged by the benchmark itself, on a quiet machine)."""

import json
from pathlib import Path

from autarep_hw.cli import main


def test_bench_quick_writes_all_keys(tmp_path: Path) -> None:
    out = tmp_path / "bench.json"
    assert main(["bench", "--quick", "--json", str(out)]) == 0
    result = json.loads(out.read_text())
    for key in ("control_step_us", "pinocchio_floor_us", "peer_step_us", "sim_real_time_factor",
                "plant_period_us",
                "loop_jitter_p99_us", "hil_round_trip_p99_us", "hil_max_rate_hz", "machine"):
        assert key in result
    assert len(result["control_step_us"]) == 16 and "smc+momentum" in result["control_step_us"]
    assert all(v > 0 for v in result["control_step_us"].values())
    assert result["pinocchio_floor_us"] > 0 and result["sim_real_time_factor"] > 0
    assert set(result["peer_step_us"]) == {"roboticstoolbox"}
    assert result["hil"]["bytes_per_cycle"] == 60
    assert result["machine"]["cores"] >= 1 and result["machine"]["pinocchio"]
