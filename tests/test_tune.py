"""``autarep tune``: the search end to end on a small budget (local processes and Dask), its
outputs, failed trials, resume, and bad input."""

import contextlib
import csv
import os
import re
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from autarep_hw.config import default_config, load_config
from autarep_hw.errors import ConfigError
from autarep_hw.experiment import run_experiment, worst_error_pct
from autarep_hw.faces import tune
from autarep_hw.faces.cli import main
from tests.hil import assert_tracks_like_the_simulation


def short_scenario(tmp_path: Path, duration_s: float = 1.5) -> Path:
    """The default scenario, shorter (a small budget's trials)."""
    import tomli_w
    doc = default_config().doc
    doc["loop"]["duration_s"] = duration_s
    path = tmp_path / "short.toml"
    path.write_text(tomli_w.dumps(doc))
    return path


def test_front_and_pick_on_known_points() -> None:
    points = np.array([[1.0, 9.0], [2.0, 4.0], [3.0, 3.0], [2.5, 5.0], [6.0, 1.0]])
    assert tune.front(points).tolist() == [True, True, True, False, True]
    on_front = points[tune.front(points)]
    assert tune.pick(on_front, "error") == 0 and tune.pick(on_front, "chattering") == 3
    assert tune.pick(on_front, "knee") in (1, 2)          # the corner, not an end


def trials(*points: tuple[float, float]) -> list[tune.Trial]:
    """Trials 0, 1, … at (max error %, chattering); trial 0 is the configuration's gains."""
    return [tune.Trial(i, {}, e, c) for i, (e, c) in enumerate(points)]


def on_front(done: list[tune.Trial]) -> list[tune.Trial]:
    mask = tune.front(np.array([[t.error_pct, t.chattering] for t in done]))
    return sorted((t for t, m in zip(done, mask, strict=True) if m), key=lambda t: t.error_pct)


def test_the_default_pick_never_makes_an_objective_worse_than_the_start() -> None:
    """Issue 43: the knee of the front was a point with more error than the shipped gains
    (there 3.9× for half the chattering), and tuned.toml a worse arm; the default pick takes
    only points that dominate trial 0, and keeps trial 0 where none does."""
    far = trials((0.2, 1000.0), (0.25, 600.0), (0.8, 500.0), (0.1, 4000.0))
    assert tune.choose(far, on_front(far), "knee").trial.number == 1      # as before
    kept = tune.choose(far, on_front(far), "improve")
    assert kept.trial.number == 0 and "keeps them" in (kept.kept_start or "")
    better = trials((0.2, 1000.0), (0.15, 900.0), (0.19, 600.0), (0.1, 4000.0))
    choice = tune.choose(better, on_front(better), "improve")
    assert choice.kept_start is None and choice.trial.number in (1, 2)
    assert choice.trial.error_pct <= 0.2 and choice.trial.chattering <= 1000.0
    # --max-error: only points within it, for any pick
    assert tune.choose(better, on_front(better), "chattering", 0.16).trial.number == 1
    with pytest.raises(ConfigError, match=r"--max-error 0.05: no trial is within it"):
        tune.choose(better, on_front(better), "knee", 0.05)
    with pytest.raises(ConfigError, match=r"no trial dominates the configuration's gains"):
        tune.choose(far, on_front(far), "improve", 0.15)
    # trial 0 failed (its run stopped): any completed point improves on it
    failed_start = [t for t in better if t.number != 0]
    assert tune.choose(failed_start, on_front(failed_start), "improve").kept_start is None


def test_tune_writes_the_front_and_a_tuned_file_that_runs(tmp_path: Path) -> None:
    config_path = short_scenario(tmp_path)
    out = tmp_path / "tuned"
    assert main(["tune", "--config", str(config_path), "--out", str(out), "--trials", "6",
                 "--workers", "1", "--vary", "controller.smc.phi=0.05:0.8"]) == 0
    rows = list(csv.DictReader((out / "pareto.csv").open()))
    assert rows and set(rows[0]) >= {"trial", "max_error_pct", "chattering_nm_per_s",
                                     "controller.smc.lambda", "observer.momentum.bandwidth_hz"}
    assert all(0.05 <= float(r["controller.smc.phi"]) <= 0.8 for r in rows)
    assert (out / "pareto.png").stat().st_size > 10_000 and (out / "study.db").is_file()
    tuned = load_config(out / "tuned.toml")
    picked = next(r for r in rows if tuned.make_controller().describe()["lambda"][0]
                  == pytest.approx(float(r["controller.smc.lambda"]), rel=1e-5))
    summary = run_experiment(tuned).summary
    assert summary["stop_reason"] == "completed"
    assert worst_error_pct(summary) == pytest.approx(float(picked["max_error_pct"]), rel=1e-3)
    # the first trial is the configuration's own gains, and the default pick is no worse
    import optuna
    study = optuna.load_study(study_name=tune.STUDY, storage=f"sqlite:///{out / 'study.db'}")
    assert study.trials[0].params["controller.smc.lambda"] == pytest.approx(40.0)
    start_error, start_chattering = study.trials[0].values
    assert float(picked["max_error_pct"]) <= start_error + 1e-5      # pareto.csv's rounding
    assert float(picked["chattering_nm_per_s"]) <= start_chattering + 1e-3
    # --resume continues the same study to the new total
    assert main(["tune", "--config", str(config_path), "--out", str(out), "--trials", "8",
                 "--workers", "1", "--resume", "--vary", "controller.smc.phi=0.05:0.8"]) == 0
    study = optuna.load_study(study_name=tune.STUDY, storage=f"sqlite:///{out / 'study.db'}")
    assert len(study.trials) == 8


def strict_scenario(tmp_path: Path, velocity_limit_rad_s: float) -> Path:
    """The short scenario with a joint speed limit: gains that chase the 0.5 rad step hard
    (the shipped ones reach 5 rad/s) stop the run as velocity_limit."""
    import tomli_w
    doc = load_config(short_scenario(tmp_path)).doc
    doc.setdefault("safety", {})["velocity_limit_rad_s"] = velocity_limit_rad_s
    path = tmp_path / f"strict_{velocity_limit_rad_s}.toml"
    path.write_text(tomli_w.dumps(doc))
    return path


def tune_cli(*args: str) -> subprocess.CompletedProcess[str]:
    """``autarep tune ARGS`` in a process of its own, on one local process."""
    return subprocess.run([sys.executable, "-m", "autarep_hw.faces.cli", "tune", "--workers", "1",
                           *args],
                          capture_output=True, text=True, timeout=300)


def test_a_trial_whose_run_stops_is_failed_never_best(tmp_path: Path) -> None:
    """With a 3 rad/s speed limit the file's own gains (trial 0, outside the ranges searched)
    stop the run: a failed trial, not on the front; the softer ones complete and make it."""
    out = tune_cli("--config", str(strict_scenario(tmp_path, 3.0)), "--out", str(tmp_path / "t"),
                   "--trials", "6", "--vary", "controller.smc.lambda=0.5:8",
                   "--vary", "controller.smc.k=0.5:8", "--vary", "controller.smc.zeta=0.4:6",
                   "--vary", "controller.smc.integral=5:80")
    assert out.returncode == 0, out.stdout + out.stderr
    done, failed = (int(w) for w in re.findall(r"(\d+) trials completed, (\d+) failed",
                                                out.stdout)[0])
    assert done >= 1 and failed >= 1 and done + failed == 6
    rows = list(csv.DictReader((tmp_path / "t" / "pareto.csv").open()))
    assert rows and "0" not in [r["trial"] for r in rows]


def test_when_every_trial_stops_there_is_no_front_and_a_one_line_error(tmp_path: Path) -> None:
    out = tune_cli("--config", str(strict_scenario(tmp_path, 0.2)), "--out", str(tmp_path / "t"),
                   "--trials", "2")
    assert out.returncode == 2 and "no trial completed" in out.stderr, out.stdout + out.stderr
    assert out.stderr.strip().count("\n") == 0


@pytest.mark.parametrize(("args", "message"), [
    (["--vary", "controller.smc.nope=1:2"], "GAIN one of"),
    (["--vary", "controller.smc.lambda=5"], "expected LO:HI"),
    (["--vary", "controller.smc.lambda=9:5"], "0 < LO < HI"),
    (["--resume"], "no study in"),
    (["--model", "no-such.robot.toml"], "no such file"),
    (["--vary", "controller.pbc.kd=1:2"], "GAIN one of controller.smc.lambda"),
])
def test_bad_tune_input_is_one_line_exit_2(tmp_path: Path, args: list[str], message: str) -> None:
    out = subprocess.run([sys.executable, "-m", "autarep_hw.faces.cli", "tune", "--out",
                          str(tmp_path / "t"), "--trials", "2", *args],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 2 and message in out.stderr, out.stderr
    assert out.stderr.strip().count("\n") == 0


def test_tune_on_a_dask_cluster_gives_the_front_local_processes_give(tmp_path: Path) -> None:
    """As many Dask workers as local processes (the default, one per core): the same batches,
    the same seed, the same simulated runs — the same front, row for row."""
    import os

    from distributed import LocalCluster
    scenario = str(short_scenario(tmp_path))
    assert main(["tune", "--config", scenario, "--out", str(tmp_path / "local"),
                 "--trials", "4"]) == 0
    with LocalCluster(n_workers=os.cpu_count() or 1, threads_per_worker=1, processes=True,
                      dashboard_address=None) as cluster:
        assert main(["tune", "--config", scenario, "--out", str(tmp_path / "dask"),
                     "--trials", "4", "--dask", cluster.scheduler_address]) == 0
    local, dask = ((tmp_path / d / "pareto.csv").read_text() for d in ("local", "dask"))
    assert dask == local and len(local.splitlines()) >= 2


@pytest.mark.timing
def test_the_tuned_file_runs_over_the_real_time_emulator(tmp_path: Path) -> None:
    """What tune writes is an experiment file for the bench: over the real-time bridge
    emulator on a pty it completes and tracks like the simulation — scored away from this
    machine's stalls and with the HIL tests' room for a loaded machine (5 × simulated + 0.5 %).
    One trial: tuned.toml is the file rewritten with its own gains, so this checks the file
    tune writes, not gains 4 random trials found (a knee of those, SMC with a 2000 N·m/s
    chattering, once gave 2.5 % with a core busy); the tuned gains' figures on the emulator are
    measured on a quiet machine (README "Gain tuning": within 2 × + 0.1)."""
    from autarep_hw import open_backend
    from autarep_hw.sim_backend.emulated import emulated
    sine = Path(__file__).parents[1] / "examples" / "sine_realtime.toml"
    out = tmp_path / "tuned"
    assert main(["tune", "--config", str(sine), "--out", str(out), "--trials", "1",
                 "--workers", "1"]) == 0
    tuned = load_config(out / "tuned.toml").override(duration_s=3.0)
    simulated = worst_error_pct(run_experiment(tuned).summary)
    with emulated("serial", tuned, out / "tuned.toml") as (url, _), \
            open_backend(url, rate_hz=tuned.rate_hz, robot=tuned.robot, watchdog_ms=500,
                         reply_timeout_s=0.2) as arm:
        result = run_experiment(tuned, arm)
    assert_tracks_like_the_simulation(result, simulated, amplitude_rad=0.3)


def test_a_law_chosen_on_the_command_line_is_the_law_every_trial_runs() -> None:
    from autarep_hw.config import from_dict
    config = default_config(controller="pbc")
    gains = tune.default_gains(config)
    assert {g.name for g in gains} == {"controller.pbc.lambda", "controller.pbc.kd",
                                       "observer.momentum.bandwidth_hz"}
    doc = tune.with_gains(config.doc, gains, tune.own_values(config, gains))
    assert from_dict(doc, "trial").controller_type == "pbc"


def test_ctrl_c_keeps_what_is_done_and_resume_continues(tmp_path: Path) -> None:
    """SIGINT mid-study: exit 130 with the outputs of the trials done; --resume goes on from
    there to the new total."""
    import signal
    import sqlite3

    import optuna
    scenario, out = str(short_scenario(tmp_path)), tmp_path / "t"
    # far more trials than the test waits for: a Ctrl-C that went unheard fails as a timeout;
    # a session of its own, so the Ctrl-C reaches its process group as a terminal's does (the
    # pool's workers too) and a failing test leaves no study running
    tune_proc = subprocess.Popen([sys.executable, "-m", "autarep_hw.faces.cli", "tune",
                                  "--config", scenario, "--out", str(out), "--trials", "5000",
                                  "--workers", "1"],
                                 stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                 start_new_session=True)
    storage = f"sqlite:///{out / 'study.db'}"

    def completed() -> int:
        """Finished trials, read from the study's SQLite file as it grows (read-only)."""
        try:
            with contextlib.closing(sqlite3.connect(f"file:{out / 'study.db'}?mode=ro",
                                                    uri=True, timeout=1.0)) as db:
                return db.execute("SELECT COUNT(*) FROM trials WHERE state = 'COMPLETE'"
                                  ).fetchone()[0]
        except sqlite3.OperationalError:             # not created yet, or busy
            return 0

    try:
        deadline = time.monotonic() + 120
        while completed() < 4:
            assert time.monotonic() < deadline and tune_proc.poll() is None, \
                f"4 trials not done in 120 s (exit {tune_proc.poll()})"
            time.sleep(0.5)
        os.killpg(tune_proc.pid, signal.SIGINT)
        stdout, stderr = tune_proc.communicate(timeout=120)
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(tune_proc.pid, signal.SIGKILL)
    assert tune_proc.returncode == 130, stdout + stderr
    assert (out / "pareto.csv").is_file() and (out / "tuned.toml").is_file()
    before = len(optuna.load_study(study_name=tune.STUDY, storage=storage).trials)
    assert 4 <= before < 5000
    assert main(["tune", "--config", scenario, "--out", str(out), "--trials",
                 str(before + 2), "--resume", "--workers", "1"]) == 0
    assert len(optuna.load_study(study_name=tune.STUDY, storage=storage).trials) == before + 2


def test_workers_sets_the_local_processes_and_the_batch(tmp_path: Path, monkeypatch) -> None:
    """--workers N: N local processes, N trials asked at a time (one per core without it)."""
    from concurrent.futures import ProcessPoolExecutor
    asked: list[int | None] = []

    class Recorded(ProcessPoolExecutor):
        def __init__(self, max_workers: int | None = None, initializer=None) -> None:
            asked.append(max_workers)
            super().__init__(max_workers, initializer=initializer)

    monkeypatch.setattr(tune, "ProcessPoolExecutor", Recorded)
    batches: list[int] = []
    search = tune.search

    def recorded_search(*args, **kwargs):
        batches.append(args[6])                  # search(…, executor, batch, …)
        return search(*args, **kwargs)

    monkeypatch.setattr(tune, "search", recorded_search)
    scenario = str(short_scenario(tmp_path))
    assert main(["tune", "--config", scenario, "--out", str(tmp_path / "t"), "--trials", "3",
                 "--workers", "3"]) == 0
    assert asked == [3] and batches == [3]
    executor, default = tune.local_executor()
    executor.shutdown()
    assert default == (os.cpu_count() or 1)
