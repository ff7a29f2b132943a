"""The figures the README and docs/ quote, rendered from the committed outputs of the commands
that produce them: ``docs/figures/table1.json`` and ``delay_margin.json`` (``autarep
reproduce --out docs/figures``) and ``benchmarks/results.json`` (``autarep bench --json``).

The Markdown files call these functions from cog blocks (``<!-- [[[cog … ]]] -->`` …
``<!-- [[[end]]] -->``): ``make docs`` (and ``make bench``, after its run) regenerates the
text between the markers, and tests/test_docs.py fails when a file differs from what its
blocks generate — a number a command produces is never typed by hand. Paths are relative to
the repository's root (cog runs there).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

TABLE1 = "docs/figures/table1.json"
DELAY_MARGIN = "docs/figures/delay_margin.json"
RATES = "docs/figures/rates.json"
PICK_AND_PLACE = "docs/figures/pick_and_place.json"
RESULTS = "benchmarks/results.json"


def load(path: str | Path) -> dict[str, Any]:
    data: dict[str, Any] = json.loads(Path(path).read_text())
    return data


def demo_table(path: str = TABLE1) -> str:
    """What ``autarep demo`` (and ``make run`` without a terminal) prints, as a fenced block,
    from the Table 1 runs (the same eight runs)."""
    from autarep_hw.config import default_config
    from autarep_hw.faces import demo
    rows = {(r["controller"], r["observer"]): r for r in load(path)["rows"]}
    lines = [demo.scenario_line(default_config(), demo.BUILT_IN), demo.HEADER]
    for key in demo.RUNS:
        r = rows[key]
        lines.append(demo.row_line(*key, r["max_error_pct"], r["estimate_rms_error_nm"],
                                   r["stop_reason"]))
    return "```\n" + "\n".join([*lines, demo.FOOTER]) + "\n```\n"


def table1(path: str = TABLE1) -> str:
    """Table 1 as ``autarep reproduce`` writes it (table1.md), from table1.json."""
    from autarep_hw.faces.reproduce.run import markdown
    return markdown(load(path))


def improvement(controller: str, path: str = TABLE1) -> str:
    """'3.273 % → 0.048 % (67.8×)': the controller's max error without and with the DO."""
    t = load(path)[controller]
    return f"{t['without_do']:.3f} % → {t['with_do']:.3f} % ({t['improvement']}×)"


def delay_margin(path: str = DELAY_MARGIN) -> str:
    """The delay margin's findings, from delay_margin.json: each DO run at one period of delay
    against zero, and the worst DO run at the sweep's end."""
    d = load(path)
    periods = d["delay_periods"]
    one, last = periods.index(1.0), len(periods) - 1
    runs = {k: v for k, v in d["runs"].items() if not k.endswith("+none")}
    stable = all(all(d["stable"][k]) for k in runs)
    worst_ratio = max(d["ratio_at_one_period"][k] for k in runs)
    worst_end = max(runs, key=lambda k: runs[k][last])

    def change(key: str, at: int) -> str:
        return f"{key} {runs[key][0]:.3f} → {runs[key][at]:.3f} %"

    return (f"At one period of delay every DO run "
            f"{'stays stable' if stable else 'is NOT stable everywhere'} and within "
            f"{worst_ratio:.2f}× of its zero-delay error ({change('smc+momentum', one)}, "
            f"{change('pbc+momentum', one)}); at the sweep's end, {periods[last]:g} periods, "
            f"the worst run with a DO is {worst_end} at {runs[worst_end][last]:.3f} % "
            f"(smc+momentum {runs['smc+momentum'][last]:.3f} %). The zero-delay end is "
            f"Table 1 exactly.\n")


def rate_table(path: str = RATES) -> str:
    """Max error % at each rate per scenario, law and observer, with the 200 Hz : 1 kHz ratio
    (``rates.table``); a run that stopped shows its reason."""
    t = load(path)
    rates = t["rates_hz"]
    lines = ["| scenario | law + observer | " + " | ".join(f"{r:g} Hz" for r in rates)
             + " | 200 Hz ÷ 1 kHz |", "|---|---|" + "---:|" * (len(rates) + 1)]
    for key, errors in t["runs"].items():
        scenario, run = key.split(" ")
        law, observer = run.split("+")
        cells = [f"{e:.3f}" if stop == "completed" else f"{stop} ({e:.3f})"
                 for e, stop in zip(errors, t["stops"][key], strict=True)]
        lines.append(f"| {scenario} | {law.upper()} + {observer} | " + " | ".join(cells)
                     + f" | {t['ratio_200_to_1000'][key]:.1f}× |")
    return "\n".join(lines) + "\n"


def pick_and_place_table(path: str = PICK_AND_PLACE) -> str:
    """The tool's error [mm] at each waypoint and its largest while carrying, per observer, and
    d̂ on the shoulder and elbow in each phase (``pick_and_place.table``)."""
    t = load(path)
    count = len(t["rows"][0]["at_waypoints_mm"])
    lines = ["| observer | " + " | ".join(f"at {i + 1}" for i in range(count))
             + " | largest, carrying | ÷ without DO | d̂ shoulder, elbow [N·m]: before → "
             "carrying → after | d̂'s step at the grasp |", "|---|" + "---:|" * (count + 2)
             + "---|---|"]
    for r in t["rows"]:
        at = " | ".join("—" if e is None else f"{e:.3f}" for e in r["at_waypoints_mm"])
        d_hat = " → ".join(", ".join(f"{v:+.2f}" for v in r[f"{phase}_d_hat_shoulder_elbow_nm"])
                           for phase in ("before", "carrying", "after"))
        step = ", ".join(f"{v:+.2f}" for v in r["grasp_step_d_hat_shoulder_elbow_nm"])
        lines.append(f"| {r['observer']} | {at} | {r['carrying_max_mm']:.3f} | "
                     f"{t['carrying_ratio'][r['observer']]:.2f} | {d_hat} | {step} |")
    return "\n".join(lines) + "\n"


def pct(value: float | None) -> str:
    """A max error % as the tables print it; "—" where there is none."""
    return "—" if value is None else f"{value:.3f}"


def realtime_tracking(path: str = RESULTS) -> str:
    """The real-time HIL tracking table: simulated, Python board, C board, bound."""
    r = load(path)["realtime_tracking"]
    lines = ["| law @ rate | simulated | real-time HIL, Python board | real-time HIL, C board "
             "| bound (2× + 0.1) | met |", "|---|---:|---:|---:|---:|---|"]
    for key, c in r.items():
        law, rate = key.split("@")
        met = "yes" if c["met"] and c.get("c_board_met", True) else "**no**"
        lines.append(f"| {law}, {rate} Hz | {pct(c['simulated_pct'])} | {pct(c['hil_pct'])} | "
                     f"{pct(c.get('c_board_pct'))} | {pct(c['bound_pct'])} | {met} |")
    return "\n".join(lines) + "\n"


def cli_speed(path: str = RESULTS) -> str:
    """'`autarep --version` 0.21 s; `autarep sim` (6 s) 1.52 s, 6.4× real time' (medians)."""
    c = load(path)["cli"]
    return (f"`autarep --version` takes {c['version_s']:.2f} s and the default 6 s "
            f"simulation {c['sim_s']:.2f} s of wall time ({c['sim_real_time_factor']:.1f}× "
            f"real time; medians of {c['runs']} whole processes, `autarep bench`)")


def machine(path: str = RESULTS) -> str:
    m = load(path)["machine"]
    return (f"{m['cores']} cores, {m['cpu']}, Python {m['python']}, NumPy {m['numpy']}, "
            f"Pinocchio {m['pinocchio']}")


def lost_frames(path: str = RESULTS) -> str:
    """Each lost-frame cell: stops, error lossless → worst lossy, jump ratio and gaps where
    the error is scored (over the whole run in brackets), met."""
    lines = ["| scenario / law / direction | completed | max error %, lossless → worst lossy "
             "| jump ratio, worst (whole run) | lost frames a run (whole run) | met |",
             "|---|---:|---:|---:|---:|---|"]
    for key, c in load(path)["lost_frames"].items():
        done = c["stops"].get("completed", 0)
        lines.append(f"| {key} | {done} / {c['runs']} | {c['clean_error_pct']:.4f} → "
                     f"{c['worst_error_pct']:.4f} ({c['error_ratio']:.2f}×) | "
                     f"{c['worst_jump_ratio']:.2f} ({c['worst_jump_ratio_whole_run']:.2f}) | "
                     f"{c['gaps_per_run']:.0f} ({c['gaps_per_run_whole_run']:.0f}) | "
                     f"{'yes' if c['met'] else '**no**'} |")
    return "\n".join(lines) + "\n"


def _span(values: list[float], digits: int = 2) -> str:
    """"a–b" of the values (one value: "a")."""
    low, high = f"{min(values):.{digits}f}", f"{max(values):.{digits}f}"
    return low if low == high else f"{low}–{high}"


def lost_frames_summary(path: str = RESULTS) -> str:
    """docs/safety.md's sentences on the lost-frame cells: runs completed, the worst error
    ratio, the jump ratios where the error is scored and over the whole run, cells met."""
    cells = load(path)["lost_frames"].values()
    runs = sum(c["runs"] for c in cells)
    done = sum(c["stops"].get("completed", 0) for c in cells)
    met = sum(bool(c["met"]) for c in cells)
    return (f"{done} of {runs} runs complete, and tracking stays close to the lossless run's "
            f"({max(c['error_ratio'] for c in cells):.2f}× at worst; target 1.2×). Where the "
            "error is scored (from 1 s after the reference starts), d̂'s largest jump across a "
            f"lost frame is {_span([c['worst_jump_ratio'] for c in cells])}× the 99.9th "
            "percentile of its jumps between regular samples (target 1.5×); over the whole "
            f"run it is {_span([c['worst_jump_ratio_whole_run'] for c in cells])}×. "
            f"{met} of {len(cells)} cells meet both targets.\n")


def loaded_host_summary(path: str = RESULTS) -> str:
    """docs/safety.md's sentences on the loaded-host cells: in what class the loop ran, the cells
    within their bound (or stopped as overrun), and the same cells in the normal class."""
    results = load(path)
    lines = []
    for key, label in (("loaded_host", "With the default priority"),
                       ("loaded_host_normal_class", "With `[loop] priority = 0`")):
        cells = results[key]
        scheduling = sorted({got for c in cells.values() for got in c["scheduling"]})
        missed = [(name, c) for name, c in cells.items() if not c["met"]]
        skipped = [n for c in cells.values() for n in c["skipped_periods"]]
        periods = next(iter(cells.values()))["periods"]
        text = (f"{label} (the loop ran in {' / '.join(scheduling)}), {len(cells) - len(missed)} "
                f"of {len(cells)} cells are within their bound or stopped as overrun; the runs "
                f"skipped {_span(skipped, 0)} of their {periods} periods")
        if missed:
            text += "; outside it: " + "; ".join(
                f"{name.split('/')[0].upper()} with {name.split('/')[1].split('_')[0]} busy at "
                f"{_span(c['errors_pct'])} % against {c['bound_pct']:.2f} %" for name, c in missed)
        lines.append(text + ".")
    return "\n".join(lines) + "\n"


def loaded_host(path: str = RESULTS) -> str:
    """Each loaded-host cell, with the default priority and in the normal class: the class the
    loop ran in, stops, max error %, skipped periods, overruns and start-lateness p99 [µs] per
    run, the bound, met."""
    lines = ["| law / CPU-bound processes beside the loop | the loop ran in | stops "
             "| max error % per run | periods skipped | overruns | lateness p99 µs "
             "| bound % | met |",
             "|---|---|---|---|---|---|---|---:|---|"]
    results = load(path)

    def each(values: list[Any], spec: str = "") -> str:
        return ", ".join(format(v, spec) for v in values)

    for key in ("loaded_host", "loaded_host_normal_class"):
        for name, c in results[key].items():
            stops = ", ".join(f"{reason} {n}" for reason, n in c["stops"].items())
            lines.append(f"| {name} | {' / '.join(c['scheduling'])} | {stops} | "
                         f"{each(c['errors_pct'], '.3f')} | {each(c['skipped_periods'])} | "
                         f"{each(c['overruns'])} | {each(c['jitter_p99_us'], '.0f')} | "
                         f"{c['bound_pct']:.3f} | {'yes' if c['met'] else '**no**'} |")
    return "\n".join(lines) + "\n"


def collision_summary(path: str = RESULTS) -> str:
    """The README's sentence on collision detection: the delay of a 0.3 τmax pulse over the
    bench's cases, the cases within 20 ms, the false alarms."""
    d = load(path)["collision_detection"]
    at = [c["delay_ms"][c["fractions_of_tau_max"].index(0.3)] for c in d["delays"].values()]
    caught = [ms for ms in at if ms is not None]
    met = sum(c["met"] for c in d["delays"].values())
    alarms = d["false_alarms"]
    delay = f"in {_span(caught, 0)} ms" if caught else "not at all"
    return (f"A 50 ms push of 0.3 × τmax on the shoulder or elbow is caught {delay} while the "
            f"arm tracks its reference ({met} of {len(at)} of the bench's cases within 20 ms), "
            f"and {len(alarms['false_alarms'])} of {alarms['runs']} healthy runs of the "
            "examples × laws × observers × drives stop for a collision.\n")


def collision_delays(path: str = RESULTS) -> str:
    """The collision residual's detection delay [ms] per pulse size (– not caught in time)."""
    d = load(path)["collision_detection"]
    cases = d["delays"]
    sizes = next(iter(cases.values()))["fractions_of_tau_max"]
    lines = ["| case / joint | bound [τmax], tracking / transient | "
             + " | ".join(f"{s:g}" for s in sizes) + " |",
             "|---|---:|" + "---:|" * len(sizes)]
    for key, c in cases.items():
        delays = " | ".join("–" if ms is None else f"{ms:.0f}" for ms in c["delay_ms"])
        lines.append(f"| {key} | {c['bound_frac']:.3f} / {c['transient_bound_frac']:.3f} | "
                     f"{delays} |")
    alarms = d["false_alarms"]
    lines += ["", f"False alarms: {len(alarms['false_alarms'])} in {alarms['runs']} healthy "
              f"runs; other stops: {len(alarms['other_stops'])}."]
    return "\n".join(lines) + "\n"


def can_rates(path: str = RESULTS) -> str:
    """The CAN backend's exchange time and overruns per rate, ideal bus and wire-timed."""
    c = load(path)["can"]

    def shares(rates: dict[str, Any]) -> str:
        return " / ".join(f"{rate} Hz {100 * r['overrun_share']:.1f} %"
                          + (f" ({r['stop_reason']})" if r["stop_reason"] != "completed" else "")
                          for rate, r in rates.items())

    ex = c["exchange"]
    return "\n".join([
        "| | ideal bus (`virtual`) | frames with their wire time at 1 Mbit/s |",
        "|---|---|---|",
        f"| one period's exchange (RPDOs, SYNC, TPDOs), p50 / p99 | {ex['p50_us']:.0f} / "
        f"{ex['p99_us']:.0f} µs | + the frames' wire time |",
        f"| overruns per rate | {shares(c['rates'])} | {shares(c['rates_at_1Mbit_wire'])} |",
        f"| **highest rate with < 1 % overruns** | **{c['max_rate_hz']:g} Hz** | "
        f"**{c['max_rate_at_1Mbit_wire_hz']:g} Hz** (the bus carries "
        f"{c['max_rate_at_1Mbit_hz']} Hz) |"]) + "\n"


def dashboard_loop(path: str = RESULTS) -> str:
    """The live loop's jitter headless, with the dashboard drawing, with it serving Foxglove
    too and with it in a browser (medians of runs)."""
    d = load(path)["dashboard_loop"]
    h, u, f, b = d["headless"], d["dashboard"], d["foxglove"], d.get("browser", {})
    browser = (f", {b['jitter_p99_us']:.0f} µs and {b['overruns_per_1000']:.2f} in Chromium "
               "(`--web`)" if "runs" in b else "")
    return (f"In `autarep bench` the 1 kHz loop in its own process kept jitter p99 "
            f"{u['jitter_p99_us']:.0f} µs and {u['overruns_per_1000']:.2f} overruns per 1000 "
            f"periods with the dashboard drawing, {f['jitter_p99_us']:.0f} µs and "
            f"{f['overruns_per_1000']:.2f} with it also serving Foxglove (a client subscribed, "
            f"{f['messages_median']:.0f} messages){browser}, against "
            f"{h['jitter_p99_us']:.0f} µs and "
            f"{h['overruns_per_1000']:.2f} headless (medians of {len(h['runs'])} interleaved "
            f"runs; target met: {'yes' if d['met'] else 'no'}).\n")


def stop_travel(path: str = RESULTS) -> str:
    """How far the arm moves in each measured stop, with its action and with the outputs off
    on an unbraked arm (max over the joints [mrad])."""
    cases = load(path)["stop_travel"]

    def worst(values: list[float]) -> str:
        return f"{max(abs(v) for v in values):.1f}"

    parts = []
    for name, c in cases.items():
        moved = c["with_action_mrad"]
        if c["action"] == "yield":
            joint = max(range(len(moved)), key=lambda j: abs(moved[j]))
            others = [abs(v) for j, v in enumerate(moved) if j != joint]
            parts.append(f"{name}, {c['action']}: the joint that hit something gives way "
                         f"**{abs(moved[joint]):.0f} mrad**, the holding joints move at most "
                         f"{max(others):.0f} mrad with it")
        else:
            parts.append(f"{name}, {c['action']}: **{worst(moved)} mrad**")
    unbraked = ", ".join(f"{max(abs(v) for v in c['outputs_off_unbraked_mrad']):.0f}"
                         for c in cases.values())
    return ("; ".join(parts) + f". With the outputs off at once on an arm without brakes the "
            f"same stops would let the joints fall and swing **{unbraked} mrad** in the same "
            f"time.\n")


def _csv(path: str | Path) -> list[dict[str, str]]:
    import csv
    with Path(path).open(newline="") as f:
        return list(csv.DictReader(f))


def sweep_range(path: str = "docs/figures/sweep_dc_servo/sweep.csv") -> str:
    """'3.249 → 3.298 % without DO, 0.048 … 0.052 % with momentum' over a committed sweep
    (its first varied key, lowest → highest value)."""
    rows = _csv(path)
    key = next(iter(rows[0]))
    parts = []
    for observer in dict.fromkeys(r["observer"] for r in rows):
        mine = sorted((float(r[key]), float(r["max_error_pct"])) for r in rows
                      if r["observer"] == observer)
        errors = [e for _, e in mine]
        label = "without DO" if observer == "none" else f"with {observer}"
        parts.append(f"{mine[0][1]:.3f} % at {key} = {mine[0][0]:g} → {mine[-1][1]:.3f} % at "
                     f"{mine[-1][0]:g} {label} ({min(errors):.3f} … {max(errors):.3f} % between)")
    return "; ".join(parts)


def tune_fronts(folder: str = "docs/figures/tune", table1_path: str = TABLE1) -> str:
    """Each committed study's front (pareto.csv): its size and ends; on the Table 1 scenario,
    against the shipped gains' run (table1.json, the momentum DO), the front's points that
    beat it on both figures."""
    shipped = {r["controller"]: r for r in load(table1_path)["rows"]
               if r["observer"] == "momentum"}
    lines = ["| study (scenario, law) | points on the front | lowest error % (its chattering "
             "N·m/s) | lowest chattering (its error %) | shipped gains | front points better "
             "on both |", "|---|---:|---:|---:|---:|---|"]
    for study in sorted(Path(folder).iterdir()):
        scenario, _, law = study.name.rpartition("_")
        front = [(float(r["max_error_pct"]), float(r["chattering_nm_per_s"]))
                 for r in _csv(study / "pareto.csv")]
        best_error, best_chatter = min(front), min(front, key=lambda p: p[1])
        if scenario == "default":
            mine = shipped[law]
            ref = (mine["max_error_pct"], mine["chattering_nm_per_s"])
            better = [p for p in front if p[0] < ref[0] and p[1] < ref[1]]
            shipped_text = f"{ref[0]:.4f} %, {ref[1]:.0f}"
            better_text = (f"{len(better)}, e.g. {min(better)[0]:.4f} % at {min(better)[1]:.0f}"
                           if better else "none")
        else:
            shipped_text = better_text = "—"
        lines.append(f"| {scenario}, {law.upper()} | {len(front)} | {best_error[0]:.4f} "
                     f"({best_error[1]:.0f}) | {best_chatter[1]:.0f} ({best_chatter[0]:.4f}) | "
                     f"{shipped_text} | {better_text} |")
    return "\n".join(lines) + "\n"


def held_torque(path: str = RESULTS) -> str:
    """'7 / 27 / **57** / 143 / 460 mrad after 10 / 20 / 30 / 50 / 100 ms': the worst joint's
    travel while a board holds full torque (the default watchdog's figure in bold)."""
    travel = load(path)["held_torque_travel"]["mrad_after_ms"]
    figures = " / ".join(f"**{max(v):.0f}**" if ms == "30" else f"{max(v):.0f}"
                         for ms, v in travel.items())
    return f"{figures} mrad after {' / '.join(travel)} ms"
