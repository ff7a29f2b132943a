"""``open_backend("serial:<port>")``: the servo-bridge board over pyserial (docs/protocol.md).

The port is opened with ``serial.serial_for_url`` so ``/dev/tty…``, ``loop://``, ``socket://…``
and ``spy://…`` all work. On open: Hello → Identity (a protocol version mismatch is a clear
error), SetWatchdog, Poll for the first state. Every ``write`` sends one Command and waits for
the State with the same sequence number; a missing reply is counted and the previous state kept;
``max_missed`` consecutive misses, or a port that goes away, raise LinkLostError. Counts become
radians with the counts-per-revolution of the handshake (raw encoder angle; calibration maps it
to joint angles when a calibration is applied). The reply timeout is two periods (at most 10 ms):
a lost frame costs the loop a period or two, not ten, and the board is lost when no reply came
for ``LINK_TIMEOUT_S`` (the board's own watchdog's default), however many periods that is.

Time: a State's ``time_us`` is when the board latched the counts, on the board's clock; the
driver unwraps it (u32 µs wraps every 71.6 min) into ``JointState.t`` [s], so the loop and the
velocity estimate use the board's own intervals. Each State also carries each drive's running
torque impulse ∫τ dt (from the motor currents: within a DC servo's speed envelope, not the
set-point); the difference between two samples' impulses over their interval is the mean torque
that acted between them, exact however many frames were lost, and goes to the observers as
``tau_applied``. A board without current sensing integrates its set-points instead (Identity
says so): that echo is no measurement, so the driver limits it to the robot file's drive
envelope at the measured speed, the torque a DC servo can give there. The gripper's opening and
force come with every State. The board latches a sample as each Command starts: that sample
is a period old when the loop computes the next Command from it, one period of sample-to-torque
delay. With ``sample_on_read`` (the default where the wire and the board's rate have room for
it: at 500 Hz, not at 1 kHz) the first ``read`` after a ``write`` Polls instead, so the period's
sample is taken as the period starts and the torque computed from it acts a computation and a
round trip later; the Command's State then only checks the link.
"""

from __future__ import annotations

import math
import time

import numpy as np
import serial

from autarep_hw import joint_loops, schema
from autarep_hw.backend import (
    LOCKSTEP_REPLY_TIMEOUT_S,
    REPLY_TIMEOUT_S,
    Backend,
    JointState,
    Status,
)
from autarep_hw.drivers import protocol as p
from autarep_hw.errors import ConfigError, DeviceFaultError, LinkLostError
from autarep_hw.model import RobotModel, load_robot
from autarep_hw.velocity import DEFAULT_CUTOFF_HZ, VelocityEstimator

BAUDRATE = p.BAUDRATE
# no reply for this long [s] and the board is lost (link_lost): the board's default watchdog, so
# host and board give up on each other together
LINK_TIMEOUT_S = p.DEFAULT_WATCHDOG_MS / 1000.0
LATCHED_HINT = ("a fault is latched on the bridge; clear it with autarep run --clear-faults "
                "(clear_faults=True) after checking the arm")


def check_identity(where: str, identity: p.Identity, model: RobotModel, rate_hz: float,
                   exchanges: int = 1) -> None:
    """Refuse a board that disagrees with the robot model (ConfigError naming the joint and both
    values): the joint count; the torque limit it clips to (to the mN·m the wire carries); the
    counts per revolution where the robot file states them (0 there: the board's are used);
    more exchanges a second (``exchanges`` per period at ``rate_hz``) than its max_rate_hz."""
    counts, limits = identity.counts_per_rev, identity.torque_limit_mnm
    if len(counts) != model.nq:
        raise ConfigError(f"{where}: the bridge reports {len(counts)} joints, the robot model "
                          f"({model.source}) has {model.nq}")
    for name, board_counts, file_counts, board_mnm, file_nm in zip(
            model.joint_names, counts, model.drive.encoder_counts_per_rev.tolist(), limits,
            model.torque_limit.tolist(), strict=True):
        if board_counts <= 0:
            raise ConfigError(f"{where}: joint '{name}': the bridge reports {board_counts} "
                              "encoder counts per revolution")
        if file_counts > 0 and board_counts != file_counts:
            raise ConfigError(f"{where}: joint '{name}': the bridge counts {board_counts} per "
                              f"revolution, the robot file {file_counts}; make them agree")
        if board_mnm != round(file_nm * 1000):
            raise ConfigError(f"{where}: joint '{name}': the bridge clips torque at "
                              f"{board_mnm / 1000:g} N·m, the robot file's torque_limit is "
                              f"{file_nm:g} N·m; make them agree")
    if rate_hz * exchanges > identity.max_rate_hz:
        per = " (a Poll and a Command each period)" if exchanges > 1 else ""
        raise ConfigError(f"{where}: rate_hz {rate_hz:g}{per} needs {rate_hz * exchanges:g} "
                          f"exchanges a second, above the bridge's maximum of "
                          f"{identity.max_rate_hz} Hz")


# the share of a period the wire may take: the Command/State alone at 1 kHz over protocol v2's
# 1 Mbaud (60 B, 600 µs)
WIRE_SHARE = 0.6


def sample_on_read_fits(n: int, rate_hz: float, baudrate: int = BAUDRATE) -> bool:
    """Whether a period at ``rate_hz`` has room for a Poll/State besides the Command/State: the
    two exchanges' bytes (8N1: 10 bits a byte) take at most ``WIRE_SHARE`` of the period, as
    the Command/State alone does at 1 kHz (docs/protocol.md §8). For 5 joints: up to 784 Hz."""
    wire_s = (p.cycle_bytes(n) + p.poll_bytes(n)) * 10 / baudrate
    return wire_s <= WIRE_SHARE / rate_hz


class SerialBridgeBackend(Backend):
    """Options: ``rate_hz`` (1000), ``reply_timeout_s`` (two periods, at most 0.01; 0.1 for a
    lock-step board: ``autarep_hw.backend.REPLY_TIMEOUT_S``), ``max_missed`` (the misses in a
    row that make ``LINK_TIMEOUT_S``, at least 3),
    ``watchdog_ms`` (30), ``clear_faults`` (False: a latched fault refuses enable),
    ``robot`` ("autarep"), ``velocity_cutoff_hz``, ``sample_on_read`` (None: where the wire
    has room for it, ``sample_on_read_fits``; see the module's docstring)."""

    def __init__(self, address: str, *, rate_hz: float = 1000.0,
                 reply_timeout_s: float | None = None,
                 max_missed: int | None = None, watchdog_ms: int = p.DEFAULT_WATCHDOG_MS,
                 clear_faults: bool = False, robot: RobotModel | str = "autarep",
                 velocity_cutoff_hz: float = DEFAULT_CUTOFF_HZ,
                 sample_on_read: bool | None = None) -> None:
        where = f"backend 'serial:{address}'"
        model = robot if isinstance(robot, RobotModel) else load_robot(robot)
        super().__init__(f"serial:{address}", model.joint_names, model.torque_limit,
                         schema.number(rate_hz, "rate_hz", where, positive=True))
        self.reply_timeout_s = (min(REPLY_TIMEOUT_S, 2.0 / self.rate_hz)
                                if reply_timeout_s is None else
                                schema.number(reply_timeout_s, "reply_timeout_s", where,
                                              positive=True))
        self._max_missed = (None if max_missed is None else
                            schema.integer(max_missed, "max_missed", where, minimum=1))
        self.max_missed = self._max_missed or 3          # until the handshake
        self._default_timeout = reply_timeout_s is None
        self.clear_faults = clear_faults
        self._sample_on_read = sample_on_read
        self.sample_on_read = False      # decided by the handshake (the board's rate)
        self._sample_due = False         # sample_on_read: a write since the last sample
        if not address:
            raise ConfigError("backend 'serial:': give a port, e.g. serial:/dev/ttyACM0")
        try:
            self.port = serial.serial_for_url(address, baudrate=BAUDRATE, timeout=0,
                                              write_timeout=1.0)
        except (serial.SerialException, ValueError, OSError) as exc:
            raise ConfigError(f"{where}: cannot open port: {exc}") from None
        self.decoder = p.Decoder()
        self.seq = 0
        self.missed = 0
        self._last_reply_s = time.monotonic()        # when the latest awaited reply came
        self._gripper = 65535        # 0 … 65535; the handshake sets it to the fingers' opening
        self._model = model
        self.counters_ = {"frames_sent": 0, "timeouts": 0, "stale_replies": 0,
                          "device_rx_errors": 0}
        self._velocity = VelocityEstimator(model.nq, self.rate_hz, velocity_cutoff_hz)
        self._state = JointState(0.0, np.zeros(model.nq), np.zeros(model.nq))   # until Poll
        self._time_us = 0
        self.identity: p.Identity | None = None      # the board's, from the handshake
        self.board_timing: p.Timing | None = None    # the board's own, over the last run
        self._impulse: tuple[int, ...] = ()          # the last sample's torque impulses [µN·m·s]
        self._time_s = 0.0                           # the board's clock, unwrapped [s]
        try:
            self._handshake(where, model, schema.integer(watchdog_ms, "watchdog_ms", where,
                                                         minimum=10))
        except BaseException:
            self.port.close()
            raise

    # -- transport ---------------------------------------------------------------------------
    def _send(self, message: p.Message) -> None:
        try:
            self.port.write(p.encode(message))
        except (serial.SerialException, OSError) as exc:
            raise LinkLostError(f"{self.url}: write failed: {exc}") from exc
        self.counters_["frames_sent"] += 1

    def _receive(self, wanted: type[p.Message], timeout_s: float,
                 seq: int | None = None) -> p.Message | None:
        """The first ``wanted`` message (with sequence ``seq`` for State) before the deadline.
        What is already waiting is always read, also after the deadline: a host that was
        descheduled past its deadline finds the board's reply in the buffer, not a timeout."""
        deadline = time.monotonic() + timeout_s
        while True:
            remaining = deadline - time.monotonic()
            try:
                waiting = self.port.in_waiting
                if remaining <= 0 and not waiting:
                    return None
                self.port.timeout = max(remaining, 0.0)
                data = self.port.read(max(1, waiting))
            except (serial.SerialException, OSError) as exc:
                raise LinkLostError(f"{self.url}: the port went away: {exc}") from exc
            for message in self.decoder.feed(data):
                if not isinstance(message, wanted):
                    continue
                if seq is not None and isinstance(message, p.State) and message.seq != seq:
                    self.counters_["stale_replies"] += 1
                    continue
                self._last_reply_s = time.monotonic()
                return message

    def _transact(self, message: p.Message, wanted: type[p.Message], attempts: int = 3,
                  timeout_s: float = 0.2) -> p.Message:
        for _ in range(attempts):
            self._send(message)
            reply = self._receive(wanted, timeout_s)
            if reply is not None:
                return reply
            self.counters_["timeouts"] += 1
        raise LinkLostError(f"{self.url}: no {wanted.__name__} reply to "
                            f"{type(message).__name__} after {attempts} attempts")

    def _handshake(self, where: str, model: RobotModel, watchdog_ms: int) -> None:
        self.port.reset_input_buffer()
        self.port.write(b"\x00")                     # end any partial frame the board holds
        try:
            identity = self._transact(p.Hello(p.PROTOCOL_VERSION), p.Identity)
        except LinkLostError:
            raise ConfigError(f"{where}: no servo bridge answers on this port (no Identity reply "
                              "to Hello); check the port, the cable and the board's power") \
                from None
        assert isinstance(identity, p.Identity)
        if identity.version != p.PROTOCOL_VERSION:
            raise ConfigError(f"{where}: the bridge speaks protocol v{identity.version}, this "
                              f"host speaks v{p.PROTOCOL_VERSION}; update the firmware or "
                              "autarep-hw so they match")
        wanted = self._sample_on_read
        self.sample_on_read = (sample_on_read_fits(model.nq, self.rate_hz)
                               and 2 * self.rate_hz <= identity.max_rate_hz
                               if wanted is None else bool(wanted))
        check_identity(where, identity, model, self.rate_hz, 2 if self.sample_on_read else 1)
        self.identity = identity
        self.arm_id = f"bridge-{identity.uid.hex()}" if any(identity.uid) else None
        self.torque_measured = bool(identity.capabilities & p.CAP_TORQUE_MEASURED)
        self.lockstep = bool(identity.capabilities & p.CAP_LOCKSTEP)
        if self.lockstep and self._default_timeout:
            self.reply_timeout_s = LOCKSTEP_REPLY_TIMEOUT_S
        if self._max_missed is None:
            self.max_missed = max(3, math.ceil(LINK_TIMEOUT_S / self.reply_timeout_s - 1e-9))
        self._rad_per_count = 2 * math.pi / np.array(identity.counts_per_rev, dtype=float)
        ack = self._ack(p.SetWatchdog(watchdog_ms))
        if ack.result != p.ACK_OK:
            raise ConfigError(f"{where}: the bridge refused watchdog_ms={watchdog_ms}")
        self._transact(p.GetTiming(), p.Timing)      # the board's timing restarts: the run's
        state = self._transact(p.Poll(), p.State)
        assert isinstance(state, p.State)
        if self.clear_faults and state.status & p.FAULT_LATCHED:
            self._clear_fault()
            state = self._transact(p.Poll(), p.State)
            assert isinstance(state, p.State)
        self._update(state, first=True)
        full = identity.gripper_full_opening_10um
        if full > 0:                 # the first Command keeps the fingers where they are
            self._gripper = min(round(state.gripper_opening_10um / full * 65535), 65535)

    # -- state ------------------------------------------------------------------------------
    def _update(self, state: p.State, first: bool = False) -> None:
        """Take a State as this period's sample: the torque that acted since the previous
        sample is the impulses' difference over the board's interval."""
        q = np.array(state.counts, dtype=float) * self._rad_per_count
        interval_us = (state.time_us - self._time_us) % 2**32          # device clock, wraps
        tau = np.zeros_like(q)
        if first:
            self._velocity.reset(q)
            qd = np.zeros_like(q)
            self._time_s = state.time_us * 1e-6
        else:
            qd = self._velocity.update(q, interval_us * 1e-6)
            self._time_s += interval_us * 1e-6
            if interval_us > 0:
                tau = self._interval_torque(state, interval_us, qd)
            elif self._state.tau_applied is not None:
                tau = self._state.tau_applied
        self._time_us = state.time_us
        self._impulse = state.impulse_unms
        self.counters_["device_rx_errors"] = state.rx_errors
        self._state = JointState(self._time_s, q, qd, self._status(state.status), tau,
                                 state.gripper_opening_10um * 1e-5, state.gripper_force_cn * 0.01)

    def _interval_torque(self, state: p.State, interval_us: int, qd: np.ndarray) -> np.ndarray:
        """The mean torque [N·m] between the last sample and ``state``, interval_us [µs]
        apart: Δ∫τ dt [µN·m·s] / Δt [µs]. An echo of the set-points (no current sensing) is
        limited to what the drives can give at the measured speed qd [rad/s]."""
        tau = np.array(p.impulse_difference_unms(state.impulse_unms, self._impulse),
                       dtype=float) / interval_us
        no_load = self._model.drive.no_load_speed_rad_s
        if self.torque_measured or no_load is None:
            return tau
        joint_loops.drive_clamp(tau, qd, self.torque_limit, no_load, tau)
        return tau

    def _status(self, bits: int) -> Status:
        faults = tuple(name for bit, name in p.FAULT_NAMES.items() if bits & bit)
        if bits & p.FAULT_LATCHED and not faults:
            faults = ("latched",)
        return Status(enabled=bool(bits & p.ENABLED), faults=faults,
                      message=self._fault_message(bits) if faults else "")

    def _fault_message(self, bits: int) -> str:
        """What a latched fault means, in one line: a board that reset itself says how
        (Identity's reset_cause)."""
        if not bits & p.BOARD_RESET or self.identity is None:
            return LATCHED_HINT
        cause = p.RESET_CAUSES.get(self.identity.reset_cause,
                                   f"cause {self.identity.reset_cause}")
        return f"the board reset itself ({cause}); {LATCHED_HINT}"


    @property
    def replies_missing(self) -> bool:
        return self.missed > 0

    def counters(self) -> dict[str, int]:
        """The link's counters and, once a run has ended on a board that measures itself, its
        own timing over the run (``board_*_ns``: the tick's work and a request's handling, max and
        mean; ``board_clock_hz``)."""
        stats = self.decoder.stats
        board = {}
        if self.board_timing is not None and self.board_timing.clock_hz:
            board = {"board_clock_hz": self.board_timing.clock_hz,
                     **{f"board_{name}_ns": round(us * 1000)
                        for name, us in self.board_timing.microseconds().items()}}
        return {**self.counters_, "frames_received": stats.frames,
                "crc_errors": stats.crc_errors, "framing_errors": stats.framing_errors,
                "unusable_frames": stats.unusable, **board}

    # -- the Backend core -------------------------------------------------------------------
    def _ack(self, message: p.Message) -> p.Ack:
        """Send a request answered by Ack; the Ack's status refreshes the cached state's."""
        ack = self._transact(message, p.Ack)
        assert isinstance(ack, p.Ack)
        self._state = self._state._replace(status=self._status(ack.status))
        return ack

    def _enable(self) -> None:
        """Enable, then Poll: the next read is a sample taken after enabling (the board zeroes
        its set-points, so zero torque acts from then until the first Command)."""
        refusal = self._ack(p.Enable())
        if refusal.result == p.ACK_REFUSED:
            if not self.clear_faults:
                raise DeviceFaultError(f"{self.url}: the bridge refuses to enable: "
                                       f"{self._fault_message(refusal.status)}")
            self._clear_fault()
            if self._ack(p.Enable()).result != p.ACK_OK:
                raise DeviceFaultError(f"{self.url}: the bridge refuses to enable")
        state = self._transact(p.Poll(), p.State)
        assert isinstance(state, p.State)
        self._update(state)

    def _clear_fault(self) -> None:
        cleared = self._ack(p.ClearFault())
        if cleared.result != p.ACK_OK:
            faults = ", ".join(self._status(cleared.status).faults)
            raise DeviceFaultError(f"{self.url}: the fault persists after ClearFault "
                                   f"({faults}): its cause is still there; check the arm")

    def _disable(self) -> None:
        """Disable, then read the board's own timing since the handshake (GetTiming)."""
        self._ack(p.Disable())
        timing = self._transact(p.GetTiming(), p.Timing)
        assert isinstance(timing, p.Timing)
        self.board_timing = timing

    def _read(self) -> JointState:
        """With ``sample_on_read`` the first read after a write Polls: the period's sample is
        taken as the period starts; else the State of the last Command."""
        if self._sample_due:
            self._sample_due = False
            self._send(p.Poll())
            reply = self._reply(seq=0)
            if reply is not None:
                self._update(reply)
        return self._state

    def _write(self, tau: np.ndarray) -> None:
        self.seq = (self.seq + 1) % 65536
        mnm = np.clip(np.round(tau * 1000.0), -32767, 32767)
        self._send(p.Command(self.seq, tuple(int(v) for v in mnm), self._gripper))
        reply = self._reply(seq=self.seq)
        if self.sample_on_read:
            self._sample_due = True           # the reply was the link's check; Poll samples
        elif reply is not None:
            self._update(reply)

    def _reply(self, seq: int) -> p.State | None:
        """The State with ``seq``, or None: a miss, counted; ``max_missed`` in a row raise
        LinkLostError."""
        reply = self._receive(p.State, self.reply_timeout_s, seq=seq)
        if reply is None:
            self.counters_["timeouts"] += 1
            self.missed += 1
            if self.missed >= self.max_missed:
                silent_ms = (time.monotonic() - self._last_reply_s) * 1e3
                raise LinkLostError(f"{self.url}: {self.missed} consecutive replies missing, "
                                    f"none for {silent_ms:.0f} ms")
            return None
        assert isinstance(reply, p.State)
        self.missed = 0
        return reply

    def _set_gripper(self, opening: float, force_n: float | None) -> None:
        """The opening goes with every Command; a new force is set at once (Ack)."""
        self._gripper = round(opening * 65535)
        if force_n is not None:
            force_cn = min(max(round(force_n * 100), 1), 65535)
            if self._ack(p.SetGripperForce(force_cn)).result != p.ACK_OK:
                raise DeviceFaultError(f"{self.url}: the bridge refused a gripper force of "
                                       f"{force_n:g} N")

    def _close(self) -> None:
        self.port.close()

    def __repr__(self) -> str:
        return f"SerialBridgeBackend({self.url!r})"
