"""Hardware in the loop: the real serial driver (pyserial) against the bridge emulator running in
a separate process on a real pseudo-terminal."""

import json
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import serial

from autarep_hw import load_robot, open_backend, run_experiment
from autarep_hw.config import default_config, from_dict, load_config
from autarep_hw.drivers import protocol as p
from autarep_hw.errors import ConfigError, DeviceFaultError, LinkLostError
from autarep_hw.experiment import worst_error_pct
from tests import hil
from tests.backend_contract import check_lifecycle
from tests.hil import assert_tracks_like_the_simulation, emulator


def pytest_generate_tests(metafunc: pytest.Metafunc) -> None:
    """Which boards a test runs against (the project's decision, issue 38): a lock-step test
    on both, the Python emulator and the firmware's C core (its sanitizer build) — the two must
    stay one behaviour, and lock-step equality is what shows it; a real-time test once, on the
    C board, the firmware a lab flashes — except those marked ``python_board_too`` (the Python
    board's own real-time closed loop)."""
    both = (metafunc.definition.get_closest_marker("lockstep") is not None
            or metafunc.definition.get_closest_marker("python_board_too") is not None)
    metafunc.parametrize("board", hil.BOARDS if both else ("c",), indirect=True)


@pytest.fixture(autouse=True)
def board(request: pytest.FixtureRequest, monkeypatch: pytest.MonkeyPatch) -> str:
    monkeypatch.setattr(hil, "BOARD", request.param)
    return request.param


@pytest.mark.lockstep
def test_serial_backend_passes_the_contract() -> None:
    with emulator("--lockstep") as (_, port):
        check_lifecycle(lambda: open_backend(f"serial:{port}"))


@pytest.mark.lockstep
def test_tracking_over_the_pty_matches_the_simulation() -> None:
    config = default_config().override(duration_s=3.0)
    pure = worst_error_pct(run_experiment(config).summary)
    with emulator("--lockstep") as (_, port), \
            open_backend(f"serial:{port}") as arm:
        hil = run_experiment(config, arm).summary
    assert hil["stop_reason"] == "completed" and hil["cycles"] == 3000
    assert worst_error_pct(hil) <= 2 * pure
    assert hil["counters"]["frames_received"] >= 3000 and hil["counters"]["crc_errors"] == 0


@pytest.mark.lockstep
def test_sampling_on_read_polls_each_period_and_equals_the_simulation_in_lockstep() -> None:
    """``sample_on_read``: a Poll per period takes the sample as the period starts, the Command's
    State only checks the link; on by default where the wire has room (500 Hz, not 1 kHz). In
    lock-step nothing moves between the two, so the run is the simulation's."""
    from autarep_hw.drivers.serial_bridge import sample_on_read_fits
    assert sample_on_read_fits(5, 500.0) and not sample_on_read_fits(5, 1000.0)
    config = default_config().override(duration_s=2.0)
    pure = worst_error_pct(run_experiment(config).summary)
    with emulator("--lockstep") as (_, port), \
            open_backend(f"serial:{port}", sample_on_read=True) as arm:
        assert arm.sample_on_read
        hil = run_experiment(config, arm).summary
    assert hil["stop_reason"] == "completed" and hil["cycles"] == 2000
    assert worst_error_pct(hil) == pytest.approx(pure, rel=1e-6)
    # a Command and a Poll per period (and the stop's hold), each answered
    sent, received = hil["counters"]["frames_sent"], hil["counters"]["frames_received"]
    assert sent >= 2 * hil["cycles"] and received >= sent - 5


def test_sampling_on_read_gives_the_observers_the_mean_torque_of_the_interval() -> None:
    """Real time: between two Polls the Command before the last acts until the last one
    arrives (at its State's time on the board's clock), then the last: the torque the
    observers get is that mix, with one weight for every joint."""
    with emulator() as (_, port), \
            open_backend(f"serial:{port}", rate_hz=500.0, watchdog_ms=500,
                         reply_timeout_s=0.2) as arm:
        assert arm.sample_on_read and not arm.lockstep
        arm.enable()
        a, b = np.full(5, 0.2), np.full(5, -0.3)
        for _ in range(3):
            arm.write(a)
            arm.read()
        arm.write(b)
        mixed = arm.read().tau_applied
    assert mixed is not None
    weight = (mixed - b) / (a - b)                 # the share of the interval a acted for
    np.testing.assert_allclose(weight, weight[0], atol=1e-9)
    assert 0.0 < weight[0] < 1.0, weight


def test_the_reply_timeout_defaults_by_the_boards_clock() -> None:
    """Two periods (at most 10 ms) for a board on its own clock, and misses for 30 ms are a lost
    link; 100 ms for a lock-step one (it stands still while the host waits); as given when
    given, also from the command line's milliseconds."""
    with emulator() as (_, port):
        with open_backend(f"serial:{port}") as arm:
            assert not arm.lockstep and arm.reply_timeout_s == 0.002 and arm.max_missed == 15
        with open_backend(f"serial:{port}", rate_hz=100.0) as arm:
            assert arm.reply_timeout_s == 0.01 and arm.max_missed == 3
        with open_backend(f"serial:{port}", reply_timeout_s=0.05) as arm:
            assert arm.reply_timeout_s == 0.05 and arm.max_missed == 3
    with emulator("--lockstep") as (_, port), open_backend(f"serial:{port}") as arm:
        assert arm.lockstep and arm.reply_timeout_s == 0.1
    from autarep_hw.faces.cli_parser import build_parser
    from autarep_hw.faces.device_options import device_options
    args = build_parser().parse_args(["run", "--backend", "serial:x", "--reply-timeout-ms", "50"])
    assert device_options(args, "serial:x") == {"reply_timeout_s": 0.05}


@pytest.mark.python_board_too
def test_real_time_board_over_the_pty() -> None:
    config = tolerant(default_config()).override(duration_s=1.5, controller="pbc")
    # a tracking test, not a watchdog or link test (those are below): a 500 ms watchdog, stall
    # bound and 200 ms reply timeout, so that a stall of this shared machine does not end it (a
    # fresh clone's CI once lost the link on three 10 ms timeouts in the sine test below)
    with emulator() as (_, port), open_backend(f"serial:{port}", watchdog_ms=500,
                                               reply_timeout_s=0.2) as arm:
        assert not arm.lockstep
        summary = run_experiment(config, arm).summary
    assert summary["stop_reason"] == "completed"
    assert 0.5 < summary["real_time_factor"] < 1.2               # paced by the wall clock
    assert worst_error_pct(summary) < 2.0                        # (pure sim: 0.36 %)


def pose_after(seconds: float, *extra: str) -> np.ndarray:
    """Joint angles [rad] a host reads from a real-time board that sat disabled for a while."""
    with emulator(*extra) as (_, port):
        time.sleep(seconds)
        with open_backend(f"serial:{port}") as arm:
            return arm.read().q


def test_disabled_board_holds_the_arm_on_its_brakes_unless_told_it_has_none() -> None:
    np.testing.assert_allclose(pose_after(1.5), np.zeros(5), atol=1e-4)   # still at home
    fallen = pose_after(1.5, "--no-brake")
    assert fallen[1] < -1.45                      # the unbraked shoulder lies on its stop


def test_a_run_started_seconds_after_the_board_completes(tmp_path: Path) -> None:
    """The two-terminal workflow: the board runs on its own, the host comes later. A workflow
    test, not a test of the real-time bounds (they have their own): the file rides out stalls
    (tolerant), with a 500 ms watchdog and a 200 ms reply timeout — a fresh clone's CI once
    ended it with exit 3 on a stall of this shared machine."""
    import tomli_w
    riding = tmp_path / "tolerant.toml"
    riding.write_text(tomli_w.dumps(tolerant(default_config()).doc))
    with emulator() as (_, port):
        time.sleep(2.0)
        out = subprocess.run([sys.executable, "-m", "autarep_hw.faces.cli", "run", "--backend",
                              f"serial:{port}", "--config", str(riding), "--duration", "1.2",
                              "--watchdog-ms", "500", "--reply-timeout-ms", "200",
                              "--out", str(tmp_path / "out")],
                             capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stdout + out.stderr
    assert json.loads((tmp_path / "out" / "summary.json").read_text())["stop_reason"] \
        == "completed"


@pytest.mark.lockstep
def test_garbage_on_the_line_then_a_normal_run() -> None:
    with emulator("--lockstep") as (child, port):
        rng = np.random.default_rng(5)
        with serial.Serial(port, 2_000_000, timeout=0.5) as raw:
            raw.write(rng.integers(0, 256, 20_000, dtype=np.uint8).tobytes())
            raw.flush()
            time.sleep(0.2)
        with open_backend(f"serial:{port}") as arm:
            summary = run_experiment(default_config().override(duration_s=1.2), arm).summary
        assert summary["stop_reason"] == "completed" and child.poll() is None
        assert summary["counters"]["device_rx_errors"] > 0       # the board saw the junk


def tolerant(config, collision_detection: bool = False):
    """The same experiment file riding out stalls up to 0.5 s and any number of late periods:
    for tests of something else than real-time bounds, so that this shared machine (a 69 ms stall
    was seen once; with a core busy, runs of late periods; its slow phases end a 1 kHz run as
    "overrun" now and then) does not end them as "overrun" (the bounds have their own tests),
    and without collision detection (a stall's d̂ spike is no collision: with a core busy a
    real-time sine run stopped on −21.5 N·m on the elbow; the collision stop has its own tests).
    Rebuilt from the file's document, so apply command-line overrides (controller, observer)
    after it. ``collision_detection``: keep the file's (the test of a rate's defaults)."""
    collision = {} if collision_detection else {"collision_threshold_nm": False}
    return from_dict({**config.doc, "safety": {**config.doc.get("safety", {}), **collision,
                                               "max_stall_s": 0.5,
                                               "max_consecutive_overruns": 1_000_000,
                                               "max_overrun_share": 1.0}}, config.source)


def test_emulator_killed_mid_run_is_link_lost_and_log_intact(tmp_path: Path) -> None:
    config = tolerant(default_config()).override(duration_s=10.0)
    with emulator() as (child, port), open_backend(f"serial:{port}", watchdog_ms=500) as arm:
        killed = {}

        def kill_later() -> None:
            time.sleep(1.0)
            killed["t"] = time.monotonic()
            child.kill()
        threading.Thread(target=kill_later, daemon=True).start()
        result = run_experiment(config, arm, out_dir=tmp_path)
        stopped = time.monotonic()
    assert result.summary["stop_reason"] == "link_lost", result.summary["message"]
    assert result.exit_code == 3
    assert stopped - killed["t"] < 0.5
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["stop_reason"] == "link_lost"
    lines = (tmp_path / "log.csv").read_text().splitlines()
    assert len(lines) == 1 + summary["cycles"] and 500 < summary["cycles"] < 1500
    assert all(len(line.split(",")) == len(lines[0].split(",")) for line in lines)


@pytest.mark.python_board_too                     # issue 39: both boards, at every rate
@pytest.mark.parametrize("rate_hz", [200, 500, 1000])
def test_a_board_that_falls_silent_is_link_lost_within_the_bound_at_every_rate(
        rate_hz: int) -> None:
    """The board alive but answering nothing any more (a hung MCU behind a live USB-serial
    adapter: the port stays open): link_lost, not overrun, within protocol.md's bound — no reply
    for 30 ms (LINK_TIMEOUT_S) — plus one reply timeout's rounding, at every rate (at 1 kHz the
    overrun rule used to fire first: the periods were late because the host waited for the
    missing replies). Real time, a moving reference (the default step and sines)."""
    config = tolerant(default_config()).override(duration_s=4.0, rate_hz=float(rate_hz))
    with emulator("--stop-after", "0.8") as (_, port), \
            open_backend(f"serial:{port}", rate_hz=float(rate_hz)) as arm:
        result = run_experiment(config, arm)
        timeout_ms = arm.reply_timeout_s * 1e3
    summary = result.summary
    assert summary["stop_reason"] == "link_lost", summary["message"]
    match = re.search(r"none for (\d+) ms", summary["message"])
    assert match is not None, summary["message"]
    silent_ms = int(match.group(1))
    # the misses in a row that make 30 ms, each a reply timeout and the period's own work:
    # stopped once 30 ms passed, and no more than a timeout, a period and 10 ms of this shared
    # machine after that (5 ms was too little: 40 ms against 38 at 1 kHz once, in a make test
    # whose reproduce fixture took 67 s instead of 38–47: the machine at about 60 % speed)
    assert 30 <= silent_ms <= 30 + timeout_ms + 1000 / rate_hz + 10, (silent_ms, timeout_ms)
    assert summary["cycles"] > 0.2 * rate_hz        # it ran before the board fell silent


@pytest.mark.lockstep
def test_cli_run_exits_3_when_the_board_dies(tmp_path: Path) -> None:
    # lockstep: the arm does not fall onto its stops while the CLI process starts (which takes
    # ~1 s); the board goes silent 3 s after its start, well inside the 60 s run
    with emulator("--lockstep", "--stop-after", "3.0") as (_, port):
        out = subprocess.run([sys.executable, "-m", "autarep_hw.faces.cli", "run", "--backend",
                              f"serial:{port}", "--duration", "60", "--out", str(tmp_path)],
                             capture_output=True, text=True, timeout=60)
    assert out.returncode == 3, out.stderr
    assert json.loads((tmp_path / "summary.json").read_text())["stop_reason"] == "link_lost"


def raw_transact(port: serial.Serial, message: p.Message) -> p.Message:
    decoder = p.Decoder()
    port.write(p.encode(message))
    deadline = time.monotonic() + 1.0
    while time.monotonic() < deadline:
        for reply in decoder.feed(port.read(max(1, port.in_waiting))):
            return reply
    raise AssertionError(f"no reply to {message}")


def test_board_watchdog_disables_when_the_host_stops_sending() -> None:
    with emulator() as (_, path), serial.Serial(path, 2_000_000, timeout=0.05) as port:
        assert raw_transact(port, p.SetWatchdog(50)) == p.Ack(p.SetWatchdog.TYPE, 0, 0)
        assert raw_transact(port, p.Enable()).result == p.ACK_OK
        for seq in range(1, 20):
            state = raw_transact(port, p.Command(seq, (0, 100, 0, 0, 0)))
            assert isinstance(state, p.State) and state.status & p.ENABLED
        time.sleep(0.2)                                          # the host goes quiet
        state = raw_transact(port, p.Command(20, (0, 100, 0, 0, 0)))
        assert isinstance(state, p.State)
        assert not state.status & p.ENABLED
        assert state.status & p.FAULT_LATCHED and state.status & p.WATCHDOG
        assert raw_transact(port, p.Enable()).result == p.ACK_REFUSED    # refused until cleared
        assert raw_transact(port, p.ClearFault()).result == p.ACK_OK
        assert raw_transact(port, p.Enable()).result == p.ACK_OK


@pytest.mark.lockstep
def test_latched_fault_refuses_enable_through_the_driver() -> None:
    with emulator("--lockstep", "--fault-after", "0.0") as (_, port):
        with open_backend(f"serial:{port}") as arm, pytest.raises(DeviceFaultError,
                                                                   match="a fault is latched"):
            arm.enable()
        with open_backend(f"serial:{port}", clear_faults=True) as arm:
            arm.enable()                       # the fault is cleared, the board enables
            assert arm.enabled


@pytest.mark.lockstep
def test_clear_faults_from_the_cli_and_a_fault_that_persists() -> None:
    def run(port: str, *extra: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run([sys.executable, "-m", "autarep_hw.faces.cli", "run", "--backend",
                               f"serial:{port}", "--duration", "0.3", *extra],
                              capture_output=True, text=True, timeout=60)

    with emulator("--lockstep", "--fault-after", "0.0") as (_, port):
        refused = run(port)
        assert refused.returncode == 3 and "--clear-faults" in refused.stdout
        assert run(port, "--clear-faults").returncode == 0
    with emulator("--lockstep", "--fault-after", "0.0", "--fault-persists") as (_, port), \
            pytest.raises(DeviceFaultError, match=r"persists after ClearFault \(driver_fault"):
        open_backend(f"serial:{port}", clear_faults=True)
    with emulator("--lockstep", "--reset-cause", "watchdog") as (_, port):   # protocol v5
        refused = run(port)
        assert refused.returncode == 3
        assert "the board reset itself (watchdog)" in refused.stdout, refused.stdout
        assert run(port, "--clear-faults").returncode == 0
    out = subprocess.run([sys.executable, "-m", "autarep_hw.faces.cli", "run", "--backend", "sim",
                          "--clear-faults"], capture_output=True, text=True, timeout=60)
    assert out.returncode == 2 and "--clear-faults needs --backend serial" in out.stderr


def test_a_board_that_disagrees_with_the_robot_file_is_refused(tmp_path: Path) -> None:
    """The board reports its counts per revolution and torque limits in Identity; a robot file
    that says otherwise (or a rate above the board's maximum) is a one-line error at open."""
    robot = tmp_path / "arm.toml"
    text = Path(load_robot("autarep").source).read_text()
    with emulator("--lockstep") as (_, port):
        robot.write_text(text.replace("torque_limit = 20.0", "torque_limit = 25.0", 1))
        with pytest.raises(ConfigError, match=r"joint 'shoulder': the bridge clips torque at "
                           r"20 N·m, the robot file's torque_limit is 25 N·m"):
            open_backend(f"serial:{port}", robot=str(robot))
        robot.write_text(text.replace("encoder_counts_per_rev = 307200",
                                      "encoder_counts_per_rev = 4096", 1))
        with pytest.raises(ConfigError, match=r"joint 'waist': the bridge counts 307200 per "
                           r"revolution, the robot file 4096"):
            open_backend(f"serial:{port}", robot=str(robot))
        with pytest.raises(ConfigError, match=r"rate_hz 6000 needs 6000 exchanges a second, "
                           r"above the bridge's maximum of 5000 Hz"):
            open_backend(f"serial:{port}", rate_hz=6000.0)
    # a board on a UART: 1612 exchanges a second; a Poll and a Command a period count two
    with emulator() as (_, port):
        with pytest.raises(ConfigError, match=r"rate_hz 1000 \(a Poll and a Command each "
                           r"period\) needs 2000 exchanges a second, above the bridge's maximum "
                           r"of 1612 Hz"):
            open_backend(f"serial:{port}", sample_on_read=True)
        with open_backend(f"serial:{port}", rate_hz=800.0) as arm:
            assert not arm.sample_on_read          # 1600 would fit the board, not the wire


def test_version_mismatch_is_a_clear_error() -> None:
    with emulator("--protocol-version", "1") as (_, port):
        with pytest.raises(ConfigError,
                           match=f"protocol v1, this host speaks v{p.PROTOCOL_VERSION}"):
            open_backend(f"serial:{port}")
        out = subprocess.run([sys.executable, "-m", "autarep_hw.faces.cli", "run", "--backend",
                              f"serial:{port}", "--duration", "1"], capture_output=True,
                             text=True, timeout=60)
    assert out.returncode == 2 and "protocol v1" in out.stderr
    assert len(out.stderr.strip().splitlines()) == 1


@pytest.mark.lockstep
def test_one_percent_corrupted_frames_run_completes_and_errors_are_counted() -> None:
    with emulator("--lockstep", "--corrupt-rate", "0.01") as (_, port), \
            open_backend(f"serial:{port}") as arm:
        summary = run_experiment(default_config().override(duration_s=3.0), arm).summary
    counters = summary["counters"]
    assert summary["stop_reason"] == "completed"
    corrupted = counters["crc_errors"] + counters["framing_errors"]
    assert 5 <= corrupted <= 100
    # every missed reply is explained: a corrupted frame, or (a loaded machine) a reply later
    # than the timeout, which then arrives as a stale one (seen with 10 ms: 31 = 14 + 15 + 2)
    assert corrupted <= counters["timeouts"] <= corrupted + counters["stale_replies"] + 1
    assert worst_error_pct(summary) < 0.5


def test_missing_port_is_exit_2() -> None:
    out = subprocess.run([sys.executable, "-m", "autarep_hw.faces.cli", "run", "--backend",
                          "serial:/dev/ttyDOESNOTEXIST", "--duration", "1"],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 2
    assert "serial:/dev/ttyDOESNOTEXIST" in out.stderr and "cannot open port" in out.stderr


def test_cli_emulate_one_command_hil_demo(tmp_path: Path) -> None:
    """The one-command demo. A workflow test, not a test of the real-time bounds (they have
    their own): a 200 ms watchdog and reply timeout (under the full suite this machine once
    stalled the host past the default 30 ms and the board rightly tripped) and the file riding
    out stalls (tolerant: beside the suite's other worker, in a slow phase, the C board's
    sanitizer build once ended it as ten late periods in a row)."""
    import tomli_w
    riding = tmp_path / "tolerant.toml"
    riding.write_text(tomli_w.dumps(tolerant(default_config()).doc))
    out = subprocess.run([sys.executable, "-m", "autarep_hw.faces.cli", "run", "--backend",
                          "serial", "--emulate", *hil.board_args(), "--watchdog-ms", "200",
                          "--reply-timeout-ms", "200", "--config", str(riding),
                          "--duration", "1.5", "--controller", "pbc", "--out",
                          str(tmp_path / "run")],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stdout + out.stderr
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["backend"].startswith("serial:/dev/pts/")
    assert summary["stop_reason"] == "completed"


@pytest.mark.lockstep
def test_emulator_over_tcp_for_pyserial_socket_urls() -> None:
    child = subprocess.Popen(hil.emulate_command("--url", "socket://127.0.0.1:0", "--lockstep"),
                             stdout=subprocess.PIPE, text=True, env=hil.child_env())
    try:
        assert child.stdout is not None
        line = child.stdout.readline().strip()
        assert line.startswith("LISTEN socket://127.0.0.1:")
        url = line.split()[1]
        with open_backend(f"serial:{url}") as arm:
            summary = run_experiment(default_config().override(duration_s=1.2), arm).summary
        assert summary["stop_reason"] == "completed" and summary["backend"] == f"serial:{url}"
    finally:
        child.kill()
        child.wait()


@pytest.mark.lockstep
def test_dropped_and_delayed_replies_are_counted_not_fatal() -> None:
    # a reply dropped in lock-step waits out the timeout: 50 ms, not the lock-step default's
    # 100 ms (≈ 40 drops: 2 s of waiting instead of 4)
    with emulator("--lockstep", "--drop-rate", "0.02") as (_, port), \
            open_backend(f"serial:{port}", reply_timeout_s=0.05) as arm:
        summary = run_experiment(default_config().override(duration_s=2.0), arm).summary
    assert summary["stop_reason"] == "completed"
    assert 10 <= summary["counters"]["timeouts"] <= 120       # ≈ 2 % of 2000 Commands
    # a reply 3 ms late is waited for, not counted: with a reply timeout far beyond what a
    # loaded machine adds to the 3 ms (a 10 ms timeout made this depend on the scheduler)
    with emulator("--lockstep", "--delay-ms", "3") as (_, port), \
            open_backend(f"serial:{port}", reply_timeout_s=1.0) as arm:
        arm.enable()
        start = time.perf_counter()
        for _ in range(20):
            arm.write(np.zeros(5))
        per_cycle = (time.perf_counter() - start) / 20
        assert per_cycle >= 0.003 and arm.counters()["timeouts"] == 0


@pytest.mark.lockstep
def test_the_link_is_lost_on_exactly_the_third_missing_reply() -> None:
    """A board that stops answering (SIGSTOP: it cannot reply at all, whatever the scheduler
    does): two misses are counted and the previous state kept, the third is LinkLostError."""
    with emulator("--lockstep") as (child, port), \
            open_backend(f"serial:{port}", reply_timeout_s=0.02) as arm:
        arm.enable()
        arm.write(np.zeros(5))
        before = arm.read()
        child.send_signal(signal.SIGSTOP)
        try:
            for missed in (1, 2):
                arm.write(np.zeros(5))
                assert arm.counters()["timeouts"] == missed and arm.read().t == before.t
            with pytest.raises(LinkLostError, match="3 consecutive replies missing"):
                arm.write(np.zeros(5))
        finally:
            child.send_signal(signal.SIGCONT)


def test_a_port_without_a_board_is_exit_2() -> None:
    # pyserial's loop:// echoes our own frames: a port that exists, with no board behind it
    out = subprocess.run([sys.executable, "-m", "autarep_hw.faces.cli", "run", "--backend",
                          "serial:loop://", "--duration", "1"], capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 2 and "no servo bridge answers" in out.stderr
    assert len(out.stderr.strip().splitlines()) == 1


SINE = Path(__file__).parents[1] / "autarep_hw" / "examples" / "sine_realtime.toml"


def error_pct(log: np.ndarray, names: tuple[str, ...], amplitude: float) -> np.ndarray:
    """Worst joint's |q_d − q| / amplitude × 100 per row of a log.csv read with names."""
    joints = [n[2:] for n in names if n.startswith("q_") and not n.startswith("q_d_")]
    return np.max([np.abs(log[f"q_d_{j}"] - log[f"q_{j}"]) for j in joints], axis=0) \
        / amplitude * 100


@pytest.mark.parametrize(("controller", "rate_hz"), [("smc", 1000.0), ("pbc", 500.0),
                                                     ("smc", 500.0)])
def test_real_time_sine_over_the_pty_tracks_like_the_simulation(controller, rate_hz) -> None:
    """A moving reference over the real-time board: the loop's clock is the board's, so the
    reference never lags the arm. Target 2x the simulation + 0.1 % (met in `autarep bench`,
    docs/benchmarks.md); asserted with room for a loaded CI machine (the bug this guards against
    gave 3–8 %). Scored away from this machine's stalls (``away_from_stalls``): under the full
    suite one run had 8.3 % against 0.2 % simulated, the arm running on under a held torque;
    in a run without a stall that is every row from 1 s, as worst_error_pct scores it."""
    config = tolerant(load_config(SINE)).override(controller=controller, rate_hz=rate_hz,
                                                  duration_s=3.0)
    pure = worst_error_pct(run_experiment(config).summary)
    with emulator(config=SINE) as (_, port), \
            open_backend(f"serial:{port}", rate_hz=rate_hz, watchdog_ms=500,
                         reply_timeout_s=0.2) as arm:                    # as above
        assert not arm.lockstep
        result = run_experiment(config, arm)
    assert_tracks_like_the_simulation(result, pure, amplitude_rad=0.3)
    hil = result.summary
    assert hil["cycles"] + hil["skipped_periods"] == round(3.0 * rate_hz)


MOVING = SINE.parent / "moving_sines.toml"


@pytest.mark.parametrize("controller", ["smc", "pbc"])
def test_at_200_hz_the_rates_defaults_track_over_the_pty_with_collision_detection_on(
        controller) -> None:
    """Issue 40: at 200 Hz the 1 kHz gains chattered and stopped healthy runs as collisions
    (over the pty too: "shoulder: disturbance estimate +18.11 N·m beyond 18"); the rate's own
    defaults (docs/rates.md) keep the supervisor as shipped, collision bound included. A sine
    on every joint in real time on the C board, scored as the other real-time runs."""
    config = tolerant(load_config(MOVING), collision_detection=True).override(
        controller=controller, rate_hz=200.0, duration_s=3.0)
    assert config.safety.collision_threshold is not None
    pure = worst_error_pct(run_experiment(config).summary)
    with emulator(config=MOVING) as (_, port), \
            open_backend(f"serial:{port}", rate_hz=200.0, watchdog_ms=500,
                         reply_timeout_s=0.2) as arm:
        result = run_experiment(config, arm)
    assert_tracks_like_the_simulation(result, pure, amplitude_rad=0.2)


def test_two_busy_cores_beside_the_loop_and_it_still_tracks_in_real_time() -> None:
    """Two CPU-bound processes (``yes``) beside a 1 kHz SMC run over the real-time emulator, on
    this 2-core machine: where SCHED_FIFO is permitted (root here) the loop and the board run
    under it (autarep_hw.scheduling), keep time and track within the bench's real-time bound,
    2 × the simulated error + 0.1 % (in the normal class the same runs skipped 10–19 % of their
    periods and tracked at 0.32–1.07 % against 0.47). Without the privilege the summary says
    what it needs, and a run never ends with a stop that blames the arm."""
    from autarep_hw.faces.bench.lost_frames import HOST_STOPS, cpu_hogs, figures
    from autarep_hw.scheduling import DEFAULT_PRIORITY
    config = load_config(SINE).override(duration_s=2.5)
    bound = 2 * worst_error_pct(run_experiment(config).summary) + 0.1
    with cpu_hogs(2), emulator(config=SINE) as (_, port), \
            open_backend(f"serial:{port}", rate_hz=config.rate_hz) as arm:
        result = run_experiment(config, arm)
    summary = result.summary
    if hil.fifo_permitted(DEFAULT_PRIORITY):
        assert summary["scheduling"] == f"SCHED_FIFO {DEFAULT_PRIORITY}"
        assert summary["stop_reason"] == "completed", summary["message"]
        assert figures(result, config)["max_error_pct"] <= bound, (summary["skipped_periods"],
                                                                   bound)
    else:
        assert summary["scheduling"].startswith("the normal class: SCHED_FIFO")
        assert summary["stop_reason"] in HOST_STOPS, summary["message"]


def test_host_stopped_twice_for_12_ms_recovers_and_counts_the_stalls(tmp_path: Path) -> None:
    """SIGSTOP/SIGCONT of the host process mid-run, twice: the board's arm runs on under the
    held torque; the loop skips the lost periods, keeps the reference on the clock, and tracks
    as well as before within 0.3 s."""
    config = load_config(SINE)
    pure = worst_error_pct(run_experiment(config).summary)
    # the file riding out stalls (tolerant): under the full suite a 12 ms SIGSTOP once became
    # an 86.6 ms stall of this loaded machine, past the default max_stall_s of 50 ms
    import tomli_w
    riding = tmp_path / "sine_tolerant.toml"
    riding.write_text(tomli_w.dumps(tolerant(config).doc))
    with emulator(config=SINE) as (_, port):
        # a 200 ms watchdog and reply timeout: the 12 ms stops plus this shared machine's own
        # stalls must not reach the board's watchdog (30 ms by default), which would end the
        # run as a fault, nor three 10 ms reply timeouts in a row (link_lost)
        host = subprocess.Popen([sys.executable, "-m", "autarep_hw.faces.cli", "run", "--backend",
                                 f"serial:{port}", "--config", str(riding), "--out",
                                 str(tmp_path), "--watchdog-ms", "200", "--reply-timeout-ms",
                                 "200"], stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True)
        log_path = tmp_path / "log.csv"

        def rows() -> int:
            return len(log_path.read_text().splitlines()) if log_path.exists() else 0
        for start_row in (1200, 2400):          # at ≈ 1.2 s and ≈ 2.4 s of the 4 s run
            deadline = time.monotonic() + 30
            while rows() < start_row and time.monotonic() < deadline:
                time.sleep(0.005)
            host.send_signal(signal.SIGSTOP)
            time.sleep(0.012)
            host.send_signal(signal.SIGCONT)
        out, err = host.communicate(timeout=60)
    assert host.returncode == 0, out + err
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["stop_reason"] == "completed"
    assert summary["overruns"] >= 2 and summary["skipped_periods"] >= 2 * 10
    log = np.genfromtxt(log_path, delimiter=",", names=True)
    names = log.dtype.names
    assert names is not None
    gaps = np.flatnonzero(np.diff(log["t"]) >= 0.010)       # the board's clock ran on
    stalls = log["t"][gaps + 1]
    assert len(stalls) >= 2
    err = error_pct(log, names, 0.3)
    bound = 5 * pure + 0.5
    checked = 0
    t = log["t"]
    for t_stall in stalls:
        # each stall's recovery, scored from 0.3 s after it on, away from the 0.3 s after any
        # other stall (the machine's own: a failed run here had three more of 11–16 ms
        # within 0.5 s of the second SIGSTOP, and the error they caused counted against it),
        # and from 1 s on, where the simulation's error is scored (a CI run stalled at 0.08 s
        # and its window met the start-up transient: 1.67 % at 0.38 s, falling to 0.02 %)
        others = stalls[stalls != t_stall]
        near_another = np.any((t[:, None] >= others) & (t[:, None] < others + 0.3), axis=1)
        after = (t >= t_stall + 0.3) & (t < t_stall + 0.8) & ~near_another & (t >= 1.0)
        if not after.any():         # a stall of this machine in the run's first or last 0.3 s
            continue
        assert err[after].max() <= bound, (t_stall, err[after].max(), pure)
        checked += 1
    assert checked >= 2                     # the two SIGSTOPs, at ≈ 1.2 s and ≈ 2.4 s


def run_over_the_bridge(config, *extra: str, emulator_config: Path | None = None,
                        watchdog_ms: int = 30, reply_timeout_s: float | None = None) -> dict:
    with emulator(*extra, config=emulator_config) as (_, port), \
            open_backend(f"serial:{port}", rate_hz=config.rate_hz, watchdog_ms=watchdog_ms,
                         reply_timeout_s=reply_timeout_s) as arm:
        return run_experiment(config, arm).summary


@pytest.mark.parametrize(("safety", "impact", "reason"), [
    ({"velocity_limit_rad_s": 3.0}, None, "velocity_limit"),
    ({}, {"joint": "elbow", "amplitude_nm": 12.0, "duration_s": 0.1}, "collision"),
    ({"tracking_error_limit_rad": 0.6, "collision_threshold_nm": False,
      "velocity_limit_rad_s": 100.0},
     {"joint": "shoulder", "amplitude_nm": -60.0, "duration_s": 0.5}, "tracking_error"),
    ({"collision_threshold_nm": False, "tracking_error_limit_rad": 3.0,
      "velocity_limit_rad_s": 100.0},
     {"joint": "waist", "amplitude_nm": 20.0, "duration_s": 0.5}, "joint_limit"),
])
@pytest.mark.lockstep
def test_each_limit_trips_over_the_bridge(tmp_path: Path, safety, impact, reason) -> None:
    """The same limits as on the simulated arm (tests/test_safety.py), the disturbance in
    the emulated board's arm, the supervisor in the host; the stop action runs over the link."""
    import tomllib
    doc = tomllib.loads(Path(default_config().source).read_text())
    doc["loop"]["duration_s"] = 2.0
    if impact is not None:
        doc["disturbance"].append({"type": "impact", "start_s": 1.5, **impact})
    path = tmp_path / "exp.toml"
    path.write_text(toml_text(doc, safety))
    summary = run_over_the_bridge(load_config(path), "--lockstep", emulator_config=path)
    assert summary["stop_reason"] == reason, summary["message"]
    assert summary["stop_action"] in ("hold", "yield") and summary["stop_travel_rad"]


def toml_text(doc: dict, safety: dict) -> str:
    """The experiment document as TOML (the few shapes these tests use)."""
    def value(v) -> str:
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, str):
            return json.dumps(v)
        if isinstance(v, list):
            return "[" + ", ".join(value(x) for x in v) + "]"
        return repr(v)
    lines = []
    for table, body in {**doc, "safety": safety}.items():
        if table == "disturbance":
            continue
        lines.append(f"[{table}]")
        lines += [f"{k} = {value(v)}" for k, v in body.items()]
    for entry in doc.get("disturbance", []):
        lines.append("[[disturbance]]")
        lines += [f"{k} = {value(v)}" for k, v in entry.items()]
    return "\n".join(lines) + "\n"


@pytest.mark.parametrize(("extra", "reason", "stopped_by_s"), [
    (["--glitch-at", "1.0", "--glitch-joint", "wrist_roll"], "velocity_limit", 1.0),
    (["--glitch-at", "1.0", "--glitch-joint", "shoulder"], "velocity_limit", 1.0),
    (["--freeze-encoder-at", "1.0"], "collision", 2.5),
    (["--fault-after", "1.0"], "device_fault", 1.1),
])
@pytest.mark.lockstep
def test_injected_board_faults_stop_the_run_before_the_torque_follows(extra, reason,
                                                                      stopped_by_s) -> None:
    """An encoder glitch of 1000 counts for one State (51 mrad on the wrist roll, 10 mrad on the
    shoulder: in 1 ms both beyond the velocity limit, 1.5 × the drives' no-load speeds; with a
    20 rad/s limit the shoulder's was caught by the observer's estimate jumping past the
    collision threshold), a frozen encoder (the torque the arm gets no longer moves it as
    measured: the estimate grows until it is a collision, measured 0.88 s on the DC-servo arm,
    0.31 s on the ideal drive), a board fault mid-run: each stops the run, and no torque
    computed from a glitched sample is ever written."""
    config = default_config().override(duration_s=3.0)
    with emulator("--lockstep", *extra) as (_, port), \
            open_backend(f"serial:{port}") as arm:
        result = run_experiment(config, arm)
    summary, t = result.summary, result.log.column("t")
    assert summary["stop_reason"] == reason, summary["message"]
    assert t[-1] < stopped_by_s
    if "--glitch-at" in extra:
        assert t[-1] < 1.0                  # the last period written is the one before
        tau = np.abs(result.log.column("tau"))
        assert tau[-1].max() <= tau[-200:-1].max(axis=0).max()
    if reason == "device_fault":
        assert summary["stop_action"] == "disable"


def test_delay_spikes_are_counted_and_too_many_are_an_overrun_stop() -> None:
    """15 ms late replies on the real-time board: now and then the run rides them out (each is
    one timeout and one overrun, counted); every 20 ms they are more than max_overrun_share of
    the periods (here 0.05: one period in nine is late), the stop "overrun". Collision detection
    is off in both: a link this degraded
    misleads the observers (measured: every 20 ms, "collision" on the waist at −10.8 N·m; with a
    loaded machine's own stalls on top, now and then also at one spike in 0.4 s), and it would
    stop the run first (docs/safety.md)."""
    config = from_dict({**default_config().override(duration_s=2.0).doc,
                        "safety": {"collision_threshold_nm": False, "max_overrun_share": 0.05}})
    # a 500 ms watchdog: a spike, a timeout and a loaded machine's stall must not add up to the
    # default 30 ms (the watchdog has its own tests)
    rare = run_over_the_bridge(tolerant(config), "--delay-spike-ms", "15",
                               "--delay-spike-every", "0.4", watchdog_ms=500)
    assert rare["stop_reason"] == "completed", rare["message"]
    assert rare["overruns"] >= 3 and rare["counters"]["timeouts"] >= 3
    # a 100 ms reply timeout: every spike is a late period, not a miss — under the full suite
    # three misses in a row (a spike, a timeout, a stall of the loaded machine) once ended the
    # run as link_lost before the overrun share did (the link's bound has its own tests)
    often = run_over_the_bridge(config, "--delay-spike-ms", "15", "--delay-spike-every", "0.02",
                                watchdog_ms=500, reply_timeout_s=0.1)
    assert often["stop_reason"] == "overrun", often["message"]
    assert "of the last" in often["message"] or "in a row" in often["message"]


@pytest.mark.lockstep
def test_a_latched_stop_survives_the_process_until_reset(tmp_path: Path) -> None:
    """On a real backend the CLI keeps the latch on disk: after a collision the next run is
    refused without touching the arm, `autarep reset` clears it, and the run after that plans
    its reference from the pose the stop left (not from zero, not from a stale set-point)."""
    import tomllib
    doc = tomllib.loads(Path(default_config().source).read_text())
    doc["disturbance"].append({"type": "impact", "joint": "elbow", "amplitude_nm": 12.0,
                               "start_s": 1.5, "duration_s": 0.1})
    path = tmp_path / "exp.toml"
    path.write_text(toml_text(doc, {}))

    def cli(*args: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run([sys.executable, "-m", "autarep_hw.faces.cli", *args],
                              capture_output=True, text=True, timeout=60)
    with emulator("--lockstep", config=path) as (_, port):
        url = f"serial:{port}"
        first = cli("run", "--backend", url, "--config", str(path), "--duration", "2")
        assert first.returncode == 3 and "latched:" in first.stdout, first.stdout
        refused = cli("run", "--backend", url, "--config", str(path), "--duration", "1")
        assert refused.returncode == 3 and "a stop is latched" in refused.stderr
        assert "(collision:" in refused.stderr and "autarep reset --backend" in refused.stderr
        reset = cli("reset", "--backend", url)
        assert reset.returncode == 0 and "cleared" in reset.stdout
        assert "nothing latched" in cli("reset", "--backend", url).stdout
        again = cli("run", "--backend", url, "--config", str(path), "--duration", "1",
                    "--out", str(tmp_path / "again"))
        assert again.returncode == 0, again.stdout + again.stderr
    log = np.genfromtxt(tmp_path / "again" / "log.csv", delimiter=",", names=True)
    assert abs(log["q_elbow"][0]) > 0.1                        # where the stop left it
    assert log["q_d_elbow"][0] == pytest.approx(log["q_elbow"][0] + 0.5, abs=2e-3)


@pytest.mark.lockstep
def test_a_latched_stop_belongs_to_the_board_not_to_the_port(tmp_path: Path) -> None:
    """Protocol v4's board UID keys the latch (docs/safety.md): on one socket URL, board A's
    collision latches A; A refuses again (also restarted: the same UID), board B on the same
    URL runs; a board without a UID falls back to the URL and the message says so."""
    import socket
    import tomllib
    doc = tomllib.loads(Path(default_config().source).read_text())
    doc["disturbance"].append({"type": "impact", "joint": "elbow", "amplitude_nm": 12.0,
                               "start_s": 0.4, "duration_s": 0.1})
    path = tmp_path / "exp.toml"
    path.write_text(toml_text(doc, {}))
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        tcp = probe.getsockname()[1]
    url = f"serial:socket://127.0.0.1:{tcp}"
    a, b, none = "aa" * 12, "bb" * 12, "00" * 12

    def cli(*args: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run([sys.executable, "-m", "autarep_hw.faces.cli", *args],
                              capture_output=True, text=True, timeout=60)

    def run_on(uid: str, duration: str = "0.8") -> subprocess.CompletedProcess[str]:
        board = subprocess.Popen(hil.emulate_command("--url", f"socket://127.0.0.1:{tcp}",
                                                     "--lockstep", "--uid", uid,
                                                     "--config", str(path)),
                                 stdout=subprocess.PIPE, text=True, env=hil.child_env())
        try:
            assert board.stdout is not None and board.stdout.readline().startswith("LISTEN")
            return cli("run", "--backend", url, "--config", str(path), "--duration", duration)
        finally:
            board.kill()
            board.wait(timeout=5)

    first = run_on(a)
    assert first.returncode == 3 and f"latched: arm bridge-{a}" in first.stdout, first.stdout
    again = run_on(a)                                   # the same board, a new process
    assert again.returncode == 3 and f"arm bridge-{a}" in again.stderr, again.stderr
    assert "a stop is latched" in again.stderr and "(collision:" in again.stderr
    other = run_on(b, "0.35")               # another board on the same port (before the impact)
    assert other.returncode == 0, other.stdout + other.stderr
    anonymous = run_on(none)
    assert anonymous.returncode == 3 and "reports no unique ID" in anonymous.stdout
    assert "reports no unique ID" in run_on(none, "0.5").stderr


@pytest.mark.lockstep
def test_the_gripper_and_the_drives_torque_over_the_pty(tmp_path: Path) -> None:
    """Protocol v3 end to end: a 25 mm object grasped with 8 N (SetGripperForce) is reported
    in JointState within 10 % of it; the roll driven at full torque by the DC-servo drive nears
    its no-load speed, and the State's torque (from the motor current) falls with the speed,
    below the set-point, as the DO must be told."""
    config = tmp_path / "grip.toml"
    config.write_text('[plant]\ndrive = "dc_servo"\ngripper_object_width_m = 0.025\n'
                      "q0 = [0.0, 0.0, 0.0, 0.0, -2.5]\n")
    with emulator("--lockstep", config=config) as (_, port), \
            open_backend(f"serial:{port}") as arm:
        arm.enable()
        assert arm.read().gripper_opening_m == pytest.approx(0.06, abs=1e-4)
        arm.set_gripper(0.0, force_n=8.0)
        robot = load_robot("autarep")
        tau = np.zeros(5)
        for _ in range(300):
            tau = robot.gravity(arm.read().q)
            tau[4] = 1.0                                         # the roll's torque limit
            arm.write(tau)
        fast = arm.read()
        for _ in range(1700):
            arm.write(robot.gravity(arm.read().q))
        held = arm.read()
    # after 0.3 s at full torque the roll runs at well over half its no-load speed, where
    # the drive gives 1 − speed/no-load speed of the 1 N·m asked (η and friction keep it below)
    no_load = 942.0 / 60
    assert fast.tau_applied is not None and fast.qd[4] > 0.5 * no_load
    assert fast.tau_applied[4] == pytest.approx(1.0 - fast.qd[4] / no_load, abs=0.02)
    assert fast.tau_applied[4] < 0.5 * tau[4]
    assert held.gripper_opening_m == pytest.approx(0.025 - 8.0 / 3000, abs=0.5e-3)
    assert held.gripper_force_n == pytest.approx(8.0, rel=0.1)


@pytest.mark.lockstep
def test_a_board_without_current_sensing_is_not_taken_for_a_measurement() -> None:
    """Protocol v4's TORQUE_MEASURED bit: a board that echoes its set-points says so, and the
    driver limits the echo to the drive's speed envelope before the observers see it — the roll
    at full torque near its no-load speed gets what the DC servo can give there, not the 1 N·m
    the echo says (fed as a measurement, that gap stopped an independent board's run as a
    collision)."""
    config = default_config()
    with emulator("--lockstep", "--no-current-sense") as (_, port), \
            open_backend(f"serial:{port}") as arm:
        assert not arm.torque_measured
        arm.enable()
        tau = np.zeros(5)
        for _ in range(300):
            tau = config.robot.gravity(arm.read().q)
            tau[4] = 1.0
            arm.write(tau)
        fast = arm.read()
    no_load = 942.0 / 60
    assert fast.tau_applied is not None and fast.qd[4] > 0.5 * no_load
    assert fast.tau_applied[4] == pytest.approx(1.0 - fast.qd[4] / no_load, abs=1e-6)


@pytest.mark.lockstep
@pytest.mark.parametrize("controller", ["smc", "pbc"])
def test_one_lost_frame_in_a_hundred_is_a_longer_interval_not_a_disturbance(
        controller: str) -> None:
    """Issue 23's targets where time cannot blur them: the lock-step emulator, a moving
    reference (examples/sine_realtime.toml), 1 % of the frames lost host → board, then 1 %
    board → host (the board's seeded draws: the same frames each run). Each run completes with
    collision detection on, tracks within 1.2× the lossless run, and d̂'s largest jump across
    a gap is at most 1.5× the 99.9th percentile of its jumps elsewhere (measured: error ratios
    0.99–1.00, jump ratios 0.61–0.87; before the observer took the interval from the board's
    clock, a 10 ms reply timeout swung d̂ by 3–11 N·m and ended such runs as collisions)."""
    from autarep_hw.faces.bench.lost_frames import (
        ERROR_RATIO_TARGET,
        JUMP_RATIO_TARGET,
        figures,
        run_over_emulator,
        scenario,
    )
    config = scenario("sine_realtime", controller, 2.0)     # 1 % of 2000 frames: ≈ 20 lost
    # a reply lost in lock-step waits out the timeout: 20 ms, not the lock-step default
    clean = figures(run_over_emulator(config, ["--lockstep"], reply_timeout_s=0.02), config)
    assert clean["stop_reason"] == "completed", clean["message"]
    for flag in ("--drop-rate", "--drop-reply-rate"):
        seen = figures(run_over_emulator(config, ["--lockstep", flag, "0.01"],
                                         reply_timeout_s=0.02), config)
        assert seen["stop_reason"] == "completed", (flag, seen["message"])
        assert seen["timeouts"] >= 10 and seen["gaps"] >= 10, (flag, seen)
        assert seen["max_error_pct"] <= ERROR_RATIO_TARGET * clean["max_error_pct"], \
            (flag, seen, clean)
        assert seen["jump_ratio"] <= JUMP_RATIO_TARGET, (flag, seen)


@pytest.mark.parametrize("direction", ["--drop-rate", "--drop-reply-rate"])
def test_lost_frames_over_the_real_time_emulator_end_no_run(direction: str) -> None:
    """The same losses in real time: the run completes, every loss counted as a timeout and
    seen as a gap. Late periods are ridden out and collision detection is off: on this shared
    machine a slow phase ends a 1 kHz run as "overrun" (the host's own stop) or spikes d̂ at a
    stall whether frames are lost or not; how well real-time runs track across losses is the
    bench's figure (``autarep bench``, "lost frames"), over several runs."""
    from autarep_hw.faces.bench.lost_frames import figures, run_over_emulator, scenario
    config = tolerant(scenario("sine_realtime", "smc", 3.0))
    seen = figures(run_over_emulator(config, [direction, "0.01"]), config)
    assert seen["stop_reason"] == "completed", seen["message"]
    assert seen["timeouts"] >= 10 and seen["gaps"] >= 10, seen


def test_the_boards_clock_wrapping_mid_run_changes_nothing(tmp_path: Path) -> None:
    """time_us wraps at 2³² µs (71.6 min after power-up, §6). A board whose clock wraps 0.5 s
    into the run: in lock-step the log is the one without a wrap, bit for bit; in real time
    the run completes (the watchdog and the gripper's spans compare times across the wrap)."""
    config = default_config().override(duration_s=1.0)
    near_wrap = str(2**32 - 500_000)
    logs = []
    for start in ("0", near_wrap):
        with emulator("--lockstep", "--clock-start-us", start) as (_, port), \
                open_backend(f"serial:{port}") as arm:
            run_experiment(config, arm, out_dir=tmp_path / start)
        logs.append((tmp_path / start / "log.csv").read_text())
    assert logs[0] == logs[1]
    # riding out this machine's stalls (tolerant): the subject is the wrap, not the overrun
    # rule (a loaded run once stopped on ten late periods in a row)
    with emulator("--clock-start-us", str(2**32 - 400_000)) as (_, port), \
            open_backend(f"serial:{port}", watchdog_ms=200, reply_timeout_s=0.2) as arm:
        summary = run_experiment(tolerant(config), arm).summary
    assert summary["stop_reason"] == "completed", summary["message"]
