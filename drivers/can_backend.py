"""``open_backend("can:<interface>:<channel>")``: one CiA 402 servo drive per joint over
CANopen (docs/can.md), with the ``canopen`` library on python-can.

On open: every node to NMT pre-operational; over SDO the checks (a CiA 402 drive that supports
cyclic synchronous torque; its encoder increments per joint revolution and its torque clip
against the robot file), mode of operation 10, the PDO mapping (RPDO1: controlword + target
torque, with the drive's deadline for it; TPDO1: position + velocity actual; TPDO2:
statusword + torque actual), the heartbeat producer time; then NMT operational and one SYNC
for the first state. A period: the first ``read`` after a ``write`` sends a SYNC (the drives
sample on it) and waits for the TPDOs it answers with; ``write`` sends one RPDO per drive,
which the drive applies as it arrives (event-driven, so the torque acts a computation after
its sample, not a period later). A period without all TPDOs is counted and the previous state
kept; ``max_missed`` in a row, or a drive whose heartbeat is older than
``heartbeat_timeout`` (in lock-step: that many seconds of SYNCs), raise LinkLostError. An EMCY
makes the state carry a fault naming the node, the error code and its meaning (the loop stops:
device_fault).

``enable``/``disable`` walk the 402 state machine over SDO (shutdown → switch on → enable
operation; fault reset first with ``clear_faults``); a drive that does not follow names its
node and its statusword. Units: 0x6071/0x6077 are per mille of the rated torque 0x6076;
position and velocity are in encoder increments, 0x608F × 0x6091 per joint revolution (raw
encoder angle; a calibration maps it to joint angles, as for every backend).

Time: in real time ``JointState.t`` is the host's clock when the SYNC went out (the drives
sample on it), taken before the send, whose duration is the sample's ``t_uncertainty_s`` (a
host preempted meanwhile sends it late, and the drives sample later than ``t``); against
emulated lock-step drives it is the SYNCs sent times the period. Emulated
drives are told apart by their identity object's vendor ID (0x1018:1, ``EMULATOR_VENDOR_ID``):
only then is their manufacturer object 0x2000 read (on a real drive the manufacturer area is
the vendor's own). Every object beyond CiA 301's mandatory ones is optional: present, it is
used; absent (SDO abort 0x06020000), a fallback (the robot file's counts per revolution for
0x608F/0x6091; the mode's display for 0x6502) or a one-line error naming the object and what
it is for. The arm's ID (``arm_id``, for latched stops) is the drives' vendor IDs and serial
numbers (0x1018:1, :4), where every joint's drive reports a serial number. The TPDOs carry no
SYNC count, so a TPDO later than a whole period is taken for the next period's: CANopen's
limit, counted nowhere; the reply timeout bounds it.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from dataclasses import replace
from functools import partial
from typing import Any, cast

import can
import canopen
import numpy as np
from canopen.pdo import PdoBase, PdoMap, PdoMaps
from canopen.sdo import SdoAbortedError, SdoCommunicationError

from autarep_hw import schema
from autarep_hw.backend import (
    REPLY_TIMEOUT_S,
    Backend,
    JointState,
    Status,
)
from autarep_hw.drivers import cia402 as d
from autarep_hw.errors import ConfigError, DeviceFaultError, LinkLostError
from autarep_hw.model import RobotModel, load_robot

# canopen also logs what it raises (an SDO timeout, an abort); without a handler configured
# Python would print that to stderr beside the one-line error this backend gives instead
logging.getLogger("canopen").addHandler(logging.NullHandler())

DEFAULT_NODE_IDS = (1, 2, 3, 4, 5)
DEFAULT_GRIPPER_NODE_ID = 6
GRIPPER_SYNC_EVERY = 10      # the gripper's TPDOs answer every 10th SYNC (it is slow)
DEFAULT_BITRATE = 1_000_000
FAULT_HINT = ("a drive is in fault; clear it with autarep run --clear-faults (clear_faults=True) "
              "after checking the arm")
STATE_WAIT_S = 0.2           # how long a drive may take for one step of the state machine
# How long the host waits for lock-step drives' TPDOs [s], unless told. Lock-step drives stand
# still while the host waits, so a wait that ends early only costs the period its sample — and
# a TPDO carries no SYNC count (unlike the serial protocol's sequence number), so one arriving
# after its wait ended can be taken for the next SYNC's. Only a stall of this machine makes
# them late (a 0.2 s SIGSTOP here timed out 3 waits of 6 against the serial backends' 0.1 s),
# so the wait is long; a test that injects lost TPDOs in lock-step says its own.
LOCKSTEP_TPDO_TIMEOUT_S = 1.0


class CanDrivesBackend(Backend):
    """Options: ``rate_hz`` (1000), ``node_ids`` (1–5, in joint order), ``bitrate`` (for the
    interface and the bus-load check; default 1 Mbit/s, none on ``virtual``), ``reply_timeout_s``
    (0.01, ``autarep_hw.backend.REPLY_TIMEOUT_S``; 1 s for lock-step drives,
    ``LOCKSTEP_TPDO_TIMEOUT_S``), ``max_missed``
    (3), ``heartbeat_ms`` (50; lost after 3×), ``watchdog_ms`` (30: the
    drives' deadline for the next RPDO), ``clear_faults`` (False), ``robot`` ("autarep"),
    ``eds`` (the drives' EDS; default ``drivers/cia402_servo.eds``), ``trace`` (a file: every
    frame, python-can's writer chosen by its extension, .asc .blf .log …),
    ``gripper_node_id`` (6: the gripper's CiA 402 drive, cyclic synchronous position; 0 or
    None: no gripper on the bus, JointState's gripper fields are None), ``gripper_eds``
    (default ``drivers/cia402_gripper.eds``)."""

    def __init__(self, address: str, *, rate_hz: float = 1000.0,
                 node_ids: list[int] | tuple[int, ...] | None = None, bitrate: int | None = None,
                 reply_timeout_s: float | None = None, max_missed: int = 3,
                 heartbeat_ms: int = 50,
                 watchdog_ms: int = 30, clear_faults: bool = False,
                 robot: RobotModel | str = "autarep", eds: str | None = None,
                 trace: str | None = None, gripper_node_id: int | None = DEFAULT_GRIPPER_NODE_ID,
                 gripper_eds: str | None = None) -> None:
        where = f"backend 'can:{address}'"
        model = robot if isinstance(robot, RobotModel) else load_robot(robot)
        super().__init__(f"can:{address}", model.joint_names, model.torque_limit,
                         schema.number(rate_hz, "rate_hz", where, positive=True))
        interface, _, channel = address.partition(":")
        if not interface or not channel:
            raise ConfigError(f"{where}: give an interface and a channel, e.g. "
                              "can:socketcan:can0 or can:virtual:arm")
        if interface not in can.VALID_INTERFACES:
            raise ConfigError(f"{where}: unknown python-can interface '{interface}' (available: "
                              f"{', '.join(sorted(can.VALID_INTERFACES))})")
        self.node_ids = _node_ids(node_ids, model, where)
        self.n = model.nq
        self.gripper_node_id = _gripper_node_id(gripper_node_id, self.node_ids, where)
        if bitrate is not None:
            bitrate = schema.integer(bitrate, "bitrate", where, minimum=10_000)
        if interface != "virtual" or bitrate is not None:
            _check_bus_load(self.rate_hz, len(self.node_ids), bitrate or DEFAULT_BITRATE,
                            self.gripper_node_id is not None, where)
        self._default_timeout = reply_timeout_s is None
        self.reply_timeout_s = (REPLY_TIMEOUT_S if reply_timeout_s is None else
                                schema.number(reply_timeout_s, "reply_timeout_s", where,
                                              positive=True))
        self.max_missed = schema.integer(max_missed, "max_missed", where, minimum=1)
        heartbeat_ms = schema.integer(heartbeat_ms, "heartbeat_ms", where, minimum=1)
        self.heartbeat_timeout_s = 3 * heartbeat_ms / 1000.0
        self.clear_faults = clear_faults
        self.missed = 0
        self.syncs = 0
        self._sync_send_s = 0.0        # how long the last SYNC's send took [s, host clock]
        self._sample_due = False           # a write since the last sample: the next read takes one
        self.counters_ = {"frames_sent": 0, "tpdos_received": 0, "timeouts": 0, "emcys": 0}
        self._gripper_target = 1.0         # the opening set-point: open, as at power-up
        self._gripper: tuple[PdoMap, PdoMap, PdoMap] | None = None   # its RPDO1, TPDO1, 2
        self._lock = threading.Lock()
        self._arrived: set[tuple[int, int]] = set()
        self._all_arrived = threading.Event()
        self._emcy: list[list[canopen.emcy.EmcyError]] = [
            [] for _ in range(self.n + (self.gripper_node_id is not None))]
        # (joint index, "rpdo" | TPDO number) → the frame's struct and its object indices
        self._layouts: dict[tuple[int, int | str], tuple[Any, tuple[int, ...]]] = {}
        self._pdos: list[tuple[PdoMap, PdoMap, PdoMap]] = []    # per joint: RPDO1, TPDO1, 2
        self._t0 = time.monotonic()
        if trace is None:
            self.network = canopen.Network()
        else:
            try:
                self.network = TracedNetwork(Trace(can.Logger(trace)))
            except (ValueError, OSError) as exc:
                raise ConfigError(f"{where}: trace file '{trace}': {exc}") from None
        bus_options: dict[str, Any] = {"interface": interface, "channel": channel}
        if bitrate is not None:
            bus_options["bitrate"] = bitrate
        try:
            self.network.connect(**bus_options)
        except (can.CanError, OSError, ValueError, ImportError) as exc:
            if isinstance(self.network, TracedNetwork):
                self.network.trace.stop()          # close the trace file
            raise ConfigError(f"{where}: cannot open the bus: {exc}") from None
        try:
            self._open(where, model, eds or d.EDS_FILE, gripper_eds or d.GRIPPER_EDS_FILE,
                       heartbeat_ms, schema.integer(watchdog_ms, "watchdog_ms", where,
                                                    minimum=1))
        except BaseException:
            self.network.disconnect()
            raise

    # -- open -------------------------------------------------------------------------------
    def _open(self, where: str, model: RobotModel, eds: str, gripper_eds: str,
              heartbeat_ms: int, watchdog_ms: int) -> None:
        """The joints' drives, then the gripper's: ``self.nodes`` holds them in that order."""
        drives = [(nid, eds) for nid in self.node_ids]
        if self.gripper_node_id is not None:
            drives.append((self.gripper_node_id, gripper_eds))
        self.nodes = []
        for nid, file in drives:
            try:
                self.nodes.append(self.network.add_node(nid, file))
            except (OSError, ValueError, KeyError) as exc:
                raise ConfigError(f"{where}: EDS '{file}': {exc}") from None
        for node in self.nodes:
            node.nmt.state = "PRE-OPERATIONAL"
        counts, rated, clip, lockstep, serials = [], [], [], [], []
        for k, node in enumerate(self.nodes[:self.n]):
            name = self._name(k)
            try:
                facts = _drive_facts(where, name, node, model, k)
                _check_drive(where, name, facts, model, k)       # before changing anything
                node.sdo[d.MODES_OF_OPERATION].raw = d.CYCLIC_SYNCHRONOUS_TORQUE
                mode = node.sdo[d.MODES_OF_OPERATION_DISPLAY].raw
                if mode != d.CYCLIC_SYNCHRONOUS_TORQUE:
                    raise ConfigError(f"{where}: {name} stays in mode of operation {mode}, not "
                                      "10 (cyclic synchronous torque)")
                self._pdos.append(self._map_pdos(k, node, d.RPDO1, 1, watchdog_ms))
                node.sdo[d.PRODUCER_HEARTBEAT_MS].raw = heartbeat_ms
            except SdoCommunicationError:
                raise ConfigError(f"{where}: {name} does not answer (SDO timeout): check its "
                                  "power, its node ID and the bitrate") from None
            except SdoAbortedError as exc:
                raise ConfigError(f"{where}: {name} refused the configuration: {exc}") from None
            counts.append(facts["counts_per_rev"])
            rated.append(facts["rated_nm"])
            clip.append(facts["clip_nm"])
            lockstep.append(facts["lockstep"])
            serials.append(facts["serial"])
        self.counts_per_rev = np.array(counts, dtype=float)
        self._rad_per_count = 2 * math.pi / self.counts_per_rev
        self.rated_nm = np.array(rated)
        self._max_permille = np.round(np.array(clip) / self.rated_nm * 1000.0)
        self.lockstep = all(lockstep)
        if all(serials):
            self.arm_id = "can-" + "-".join(serials)
        if self.gripper_node_id is not None:
            self._open_gripper(where, heartbeat_ms)
        if self.lockstep and self._default_timeout:
            self.reply_timeout_s = LOCKSTEP_TPDO_TIMEOUT_S
        for node in self.nodes:
            node.nmt.state = "OPERATIONAL"
        for k, node in enumerate(self.nodes):
            if self.lockstep and node.nmt.timestamp is not None:
                continue     # its first beat came with the producer time, the next on a SYNC
            try:
                node.nmt.wait_for_heartbeat(timeout=max(1.0, 3 * heartbeat_ms / 1000.0))
            except canopen.nmt.NmtError:
                raise ConfigError(f"{where}: {self._name(k)} sends no heartbeat "
                                  f"(producer time set to {heartbeat_ms} ms)") from None
        # lock-step: each node's last heartbeat (its bus time stamp) and the SYNC that saw it
        self._heartbeat_seen = [node.nmt.timestamp or 0.0 for node in self.nodes]
        self._heartbeat_sync = [self.syncs] * len(self.nodes)
        self._state = JointState(0.0, np.zeros(self.n), np.zeros(self.n))
        if not self._exchange():
            raise ConfigError(f"{where}: no TPDOs answer the first SYNC from "
                              f"{self._missing_names()}")

    def _open_gripper(self, where: str, heartbeat_ms: int) -> None:
        """The gripper's drive (the last of ``self.nodes``): a CiA 402 drive that offers cyclic
        synchronous position, its opening limits [µm] and rated force; its RPDO carries the
        opening set-point when it changes (no deadline: its own position loop holds it), its
        TPDOs answer every GRIPPER_SYNC_EVERY-th SYNC (the loop does not wait for them)."""
        k, node = self.n, self.nodes[self.n]
        name = self._name(k)
        sdo = node.sdo
        try:
            device_type = sdo[d.DEVICE_TYPE].raw
            modes = _optional(node, d.SUPPORTED_DRIVE_MODES)   # absent: mode 8 is read back
            if device_type & 0xFFFF != d.PROFILE_402 or (modes is not None
                                                         and not modes & d.CSP_SUPPORTED):
                shown = "absent" if modes is None else f"0x{modes:08X}"
                raise ConfigError(f"{where}: {name} is not a CiA 402 drive with cyclic "
                                  f"synchronous position (device type 0x{device_type:08X}, "
                                  f"supported drive modes {shown})")
            closed, fully_open = (sdo[d.SOFTWARE_POSITION_LIMIT][1].raw,
                                  sdo[d.SOFTWARE_POSITION_LIMIT][2].raw)
            if fully_open <= closed:
                raise ConfigError(f"{where}: {name}: its position limits (0x607D) are "
                                  f"[{closed}, {fully_open}] µm; the open one must be larger")
            self._gripper_limits_um = (int(closed), int(fully_open))
            self._gripper_rated_n = sdo[d.RATED_TORQUE].raw / 1000.0
            sdo[d.MODES_OF_OPERATION].raw = d.CYCLIC_SYNCHRONOUS_POSITION
            if sdo[d.MODES_OF_OPERATION_DISPLAY].raw != d.CYCLIC_SYNCHRONOUS_POSITION:
                raise ConfigError(f"{where}: {name} stays out of mode 8 (cyclic synchronous "
                                  "position)")
            self._gripper = self._map_pdos(k, node, d.GRIPPER_RPDO1, GRIPPER_SYNC_EVERY, None)
            sdo[d.PRODUCER_HEARTBEAT_MS].raw = heartbeat_ms
        except SdoCommunicationError:
            raise ConfigError(f"{where}: {name} does not answer (SDO timeout): check its power "
                              "and its node ID, or open without a gripper "
                              "(gripper_node_id=0, --gripper-node 0)") from None
        except SdoAbortedError as exc:
            raise ConfigError(f"{where}: {name} refused the configuration: {exc}") from None

    def _map_pdos(self, k: int, node: canopen.RemoteNode, rpdo: tuple[int, ...],
                  tpdo_every: int, watchdog_ms: int | None) -> tuple[PdoMap, PdoMap, PdoMap]:
        """The PDO layout of docs/can.md on node ``k`` (every other PDO of the drive off):
        RPDO1 of the objects ``rpdo``, event-driven, with ``watchdog_ms`` as the drive's
        deadline for it (None: none); TPDO1 and TPDO2 on every ``tpdo_every``-th SYNC, the
        joints' (every SYNC) counted as they arrive."""
        node.rpdo.read()
        node.tpdo.read()
        wanted = {("rpdo", 1): rpdo, ("tpdo", 1): d.TPDO1, ("tpdo", 2): d.TPDO2}
        rpdos, tpdos = maps_of(node.rpdo), maps_of(node.tpdo)
        missing = [f"{kind.upper()}{number}" for kind, number in wanted
                   if number not in (rpdos if kind == "rpdo" else tpdos)]
        if missing:
            raise ConfigError(f"{self.url}: {self._name(k)} has no {', '.join(missing)}")
        for kind, maps in (("rpdo", rpdos), ("tpdo", tpdos)):
            for number, pdo_map in maps.items():
                objects = wanted.get((kind, number))
                pdo_map.clear()
                pdo_map.enabled = objects is not None
                if objects is not None:
                    for index in objects:
                        pdo_map.add_variable(index)
                    # TPDOs synchronous (sampled on SYNC); the RPDO event-driven (applied as it
                    # arrives, not at the next SYNC: no period of delay; docs/can.md)
                    pdo_map.trans_type = tpdo_every if kind == "tpdo" else 255
                    if kind == "rpdo" and 5 in pdo_map.com_record.od:
                        pdo_map.event_timer = watchdog_ms or 0   # the drive's deadline for it
                    if kind == "tpdo" and k < self.n:
                        pdo_map.add_callback(self._tpdo_callback(k, number))
                pdo_map.save()
        self._layouts[(k, "rpdo")] = d.pdo_layout(rpdos[1])
        self._layouts[(k, 1)] = d.pdo_layout(tpdos[1])
        self._layouts[(k, 2)] = d.pdo_layout(tpdos[2])
        node.emcy.add_callback(partial(self._on_emcy, k))
        return rpdos[1], tpdos[1], tpdos[2]

    # -- the bus's threads ------------------------------------------------------------------
    def _tpdo_callback(self, k: int, number: int) -> Any:
        def arrived(_map: PdoMap) -> None:
            with self._lock:
                self._arrived.add((k, number))
                self.counters_["tpdos_received"] += 1
                if len(self._arrived) == 2 * self.n:
                    self._all_arrived.set()
        return arrived

    def _on_emcy(self, k: int, entry: canopen.emcy.EmcyError) -> None:
        with self._lock:
            self.counters_["emcys"] += 1
            if entry.code & 0xFF00 == 0:            # error reset
                self._emcy[k] = []
            else:
                self._emcy[k].append(entry)

    # -- one period -------------------------------------------------------------------------
    def _exchange(self) -> bool:
        """Send a SYNC and wait for every TPDO. True: the state is this SYNC's sample."""
        with self._lock:
            self._arrived.clear()
            self._all_arrived.clear()
        sent = time.monotonic()
        self._send(0x80, b"")
        self._sync_send_s = time.monotonic() - sent       # the sample may be that much later
        self.syncs += 1
        if not self._all_arrived.wait(self.reply_timeout_s):
            return False
        self._decode(self.syncs / self.rate_hz if self.lockstep else sent - self._t0)
        return True

    def _send(self, cob_id: int, data: bytes) -> None:
        try:
            self.network.send_message(cob_id, data)
        except can.CanError as exc:
            raise LinkLostError(f"{self.url}: send failed: {exc}") from exc
        self.counters_["frames_sent"] += 1

    def _decode(self, t: float) -> None:
        n = self.n
        counts, velocity, torque = np.zeros(n), np.zeros(n), np.zeros(n)
        faults: list[str] = []
        enabled = True
        opening_m = force_n = None
        drives = [*self._pdos, *([self._gripper] if self._gripper is not None else [])]
        for k, (_, tpdo1, tpdo2) in enumerate(drives):
            values = self._tpdo_values(k, tpdo1, tpdo2)
            if values is None:                      # the gripper's first TPDOs are still due
                continue
            if k < n:
                counts[k], velocity[k] = values[d.POSITION_ACTUAL], values[d.VELOCITY_ACTUAL]
                torque[k] = values[d.TORQUE_ACTUAL]
            else:
                closed_um = self._gripper_limits_um[0]
                opening_m = (values[d.POSITION_ACTUAL] - closed_um) * 1e-6
                force_n = values[d.TORQUE_ACTUAL] * self._gripper_rated_n / 1000.0
            status = values[d.STATUSWORD]
            state = d.state_name(status)
            # the joints' drives say whether the arm is enabled (the gripper's TPDOs come only
            # every GRIPPER_SYNC_EVERY-th SYNC: its statusword may be older); a fault counts
            enabled = enabled and (k == n or state == "operation enabled")
            with self._lock:
                emcys = list(self._emcy[k])
            for entry in emcys:
                faults.append(f"{self._name(k)}: EMCY 0x{entry.code:04X} "
                              f"({d.error_meaning(entry.code)})")
            if state in ("fault", "fault reaction active") and not emcys:
                faults.append(f"{self._name(k)}: {state} (statusword 0x{status:04X})")
        self._state = JointState(
            t, counts * self._rad_per_count, velocity * self._rad_per_count,
            Status(enabled=enabled, faults=tuple(faults), message=FAULT_HINT if faults else ""),
            torque * self.rated_nm / 1000.0, opening_m, force_n,
            0.0 if self.lockstep else self._sync_send_s)

    def _tpdo_values(self, k: int, tpdo1: PdoMap, tpdo2: PdoMap) -> dict[int, int] | None:
        """Drive k's last TPDO1 and TPDO2 by object index (None before both arrived)."""
        out: dict[int, int] = {}
        for number, tpdo in ((1, tpdo1), (2, tpdo2)):
            layout, indices = self._layouts[(k, number)]
            if tpdo.timestamp is None or len(tpdo.data) != layout.size:
                return None
            out.update(zip(indices, layout.unpack(tpdo.data), strict=True))
        return out

    def _check_link(self, complete: bool) -> None:
        if complete:
            self.missed = 0
        else:
            self.counters_["timeouts"] += 1
            self.missed += 1
            if self.missed >= self.max_missed:
                raise LinkLostError(f"{self.url}: no TPDO from {self._missing_names()} for "
                                    f"{self.missed} SYNCs in a row")
        now = time.time()
        for k in range(len(self.nodes)):
            age = self._heartbeat_age(k, now)
            if age > self.heartbeat_timeout_s:
                raise LinkLostError(f"{self.url}: {self._name(k)}: no heartbeat for "
                                    f"{age:.2f} s (the limit is {self.heartbeat_timeout_s:g} s)")

    def _heartbeat_age(self, k: int, now: float) -> float:
        """How long ago node k's last heartbeat came [s]: by the wall clock (``now``, the bus's
        clock), in lock-step by the SYNCs since the exchange that first saw it (the drives'
        heartbeats keep the lock-step clock there, EmulatedDrives)."""
        stamp = self.nodes[k].nmt.timestamp or 0.0
        if not self.lockstep:
            return now - stamp
        if stamp != self._heartbeat_seen[k]:
            self._heartbeat_seen[k], self._heartbeat_sync[k] = stamp, self.syncs
        return (self.syncs - self._heartbeat_sync[k]) / self.rate_hz

    def _missing_names(self) -> str:
        with self._lock:
            missing = {k for k in range(self.n)
                       if (k, 1) not in self._arrived or (k, 2) not in self._arrived}
        return ", ".join(self._name(k) for k in sorted(missing)) or "no node"

    def _name(self, k: int) -> str:
        if k == self.n:
            return f"node {self.gripper_node_id} (gripper)"
        return f"node {self.node_ids[k]} ({self.joint_names[k]})"

    # -- the state machine ------------------------------------------------------------------
    def _controlword(self, k: int, word: int) -> int:
        """Write the controlword over SDO and return the statusword once it settles."""
        node = self.nodes[k]
        try:
            node.sdo[d.CONTROLWORD].raw = word
            return int(node.sdo[d.STATUSWORD].raw)
        except SdoCommunicationError as exc:
            raise LinkLostError(f"{self.url}: {self._name(k)} does not answer: {exc}") from exc
        except SdoAbortedError as exc:
            raise DeviceFaultError(f"{self.url}: {self._name(k)} refused controlword "
                                   f"0x{word:04X}: {exc}") from exc

    def _walk(self, k: int, word: int, wanted: str, what: str) -> None:
        deadline = time.monotonic() + STATE_WAIT_S
        status = self._controlword(k, word)
        while d.state_name(status) != wanted and time.monotonic() < deadline:
            time.sleep(0.002)
            status = int(self.nodes[k].sdo[d.STATUSWORD].raw)
        if d.state_name(status) != wanted:
            raise DeviceFaultError(f"{self.url}: {self._name(k)} refused {what}: statusword "
                                   f"0x{status:04X} ({d.state_name(status)}), expected "
                                   f"{wanted}")

    def _enable(self) -> None:
        for k, node in enumerate(self.nodes):
            status = int(node.sdo[d.STATUSWORD].raw)
            if d.state_name(status) in ("fault", "fault reaction active"):
                if not self.clear_faults:
                    with self._lock:
                        codes = ", ".join(f"EMCY 0x{e.code:04X} ({d.error_meaning(e.code)})"
                                          for e in self._emcy[k])
                    raise DeviceFaultError(f"{self.url}: {self._name(k)} is in fault "
                                           f"(statusword 0x{status:04X}{'; ' if codes else ''}"
                                           f"{codes}): {FAULT_HINT}")
                self._controlword(k, d.DISABLE_VOLTAGE)
                self._walk(k, d.FAULT_RESET, "switch on disabled", "fault reset (the fault "
                           "persists: its cause is still there; check the arm)")
                with self._lock:
                    self._emcy[k] = []
            self._walk(k, d.SHUTDOWN, "ready to switch on", "shutdown (ready to switch on)")
            self._walk(k, d.SWITCH_ON, "switched on", "switch on")
            self._walk(k, d.ENABLE_OPERATION, "operation enabled", "enable operation")
        self._send_gripper_target()
        # in real time the arm moved while the drives were enabled: the next read is a sample
        # taken after it (with zero torque since, the drives' set-points are reset on enable);
        # in lock-step it stood still, and every statusword has just said "operation enabled"
        if self.lockstep:
            self._state = self._state._replace(status=Status(enabled=True))
        else:
            self._check_link(self._exchange())

    def _disable(self) -> None:
        silent = []
        for k in range(len(self.nodes)):
            try:
                self._controlword(k, d.SHUTDOWN)
            except LinkLostError:
                silent.append(self._name(k))
        if silent:
            raise LinkLostError(f"{self.url}: cannot disable {', '.join(silent)}: no answer")
        self._state = self._state._replace(status=replace(self._state.status, enabled=False))

    def _read(self) -> JointState:
        """The first read after a write takes the period's sample (SYNC, TPDOs); the reads
        after it, until the next write, return the same sample."""
        if self._sample_due:
            self._sample_due = False
            self._check_link(self._exchange())
        return self._state

    def _write(self, tau: np.ndarray) -> None:
        """One RPDO per drive; the drives apply it as it arrives (event-driven RPDO)."""
        permille = np.clip(np.round(tau / self.rated_nm * 1000.0), -self._max_permille,
                           self._max_permille)
        for k, (rpdo, _, _) in enumerate(self._pdos):
            layout, _ = self._layouts[(k, "rpdo")]
            assert rpdo.cob_id is not None
            self._send(rpdo.cob_id, layout.pack(d.ENABLE_OPERATION, int(permille[k])))
        self._sample_due = True

    def _set_gripper(self, opening: float, force_n: float | None) -> None:
        """The gripper drive's grasp force (0x6072 over SDO, per mille of its rated force) and
        opening set-point (its RPDO, sent now while enabled, else at the next enable). Without a
        gripper on the bus: nothing to command, DeviceFaultError."""
        if self._gripper is None:
            raise DeviceFaultError(f"{self.url}: no gripper drive on this bus (gripper_node_id "
                                   "is 0)")
        if force_n is not None:
            permille = min(max(round(force_n / self._gripper_rated_n * 1000.0), 1), 1000)
            try:
                self.nodes[self.n].sdo[d.MAX_TORQUE].raw = permille
            except SdoCommunicationError as exc:
                raise LinkLostError(f"{self.url}: {self._name(self.n)} does not answer: "
                                    f"{exc}") from exc
        self._gripper_target = opening
        if self.enabled:
            self._send_gripper_target()

    def _send_gripper_target(self) -> None:
        """The gripper's RPDO: enable operation and the opening set-point [µm]."""
        if self._gripper is None:
            return
        closed, fully_open = self._gripper_limits_um
        target = round(closed + self._gripper_target * (fully_open - closed))
        layout, _ = self._layouts[(self.n, "rpdo")]
        rpdo = self._gripper[0]
        assert rpdo.cob_id is not None
        self._send(rpdo.cob_id, layout.pack(d.ENABLE_OPERATION, target))

    def _close(self) -> None:
        self.network.disconnect()

    @property
    def replies_missing(self) -> bool:
        return self.missed > 0

    def counters(self) -> dict[str, int]:
        with self._lock:
            return dict(self.counters_)

    def __repr__(self) -> str:
        return f"CanDrivesBackend({self.url!r})"


class Trace(can.Listener):
    """A python-can writer (``can.Logger``) fed from two threads: the bus's notifier (the frames
    received) and the host's sends (``TracedNetwork``); one lock."""

    def __init__(self, writer: can.Listener) -> None:
        self.writer = writer
        self.lock = threading.Lock()

    def on_message_received(self, msg: can.Message) -> None:
        with self.lock:
            self.writer.on_message_received(msg)

    def stop(self) -> None:
        with self.lock:
            self.writer.stop()


class TracedNetwork(canopen.Network):
    """A canopen network that records every frame to a ``Trace``: the received ones as a
    listener of the bus, the sent ones from ``send_message`` (the override canopen provides
    for this), so no interface needs to echo the host's own frames back."""

    def __init__(self, trace: Trace) -> None:
        super().__init__()
        self.trace = trace
        self.listeners.append(cast(Any, trace))

    def send_message(self, can_id: int, data: bytes, remote: bool = False) -> None:
        super().send_message(can_id, data, remote)
        self.trace.on_message_received(can.Message(
            timestamp=time.time(), arbitration_id=can_id, data=bytes(data),
            is_remote_frame=remote, is_extended_id=can_id > 0x7FF, is_rx=False))


def maps_of(pdo: PdoBase) -> PdoMaps:
    """A node's RPDO or TPDO maps (canopen types them optional; a node always has them)."""
    assert pdo.map is not None
    return pdo.map


def _node_ids(node_ids: Any, model: RobotModel, where: str) -> tuple[int, ...]:
    ids = tuple(DEFAULT_NODE_IDS if node_ids is None else node_ids)
    if (len(ids) != model.nq or len(set(ids)) != len(ids)
            or not all(isinstance(i, int) and 1 <= i <= 127 for i in ids)):
        raise ConfigError(f"{where}: node_ids must be {model.nq} distinct integers in 1 … 127 "
                          f"(one per joint, in joint order), got {list(ids)}")
    return ids


def _gripper_node_id(value: Any, node_ids: tuple[int, ...], where: str) -> int | None:
    if value is None or value == 0:
        return None
    if not isinstance(value, int) or isinstance(value, bool) or not 1 <= value <= 127 \
            or value in node_ids:
        raise ConfigError(f"{where}: gripper_node_id must be 0 (no gripper) or a node ID in "
                          f"1 … 127 other than the joints' {list(node_ids)}, got {value!r}")
    return value


def _check_bus_load(rate_hz: float, drives: int, bitrate: int, gripper: bool,
                    where: str) -> None:
    limit = d.max_rate_hz(drives, bitrate, gripper, GRIPPER_SYNC_EVERY)
    if rate_hz > limit:
        bits = d.period_bits(drives, True, gripper, GRIPPER_SYNC_EVERY)
        raise ConfigError(
            f"{where}: rate_hz {rate_hz:g} does not fit the bus: one period of {drives} drives"
            f"{' and the gripper' if gripper else ''} is {bits:.0f} bits at worst, so {bitrate} "
            f"bit/s carries at most {math.floor(limit)} Hz (docs/can.md)")


def _optional(node: canopen.RemoteNode, index: int, sub: int | None = None) -> int | None:
    """An object the drive may not have: its value, or None where the drive answers that it
    does not exist (SDO abort 0x06020000 / 0x06090011)."""
    try:
        entry = node.sdo[index] if sub is None else node.sdo[index][sub]
        return int(entry.raw)
    except SdoAbortedError as exc:
        if exc.code in (d.OBJECT_DOES_NOT_EXIST, d.SUBINDEX_DOES_NOT_EXIST):
            return None
        raise


def _drive_facts(where: str, name: str, node: canopen.RemoteNode, model: RobotModel,
                 k: int) -> dict[str, Any]:
    """What the backend reads from drive k before using it (SDO): the mandatory objects of
    CiA 301 (0x1000, 0x1018:1) and those it cannot do without (rated and max torque); the rest
    optional, with a fallback (module docstring)."""
    sdo = node.sdo
    vendor = int(sdo[d.IDENTITY][1].raw)
    emulated = vendor == d.EMULATOR_VENDOR_ID
    lockstep = emulated and bool(_optional(node, d.LOCKSTEP_EMULATION))
    serial = _optional(node, d.IDENTITY, 4)
    rated_mnm, max_permille = _optional(node, d.RATED_TORQUE), _optional(node, d.MAX_TORQUE)
    for value, index, what in ((rated_mnm, d.RATED_TORQUE, "rated torque"),
                               (max_permille, d.MAX_TORQUE, "max torque")):
        if value is None:
            raise ConfigError(f"{where}: {name} has no object 0x{index:04X} ({what}): it is "
                              "needed to scale the torque and check the drive's clip against "
                              "the robot file")
    assert rated_mnm is not None and max_permille is not None
    resolution = (_optional(node, d.ENCODER_RESOLUTION, 1),
                  _optional(node, d.ENCODER_RESOLUTION, 2),
                  _optional(node, d.GEAR_RATIO, 1), _optional(node, d.GEAR_RATIO, 2))
    file_counts = float(model.drive.encoder_counts_per_rev[k])
    if None not in resolution:
        increments, motor_revs, gear_motor, gear_shaft = cast(tuple[int, int, int, int],
                                                              resolution)
        counts = (increments * gear_motor / (motor_revs * gear_shaft)
                  if motor_revs and gear_shaft else 0.0)
    elif file_counts > 0:
        counts = file_counts          # the drive does not say: the robot file's
    else:
        raise ConfigError(f"{where}: {name} has no 0x608F/0x6091 (encoder resolution, gear "
                          "ratio) to give its increments per joint revolution; give "
                          "encoder_counts_per_rev in the robot file")
    return {"device_type": sdo[d.DEVICE_TYPE].raw,
            "modes": _optional(node, d.SUPPORTED_DRIVE_MODES),
            "counts_per_rev": counts, "rated_nm": rated_mnm / 1000.0,
            "clip_nm": rated_mnm * max_permille / 1e6, "lockstep": lockstep,
            "serial": f"{vendor:08x}.{serial:08x}" if serial else None}


def _check_drive(where: str, name: str, facts: dict[str, Any], model: RobotModel,
                 k: int) -> None:
    """Refuse a drive that is not what the robot file describes (ConfigError naming it)."""
    if facts["device_type"] & 0xFFFF != d.PROFILE_402:
        raise ConfigError(f"{where}: {name} is not a CiA 402 drive (device type "
                          f"0x{facts['device_type']:08X})")
    if facts["modes"] is not None and not facts["modes"] & d.CST_SUPPORTED:
        raise ConfigError(f"{where}: {name} does not offer cyclic synchronous torque (mode 10; "
                          f"supported drive modes 0x{facts['modes']:08X})")
    counts, file_counts = facts["counts_per_rev"], int(model.drive.encoder_counts_per_rev[k])
    if counts <= 0 or counts != round(counts):
        raise ConfigError(f"{where}: {name}: 0x608F × 0x6091 give {counts:g} increments per "
                          "joint revolution; a whole positive number is needed")
    if file_counts > 0 and round(counts) != file_counts:
        raise ConfigError(f"{where}: {name}: the drive counts {round(counts)} per revolution, "
                          f"the robot file {file_counts}; make them agree")
    limit = float(model.torque_limit[k])
    if abs(facts["clip_nm"] - limit) > 0.5e-3:
        raise ConfigError(f"{where}: {name}: the drive clips torque at {facts['clip_nm']:g} N·m "
                          f"(rated torque × max torque), the robot file's torque_limit is "
                          f"{limit:g} N·m; make them agree")
