"""The command line as a user meets it: a real subprocess, exit codes, one-line errors, files."""

import csv
import json
import subprocess
import sys
from pathlib import Path

import pytest

from autarep_hw import __version__
from autarep_hw.config import default_config
from autarep_hw.errors import ConfigError

SUMMARY_KEYS = {"controller", "observer", "backend", "joints", "rate_hz", "duration_s", "cycles",
                "max_error_pct", "rms_error_rad", "observer_rms_error_nm", "overruns",
                "period_jitter_p99_us", "real_time_factor", "stop_reason"}
JOINTS = ["waist", "shoulder", "elbow", "wrist_pitch", "wrist_roll"]


def autarep(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "autarep_hw.faces.cli", *args],
                          capture_output=True, text=True, cwd=cwd, timeout=120)


def test_version_and_help() -> None:
    out = autarep("--version")
    assert out.returncode == 0 and out.stdout.strip() == f"autarep {__version__}"
    help_text = autarep("--help").stdout
    for command in ("sim", "run", "demo", "model"):
        assert command in help_text
    assert "--controller" in autarep("sim", "--help").stdout


def test_sim_writes_log_and_summary(tmp_path: Path) -> None:
    out = autarep("sim", "--controller", "pbc", "--observer", "ndob", "--duration", "1.5",
                  "--out", str(tmp_path))
    assert out.returncode == 0, out.stderr
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert set(summary) >= SUMMARY_KEYS
    assert summary["controller"] == "pbc" and summary["observer"] == "ndob"
    assert summary["joints"] == JOINTS and summary["cycles"] == 1500
    assert summary["stop_reason"] == "completed" and summary["backend"] == "sim"
    assert len(summary["max_error_pct"]) == len(summary["observer_rms_error_nm"]) == 5
    with (tmp_path / "log.csv").open() as f:
        rows = list(csv.reader(f))
    expected = ["t"] + [f"{q}_{j}" for j in JOINTS for q in ("q_d", "q", "qd", "tau", "d_hat")]
    assert rows[0][: len(expected)] == expected
    assert rows[0][len(expected):] == [f"d_true_{j}" for j in JOINTS]
    assert len(rows) == 1 + 1500 and float(rows[-1][0]) == pytest.approx(1.499)


def test_run_backend_sim_is_sim(tmp_path: Path) -> None:
    a = autarep("sim", "--duration", "0.5", "--out", str(tmp_path / "a"))
    b = autarep("run", "--backend", "sim", "--duration", "0.5", "--out", str(tmp_path / "b"))
    assert a.returncode == b.returncode == 0
    assert (tmp_path / "a" / "log.csv").read_text() == (tmp_path / "b" / "log.csv").read_text()


GOOD = (Path(__file__).parents[1] / "examples" / "default.toml").read_text()


@pytest.mark.parametrize(("change", "names"), [
    (("[loop]", "[loop]\ncolour = 1"), ["[loop]", "unknown key 'colour'"]),
    (("duration_s = 6.0", "duration_s = \"six\""), ["[loop]", "'duration_s'"]),
    (("mass_scale = 1.10", "mass_scale = nan"), ["[plant]", "'mass_scale'"]),
    (("type = \"smc\"", "type = \"smc\"\nk = -4.0"), ["[controller]", "'k'", "≥ 0"]),
    (("type = \"momentum\"", "type = \"momentum\"\nbandwidth_hz = 0"),
     ["[observer]", "'bandwidth_hz'"]),
    (("type = \"step\"\namplitude_rad = 0.5", "type = \"step\"\namplitude_rad = 3.0"),
     ["[trajectory]", "joint 'waist'", "soft limits"]),
    (("mass_scale = 1.10", "mass_scale = 1.10\nq0 = [0.0, -1.49, 0.0, 0.0, 0.0]"),
     ["[trajectory]", "joint 'shoulder' starts at -1.490 rad", "soft limits"]),
    (("[robot]", "[robots]"), ["unknown key 'robots'"]),
    (("type = \"step\"\namplitude_rad = 0.5", "type = \"step\"\namplitude_rad = 1.2"),
     ["[trajectory]", "joint 'waist'", "tracking_error_limit_rad = 1"]),
    (("model = \"autarep\"", "model = \"missing.urdf\""), ["missing.urdf", "not found"]),
    (("amplitude_nm = [2.0, 4.0, 2.0, 0.8, 0.2]", "amplitude_nm = [2.0, 4.0]"),
     ["[[disturbance]]", "5 values"]),
])
def test_bad_config_is_one_line_exit_2(tmp_path: Path, change, names) -> None:
    path = tmp_path / "exp.toml"
    old, new = change
    assert old in GOOD
    path.write_text(GOOD.replace(old, new, 1))
    out = autarep("sim", "--config", str(path), "--out", str(tmp_path / "o"))
    assert out.returncode == 2, out.stderr
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in out.stderr
    for name in names:
        assert name in lines[0]
    if "missing.urdf" not in names:
        assert str(path) in lines[0]
    assert not (tmp_path / "o" / "log.csv").exists()       # rejected before the arm moved


def test_bad_arguments_exit_2() -> None:
    assert autarep("sim", "--controller", "lqr").returncode == 2
    assert autarep("sim", "--duration", "-1").returncode == 2
    out = autarep("sim", "--config", "/nonexistent/exp.toml")
    assert out.returncode == 2 and "/nonexistent/exp.toml: config file not found" in out.stderr
    out = autarep("run", "--backend", "ethercat:eth0")
    assert out.returncode == 2 and "unknown scheme 'ethercat'" in out.stderr


def test_python_api_and_file_overrides() -> None:
    from autarep_hw import load_config, run_experiment
    cfg = load_config(Path(__file__).parents[1] / "examples" / "default.toml")
    assert cfg.controller_type == "smc" and cfg.observer_type == "momentum"
    result = run_experiment(cfg.override(duration_s=1.2, controller="pid", observer="none"))
    assert result.summary["controller"] == "pid" and result.summary["cycles"] == 1200
    assert result.summary["observer_rms_error_nm"] is not None


def test_the_waypoints_example_passes_each_waypoint_within_a_millimetre(tmp_path: Path) -> None:
    """examples/waypoints.toml (a pick-and-place path in tool space): the run completes and
    summary.json has the tool's error, at each of its seven waypoints too (measured 0.004–0.025
    mm; one encoder count of the shoulder is ≈ 0.006 mm at the tool)."""
    path = Path(__file__).parents[1] / "examples" / "waypoints.toml"
    out = autarep("sim", "--config", str(path), "--out", str(tmp_path))
    assert out.returncode == 0, out.stderr
    tool = json.loads((tmp_path / "summary.json").read_text())["tool_error_mm"]
    assert len(tool["at_waypoints"]) == 7 and all(e < 1.0 for e in tool["at_waypoints"])
    assert 0 < tool["rms"] <= tool["max"] < 1.0
    assert "tool error: max" in out.stdout and "at the waypoints" in out.stdout


def test_examples_all_load() -> None:
    from autarep_hw import load_config
    files = sorted((Path(__file__).parents[1] / "examples").glob("*.toml"))
    assert len(files) >= 1
    for path in files:
        load_config(path)
    assert default_config().source.endswith("default.toml")


@pytest.mark.timing
def test_ctrl_c_is_a_safe_stop_with_summary(tmp_path: Path) -> None:
    import signal
    import time
    child = subprocess.Popen([sys.executable, "-m", "autarep_hw.faces.cli", "sim", "--realtime",
                              "--duration", "20", "--out", str(tmp_path)],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    log = tmp_path / "log.csv"
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline and (not log.exists() or log.stat().st_size < 10_000):
        time.sleep(0.05)                                  # running, rows reaching the disk
    child.send_signal(signal.SIGINT)
    child.communicate(timeout=30)
    assert child.returncode == 130
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["stop_reason"] == "interrupted"
    assert 0 < summary["cycles"] < 20_000
    assert len(log.read_text().splitlines()) == 1 + summary["cycles"]


def test_bad_robot_file_is_one_line_exit_2(tmp_path: Path) -> None:
    robot = tmp_path / "arm.toml"
    good = (Path(__file__).parent / "data" / "planar2.toml").read_text()
    robot.write_text(good.replace("mass = 1.5", "mass = -1.5"))
    for args in (["model", str(robot)],
                 ["sim", "--config", str(tmp_path / "exp.toml")]):
        (tmp_path / "exp.toml").write_text(f'[robot]\nmodel = "{robot}"\n')
        out = autarep(*args)
        lines = out.stderr.strip().splitlines()
        assert out.returncode == 2 and len(lines) == 1 and "Traceback" not in out.stderr
        assert str(robot) in lines[0] and "link 'j2': mass must be ≥ 0" in lines[0]


def test_gain_tables_of_other_types_are_checked_at_load(tmp_path: Path) -> None:
    from autarep_hw import load_config
    path = tmp_path / "exp.toml"
    path.write_text('[controller]\ntype = "smc"\n[controller.pbc]\nkd = 90.0\nkdd = 1.0\n')
    with pytest.raises(ConfigError, match=r"\[controller\]: unknown key 'kdd'"):
        load_config(path)
    path.write_text('[controller]\ntype = "smc"\n[controller.pbc]\nkd = 90.0\n')
    cfg = load_config(path).override(controller="pbc")
    assert cfg.make_controller().describe()["kd"] == [90.0] * 5


@pytest.mark.parametrize("module", ["autarep_hw.sim_backend.plant",
                                    "autarep_hw.sim_backend.bridge_emulator",
                                    "autarep_hw.drivers.serial_bridge",
                                    "autarep_hw.calibration_file", "autarep_hw.loop"])
def test_each_package_module_imports_first_in_a_fresh_interpreter(module: str) -> None:
    out = subprocess.run([sys.executable, "-c", f"import {module}"], capture_output=True,
                         text=True, timeout=60)
    assert out.returncode == 0, out.stderr


def test_help_and_version_import_no_dynamics() -> None:
    """The start-up budget of `--help`/`--version` (docs/benchmarks.md) rests on importing neither
    Pinocchio nor the loop; a module-level import that pulls them in fails here."""
    code = ("import sys; import autarep_hw.faces.cli; from autarep_hw.faces.cli_parser import "
            "build_parser; build_parser(); "
            "print(sorted(m for m in ('pinocchio', 'autarep_hw.loop', 'serial', 'matplotlib') "
            "if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 0 and out.stdout.strip() == "[]", out.stdout + out.stderr


def test_per_joint_lists_follow_the_listed_joints() -> None:
    from autarep_hw.config import from_dict
    doc = {"trajectory": {"type": "sine", "joints": ["elbow", "shoulder"],
                          "amplitude_rad": [0.1, 0.2], "frequency_hz": [0.5, 0.25]}}
    spec = from_dict(doc).trajectory
    assert spec.amplitude_rad.tolist() == [0.0, 0.2, 0.1, 0.0, 0.0]
    assert spec.frequency_hz.tolist() == [0.0, 0.25, 0.5, 0.0, 0.0]
    # a list of every robot joint's value stays valid, in the robot's order
    doc["trajectory"]["amplitude_rad"] = [0.3, 0.2, 0.1, 0.4, 0.5]
    assert from_dict(doc).trajectory.amplitude_rad.tolist() == [0.0, 0.2, 0.1, 0.0, 0.0]
    doc["trajectory"]["amplitude_rad"] = [0.1, 0.2, 0.3]
    with pytest.raises(ConfigError, match=r"'amplitude_rad' needs one value per listed joint "
                       r"\(2\) or per robot joint \(5\), got 3"):
        from_dict(doc)
    doc["trajectory"].update(joints=["elbow", "elbow"], amplitude_rad=0.1)
    with pytest.raises(ConfigError, match="distinct joint names"):
        from_dict(doc)


@pytest.mark.parametrize("page", ["README.md", "docs/api.md"])
def test_the_python_api_examples_run(page: str, monkeypatch: pytest.MonkeyPatch) -> None:
    """The first Python block of the README's API section and of the API page, as written."""
    root = Path(__file__).parents[1]
    text = (root / page).read_text()
    block = text.split("```python\n", 1)[1].split("```", 1)[0]
    assert "run_experiment" in block
    monkeypatch.chdir(root)
    exec(compile(block, page, "exec"), {})


def start_realtime_run(tmp_path: Path) -> tuple[subprocess.Popen[str], Path]:
    """`autarep sim --realtime` writing to tmp_path; returns once its log has 300 rows."""
    import time
    proc = subprocess.Popen([sys.executable, "-m", "autarep_hw.faces.cli", "sim", "--realtime",
                             "--duration", "20", "--out", str(tmp_path)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    log = tmp_path / "log.csv"
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        if log.exists() and log.read_text().count("\n") > 300:
            return proc, log
        time.sleep(0.02)
    proc.kill()
    raise AssertionError("the run wrote no log")


@pytest.mark.timing
@pytest.mark.parametrize(("signum", "code"), [(15, 143), (1, 143)])    # SIGTERM, SIGHUP
def test_sigterm_and_sighup_are_a_safe_stop_with_a_summary(tmp_path: Path, signum: int,
                                                          code: int) -> None:
    proc, log = start_realtime_run(tmp_path)
    proc.send_signal(signum)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == code, err
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["stop_reason"] == "terminated" and summary["stop_action"] == "hold"
    rows = list(csv.reader(log.open()))
    assert summary["cycles"] == len(rows) - 1                   # every period is on disk


@pytest.mark.timing
def test_kill_9_leaves_every_complete_log_line_valid(tmp_path: Path) -> None:
    proc, log = start_realtime_run(tmp_path)
    proc.kill()
    proc.wait(timeout=30)
    text = log.read_text()
    lines = text.split("\n")
    header, complete = lines[0].split(","), lines[1:-1]      # the last piece may be cut
    assert len(complete) >= 300 and header[0] == "t"
    for line in complete:
        fields = line.split(",")
        assert len(fields) == len(header)
        [float(f) for f in fields]
    assert not (tmp_path / "summary.json").exists()           # never a partial one


def test_summary_is_never_seen_half_written(tmp_path: Path) -> None:
    """write_atomically renames a complete file over the old one: a reader polling all the
    while sees the old or the new document, never a part."""
    import threading

    from autarep_hw.atomic_file import write_atomically
    path = tmp_path / "summary.json"
    documents = [json.dumps({"n": i, "pad": "x" * 200_000}) for i in range(30)]
    write_atomically(path, documents[0])
    done = threading.Event()
    seen: list[int] = []

    def read() -> None:
        while not done.is_set():
            seen.append(json.loads(path.read_text())["n"])
    reader = threading.Thread(target=read)
    reader.start()
    for text in documents[1:]:
        write_atomically(path, text)
    done.set()
    reader.join()
    assert len(seen) > 0 and not list(tmp_path.glob(".*partial"))


def test_the_core_imports_no_backend_emulator_routine_or_face() -> None:
    """DESIGN.md, "Which way imports point": no module of the core (autarep_hw outside faces/)
    imports anything from sim_backend/, drivers/, calibration/ or the faces — not even for type
    hints (read from the source, so a TYPE_CHECKING import counts); loading the core loads none
    of them either (the simulated arm's tables are validated by the simulated arm, found like a
    backend)."""
    import ast
    core = Path(__file__).resolve().parents[1] / "autarep_hw"
    outside = ("sim_backend", "drivers", "calibration", "faces")
    forbidden = tuple(f"autarep_hw.{name}" for name in outside)
    wrong = []
    for path in core.rglob("*.py"):
        if path.relative_to(core).parts[0] in outside:
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import)
                     else [node.module or ""] if isinstance(node, ast.ImportFrom) else [])
            wrong += [f"{path.name}: {name}" for name in names
                      if any(name == f or name.startswith(f + ".") for f in forbidden)]
    assert wrong == []
    code = ("import sys; import autarep_hw.config, autarep_hw.experiment, autarep_hw.loop, "
            "autarep_hw.session, autarep_hw.safety, autarep_hw.calibration_file; "
            "print(sorted({m for m in sys.modules if m.split('.')[:2] in "
            "[['autarep_hw', p] for p in ('sim_backend', 'drivers', 'calibration', 'faces')]}))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 0 and out.stdout.strip() == "[]", out.stdout + out.stderr


def test_overrides_are_checked_with_the_file_both_ways(tmp_path: Path) -> None:
    """Cross-key checks run on the effective configuration (file + command line), and the
    message says where each value came from: a file that needs --observer to be valid runs
    with it; a file whose collision threshold --observer none would silently disable is
    refused, naming the option (before: the first was refused, the second ran without
    collision detection)."""
    needs_observer = tmp_path / "none.toml"
    needs_observer.write_text('[observer]\ntype = "none"\n[safety]\ncollision_threshold_nm = 9.0\n')
    has_observer = tmp_path / "momentum.toml"
    has_observer.write_text('[observer]\ntype = "momentum"\n[safety]\n'
                            'collision_threshold_nm = 9.0\n')
    ran = autarep("sim", "--config", str(needs_observer), "--observer", "momentum",
                  "--duration", "0.2")
    assert ran.returncode == 0, ran.stderr
    refused = autarep("sim", "--config", str(has_observer), "--observer", "none",
                      "--duration", "0.2")
    assert refused.returncode == 2 and refused.stderr.count("\n") == 1
    assert f"{has_observer}: [safety] collision_threshold_nm needs a disturbance observer" \
        in refused.stderr and "(--observer none)" in refused.stderr
    alone = autarep("sim", "--config", str(needs_observer), "--duration", "0.2")
    assert alone.returncode == 2 and f"({needs_observer}: [observer] type)" in alone.stderr
    # the same for the dashboard's --config, before any screen
    from autarep_hw.faces.dashboard.loop_process import LoopSpec, load_spec_config
    with pytest.raises(ConfigError, match=r"\(--observer none\)"):
        load_spec_config(LoopSpec(config_path=has_observer, observer="none"))
    assert load_spec_config(LoopSpec(config_path=needs_observer,
                                     observer="momentum")).observer_type == "momentum"
    # and the Python API's override: the file's gains stay under the file's own type
    assert default_config().override(observer="ndob", duration_s=1.0).observer_type == "ndob"


def test_demo_on_a_waypoints_scenario_prints_the_tool_error_at_each_waypoint(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Issue 42: after the table, one row per run of the tool's error [mm] at each waypoint's
    arrival, the same numbers as each run's summary.json."""
    from autarep_hw.faces.cli import main
    config = tmp_path / "two_waypoints.toml"
    config.write_text('[trajectory]\ntype = "waypoints"\n\n[[trajectory.waypoint]]\n'
                      'joints_rad = [0.2, 0.1, -0.1, 0.0, 0.0]\nmove_s = 0.5\n\n'
                      '[[trajectory.waypoint]]\ntool_m = [0.3, 0.0, 0.2]\nmove_s = 1.0\n\n'
                      '[loop]\nduration_s = 1.7\n')
    assert main(["demo", "--config", str(config), "--out", str(tmp_path / "runs")]) == 0
    lines = capsys.readouterr().out.splitlines()
    start = lines.index("tool error at each waypoint [mm]:")
    assert lines[start + 1].split() == ["controller", "observer", "1", "2"]
    rows = lines[start + 2:]
    assert len(rows) == 8
    for row in rows:
        controller, observer, *errors = row.split()
        summary = json.loads((tmp_path / "runs" / f"{controller}_{observer}" /
                              "summary.json").read_text())
        at = summary["tool_error_mm"]["at_waypoints"]
        assert [float(e) for e in errors] == pytest.approx(at, abs=6e-4)   # 3 decimals
