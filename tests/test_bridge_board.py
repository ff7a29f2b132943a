"""The board's rules of docs/protocol.md (§2, §3, §6), one by one, on both boards' logic (the
Python emulator and the firmware's C core) with an explicit clock (no pty, no scheduler: each
rule is checked at exact times)."""

import numpy as np
import pytest

from autarep_hw.config import default_config
from autarep_hw.drivers import protocol as p
from autarep_hw.sim_backend.bridge_emulator import EmulatedBoard, FaultInjection, make_board
from autarep_hw.sim_backend.emulate_cli import BOARDS

N = 5
KIND = "python"            # set per test by the ``kind`` fixture


@pytest.fixture(autouse=True, params=BOARDS)
def kind(request: pytest.FixtureRequest, monkeypatch: pytest.MonkeyPatch) -> str:
    """Every rule here is checked on both boards."""
    monkeypatch.setitem(globals(), "KIND", request.param)
    return request.param


def board(**kw) -> EmulatedBoard:
    """The real-time board (its watchdog runs on the clock) on an explicit clock from t = 0."""
    return make_board(KIND, default_config(), start=0.0, **kw)


def ask(b: EmulatedBoard, message: p.Message | bytes, now: float) -> p.Message:
    frame = message if isinstance(message, bytes) else p.encode(message)
    (reply,) = b.receive(frame, now)
    decoded = p.decode_frame(reply[:-1])
    assert isinstance(decoded, p.Message)
    return decoded


def command(seq: int, torque: tuple[int, ...] = (0,) * N) -> p.Command:
    return p.Command(seq, torque)


def enabled_board(now: float = 0.0, **kw) -> EmulatedBoard:
    b = board(**kw)
    assert ask(b, p.SetWatchdog(50), now).result == p.ACK_OK
    assert ask(b, p.Enable(), now).result == p.ACK_OK
    return b


def test_identity_reports_counts_limits_the_gripper_the_uid_and_an_honest_rate() -> None:
    identity = ask(board(), p.Hello(p.PROTOCOL_VERSION), 0.0)
    assert isinstance(identity, p.Identity) and identity.version == p.PROTOCOL_VERSION
    assert identity.torque_limit_mnm == (10000, 20000, 10000, 4000, 1000)
    assert identity.counts_per_rev == (307200, 614400, 409600, 204800, 122880)
    # 5 joints: 22 + 62 = 84 bytes a cycle, 420 µs at 2 Mbaud, + the 200 µs reply deadline
    assert p.cycle_bytes(N) == 84 and identity.max_rate_hz == 1612
    assert len(identity.pack_body()) == 27 + 6 * N and identity.reset_cause == p.RESET_POWER_ON
    assert identity.capabilities & p.CAP_TORQUE_MEASURED
    assert identity.gripper_full_opening_10um == 6000             # 60 mm
    assert identity.gripper_force_limit_cn == 3000                # the 30 N stall force
    # every board its own UID, unless told one
    other = ask(board(), p.Hello(p.PROTOCOL_VERSION), 0.0)
    assert isinstance(other, p.Identity) and len(other.uid) == 12 and other.uid != identity.uid
    told = ask(board(uid=bytes(range(12))), p.Hello(p.PROTOCOL_VERSION), 0.0)
    assert isinstance(told, p.Identity) and told.uid == bytes(range(12))


def test_a_board_without_current_sensing_says_so_and_integrates_its_set_points() -> None:
    b = enabled_board(current_sense=False)
    identity = ask(b, p.Hello(p.PROTOCOL_VERSION), 0.0)
    assert isinstance(identity, p.Identity)
    assert not identity.capabilities & p.CAP_TORQUE_MEASURED
    first = ask(b, command(1, (2000, 0, 0, 0, 0)), 0.001)
    second = ask(b, command(2), 0.011)                  # 10 ms of 2 N·m on the waist
    assert isinstance(first, p.State) and isinstance(second, p.State)
    assert p.impulse_difference_unms(second.impulse_unms, first.impulse_unms)[0] == 20000


def test_the_impulse_is_the_torque_that_acted_across_a_lost_state() -> None:
    """Three States 10 ms apart at 1 N·m on the elbow; the middle one lost: the first and
    last still give the mean over the 20 ms (the elbow's drive gives its set-point at rest)."""
    b = enabled_board()
    first = ask(b, command(1, (0, 0, 1000, 0, 0)), 0.001)
    ask(b, command(2, (0, 0, 1000, 0, 0)), 0.011)               # this State is "lost"
    last = ask(b, command(3, (0, 0, 1000, 0, 0)), 0.021)
    assert isinstance(first, p.State) and isinstance(last, p.State)
    dt_us = last.time_us - first.time_us
    mean = p.impulse_difference_unms(last.impulse_unms, first.impulse_unms)[2] / dt_us
    assert dt_us == 20000 and mean == pytest.approx(1.0, abs=0.02)


def test_the_gripper_keeps_its_opening_on_enable_disable_and_a_fault() -> None:
    """§3: the gripper's set-point becomes its present opening, never 0 (closed): after Enable,
    and after a fault and a re-Enable, the fingers stay where they are."""
    b = enabled_board()
    gripper = b.plant.gripper
    opening = gripper.opening_m
    b.tick(0.030)
    assert gripper.opening_m == pytest.approx(opening, abs=1e-5)
    ask(b, p.Command(1, (0,) * N, 32768), 0.030)               # half open: it starts to close
    for now in np.arange(0.031, 0.2, 0.001):                    # ticks a period apart
        b.tick(float(now))
    assert b.status() & p.WATCHDOG                              # the host went silent at 80 ms
    assert gripper.opening_m < opening - 5e-4
    held = gripper.opening_m
    assert ask(b, p.ClearFault(), 0.2).result == p.ACK_OK
    assert ask(b, p.Enable(), 0.2).result == p.ACK_OK
    b.tick(0.240)
    assert gripper.opening_m == pytest.approx(held, abs=1e-5)


@pytest.mark.parametrize("cause", [1, 2, 3])
def test_a_board_that_reset_itself_comes_up_latched_and_says_why(cause: int) -> None:
    """§3/§4 (v5): after a watchdog, fault-handler or brown-out reset the board reports the
    cause in Identity and BOARD_RESET latched: Enable is refused until ClearFault."""
    b = board(faults=FaultInjection(reset_cause=cause))
    identity = ask(b, p.Hello(p.PROTOCOL_VERSION), 0.0)
    assert isinstance(identity, p.Identity) and identity.reset_cause == cause
    refused = ask(b, p.Enable(), 0.001)
    assert refused.result == p.ACK_REFUSED
    assert refused.status == p.BOARD_RESET | p.FAULT_LATCHED
    assert ask(b, p.ClearFault(), 0.002).result == p.ACK_OK
    assert ask(b, p.Enable(), 0.003).result == p.ACK_OK
    again = ask(b, p.Hello(p.PROTOCOL_VERSION), 0.004)
    assert isinstance(again, p.Identity) and again.reset_cause == cause   # a fact of this boot


def test_enable_samples_the_fault_inputs_before_it_turns_anything_on() -> None:
    """A driver fault that came after the last tick: Enable finds it and is refused, and the
    outputs never came on (on both boards the cause is latched by the Enable itself)."""
    b = board(faults=FaultInjection(fault_after_s=0.0005))
    b.tick(0.0001)                                        # the last tick before the fault
    ack = ask(b, p.Enable(), 0.0009)
    assert ack.result == p.ACK_REFUSED and ack.status & p.DRIVER_FAULT
    assert not b.status() & p.ENABLED


def test_disable_with_a_fault_latched_is_acked_ok_and_keeps_the_fault() -> None:
    b = board(faults=FaultInjection(fault_after_s=0.0))
    b.tick(0.001)
    ack = ask(b, p.Disable(), 0.002)
    assert ack.result == p.ACK_OK and ack.status & (p.FAULT_LATCHED | p.DRIVER_FAULT)


def test_a_watchdog_shorter_than_the_time_elapsed_trips_at_the_next_tick() -> None:
    """§6: SetWatchdog is answered first (the status before the trip); the tick trips it."""
    b = enabled_board()
    ask(b, command(1), 0.001)
    ack = ask(b, p.SetWatchdog(10), 0.030)                       # 29 ms since the Command
    assert ack.result == p.ACK_OK and not ack.status & p.FAULT_LATCHED
    b.tick(0.0301)
    assert b.status() & p.WATCHDOG


def test_clearfault_clears_what_has_gone_and_keeps_what_persists() -> None:
    """A watchdog trip and a persisting driver fault: ClearFault clears WATCHDOG, keeps
    DRIVER_FAULT and FAULT_LATCHED, and is REFUSED (§6)."""
    b = enabled_board(faults=FaultInjection(fault_after_s=0.1, fault_persists=True))
    b.tick(0.06)                                                 # watchdog (50 ms)
    b.tick(0.11)                                                 # then the driver fault
    assert b.status() & p.WATCHDOG and b.status() & p.DRIVER_FAULT
    ack = ask(b, p.ClearFault(), 0.12)
    assert ack.result == p.ACK_REFUSED
    assert ack.status & (p.DRIVER_FAULT | p.FAULT_LATCHED) == p.DRIVER_FAULT | p.FAULT_LATCHED
    assert not ack.status & p.WATCHDOG


def spec_exchanges() -> list[tuple[bytes, bytes]]:
    """The request → reply byte vectors of docs/protocol.md §9, "Board exchanges"."""
    import re
    from pathlib import Path
    spec = (Path(__file__).parents[1] / "docs" / "protocol.md").read_text()
    pairs = re.findall(r"  - request: `([0-9a-f ]+)`\n  - reply: `([0-9a-f ]+)`", spec)
    return [(bytes.fromhex(a), bytes.fromhex(b)) for a, b in pairs]


def test_the_board_answers_the_spec_exchanges_byte_for_byte() -> None:
    exchanges = spec_exchanges()
    assert len(exchanges) == 7                  # v4's two and v5's five settled questions
    for request, reply in exchanges:
        assert enabled_board().receive(request, 0.001) == [reply]
    # the over-long run of the same section: counted once, then a Poll is answered
    b = enabled_board()
    before = ask(b, p.Poll(), 0.001)
    after = ask(b, b"\x01" * 300 + b"\x00" + p.encode(p.Poll()), 0.002)
    assert isinstance(before, p.State) and isinstance(after, p.State)
    assert after.rx_errors == before.rx_errors + 1


def test_a_longer_hello_is_a_later_hosts_and_still_answered_with_identity() -> None:
    """v5 (§2): a Hello's bytes after the version are ignored, so a later host with a longer
    Hello learns the board's version."""
    b = board()
    identity = ask(b, p.encode_payload(bytes([p.Hello.TYPE, 9, 0, 0xAA, 0xBB, 0xCC])), 0.0)
    assert isinstance(identity, p.Identity) and identity.version == p.PROTOCOL_VERSION


def test_enable_leaves_torque_clipped_and_a_commands_state_is_after_it() -> None:
    """v5 settles (9, 10): a Command's State reports that Command's clipping; Enable does not
    clear it (only a valid Command sets or clears it)."""
    b = enabled_board()
    clipped = ask(b, command(1, (30000, 0, 0, 0, 0)), 0.001)
    assert isinstance(clipped, p.State) and clipped.status & p.TORQUE_CLIPPED
    ack = ask(b, p.Enable(), 0.002)
    assert isinstance(ack, p.Ack) and ack.status & p.TORQUE_CLIPPED
    within = ask(b, command(2), 0.003)
    assert isinstance(within, p.State) and not within.status & p.TORQUE_CLIPPED


def test_the_watchdog_trips_only_when_the_time_is_past_the_timeout() -> None:
    """v5 settles (11): elapsed > timeout_ms trips at a tick; elapsed = timeout_ms does not."""
    b = enabled_board()                                  # watchdog 50 ms
    ask(b, command(1), 0.010)
    b.tick(0.060)                                        # exactly 50 ms: not yet
    assert not b.status() & p.WATCHDOG
    b.tick(0.0601)
    assert b.status() & p.WATCHDOG


def test_a_bad_argument_changes_nothing_and_a_force_above_the_limit_is_clipped_ok() -> None:
    """v5 settles (12, 13)."""
    b = enabled_board()
    assert ask(b, p.SetWatchdog(5), 0.001).result == p.ACK_BAD_ARGUMENT
    ask(b, command(1), 0.002)
    b.tick(0.040)                                        # the 50 ms timeout still holds
    assert not b.status() & p.WATCHDOG
    assert ask(b, p.SetGripperForce(60000), 0.041).result == p.ACK_OK     # 600 N: clipped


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
    assert b.status() & p.WATCHDOG and not b.status() & p.ENABLED


def test_setwatchdog_while_enabled_does_not_restart_the_timer() -> None:
    b = enabled_board()
    ask(b, command(1), 0.010)                        # last applied Command at t = 10 ms
    ask(b, p.SetWatchdog(100), 0.055)                # 45 ms later: the new timeout applies …
    b.tick(0.105)
    assert not b.status() & p.FAULT_LATCHED          # … counted from 10 ms: 95 ms < 100 ms
    b.tick(0.111)
    assert b.status() & p.WATCHDOG                   # 101 ms after the last Command


def test_enable_while_enabled_zeroes_the_set_points_and_restarts_the_watchdog() -> None:
    b = enabled_board()
    ask(b, command(1, (3000, 0, 0, 0, 0)), 0.010)
    assert ask(b, p.Enable(), 0.040).result == p.ACK_OK
    assert not b.joint_outputs_nm().any()
    b.tick(0.089)                                    # 49 ms after the second Enable
    assert b.status() & (p.ENABLED | p.FAULT_LATCHED) == p.ENABLED


def test_clearfault_hello_and_disable_leave_what_they_do_not_own() -> None:
    b = enabled_board()
    ask(b, command(1), 0.001)
    ack = ask(b, p.ClearFault(), 0.002)
    assert ack.result == p.ACK_OK and ack.status & p.ENABLED        # nothing latched
    assert isinstance(ask(b, p.Hello(p.PROTOCOL_VERSION), 0.003), p.Identity)
    b.tick(0.045)                                    # Hello resets nothing: still 50 ms, …
    assert b.status() & (p.ENABLED | p.FAULT_LATCHED) == p.ENABLED
    b.tick(0.060)                                    # … so it trips 50 ms after the Command
    latched = b.status() & ~p.ENABLED
    assert latched & p.WATCHDOG
    assert ask(b, p.Disable(), 0.061).status & latched == latched     # Disable keeps faults
    assert ask(b, p.Enable(), 0.062).result == p.ACK_REFUSED
    ack = ask(b, p.ClearFault(), 0.063)
    assert ack.result == p.ACK_OK and not ack.status & p.ENABLED


def test_a_fault_whose_cause_persists_stays_latched_after_clearfault() -> None:
    b = board(faults=FaultInjection(fault_after_s=0.0, fault_persists=True))
    b.tick(0.001)
    ack = ask(b, p.ClearFault(), 0.002)
    assert ack.result == p.ACK_REFUSED and ack.status & p.DRIVER_FAULT
    assert ask(b, p.Enable(), 0.003).result == p.ACK_REFUSED


def test_torque_clipped_reflects_the_latest_command() -> None:
    b = enabled_board()
    over = ask(b, command(1, (12000, 0, 0, 0, 0)), 0.001)       # waist limit 10 N·m
    assert over.status & p.TORQUE_CLIPPED and b.joint_outputs_nm()[0] == pytest.approx(10.0)
    assert ask(b, p.Poll(), 0.002).status & p.TORQUE_CLIPPED      # until the next Command
    assert not ask(b, command(2), 0.003).status & p.TORQUE_CLIPPED


def test_rx_errors_count_discarded_frames_not_nakd_ones() -> None:
    b = enabled_board()
    b.receive(b"\x01\x02\x03\x00", 0.001)                        # COBS-valid, too short
    b.receive(p.encode(p.Ping(1))[:-3] + b"\x00", 0.001)          # cut: bad CRC or COBS
    ask(b, p.encode_payload(bytes([0x7E])), 0.001)                       # intact, unknown: Nak
    state = ask(b, p.Poll(), 0.002)
    assert isinstance(state, p.State) and state.rx_errors == 2


def test_the_link_seed_chooses_which_frames_are_lost() -> None:
    """``--link-seed``: with 10 % of the replies lost, two boards of the same seed lose the
    same Pings of 200, another seed others, and the default (the arm's [plant] seed + 1) the
    same in every run — which made the bench's "10 runs" of a loss case ten runs of one
    pattern."""
    def answered(seed: int | None) -> list[bool]:
        b = board(faults=FaultInjection(drop_reply_rate=0.1, link_seed=seed))
        return [bool(b.receive(p.encode(p.Ping(i)), 0.0)) for i in range(200)]
    assert answered(7) == answered(7) and answered(None) == answered(None)
    assert answered(7) != answered(8) and answered(7) != answered(None)
    assert 5 <= answered(8).count(False) <= 40
