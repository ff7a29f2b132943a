"""A run as an MCAP file (``run.mcap``), the log format Foxglove and PlotJuggler open.

Written after the run from what the run log holds (``log.csv``'s columns), so it costs the loop
nothing; ``autarep log convert DIR/log.csv DIR/run.mcap`` makes the same file from an earlier
run's log. With the ``mcap`` library (Foxglove's own writer and reader), JSON messages:

- ``/joint_states`` (schema ``autarep.JointStates``): per period the time and, per joint in the
  order of ``joints``, q_d, q, q̇, τ, d̂ and, on the simulated arm, d_true [rad, rad/s, N·m];
- ``/tf`` (``foxglove.FrameTransforms``): per period each link's pose relative to its parent
  from the model's forward kinematics at the measured q, the frames named as the links of the
  URDF the file carries, so Foxglove's 3D panel animates the arm;
  with, for a waypoints reference, each waypoint's tool pose as a frame ``waypoint_<k>`` of
  the root link (at the first sample: it does not move), and on the simulated arm each object
  of ``[[plant.object]]`` as ``object_<k>``: where it lies, and while the fingers hold it
  (summary.json's ``objects``) the tool frame carrying it;
- ``/robot_description`` (a ``data`` string, as ROS's std_msgs/String) and the attachment
  ``robot_description`` (application/xml): the URDF;
- ``/log`` (``foxglove.Log``): how the run ended;
- metadata ``summary`` (summary.json's keys, each as JSON text) and ``experiment`` (the file).

Every message's log time is the sample's time ``t`` [s] of log.csv, in nanoseconds.
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from autarep_hw.errors import ConfigError
from autarep_hw.model import RobotModel
from autarep_hw.urdf import to_urdf

QUANTITIES = ("q_d", "q", "qd", "tau", "d_hat", "d_true")
JOINT_STATES_SCHEMA = {
    "title": "autarep.JointStates", "type": "object",
    "properties": {"t": {"type": "number", "description": "sample time [s]"},
                   "joints": {"type": "array", "items": {"type": "string"}},
                   **{name: {"type": "array", "items": {"type": "number"}}
                      for name in QUANTITIES}}}
_VECTOR = {"type": "object", "properties": {k: {"type": "number"} for k in "xyz"}}
_TIME = {"type": "object", "properties": {"sec": {"type": "integer"},
                                          "nsec": {"type": "integer"}}}
FRAME_TRANSFORMS_SCHEMA = {
    "title": "foxglove.FrameTransforms", "type": "object",
    "properties": {"transforms": {"type": "array", "items": {
        "type": "object",
        "properties": {"timestamp": _TIME, "parent_frame_id": {"type": "string"},
                       "child_frame_id": {"type": "string"}, "translation": _VECTOR,
                       "rotation": {"type": "object", "properties": {
                           k: {"type": "number"} for k in "xyzw"}}}}}}}
LOG_SCHEMA = {"title": "foxglove.Log", "type": "object",
              "properties": {"timestamp": _TIME, "level": {"type": "integer"},
                             "message": {"type": "string"}, "name": {"type": "string"},
                             "file": {"type": "string"}, "line": {"type": "integer"}}}
STRING_SCHEMA = {"title": "std_msgs/String", "type": "object",
                 "properties": {"data": {"type": "string"}}}
LOG_INFO, LOG_ERROR = 2, 4          # foxglove.Log levels


def link_frames(model: pin.Model) -> tuple[str, list[str]]:
    """The root link's name and each joint's child link name (the URDF's, where the model was
    read from one; else ``link_<joint>``, as ``autarep_hw.urdf.to_urdf`` writes them)."""
    bodies = {f.parentJoint: f.name for f in reversed(model.frames)
              if f.type == pin.FrameType.BODY}
    root = bodies.get(0, "base_link")
    return root, [bodies.get(j, f"link_{model.names[j]}") for j in range(1, model.njoints)]


def robot_description(robot: RobotModel) -> str:
    """The URDF of ``robot``: its own file's text where it was read from one, else written from
    the model (a DH file)."""
    source = Path(robot.source)
    if source.suffix == ".urdf" and source.is_file():
        return source.read_text()
    return to_urdf(robot.pin_model, robot.drive)


def stamp(t: float) -> dict[str, int]:
    """t [s] as a Foxglove time: whole seconds and nanoseconds."""
    ns = round(t * 1e9)
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def log_message(t: float, level: int, text: str, name: str) -> dict[str, Any]:
    """A foxglove.Log message at the sample t [s] (``level``: LOG_INFO, LOG_ERROR), from
    ``name``."""
    return {"timestamp": stamp(t), "level": level, "message": text, "name": name, "file": "",
            "line": 0}


def transforms(robot: RobotModel, frames: tuple[str, list[str]], t: float,
               q: np.ndarray) -> dict[str, Any]:
    """foxglove.FrameTransforms at the sample t [s]: each link relative to its parent at q;
    ``frames`` is ``link_frames`` of the robot's model (found once for a file)."""
    model, data = robot.pin_model, robot.data
    pin.forwardKinematics(model, data, q)
    root, links = frames
    out = [frame(t, root if model.parents[j] == 0 else links[model.parents[j] - 1],
                 links[j - 1], data.liMi[j]) for j in range(1, model.njoints)]
    return {"transforms": out}


def frame(t: float, parent: str, child: str, placement: pin.SE3) -> dict[str, Any]:
    """One foxglove.FrameTransform at the sample t [s]: ``child`` at ``placement`` in
    ``parent``."""
    x, y, z, w = pin.Quaternion(placement.rotation).coeffs()
    p = placement.translation
    return {"timestamp": stamp(t), "parent_frame_id": parent, "child_frame_id": child,
            "translation": {"x": float(p[0]), "y": float(p[1]), "z": float(p[2])},
            "rotation": {"x": float(x), "y": float(y), "z": float(z), "w": float(w)}}


def waypoint_targets(robot: RobotModel, waypoints: Sequence[Any]) -> list[pin.SE3]:
    """Each waypoint's tool pose in the base frame: the tool frame at its joint angles (for a
    tool pose, the angles inverse kinematics solved it to, within 1 µm); none without a
    tool frame."""
    if robot.tool_frame is None:
        return []
    return [robot.tool_placement(w.q) for w in waypoints]


def object_placements(robot: RobotModel, t: np.ndarray, q: np.ndarray,
                      thing: dict[str, Any]) -> list[pin.SE3]:
    """Where an object of summary.json's ``objects`` was at each sample t [s] (shape (rows,)),
    from the measured q (rows, n): at its start until grasped, with the tool frame while held,
    where the tool frame let it go after each release (the scene's own record differs by the
    tracking error only)."""
    rest = pin.SE3(np.eye(3), np.asarray(thing["start_m"], dtype=float))
    held = [(start, math.inf if end is None else end) for start, end in thing["held_s"]]
    out: list[pin.SE3] = []
    was_held = False
    for k, tk in enumerate(t.tolist()):
        if any(start <= tk < end for start, end in held):
            out.append(robot.tool_placement(q[k]))
            was_held = True
            continue
        if was_held:                       # just let go: it lies where the tool left it
            rest, was_held = pin.SE3(np.eye(3), out[-1].translation.copy()), False
        out.append(rest)
    return out


def write_mcap(path: Path, robot: RobotModel, joints: Sequence[str], t: np.ndarray,
               columns: dict[str, np.ndarray], summary: dict[str, Any] | None,
               experiment: str | None, targets: Sequence[pin.SE3] = ()) -> None:
    """Write ``path`` from a run's samples: t [s], shape (rows,), and per quantity of
    ``QUANTITIES`` an array of shape (rows, n) (d_true may be missing: hardware); ``targets``:
    the waypoints' tool poses (``waypoint_targets``)."""
    from mcap.writer import Writer

    with path.open("wb") as f:
        writer = Writer(f)
        writer.start(profile="", library="autarep-hw")

        def channel(topic: str, schema: dict[str, Any]) -> int:
            schema_id = writer.register_schema(schema["title"], "jsonschema",
                                               json.dumps(schema).encode())
            return writer.register_channel(topic, "json", schema_id)

        states = channel("/joint_states", JOINT_STATES_SCHEMA)
        tf = channel("/tf", FRAME_TRANSFORMS_SCHEMA)
        description = channel("/robot_description", STRING_SCHEMA)
        log = channel("/log", LOG_SCHEMA)
        urdf = robot_description(robot)
        start_ns = round(float(t[0]) * 1e9) if len(t) else 0
        writer.add_message(description, start_ns, json.dumps({"data": urdf}).encode(), start_ns)
        writer.add_attachment(start_ns, start_ns, "robot_description", "application/xml",
                              urdf.encode())
        names = list(joints)
        frames = link_frames(robot.pin_model)
        present = [name for name in QUANTITIES if name in columns]
        objects = [object_placements(robot, t, columns["q"], thing)
                   for thing in (summary or {}).get("objects", [])]
        for k, tk in enumerate(t.tolist()):
            ns = round(tk * 1e9)
            message = {"t": tk, "joints": names,
                       **{name: columns[name][k].tolist() for name in present}}
            writer.add_message(states, ns, json.dumps(message).encode(), ns, sequence=k)
            links = transforms(robot, frames, tk, columns["q"][k])
            links["transforms"] += [frame(tk, frames[0], f"object_{i + 1}", placements[k])
                                    for i, placements in enumerate(objects)]
            if k == 0:
                links["transforms"] += [frame(tk, frames[0], f"waypoint_{i + 1}", target)
                                        for i, target in enumerate(targets)]
            writer.add_message(tf, ns, json.dumps(links).encode(), ns, sequence=k)
        if summary is not None:
            end_ns = round(float(t[-1]) * 1e9) if len(t) else 0
            reason = summary.get("stop_reason", "")
            text = f"run ended: {reason}" + (f": {summary['message']}"
                                              if summary.get("message") else "")
            level = LOG_INFO if reason == "completed" else LOG_ERROR
            writer.add_message(log, end_ns, json.dumps(
                log_message(end_ns / 1e9, level, text, "autarep")).encode(), end_ns)
            writer.add_metadata("summary", {k: json.dumps(v) for k, v in summary.items()})
        if experiment is not None:
            writer.add_metadata("experiment", {"toml": experiment})
        writer.finish()


def read_log_csv(path: Path, joints: Sequence[str]) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """A log.csv's t [s] and per-quantity arrays (rows, n); ConfigError naming the file when it
    is not a run log of these joints."""
    try:
        with path.open(newline="") as f:
            header = next(csv.reader(f))
        table = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    except (OSError, StopIteration, ValueError) as exc:
        raise ConfigError(f"{path}: not a readable run log ({exc})") from None
    if not header or header[0] != "t":
        raise ConfigError(f"{path}: not a run log: its first column is not 't'")
    index = {name: i for i, name in enumerate(header)}
    columns = {}
    for name in QUANTITIES:
        keys = [f"{name}_{j}" for j in joints]
        if all(key in index for key in keys):
            columns[name] = table[:, [index[key] for key in keys]]
        elif name != "d_true":
            raise ConfigError(f"{path}: not a run log of joints {list(joints)}: no column "
                              f"'{keys[0]}'")
    return table[:, 0], columns


def mcap_cost(duration_s: float = 6.0) -> dict[str, Any]:
    """What ``--mcap`` costs a run of the default scenario at 1 kHz: the time to write the file
    after the run and its size, per second of the run (the loop's periods pay nothing: the file
    is written from the log once the run has ended)."""
    import tempfile
    import time

    from autarep_hw.config import default_config
    from autarep_hw.experiment import run_experiment
    config = default_config().override(duration_s=duration_s)
    log = run_experiment(config).log
    columns = {name: log.column(name) for name in QUANTITIES if name in log.values}
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "run.mcap"
        start = time.perf_counter()
        write_mcap(path, config.robot, config.robot.joint_names, log.column("t"), columns,
                   None, None)
        write_s = time.perf_counter() - start
        size = path.stat().st_size
    return {"rate_hz": config.rate_hz, "run_s": duration_s,
            "write_s_per_run_s": round(write_s / duration_s, 4),
            "bytes_per_run_s": round(size / duration_s)}
