"""An emulator of the servo-bridge board on top of the simulated arm (docs/protocol.md).

A board knows no transport: bytes in, reply frames out, plus a ``tick`` that advances the arm on
the board's own clock and runs the watchdog. ``EmulatedBoard`` is what every emulated board shares:
the arm on its pins (``BoardArm``: plant, encoders, brakes, gripper) and the link's injected
faults. Two implementations of the board's logic sit on it: ``BridgeBoard``, in Python, and
``autarep_hw.sim_backend.c_board.CBridgeBoard``, the firmware's C core (firmware/) on the host HAL;
``make_board`` picks one (``autarep emulate serial --board python|c``). ``serve_fd`` runs either on
a pseudo-terminal or a TCP connection. In real time (the default) the arm advances at ``rate_hz``
on the wall clock with the last set-point held; with ``lockstep`` every Command advances it exactly
one period (fast, deterministic tests): the board's time is then the host's Commands, so a silent
host stops time and the watchdog never trips (it is a wall-clock rule, tested on the real-time
board). Whenever the outputs are off (disabled or faulted) the joints' holding brakes are engaged
and the arm stays where it is; ``brake=False`` emulates an unbraked arm that falls onto its stops
under gravity instead. Faults can be injected on request.
"""
from __future__ import annotations

import gc
import math
import os
import select
import socket
import time
import tty
from dataclasses import dataclass
from typing import Any

import numpy as np

from autarep_hw.config import ExperimentConfig
from autarep_hw.drivers import protocol as p
from autarep_hw.sim_backend.plant import build_plant

FIRMWARE = 0x0001_0000          # emulator "firmware" 1.0.0


@dataclass(frozen=True)
class FaultInjection:
    """What to break, on request: rates in [0, 1], times in seconds of the board's clock."""

    drop_rate: float = 0.0            # requests lost on the wire (host → board): not acted on
    drop_reply_rate: float = 0.0      # replies lost on the wire (board → host): acted on, unseen
    corrupt_rate: float = 0.0         # replies with one byte flipped
    delay_s: float = 0.0              # added before every reply
    stop_after_s: float | None = None    # then answer nothing (a hung board)
    fault_after_s: float | None = None   # then latch a driver fault
    fault_persists: bool = False         # … whose cause stays: ClearFault cannot clear it
    glitch_at_s: float | None = None     # one State with glitch_joint's counts off by …
    glitch_counts: int = 1000            # … this many counts (an encoder glitch)
    glitch_joint: str = "waist"
    freeze_at_s: float | None = None     # from then on the counts stop changing (frozen encoder)
    spike_every_s: float | None = None   # one reply this often delayed by …
    spike_ms: float = 0.0                # … this much more (a delay spike on the link)
    protocol_version: int = p.PROTOCOL_VERSION
    reset_cause: int = p.RESET_POWER_ON  # the board starts as if it had reset itself so
                                         # (p.RESET_CAUSES): BOARD_RESET latched
    link_seed: int | None = None         # which frames the rates above hit (None: the arm's
                                         # [plant] seed + 1, the same frames in every run)


def round_half_away(value: int, unit: int) -> int:
    """value / unit rounded to the nearest integer, halves away from zero (as the C core)."""
    quotient = (abs(value) + unit // 2) // unit
    return quotient if value >= 0 else -quotient


class TorqueImpulse:
    """The running ∫τ dt of each joint's drive since power-up, as State reports it (§3): an
    exact integer sum [µN·m·µs] of the torque [µN·m] over each tick's µs, as the C core keeps
    it, so both boards report the same impulse to the µN·m·s. ``add`` after each tick."""

    def __init__(self, n: int) -> None:
        self.unm_us = [0] * n

    def add(self, torque_nm: np.ndarray, dt_us: int) -> None:
        """torque_nm [N·m], shape (n,), acted for dt_us [µs]."""
        for i, unm in enumerate(np.round(torque_nm * 1e6).astype(np.int64).tolist()):
            self.unm_us[i] += unm * dt_us

    def wire(self) -> tuple[int, ...]:
        """The integral in µN·m·s as the State's wrapping i32 counters."""
        return tuple(p.wrap_i32(round_half_away(v, 1_000_000)) for v in self.unm_us)


class BoardArm:
    """The simulated arm on a board's pins: the plant, its encoders (with the injected encoder
    faults), the drives' outputs and holding brakes, the gripper, the board's µs clock."""

    def __init__(self, config: ExperimentConfig, faults: FaultInjection, brake: bool) -> None:
        robot = config.robot
        self.plant = build_plant(robot, config.doc.get("plant"), config.doc.get("disturbance"),
                                 config.source)
        self.counts_per_rev = self.plant.params.encoder_counts_per_rev.copy()
        if np.any(self.counts_per_rev <= 0):
            self.counts_per_rev = robot.drive.encoder_counts_per_rev.copy()
        self.n = robot.nq
        self.brake = brake
        self.faults = faults
        self._glitch_fired = False
        self._glitch_index = robot.joint_names.index(faults.glitch_joint)
        self._frozen_counts: np.ndarray | None = None

    def advance(self, dt: float, torque_nm: np.ndarray, joints_on: bool,
                gripper_on: bool) -> int:
        """One stretch of dt [s]: driven by torque_nm [N·m], shape (n,), where the joints'
        outputs are on; else held by the brakes or (unbraked) falling. Returns the µs the
        board's clock advanced."""
        before = self.clock_us()
        if joints_on:
            self.plant.step(torque_nm, dt, gripper_powered=gripper_on)
        elif self.brake:
            self.plant.hold(dt)
        else:
            self.plant.step(np.zeros(self.n), dt, gripper_powered=False)
        return self.clock_us() - before

    def clock_us(self) -> int:
        """The board's clock [µs] (unwrapped): the plant's time."""
        return round(self.plant.t * 1e6)

    def sample_counts(self) -> np.ndarray:
        """The encoder counters latched now, i32-wrapped, shape (n,), with the injected
        frozen encoder and one-State glitch."""
        angle = self.plant.encoder_angle()
        counts = np.round(angle / (2 * math.pi) * self.counts_per_rev).astype(np.int64)
        f = self.faults
        if f.freeze_at_s is not None and self.plant.t >= f.freeze_at_s:
            if self._frozen_counts is None:
                self._frozen_counts = counts
            counts = self._frozen_counts
        if f.glitch_at_s is not None and self.plant.t >= f.glitch_at_s and not self._glitch_fired:
            self._glitch_fired = True
            counts = counts.copy()
            counts[self._glitch_index] += f.glitch_counts
        return (counts + 2**31) % 2**32 - 2**31          # i32 wrap, like a hardware counter

    def gripper_opening_10um(self) -> int:
        return min(round(self.plant.gripper.opening_m * 1e5), 0xFFFF)

    def gripper_force_cn(self) -> int:
        return max(min(round(self.plant.gripper.force_n * 100), 32767), -32767)


class EmulatedBoard:
    """What every emulated board shares: the arm (``BoardArm``), the link's injected faults
    (lost requests and replies, corruption, delays, a hung board) and the scheduled driver
    fault. A board implementation supplies ``_answer`` (bytes in, its reply frames out) and
    ``tick`` (the arm advanced to now, its watchdog and faults run)."""

    def __init__(self, config: ExperimentConfig, *, lockstep: bool = False,
                 faults: FaultInjection | None = None, start: float | None = None,
                 brake: bool = True, max_rate_hz: int | None = None,
                 uid: bytes | None = None, current_sense: bool = True,
                 clock_start_us: int = 0) -> None:
        """``max_rate_hz`` (reported in Identity): default what a board meeting the reply
        deadline can claim on 2 Mbaud for the arm's joint count (§3); in lock-step what a
        board on a pty can, with no wire limit (5000 Hz, the deadline alone). ``uid``: the
        board's 96-bit unique ID (default: a fresh random one per board, as two boards never
        share one). ``current_sense``: State's torque from the drives' currents (else the
        set-points', and Identity says so). ``clock_start_us``: the board's clock at power-up
        (its epoch is arbitrary, §6: a board near its clock's wrap)."""
        self.faults = faults or FaultInjection()
        self.clock_start_us = clock_start_us
        self.arm = BoardArm(config, self.faults, brake)
        self.plant = self.arm.plant
        self.n = self.arm.n
        self.dt = 1.0 / config.rate_hz
        if max_rate_hz is None:       # lock-step: a pty's board, no wire, the deadline alone
            max_rate_hz = (round(1.0 / p.REPLY_DEADLINE_S) if lockstep
                           else p.deadline_limited_rate_hz(self.n))
        self.max_rate_hz = max_rate_hz
        self.uid = os.urandom(p.UID_BYTES) if uid is None else uid
        if len(self.uid) != p.UID_BYTES:
            raise ValueError(f"a board's uid is {p.UID_BYTES} bytes, got {len(self.uid)}")
        self.torque_limit_mnm = tuple(int(v) for v in np.round(self.plant.torque_limit * 1000))
        self.lockstep = lockstep
        self.current_sense = current_sense
        self.rng = np.random.default_rng(self.plant.params.seed + 1
                                         if self.faults.link_seed is None
                                         else self.faults.link_seed)
        self.start = time.monotonic() if start is None else start
        self._fault_fired = False
        self._last_spike = self.start
        self._request_bytes = bytearray()      # a request's bytes until its delimiter

    def wire_time_us(self) -> int:
        """The board's clock now as State's ``time_us`` (u32, wrapping)."""
        return (self.arm.clock_us() + self.clock_start_us) % 2**32

    def capabilities(self) -> int:
        return (p.CAP_TORQUE | p.CAP_GRIPPER | (p.CAP_LOCKSTEP if self.lockstep else 0)
                | (p.CAP_TORQUE_MEASURED if self.current_sense else 0))

    # -- what a board implementation supplies ----------------------------------------------
    def _answer(self, data: bytes, now: float) -> list[bytes]:
        """The reply frames (delimiter included) to the received bytes."""
        raise NotImplementedError

    def tick(self, now: float, watchdog: bool = True) -> None:
        """Advance the arm to ``now`` (real time) and run the scheduled faults and (unless
        ``watchdog`` is False) the watchdog."""
        raise NotImplementedError

    def status(self) -> int:
        """The status bits (§4) now."""
        raise NotImplementedError

    def joint_outputs_nm(self) -> np.ndarray:
        """What the joints' H-bridges are given now [N·m], shape (n,): zeros with outputs off."""
        raise NotImplementedError

    # -- shared ----------------------------------------------------------------------------
    def _stretches(self, elapsed: float) -> list[float]:
        """The arm's stretches [s] up to ``elapsed`` on the wall clock: whole periods, then the
        remainder, so a sample taken now is the arm now (as a board latching on receipt)."""
        out = []
        t = self.plant.t
        while t + self.dt <= elapsed:
            out.append(self.dt)
            t += self.dt
        if elapsed - t > 1e-6:
            out.append(elapsed - t)
        return out

    def _driver_fault_due(self, now: float) -> bool:
        """True once the scheduled driver fault's time has come (and it has not fired)."""
        at = self.faults.fault_after_s
        return at is not None and not self._fault_fired and self.board_time(now) >= at

    def _driver_fault_persists(self) -> bool:
        return self._fault_fired and self.faults.fault_persists

    def reply_delay(self, now: float) -> float:
        """How long the reply to a request received now waits [s]: ``delay_s``, plus
        ``spike_ms`` once every ``spike_every_s``."""
        f = self.faults
        if f.spike_every_s is not None and now - self._last_spike >= f.spike_every_s:
            self._last_spike = now
            return f.delay_s + f.spike_ms / 1000.0
        return f.delay_s

    def board_time(self, now: float) -> float:
        """The board's clock [s] since it started: the wall clock in real time, the periods
        the host's Commands advanced in lockstep (so lockstep fault times are exact)."""
        return self.plant.t if self.lockstep else now - self.start

    def silent(self, now: float) -> bool:
        stop = self.faults.stop_after_s
        return stop is not None and self.board_time(now) >= stop

    def _through_the_wire(self, data: bytes) -> bytes:
        """The received bytes less the requests lost on the wire (``drop_rate``): each
        frame, delimiter included, arrives whole or not at all."""
        if not self.faults.drop_rate:
            return data
        self._request_bytes += data
        kept = bytearray()
        while (end := self._request_bytes.find(0)) >= 0:
            frame = bytes(self._request_bytes[:end + 1])
            del self._request_bytes[:end + 1]
            if len(frame) > 1 and self.rng.random() < self.faults.drop_rate:
                continue                            # lost on its way to the board
            kept += frame
        return bytes(kept)

    def receive(self, data: bytes, now: float) -> list[bytes]:
        """Feed received bytes; returns the reply frames to send (possibly corrupted). The
        watchdog is not run here: bytes that are waiting arrived while this process was not
        running (a board does not stall), so a Command among them was in time; the idle ticks
        between receptions run it."""
        self.tick(now, watchdog=False)
        if self.silent(now):
            return []
        frames = []
        f = self.faults
        for reply in self._answer(self._through_the_wire(data), now):
            if f.drop_reply_rate and self.rng.random() < f.drop_reply_rate:
                continue                            # lost on its way to the host
            frame = bytearray(reply)
            if f.corrupt_rate and self.rng.random() < f.corrupt_rate:
                i = int(self.rng.integers(0, len(frame) - 1))
                frame[i] ^= 1 << int(self.rng.integers(0, 8))
                if frame[i] == 0:
                    frame[i] = 0x5A
            frames.append(bytes(frame))
        return frames


class BridgeBoard(EmulatedBoard):
    """The board's logic in Python (``--board python``): the reference the C core
    (``autarep_hw.sim_backend.c_board``) is tested against."""

    def __init__(self, config: ExperimentConfig, **kwargs: Any) -> None:
        super().__init__(config, **kwargs)
        self.decoder = p.Decoder()
        self.enabled = False
        self.fault_bits = (p.BOARD_RESET | p.FAULT_LATCHED
                           if self.faults.reset_cause != p.RESET_POWER_ON else 0)
        self.watchdog_s = p.DEFAULT_WATCHDOG_MS / 1000.0
        self.last_command = self.start
        self.setpoint = np.zeros(self.n)
        self.clipped = False
        self.impulse = TorqueImpulse(self.n)

    # -- the clock -------------------------------------------------------------------------
    def _outputs_on(self) -> bool:
        return self.enabled and not self.fault_bits

    def _advance(self, dt: float) -> None:
        outputs_on = self._outputs_on()
        dt_us = self.arm.advance(dt, self.setpoint, outputs_on, outputs_on)
        if self.current_sense:
            self.impulse.add(self.plant.tau_applied, dt_us)
        elif outputs_on:
            self.impulse.add(self.setpoint, dt_us)

    def tick(self, now: float, watchdog: bool = True) -> None:
        if self._driver_fault_due(now):
            self._fault_fired = True
            self._latch(p.DRIVER_FAULT)
        if (watchdog and not self.lockstep and self.enabled
                and now - self.last_command > self.watchdog_s):
            self._latch(p.WATCHDOG)
        if not self.lockstep:
            for dt in self._stretches(now - self.start):
                self._advance(dt)

    def _latch(self, bit: int) -> None:
        self.fault_bits |= bit | p.FAULT_LATCHED
        self._outputs_off()

    def _outputs_off(self) -> None:
        """Disable (a request or a fault): set-points zeroed, the gripper's set-point its
        present opening (§6: it neither opens nor closes on what it holds)."""
        self.enabled = False
        self.setpoint = np.zeros(self.n)
        self._hold_gripper()

    def _hold_gripper(self) -> None:
        gripper = self.plant.gripper
        gripper.command(gripper.opening_m / gripper.params.max_opening_m)

    # -- messages ----------------------------------------------------------------------------
    def status(self) -> int:
        bits = self.fault_bits
        if self.enabled:
            bits |= p.ENABLED
        if self.clipped:
            bits |= p.TORQUE_CLIPPED
        return bits

    def joint_outputs_nm(self) -> np.ndarray:
        return self.setpoint.copy() if self._outputs_on() else np.zeros(self.n)

    def _state(self, seq: int) -> p.State:
        return p.State(seq, self.wire_time_us(),
                       tuple(int(c) for c in self.arm.sample_counts()), self.impulse.wire(),
                       self.arm.gripper_opening_10um(), self.arm.gripper_force_cn(),
                       self.status(),
                       min(self.decoder.stats.crc_errors + self.decoder.stats.framing_errors,
                           0xFFFF))

    def _ack(self, request: p.Message, result: int = p.ACK_OK) -> p.Ack:
        return p.Ack(request.TYPE, result, self.status())

    def handle(self, message: p.Message, now: float) -> p.Message:
        """The reply to one valid message."""
        if isinstance(message, p.Command):
            if len(message.torque_mnm) != self.n:
                return p.Nak(message.TYPE, p.NAK_BAD_JOINT_COUNT)
            self.last_command = now
            limit = np.array(self.torque_limit_mnm)
            asked = np.array(message.torque_mnm)
            self.clipped = bool(np.any(np.abs(asked) > limit))
            self.setpoint = np.clip(asked, -limit, limit) / 1000.0
            self.plant.gripper.command(message.gripper / 65535)
            if self.lockstep:
                self._advance(self.dt)
            return self._state(message.seq)
        if isinstance(message, p.Poll):
            return self._state(0)
        if isinstance(message, p.Hello):
            gripper = self.plant.gripper.params
            return p.Identity(self.faults.protocol_version, self.capabilities(),
                              self.max_rate_hz, FIRMWARE, self.uid,
                              round(gripper.max_opening_m * 1e5),
                              round(gripper.stall_force_n * 100), self.faults.reset_cause,
                              tuple(int(c) for c in self.arm.counts_per_rev),
                              self.torque_limit_mnm)
        if isinstance(message, p.Enable):
            if self.fault_bits:
                return self._ack(message, p.ACK_REFUSED)
            self.enabled = True
            self.last_command = now
            self.setpoint = np.zeros(self.n)       # never resume an old set-point
            self._hold_gripper()
            return self._ack(message)
        if isinstance(message, p.Disable):      # Ack OK also with a fault latched (§6)
            self._outputs_off()
            return self._ack(message)
        if isinstance(message, p.ClearFault):
            # a cause that persists re-latches at once: the bit stays, the Ack says REFUSED
            self.fault_bits = (p.DRIVER_FAULT | p.FAULT_LATCHED
                               if self._driver_fault_persists() else 0)
            return self._ack(message, p.ACK_REFUSED if self.fault_bits else p.ACK_OK)
        if isinstance(message, p.SetWatchdog):
            if not 10 <= message.timeout_ms <= 1000:
                return self._ack(message, p.ACK_BAD_ARGUMENT)
            self.watchdog_s = message.timeout_ms / 1000.0
            return self._ack(message)
        if isinstance(message, p.SetGripperForce):
            if message.force_cn == 0:
                return self._ack(message, p.ACK_BAD_ARGUMENT)
            self.plant.gripper.set_force(message.force_cn / 100)
            return self._ack(message)
        if isinstance(message, p.Ping):
            return p.Pong(message.token)
        if isinstance(message, p.GetTiming):
            return p.Timing(0, 0, 0, 0, 0)          # an emulator's time is the host's
        return p.Nak(message.TYPE, p.NAK_UNKNOWN_TYPE)   # a device-to-host message

    def _answer(self, data: bytes, now: float) -> list[bytes]:
        return [p.encode(p.Nak(m.request, m.reason) if isinstance(m, p.Unusable)
                         else self.handle(m, now))
                for m in self.decoder.feed(data)]


def make_board(kind: str, config: ExperimentConfig, **kwargs: Any) -> EmulatedBoard:
    """The emulated board ``kind`` names: "python" (``BridgeBoard``) or "c" (the firmware's
    core, ``autarep_hw.sim_backend.c_board.CBridgeBoard``); keyword arguments as
    ``EmulatedBoard``'s."""
    if kind == "c":
        from autarep_hw.sim_backend.c_board import CBridgeBoard
        return CBridgeBoard(config, **kwargs)
    return BridgeBoard(config, **kwargs)


def serve_fd(board: EmulatedBoard, fd: int, *, stop_on_eof: bool = True) -> None:
    """Serve the board on a file descriptor (pty master or socket) until EOF or killed. The
    objects left by the imports are frozen out of the garbage collector first (a full pass over
    them takes ~24 ms: a firmware does not stop for that; see autarep_hw.loop)."""
    gc.collect()
    gc.freeze()
    pending: list[tuple[float, bytes]] = []
    while True:
        now = time.monotonic()
        timeout = board.dt if not pending else max(0.0, min(board.dt, pending[0][0] - now))
        ready, _, _ = select.select([fd], [], [], timeout)
        now = time.monotonic()
        if ready:
            try:
                data = os.read(fd, 4096)
            except OSError:
                data = b""
            if not data:
                if stop_on_eof:
                    return
                time.sleep(board.dt)
                continue
            for frame in board.receive(data, now):
                pending.append((now + board.reply_delay(now), frame))
        else:
            board.tick(now)
        while pending and pending[0][0] <= time.monotonic():
            os.write(fd, pending.pop(0)[1])


def open_pty() -> tuple[int, int, str]:
    """A raw pseudo-terminal: (master fd, slave fd, slave path)."""
    master, slave = os.openpty()
    tty.setraw(slave)
    return master, slave, os.ttyname(slave)


def serve_pty(board: EmulatedBoard) -> None:
    """Serve on a new pty; print ``PTY <path>`` first. The slave fd stays open here (never
    closed), so a host that closes and reopens the port finds the board still there."""
    master, _slave, path = open_pty()
    print(f"PTY {path}", flush=True)
    serve_fd(board, master, stop_on_eof=False)


def serve_socket(board: EmulatedBoard, host: str, port: int) -> None:
    """Serve on TCP for pyserial's ``socket://host:port``, one client at a time."""
    with socket.create_server((host, port)) as server:
        print(f"LISTEN socket://{host}:{server.getsockname()[1]}", flush=True)
        while True:
            conn, _ = server.accept()
            with conn:
                conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                serve_fd(board, conn.fileno())
