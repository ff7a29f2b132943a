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
