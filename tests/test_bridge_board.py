"""The board's rules of docs/protocol.md (§2, §3, §6), one by one, on the emulator's logic with
an explicit clock (no pty, no scheduler: each rule is checked at exact times)."""

import numpy as np
import pytest

from autarep_hw.config import default_config
from drivers import protocol as p
from sim_backend.bridge_emulator import BridgeBoard, FaultInjection

N = 5


def board(**kw) -> BridgeBoard:
    """The real-time board (its watchdog runs on the clock) on an explicit clock from t = 0."""
    return BridgeBoard(default_config(), start=0.0, **kw)


def ask(b: BridgeBoard, message: p.Message | bytes, now: float) -> p.Message:
    frame = message if isinstance(message, bytes) else p.encode(message)
    (reply,) = b.receive(frame, now)
    decoded = p.decode_frame(reply[:-1])
    assert isinstance(decoded, p.Message)
    return decoded


def command(seq: int, torque: tuple[int, ...] = (0,) * N) -> p.Command:
    return p.Command(seq, torque)


def enabled_board(now: float = 0.0, **kw) -> BridgeBoard:
    b = board(**kw)
    assert ask(b, p.SetWatchdog(50), now).result == p.ACK_OK
    assert ask(b, p.Enable(), now).result == p.ACK_OK
    return b


def test_identity_reports_counts_torque_limits_and_the_wire_limited_rate() -> None:
    identity = ask(board(), p.Hello(p.PROTOCOL_VERSION), 0.0)
    assert isinstance(identity, p.Identity) and identity.version == 3
    assert identity.torque_limit_mnm == (10000, 20000, 10000, 4000, 1000)
    assert identity.counts_per_rev == (307200, 614400, 409600, 204800, 122880)
    # 5 joints: 22 + 52 = 74 bytes a cycle, 200 000 bytes/s at 2 Mbaud → 2702 Hz
    assert p.cycle_bytes(N) == 74 and identity.max_rate_hz == 2702
    assert len(identity.pack_body()) == 10 + 6 * N


def test_a_command_of_wrong_length_and_wrong_count_is_nakd_for_its_length_first() -> None:
    b = enabled_board()
    # says 3 joints (wrong count) and carries 4 torques (wrong length for 3): length first
    both = bytes([p.Command.TYPE]) + (1).to_bytes(2, "little") + bytes([3]) + bytes(8 + 2)
    assert ask(b, p.encode_payload(both), 0.001) == p.Nak(p.Command.TYPE, p.NAK_BAD_LENGTH)
    assert ask(b, p.Command(2, (0, 0, 0)), 0.002) == p.Nak(p.Command.TYPE,
                                                            p.NAK_BAD_JOINT_COUNT)


def test_only_an_applied_command_feeds_the_watchdog() -> None:
    b = enabled_board()                              # watchdog 50 ms, started at Enable (t = 0)
    for t in (0.02, 0.04):
        ask(b, p.Command(1, (0, 0, 0)), t)          # Nak'd: does not feed it
        ask(b, p.Poll(), t)                          # nor does a Poll
    b.tick(0.051)
    assert b.fault_bits & p.WATCHDOG and not b.enabled


def test_setwatchdog_while_enabled_does_not_restart_the_timer() -> None:
    b = enabled_board()
    ask(b, command(1), 0.010)                        # last applied Command at t = 10 ms
    ask(b, p.SetWatchdog(100), 0.055)                # 45 ms later: the new timeout applies …
    b.tick(0.105)
    assert not b.fault_bits                          # … counted from 10 ms: 95 ms < 100 ms
    b.tick(0.111)
    assert b.fault_bits & p.WATCHDOG                 # 101 ms after the last Command


def test_enable_while_enabled_zeroes_the_set_points_and_restarts_the_watchdog() -> None:
    b = enabled_board()
    ask(b, command(1, (3000, 0, 0, 0, 0)), 0.010)
    assert ask(b, p.Enable(), 0.040).result == p.ACK_OK
    assert not b.setpoint.any()
    b.tick(0.089)                                    # 49 ms after the second Enable
    assert b.enabled and not b.fault_bits


def test_clearfault_hello_and_disable_leave_what_they_do_not_own() -> None:
    b = enabled_board()
    ask(b, command(1), 0.001)
    assert ask(b, p.ClearFault(), 0.002).result == p.ACK_OK and b.enabled   # nothing latched
    assert isinstance(ask(b, p.Hello(p.PROTOCOL_VERSION), 0.003), p.Identity)
    assert b.enabled and b.watchdog_s == 0.05        # Hello resets nothing
    b.tick(0.060)                                    # watchdog trips
    latched = b.fault_bits
    assert latched & p.WATCHDOG
    assert ask(b, p.Disable(), 0.061).status & latched == latched     # Disable keeps faults
    assert ask(b, p.Enable(), 0.062).result == p.ACK_REFUSED
    assert ask(b, p.ClearFault(), 0.063).result == p.ACK_OK and not b.enabled


def test_a_fault_whose_cause_persists_stays_latched_after_clearfault() -> None:
    b = board(faults=FaultInjection(fault_after_s=0.0, fault_persists=True))
    b.tick(0.001)
    ack = ask(b, p.ClearFault(), 0.002)
    assert ack.result == p.ACK_REFUSED and ack.status & p.DRIVER_FAULT
    assert ask(b, p.Enable(), 0.003).result == p.ACK_REFUSED


def test_torque_clipped_reflects_the_latest_command() -> None:
    b = enabled_board()
    over = ask(b, command(1, (12000, 0, 0, 0, 0)), 0.001)       # waist limit 10 N·m
    assert over.status & p.TORQUE_CLIPPED and b.setpoint[0] == pytest.approx(10.0)
    assert ask(b, p.Poll(), 0.002).status & p.TORQUE_CLIPPED      # until the next Command
    assert not ask(b, command(2), 0.003).status & p.TORQUE_CLIPPED


@pytest.mark.parametrize("chunk", [1, 7, 64, 256, 4096])
def test_an_over_long_run_is_one_rx_error_however_it_arrives(chunk: int) -> None:
    """600 bytes without a delimiter, then a delimiter and a valid frame: one framing error
    (one rx_error in the board's State), whatever the reads' sizes."""
    garbage = bytes(np.random.default_rng(1).integers(1, 256, 600, dtype=np.uint8))
    stream = garbage + b"\x00" + p.encode(p.Ping(9))
    decoder = p.Decoder()
    out = []
    for i in range(0, len(stream), chunk):
        out += decoder.feed(stream[i: i + chunk])
    assert out == [p.Ping(9)]
    assert decoder.stats.framing_errors == 1 and decoder.stats.crc_errors == 0
    assert decoder.stats.bytes_discarded == 600


def test_rx_errors_count_discarded_frames_not_nakd_ones() -> None:
    b = enabled_board()
    b.receive(b"\x01\x02\x03\x00", 0.001)                        # COBS-valid, too short
    b.receive(p.encode(p.Ping(1))[:-3] + b"\x00", 0.001)          # cut: bad CRC or COBS
    ask(b, p.encode_payload(bytes([0x7E])), 0.001)                       # intact, unknown: Nak
    state = ask(b, p.Poll(), 0.002)
    assert isinstance(state, p.State) and state.rx_errors == 2
