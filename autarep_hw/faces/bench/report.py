"""The bench's result as the text ``autarep bench`` prints (``run.run``'s dict, one line a
cell)."""

from __future__ import annotations

from typing import Any


def report(result: dict[str, Any]) -> str:
    steps, cli = result["control_step_us"], result["cli"]
    lines = ["control step (observe + control + compensate), median µs:"]
    lines += [f"  {name:<16} {us:8.2f}" for name, us in steps.items()]
    peer = result["peer_step_us"]["roboticstoolbox"]
    lines += [f"Pinocchio floor (crba + Coriolis + gravity): {result['pinocchio_floor_us']:.2f} µs"
              f" → slowest step {result['slowest_step_over_floor']}× the floor",
              "step / its own Pinocchio calls: worst "
              f"{max(result['step_over_own_calls'].values())}× "
              f"({max(result['step_over_own_calls'], key=result['step_over_own_calls'].get)})",
              "Robotics Toolbox SMC step: " + ("not installed (pip install '.[bench]')"
                                               if peer is None else
                                               f"{peer:.1f} µs → "
                                               f"{result['peer_over_smc_momentum']}× slower"),
              f"autarep --version: {cli['version_s']:.2f} s; autarep sim (6 s at 1 kHz): "
              f"{cli['sim_s']:.2f} s of wall time, {cli['sim_real_time_factor']:.1f}× real time; "
              f"the ideal drive {cli['ideal_sim_real_time_factor']:.1f}×; run_experiment "
              f"{result['sim_speed']['run_experiment_real_time_factor']['dc_servo']:.1f}× "
              f"(ideal {result['sim_speed']['run_experiment_real_time_factor']['ideal']:.1f}×); "
              f"autarep sweep --workers 2: {result['sim_speed']['sweep_runs_per_s']:.1f} runs/s "
              f"against {result['sim_speed']['one_process_runs_per_s']:.1f} in one process "
              f"(executor {result['sim_speed']['executor_overhead_s_per_run']:.3f} s per run); "
              f"autarep tune --trials {result['tune_speed']['trials']}: "
              f"{result['tune_speed']['workers_1_trials_per_s']:.1f} trials/s on 1 process, "
              f"{result['tune_speed']['workers_2_trials_per_s']:.1f} on 2; "
              f"plant step {result['plant_period_us']['step_us']:.1f} µs, whole write "
              f"{result['plant_period_us']['write_us']:.1f} µs per period",
              "one period of autarep sim, µs: " + ", ".join(
                  f"{part} {us:.1f}" for part, us in result["period_budget"]["parts_us"].items())
              + f"; whole {result['period_budget']['period_us']:.1f} = "
              f"{result['period_budget']['period_over_floor']}× the Pinocchio floor",
              f"real-time loop at 1 kHz: jitter p99 {result['loop_jitter_p99_us']:.0f} µs, "
              f"{result['loop_jitter']['overruns']} overruns in "
              f"{result['loop_jitter']['cycles']} periods",
              f"HIL over a pty: round trip p99 {result['hil_round_trip_p99_us']:.0f} µs, "
              f"max rate with < 1 % overruns {result['hil_max_rate_hz']:.0f} Hz, "
              f"{result['hil']['bytes_per_cycle']} bytes per cycle",
              f"CAN (5 emulated CiA 402 drives, virtual bus): exchange p99 "
              f"{result['can_exchange_p99_us']:.0f} µs, max rate with < 1 % overruns "
              f"{result['can_max_rate_hz']:.0f} Hz (frames with their wire time at 1 Mbit/s: "
              f"{result['can']['max_rate_at_1Mbit_wire_hz']:.0f} Hz); trace: "
              f"{result['can']['frames_per_period_median']} frames, "
              f"{result['can']['bits_per_period_median']} bits per period (median), "
              f"{result['can']['bits_per_period_mean']:.0f} on average (computed "
              f"{result['can']['bits_per_period_computed']:.0f} with the gripper's TPDOs "
              f"every 10th, worst case {result['can']['bits_per_period_worst_case']:.0f}: at "
              f"most {result['can']['max_rate_at_1Mbit_hz']} Hz at 1 Mbit/s)",
              "worst travel under a held full torque [mrad, max over joints]: " + ", ".join(
                  f"{ms} ms {max(v):.0f}"
                  for ms, v in result["held_torque_travel"]["mrad_after_ms"].items()),
              "travel in the stop [mrad, max over joints], stop action vs outputs off "
              "(unbraked): " + "; ".join(
                  f"{name} {max(map(abs, r['with_action_mrad'])):.1f} vs "
                  f"{max(map(abs, r['outputs_off_unbraked_mrad'])):.0f}"
                  for name, r in result["stop_travel"].items()),
              "moving reference (examples/sine_realtime.toml), max error %, simulated → "
              "real-time HIL (target ≤ 2× + 0.1):"]
    lines += [f"  {name:<20} {r['simulated_pct']:.3f} → "
              f"{'-' if r['hil_pct'] is None else format(r['hil_pct'], '.3f')}  "
              f"({'met' if r['met'] else 'NOT met'}; {r['skipped_periods']} periods skipped, "
              f"{r['stop_reason']}); C board "
              f"{'-' if r['c_board_pct'] is None else format(r['c_board_pct'], '.3f')} "
              f"(≤ 1.2× the Python board's: {'met' if r['c_board_met'] else 'NOT met'})"
              for name, r in result["realtime_tracking"].items()]
    fw = result["firmware"]
    lines += [f"firmware C core: a Command exchange {fw['core_exchange']['p50_us']:.2f} µs p50 / "
              f"{fw['core_exchange']['p99_us']:.2f} µs p99 alone (-O2, this machine); as an "
              f"emulated board's receive, C {fw['board_exchange']['c']['p50_us']:.1f} / "
              f"{fw['board_exchange']['c']['p99_us']:.1f} µs against Python "
              f"{fw['board_exchange']['python']['p50_us']:.1f} / "
              f"{fw['board_exchange']['python']['p99_us']:.1f} µs; HIL round trip p99 C "
              f"{result['hil']['round_trip_c_board']['p99_us']:.0f} µs; memory (-Os): flash "
              f"{fw['memory']['flash_bytes']} B, static RAM {fw['memory']['static_ram_bytes']} B "
              f"+ the board's state {fw['memory']['board_state_bytes']} B"]
    loop = fw["closed_loop"]
    lines += [f"closed loop, {loop['example']} for {loop['duration_s']:g} s, max error %: "
              f"simulated {loop['simulated_pct']:.3f}; " + "; ".join(
                  f"{board} board " + (loop[board]["skipped"] if "skipped" in loop[board] else
                                       f"{loop[board]['max_error_pct']} "
                                       f"({loop[board]['stop_reason']})")
                  for board in ("python", "c", "qemu"))]
    live = result["dashboard_loop"]
    lines += ["live loop at 1 kHz in its own process, jitter p99 / overruns per 1000 periods, "
              "runs interleaved (target: each UI ≤ 1.5× headless + 50 µs, ≤ headless + 1):"]
    lines += [f"  {name:<9} {live[name]['jitter_p99_us']:.0f} µs / "
              f"{live[name]['overruns_per_1000']:.2f} (median of {len(live[name]['runs'])}: "
              + ", ".join(f"{r['jitter_p99_us']:.0f} µs / {r['overruns_per_1000']:.2f}"
                          for r in live[name]["runs"]) + ")"
              for name in ("headless", "dashboard", "foxglove", "browser")
              if "not_run" not in live[name]]
    if "not_run" in live["browser"]:
        lines += [f"  browser   not run: {live['browser']['not_run']}"]
    lines += [f"  {'met' if live['met'] else 'NOT met'}"]
    lines += ["lost frames (1 % in one direction) over the real-time emulator, worst of the "
              "runs: error / the lossless run's (target ≤ 1.2), d̂'s jump at a gap / its "
              "p99.9 elsewhere (target ≤ 1.5; in brackets over the whole run, with the "
              "observer's start), stops:"]
    lines += [f"  {name:<34} {r['error_ratio']:.2f}  {r['worst_jump_ratio']:.2f} "
              f"({r['worst_jump_ratio_whole_run']:.2f})  "
              f"{r['stops']}  ({'met' if r['met'] else 'NOT met'})"
              for name, r in result["lost_frames"].items()]
    lines += ["a loaded host (CPU-bound processes beside the loop), sine_realtime: completed "
              "within 2× simulated + 0.1 %, or overrun; never a stop that blames the arm:"]
    for key, label in (("loaded_host", "default priority"),
                       ("loaded_host_normal_class", "[loop] priority = 0")):
        lines += [f"  {name:<14} {label}, {', '.join(r['scheduling'])}: {r['stops']} errors "
                  f"{r['errors_pct']} (bound {r['bound_pct']}; "
                  f"{'met' if r['met'] else 'NOT met'})" for name, r in result[key].items()]
    col = result["collision_detection"]
    lines += ["collision residual, calibrated bound: detection delay [ms] per pulse size "
              "[τmax] (- not caught):"]
    lines += [f"  {name:<34} bound {r['bound_frac']:.3f} τmax tracking, "
              f"{r['transient_bound_frac']:.3f} in transients: " + ", ".join(
        f"{f:g} {'-' if d is None else format(d, '.0f')}"
        for f, d in zip(r["fractions_of_tau_max"], r["delay_ms"], strict=True))
        for name, r in col["delays"].items()]
    matrix = col["false_alarms"]
    lines += [f"  false alarms: {len(matrix['false_alarms'])} in {matrix['runs']} runs "
              f"(examples × laws × observers × drives, each calibrated on itself); other "
              f"stops: {len(matrix['other_stops'])}"]
    return "\n".join(lines)
