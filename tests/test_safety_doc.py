"""docs/safety.md is checked, not typed twice: its stop-reason table against
autarep_hw/stop_reasons.py and the loop's stop actions, and every row of its bad-input table
run as a real command (one line, no traceback, the stated exit code)."""

import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

from autarep_hw.loop import stop_action
from autarep_hw.stop_reasons import STOP_REASONS

ROOT = Path(__file__).parents[1]
DOC = (ROOT / "docs" / "safety.md").read_text()


def table(heading: str) -> list[list[str]]:
    """The rows of the first table after ``heading``, cells stripped (header and rule dropped)."""
    block: list[list[str]] = []
    for line in DOC.split(heading, 1)[1].splitlines():
        if line.startswith("|"):
            block.append([cell.strip() for cell in line.strip("|").split("|")])
        elif block:
            break
    return block[2:]


def test_the_stop_table_is_the_code() -> None:
    rows = table("## Every stop, its reason and its action")
    documented = {row[0].strip("`"): (row[2], int(row[3])) for row in rows}
    assert set(documented) == set(STOP_REASONS)
    for reason, (action, code) in documented.items():
        assert code == STOP_REASONS[reason][1], reason
        assert action == stop_action(reason), reason


def test_every_safety_key_is_documented() -> None:
    from autarep_hw.safety import KEYS
    rows = table("## The limits (`[safety]`)")
    documented = set()
    for row in rows:
        documented |= set(re.findall(r"`([a-z_]+)`", row[0]))
    assert documented == set(KEYS)


BAD_INPUTS = table("## Bad input")


@pytest.mark.parametrize(("command", "prints", "code"),
                         [(r[1].strip("`"), r[2].strip("`"), int(r[3])) for r in BAD_INPUTS],
                         ids=[r[0] for r in BAD_INPUTS])
def test_each_bad_input_is_one_line_and_its_exit_code(command: str, prints: str,
                                                      code: int) -> None:
    args = shlex.split(command)
    assert args[0] == "autarep"
    out = subprocess.run([sys.executable, "-m", "autarep_hw.faces.cli", *args[1:]], cwd=ROOT,
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == code, out.stderr
    assert "Traceback" not in out.stderr
    lines = out.stderr.strip().splitlines()
    # argparse's own errors come after its usage line; every other error is the only line
    message = lines[-1]
    assert prints in message, out.stderr
    assert len(lines) == 1 or lines[0].startswith("usage:"), out.stderr


def test_the_bad_input_table_covers_the_files_shipped_for_it() -> None:
    shipped = {p.name for p in (ROOT / "docs" / "bad_inputs").glob("*.toml")}
    used = set(re.findall(r"docs/bad_inputs/([a-z_]+\.toml)", DOC))
    assert shipped <= used
