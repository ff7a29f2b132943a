"""``autarep tune``: the gains of a configuration's controller and observer, found by a
multi-objective search over the tracking error and the chattering.

Each trial is a set of gains (one value per gain, the same on every joint) and a simulated run
of every scenario with them (the configuration, and any ``--scenarios`` files: a set of plants
makes the gains robust rather than tuned to one). Its two objectives, both minimised, are the
worst max error % (over joints and scenarios) and the chattering — the total variation of τ
per second summed over the joints, Table 1's figure — of the worst scenario. A trial whose run
stops (a limit, a collision, …) is a failed trial, never a best one.

The search is Optuna's NSGA-II sampler, trials asked and told in batches the size of the
executor (local processes: ``--workers N``, default one per core; or Dask with ``--dask``;
the batch size is part of the search, so one seed gives one study per size), the study kept
in ``DIR/study.db`` so that Ctrl-C keeps what is done and ``--resume`` continues. The first
trial is the configuration's own gains, so the front says what they are worth. The default
range of each gain is ÷8 … ×8 of the law's built-in default, searched log-uniformly
(``--vary table.kind.key=LO:HI`` replaces it).

Writes ``DIR/pareto.csv`` (the non-dominated trials), ``DIR/pareto.png`` (every trial, the
front, the configuration's gains and the built-in ones marked) and ``DIR/tuned.toml``: the
configuration with the picked point's gains. The default pick (``improve``) never makes either
objective worse than the configuration's own gains (trial 0): the knee of the front's points
that dominate them, or, where none does, those gains themselves (the command says so).
``--pick knee|error|chattering`` picks on the whole front; ``--max-error PCT`` keeps only the
points within that error.
"""

from __future__ import annotations

import copy
import csv
import math
import os
import signal
import warnings
from collections.abc import Callable, Sequence
from concurrent.futures import Executor, ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from autarep_hw import metrics
from autarep_hw.config import ExperimentConfig, from_dict, load_config
from autarep_hw.controllers import controller_class
from autarep_hw.errors import ConfigError
from autarep_hw.faces.jobs import Job, JobResult, run_jobs
from autarep_hw.observers import observer_class

RANGE_FACTOR = 8.0           # default range: ÷8 … ×8 of the law's built-in default
# after the configuration's own gains, this many trials near them (at most a quarter of the
# study): each gain × e^N(0, σ), σ = LOCAL_SIGMA (a factor of 1.4 at one σ), inside the range;
# the sampler's own draws follow
LOCAL_TRIALS = 8
LOCAL_SIGMA = 0.35
STUDY = "autarep-tune"
PICKS = ("improve", "knee", "error", "chattering")


@dataclass(frozen=True)
class Gain:
    """One searched gain: ``[table.kind] key`` of the experiment file, in [low, high]."""

    table: str               # "controller" or "observer"
    kind: str                # "smc", "momentum", …
    key: str
    low: float
    high: float

    @property
    def name(self) -> str:
        return f"{self.table}.{self.kind}.{self.key}"

    @classmethod
    def parse(cls, text: str, defaults: Sequence[Gain]) -> Gain:
        """``controller.smc.lambda=5:120``: one of the configuration's gains, a range > 0."""
        where = f"--vary {text!r}"
        name, sep, spec = text.partition("=")
        known = {g.name: g for g in defaults}
        if not sep or name not in known:
            raise ConfigError(f"{where}: expected GAIN=LO:HI with GAIN one of "
                              f"{', '.join(known)}")
        try:
            low, high = (float(v) for v in spec.split(":"))
        except ValueError:
            raise ConfigError(f"{where}: expected LO:HI, two numbers") from None
        if not 0 < low < high:
            raise ConfigError(f"{where}: the range must be 0 < LO < HI, got {low}:{high}")
        g = known[name]
        return cls(g.table, g.kind, g.key, low, high)


def default_gains(config: ExperimentConfig) -> list[Gain]:
    """The configuration's controller's and observer's gains, each over its default range
    around the law's default at the configuration's rate."""
    dt = 1.0 / config.rate_hz
    out = [Gain("controller", config.controller_type, key, v / RANGE_FACTOR, v * RANGE_FACTOR)
           for key, v in controller_class(config.controller_type).defaults(dt).items()]
    if config.observer_type != "none":
        out += [Gain("observer", config.observer_type, key, v / RANGE_FACTOR, v * RANGE_FACTOR)
                for key, v in observer_class(config.observer_type).defaults(dt).items()]
    return out


def own_values(config: ExperimentConfig, gains: Sequence[Gain]) -> dict[str, float]:
    """The configuration's value of each gain (its first joint's where it gives one a joint)."""
    described = {"controller": config.make_controller().describe(),
                 "observer": (config.make_observer().describe()
                              if config.observer_type != "none" else {})}
    out = {}
    for g in gains:
        value = described[g.table][g.key]
        out[g.name] = float(value[0] if isinstance(value, list) else value)
    return out


def with_gains(doc: dict[str, Any], gains: Sequence[Gain], values: dict[str, float]
               ) -> dict[str, Any]:
    """A copy of an experiment document with ``values`` in ``[table.kind] key`` and each
    table's ``type`` the tuned kind (a command line's --controller is not in the document)."""
    doc = copy.deepcopy(doc)
    for g in gains:
        table = doc.setdefault(g.table, {})
        table["type"] = g.kind
        table.setdefault(g.kind, {})[g.key] = values[g.name]
    return doc


def on_model(config: ExperimentConfig, model: Path) -> ExperimentConfig:
    """The configuration on the simulated arm an identified robot file describes: [robot]
    model is the file and the plant's masses are its own (mass_scale 1)."""
    doc = copy.deepcopy(config.doc)
    doc.setdefault("robot", {})["model"] = str(model.resolve())
    doc.setdefault("plant", {})["mass_scale"] = 1.0
    return from_dict(doc, f"{config.source} (on {model})")


def objectives(results: Sequence[JobResult]) -> tuple[float, float] | None:
    """(worst max error %, chattering [N·m/s]) over a trial's runs; None when one stopped."""
    if any(r.summary["stop_reason"] != "completed" for r in results):
        return None
    errors = [metrics.worst(r.summary["max_error_pct"]) for r in results]
    chatter = [sum(metrics.chattering(r.columns["tau"], r.summary["duration_s"]))
               for r in results]
    if not all(math.isfinite(v) for v in [*errors, *chatter]):
        return None
    return max(errors), max(chatter)


def trial_jobs(scenarios: Sequence[ExperimentConfig], gains: Sequence[Gain],
               values: dict[str, float], tag: dict[str, Any]) -> list[Job]:
    return [Job(with_gains(s.doc, gains, values), s.source, ("tau",), tag) for s in scenarios]


def front(points: np.ndarray) -> np.ndarray:
    """The non-dominated rows of points (rows, 2), both minimised: a boolean mask."""
    mask = np.ones(len(points), dtype=bool)
    for i, p in enumerate(points):
        dominated = np.all(points <= p, axis=1) & np.any(points < p, axis=1)
        mask[i] = not dominated.any()
    return mask


def pick(points: np.ndarray, how: str) -> int:
    """The row of the front ``points`` (rows, 2, both > 0) to keep: the lowest error, the
    lowest chattering, or the knee — closest to the ideal corner with the logarithm of each
    objective scaled to [0, 1] over the front (fronts span decades: pareto.png's axes)."""
    if how == "error":
        return int(np.argmin(points[:, 0]))
    if how == "chattering":
        return int(np.argmin(points[:, 1]))
    logs = np.log10(points)
    span = np.ptp(logs, axis=0)
    scaled = (logs - logs.min(axis=0)) / np.where(span > 0, span, 1.0)
    return int(np.argmin(np.hypot(scaled[:, 0], scaled[:, 1])))


@dataclass
class Trial:
    number: int
    values: dict[str, float]
    error_pct: float
    chattering: float


def completed_trials(study: Any, gains: Sequence[Gain]) -> list[Trial]:
    import optuna
    return [Trial(t.number, {g.name: float(t.params[g.name]) for g in gains}, *t.values)
            for t in study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,))]


def near(start: dict[str, float], gains: Sequence[Gain], count: int,
         seed: int) -> list[dict[str, float]]:
    """``count`` points around ``start`` (gain name → value): each gain times e^N(0, σ),
    σ = LOCAL_SIGMA, clipped to its range; seeded, so one seed gives one study."""
    rng = np.random.default_rng(seed)
    return [{g.name: float(np.clip(start[g.name] * math.exp(rng.normal(0.0, LOCAL_SIGMA)),
                                   g.low, g.high)) for g in gains} for _ in range(count)]


def search(scenarios: Sequence[ExperimentConfig], gains: Sequence[Gain],
           start: dict[str, float], trials: int, out_dir: Path, executor: Executor,
           batch: int, resume: bool, seed: int = 0,
           progress: Callable[[int, int, Trial | None], None] | None = None,
           stop: Callable[[], bool] | None = None) -> Any:
    """Run the study to ``trials`` trials in all (those of a resumed study count), ``batch``
    at a time on ``executor``, or until ``stop()`` says so between two batches (Ctrl-C: the
    trials running finish and are kept); returns the Optuna study."""
    import optuna
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    storage = f"sqlite:///{out_dir / 'study.db'}"
    if not resume and (out_dir / "study.db").exists():
        (out_dir / "study.db").unlink()
    study = optuna.create_study(study_name=STUDY, storage=storage, load_if_exists=resume,
                                directions=["minimize", "minimize"],
                                sampler=optuna.samplers.NSGAIISampler(seed=seed))
    if not study.trials:
        study.enqueue_trial(start)   # the configuration's own gains first (even outside ranges)
        for values in near(start, gains, min(LOCAL_TRIALS, (trials - 1) // 4), seed):
            study.enqueue_trial(values)
    distributions: dict[str, optuna.distributions.BaseDistribution] = {
        g.name: optuna.distributions.FloatDistribution(g.low, g.high, log=True) for g in gains}
    def started() -> int:                   # an enqueued trial waits until it is asked
        return sum(t.state != optuna.trial.TrialState.WAITING
                   for t in study.get_trials(deepcopy=False))

    while started() < trials and not (stop is not None and stop()):
        with warnings.catch_warnings():     # trial 0 may lie outside the ranges: it is kept
            warnings.filterwarnings("ignore", "Fixed parameter", UserWarning)
            asked = [study.ask(distributions) for _ in range(min(batch, trials - started()))]
        jobs = [job for t in asked
                for job in trial_jobs(scenarios, gains, t.params, {"trial": t.number})]
        results = run_jobs(jobs, executor)
        for t in asked:
            score = objectives([r for r in results if r.job.tag["trial"] == t.number])
            if score is None:
                study.tell(t, state=optuna.trial.TrialState.FAIL)
            else:
                study.tell(t, list(score))
        if progress is not None:
            done = completed_trials(study, gains)
            best = min(done, key=lambda d: d.error_pct) if done else None
            progress(started(), trials, best)
    return study


@dataclass(frozen=True)
class Choice:
    """The picked trial and, where the pick kept the starting gains, why (one line)."""

    trial: Trial
    kept_start: str | None = None


def choose(done: Sequence[Trial], on_front: Sequence[Trial], how: str,
           max_error_pct: float | None = None) -> Choice:
    """The trial tuned.toml gets: ``pick`` on the front's points within ``max_error_pct``;
    for ``improve``, only those that dominate trial 0 (the configuration's own gains), and
    trial 0 itself where none does. ConfigError when no point qualifies."""
    eligible = [t for t in on_front if max_error_pct is None or t.error_pct <= max_error_pct]
    own = next((t for t in done if t.number == 0), None)
    if how == "improve" and own is not None:
        better = [t for t in eligible if t.error_pct <= own.error_pct
                  and t.chattering <= own.chattering and t is not own
                  and (t.error_pct < own.error_pct or t.chattering < own.chattering)]
        if not better:
            if max_error_pct is not None and own.error_pct > max_error_pct:
                raise ConfigError(f"--max-error {max_error_pct:g}: no trial dominates the "
                                  f"configuration's gains within it (theirs "
                                  f"{own.error_pct:.4f} %)")
            return Choice(own, "no trial beat the configuration's gains on both objectives "
                               f"(max error {own.error_pct:.4f} %, chattering "
                               f"{own.chattering:.1f} N·m/s): tuned.toml keeps them")
        eligible = better
    if not eligible:
        lowest = min(t.error_pct for t in on_front)
        raise ConfigError(f"--max-error {max_error_pct:g}: no trial is within it (the lowest "
                          f"max error is {lowest:.4f} %)")
    points = np.array([[t.error_pct, t.chattering] for t in eligible])
    return Choice(eligible[pick(points, "knee" if how == "improve" else how)])


def write_outputs(config: ExperimentConfig, gains: Sequence[Gain], done: Sequence[Trial],
                  how: str, out_dir: Path, model: Path | None = None,
                  max_error_pct: float | None = None) -> Choice:
    """pareto.csv, pareto.png and tuned.toml from the completed trials; the picked one. With
    no point to pick (``choose``), pareto.csv and pareto.png are written, then ConfigError."""
    if not done:
        raise ConfigError("no trial completed: every run stopped (narrow the ranges with "
                          "--vary, or check the configuration with autarep sim)")
    points = np.array([[t.error_pct, t.chattering] for t in done])
    mask = front(points)
    on_front = [t for t, m in zip(done, mask, strict=True) if m]
    on_front.sort(key=lambda t: t.error_pct)
    with (out_dir / "pareto.csv").open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["trial", "max_error_pct", "chattering_nm_per_s",
                         *(g.name for g in gains)])
        for t in on_front:
            writer.writerow([t.number, round(t.error_pct, 5), round(t.chattering, 3),
                             *(f"{t.values[g.name]:.6g}" for g in gains)])
    own = next((t for t in done if t.number == 0), None)
    try:
        choice = choose(done, on_front, how, max_error_pct)
    except ConfigError:
        plot(points, mask, own, None, how, out_dir / "pareto.png", config)
        raise
    plot(points, mask, own, choice.trial, how, out_dir / "pareto.png", config)
    what = (f"the {how} point of the front (trial {choice.trial.number})"
            if choice.kept_start is None else
            "the configuration's own gains (trial 0: no trial beat them on both objectives)")
    write_tuned(config, gains, choice.trial, what, out_dir / "tuned.toml", model)
    return choice


def plot(points: np.ndarray, mask: np.ndarray, own: Trial | None, chosen: Trial | None,
         how: str, path: Path, config: ExperimentConfig) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(7, 4.5))
    ax.scatter(points[~mask, 1], points[~mask, 0], s=10, color="0.7", label="trials")
    order = np.argsort(points[mask, 1])
    ax.plot(points[mask, 1][order], points[mask, 0][order], "o-", color="C0", ms=4,
            label="Pareto front")
    if own is not None:
        ax.plot(own.chattering, own.error_pct, "s", color="C3", ms=9,
                label="the configuration's gains")
    if chosen is not None:
        ax.plot(chosen.chattering, chosen.error_pct, "*", color="C2", ms=14,
                label=f"picked ({how}): tuned.toml")
    ax.set(xscale="log", yscale="log", xlabel="chattering: Σ total variation of τ [N·m/s]",
           ylabel="max error % (worst joint, worst scenario)",
           title=f"autarep tune: {config.controller_type} + {config.observer_type}, "
                 f"{Path(config.source).name}")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.savefig(path, bbox_inches="tight", dpi=110)
    plt.close(fig)


def write_tuned(config: ExperimentConfig, gains: Sequence[Gain], chosen: Trial, what: str,
                path: Path, model: Path | None) -> None:
    """tuned.toml: the configuration with ``chosen``'s gains; ``what`` says which point."""
    import tomli_w
    doc = with_gains(config.doc, gains, chosen.values)
    if model is not None:       # the gains are for the identified arm: control with its model
        doc.setdefault("controller", {})["model"] = str(model.resolve())
    header = (f"# autarep tune: {what}: max error "
              f"{chosen.error_pct:.4f} %, chattering {chosen.chattering:.1f} N·m/s\n"
              f"# from {shown_path(config.source)}\n")
    path.write_text(header + tomli_w.dumps(doc))
    load_config(path)                                  # what was written loads


def shown_path(source: str) -> str:
    """A file's path as tuned.toml names it: relative to the working directory when it lies
    below it (the repository's examples, a user's own folder), else as given."""
    path = Path(source).resolve()
    try:
        return str(path.relative_to(Path.cwd()))
    except ValueError:
        return source


def local_executor(workers: int | None = None) -> tuple[Executor, int]:
    """``workers`` local processes (default: one a core), and how many. The workers ignore
    SIGINT: a Ctrl-C at the terminal reaches the whole process group, and it is the study's to
    act on (between two batches), not a job's to die of mid-run."""
    workers = workers if workers is not None else os.cpu_count() or 1
    return ProcessPoolExecutor(max_workers=workers, initializer=ignore_sigint), workers


def ignore_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)
