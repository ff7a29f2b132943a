"""``autarep demo``: the Table 1 scenario with SMC and PBC, without and with each observer, as
one table — what ``make run`` prints without a terminal. The table's lines are formatted here
for the command and for the README (``autarep_hw.faces.docs.figures``), so both say the same."""

from __future__ import annotations

from pathlib import Path

from autarep_hw.config import ExperimentConfig

RUNS = tuple((c, o) for c in ("smc", "pbc") for o in ("none", "paper", "ndob", "momentum"))
HEADER = f"{'controller':<11}{'observer':<10}{'max error %':>12}{'obs. RMS N·m':>14}  stop"
BUILT_IN = "built-in examples/default.toml"
FOOTER = "max error % = max over joints and over t ≥ 1 s of |q_d − q| / step size × 100"


def scenario_line(base: ExperimentConfig, name: str) -> str:
    return (f"scenario: {name} ({base.duration_s:g} s at {base.rate_hz:g} Hz, "
            f"{len(base.doc.get('disturbance', []))} disturbance entries)")


def row_line(controller: str, observer: str, worst_pct: float, estimate_rms_nm: float | None,
             stop_reason: str) -> str:
    """One run: the worst joint's max error [%], its RMS of d̂ − d_true [N·m] (None: not known,
    on hardware), how it stopped."""
    obs = "-" if estimate_rms_nm is None else f"{estimate_rms_nm:.3f}"
    return f"{controller:<11}{observer:<10}{worst_pct:>12.3f}{obs:>14}  {stop_reason}"


def run(base: ExperimentConfig, name: str, out: Path | None) -> int:
    """Print the table as the runs finish (each run's files under ``out``); the worst exit
    code of the runs."""
    from autarep_hw.experiment import run_experiment, worst_error_pct
    print(scenario_line(base, name))
    print(HEADER)
    code = 0
    at_waypoints: list[tuple[str, str, list[float | None]]] = []
    for controller, observer in RUNS:
        result = run_experiment(base.override(controller=controller, observer=observer),
                                out_dir=out / f"{controller}_{observer}" if out else None)
        s = result.summary
        obs = s["observer_rms_error_nm"]
        print(row_line(controller, observer, worst_error_pct(s), max(obs) if obs else None,
                       s["stop_reason"]))
        code = max(code, result.exit_code)
        if "at_waypoints" in s.get("tool_error_mm", {}):
            at_waypoints.append((controller, observer, s["tool_error_mm"]["at_waypoints"]))
    print(FOOTER)
    if at_waypoints:
        print(*waypoint_lines(at_waypoints), sep="\n")
    return code


def waypoint_lines(rows: list[tuple[str, str, list[float | None]]]) -> list[str]:
    """For a waypoints scenario: the tool's error [mm] at each waypoint's arrival, a row per
    run (controller, observer, summary.json's ``tool_error_mm.at_waypoints``; "-": the run
    ended before it)."""
    count = len(rows[0][2])
    lines = ["tool error at each waypoint [mm]:",
             f"{'controller':<11}{'observer':<10}" + "".join(f"{k:>8}" for k in
                                                           range(1, count + 1))]
    for controller, observer, at in rows:
        lines.append(f"{controller:<11}{observer:<10}" + "".join(
            f"{'-':>8}" if e is None else f"{e:>8.3f}" for e in at))
    return lines
