"""The firmware's C core (firmware/): the spec's vectors, a million fuzzed frames under the
sanitizers, the stub target, its one-line build errors, and the C board against the Python
board — byte for byte on random streams, and the same log for the default scenario."""

import dataclasses
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from autarep_hw import open_backend, run_experiment
from autarep_hw.config import default_config
from autarep_hw.drivers import protocol as p
from autarep_hw.sim_backend.bridge_emulator import make_board
from autarep_hw.sim_backend.c_board import FIRMWARE_DIR, build_firmware
from autarep_hw.sim_backend.emulate_cli import start_on_pty
from tests.test_protocol import spec_vectors

BUILD = FIRMWARE_DIR / "build"


def field_text(value: object) -> str:
    if isinstance(value, bytes):
        return value.hex()
    if isinstance(value, tuple):
        return ",".join(str(v) for v in value)
    return str(value)


def describe(message: p.Message) -> str:
    """A message as firmware/test/vectors.c prints it: its name, then field=value."""
    fields = [f"{f.name}={field_text(getattr(message, f.name))}"
              for f in dataclasses.fields(message)]  # type: ignore[arg-type]
    return " ".join([type(message).__name__, *fields])


def c_vectors(frames: list[bytes]) -> list[str]:
    build_firmware("sanitize")
    out = subprocess.run([str(BUILD / "sanitize" / "vectors")], capture_output=True, text=True,
                         input="".join(frame.hex(" ") + "\n" for frame in frames), timeout=60)
    assert out.returncode == 0 and out.stderr == "", out.stderr
    return out.stdout.splitlines()


def test_the_c_core_decodes_and_encodes_every_vector_of_the_spec() -> None:
    vectors = spec_vectors()
    assert len(vectors) == 18
    lines = iter(c_vectors([frame for _, _, _, frame in vectors]))
    for name, _, _, frame in vectors:
        decoded = p.decode_frame(frame[:-1])
        assert isinstance(decoded, p.Message)
        assert next(lines) == f"MESSAGE {describe(decoded)}", name
        assert next(lines) == f"FRAME {frame.hex(' ')}", name


def test_the_c_core_tells_damaged_and_unusable_frames_apart_as_the_spec_does() -> None:
    ping = p.encode(p.Ping(7))
    frames = [b"\x01\x02\x03\x00",                                # COBS-valid, 2 bytes: short
              ping[:-3] + b"\x00",                                 # cut short
              ping[:3] + bytes([ping[3] ^ 4]) + ping[4:],          # a bit flipped: CRC
              b"\x05\x01\x00",                                     # a code past the end: COBS
              p.encode_payload(bytes([0x7E])),                     # intact, unknown type
              p.encode_payload(bytes([p.Enable.TYPE, 0])),         # intact, body too long
              p.encode_payload(bytes([p.Command.TYPE]) + bytes(2)),    # shorter than its header
              p.encode_payload(bytes([p.Command.TYPE, 1, 0, 29]) + bytes(60)),   # n = 29
              p.encode_payload(bytes([p.Identity.TYPE, 3, 0]) + bytes(40))]   # v3's
    python = []
    for frame in frames:
        try:
            decoded = p.decode_frame(frame[:-1])
        except p.FrameError as exc:
            python.append(f"DISCARDED {exc.kind}")
            continue
        python.append(f"UNUSABLE request={decoded.request} reason={decoded.reason}"
                      if isinstance(decoded, p.Unusable) else f"MESSAGE {describe(decoded)}")
    c = [line for line in c_vectors(frames) if not line.startswith("FRAME")]
    assert c == python
    assert python[-1] == "MESSAGE Identity version=3 capabilities=0 max_rate_hz=0 firmware=0 " \
                         "uid= gripper_full_opening_10um=0 gripper_force_limit_cn=0 " \
                         "reset_cause=0 counts_per_rev= torque_limit_mnm="


def test_a_million_fuzzed_frames_under_the_sanitizers() -> None:
    """Intact frames, bit flips, truncation, garbage and over-long runs through the receiver
    and the board (ASan + UBSan, aborting on the first report): every intact frame accepted
    as sent, no damaged one accepted, every discard counted as §2 says."""
    build_firmware("sanitize")
    out = subprocess.run([str(BUILD / "sanitize" / "fuzz_decoder"), "1000000"],
                         capture_output=True, text=True, timeout=600)
    assert out.returncode == 0 and out.stderr == "", out.stdout + out.stderr
    counts = dict(item.split("=") for item in out.stdout.split())
    assert counts["frames"] == "1000000"
    assert counts["wrong_accepted"] == "0" and counts["miscounted"] == "0"
    assert counts["intact_accepted"] == counts["intact"]
    for kind in ("flipped", "truncated", "garbage", "overlong"):
        assert int(counts[kind]) > 100_000, counts


def test_the_core_builds_and_runs_on_the_stub_hal() -> None:
    build_firmware("stub")
    assert subprocess.run([str(BUILD / "stub" / "stub_main")], timeout=10).returncode == 0


def test_without_a_c_compiler_the_c_board_is_a_one_line_error(tmp_path: Path) -> None:
    out = subprocess.run([sys.executable, "-m", "autarep_hw.faces.cli", "emulate", "serial",
                          "--pty", "--board", "c"], capture_output=True, text=True, timeout=60,
                         env={**os.environ, "CC": str(tmp_path / "no-such-cc")})
    assert out.returncode == 2
    assert out.stderr.strip().count("\n") == 0
    assert "no C compiler found" in out.stderr and "no-such-cc" in out.stderr


def test_an_emulator_of_the_c_board_runs_the_sanitizer_build() -> None:
    child, _ = start_on_pty(None, ["--board", "c", "--lockstep"])
    try:
        maps = Path(f"/proc/{child.pid}/maps").read_text()
    finally:
        child.kill()
        child.wait(timeout=5)
    assert "build/sanitize/libbridge.so" in maps and "libasan" in maps


def lockstep_pair() -> tuple[object, object]:
    kw = {"lockstep": True, "start": 0.0, "uid": bytes(range(12))}
    return (make_board("python", default_config(), **kw),
            make_board("c", default_config(), **kw))


def without_gripper(frame: bytes) -> object:
    """A reply decoded, the gripper's opening and force left out: the Python board runs the
    gripper's loop inside the plant's sub-steps, the C core at its tick (docs/firmware.md)."""
    decoded = p.decode_frame(frame[:-1])
    if isinstance(decoded, p.State):
        return dataclasses.replace(decoded, gripper_opening_10um=0, gripper_force_cn=0)
    if isinstance(decoded, p.Identity):
        return dataclasses.replace(decoded, firmware=0)
    return decoded


requests = st.one_of(
    st.builds(p.Hello, st.integers(0, 0xFFFF)), st.just(p.Enable()), st.just(p.Disable()),
    st.builds(p.SetWatchdog, st.integers(0, 1100)), st.just(p.ClearFault()),
    st.builds(p.Ping, st.integers(0, 2**32 - 1)),
    st.builds(p.SetGripperForce, st.integers(0, 4000)), st.just(p.Poll()),
    st.builds(p.Command, st.integers(0, 0xFFFF),
              st.lists(st.integers(-32768, 32767), min_size=4, max_size=6).map(tuple),
              st.integers(0, 0xFFFF)),
    st.builds(p.Pong, st.integers(0, 2**32 - 1)))
chunks = st.one_of(requests.map(p.encode), st.binary(max_size=40),
                   st.binary(min_size=256, max_size=400).map(lambda b: b.replace(b"\0", b"\1")))


@settings(max_examples=60, deadline=None)
@given(st.lists(chunks, min_size=1, max_size=30))
def test_both_boards_answer_any_stream_alike(stream: list[bytes]) -> None:
    """Valid requests, garbage and over-long runs in any order, to both boards in lock-step:
    the same replies, field for field (the gripper's aside)."""
    python, c = lockstep_pair()
    for chunk in stream:
        replies = [python.receive(chunk, 0.0), c.receive(chunk, 0.0)]  # type: ignore[attr-defined]
        assert [without_gripper(f) for f in replies[0]] == [without_gripper(f) for f in replies[1]]


def test_lockstep_both_boards_give_the_same_log_for_the_default_scenario(tmp_path: Path) -> None:
    """The default scenario over the pty, lock-step, on each board: the logs agree to the
    encoder count (every column but the gripper's, which the log does not carry)."""
    config = default_config()
    logs = {}
    for board in ("python", "c"):
        child, port = start_on_pty(None, ["--lockstep", "--board", board, "--uid", "00" * 12])
        try:
            with open_backend(f"serial:{port}") as arm:
                summary = run_experiment(config, arm, out_dir=tmp_path / board).summary
        finally:
            child.kill()
            child.wait(timeout=5)
        assert summary["stop_reason"] == "completed"
        logs[board] = np.genfromtxt(tmp_path / board / "log.csv", delimiter=",", names=True)
    python, c = logs["python"], logs["c"]
    assert python.dtype.names == c.dtype.names and len(python) == len(c) == 6000     # 6 s at 1 kHz
    for name in python.dtype.names:
        assert np.array_equal(python[name], c[name]), name
