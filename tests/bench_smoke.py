"""`make bench-smoke`: `autarep bench --quick` runs end to end and writes every key of the
contract (no timing thresholds: speed is judged by the benchmark itself, on a quiet machine).
Not part of `make test` (its minute of real-time runs is the bench's, issue 38): `.ci/run` runs
it before the suite, so CI still proves the bench works. Run alone:
`pytest -q tests/bench_smoke.py`."""

import json
from pathlib import Path

import pytest

from autarep_hw.faces.bench.lost_frames import HOST_STOPS
from autarep_hw.faces.cli import main


def test_bench_quick_writes_all_keys(tmp_path: Path) -> None:
    out = tmp_path / "bench.json"
    assert main(["bench", "--quick", "--json", str(out)]) == 0
    result = json.loads(out.read_text())
    for key in ("control_step_us", "pinocchio_floor_us", "peer_step_us", "cli",
                "plant_period_us",
                "loop_jitter_p99_us", "hil_round_trip_p99_us", "hil_max_rate_hz", "machine",
                "headless_loop_jitter_p99_us", "dashboard_loop_jitter_p99_us"):
        assert key in result
    assert len(result["control_step_us"]) == 16 and "smc+momentum" in result["control_step_us"]
    assert all(v > 0 for v in result["control_step_us"].values())
    assert result["pinocchio_floor_us"] > 0 and result["cli"]["sim_real_time_factor"] > 0
    assert 0 < result["cli"]["version_s"] < result["cli"]["sim_s"]
    assert result["cli"]["ideal_sim_real_time_factor"] > 0 and result["cli"]["ideal_sim_s"] > 0
    speed = result["sim_speed"]                # the sweep's throughput beside one process
    assert speed["sweep_runs"] == 4 and speed["sweep_workers"] == 2
    assert speed["sweep_runs_per_s"] > 0 and speed["one_process_runs_per_s"] > 0
    assert set(speed["run_experiment_real_time_factor"]) == {"dc_servo", "ideal"}
    tune = result["tune_speed"]                # the tuner's, beside it: 1 and 2 processes
    assert tune["trials"] == 4 and tune["workers_1_trials_per_s"] > 0
    assert tune["workers_2_trials_per_s"] > 0
    assert set(result["peer_step_us"]) == {"roboticstoolbox"}
    assert result["hil"]["bytes_per_cycle"] == 84            # protocol v5, 5 joints
    assert result["machine"]["cores"] >= 1 and result["machine"]["pinocchio"]
    for case in result["lost_frames"].values():     # every loss case ran (its figures: bench)
        # a machine too slow for 1 kHz over the emulator ends the run as "overrun", maybe
        # before the first lost frame (seen on CI: the Pinocchio floor at 2× this machine's)
        assert case["runs"] == 1 and set(case["stops"]) <= set(HOST_STOPS), case
        assert case["gaps_per_run_whole_run"] > 0 or "overrun" in case["stops"], case
    assert set(result["loaded_host"]) == set(result["loaded_host_normal_class"]) == {
        "smc/0_busy", "smc/1_busy"}
    assert result["loaded_host_normal_class"]["smc/1_busy"]["scheduling"] == ["the normal class"]
    for cell in (*result["loaded_host"].values(), *result["loaded_host_normal_class"].values()):
        assert len(cell["jitter_p99_us"]) == len(cell["overruns"]) == 1     # docs/realtime.md
    assert set(result["lost_frames"]) == {"sine_realtime/smc/host_to_board",
                                          "sine_realtime/smc/board_to_host"}
    assert set(result["realtime_tracking"]) == {"smc+momentum@1000"}
    delays = result["collision_detection"]["delays"]
    assert set(delays) == {"sine_realtime/shoulder", "sine_realtime/elbow",
                           "default/shoulder", "default/elbow"}
    assert result["collision_detection"]["false_alarms"]["runs"] == 1
    firmware = result["firmware"]                  # the C core ran (how fast: the bench)
    assert firmware["core_exchange"]["exchanges"] == 20000
    assert firmware["memory"]["flash_bytes"] > 0 and firmware["memory"]["board_state_bytes"] > 0
    assert set(firmware["board_exchange"]) == {"python", "c"}
    assert result["hil"]["round_trip_c_board"]["p50_us"] > 0
    loop = firmware["closed_loop"]                 # each board closed the loop (how well: bench)
    assert loop["simulated_pct"] > 0 and set(loop) >= {"python", "c", "qemu"}
    for board in ("python", "c", "qemu"):
        assert loop[board].get("stop_reason") in (*HOST_STOPS, None), loop
    for case in result["realtime_tracking"].values():
        # each board ran the moving reference to its end, or this machine stalled it (a host
        # stop, never one that blames the arm): on a loaded machine the ASan build of the C
        # board, in real time, can meet the default file's overrun rule
        assert case["stop_reason"] in ("completed", *HOST_STOPS), case
        assert case["c_board_stop_reason"] in ("completed", *HOST_STOPS), case
    budget = result["period_budget"]               # each part of a period (how long: bench)
    assert set(budget["parts_us"]) == {"plant", "measurement", "model terms", "controller",
                                       "observer", "supervisor", "trajectory", "log",
                                       "loop bookkeeping"}
    assert sum(budget["parts_us"].values()) == pytest.approx(budget["period_us"], abs=0.05)
    assert budget["periods"] == 1000 and budget["period_over_floor"] > 1.0
    assert result["mcap"]["bytes_per_run_s"] > 0 and result["mcap"]["write_s_per_run_s"] > 0
    # the docs' tables render from what the bench writes (the benchmarks page is generated)
    from autarep_hw.faces.docs import benchmarks
    assert "the whole period" in benchmarks.budget_table(str(out))
    assert "| **Speed** |" in benchmarks.table(str(out))
    # each ran the arm (how long: timing); the browser's too: Chromium is installed for this
    for run in ("headless", "dashboard", "foxglove", "browser"):
        live = result["dashboard_loop"][run]
        assert live["periods"] > 0 and live["stop_reason"] == "completed", live
        assert len(live["runs"]) == 1
    assert result["dashboard_loop"]["foxglove"]["messages_median"] > 0
