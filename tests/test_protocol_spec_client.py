"""A client written from docs/protocol.md alone (struct + zlib + cobs, none of drivers/) talks
to the bridge emulator over a real pty: the spec is complete enough to build against."""

import struct
import time
import zlib

import serial
from cobs import cobs

from tests.hil import emulator


def frame(type_byte: int, body: bytes = b"") -> bytes:
    payload = bytes([type_byte]) + body
    return cobs.encode(payload + struct.pack("<I", zlib.crc32(payload))) + b"\x00"


def exchange(port: serial.Serial, request: bytes) -> tuple[int, bytes]:
    port.write(request)
    buffer = b""
    deadline = time.monotonic() + 1.0
    while time.monotonic() < deadline:
        buffer += port.read(max(1, port.in_waiting))
        if b"\x00" in buffer:
            chunk = buffer[: buffer.index(b"\x00")]
            raw = cobs.decode(chunk)
            payload, crc = raw[:-4], struct.unpack("<I", raw[-4:])[0]
            assert zlib.crc32(payload) == crc
            return payload[0], payload[1:]
    raise AssertionError("no reply")


def test_client_from_the_spec_runs_a_few_cycles() -> None:
    with emulator("--lockstep") as (_, path), serial.Serial(path, 2_000_000, timeout=0.05) as port:
        port.write(b"\x00")
        kind, body = exchange(port, frame(0x01, struct.pack("<H", 5)))          # Hello
        assert kind == 0x81
        version, n, caps, max_rate, _firmware = struct.unpack_from("<HBBHI", body)
        uid = body[10:22]
        full_opening, force_limit, reset_cause = struct.unpack_from("<HHB", body, 22)
        counts_per_rev = struct.unpack_from(f"<{n}I", body, 27)
        torque_limit_mnm = struct.unpack_from(f"<{n}H", body, 27 + 4 * n)
        assert (version, n) == (5, 5) and len(body) == 27 + 6 * n and caps & 1 and caps & 8
        assert reset_cause == 0                             # a power-on
        assert any(uid) and full_opening == 6000 and force_limit == 3000
        assert all(c > 0 for c in counts_per_rev) and max_rate >= 1000
        assert torque_limit_mnm[1] == 20000                 # the shoulder's 20 N·m

        kind, body = exchange(port, frame(0x04, struct.pack("<H", 200)))        # SetWatchdog
        assert kind == 0x80 and struct.unpack("<BBH", body)[:2] == (0x04, 0)
        kind, body = exchange(port, frame(0x11))                                # Poll
        assert kind == 0x90 and struct.unpack_from("<H", body)[0] == 0
        kind, body = exchange(port, frame(0x02))                                # Enable
        request, result, status = struct.unpack("<BBH", body)
        assert (kind, request, result) == (0x80, 0x02, 0) and status & 1

        kind, body = exchange(port, frame(0x07, struct.pack("<H", 1000)))       # 10 N grasp
        assert kind == 0x80 and struct.unpack("<BBH", body)[:2] == (0x07, 0)

        angles, openings, impulses, times = [], [], [], []
        for seq in range(1, 51):            # hold the waist with +0.5 N·m: it must turn positive
            torques = struct.pack("<5h", 500, 0, 0, 0, 0)
            kind, body = exchange(port, frame(0x10, struct.pack("<HB", seq, n) + torques +
                                              struct.pack("<H", 0)))      # gripper: close
            assert kind == 0x90 and len(body) == 15 + 8 * n
            echo, time_us, count_n = struct.unpack_from("<HIB", body)
            counts = struct.unpack_from(f"<{n}i", body, 7)
            impulse = struct.unpack_from(f"<{n}i", body, 7 + 4 * n)
            opening, force, status, rx_errors = struct.unpack_from("<HhHH", body, 7 + 8 * n)
            assert (echo, count_n) == (seq, n) and status & 1 and rx_errors == 0
            assert impulse[1:] == (0, 0, 0, 0)
            impulses.append(impulse[0])
            times.append(time_us)
            angles.append(counts[0] / counts_per_rev[0] * 6.283185307179586)
            openings.append(opening / 1e5)
        assert angles[-1] > angles[0] and time_us > 0
        # the waist's drive gave its 0.5 N·m: the impulses' difference over the times' [mN·m]
        assert round((impulses[-1] - impulses[1]) / (times[-1] - times[1]) * 1000) == 500
        # the fingers close (from 60 mm, about 40 mm/s), pushed by up to 10 N from the motor
        assert 0.0599 <= openings[0] <= 0.06 and 0.056 < openings[-1] < 0.059 and 0 < force <= 1000

        kind, body = exchange(port, frame(0x06, struct.pack("<I", 0xCAFE)))     # Ping
        assert kind == 0x86 and struct.unpack("<I", body)[0] == 0xCAFE
        kind, body = exchange(port, frame(0x7E))                                # unknown type
        assert kind == 0xFF and struct.unpack("<BB", body) == (0x7E, 1)
        kind, body = exchange(port, frame(0x10, struct.pack("<HB", 99, 3) + b"\x00" * 8))
        assert kind == 0xFF and struct.unpack("<BB", body) == (0x10, 3)        # wrong joint count
        kind, body = exchange(port, frame(0x03))                                # Disable
        assert kind == 0x80 and not struct.unpack("<BBH", body)[2] & 1
