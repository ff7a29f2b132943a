"""``autarep teach --out task.toml``: the dashboard (every key of it: jog with ``j``/``k`` and
``+``/``-``, ``g`` for the gripper, ``h`` home) with two keys more — ``w`` stores the arm's
present pose as a waypoint, ``x`` the gripper's present state (closed or open) as the last
waypoint's action — and, when the session ends, an experiment file of them: the session's own
file (or the built-in one) with its ``[trajectory]`` replaced by those waypoints, which
``autarep run --config task.toml`` (or ``sim``) replays.

In the file each waypoint is its measured joint angles; the first segment's ``move_s`` is set
from the pose the session started at (on replay it starts where the arm is), every later
segment moves at ``TEACH_SPEED_RAD_S`` peak joint speed and holds ``TEACH_HOLD_S``; a closing
gripper grasps with ``TEACH_GRASP_FORCE_N``. ``[loop] duration_s`` covers the path, the
gripper's strokes and a second more. Edit any of it: it is an ordinary experiment file.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
from textual.binding import Binding, BindingType
from textual.widgets import Log

from autarep_hw.errors import ConfigError
from autarep_hw.faces.dashboard.app import Dashboard
from autarep_hw.trajectory import move_time_s

TEACH_SPEED_RAD_S = 0.5       # each later segment's peak joint speed in the file [rad/s]
FIRST_MOVE_MIN_S = 2.0        # the first segment takes at least this long [s]
TEACH_HOLD_S = 0.5            # each waypoint held this long [s]
TEACH_GRASP_FORCE_N = 8.0     # a taught close's grasp force [N] (examples/pick_and_place.toml)
GRIPPER_STROKE_S = 1.5        # the simulated gripper's end-to-end stroke at no load [s]


@dataclass
class TaughtWaypoint:
    """A stored pose q [rad], shape (n,), and the gripper's action there ("close", "open",
    None)."""

    q: np.ndarray
    gripper: str | None = None


class Teacher:
    """The waypoints of a teach session, in order, and the pose it started at."""

    def __init__(self) -> None:
        self.waypoints: list[TaughtWaypoint] = []
        self.start_q: np.ndarray | None = None

    def pose(self, q: list[float]) -> str:
        """Store q [rad] as the next waypoint; what to tell the user."""
        self.waypoints.append(TaughtWaypoint(np.array(q, dtype=float)))
        return (f"taught waypoint {len(self.waypoints)}: q = "
                f"[{', '.join(f'{v:+.3f}' for v in q)}] rad")

    def gripper(self, q: list[float], closed: bool) -> str:
        """The gripper's present state as the last waypoint's action (first storing the pose q
        [rad] when there is none yet); what to tell the user."""
        if not self.waypoints:
            self.pose(q)
        self.waypoints[-1].gripper = "close" if closed else "open"
        return f"waypoint {len(self.waypoints)}: gripper {self.waypoints[-1].gripper}"

    def document(self, base: dict[str, Any]) -> dict[str, Any]:
        """The experiment document: ``base`` with its [trajectory] replaced by the waypoints and
        its [loop] duration_s covering them. ConfigError without any waypoint."""
        if not self.waypoints:
            raise ConfigError("autarep teach: no waypoint taught (w stores the present pose): "
                              "nothing written")
        rows: list[dict[str, Any]] = []
        previous = self.start_q if self.start_q is not None else self.waypoints[0].q
        duration = 1.0
        for k, taught in enumerate(self.waypoints):
            row: dict[str, Any] = {"joints_rad": [round(float(v), 6) for v in taught.q]}
            travel = float(np.abs(taught.q - previous).max())
            if k == 0:
                row["move_s"] = round(max(FIRST_MOVE_MIN_S,
                                          move_time_s(travel, TEACH_SPEED_RAD_S)), 3)
                duration += row["move_s"]
            else:
                row["speed_rad_s"] = TEACH_SPEED_RAD_S
                duration += move_time_s(travel, TEACH_SPEED_RAD_S)   # as the loader times it
            row["hold_s"] = TEACH_HOLD_S
            duration += TEACH_HOLD_S
            if taught.gripper is not None:
                row["gripper"] = taught.gripper
                duration += GRIPPER_STROKE_S
                if taught.gripper == "close":
                    row["grasp_force_n"] = TEACH_GRASP_FORCE_N
            rows.append(row)
            previous = taught.q
        loop = {**base.get("loop", {}), "duration_s": round(duration, 3)}
        return {**base, "trajectory": {"type": "waypoints", "waypoint": rows}, "loop": loop}

    def write(self, path: Path, base: dict[str, Any]) -> str:
        """Write the experiment file to ``path`` and check that it loads as one (a taught pose
        may sit inside a soft-limit margin, a segment be too fast: a ConfigError naming the
        file and the waypoint, the file kept for editing); what to tell the user."""
        import tomli_w

        from autarep_hw.config import load_config
        doc = self.document(base)
        try:
            path.write_text("# taught with autarep teach; replay: autarep run --config "
                            f"{path.name}\n" + tomli_w.dumps(doc))
        except OSError as exc:
            raise ConfigError(f"autarep teach: --out {path}: {exc.strerror or exc}") from None
        load_config(path)
        return (f"wrote {path}: {len(self.waypoints)} waypoints, "
                f"{doc['loop']['duration_s']:g} s (replay: autarep run --config {path})")


class TeachDashboard(Dashboard):
    """The dashboard with the teach keys (``w``: the pose; ``x``: the gripper)."""

    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("w", "teach_pose", "Waypoint"),
        Binding("x", "teach_gripper", "Grip→wp"),
    ]

    def __init__(self, teacher: Teacher, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.teacher = teacher

    def poll_loop(self) -> None:
        super().poll_loop()
        if self.teacher.start_q is None and "q" in self.status:
            self.teacher.start_q = np.array(self.status["q"], dtype=float)

    def action_teach_pose(self) -> None:
        self._say(self.teacher.pose(self.status["q"]) if "q" in self.status
                  else "teach: no pose measured yet")

    def action_teach_gripper(self) -> None:
        self._say(self.teacher.gripper(self.status["q"], not self.status["gripper_open"])
                  if "q" in self.status else "teach: no pose measured yet")

    def _say(self, line: str) -> None:
        self.query_one("#events", Log).write_line(line)


def cmd_teach(args: argparse.Namespace) -> int:
    """The teach session on a backend, then the file (``--out``)."""
    from autarep_hw.config import default_config, load_config
    from autarep_hw.faces.dashboard.command import cmd_dashboard
    if args.out.exists() and args.out.is_dir():
        raise ConfigError(f"autarep teach: --out {args.out} is a directory; give a file name")
    teacher = Teacher()
    code = cmd_dashboard(args, teacher=teacher)
    overrides = {"controller": args.controller, "observer": args.observer}
    config = (load_config(args.config, **overrides) if args.config
              else default_config(**overrides))
    print(teacher.write(args.out, config.doc))
    return code
