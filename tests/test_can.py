"""The CAN backend (CiA 402 drives over CANopen) against the emulated drives on python-can's
virtual bus: the real canopen stack on both sides, the real python-can bus, the simulated arm."""

import contextlib
import itertools
import json
import os
import subprocess
import sys
import threading
import time
from collections import Counter
from collections.abc import Iterator
from pathlib import Path

import can
import numpy as np
import pytest

from autarep_hw import open_backend, run_experiment
from autarep_hw.config import default_config, from_dict, load_config
from autarep_hw.drivers import cia402 as d
from autarep_hw.drivers.can_backend import LOCKSTEP_TPDO_TIMEOUT_S
from autarep_hw.errors import ConfigError, DeviceFaultError
from autarep_hw.experiment import worst_error_pct
from autarep_hw.sim_backend.can_drives import CanFaultInjection, EmulatedDrives
from tests.backend_contract import check_lifecycle
from tests.hil import assert_tracks_like_the_simulation
from tests.test_hil import tolerant

CHANNELS = itertools.count()


@contextlib.contextmanager
def drives(config=None, **options) -> Iterator[tuple[EmulatedDrives, str]]:
    """Emulated drives on a channel of their own; yields them and the backend URL."""
    channel = f"test-{next(CHANNELS)}"
    with EmulatedDrives(config or default_config(), channel, **options) as emulated:
        yield emulated, f"can:virtual:{channel}"


def lockstep_arm(url: str, config=None, **options):
    """The backend on lock-step drives (its reply timeout then defaults to 1 s,
    LOCKSTEP_TPDO_TIMEOUT_S: a lock-step arm stands still while the host waits, and this shared
    machine may stall the drives' thread; the bound has its own test)."""
    config = config or default_config()
    return open_backend(url, robot=config.robot, rate_hz=config.rate_hz, **options)


def test_can_backend_passes_the_contract_in_lockstep_and_real_time() -> None:
    with drives(lockstep=True) as (_, url):
        check_lifecycle(lambda: lockstep_arm(url))
    with drives() as (_, url):
        check_lifecycle(lambda: open_backend(url, watchdog_ms=500, reply_timeout_s=0.2))


@pytest.mark.lockstep
def test_lockstep_tracking_equals_the_simulation() -> None:
    config = default_config().override(duration_s=3.0)
    pure = run_experiment(config).summary
    with drives(config, lockstep=True) as (_, url), lockstep_arm(url, config) as arm:
        assert arm.lockstep and arm.reply_timeout_s == LOCKSTEP_TPDO_TIMEOUT_S
        hil = run_experiment(config, arm).summary
    assert hil["stop_reason"] == "completed" and hil["cycles"] == 3000
    # the same arm, the same laws; only the wire's quantisation between them (torque per
    # mille of the rated torque, velocity in increments per second): within 0.005 % of the
    # 0.5 rad step, 25 µrad, 2.5 counts of the shoulder's encoder (measured 0.0483 against
    # 0.0524 %, two counts, on the DC-servo arm, whose drives report their torque in ‰)
    assert worst_error_pct(hil) == pytest.approx(worst_error_pct(pure), abs=0.005)
    assert hil["counters"]["timeouts"] == 0


def test_real_time_tracking_on_the_virtual_bus_like_the_simulation() -> None:
    """The drives on the wall clock, in this process beside the loop (one interpreter), the
    default experiment at 500 Hz (on a quiet machine 0.056 % against 0.056 % simulated),
    scored as the serial bridge's real-time runs are (``assert_tracks_like_the_simulation``)."""
    config = tolerant(default_config()).override(duration_s=3.0, rate_hz=500.0)
    pure = worst_error_pct(run_experiment(config).summary)
    with drives(config) as (_, url), \
            open_backend(url, robot=config.robot, rate_hz=500.0, watchdog_ms=500,
                         reply_timeout_s=0.2) as arm:
        assert not arm.lockstep
        assert 0.0 < arm.read().t_uncertainty_s < 0.1     # the SYNC's send took that long
        result = run_experiment(config, arm)
    assert 0.5 < result.summary["real_time_factor"] < 1.2
    assert_tracks_like_the_simulation(result, pure, amplitude_rad=0.5)


@pytest.mark.lockstep
@pytest.mark.parametrize("rate_hz", [200.0, 500.0])
def test_at_can_rates_the_defaults_run_with_collision_detection_on(rate_hz) -> None:
    """Issue 40: CAN users run at 200–500 Hz; on the emulated drives (lock-step) a sine on
    every joint with each law on the rate's defaults (docs/rates.md) and the supervisor as
    shipped: no false collision stop, and the error within the issue's bound, 5 × the
    simulated arm's at 1 kHz (measured 0.40–0.54 % against 0.21–0.40; it differs from the
    simulated run at the same rate, 0.44–0.66 %, either way: the wire carries the torque in ‰
    of the rated torque and the velocity in increments per second)."""
    moving = Path(__file__).parents[1] / "autarep_hw" / "examples" / "moving_sines.toml"
    for controller in ("smc", "pbc"):
        config = load_config(moving, controller=controller, rate_hz=rate_hz, duration_s=3.0)
        fast = worst_error_pct(run_experiment(config.override(rate_hz=1000.0)).summary)
        with drives(config, lockstep=True) as (_, url), lockstep_arm(url, config) as arm:
            hil = run_experiment(config, arm).summary
        assert hil["stop_reason"] == "completed", hil["message"]
        assert worst_error_pct(hil) <= 5 * fast, (controller, worst_error_pct(hil), fast)


def run_with(faults: CanFaultInjection, duration_s: float = 2.0, **options):
    config = default_config().override(duration_s=duration_s)
    with drives(config, lockstep=True, faults=faults) as (_, url), \
            lockstep_arm(url, config, **options) as arm:
        return run_experiment(config, arm)


@pytest.mark.lockstep                     # run_with's lock-step drives: out of the timing group
def test_heartbeat_loss_is_link_lost_naming_the_node() -> None:
    """The PDOs still flow, the heartbeat stops at 0.5 s: lost after 3 × 50 ms, on the lock-step
    clock (the last beat at 0.5 s, more than 0.15 s before the period the loop stops in)."""
    result = run_with(CanFaultInjection(node=2, heartbeat_stop_after_s=0.5), duration_s=2)
    assert result.exit_code == 3 and result.summary["stop_reason"] == "link_lost"
    assert "node 2 (shoulder): no heartbeat for 0.15" in result.summary["message"]
    assert 0.64 < result.log.column("t")[-1] < 0.66


@pytest.mark.lockstep
def test_a_lockstep_run_on_a_stalled_machine_is_the_run_on_a_quiet_one() -> None:
    """Lock-step does not depend on the machine's speed: this process (the host and the drives,
    every thread) stopped for 0.3 s, four times mid-run (SIGSTOP from a thread's child, SIGCONT
    0.3 s later), as a loaded machine stalls it. The log is the quiet run's, bit for bit, with no
    timeout. Before, the stalls ended the run link_lost (the drives' heartbeats kept the wall
    clock, limit 0.15 s) or timed TPDO waits out (0.1 s)."""
    config = default_config().override(duration_s=2.0)

    def stall_four_times() -> None:
        for _ in range(4):
            time.sleep(0.25)
            subprocess.run(["sh", "-c", f"kill -STOP {os.getpid()}; sleep 0.3; "
                            f"kill -CONT {os.getpid()}"], check=True)

    logs, timeouts = [], []
    for stalled in (False, True):
        with drives(config, lockstep=True) as (_, url), lockstep_arm(url, config) as arm:
            staller = threading.Thread(target=stall_four_times, daemon=True)
            if stalled:
                staller.start()
            result = run_experiment(config, arm)
            if stalled:
                staller.join()
        assert result.summary["stop_reason"] == "completed", result.summary["message"]
        logs.append(np.column_stack([result.log.column(name) for name in ("t", "q", "tau")]))
        timeouts.append(result.summary["counters"]["timeouts"])
    assert timeouts == [0, 0]
    np.testing.assert_array_equal(logs[0], logs[1])


def test_a_silent_node_is_link_lost_after_three_syncs() -> None:
    """Three SYNCs unanswered (20 ms each, inside the 150 ms its heartbeat may be late)."""
    result = run_with(CanFaultInjection(node=4, silent_after_s=1.0), reply_timeout_s=0.02)
    summary = result.summary
    assert result.exit_code == 3 and summary["stop_reason"] == "link_lost"
    assert "no TPDO from node 4 (wrist_pitch) for 3 SYNCs in a row" in summary["message"]
    assert summary["counters"]["timeouts"] == 3
    assert 0.99 < result.log.column("t")[-1] < 1.01


@pytest.mark.parametrize("rate_hz", [200, 500])
def test_a_silent_node_in_real_time_is_link_lost_not_overrun(rate_hz: int) -> None:
    """On the wall clock at the CAN users' rates: a node that stops answering ends the run as
    link_lost after three SYNCs unanswered (the default 10 ms reply timeout each), not as an
    overrun of the periods the host spent waiting for its TPDOs."""
    loose = tolerant(default_config())
    # the overrun rule it must beat: four late periods in a row. Waiting out the three
    # unanswered SYNCs (10 ms each) makes 6 late periods at 200 Hz and 15 at 500 Hz, so a host
    # that counted them would stop as overrun first; a bound of 2 also stopped a healthy run
    # once on this shared machine's own stall (2 late periods, in a loaded make test)
    config = from_dict({**loose.doc, "safety": {**loose.doc["safety"],
                                                "max_consecutive_overruns": 4}},
                       loose.source).override(duration_s=3.0, rate_hz=float(rate_hz))
    with drives(config, faults=CanFaultInjection(node=4, silent_after_s=0.8)) as (_, url), \
            open_backend(url, robot=config.robot, rate_hz=float(rate_hz), watchdog_ms=500) as arm:
        result = run_experiment(config, arm)
    summary = result.summary
    assert summary["stop_reason"] == "link_lost", summary["message"]
    assert "no TPDO from node 4 (wrist_pitch) for 3 SYNCs in a row" in summary["message"]


@pytest.mark.lockstep                     # run_with's lock-step drives: out of the timing group
def test_emcy_is_a_device_fault_with_its_code_and_meaning() -> None:
    result = run_with(CanFaultInjection(node=3, fault_after_s=1.0, error_code=0x2310))
    summary = result.summary
    assert result.exit_code == 3 and summary["stop_reason"] == "device_fault"
    assert "node 3 (elbow): EMCY 0x2310 (continuous over-current)" in summary["message"]
    assert summary["counters"]["emcys"] == 1
    assert result.log.column("t")[-1] < 1.01


@pytest.mark.lockstep                     # run_with's lock-step drives: out of the timing group
def test_a_drive_that_refuses_enable_is_named_with_its_statusword() -> None:
    result = run_with(CanFaultInjection(node=5, refuse_enable=True))
    assert result.exit_code == 3 and result.summary["cycles"] == 0
    message = result.summary["message"]
    assert "node 5 (wrist_roll) refused shutdown (ready to switch on): statusword 0x0240 " \
           "(switch on disabled)" in message
    assert len(message.splitlines()) == 1


@pytest.mark.lockstep
def test_a_faulted_drive_refuses_enable_until_cleared() -> None:
    faults = CanFaultInjection(node=1, fault_after_s=0.0)
    with drives(lockstep=True, faults=faults) as (_, url):
        with lockstep_arm(url) as arm:
            # the fault fires on the first SYNC, at open
            assert "node 1 (waist): EMCY 0x2310" in arm.read().status.faults[0]
            with pytest.raises(Exception, match=r"node 1 \(waist\) is in fault \(statusword "
                               r"0x0208; EMCY 0x2310 \(continuous over-current\)\)"):
                arm.enable()
        with lockstep_arm(url, clear_faults=True) as arm:
            arm.enable()
            arm.write(np.zeros(5))
            assert arm.read().status.enabled and not arm.read().status.faults


def test_dropped_tpdos_are_counted_not_fatal() -> None:
    # each lost TPDO is a wait that runs out: 0.1 s, not the lock-step default of 1 s
    result = run_with(CanFaultInjection(drop_rate=0.001), reply_timeout_s=0.1)
    summary = result.summary
    assert summary["stop_reason"] == "completed", summary["message"]
    # 10 TPDOs a period, 2000 periods: about 20 lost, each a period without its sample
    assert 5 <= summary["counters"]["timeouts"] <= 60


def test_the_drives_fault_when_the_host_stops_sending() -> None:
    """Real time: the host enables, commands, then goes quiet past the RPDO deadline it set
    (0x1400 sub 5): the drives fault with EMCY 0x8250 and the arm stops on its brakes."""
    with drives() as (emulated, url), open_backend(url, watchdog_ms=30,
                                                   reply_timeout_s=0.2) as arm:
        arm.enable()
        for _ in range(5):
            arm.write(np.zeros(5))
        time.sleep(0.2)
        arm.write(np.zeros(5))
        status = arm.read().status
        assert not status.enabled
        assert any("EMCY 0x8250 (RPDO timeout" in fault for fault in status.faults), status
        # the joints' drives; the gripper's has no deadline (its position loop holds the
        # fingers, and an object between them, when the host stops)
        assert all(drive.state == "fault" for drive in emulated.drives[:5])
        assert emulated.drives[5].state == "operation enabled"


def test_frames_take_their_wire_time_at_the_bitrate() -> None:
    """With a bitrate the emulated bus is not instant: from the SYNC to the last TPDO is at
    least the SYNC's and the 10 TPDOs' bits at 1 Mbit/s (a lower bound: a loaded machine can
    only add to it)."""
    wire_s = (d.frame_bits(0) + 5 * (d.frame_bits(8) + d.frame_bits(4))) / 1e6     # 997 µs
    with drives(bitrate=1_000_000) as (_, url), \
            open_backend(url, rate_hz=250.0, bitrate=1_000_000, watchdog_ms=500,
                         reply_timeout_s=0.2) as arm:
        arm.enable()
        exchanges = []
        for _ in range(20):
            arm.write(np.zeros(5))
            start = time.perf_counter()
            arm.read()
            exchanges.append(time.perf_counter() - start)
    assert min(exchanges) >= wire_s, (min(exchanges), wire_s)


@pytest.mark.lockstep
def test_trace_reads_back_with_python_can_and_counts_the_frames(tmp_path: Path) -> None:
    """Every frame of a lock-step run in an .asc and a .blf: per period 5 RPDOs, a SYNC and
    10 TPDOs, the gripper's 2 TPDOs every 10th SYNC and its RPDO at enable (docs/can.md's bus
    load), and the SDO configuration at open."""
    config = default_config().override(duration_s=0.5)
    for name in ("bus.asc", "bus.blf"):
        path = tmp_path / name
        with drives(config, lockstep=True) as (_, url), \
                lockstep_arm(url, config, trace=str(path)) as arm:
            summary = run_experiment(config, arm).summary
        assert summary["stop_reason"] == "completed"
        frames = list(can.LogReader(str(path)))
        kinds = Counter(frame_kind(f.arbitration_id) for f in frames)
        gripper = Counter(frame_kind(f.arbitration_id) for f in frames
                          if f.arbitration_id & 0x7F == 6 and f.arbitration_id != 0x80)
        syncs = kinds["SYNC"]
        # every SYNC but the first (at open) and the one that read after enabling has RPDOs
        assert syncs >= summary["cycles"] and kinds["TPDO"] - gripper["TPDO"] == 10 * syncs
        assert gripper["TPDO"] == 2 * (syncs // 10)
        assert kinds["RPDO"] - gripper["RPDO"] == 5 * (syncs - 1) and gripper["RPDO"] == 1
        assert kinds["SDO request"] == kinds["SDO response"] > 50
        assert sum(not f.is_rx for f in frames) == syncs + kinds["RPDO"] + kinds["SDO request"] \
            + kinds["NMT"]
        # and python-can's player replays it, frame by frame (-v prints each it sends)
        replay = subprocess.run([sys.executable, "-m", "can.player", "-v", "-i", "virtual",
                                 "-c", "replay", "--ignore-timestamps", "-g", "0", str(path)],
                                capture_output=True, text=True, timeout=120)
        assert replay.returncode == 0, replay.stderr
        assert sum(line.startswith("Timestamp:") for line in replay.stdout.splitlines()) \
            == len(frames)


def frame_kind(cob_id: int) -> str:
    function = cob_id & 0x780
    return {0x000: "NMT", 0x080: "SYNC" if cob_id == 0x80 else "EMCY", 0x180: "TPDO",
            0x280: "TPDO", 0x200: "RPDO", 0x580: "SDO response", 0x600: "SDO request",
            0x700: "heartbeat"}.get(function, "other")


@pytest.mark.lockstep
def test_the_robot_file_and_the_drives_must_agree(tmp_path: Path) -> None:
    from autarep_hw import load_robot
    robot = tmp_path / "arm.toml"
    text = Path(load_robot("autarep").source).read_text()
    with drives(lockstep=True) as (emulated, url):
        robot.write_text(text.replace("torque_limit = 20.0", "torque_limit = 25.0", 1))
        with pytest.raises(ConfigError, match=r"node 2 \(shoulder\): the drive clips torque at "
                           r"20 N·m .*torque_limit is 25 N·m"):
            open_backend(url, robot=str(robot))
        robot.write_text(text.replace("encoder_counts_per_rev = 307200",
                                      "encoder_counts_per_rev = 4096", 1))
        with pytest.raises(ConfigError, match=r"node 1 \(waist\): the drive counts 307200 per "
                           r"revolution, the robot file 4096"):
            open_backend(url, robot=str(robot))
        with pytest.raises(ConfigError, match=r"node 7 \(wrist_roll\) does not answer"):
            open_backend(url, node_ids=[1, 2, 3, 4, 7])
        # another profile (0x191 = 401, I/O modules) answering on node 2: refused as it is
        emulated.drives[1].node.data_store.setdefault(d.DEVICE_TYPE, {})[0] = \
            (0x00020191).to_bytes(4, "little")
        with pytest.raises(ConfigError, match=r"node 2 \(shoulder\) is not a CiA 402 drive "
                           r"\(device type 0x00020191\)"):
            open_backend(url)


@pytest.mark.lockstep
def test_bad_can_urls_and_options_are_one_line_errors() -> None:
    cases = [
        (["run", "--backend", "can:nosuchbus:can0"], "unknown python-can interface 'nosuchbus'"),
        (["run", "--backend", "can:virtual"], "give an interface and a channel"),
        (["run", "--backend", "can:", "--emulate"], "give a python-can interface and a channel"),
        (["run", "--backend", "can:socketcan:can0"],
         "rate_hz 1000 does not fit the bus: one period of 5 drives and the gripper is 1703 "
         "bits at worst, so 1000000 bit/s carries at most 587 Hz"),
        (["run", "--backend", "can:virtual:x", "--node-ids", "1,2,3"],
         "node_ids must be 5 distinct integers"),
        (["run", "--backend", "sim", "--trace", "x.asc"], "--trace needs --backend can"),
        (["run", "--backend", "can:virtual:x", "--emulate", "--trace", "bus.nope"],
         "trace file 'bus.nope'"),
    ]
    for args, expected in cases:
        out = subprocess.run([sys.executable, "-m", "autarep_hw.faces.cli", *args],
                             capture_output=True, text=True, timeout=60)
        assert out.returncode == 2, (args, out.stdout, out.stderr)
        assert expected in out.stderr and len(out.stderr.strip().splitlines()) == 1, out.stderr


def test_one_command_run_on_emulated_drives_with_a_trace(tmp_path: Path) -> None:
    """``autarep run --backend can:virtual:arm --emulate --trace bus.asc``: the done-when of
    the CAN backend, shortened; a 500 ms deadline so a stall of this machine is not a fault
    (the deadline has its own test)."""
    trace = tmp_path / "bus.asc"
    out = subprocess.run([sys.executable, "-m", "autarep_hw.faces.cli", "run", "--backend",
                          "can:virtual:arm", "--emulate", "--watchdog-ms", "500", "--trace",
                          str(trace), "--duration", "1.5", "--controller", "pbc", "--out",
                          str(tmp_path / "out")], capture_output=True, text=True, timeout=120)
    assert out.returncode in (0, 3), out.stdout + out.stderr
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["backend"] == "can:virtual:arm"
    assert "5 emulated CiA 402 drives on virtual channel 'arm'" in out.stdout
    syncs = sum(frame.arbitration_id == 0x80 for frame in can.LogReader(str(trace)))
    assert syncs >= summary["cycles"] > 0


@pytest.mark.lockstep
def test_the_gripper_drive_grasps_with_the_force_set_and_reports_it() -> None:
    """Node 6, CiA 402 in cyclic synchronous position: a 30 mm object closed on with 12 N
    (0x6072 over SDO): the opening (0x6064, µm) stops at 26 mm, the force from the motor
    current (0x6077, ‰ of the 30 N stall force) within 10 % of the set one; opened again. A
    bus without a gripper drive: None in JointState with gripper_node_id=0, a one-line error
    naming node 6 without it."""
    config = from_dict({"plant": {"gripper_object_width_m": 0.03}}, "<grip>")
    with drives(config, lockstep=True) as (emulated, url), \
            lockstep_arm(url, config) as arm:
        arm.enable()
        arm.set_gripper(0.0, force_n=12.0)
        for _ in range(3000):
            arm.write(config.robot.gravity(arm.read().q))
        held = arm.read()
        assert held.gripper_opening_m == pytest.approx(0.03 - 12.0 / 3000, abs=0.5e-3)
        assert held.gripper_force_n == pytest.approx(12.0, rel=0.1)
        assert emulated.plant.gripper.contact_force() == pytest.approx(12.0, rel=0.1)
        arm.set_gripper(1.0)
        for _ in range(2000):
            arm.write(config.robot.gravity(arm.read().q))
        assert arm.read().gripper_opening_m == pytest.approx(0.06, abs=0.2e-3)
    with drives(config, lockstep=True, gripper_node_id=None) as (_, url):
        with lockstep_arm(url, config, gripper_node_id=0) as arm:
            assert arm.read().gripper_opening_m is None and arm.read().gripper_force_n is None
            with pytest.raises(DeviceFaultError, match="no gripper drive on this bus"):
                arm.set_gripper(0.5)
        with pytest.raises(ConfigError, match=r"node 6 \(gripper\) does not answer.*"
                                              r"gripper_node_id=0"):
            lockstep_arm(url, config)
    with pytest.raises(ConfigError, match="gripper_node_id must be 0"):
        open_backend("can:virtual:x", gripper_node_id=3)


@pytest.mark.lockstep
def test_cia402_state_machine_and_units() -> None:
    state = "switch on disabled"
    for word, expected in ((d.SHUTDOWN, "ready to switch on"), (d.SWITCH_ON, "switched on"),
                           (d.ENABLE_OPERATION, "operation enabled"),
                           (d.SHUTDOWN, "ready to switch on"),
                           (d.DISABLE_VOLTAGE, "switch on disabled")):
        state = d.next_state(state, word)
        assert state == expected
    assert d.next_state("switch on disabled", d.ENABLE_OPERATION) is None     # no skipping
    assert d.next_state("fault", d.ENABLE_OPERATION) is None
    assert d.next_state("fault", d.FAULT_RESET) == "switch on disabled"
    assert d.next_state("operation enabled", 0x02) == "quick stop active"
    for name, word in d.STATUSWORD_OF.items():
        assert d.state_name(word | d.REMOTE) == name
    assert d.state_name(0x0627) == "operation enabled"
    assert d.error_meaning(0x2310) == "continuous over-current"
    assert d.error_meaning(0x2399) == "current" and d.error_meaning(0x8199) == "communication"
    # one period of 5 drives: 5 × (79 + 111 + 79) + 47 bits, 1392; at worst with stuff bits 1680
    assert d.period_bits(5) == 1392 and d.period_bits(5, worst_case=True) == 1680
    assert int(d.max_rate_hz(5, 1_000_000)) == 595
    # the gripper's TPDOs (111 + 79 bits, 145 + 103 at worst) every 10th period: 19 on average
    assert d.period_bits(5, False, True, 10) == 1411 and d.period_bits(5, True, True, 10) == 1703
    assert int(d.max_rate_hz(5, 1_000_000, True, 10)) == 587


def test_a_drive_without_the_emulators_manufacturer_object_opens_and_runs() -> None:
    """A CiA 402 drive written from CiA 301/402 alone (another vendor ID, no 0x2000: an SDO read
    of it aborts 0x06020000) is opened and run on its own clock: the host never reads a
    manufacturer object of a drive that is not the emulator's (docs/can.md)."""
    config = default_config().override(duration_s=0.3)
    with drives(config, vendor_id=0x0000_0195, lockstep=True) as (emulated, url):
        assert d.LOCKSTEP_EMULATION not in emulated.drives[0].node.object_dictionary
        with open_backend(url, robot=config.robot, rate_hz=config.rate_hz, watchdog_ms=500,
                          reply_timeout_s=0.2) as arm:
            assert not arm.lockstep                      # a real drive: the wall clock's time
            summary = run_experiment(tolerant(config), arm).summary
    assert summary["stop_reason"] == "completed", summary["message"]


@pytest.mark.lockstep
def test_the_drives_serial_numbers_are_the_arms_id() -> None:
    """0x1018's vendor ID and serial number of every joint's drive key a latched stop."""
    serials = (11, 12, 13, 14, 15, 16)
    with drives(lockstep=True, serial_numbers=serials) as (_, url), lockstep_arm(url) as arm:
        assert arm.arm_id == "can-" + "-".join(f"{d.EMULATOR_VENDOR_ID:08x}.{s:08x}"
                                                for s in serials[:5])
    with drives(lockstep=True, serial_numbers=(0,) * 6) as (_, url), lockstep_arm(url) as arm:
        assert arm.arm_id is None                        # none reported: the URL keys it
