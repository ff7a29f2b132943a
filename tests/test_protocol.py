"""The servo-bridge codec against the byte vectors of docs/protocol.md, and fuzzed."""

import re
import struct
import zlib
from pathlib import Path

import numpy as np
import pytest
from cobs import cobs
from hypothesis import given, settings
from hypothesis import strategies as st

from autarep_hw.drivers import protocol as p

SPEC = (Path(__file__).parents[1] / "docs" / "protocol.md").read_text()


def spec_vectors() -> list[tuple[str, bytes, int, bytes]]:
    pattern = re.compile(r"- `([^`]+)`\n  - payload: `([0-9a-f ]+)`\n  - CRC-32: `0x([0-9A-F]{8})`"
                         r"\n  - frame: `([0-9a-f ]+)`")
    return [(name, bytes.fromhex(payload), int(crc, 16), bytes.fromhex(frame))
            for name, payload, crc, frame in pattern.findall(SPEC)]


def test_crc_is_the_one_the_spec_names() -> None:
    assert p.crc32(b"123456789") == 0xCBF43926 == zlib.crc32(b"123456789")
    assert p.crc32(b"") == 0
    assert "0xCBF43926" in SPEC


def test_codec_matches_every_vector_in_the_spec() -> None:
    vectors = spec_vectors()
    assert len(vectors) == 18               # every message type and every Nak reason has one
    types = set()
    for name, payload, crc, frame in vectors:
        assert p.crc32(payload) == crc, name
        message = p.decode_frame(frame[:-1])
        types.add(message.TYPE)
        assert p.encode(message) == frame, name
        assert bytes([message.TYPE]) + message.pack_body() == payload, name
        assert name.split("(")[0] == type(message).__name__
    assert types == set(p.MESSAGES)


STATE = p.State(3, 10, (1, 2, 3, 4, 5), (0, 1, -1, 2, -2**31), 6000, 0, p.ENABLED, 0)


def test_decoder_resyncs_after_garbage() -> None:
    frame = p.encode(STATE)
    decoder = p.Decoder()
    junk = bytes(range(1, 256)) * 80                    # 20 kB without a delimiter
    out = decoder.feed(junk + b"\x00" + frame + frame[:5])
    assert out == [STATE]
    assert decoder.stats.bytes_discarded >= len(junk)
    # a frame split across reads is reassembled
    assert decoder.feed(frame[5:]) == [STATE]
    # a frame cut short by garbage is dropped, and the next one after the delimiter is fine
    assert decoder.feed(frame[:9] + b"\x17\x2a" + frame) == []
    assert decoder.stats.crc_errors + decoder.stats.framing_errors >= 2
    assert decoder.feed(frame) == [STATE]


def test_intact_frames_that_cannot_be_acted_on_are_unusable_not_dropped() -> None:
    def frame(payload: bytes) -> bytes:
        return cobs.encode(payload + struct.pack("<I", zlib.crc32(payload))) + b"\x00"
    decoder = p.Decoder()
    out = decoder.feed(frame(b"\x7e\x01\x02") + frame(b"\x04\x01") + frame(b"\x01\x01\x00"))
    assert out == [p.Unusable(0x7E, p.NAK_UNKNOWN_TYPE), p.Unusable(0x04, p.NAK_BAD_LENGTH),
                   p.Hello(1)]
    assert decoder.stats.unusable == 2 and decoder.stats.crc_errors == 0


i16 = st.integers(-32768, 32767)
messages = st.one_of(
    st.builds(p.Hello, st.integers(0, 65535)),
    st.builds(p.Enable), st.builds(p.Disable), st.builds(p.ClearFault), st.builds(p.Poll),
    st.builds(p.SetWatchdog, st.integers(0, 65535)),
    st.builds(p.Ping, st.integers(0, 2**32 - 1)),
    st.builds(p.Command, st.integers(0, 65535), st.lists(i16, max_size=16).map(tuple),
              st.integers(0, 65535)),
    st.integers(0, p.MAX_JOINTS).flatmap(lambda n: st.builds(
        p.State, st.integers(0, 65535), st.integers(0, 2**32 - 1),
        st.lists(st.integers(-2**31, 2**31 - 1), min_size=n, max_size=n).map(tuple),
        st.lists(st.integers(-2**31, 2**31 - 1), min_size=n, max_size=n).map(tuple),
        st.integers(0, 65535), i16, st.integers(0, 65535), st.integers(0, 65535))),
    st.builds(p.SetGripperForce, st.integers(0, 65535)),
    st.integers(0, p.MAX_JOINTS).flatmap(lambda n: st.builds(
        p.Identity, st.just(p.PROTOCOL_VERSION), st.integers(0, 255), st.integers(0, 65535),
        st.integers(0, 2**32 - 1), st.binary(min_size=p.UID_BYTES, max_size=p.UID_BYTES),
        st.integers(0, 65535), st.integers(0, 65535), st.integers(0, 255),
        st.lists(st.integers(0, 2**32 - 1), min_size=n, max_size=n).map(tuple),
        st.lists(st.integers(0, 65535), min_size=n, max_size=n).map(tuple))),
    st.builds(p.Ack, st.integers(0, 255), st.integers(0, 255), st.integers(0, 65535)),
    st.builds(p.Pong, st.integers(0, 2**32 - 1)),
    st.builds(p.Nak, st.integers(0, 255), st.integers(0, 255)),
)


@settings(deadline=None)      # correctness, not speed: no per-example deadline on a busy machine
@given(st.lists(messages, min_size=1, max_size=8), st.integers(1, 64))
def test_round_trip_in_any_chunking(batch, chunk) -> None:
    stream = b"".join(p.encode(m) for m in batch)
    decoder = p.Decoder()
    out = []
    for i in range(0, len(stream), chunk):
        out += decoder.feed(stream[i : i + chunk])
    assert out == batch
    assert decoder.stats.crc_errors == decoder.stats.framing_errors == 0


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=2000))
def test_random_bytes_never_raise(data) -> None:
    decoder = p.Decoder()
    for message in decoder.feed(data):
        assert isinstance(message, p.Message | p.Unusable)   # a 2⁻³² chance per chunk
    assert len(decoder._buffer) <= p.MAX_FRAME


@settings(max_examples=300, deadline=None)
@given(messages, st.data())
def test_bit_flips_and_truncation_never_yield_a_corrupted_message(message, data) -> None:
    frame = bytearray(p.encode(message))
    flips = data.draw(st.lists(st.integers(0, 8 * (len(frame) - 1) - 1), min_size=1,
                               max_size=3, unique=True))
    for bit in flips:
        frame[bit // 8] ^= 1 << (bit % 8)
    cut = data.draw(st.integers(1, len(frame)))
    decoder = p.Decoder()
    out = decoder.feed(bytes(frame[:cut]) + b"\x00")
    assert all(m == message for m in out)
    follow = p.encode(p.Ping(42))
    assert decoder.feed(follow) == [p.Ping(42)]        # and the stream recovers at once


def test_decoder_at_every_length_boundary() -> None:
    """Decoded frames of 0–11 bytes (payload 0–7 bytes + CRC, the CRC valid where there is
    room for one): shorter than 5 decoded bytes is a framing error (never an IndexError: the
    frame 01 01 01 01 01 00 is four zero bytes, the CRC of an empty payload), 5 or more is a
    message or Unusable; after each, a valid frame still decodes."""
    ping = p.Ping(0xABCD)
    for size in range(12):
        if size >= 4:
            payload = bytes([p.Ping.TYPE]) + bytes(range(1, size - 4))
            raw = payload[: size - 4] + struct.pack("<I", p.crc32(payload[: size - 4]))
        else:
            raw = bytes(size)
        decoder = p.Decoder()
        out = decoder.feed(cobs.encode(raw) + b"\x00" + p.encode(ping))
        assert out[-1] == ping, size
        if size < 5:
            assert out == [ping] and decoder.stats.framing_errors == 1, size
        elif size == 9:                                   # type + the u32 token: a real Ping
            assert out[0] == p.Ping(int.from_bytes(raw[1:5], "little")), size
        else:
            assert out[0] == p.Unusable(p.Ping.TYPE, p.NAK_BAD_LENGTH), size
        assert decoder.stats.frames == len(out)


def test_an_identity_of_another_version_yields_its_version_only() -> None:
    """The version keeps its place in every version: a v1 board's Identity (10 + 4n bytes, no
    torque limits) decodes to its version, so the host can name the mismatch."""
    v1_body = struct.pack("<HBBHI5I", 1, 5, 3, 1000, 0x10000, *([4096] * 5))
    assert p.decode_frame(p.encode_payload(bytes([p.Identity.TYPE]) + v1_body)[:-1]) == \
        p.Identity(1, 0, 0, 0, b"", 0, 0, 0, (), ())


def test_the_joint_count_is_bounded_by_the_longest_body() -> None:
    """n ≤ 28 (§2): State's 15 + 8n bytes is the longest body, and 28 joints fit in 240."""
    assert 15 + 8 * p.MAX_JOINTS <= p.MAX_BODY < 15 + 8 * (p.MAX_JOINTS + 1)
    n = p.MAX_JOINTS
    state = p.State(1, 2, (7,) * n, (-9,) * n, 0, 0, 0, 0)
    assert p.Decoder().feed(p.encode(state)) == [state]


def test_impulse_differences_are_exact_across_the_wrap() -> None:
    """The i32 impulses wrap; the difference of two States' is the interval's, also across
    the wrap (§3, "Torque impulse")."""
    assert p.impulse_difference_unms((-2**31 + 5,), (2**31 - 10,)) == [15]
    assert p.impulse_difference_unms((10, -3), (40, 7)) == [-30, -10]
    assert p.wrap_i32(2**31) == -2**31


def test_the_rate_a_board_may_claim_includes_the_reply_deadline() -> None:
    """§3 "Rate" and §8: 5 joints at 2 Mbaud, 84 bytes a cycle, 420 µs of wire; with the
    200 µs deadline 1612 exchanges a second, the wire alone 2380."""
    assert p.cycle_bytes(5) == 84 and p.poll_bytes(5) == 69
    assert p.wire_limited_rate_hz(5) == 2380 and p.deadline_limited_rate_hz(5) == 1612
    assert "**1612 Hz**" in SPEC and "**2380 Hz**" in SPEC and "**62 bytes**" in SPEC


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
