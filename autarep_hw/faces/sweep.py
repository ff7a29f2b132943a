"""``autarep sweep``: robustness of a configuration over a grid of parameters, with and without DO.

``--vary table.key=start:stop:count`` (inclusive linspace) or ``=a,b,c``; several ``--vary`` form
a full grid; ``--seeds N`` repeats each point with plant seeds 0 … N−1. Every point runs twice:
observer "none" and the config's observer (momentum if the config has none). Runs go through a
``concurrent.futures`` executor: local processes (``--workers N``, default one per core), or a
Dask cluster with ``--dask ADDRESS``.
Writes ``DIR/sweep.csv`` (one row per run) and ``DIR/sweep_<key>.png`` per varied key
(worst max error over the other dimensions against the key, with/without DO).
"""

from __future__ import annotations

import copy
import csv
import itertools
from collections.abc import Sequence
from concurrent.futures import Executor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from autarep_hw import metrics
from autarep_hw.config import ExperimentConfig, from_dict
from autarep_hw.errors import ConfigError
from autarep_hw.faces.jobs import Job, JobResult, dask_client, run_jobs


def _value(token: str) -> int | float:
    """An integer where the text is one (counts, seeds), else a float."""
    try:
        return int(token)
    except ValueError:
        return float(token)


@dataclass(frozen=True)
class Variation:
    table: str
    key: str
    values: tuple[int | float, ...]

    @property
    def name(self) -> str:
        return f"{self.table}.{self.key}"

    @classmethod
    def parse(cls, text: str) -> Variation:
        """``plant.mass_scale=0.7:1.4:15`` or ``plant.mass_scale=0.9,1.0,1.1``."""
        where = f"--vary {text!r}"
        path, sep, spec = text.partition("=")
        table, dot, key = path.partition(".")
        if not sep or not dot or not table or not key:
            raise ConfigError(f"{where}: expected TABLE.KEY=START:STOP:COUNT or TABLE.KEY=A,B,…")
        try:
            if ":" in spec:
                start, stop, count = spec.split(":")
                n = int(count)
                if n < 1:
                    raise ValueError("count must be ≥ 1")
                grid = np.linspace(float(start), float(stop), n)
                integral = all(isinstance(_value(t), int) for t in (start, stop)) and \
                    bool(np.all(grid == np.round(grid)))
                values = tuple(int(v) if integral else round(float(v), 12) for v in grid)
            else:
                values = tuple(_value(v) for v in spec.split(","))
        except ValueError as exc:
            raise ConfigError(f"{where}: {exc}") from None
        return cls(table, key, values)


def grid_jobs(config: ExperimentConfig, variations: Sequence[Variation], seeds: int) -> list[Job]:
    """All runs of the grid, each validated here so a bad value fails before anything runs."""
    with_do = config.observer_type if config.observer_type != "none" else "momentum"
    jobs = []
    for point in itertools.product(*(v.values for v in variations)):
        for seed in range(seeds):
            for observer in ("none", with_do):
                doc = copy.deepcopy(config.doc)
                for variation, value in zip(variations, point, strict=True):
                    doc.setdefault(variation.table, {})[variation.key] = value
                doc.setdefault("plant", {})["seed"] = seed
                # the DO's parameters (varied or not) belong to the DO run only
                doc["observer"] = ({"type": "none"} if observer == "none"
                                   else {**doc.get("observer", {}), "type": observer})
                doc.setdefault("controller", {})["type"] = config.controller_type
                tag = {v.name: value for v, value in zip(variations, point, strict=True)}
                from_dict(doc, f"{config.source} ({tag}, seed {seed})", config.robot)
                jobs.append(Job(doc, config.source, (), {**tag, "seed": seed,
                                                         "observer": observer}))
    return jobs


def write_csv(path: Path, variations: Sequence[Variation], results: list[JobResult]) -> None:
    names = [v.name for v in variations]
    with path.open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow([*names, "seed", "controller", "observer", "max_error_pct",
                         "rms_error_rad", "observer_rms_error_nm", "stop_reason"])
        for r in results:
            s = r.summary
            obs = s["observer_rms_error_nm"]
            writer.writerow([*(r.job.tag[n] for n in names), r.job.tag["seed"], s["controller"],
                             s["observer"], metrics.worst(s["max_error_pct"]),
                             metrics.worst(s["rms_error_rad"]),
                             "" if obs is None or s["observer"] == "none" else max(obs),
                             s["stop_reason"]])


def plot(out_dir: Path, variations: Sequence[Variation], results: list[JobResult]) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    for v in variations:
        fig, ax = plt.subplots(figsize=(6, 4))
        for observer in sorted({r.job.tag["observer"] for r in results}):
            worst = [max(metrics.worst(r.summary["max_error_pct"]) for r in results
                         if r.job.tag[v.name] == x and r.job.tag["observer"] == observer)
                     for x in v.values]
            label = "without DO" if observer == "none" else f"with DO ({observer})"
            ax.semilogy(v.values, worst, "o-", label=label)
        ax.set(xlabel=v.name, ylabel="max error % (worst joint, worst run)",
               title=f"Robustness to {v.name}")
        ax.grid(True, alpha=0.3)
        ax.legend()
        path = out_dir / f"sweep_{v.name.replace('.', '_')}.png"
        fig.savefig(path, bbox_inches="tight", dpi=110)
        plt.close(fig)
        paths.append(path)
    return paths


def sweep(config: ExperimentConfig, variations: Sequence[Variation], seeds: int, out_dir: Path,
          executor: Executor | None = None, workers: int | None = None) -> list[JobResult]:
    """Run the grid (on ``executor``, else ``workers`` local processes: default one per core),
    write sweep.csv and the figures into ``out_dir``; the results in the order of the grid."""
    if seeds < 1:
        raise ConfigError(f"--seeds must be ≥ 1, got {seeds}")
    jobs = grid_jobs(config, variations, seeds)
    out_dir.mkdir(parents=True, exist_ok=True)
    results = run_jobs(jobs, executor, workers)
    write_csv(out_dir / "sweep.csv", variations, results)
    plot(out_dir, variations, results)
    return results


def dask_executor(address: str) -> Any:
    """A concurrent.futures executor on a Dask distributed scheduler (the ``dask`` extra)."""
    return dask_client(address).get_executor()
