"""The documentation: the numbers it quotes are the committed outputs' (cog blocks,
``autarep_hw.faces.docs.figures``), the site builds with warnings as errors, and the README
stays a front door."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
GENERATED = sorted(p for p in [ROOT / "README.md", *(ROOT / "docs").glob("*.md")]
                   if "[[[cog" in p.read_text())


def cog_check(files: list[Path], cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "cogapp", "--check", *map(str, files)],
                          capture_output=True, text=True, cwd=cwd, timeout=300)


def test_every_generated_number_is_the_committed_outputs() -> None:
    """Each cog block's text is what its generator makes of docs/figures/*.json and
    benchmarks/results.json now (make docs regenerates them)."""
    assert {p.name for p in GENERATED} >= {"README.md", "benchmarks.md", "getting-started.md"}
    out = cog_check(GENERATED, ROOT)
    assert out.returncode == 0, out.stdout + out.stderr


def test_a_number_typed_over_a_generated_one_fails_the_check(tmp_path: Path) -> None:
    """The check can fail: the README with its demo table's first figure typed over."""
    readme = (ROOT / "README.md").read_text()
    start = readme.index("smc        none")
    line = readme[start:readme.index("\n", start)]
    figure = line.split()[2]
    edited = tmp_path / "README.md"
    edited.write_text(readme.replace(line, line.replace(figure, "9.999"), 1))
    for folder in ("docs", "benchmarks"):       # the committed outputs the blocks read
        shutil.copytree(ROOT / folder, tmp_path / folder)
    out = cog_check([edited], tmp_path)
    assert out.returncode != 0 and "README.md" in out.stdout + out.stderr


def test_the_site_builds_with_warnings_as_errors(tmp_path: Path) -> None:
    """mkdocs --strict: a broken link, a missing anchor, a page outside the nav or an API
    reference that does not resolve fails the build."""
    env = {**os.environ, "NO_MKDOCS_2_WARNING": "1"}
    out = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir",
                          str(tmp_path / "site")], capture_output=True, text=True, cwd=ROOT,
                         env=env, timeout=300)
    assert out.returncode == 0, out.stdout + out.stderr
    api = (tmp_path / "site" / "api" / "index.html").read_text()
    assert "autarep_hw.experiment.run_experiment" in api      # the docstrings' reference
    assert "Keep a Changelog" in (tmp_path / "site" / "changelog" / "index.html").read_text()


def test_the_readme_is_a_front_door() -> None:
    lines = (ROOT / "README.md").read_text().splitlines()
    assert len(lines) <= 250
    for page in ("getting-started", "experiment-file", "cli", "dashboard", "protocol", "can",
                 "safety", "calibration", "benchmarks", "reproduction", "api"):
        assert f"(docs/{page}.md)" in "\n".join(lines), page


def test_the_map_of_the_tests_names_every_test_file_and_covers_every_module() -> None:
    """tests/README.md: each test file is in the table, and each module of the packages is in
    a row — by name (``dh.py`` under a row of its folder) or by its folder (``calibration/``)."""
    import re
    table = (ROOT / "tests" / "README.md").read_text()
    rows = [line.split("|")[1:3] for line in table.splitlines() if line.startswith("| `")]
    named_tests = set(re.findall(r"test_\w+\.py", table))
    assert named_tests == {p.name for p in (ROOT / "tests").glob("test_*.py")}
    covered: set[str] = set()           # paths; a folder's ends with "/"
    for modules, _ in rows:
        folder = ""
        for name in re.findall(r"`([^`]+)`", modules):
            path = name if "/" in name else f"{folder}/{name}"
            folder = path.rstrip("/") if path.endswith("/") else path.rpartition("/")[0]
            covered.add(path)
    missing = []
    for package in ("autarep_hw", "drivers", "calibration", "sim_backend"):
        for path in sorted((ROOT / package).rglob("*.py")):
            rel = path.relative_to(ROOT).as_posix()
            if path.name == "__init__.py" or rel.startswith(("autarep_hw/drivers",
                                                             "autarep_hw/calibration/",
                                                             "autarep_hw/sim_backend")):
                continue
            if rel not in covered and not any(rel.startswith(c) for c in covered
                                              if c.endswith("/")):   # in a folder's row
                missing.append(rel)
    assert missing == []


def test_the_experiment_file_page_names_every_key_the_program_accepts() -> None:
    """docs/experiment-file.md: each key of each table that the loader accepts (unknown keys
    are errors, so a key missing here is one a user cannot find) is in the page's reference
    block, and each gain and observer parameter in the page (its tables of laws)."""
    import re

    from autarep_hw import config, controllers, observers, safety, trajectory
    from autarep_hw.sim_backend import disturbance, plant
    page = (ROOT / "docs" / "experiment-file.md").read_text()
    block = page.split("```toml", 1)[1].split("```", 1)[0]
    tables = {"[loop]": config.LOOP_KEYS, "[safety]": safety.KEYS, "[plant]": plant.PLANT_KEYS,
              "[controller]": config.CONTROLLER_OPTIONS,
              "[trajectory]": set().union(*trajectory._KEYS.values()),
              "[[disturbance]]": set().union(*disturbance._KEYS.values())}
    missing = [f"{table} {key}" for table, keys in tables.items() for key in keys
               if not re.search(rf"\b{key}\b", block)]
    for kind in controllers.KINDS:
        law = controllers.controller_class(kind)
        missing += [f"[controller] {kind} {key}" for key in (*law.GAINS, *law.CHOICES)
                    if f"`{key}`" not in page]
    for kind in observers.KINDS:
        missing += [f"[observer] {kind} {key}" for key in observers.observer_class(kind).PARAMS
                    if f"`{key}`" not in page]
    assert missing == []


def test_the_cli_page_names_every_command_and_option() -> None:
    """docs/cli.md: every subcommand and every option of each (not the hidden ones, whose
    help is argparse.SUPPRESS: test hooks) is on the page."""
    import argparse

    from autarep_hw.faces.cli_parser import build_parser
    page = (ROOT / "docs" / "cli.md").read_text()
    missing = []

    def walk(parser: argparse.ArgumentParser, command: str) -> None:
        for action in parser._actions:
            if isinstance(action, argparse._SubParsersAction):
                for name, sub in action.choices.items():
                    if f"{command} {name}" not in page:
                        missing.append(f"{command} {name}")
                    walk(sub, f"{command} {name}")
            elif action.help != argparse.SUPPRESS:
                missing.extend(f"{command} {option}" for option in action.option_strings
                               if option.startswith("--") and option != "--help"
                               and option not in page)

    walk(build_parser(), "autarep")
    assert missing == []


def test_the_dashboard_page_names_every_key() -> None:
    """docs/dashboard.md's table of keys has every key the dashboard binds (as it shows it)."""
    import re

    from autarep_hw.faces.dashboard.app import Dashboard
    page = (ROOT / "docs" / "dashboard.md").read_text()
    documented = set(re.findall(r"`([^`\s]+)`", "\n".join(
        line.split("|")[1] for line in page.splitlines() if line.startswith("| `"))))
    bound = {binding.key_display or binding.key.split(",")[0]
             for binding in Dashboard.BINDINGS if hasattr(binding, "key")}
    assert bound and bound <= documented, bound - documented


def test_the_can_page_names_every_object_the_host_uses() -> None:
    """docs/can.md's object tables have every object index of ``drivers/cia402.py`` (the ones
    the host reads, writes or maps), and each is in the drives' EDS."""
    import re

    from autarep_hw.drivers import cia402
    page = (ROOT / "docs" / "can.md").read_text()
    in_tables = {int(index, 16) for line in page.splitlines() if line.startswith("| 0x")
                 for index in re.findall(r"0x[0-9A-F]{4}\b", line.split("|")[1])}
    objects = {name: value for name, value in vars(cia402).items()
               if name.isupper() and isinstance(value, int) and 0x1000 <= value <= 0x6FFF}
    assert objects
    assert {name for name, index in objects.items() if index not in in_tables} == set()
    eds = "\n".join((ROOT / "drivers" / name).read_text() for name in
                    ("cia402_servo.eds", "cia402_gripper.eds"))
    assert {name for name, index in objects.items() if f"[{index:04X}]" not in eds} == set()
