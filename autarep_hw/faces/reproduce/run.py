"""``autarep reproduce --out DIR``: the paper's Table 1 and Figures 3–9 on a stated scenario,
the delay margin (``delay_margin.py``: Fig. 10 and delay_margin.json), Fig. 11: a step on
the ideal and on the DC-servo drive, what a rate costs (``rates.py``: Fig. 13 and
rates.json), and pick and place with a payload (``pick_and_place.py``: Fig. 14 and
pick_and_place.json).

The scenario is ``examples/default.toml`` (also recorded in table1.json); the figure runs are the
``examples/fig*.toml`` files. All runs are independent and go to one process per core.
"""

from __future__ import annotations

import copy
import json
import tomllib
from pathlib import Path
from typing import Any

import numpy as np

from autarep_hw import metrics
from autarep_hw.config import EXAMPLES, ExperimentConfig, default_config
from autarep_hw.faces.jobs import Job, JobResult, run_jobs
from autarep_hw.faces.reproduce import delay_margin, pick_and_place, rates

OBSERVERS = ("none", "paper", "ndob", "momentum")
WITH_DO = "momentum"          # the observer of the "with DO" column (the default observer)
PAPER = {"smc": {"without_do": 1.8, "with_do": 0.0}, "pbc": {"without_do": 8.4, "with_do": 0.8}}
COLUMNS = ("t", "q_d", "q", "tau", "d_hat", "d_true")


def _example(name: str) -> dict[str, Any]:
    doc: dict[str, Any] = tomllib.loads((EXAMPLES / name).read_text())
    return doc


def table_jobs() -> list[Job]:
    base = default_config().doc
    jobs = []
    for controller in ("smc", "pbc"):
        for observer in OBSERVERS:
            doc = copy.deepcopy(base)
            doc["controller"] = {"type": controller}
            doc["observer"] = {"type": observer}
            jobs.append(Job(doc, f"table1 {controller}+{observer}", COLUMNS,
                            {"controller": controller, "observer": observer}))
    return jobs


def figure_jobs() -> list[Job]:
    names = ["fig3_smc_step_waist.toml", "fig4a_smc_ramp_elbow.toml", "fig4b_smc_sine_wrist.toml",
             "fig5_pbc_step_shoulder.toml", "fig6a_pbc_sine_elbow.toml",
             "fig6b_pbc_ramp_wrist.toml"]
    jobs = [Job(_example(n), n, COLUMNS, {"figure": n.split(".")[0]}) for n in names]
    boundary = _example("fig3_smc_step_waist.toml")
    boundary["controller"]["switching"] = "sat"
    jobs.append(Job(boundary, "fig3 boundary layer", COLUMNS, {"figure": "fig3_sat"}))
    for drive in ("ideal", "dc_servo"):           # Fig. 11: the step on each drive
        doc = copy.deepcopy(boundary)
        doc["observer"] = {"type": "momentum"}
        doc["trajectory"]["amplitude_rad"] = 0.9
        doc["plant"]["drive"] = drive
        if drive == "ideal":          # faster than the drives can go: examples/ideal_drive.toml
            doc.setdefault("safety", {})["velocity_limit_rad_s"] = 20.0
        jobs.append(Job(doc, f"fig11 {drive}", (*COLUMNS, "qd"), {"figure": f"fig11_{drive}"}))
    return jobs


def row(result: JobResult, config: ExperimentConfig) -> dict[str, Any]:
    """One line of the table: the paper's metric and the columns the paper lacks."""
    s, c = result.summary, result.columns
    amplitude = config.trajectory.reference_amplitude(config.duration_s)
    obs = s["observer_rms_error_nm"]
    return {
        "controller": s["controller"], "observer": s["observer"],
        "max_error_pct": round(metrics.worst(s["max_error_pct"]), 6),
        "max_error_pct_per_joint": s["max_error_pct"],
        "rms_error_rad": round(max(v for v in s["rms_error_rad"] if v is not None), 7),
        "settling_time_s": metrics.settling_time(c["t"], c["q_d"], c["q"], amplitude,
                                                 config.trajectory.start_s),
        "rms_torque_nm": round(float(np.sqrt(np.mean(c["tau"] ** 2))), 4),
        "chattering_nm_per_s": round(sum(metrics.chattering(c["tau"], config.duration_s)), 2),
        "observer_rms_error_nm": None if s["observer"] == "none" else round(max(obs), 6),
        # the demo table's column: the same, with d̂ = 0 without an observer (the RMS of the
        # disturbance itself); None on hardware
        "estimate_rms_error_nm": None if obs is None else round(max(obs), 6),
        "stop_reason": s["stop_reason"],
    }


def scenario(rows: list[JobResult], config: ExperimentConfig) -> dict[str, Any]:
    doc = config.doc
    return {
        "description": "built-in AUTAREP model; plant mass scale 1.10, nominal friction and "
                       "encoder quantisation; 1 kHz; 0.5 rad step on every joint at t = 0; "
                       "disturbance on every joint's input 0.20·τmax·sin(2π·1 Hz·t) + 0.10·τmax "
                       "step at t = 2 s; 6 s; metric = max over joints of max_error_pct "
                       "(window t ≥ 1 s)",
        "file": "examples/default.toml",
        "torque_limit_nm": config.robot.torque_limit.tolist(),
        "plant": doc.get("plant", {}),
        "disturbance": doc.get("disturbance", []),
        "trajectory": doc.get("trajectory", {}),
        "loop": doc.get("loop", {}),
        "gains": {f"{r.summary['controller']}+{r.summary['observer']}": r.summary["gains"]
                  for r in rows},
    }


def table(results: list[JobResult]) -> dict[str, Any]:
    config = default_config()
    rows = [row(r, config) for r in results]
    out: dict[str, Any] = {}
    for controller in ("smc", "pbc"):
        mine = {r["observer"]: r["max_error_pct"] for r in rows if r["controller"] == controller}
        out[controller] = {"without_do": mine["none"], "with_do": mine[WITH_DO],
                           "with_do_observer": WITH_DO,
                           "improvement": round(mine["none"] / max(mine[WITH_DO], 1e-12), 1),
                           **{f"with_{o}": mine[o] for o in OBSERVERS[1:]}}
    out["rows"] = rows
    out["paper"] = PAPER
    out["scenario"] = scenario(results, config)
    return out


def markdown(t: dict[str, Any]) -> str:
    lines = ["| controller | observer | max error % | RMS error [rad] | settling [s] | "
             "RMS τ [N·m] | chattering [N·m/s] | observer RMS [N·m] |",
             "|---|---|---:|---:|---:|---:|---:|---:|"]
    for r in t["rows"]:
        settle = "—" if r["settling_time_s"] is None else f"{r['settling_time_s']:.3f}"
        obs = "—" if r["observer_rms_error_nm"] is None else f"{r['observer_rms_error_nm']:.3f}"
        lines.append(f"| {r['controller'].upper()} | {r['observer']} | {r['max_error_pct']:.3f} "
                     f"| {r['rms_error_rad']:.2e} | {settle} | {r['rms_torque_nm']:.3f} | "
                     f"{r['chattering_nm_per_s']:.1f} | {obs} |")
    lines += ["", "| | paper, without DO | paper, with DO | here, without DO | "
              f"here, with DO ({WITH_DO}) | improvement |", "|---|---:|---:|---:|---:|---:|"]
    for c in ("smc", "pbc"):
        lines.append(f"| {c.upper()} | {PAPER[c]['without_do']} | {PAPER[c]['with_do']} | "
                     f"{t[c]['without_do']:.3f} | {t[c]['with_do']:.3f} | "
                     f"{t[c]['improvement']}× |")
    step = t["scenario"]["trajectory"]["amplitude_rad"]
    lines += ["", "max error % = max over joints and over t ≥ 1 s of |q_d − q| / "
              f"{step} rad × 100; "
              "settling = time after which every joint stays within 2 % of the step (— never); "
              "chattering = Σ over joints of the total variation of τ per second."]
    return "\n".join(lines) + "\n"


def reproduce(out_dir: Path, workers: int | None = None) -> dict[str, Any]:
    """Run everything on ``workers`` local processes (default: one per core), write
    table1.md, table1.json and the figures; returns the table."""
    from autarep_hw.faces.reproduce import figures  # matplotlib only when figures are drawn

    out_dir.mkdir(parents=True, exist_ok=True)
    tjobs, fjobs = table_jobs(), figure_jobs()
    djobs, rjobs, pjobs = delay_margin.jobs(tjobs), rates.jobs(), pick_and_place.jobs()
    results = run_jobs(tjobs + fjobs + djobs + rjobs + pjobs, workers=workers)
    pick_results = results[len(results) - len(pjobs) :]
    results = results[: len(results) - len(pjobs)]
    table_results = results[: len(tjobs)]
    figure_results = results[len(tjobs) : len(tjobs) + len(fjobs)]
    delay_results = results[len(tjobs) + len(fjobs) : len(tjobs) + len(fjobs) + len(djobs)]
    t = table(table_results)
    (out_dir / "table1.json").write_text(json.dumps(t, indent=2) + "\n")
    (out_dir / "table1.md").write_text(markdown(t))
    margin = delay_margin.table(delay_results)
    (out_dir / "delay_margin.json").write_text(json.dumps(margin, indent=2) + "\n")
    figures.fig10(out_dir, margin)
    rate_table = rates.table(results[len(results) - len(rjobs) :])
    (out_dir / "rates.json").write_text(json.dumps(rate_table, indent=2) + "\n")
    figures.fig13(out_dir, rate_table)
    pick_table = pick_and_place.table(pick_results)
    (out_dir / "pick_and_place.json").write_text(json.dumps(pick_table, indent=2) + "\n")
    figures.fig14(out_dir, pick_results, pick_table, pick_and_place.config().robot)
    by_figure = {r.job.tag["figure"]: r for r in figure_results}
    by_run = {(r.job.tag["controller"], r.job.tag["observer"]): r for r in table_results}
    config = default_config()
    figures.draw_all(out_dir, by_figure, by_run,
                     config.trajectory.reference_amplitude(config.duration_s))
    figures.fig11(out_dir, by_figure["fig11_ideal"], by_figure["fig11_dc_servo"], config.robot)
    figures.fig12(out_dir, by_run[("smc", "momentum")], config.robot)
    return t
