"""Emulated CiA 402 servo drives, one per joint of the simulated arm, on a python-can bus in this
process (``virtual``: python-can's in-process bus; any other interface works too).

Each drive is a canopen ``LocalNode`` with the object dictionary of ``drivers/cia402_servo.eds``:
SDO server, NMT slave with heartbeat producer, EMCY producer, the PDOs as the host maps them
(read back from the dictionary on NMT start), the 402 state machine on the controlword. The
drives share one arm (the joints are coupled). In real time (the default) the arm advances on
the wall clock under the torques in effect: up to each SYNC, where the drives latch their
counters and send the TPDOs, and up to each RPDO, whose torque takes effect as it arrives when
the RPDO is event-driven (transmission type 254/255, as the host maps it) or at the next SYNC
when it is synchronous. In lock-step each SYNC advances the arm exactly one period, then the
sample goes out (deterministic tests; 0x2000 = 1 tells the host). The arm moves only while
every drive is in "operation enabled"; otherwise the brakes hold it (``brake=False``: it falls,
unpowered).

The gripper's drive (node 6 unless told, ``gripper_node_id=None``: none) has the dictionary of
``drivers/cia402_gripper.eds``: cyclic synchronous position of the plant's gripper (its opening
in µm, its closing force per mille of the stall force, 0x6072 the grasp force), powered while
it and the joints' drives are in "operation enabled".

In lock-step the drives' heartbeats keep the lock-step clock too (``LockstepHeartbeats``): one
every producer time of the arm's time, sent at the SYNC on which it falls due, so that a host
or a machine slower than the wall clock sees the same bus as a fast one.

In real time each drive watches its RPDO's deadline (0x1400 sub 5, set by the host): no RPDO
for that long while enabled is a fault, EMCY 0x8250. Faults can be injected
(``CanFaultInjection``): a node that goes silent, stops its heartbeat, raises a fault with an
EMCY code, drops TPDOs, or refuses to enable.
"""

from __future__ import annotations

import math
import os
import threading
import time
from dataclasses import dataclass
from functools import partial
from types import TracebackType
from typing import Any

import canopen
import numpy as np
from canopen.objectdictionary import ODVariable
from canopen.pdo import PdoMap
from canopen.sdo import SdoAbortedError

from autarep_hw.config import ExperimentConfig
from autarep_hw.drivers import cia402 as d
from autarep_hw.drivers.can_backend import DEFAULT_GRIPPER_NODE_ID, DEFAULT_NODE_IDS, maps_of
from autarep_hw.sim_backend.plant import AppliedTorqueMean, build_plant

WATCH_PERIOD_S = 0.005            # how often a real-time drive checks its RPDO deadline
ABORT_VALUE_RANGE = 0x06090030    # SDO abort: value range of parameter exceeded


def sent_at(timestamp: float | None) -> float:
    """When a frame with the bus's ``timestamp`` [s, wall clock] was sent, on the monotonic
    clock: a drive acts on a frame as it arrives, and on a real bus it arrives as it is sent;
    this thread may run later (the loop beside it holds the interpreter), so the arm is
    advanced to the frame's time, not to the time its callback runs."""
    now = time.monotonic()
    return now if timestamp is None else now - max(0.0, time.time() - timestamp)


@dataclass(frozen=True)
class CanFaultInjection:
    """What to break, on request: ``node`` (a node ID) is the one that fails; times in seconds
    of the drives' clock (the wall clock since start, or the periods of lock-step)."""

    node: int = 3
    silent_after_s: float | None = None      # the node answers nothing any more (hung)
    heartbeat_stop_after_s: float | None = None   # only its heartbeat stops
    fault_after_s: float | None = None       # it faults and sends EMCY error_code
    error_code: int = 0x2310                 # continuous over-current
    drop_rate: float = 0.0                   # every drive's TPDOs lost at this rate
    refuse_enable: bool = False              # no DC-link voltage: it stays switch on disabled


class LockstepHeartbeats:
    """The drives' NMT heartbeat producers on the lock-step clock. canopen's ``NmtSlave`` sends
    its heartbeat through ``network.send_periodic`` (a thread on the wall clock); in lock-step
    each drive's NMT slave gets this object as its network: ``send_message`` goes to the bus as
    it is, ``send_periodic`` sends its frame at once, as a producer starts, and then ``tick``
    sends it again every period of the arm's time [s] (called on each SYNC)."""

    def __init__(self, network: canopen.Network) -> None:
        self.network = network
        self.t = 0.0                                   # the arm's time at the last tick [s]
        self._tasks: list[_LockstepHeartbeat] = []

    def send_message(self, can_id: int, data: bytes | bytearray | list[int]) -> None:
        self.network.send_message(can_id, bytes(data))

    def send_periodic(self, can_id: int, data: bytes | bytearray | list[int],
                      period: float) -> _LockstepHeartbeat:
        task = _LockstepHeartbeat(self, can_id, bytes(data), period, self.t + period)
        self._tasks.append(task)
        self.network.send_message(can_id, task.data)
        return task

    def tick(self, t: float) -> None:
        """The arm's time is now t [s]: send every heartbeat that fell due."""
        self.t = t
        for task in list(self._tasks):
            if t >= task.due - 1e-9:
                task.due += task.period
                self.network.send_message(task.can_id, task.data)

    def remove(self, task: _LockstepHeartbeat) -> None:
        if task in self._tasks:
            self._tasks.remove(task)


@dataclass
class _LockstepHeartbeat:
    """One producer (the interface of python-can's periodic task that ``NmtSlave`` uses)."""

    beats: LockstepHeartbeats
    can_id: int
    data: bytes
    period: float                                      # [s] of the arm's time
    due: float                                         # the next one [s]

    def update(self, data: bytes | bytearray | list[int]) -> None:
        self.data = bytes(data)

    def stop(self) -> None:
        self.beats.remove(self)


class _Drive:
    """One joint's drive: its node, its 402 state and what it last received."""

    def __init__(self, node: canopen.LocalNode, joint: int) -> None:
        self.node = node
        self.joint = joint
        self.state = "switch on disabled"
        self.error_code = 0
        self.target_permille = 0
        self.target_um = 0                         # the gripper's opening set-point
        self.new_rpdo = False                      # a synchronous RPDO waits for SYNC
        self.rpdo_on_sync = False                  # its transmission type is 0 … 240
        self.last_rpdo = time.monotonic()
        self.silent = False
        self.controlword: int | None = None        # of the last RPDO, applied on SYNC
        self.deadline_s = 0.0                      # for the next RPDO while enabled (0: none)
        self.fault_fired = False                   # the injected fault happened
        self.tpdo_layouts: list[tuple[int, int, Any, tuple[int, ...]]] = []   # cob, every, …
        self.rpdo_layout: tuple[Any, tuple[int, ...]] | None = None


class EmulatedDrives:
    def __init__(self, config: ExperimentConfig, channel: str, *, interface: str = "virtual",
                 node_ids: tuple[int, ...] = DEFAULT_NODE_IDS, lockstep: bool = False,
                 faults: CanFaultInjection | None = None, brake: bool = True,
                 bitrate: int | None = None,
                 gripper_node_id: int | None = DEFAULT_GRIPPER_NODE_ID,
                 vendor_id: int = d.EMULATOR_VENDOR_ID,
                 serial_numbers: tuple[int, ...] | None = None) -> None:
        """``bitrate`` [bit/s]: frames take their time on the wire (``_arrival``); None: an
        ideal bus, every frame there as it is sent. ``vendor_id`` (0x1018:1): the emulator's
        own, or another to stand in for a drive written from CiA 301/402 alone — then its
        dictionary has no manufacturer object 0x2000 (an SDO read of it aborts 0x06020000) and
        it runs on its own clock. ``serial_numbers`` (0x1018:4, one per drive): default fresh
        random ones per process, as every drive has its own."""
        robot = config.robot
        self.plant = build_plant(robot, config.doc.get("plant"), config.doc.get("disturbance"),
                                 config.source)
        self.n = robot.nq
        self.dt = 1.0 / config.rate_hz
        self.vendor_id = vendor_id
        self.lockstep = lockstep and vendor_id == d.EMULATOR_VENDOR_ID
        self.brake = brake
        self.faults = faults or CanFaultInjection()
        self.rng = np.random.default_rng(self.plant.params.seed + 2)
        drives = len(node_ids) + (gripper_node_id is not None)
        self._serials = (serial_numbers if serial_numbers is not None else
                         tuple(int.from_bytes(os.urandom(4), "little") | 1
                               for _ in range(drives)))
        counts = self.plant.params.encoder_counts_per_rev.copy()
        self.counts_per_rev = np.where(counts > 0, counts, robot.drive.encoder_counts_per_rev)
        self.rated_mnm = np.round(self.plant.torque_limit * 1000.0).astype(int)
        self.tau = np.zeros(self.n)             # the torques in effect [N·m]
        # torque actual (0x6077): the mean the motors gave between the last two SYNCs, as a
        # drive's filtered current is
        self.torque_actual = np.zeros(self.n)
        self._applied = AppliedTorqueMean(self.n)
        self.bitrate = bitrate
        self._bus_free_at = 0.0                  # [s, monotonic] when the wire is free again
        self.syncs = 0
        self._lock = threading.RLock()
        self._stopped = threading.Event()
        self.start = time.monotonic()
        self.network = canopen.Network()
        self.network.connect(interface=interface, channel=channel)
        self._heartbeats = LockstepHeartbeats(self.network) if self.lockstep else None
        self.drives = [_Drive(self._node(nid, k, robot), k) for k, nid in enumerate(node_ids)]
        if gripper_node_id:
            self.drives.append(_Drive(self._gripper_node(gripper_node_id), self.n))
        self.network.subscribe(0x80, self._on_sync)
        self.network.subscribe(0, self._on_nmt)
        for drive in self.drives:
            drive.node.nmt.send_command(0x81)          # boot-up, then pre-operational
            drive.node.nmt.send_command(0x80)
        self._watch = None
        if not lockstep:
            self._watch = threading.Thread(target=self._watch_deadlines, daemon=True,
                                           name="emulated drives' deadlines")
            self._watch.start()

    def _node(self, nid: int, k: int, robot: Any) -> canopen.LocalNode:
        """Joint k's drive: encoder increments per revolution through its gear, rated torque."""
        gear = robot.drive.gear_ratio
        ratio = int(gear[k]) if gear is not None and gear[k] >= 1 else 1
        counts = int(self.counts_per_rev[k])
        if counts % ratio:
            ratio = 1
        return self._local_node(nid, k, d.EDS_FILE, {
            (d.ENCODER_RESOLUTION, 1): counts // ratio, (d.ENCODER_RESOLUTION, 2): 1,
            (d.GEAR_RATIO, 1): ratio, (d.GEAR_RATIO, 2): 1,
            (d.RATED_TORQUE, 0): int(self.rated_mnm[k]), (d.MAX_TORQUE, 0): 1000})

    def _gripper_node(self, nid: int) -> canopen.LocalNode:
        """The gripper's drive, index ``self.n``: positions in µm, forces in ‰ of the stall
        force (its rated force, mN)."""
        gripper = self.plant.gripper
        self.stall_mn = round(gripper.params.stall_force_n * 1000)
        self.full_um = round(gripper.params.max_opening_m * 1e6)
        return self._local_node(nid, self.n, d.GRIPPER_EDS_FILE, {
            (d.RATED_TORQUE, 0): self.stall_mn,
            (d.MAX_TORQUE, 0): round(gripper.force_limit_n * 1e6 / self.stall_mn),
            (d.SOFTWARE_POSITION_LIMIT, 1): 0, (d.SOFTWARE_POSITION_LIMIT, 2): self.full_um})

    def _local_node(self, nid: int, k: int, eds: str,
                    facts: dict[tuple[int, int], int]) -> canopen.LocalNode:
        """Drive k's node from ``eds`` with ``facts`` ((index, sub) → value) and the lock-step
        flag in its dictionary, its live objects read and its writes handled here."""
        node = self.network.create_node(nid, eds)
        if self._heartbeats is not None:
            node.nmt.network = self._heartbeats    # type: ignore[assignment]
        own = {(d.IDENTITY, 1): self.vendor_id, (d.IDENTITY, 4): self._serials[k]}
        if self.vendor_id == d.EMULATOR_VENDOR_ID:
            own[(d.LOCKSTEP_EMULATION, 0)] = int(self.lockstep)
        else:
            del node.object_dictionary[d.LOCKSTEP_EMULATION]
        for (index, sub), value in {**facts, **own}.items():
            entry = node.object_dictionary[index]
            od = entry if isinstance(entry, ODVariable) else entry[sub]
            node.data_store.setdefault(index, {})[sub] = od.encode_raw(value)
        node.add_read_callback(lambda index, subindex, od: self._live_value(k, index))
        node.add_write_callback(lambda index, subindex, od, data:
                                self._on_write(k, index, od, data))
        return node

    # -- the dictionary's live objects -----------------------------------------------------
    def statusword(self, k: int) -> int:
        drive = self.drives[k]
        word = d.STATUSWORD_OF[drive.state] | d.REMOTE
        if drive.state in ("ready to switch on", "switched on", "operation enabled"):
            word |= d.VOLTAGE_ENABLED
        return word

    def _sample(self) -> tuple[np.ndarray, np.ndarray]:
        """Encoder counts and velocities [increments, increments/s] of every joint now."""
        per_rad = self.counts_per_rev / (2 * math.pi)
        counts = np.floor(self.plant.encoder_angle() * per_rad + 1e-6).astype(np.int64)
        return counts, np.round(self.plant.params.direction * self.plant.v * per_rad)

    def _values(self, k: int, sample: tuple[np.ndarray, np.ndarray]) -> dict[int, int]:
        """The live objects of drive k as the host reads them (SDO or TPDO), with the joints'
        ``sample`` (``_sample``)."""
        drive = self.drives[k]
        if k == self.n:                                   # the gripper
            gripper = self.plant.gripper
            return {d.STATUSWORD: self.statusword(k),
                    d.POSITION_ACTUAL: round(gripper.opening_m * 1e6),
                    d.VELOCITY_ACTUAL: round(gripper.rate_m_s * 1e6),
                    d.TORQUE_ACTUAL: round(gripper.force_n * 1e6 / self.stall_mn),
                    d.MODES_OF_OPERATION_DISPLAY: d.CYCLIC_SYNCHRONOUS_POSITION,
                    0x603F: drive.error_code, 0x1001: 0x01 if drive.error_code else 0}
        counts, velocity = int(sample[0][k]), int(sample[1][k])
        return {
            d.STATUSWORD: self.statusword(k),
            d.POSITION_ACTUAL: (counts + 2**31) % 2**32 - 2**31,
            d.VELOCITY_ACTUAL: velocity,
            d.TORQUE_ACTUAL: round(self.torque_actual[k] * 1e6 / self.rated_mnm[k]),
            d.MODES_OF_OPERATION_DISPLAY: d.CYCLIC_SYNCHRONOUS_TORQUE,
            0x603F: drive.error_code, 0x1001: 0x01 if drive.error_code else 0}

    def _live_value(self, k: int, index: int) -> int | None:
        if self.drives[k].silent or index not in (d.STATUSWORD, d.POSITION_ACTUAL,
                                                   d.VELOCITY_ACTUAL, d.TORQUE_ACTUAL,
                                                   d.MODES_OF_OPERATION_DISPLAY, 0x603F, 0x1001):
            return None
        with self._lock:
            return self._values(k, self._sample())[index]

    def _on_write(self, k: int, index: int, od: Any, data: bytes) -> None:
        mode = d.CYCLIC_SYNCHRONOUS_POSITION if k == self.n else d.CYCLIC_SYNCHRONOUS_TORQUE
        if index == d.MODES_OF_OPERATION and od.decode_raw(data) != mode:
            raise SdoAbortedError(ABORT_VALUE_RANGE)
        if index == d.MAX_TORQUE and k == self.n:
            with self._lock:
                self.plant.gripper.set_force(od.decode_raw(data) * self.stall_mn / 1e6)
        if index == d.CONTROLWORD:
            with self._lock:
                self._command(k, od.decode_raw(data))

    def _command(self, k: int, controlword: int) -> None:
        """The 402 state machine of drive k on one controlword."""
        drive = self.drives[k]
        new = d.next_state(drive.state, controlword)
        if new is None or (self.faults.refuse_enable and self._failing(k)
                           and new == "ready to switch on"):
            return
        if new == "operation enabled" and drive.state != new:
            drive.target_permille = 0                # never resume an old set-point
            drive.last_rpdo = time.monotonic()
        if drive.state == "fault":
            drive.error_code = 0
            drive.node.emcy.reset()
        drive.state = new
        if k < self.n and (new != "operation enabled" or drive.target_permille == 0):
            self.tau[k] = 0.0

    def _failing(self, k: int) -> bool:
        return self.drives[k].node.id == self.faults.node

    # -- NMT and PDOs ------------------------------------------------------------------------
    def _on_nmt(self, can_id: int, data: bytearray, timestamp: float) -> None:
        """After the node's own NMT handling: on start, read the PDO mapping the host wrote."""
        for drive in self.drives:
            if data[1] in (0, drive.node.id) and data[0] == 0x01 and not drive.silent:
                self._configure_pdos(drive)

    def _configure_pdos(self, drive: _Drive) -> None:
        node = drive.node
        node.rpdo.read()
        node.tpdo.read()
        rpdo = maps_of(node.rpdo)[1]
        with self._lock:
            drive.tpdo_layouts = [(m.cob_id, m.trans_type, *d.pdo_layout(m))
                                  for m in maps_of(node.tpdo).values()
                                  if m.enabled and m.cob_id is not None
                                  and m.trans_type is not None and 1 <= m.trans_type <= 240]
            drive.rpdo_layout = d.pdo_layout(rpdo) if rpdo.enabled else None
            drive.rpdo_on_sync = rpdo.trans_type is not None and rpdo.trans_type <= 240
            drive.deadline_s = (rpdo.event_timer or 0) / 1000.0 if rpdo.enabled else 0.0
        if not rpdo.callbacks:
            rpdo.add_callback(partial(self._on_rpdo, drive))

    def _on_rpdo(self, drive: _Drive, rpdo: PdoMap) -> None:
        """An event-driven RPDO takes effect as it arrives (in real time the arm first advances
        to now under the torque before it); a synchronous one at the next SYNC."""
        if drive.rpdo_layout is None or drive.silent:
            return
        layout, indices = drive.rpdo_layout
        values = dict(zip(indices, layout.unpack(rpdo.data), strict=True))
        with self._lock:
            drive.last_rpdo = self._arrival(sent_at(rpdo.timestamp), len(rpdo.data))
            drive.target_permille = values.get(d.TARGET_TORQUE, 0)
            drive.target_um = values.get(d.TARGET_POSITION, 0)
            drive.controlword = values.get(d.CONTROLWORD)
            if drive.rpdo_on_sync:
                drive.new_rpdo = True
                return
            if not self.lockstep:
                self._catch_up(drive.last_rpdo)
            self._apply(drive)

    def _on_sync(self, can_id: int, data: bytearray, timestamp: float) -> None:
        """Sample every joint and send the TPDOs; synchronous RPDOs take effect (in lock-step
        first, and the arm advances one period before the sample)."""
        with self._lock:
            now = self._arrival(sent_at(timestamp), len(data))
            self.syncs += 1
            self._scheduled_faults(now)
            if self.lockstep:
                self._apply_synchronous()
                self._advance(self.dt)
            else:
                self._catch_up(now)
            self.torque_actual = self._applied.take(self.plant)
            sample = self._sample()
            frames = [(cob, layout.pack(*(values[i] for i in indices)))
                      for k, drive in enumerate(self.drives)
                      if not drive.silent and drive.node.nmt.state == "OPERATIONAL"
                      for values in (self._values(k, sample),)
                      for cob, every, layout, indices in drive.tpdo_layouts
                      if self.syncs % every == 0]
            if not self.lockstep:
                self._apply_synchronous()
            arrived = max([now, *(self._arrival(now, len(payload)) for _, payload in frames)])
        if self._heartbeats is not None:
            self._heartbeats.tick(self.plant.t)
        else:
            time.sleep(max(0.0, arrived - time.monotonic()))     # the TPDOs' time on the wire
        for cob, payload in frames:
            if self.faults.drop_rate and self.rng.random() < self.faults.drop_rate:
                continue
            self.network.send_message(cob, payload)

    def _arrival(self, sent: float, data_bytes: int) -> float:
        """When a frame of ``data_bytes`` sent at ``sent`` [s, monotonic] has crossed the bus:
        after the frames before it, at ``bitrate`` (its nominal length, docs/can.md); at once
        on an ideal bus. Only the period's frames are counted (SYNC, PDOs; heartbeats and SDO
        are a few per second)."""
        if self.bitrate is None:
            return sent
        self._bus_free_at = max(sent, self._bus_free_at) + d.frame_bits(data_bytes) / self.bitrate
        return self._bus_free_at

    def _apply_synchronous(self) -> None:
        for drive in self.drives:
            if drive.new_rpdo:
                drive.new_rpdo = False
                self._apply(drive)

    def _apply(self, drive: _Drive) -> None:
        """The last RPDO of ``drive`` takes effect: its controlword, then its torque (the
        gripper's: its opening set-point)."""
        k = drive.joint
        if drive.controlword is not None:
            self._command(k, drive.controlword)
        if k == self.n:
            if drive.state == "operation enabled":
                self.plant.gripper.command(min(max(drive.target_um / self.full_um, 0.0), 1.0))
            return
        self.tau[k] = (drive.target_permille * self.rated_mnm[k] / 1e6
                       if drive.state == "operation enabled" else 0.0)

    # -- the arm and its clock ---------------------------------------------------------------
    def _advance(self, dt: float) -> None:
        if all(drive.state == "operation enabled" for drive in self.drives[:self.n]):
            gripper_on = all(drive.state == "operation enabled" for drive in self.drives)
            self.plant.step(self.tau, dt, gripper_powered=gripper_on)
        elif self.brake:
            self.plant.hold(dt)
        else:
            self.plant.step(np.zeros(self.n), dt)
        self._applied.add(self.plant, dt)

    def _catch_up(self, now: float) -> None:
        """Real time: the arm advances to ``now`` in whole periods, then the remainder."""
        elapsed = now - self.start
        while self.plant.t + self.dt <= elapsed:
            self._advance(self.dt)
        if elapsed - self.plant.t > 1e-6:
            self._advance(elapsed - self.plant.t)

    def drive_time(self, now: float) -> float:
        """The drives' clock [s]: the wall clock since start, or the periods of lock-step."""
        return self.plant.t if self.lockstep else now - self.start

    def _fault(self, k: int, code: int) -> None:
        drive = self.drives[k]
        if drive.state == "fault":
            return
        drive.state, drive.error_code = "fault", code
        if k < self.n:
            self.tau[k] = 0.0
        drive.node.emcy.send(code, 0x01)

    def _scheduled_faults(self, now: float) -> None:
        f, t = self.faults, self.drive_time(now)
        for k, drive in enumerate(self.drives):
            if not self._failing(k):
                continue
            if f.fault_after_s is not None and t >= f.fault_after_s and not drive.fault_fired:
                drive.fault_fired = True
                self._fault(k, f.error_code)
            if f.heartbeat_stop_after_s is not None and t >= f.heartbeat_stop_after_s:
                drive.node.nmt.stop_heartbeat()
            if f.silent_after_s is not None and t >= f.silent_after_s and not drive.silent:
                drive.silent = True
                drive.node.nmt.stop_heartbeat()
                self.network.unsubscribe(drive.node.sdo.rx_cobid, drive.node.sdo.on_request)

    def _watch_deadlines(self) -> None:
        """Real time: a drive in operation whose RPDO is overdue faults (EMCY 0x8250)."""
        while not self._stopped.wait(WATCH_PERIOD_S):
            now = time.monotonic()
            with self._lock:
                self._scheduled_faults(now)
                for k, drive in enumerate(self.drives):
                    if (drive.deadline_s and drive.state == "operation enabled"
                            and now - drive.last_rpdo > drive.deadline_s):
                        self._catch_up(now)
                        self._fault(k, 0x8250)

    # -- lifetime ----------------------------------------------------------------------------
    def stop(self) -> None:
        self._stopped.set()
        if self._watch is not None:
            self._watch.join(timeout=1.0)
        for drive in self.drives:
            drive.node.nmt.stop_heartbeat()
        self.network.disconnect()

    def __enter__(self) -> EmulatedDrives:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.stop()
