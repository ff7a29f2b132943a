"""The benchmarks' table — each figure of ``benchmarks/results.json``, its target and whether
it is met — as Markdown for docs/benchmarks.md (a cog block; ``autarep_hw.faces.docs.figures``
says how the docs are generated)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from autarep_hw.faces.docs.figures import RESULTS, load, pct

# a row: what is measured, the measured text, the target's text, met (None: reported only)
Row = tuple[str, str, str, bool | None]


def _us(x: float) -> str:
    return f"{x:.2f} µs" if x < 10 else f"{x:.1f} µs" if x < 100 else f"{x:.0f} µs"


def _cells_met(cells: dict[str, Any]) -> tuple[int, int]:
    return sum(bool(c["met"]) for c in cells.values()), len(cells)


def _speed(r: dict[str, Any]) -> list[Row]:
    steps, floor = r["control_step_us"], r["pinocchio_floor_us"]
    slowest = max(steps, key=steps.get)
    own = r["step_over_own_calls"]
    lo, hi = min(own, key=own.get), max(own, key=own.get)
    cli, plant = r["cli"], r["plant_period_us"]
    return [
        (f"slowest control step ({slowest}: model, observer, law, limits, commit)",
         _us(steps[slowest]), "", None),
        ("Pinocchio floor (crba + Coriolis matrix + gravity)", _us(floor), "", None),
        ("slowest step / floor", f"{r['slowest_step_over_floor']:.2f}×", "≤ 5×",
         r["slowest_step_over_floor"] <= 5.0),
        ("each step / exactly the Pinocchio calls it makes",
         f"{own[lo]:.2f}× ({lo}) … {own[hi]:.2f}× ({hi})", "≤ 5×", own[hi] <= 5.0),
        *_peer_rows(r),
        ("the simulated arm per 1 kHz period: its step / the whole `write`",
         f"{_us(plant['step_us'])} / {_us(plant['write_us'])}", "", None),
        *_budget_row(r),
        (f"`autarep --version`, whole process, median of {cli['runs']}",
         f"{cli['version_s']:.2f} s", "≤ 0.3 s", cli["version_s"] <= 0.3),
        (f"`autarep sim`, default 6 s scenario, whole process, median of {cli['runs']}",
         f"{cli['sim_s']:.2f} s ({cli['sim_real_time_factor']:.1f}× real time)",
         "≥ 25× (issue 28)", cli["sim_real_time_factor"] >= 25.0),
        *_sim_speed_rows(r),
    ]


def _sim_speed_rows(r: dict[str, Any]) -> list[Row]:
    cli, speed = r["cli"], r.get("sim_speed")
    if speed is None or "ideal_sim_s" not in cli:     # results from before these figures
        return []
    factor = speed["run_experiment_real_time_factor"]
    return [
        ("the same on the ideal drive (examples/ideal_drive.toml)",
         f"{cli['ideal_sim_s']:.2f} s ({cli['ideal_sim_real_time_factor']:.1f}× real time)",
         "≥ 25×", cli["ideal_sim_real_time_factor"] >= 25.0),
        (f"`run_experiment`, default scenario / ideal drive, median of {speed['repeats']}",
         f"{factor['dc_servo']:.1f}× / {factor['ideal']:.1f}× real time", "≥ 30×",
         min(factor.values()) >= 30.0),
        (f"`autarep sweep --workers {speed['sweep_workers']}`, default scenario, "
         f"{speed['sweep_runs']} runs, whole process",
         f"{speed['sweep_runs_per_s']:.2f} runs/s (one process: "
         f"{speed['one_process_runs_per_s']:.2f}; executor "
         f"{speed['executor_overhead_s_per_run'] * 1e3:.0f} ms per run)", "", None),
        *([] if "tune_speed" not in r else [
            (f"`autarep tune --trials {r['tune_speed']['trials']}`, default scenario, whole "
             f"process, median of {r['tune_speed']['repeats']}",
             f"{r['tune_speed']['workers_1_trials_per_s']:.2f} trials/s on 1 process, "
             f"{r['tune_speed']['workers_2_trials_per_s']:.2f} on 2", "", None)]),
    ]


def _peer_rows(r: dict[str, Any]) -> list[Row]:
    peer, ratio = r["peer_step_us"]["roboticstoolbox"], r["peer_over_smc_momentum"]
    if peer is None:                       # the bench extra (roboticstoolbox) not installed
        return [("Robotics Toolbox, the same SMC law on the same DH arm",
                 "not measured (pip install '.[bench]')", "", None)]
    return [("Robotics Toolbox, the same SMC law on the same DH arm", _us(peer), "", None),
            ("peer / our smc+momentum step", f"{ratio:.1f}×", "≥ 100×", ratio >= 100.0)]


def _budget_row(r: dict[str, Any]) -> list[Row]:
    rows: list[Row] = []
    mcap = r.get("mcap")                  # results from before issue 27 have none
    if mcap is not None:
        rows.append((f"`--mcap` on a {mcap['rate_hz']:g} Hz run: writing the file after the "
                     "run, and its size, per second of the run",
                     f"{mcap['write_s_per_run_s']:.3f} s, {mcap['bytes_per_run_s'] / 1e3:.0f} kB",
                     "the loop's period unchanged", None))
    budget = r.get("period_budget")       # results from before issue 28 have none
    if budget is None:
        return rows
    return [*rows, ("one period of the default scenario (all parts) / the Pinocchio floor",
             f"{budget['period_us']:.1f} µs = {budget['period_over_floor']}×", "≤ 8× (issue 28)",
             budget["period_over_floor"] <= 8.0)]


def budget_table(path: str = RESULTS) -> str:
    """Each part's µs per period beside the Pinocchio calls it makes, timed alone."""
    budget = load(path).get("period_budget")
    if budget is None:
        return "Not in the committed results (they predate the budget).\n"
    alone, names = budget["pinocchio_alone_us"], budget["pinocchio_calls"]
    lines = ["| part | µs per period | its Pinocchio calls | those calls alone [µs] |",
             "|---|---:|---|---:|"]
    for part, us in budget["parts_us"].items():
        calls = " + ".join(names[part]) if part in names else "—"
        lines.append(f"| {part} | {us:.1f} | {calls} | "
                     f"{alone[part]:.1f} |" if part in alone else f"| {part} | {us:.1f} | — | — |")
    lines.append(f"| **the whole period** | **{budget['period_us']:.1f}** | | "
                 f"floor {budget['floor_us']:.2f} → **{budget['period_over_floor']}×** |")
    note = f" {budget['note']}" if "note" in budget else ""
    return ("\n".join(lines) + f"\n\n{budget['scenario']}, {budget['periods']} periods; each "
            f"timing wrapper's own {budget['wrapper_overhead_ns']:.0f} ns a call taken out."
            f"{note}\n")


def _real_time(r: dict[str, Any]) -> list[Row]:
    jit, hil, can = r["loop_jitter"], r["hil"], r["can"]
    rt = r["hil"]["round_trip"], r["hil"]["round_trip_c_board"]
    ex = can["exchange"]
    dash = r["dashboard_loop"]
    tracking = _cells_met(r["realtime_tracking"])
    return [
        (f"real-time 1 kHz loop on the simulated arm, {jit['cycles']} periods: jitter p99, max",
         f"{_us(jit['p99_us'])}, {_us(jit['max_us'])}, {jit['overruns']} overruns", "≤ 250 µs",
         jit["p99_us"] <= 250.0),
        ("HIL over a pty, real-time emulator: round trip p50 / p99, Python board; C board",
         f"{_us(rt[0]['p50_us'])} / {_us(rt[0]['p99_us'])}; "
         f"{_us(rt[1]['p50_us'])} / {_us(rt[1]['p99_us'])}", "", None),
        ("HIL: highest loop rate with < 1 % overruns", f"{hil['max_rate_hz']:g} Hz", "≥ 1000 Hz",
         hil["max_rate_hz"] >= 1000.0),
        ("real-time tracking over the emulator within 2× + 0.1 of the simulation (cells)",
         f"{tracking[0]} of {tracking[1]}", "all", tracking[0] == tracking[1]),
        ("CAN, 5 + 1 emulated CiA 402 drives on the virtual bus: one period's exchange p50 / p99",
         f"{_us(ex['p50_us'])} / {_us(ex['p99_us'])}", "", None),
        ("CAN: highest loop rate with < 1 % overruns, ideal bus / frames timed at 1 Mbit/s",
         f"{can['max_rate_hz']:g} Hz / {can['max_rate_at_1Mbit_wire_hz']:g} Hz",
         f"the bus carries {can['max_rate_at_1Mbit_hz']} Hz", None),
        ("CAN: bits per period in a trace (median) against docs/can.md's count",
         f"{can['bits_per_period_median']} (computed {can['bits_per_period_computed']:g}, "
         f"worst {can['bits_per_period_worst_case']:g})", "≈ equal", None),
        ("live loop at 1 kHz in its own process: jitter p99, headless / dashboard drawing / "
         "dashboard serving Foxglove",
         f"{_us(dash['headless']['jitter_p99_us'])} / {_us(dash['dashboard']['jitter_p99_us'])}"
         f" / {_us(dash['foxglove']['jitter_p99_us'])}",
         "dashboard ≤ 1.5× + 50 µs", bool(dash["met"])),
        ("bytes per cycle (5 joints, Command + State, protocol v4)",
         f"{hil['bytes_per_cycle']} B", "docs/protocol.md §8", None),
    ]


def _safety(r: dict[str, Any]) -> list[Row]:
    held = r["held_torque_travel"]["mrad_after_ms"]
    lost, loaded = _cells_met(r["lost_frames"]), _cells_met(r["loaded_host"])
    delays = _cells_met(r["collision_detection"]["delays"])
    alarms = r["collision_detection"]["false_alarms"]
    return [
        ("worst joint's travel while a board holds full torque until its watchdog trips",
         " / ".join(f"{max(v):.0f}" for v in held.values()) + " mrad after "
         + " / ".join(held) + " ms", "chooses the 30 ms default", None),
        ("lost frames (1 % one way, real-time emulator): cells within both targets",
         f"{lost[0]} of {lost[1]}", "all", lost[0] == lost[1]),
        ("a loaded host (1 and 2 busy cores): cells within the tracking bound",
         f"{loaded[0]} of {loaded[1]}", "all", loaded[0] == loaded[1]),
        ("collision residual: cells catching a 0.3 τmax pulse within 20 ms",
         f"{delays[0]} of {delays[1]}", "all", delays[0] == delays[1]),
        ("collision residual: false alarms in healthy runs",
         f"{len(alarms['false_alarms'])} in {alarms['runs']}", "none",
         not alarms["false_alarms"]),
    ]


def _firmware(r: dict[str, Any]) -> list[Row]:
    fw = r["firmware"]
    core, board, mem = fw["core_exchange"], fw["board_exchange"], fw["memory"]
    rows: list[Row] = [
        ("firmware C core: one Command exchange alone, -O2 on this machine, p50 / p99",
         f"{_us(core['p50_us'])} / {_us(core['p99_us'])}", "≤ 200 µs reply deadline",
         core["p99_us"] <= 200.0),
        ("the same as an emulated board's `receive`, C board / Python board (p50)",
         f"{_us(board['c']['p50_us'])} / {_us(board['python']['p50_us'])}", "", None),
        ("firmware C core memory (-Os): flash; static RAM + the board's state",
         f"{mem['flash_bytes']} B; {mem['static_ram_bytes']} B + {mem['board_state_bytes']} B",
         "", None),
    ]
    loop = fw.get("closed_loop")
    if loop is not None:
        boards = "; ".join(
            f"{board} " + (loop[board]["skipped"] if "skipped" in loop[board]
                           else f"{pct(loop[board]['max_error_pct'])}")
            for board in ("python", "c", "qemu"))
        rows.append((f"closed loop over the boards, {loop['example']} for "
                     f"{loop['duration_s']:g} s: max error % (simulated "
                     f"{pct(loop['simulated_pct'])})", boards, "", None))
    return rows


SECTIONS: tuple[tuple[str, Callable[[dict[str, Any]], list[Row]]], ...] = (
    ("Speed", _speed), ("Real time and the links", _real_time),
    ("Safety and robustness", _safety), ("Firmware", _firmware))


def table(path: str = RESULTS) -> str:
    """Every section's rows as one Markdown table, and the machine they were measured on."""
    from autarep_hw.faces.docs.figures import machine
    r = load(path)
    lines = ["| figure | measured | target | met |", "|---|---:|---|---|"]
    for title, rows in SECTIONS:
        lines.append(f"| **{title}** | | | |")
        for label, measured, target, met in rows(r):
            mark = "" if met is None else ("yes" if met else "**no**")
            lines.append(f"| {label} | {measured} | {target or '—'} | {mark} |")
    quick = " (a `--quick` run)" if r.get("quick") else ""
    return "\n".join(lines) + f"\n\nMeasured on {machine(path)}{quick}.\n"
