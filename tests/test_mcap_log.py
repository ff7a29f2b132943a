"""``--mcap`` and ``autarep log convert`` (autarep_hw/faces/mcap_log.py), read back with the
``mcap`` library's reader: the channels and schemas, one joint-state message per period at
log.csv's times, link transforms that compose to the model's forward kinematics, the summary
and the robot in the file."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from mcap.reader import make_reader

from autarep_hw.config import default_config
from autarep_hw.faces.cli import main
from autarep_hw.faces.mcap_log import read_log_csv


def read(path: Path) -> tuple[dict[str, list[tuple[int, dict]]], dict, dict, dict[str, bytes]]:
    """Messages by topic (log time [ns], decoded JSON), schema names by topic, metadata, and
    attachments of an MCAP file."""
    with path.open("rb") as f:
        reader = make_reader(f)
        messages: dict[str, list[tuple[int, dict]]] = {}
        schemas = {}
        for schema, channel, message in reader.iter_messages():
            messages.setdefault(channel.topic, []).append((message.log_time,
                                                           json.loads(message.data)))
            schemas[channel.topic] = (schema.name, schema.encoding, channel.message_encoding)
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
        attachments = {a.name: a.data for a in reader.iter_attachments()}
    return messages, schemas, metadata, attachments


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("mcap")
    assert main(["sim", "--duration", "1.5", "--out", str(out), "--mcap"]) == 0
    return out


def test_one_joint_state_per_period_at_the_logs_times(run_dir: Path) -> None:
    messages, schemas, metadata, _ = read(run_dir / "run.mcap")
    assert schemas["/joint_states"] == ("autarep.JointStates", "jsonschema", "json")
    assert schemas["/tf"] == ("foxglove.FrameTransforms", "jsonschema", "json")
    assert schemas["/log"][0] == "foxglove.Log"
    joints = default_config().robot.joint_names
    t, columns = read_log_csv(run_dir / "log.csv", joints)
    states = messages["/joint_states"]
    summary = json.loads((run_dir / "summary.json").read_text())
    assert len(states) == len(t) == summary["cycles"] == 1500
    assert [ns for ns, _ in states] == [round(x * 1e9) for x in t]
    for k in (0, 700, 1499):
        message = states[k][1]
        assert message["joints"] == joints
        for name in ("q_d", "q", "qd", "tau", "d_hat", "d_true"):     # log.csv's precision
            assert np.allclose(message[name], columns[name][k], rtol=1e-8, atol=1e-12), name
    assert json.loads(metadata["summary"]["stop_reason"]) == "completed"
    assert json.loads(metadata["summary"]["cycles"]) == 1500
    assert "[trajectory]" in metadata["experiment"]["toml"]
    (end, log), = messages["/log"]
    assert end == states[-1][0] and log["message"] == "run ended: completed"


def test_the_transforms_compose_to_the_models_forward_kinematics(run_dir: Path) -> None:
    messages, _, _, attachments = read(run_dir / "run.mcap")
    robot = default_config().robot
    t, columns = read_log_csv(run_dir / "log.csv", robot.joint_names)
    # the URDF the file carries loads, with the frames the transforms name
    urdf = attachments["robot_description"].decode()
    assert messages["/robot_description"][0][1]["data"] == urdf
    model = pin.buildModelFromXML(urdf)
    assert list(model.names)[1:] == robot.joint_names
    data = robot.pin_model.createData()
    for k in (10, 800, 1400):
        chain = {}
        for tf in messages["/tf"][k][1]["transforms"]:
            r, p = tf["rotation"], tf["translation"]
            local = pin.SE3(pin.Quaternion(r["w"], r["x"], r["y"], r["z"]).matrix(),
                            np.array([p["x"], p["y"], p["z"]]))
            parent = chain.get(tf["parent_frame_id"], pin.SE3.Identity())
            chain[tf["child_frame_id"]] = parent * local
        pin.forwardKinematics(robot.pin_model, data, columns["q"][k])
        tip = chain[f"link_{robot.joint_names[-1]}"]
        assert np.allclose(tip.homogeneous, data.oMi[robot.nq].homogeneous, atol=1e-9)
        assert messages["/tf"][k][0] == round(t[k] * 1e9)


def test_pick_and_place_shows_the_waypoints_and_the_block_as_frames(tmp_path: Path) -> None:
    """Issue 42: examples/pick_and_place.toml's MCAP has each waypoint's tool pose as
    ``waypoint_<k>`` (at the first sample, in the root link) and the block as ``object_1``:
    where it lay until the grasp, with the tool frame while held, then where it was let go —
    the scene's own final place within 1 mm (the tracking error)."""
    from autarep_hw.config import load_config
    example = Path(__file__).parents[1] / "autarep_hw" / "examples" / "pick_and_place.toml"
    assert main(["sim", "--config", str(example), "--out", str(tmp_path), "--mcap"]) == 0
    config = load_config(example)
    robot = config.robot
    messages, _, _, _ = read(tmp_path / "run.mcap")
    summary = json.loads((tmp_path / "summary.json").read_text())
    (block,) = summary["objects"]
    (grasped, released), = block["held_s"]
    tf = messages["/tf"]

    def frames(k: int) -> dict[str, dict]:
        return {f["child_frame_id"]: f for f in tf[k][1]["transforms"]}

    def where(f: dict) -> np.ndarray:
        return np.array([f["translation"][a] for a in "xyz"])

    first = frames(0)
    for i, waypoint in enumerate(config.trajectory.waypoints, start=1):
        target = first[f"waypoint_{i}"]
        assert target["parent_frame_id"] == "base_link"
        assert np.allclose(where(target), robot.tool_placement(waypoint.q).translation,
                           atol=1e-9)
        if waypoint.tool is not None:                 # the tool pose the file asked for
            assert np.allclose(where(target), waypoint.tool.position, atol=1e-5)
    assert "waypoint_1" not in frames(1)              # it does not move: once
    t, columns = read_log_csv(tmp_path / "log.csv", robot.joint_names)
    before, during, after = (int(np.searchsorted(t, x)) for x in
                             (grasped - 0.5, (grasped + released) / 2, released + 0.5))
    assert np.allclose(where(frames(before)["object_1"]), block["start_m"])
    assert np.allclose(where(frames(during)["object_1"]),
                       robot.tool_placement(columns["q"][during]).translation, atol=1e-12)
    assert np.allclose(where(frames(after)["object_1"]), block["position_m"], atol=1e-3)
    assert np.linalg.norm(where(frames(after)["object_1"]) - block["start_m"]) > 0.29


def test_convert_makes_the_same_file_from_an_earlier_runs_log(run_dir: Path) -> None:
    converted = run_dir / "converted.mcap"
    assert main(["log", "convert", str(run_dir / "log.csv"), str(converted)]) == 0
    original, _, meta_a, _ = read(run_dir / "run.mcap")
    again, _, meta_b, _ = read(converted)
    assert meta_a["summary"] == meta_b["summary"]
    for topic in ("/joint_states", "/tf"):
        assert len(again[topic]) == len(original[topic])
        for k in (0, 750, 1499):
            (time_a, a), (time_b, b) = original[topic][k], again[topic][k]
            assert time_a == time_b
            # the same message but for log.csv's precision (the run's own file has every bit)
            assert np.allclose(numbers(a), numbers(b), rtol=1e-7, atol=1e-9)
            assert strings(a) == strings(b)


def numbers(message: object) -> list[float]:
    """Every number in a decoded JSON message, depth first."""
    if isinstance(message, dict):
        return [x for v in message.values() for x in numbers(v)]
    if isinstance(message, list):
        return [x for v in message for x in numbers(v)]
    return [float(message)] if isinstance(message, int | float) else []


def strings(message: object) -> list[str]:
    if isinstance(message, dict):
        return [x for v in message.values() for x in strings(v)]
    if isinstance(message, list):
        return [x for v in message for x in strings(v)]
    return [message] if isinstance(message, str) else []


def test_bad_input_is_one_line_and_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]
                                          ) -> None:
    not_a_log = tmp_path / "notes.csv"
    not_a_log.write_text("a,b\n1,2\n")
    assert main(["log", "convert", str(not_a_log), str(tmp_path / "x.mcap")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "notes.csv" in err[0] and "not a run log" in err[0]
    assert main(["sim", "--mcap"]) == 2
    assert "--mcap needs --out" in capsys.readouterr().err
    assert main(["log", "convert", str(not_a_log), str(tmp_path / "x.mcap"), "--config",
                 str(tmp_path / "missing.toml")]) == 2
    assert "missing.toml" in capsys.readouterr().err
    (tmp_path / "summary.json").write_text("{not json")
    assert main(["log", "convert", str(not_a_log), str(tmp_path / "x.mcap")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "summary.json" in err[0]
