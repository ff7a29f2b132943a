"""The STM32 target: both binaries build without a warning, and the ARM binary, run by QEMU
(netduinoplus2, STM32F405), speaks the protocol to the real host driver over a pty.

Needs Debian's gcc-arm-none-eabi, libnewlib-arm-none-eabi and qemu-system-arm (.ci/run installs
them). Without them these tests are skipped, saying which packages to install, or fail where
CI asks for them (tests/debian.py)."""

import subprocess
import time
from collections.abc import Iterator

import numpy as np
import pytest
import serial

from autarep_hw import open_backend
from autarep_hw.config import EXAMPLES, load_config
from autarep_hw.drivers import protocol as p
from autarep_hw.errors import ConfigError
from autarep_hw.experiment import run_experiment, worst_error_pct
from autarep_hw.faces.bench.lost_frames import run_over_emulator
from autarep_hw.sim_backend import qemu_board
from autarep_hw.sim_backend.c_board import FIRMWARE_DIR, build_firmware
from autarep_hw.sim_backend.emulate_cli import start_on_pty
from tests import debian
from tests.test_bridge_board import spec_exchanges
from tests.test_hil import tolerant


@pytest.fixture(autouse=True)
def arm_tools() -> None:
    debian.require(qemu_board.missing_tools(), "the STM32/QEMU firmware tests")


@pytest.fixture
def qemu_port() -> Iterator[str]:
    child, port = start_on_pty(None, ["--board", "qemu"])
    try:
        yield port
    finally:
        child.kill()
        child.wait(timeout=5)


def test_the_stm32_and_qemu_binaries_build_without_a_warning_and_fit() -> None:
    for target in ("stm32", "qemu"):
        build_firmware(target)
    elf = FIRMWARE_DIR / "build" / "stm32" / "bridge.elf"
    assert (FIRMWARE_DIR / "build" / "stm32" / "bridge.bin").stat().st_size > 1000
    text, data, bss = (int(v) for v in subprocess.run(
        ["arm-none-eabi-size", str(elf)], capture_output=True, text=True,
        check=True).stdout.splitlines()[1].split()[:3])
    assert text + data < 512 * 1024 and data + bss < 128 * 1024     # the F446RE's flash, RAM


class Link:
    """Raw frames to the board over pyserial."""

    def __init__(self, port: str) -> None:
        self.port = serial.Serial(port, timeout=0.5)
        self.decoder = p.Decoder()
        self.port.write(b"\x00")

    def ask(self, request: p.Message | bytes) -> p.Message:
        self.port.write(request if isinstance(request, bytes) else p.encode(request))
        return self.reply()

    def reply(self) -> p.Message:
        deadline = time.monotonic() + 2.0
        while time.monotonic() < deadline:
            for message in self.decoder.feed(self.port.read(self.port.in_waiting or 1)):
                assert isinstance(message, p.Message)
                return message
        raise AssertionError("no reply from the ARM binary")


def test_the_arm_binary_answers_the_spec_and_trips_its_watchdog(qemu_port: str) -> None:
    link = Link(qemu_port)
    identity = link.ask(p.Hello(p.PROTOCOL_VERSION))
    assert isinstance(identity, p.Identity) and identity.version == p.PROTOCOL_VERSION
    assert identity.firmware == 0x01000000 and identity.uid == bytes(12)       # QEMU: no UID
    assert identity.counts_per_rev == (307200, 614400, 409600, 204800, 122880)
    assert identity.capabilities & p.CAP_TORQUE_MEASURED   # the plant link's currents
    assert identity.max_rate_hz == qemu_board.MAX_RATE_HZ   # what QEMU's USART carries
    for request, reply in spec_exchanges():
        link.port.write(request)
        assert link.port.read(len(reply)) == reply
    assert link.ask(p.SetWatchdog(20)) == p.Ack(p.SetWatchdog.TYPE, p.ACK_OK, 0)
    assert link.ask(p.Enable()).result == p.ACK_OK
    state = link.ask(p.Command(5, (100, 0, 0, 0, 25000)))
    assert isinstance(state, p.State) and state.seq == 5 and state.status & p.ENABLED
    assert state.status & p.TORQUE_CLIPPED                        # 25 N·m on a 1 N·m joint
    time.sleep(0.1)                                               # the host goes quiet
    tripped = link.ask(p.Poll())
    assert isinstance(tripped, p.State) and tripped.time_us > state.time_us + 80_000
    assert tripped.status & (p.WATCHDOG | p.FAULT_LATCHED) == p.WATCHDOG | p.FAULT_LATCHED
    assert link.ask(p.Enable()).result == p.ACK_REFUSED
    assert link.ask(p.ClearFault()).result == p.ACK_OK
    assert link.ask(p.Ping(0xDEADBEEF)) == p.Pong(0xDEADBEEF)
    # the board's measurement of itself: QEMU models no DWT, so the QEMU build counts its
    # SysTick clock's µs × 168; QEMU's own speed, not a chip's (docs/firmware.md)
    timing = link.ask(p.GetTiming())
    assert isinstance(timing, p.Timing) and timing.clock_hz == 168_000_000
    assert 0 < timing.tick_mean <= timing.tick_max and timing.tick_max % 168 == 0
    assert 0 < timing.exchange_mean <= timing.exchange_max
    again = link.ask(p.GetTiming())      # restarted by the read: one request since, its own
    assert isinstance(again, p.Timing) and 0 < again.exchange_mean == again.exchange_max


def test_the_host_driver_opens_the_arm_binary_like_a_board(qemu_port: str) -> None:
    """The serial backend's handshake checks Identity against the robot file (counts, limits,
    rate) and accepts the binary at the 200 Hz it claims, refusing 1 kHz by name. Enabled with
    zero torque, the simulated arm behind the plant link sags under gravity: the shoulder and
    the elbow move (within 2 s of exchanges: near its upright start the shoulder feels little
    torque until the elbow has fallen, and how far that is after 100 exchanges depends on how
    fast QEMU ran; with a core busy the shoulder had moved 0.37 mrad), the State's torque (from
    the arm's currents) is the ~0 commanded. A board without a UID is keyed by its URL (its ID
    says so)."""
    with pytest.raises(ConfigError, match="above the bridge's maximum of 200 Hz"):
        open_backend(f"serial:{qemu_port}", rate_hz=1000.0)
    with open_backend(f"serial:{qemu_port}", rate_hz=200.0, watchdog_ms=200,
                      reply_timeout_s=0.1) as arm:
        assert arm.arm_id is None and arm.torque_measured
        start = arm.read()
        arm.enable()
        for _ in range(400):                                      # 2 s at 200 Hz
            arm.write([0.0] * 5)
            state = arm.read()
            moved = np.abs(np.asarray(state.q) - np.asarray(start.q))
            if moved[1] > 1e-3 and moved[2] > 1e-3:               # shoulder, elbow [rad]
                break
        arm.disable()
        assert arm.counters()["timeouts"] <= 5
    assert moved[1] > 1e-3 and moved[2] > 1e-3, moved
    assert state.tau_applied is not None and np.abs(state.tau_applied).max() < 0.05


def test_the_default_experiment_closes_the_loop_through_the_arm_binary() -> None:
    """``autarep run --backend serial --emulate --board qemu --config examples/qemu_200hz.toml
    --duration 2``: SMC + momentum DO against the ARM binary, the simulated arm on its plant
    link, completes and tracks within the real-time tests' bound (5 × simulated + 0.5 %;
    measured 1.6–1.8 % against 0.52 simulated and 0.95–1.07 on the Python and C boards — the
    transport's 1–1.7 ms per exchange is QEMU's USART, not the firmware). Stalls of this shared
    machine are ridden out (the real-time bounds have their own tests), and a reply may take
    ``qemu_board.REPLY_TIMEOUT_S`` before it counts as missing (QEMU stalled past the default
    3 × 10 ms once in ~10 runs here, past 3 × 50 ms on CI: link_lost; the link's bounds have
    their own tests on the other boards)."""
    config = load_config(EXAMPLES / "qemu_200hz.toml").override(duration_s=2.0)
    simulated = worst_error_pct(run_experiment(config).summary)
    riding = tolerant(config)                    # the example's collision bound is off too
    summary = run_over_emulator(riding, ["--board", "qemu"],
                                reply_timeout_s=qemu_board.REPLY_TIMEOUT_S).summary
    assert summary["stop_reason"] == "completed", summary["message"]
    assert summary["counters"]["frames_received"] >= 0.9 * 400
    assert worst_error_pct(summary) <= 5 * simulated + 0.5, (worst_error_pct(summary), simulated)


@pytest.mark.lockstep
def test_a_lockstep_run_of_the_arm_binary_is_the_c_cores_to_the_count_and_the_unms() -> None:
    """``--board qemu --lockstep`` and ``--board c --lockstep``: the same experiment (the
    default, 0.3 s at 1 kHz: the step and both disturbances) gives the same log, bit for bit —
    every State's counts (q) and every impulse difference (tau) — so the cross compiler, the
    M4F's single-precision FPU (the gripper's loop) and the target's integer widths compute
    what the host build computes."""
    from autarep_hw.config import default_config
    config = default_config().override(duration_s=0.3)
    logs = []
    for board in ("c", "qemu"):
        result = run_over_emulator(config, ["--board", board, "--lockstep"],
                                   reply_timeout_s=qemu_board.REPLY_TIMEOUT_S * 5)
        assert result.summary["stop_reason"] == "completed", (board, result.summary["message"])
        assert result.summary["counters"]["timeouts"] == 0, board
        logs.append({name: result.log.column(name) for name in ("t", "q", "qd", "tau", "d_hat")})
    for name in logs[0]:
        np.testing.assert_array_equal(logs[0][name], logs[1][name], err_msg=name)
    assert np.abs(logs[0]["tau"]).max() > 1.0             # the arm was driven


@pytest.mark.parametrize("persists", [False, True])
def test_a_drivers_fault_on_the_arm_latches_in_the_binary(persists: bool) -> None:
    """``--fault-after 1.5``: the simulated arm's drivers pull their fault line (for one
    exchange, or from then on with ``--fault-persists``); the ARM binary reads it through its
    HAL, latches DRIVER_FAULT with the outputs off, and Enable is refused. ClearFault clears a
    fault whose cause has gone (Enable then succeeds) and re-latches one that persists."""
    extra = ["--board", "qemu", "--fault-after", "1.5", *(["--fault-persists"] * persists)]
    child, port = start_on_pty(None, extra)
    try:
        link = Link(port)
        assert isinstance(link.ask(p.Hello(p.PROTOCOL_VERSION)), p.Identity)
        assert link.ask(p.SetWatchdog(1000)).result == p.ACK_OK
        assert link.ask(p.Enable()).result == p.ACK_OK
        deadline = time.monotonic() + 10.0
        seq = 0
        while time.monotonic() < deadline:      # zero-torque Commands: they feed the watchdog
            seq += 1
            state = link.ask(p.Command(seq, (0,) * 5))
            assert isinstance(state, p.State)
            if state.status & p.FAULT_LATCHED:
                break
            time.sleep(0.05)
        assert state.status & (p.DRIVER_FAULT | p.FAULT_LATCHED | p.ENABLED) == \
            p.DRIVER_FAULT | p.FAULT_LATCHED, state
        assert state.time_us >= 1_500_000
        assert link.ask(p.Enable()).result == p.ACK_REFUSED
        link.ask(p.ClearFault())
        time.sleep(0.01)                                     # a tick reads the line again
        assert link.ask(p.Enable()).result == (p.ACK_REFUSED if persists else p.ACK_OK)
    finally:
        child.kill()
        child.wait(timeout=5)
