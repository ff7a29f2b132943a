"""Servo-bridge wire protocol v5: a pure codec, bytes in → messages out (docs/protocol.md).

Frame on the wire: COBS( payload ‖ CRC-32(payload) little-endian ) ‖ 0x00, where payload =
type (u8) ‖ body (little-endian fields). CRC-32 is the ISO-HDLC / IEEE 802.3 CRC (zlib.crc32:
poly 0x04C11DB7 reflected, init 0xFFFFFFFF, xorout 0xFFFFFFFF; CRC("123456789") = 0xCBF43926).
The streaming ``Decoder`` resyncs on the next 0x00 after any garbage and never raises.
"""

from __future__ import annotations

import math
import struct
import zlib
from dataclasses import dataclass
from typing import ClassVar

from cobs import cobs

PROTOCOL_VERSION = 5
BAUDRATE = 2_000_000        # a UART's rate, 8N1 (docs/protocol.md §1); USB-CDC ignores it
MAX_FRAME = 255            # bytes between delimiters (COBS-encoded); longer runs are garbage
# the body limit (240 bytes) bounds the joint count by the longest body: State's 15 + 8n ≤ 240
MAX_JOINTS = 28
MAX_BODY = 240
# the board starts sending its reply within this of the request's delimiter (§6)
REPLY_DEADLINE_S = 200e-6
UID_BYTES = 12             # the board's unique ID in Identity (an STM32's 96-bit UID)
# the watchdog after power-up and the host's default: 1.5× the longest host stall seen on a
# shared machine (20 ms); the worst held torque moves a joint of the simulated arm at most
# 77 mrad in 30 ms on a torque source (57 on the DC-servo arm), against 0.76 rad in 100 ms
# (docs/protocol.md §6, `autarep bench`)
DEFAULT_WATCHDOG_MS = 30

# status bits (u16) in State, Ack and Identity replies
ENABLED = 1 << 0
FAULT_LATCHED = 1 << 1
WATCHDOG = 1 << 2
OVERCURRENT = 1 << 3
DRIVER_FAULT = 1 << 4
TORQUE_CLIPPED = 1 << 5
BOARD_RESET = 1 << 6       # the board reset itself (v5): Identity's reset_cause says how
FAULT_NAMES = {WATCHDOG: "watchdog", OVERCURRENT: "overcurrent", DRIVER_FAULT: "driver_fault",
               BOARD_RESET: "board_reset"}

# Identity's reset_cause (v5): why the board last started; anything but power-on latches
# BOARD_RESET
RESET_POWER_ON = 0
RESET_CAUSES = {RESET_POWER_ON: "power-on", 1: "watchdog", 2: "fault handler", 3: "brown-out",
                4: "software reset", 5: "low-power reset"}

# capability bits (u8) in Identity
CAP_TORQUE = 1 << 0
CAP_GRIPPER = 1 << 1
CAP_LOCKSTEP = 1 << 2      # an emulator that advances one period per Command (tests)
CAP_TORQUE_MEASURED = 1 << 3   # State's torque is from the motor currents, not the set-points

# Ack results and Nak reasons
ACK_OK, ACK_REFUSED, ACK_BAD_ARGUMENT = 0, 1, 2
NAK_UNKNOWN_TYPE, NAK_BAD_LENGTH, NAK_BAD_JOINT_COUNT = 1, 2, 3


class Message:
    """Base of all messages: ``TYPE`` byte, ``pack_body()`` and ``unpack_body()``."""

    TYPE: ClassVar[int]
    FORMAT: ClassVar[str] = ""

    def pack_body(self) -> bytes:
        return struct.pack("<" + self.FORMAT, *self.__dict__.values())

    @classmethod
    def unpack_body(cls, body: bytes) -> Message:
        return cls(*struct.unpack("<" + cls.FORMAT, body))


def unpack_counted(body: bytes, head: str, count_at: int, items: str, tail: str
                   ) -> tuple[tuple[int, ...], tuple[int, ...], tuple[int, ...]]:
    """Split a body laid out as ``head`` fields (the count n is head field ``count_at``), then
    for each field type in ``items`` n such fields, then ``tail`` fields. Raises struct.error
    unless the length is exact."""
    head_size = struct.calcsize("<" + head)
    head_values = struct.unpack_from("<" + head, body)
    n = head_values[count_at]
    layout = "<" + "".join(f"{n}{item}" for item in items) + tail
    if n > MAX_JOINTS or len(body) != head_size + struct.calcsize(layout):
        raise struct.error("length does not match the count")
    values = struct.unpack_from(layout, body, head_size)
    return head_values, values[:n * len(items)], values[n * len(items):]


@dataclass(frozen=True)
class Hello(Message):
    """Host → device, first message: the host's protocol version. A longer body is a later
    host's (v5, §2): the bytes after the version are ignored, so it still learns the board's."""
    TYPE = 0x01
    FORMAT = "H"
    version: int

    @classmethod
    def unpack_body(cls, body: bytes) -> Hello:
        (version,) = struct.unpack_from("<H", body)     # struct.error: fewer than 2 bytes
        return cls(version)


@dataclass(frozen=True)
class Enable(Message):
    TYPE = 0x02


@dataclass(frozen=True)
class Disable(Message):
    TYPE = 0x03


@dataclass(frozen=True)
class SetWatchdog(Message):
    """Host → device: watchdog timeout [ms], 10 … 1000."""
    TYPE = 0x04
    FORMAT = "H"
    timeout_ms: int


@dataclass(frozen=True)
class ClearFault(Message):
    TYPE = 0x05


@dataclass(frozen=True)
class Ping(Message):
    TYPE = 0x06
    FORMAT = "I"
    token: int


@dataclass(frozen=True)
class SetGripperForce(Message):
    """Host → device: the grasp force the gripper's drive may squeeze with [0.01 N], > 0 (the
    board clips it to the gripper's stall force)."""
    TYPE = 0x07
    FORMAT = "H"
    force_cn: int


@dataclass(frozen=True)
class Command(Message):
    """Host → device, cyclic: torque set-points [mN·m, i16] per joint, gripper 0 … 65535."""
    TYPE = 0x10
    seq: int
    torque_mnm: tuple[int, ...]
    gripper: int = 0

    def pack_body(self) -> bytes:
        n = len(self.torque_mnm)
        return struct.pack(f"<HB{n}hH", self.seq, n, *self.torque_mnm, self.gripper)

    @classmethod
    def unpack_body(cls, body: bytes) -> Command:
        (seq, _), torque, (gripper,) = unpack_counted(body, "HB", 1, "h", "H")
        return cls(seq, torque, gripper)


@dataclass(frozen=True)
class GetTiming(Message):
    """Host → device (v5): reply with Timing, the board's measurement of itself since the
    previous GetTiming, and restart it."""
    TYPE = 0x08


@dataclass(frozen=True)
class Poll(Message):
    """Host → device: reply with State (seq 0) without applying a set-point or feeding the
    watchdog; how the host reads the arm before it commands anything."""
    TYPE = 0x11


@dataclass(frozen=True)
class Identity(Message):
    """Device → host, reply to Hello: the board's version, capabilities, the exchange rate it
    meets its reply deadline at, firmware, its unique ID (96 bits), the gripper's full opening
    [0.01 mm] and the force its drive is clipped to [0.01 N], why it last started
    (``RESET_CAUSES``), and per joint its encoder counts
    per revolution and the torque limit it clips to [mN·m]."""
    TYPE = 0x81
    version: int
    capabilities: int
    max_rate_hz: int
    firmware: int
    uid: bytes
    gripper_full_opening_10um: int
    gripper_force_limit_cn: int
    reset_cause: int
    counts_per_rev: tuple[int, ...]
    torque_limit_mnm: tuple[int, ...]

    HEAD: ClassVar[str] = f"<HBBHI{UID_BYTES}sHHB"

    def pack_body(self) -> bytes:
        n = len(self.counts_per_rev)
        return struct.pack(f"{self.HEAD}{n}I{n}H", self.version, n, self.capabilities,
                           self.max_rate_hz, self.firmware, self.uid,
                           self.gripper_full_opening_10um, self.gripper_force_limit_cn,
                           self.reset_cause, *self.counts_per_rev, *self.torque_limit_mnm)

    @classmethod
    def unpack_body(cls, body: bytes) -> Identity:
        """The version is the first field in every protocol version: another version's
        Identity yields just its version (the rest empty), so a host can name the mismatch."""
        (version,) = struct.unpack_from("<H", body)
        if version != PROTOCOL_VERSION:
            return cls(version, 0, 0, 0, b"", 0, 0, 0, (), ())
        head_size = struct.calcsize(cls.HEAD)
        (_, n, caps, rate, firmware, uid, opening, force, reset) = struct.unpack_from(cls.HEAD,
                                                                                    body)
        layout = f"<{n}I{n}H"
        if n > MAX_JOINTS or len(body) != head_size + struct.calcsize(layout):
            raise struct.error("length does not match the count")
        values = struct.unpack_from(layout, body, head_size)
        return cls(version, caps, rate, firmware, uid, opening, force, reset, values[:n],
                   values[n:])


@dataclass(frozen=True)
class Ack(Message):
    """Device → host, reply to Enable, Disable, SetWatchdog, ClearFault."""
    TYPE = 0x80
    FORMAT = "BBH"
    request: int
    result: int
    status: int


@dataclass(frozen=True)
class Pong(Message):
    TYPE = 0x86
    FORMAT = "I"
    token: int


@dataclass(frozen=True)
class Timing(Message):
    """Device → host (v5), reply to GetTiming: the control tick's work and a request's handling
    (its last byte to its reply queued), max and mean since the previous GetTiming, in cycles of
    ``clock_hz`` (0: the board does not measure itself, as the emulators)."""
    TYPE = 0x88
    FORMAT = "IIIII"
    clock_hz: int
    tick_max: int
    tick_mean: int
    exchange_max: int
    exchange_mean: int

    def microseconds(self) -> dict[str, float]:
        """The four figures in µs (empty when the board does not measure itself)."""
        if self.clock_hz == 0:
            return {}
        return {name: getattr(self, name) * 1e6 / self.clock_hz
                for name in ("tick_max", "tick_mean", "exchange_max", "exchange_mean")}


@dataclass(frozen=True)
class State(Message):
    """Device → host, reply to Command and Poll: sequence echo, device time [µs], encoder
    counts (i32), each joint's torque impulse — the running ∫τ dt of the torque its drive gave
    since power-up [µN·m·s = mN·m·ms, i32, wrapping] — the gripper's opening [0.01 mm, u16] and
    closing force [0.01 N, i16], status and the board's count of discarded frames."""
    TYPE = 0x90
    seq: int
    time_us: int
    counts: tuple[int, ...]
    impulse_unms: tuple[int, ...]
    gripper_opening_10um: int
    gripper_force_cn: int
    status: int
    rx_errors: int

    def pack_body(self) -> bytes:
        n = len(self.counts)
        return struct.pack(f"<HIB{n}i{n}iHhHH", self.seq, self.time_us, n, *self.counts,
                           *self.impulse_unms, self.gripper_opening_10um, self.gripper_force_cn,
                           self.status, self.rx_errors)

    @classmethod
    def unpack_body(cls, body: bytes) -> State:
        (seq, time_us, n), values, tail = unpack_counted(body, "HIB", 2, "ii", "HhHH")
        return cls(seq, time_us, values[:n], values[n:], *tail)


def wrap_i32(value: int) -> int:
    """An integer as the i32 a wrapping counter holds (counts, impulses)."""
    return (value + 2**31) % 2**32 - 2**31


def impulse_difference_unms(later: tuple[int, ...], earlier: tuple[int, ...]) -> list[int]:
    """The torque impulse [µN·m·s] each joint's drive gave between two States (i32 counters
    that wrap): exact across any number of lost frames."""
    return [wrap_i32(a - b) for a, b in zip(later, earlier, strict=True)]


@dataclass(frozen=True)
class Nak(Message):
    """Device → host: a well-framed message it cannot act on."""
    TYPE = 0xFF
    FORMAT = "BB"
    request: int
    reason: int


@dataclass(frozen=True)
class Unusable:
    """Not a wire message: a frame with a valid CRC that cannot be acted on — unknown type
    (reason NAK_UNKNOWN_TYPE) or a body of the wrong length (NAK_BAD_LENGTH). The decoder yields
    it so that a device can answer with Nak; hosts ignore it."""

    request: int
    reason: int


MESSAGES: dict[int, type[Message]] = {m.TYPE: m for m in (
    Hello, Enable, Disable, SetWatchdog, ClearFault, Ping, SetGripperForce, GetTiming, Command,
    Poll, Identity, Ack, Pong, Timing, State, Nak)}


def _state_bytes(n: int) -> int:
    return len(encode(State(0, 0, (0,) * n, (0,) * n, 0, 0, 0, 0)))


def exchange_s(n: int, baudrate: int = BAUDRATE) -> float:
    """One Command → State exchange on a UART at ``baudrate`` 8N1 (10 bits a byte) [s]: both
    frames' wire time plus the board's reply deadline (§6)."""
    return cycle_bytes(n) * 10 / baudrate + REPLY_DEADLINE_S


def deadline_limited_rate_hz(n: int, baudrate: int = BAUDRATE) -> int:
    """The ``max_rate_hz`` a board that just meets the reply deadline may claim for n joints
    on a UART (§3): exchanges per second, a Poll + Command period counting two."""
    return math.floor(1.0 / exchange_s(n, baudrate))


def cycle_bytes(n: int) -> int:
    """Bytes on the wire per Command/State pair for n joints, delimiters included."""
    return len(encode(Command(0, (0,) * n))) + _state_bytes(n)


def poll_bytes(n: int) -> int:
    """Bytes on the wire per Poll/State pair for n joints, delimiters included."""
    return len(encode(Poll())) + _state_bytes(n)


def wire_limited_rate_hz(n: int, baudrate: int = BAUDRATE) -> int:
    """The highest sequential cycle rate a UART at ``baudrate`` 8N1 (10 bits a byte) carries
    for n joints, ignoring both sides' processing time (§8 of docs/protocol.md)."""
    return baudrate // 10 // cycle_bytes(n)


def crc32(data: bytes) -> int:
    return zlib.crc32(data) & 0xFFFFFFFF


def encode(message: Message) -> bytes:
    """One frame, delimiter included."""
    return encode_payload(bytes([message.TYPE]) + message.pack_body())


def encode_payload(payload: bytes) -> bytes:
    """The frame of any payload (type ‖ body), delimiter included: how tests and probes build
    frames no message class describes."""
    return cobs.encode(payload + struct.pack("<I", crc32(payload))) + b"\x00"


class FrameError(Exception):
    """A chunk between delimiters that is not a valid frame (kept inside the decoder)."""

    def __init__(self, kind: str) -> None:
        super().__init__(kind)
        self.kind = kind


def unframe(chunk: bytes) -> bytes:
    """One COBS chunk (no delimiter) → its payload (type ‖ body), the CRC checked. Raises
    FrameError("cobs"|"crc"|"length") for a frame that is damaged."""
    try:
        raw = cobs.decode(chunk)
    except cobs.DecodeError:
        raise FrameError("cobs") from None
    if len(raw) < 5:
        raise FrameError("length")
    payload, (crc,) = raw[:-4], struct.unpack("<I", raw[-4:])
    if crc32(payload) != crc:
        raise FrameError("crc")
    return payload


def decode_frame(chunk: bytes) -> Message | Unusable:
    """Decode one COBS chunk (no delimiter). Raises FrameError("cobs"|"crc"|"length") for a
    frame that is damaged; returns Unusable for an intact frame of unknown type or length."""
    payload = unframe(chunk)
    cls = MESSAGES.get(payload[0])
    if cls is None:
        return Unusable(payload[0], NAK_UNKNOWN_TYPE)
    try:
        return cls.unpack_body(payload[1:])
    except struct.error:
        return Unusable(payload[0], NAK_BAD_LENGTH)


@dataclass
class DecoderStats:
    frames: int = 0              # intact frames (messages and Unusable ones)
    crc_errors: int = 0
    framing_errors: int = 0      # bad COBS, shorter than 5 decoded bytes, an over-long run
    unusable: int = 0            # intact frames of unknown type or wrong body length
    bytes_discarded: int = 0


class Decoder:
    """Streaming decoder: ``feed(data)`` returns the complete valid messages it found.

    An over-long run (more than MAX_FRAME bytes without a delimiter) is discarded up to the next
    delimiter and counted once, however long it is and however the bytes arrive."""

    def __init__(self) -> None:
        self._buffer = bytearray()
        self._in_long_run = False        # discarding up to the next delimiter
        self.stats = DecoderStats()

    def feed(self, data: bytes) -> list[Message | Unusable]:
        self._buffer += data
        out: list[Message | Unusable] = []
        while True:
            end = self._buffer.find(0)
            if end < 0:
                if self._in_long_run or len(self._buffer) > MAX_FRAME:
                    self._discard_long_run(len(self._buffer))
                    self._buffer.clear()
                return out
            chunk = bytes(self._buffer[:end])
            del self._buffer[: end + 1]
            if self._in_long_run or len(chunk) > MAX_FRAME:
                self._discard_long_run(len(chunk))
                self._in_long_run = False                   # the delimiter ends the run
                continue
            if not chunk:
                continue                                    # back-to-back delimiters
            try:
                decoded = decode_frame(chunk)
                out.append(decoded)
                self.stats.frames += 1
                if isinstance(decoded, Unusable):
                    self.stats.unusable += 1
            except FrameError as exc:
                self.stats.bytes_discarded += len(chunk)
                if exc.kind == "crc":
                    self.stats.crc_errors += 1
                else:
                    self.stats.framing_errors += 1

    def _discard_long_run(self, size: int) -> None:
        if not self._in_long_run:
            self.stats.framing_errors += 1
        self._in_long_run = True
        self.stats.bytes_discarded += size
