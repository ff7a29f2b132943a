"""The wheel as a user installs it: one top-level package, its data, and the CLI from a fresh
virtual environment outside the checkout (not editable)."""

from __future__ import annotations

import os
import shutil
import site
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
# what a source tree is without the machine's own state (what an sdist would carry)
NOT_SOURCE = shutil.ignore_patterns(".git", ".venv", "out", "build", "*.egg-info", "__pycache__",
                                    ".*_cache", ".hypothesis", "firmware", "*.so")


@pytest.fixture(scope="module")
def wheel(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The wheel ``pip wheel`` builds from a copy of the source tree (symbolic links kept, as
    git keeps them), so the checkout gets no build/ folder."""
    tmp = tmp_path_factory.mktemp("wheel")
    source = tmp / "source"
    shutil.copytree(ROOT, source, symlinks=True, ignore=NOT_SOURCE)
    out = subprocess.run([sys.executable, "-m", "pip", "wheel", "--quiet", "--no-deps",
                          "--wheel-dir", str(tmp / "dist"), str(source)],
                         capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stdout + out.stderr
    (built,) = (tmp / "dist").glob("autarep_hw-*.whl")
    return built


def test_the_wheel_carries_the_version_the_changelog_releases(wheel: Path) -> None:
    import autarep_hw
    assert wheel.name.startswith(f"autarep_hw-{autarep_hw.__version__}-")
    changelog = (ROOT / "CHANGELOG.md").read_text()
    assert f"## [{autarep_hw.__version__}] — " in changelog


def test_the_wheel_installs_one_namespace_with_its_data(wheel: Path) -> None:
    names = zipfile.ZipFile(wheel).namelist()
    top = {name.split("/")[0] for name in names if ".dist-info/" not in name}
    assert top == {"autarep_hw"}
    for path in ("autarep_hw/drivers/serial_bridge.py", "autarep_hw/drivers/cia402_servo.eds",
                 "autarep_hw/drivers/cia402_gripper.eds", "autarep_hw/calibration/routine.py",
                 "autarep_hw/sim_backend/plant.py", "autarep_hw/robots/autarep.urdf",
                 "autarep_hw/robots/autarep.toml", "autarep_hw/examples/default.toml",
                 "autarep_hw/examples/qemu_200hz.toml", "autarep_hw/joint_loops.pyi"):
        assert path in names, path
    # the compiled loops, built by the wheel's own build (the source tree has no .so)
    assert [n for n in names if n.startswith("autarep_hw/joint_loops.") and n.endswith(".so")]


def test_the_installed_wheel_runs_from_a_fresh_environment(wheel: Path, tmp_path: Path) -> None:
    """A new venv with the wheel installed into it (``--no-deps``: its dependencies are this
    environment's, reached through .pth files, so the test needs no download — all but this
    environment's editable install of the checkout, so nothing of the checkout is on its path).
    From a folder outside the checkout: ``import autarep_hw`` comes from the venv, the EDS files
    load through the package, and the CLI runs."""
    # nothing of the caller's path either (a PYTHONPATH with the checkout on it lets pip find
    # the checkout's own metadata and skip the install)
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True, timeout=300, env=env)
    bin_dir = venv / "bin"
    installed = subprocess.run([str(bin_dir / "python"), "-m", "pip", "install", "--quiet",
                                "--no-deps", str(wheel)], capture_output=True, text=True,
                               timeout=300, env=env)
    assert installed.returncode == 0, installed.stderr
    (venv_site,) = (venv / "lib").glob("python3*/site-packages")
    deps = [Path(p) for p in site.getsitepackages() if Path(p).is_dir()]
    # "_" sorts before the dependencies' own .pth files (cmeel.pth imports from those folders)
    (venv_site / "_dependencies.pth").write_text("".join(f"{p}\n" for p in deps))
    for pth in (f for p in deps for f in p.glob("*.pth")):
        if not pth.name.startswith("__editable__"):
            shutil.copy(pth, venv_site)
    work = tmp_path / "elsewhere"
    work.mkdir()

    def run(*cmd: str) -> str:
        out = subprocess.run(list(cmd), capture_output=True, text=True, cwd=work, env=env,
                             timeout=300)
        assert out.returncode == 0, f"{cmd}: {out.stdout}{out.stderr}"
        return out.stdout

    where = run(str(bin_dir / "python"), "-c",
                "import autarep_hw, autarep_hw.drivers.cia402 as c, autarep_hw.calibration, "
                "autarep_hw.sim_backend.plant; import importlib.util as u; "
                "print(autarep_hw.__file__); print(c.EDS_FILE); "
                "print([u.find_spec(m) is None for m in ('drivers', 'calibration', "
                "'sim_backend')])")
    package, eds, absent = where.splitlines()
    assert Path(package).is_relative_to(venv) and Path(eds).is_relative_to(venv)
    assert Path(eds).is_file()
    assert absent == "[True, True, True]"      # no top-level package of those names
    demo = run(str(bin_dir / "autarep"), "demo", "--out", str(work / "demo"))
    assert "smc        momentum" in demo and "completed" in demo
    emulate = run(str(bin_dir / "autarep"), "emulate", "serial", "--help")
    assert "usage: autarep emulate" in emulate and "--board" in emulate
    assert "usage: autarep dashboard" in run(str(bin_dir / "autarep"), "dashboard", "--help")
