"""The frame codec (perturb_robot.hardware.protocol): the issue's examples byte for byte, round
trips of every frame type (version 1, and version 2 with boot ids), every single-byte corruption
detected, named errors, and the stream splitter."""

from __future__ import annotations

import binascii

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from perturb_robot.domains import fire
from perturb_robot.hardware import protocol as p
from perturb_robot.hardware.protocol import (
    Ack,
    All,
    BadArgumentError,
    Boot,
    Btn,
    CrcError,
    FrameError,
    FrameReader,
    FrameTooLongError,
    FramingError,
    Hello,
    HelloReply,
    Nak,
    Ping,
    Pong,
    Set,
    UnknownCommandError,
    crc16,
    decode,
    encode,
)

# --- strategies ----------------------------------------------------------------------------

seqs = st.integers(1, 255)
levels = st.tuples(*[st.integers(0, 4)] * 5)
digit = st.integers(0, 4)
fw = st.text("0123456789ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz._+-", min_size=1,
             max_size=16)  # fmt: skip
boot_ids = st.none() | st.integers(0, 0xFFFF)  # None: a version-1 frame
frames = st.one_of(
    st.builds(Hello, seqs, st.integers(0, 65535)),
    st.builds(HelloReply, seqs, st.integers(0, 65535), fw, st.integers(1, 255), boot_ids),
    st.builds(All, seqs, levels),
    st.builds(Set, seqs, digit, digit),
    st.builds(Ping, seqs),
    st.builds(Pong, seqs, st.integers(0, 2**32 - 1), boot_ids),
    st.builds(Ack, seqs, levels, boot_ids),
    st.builds(Ack, seqs, st.none(), boot_ids),
    st.builds(Boot, st.integers(0, 65535), fw, st.just(0), boot_ids),
    st.builds(Btn, seqs, st.sampled_from("HR"), digit, boot_ids),
    st.builds(Nak, st.sampled_from(["CRC", "CMD", "ARG"])),
)

EXAMPLES = [
    (Set(7, 2, 3), b"7 SET 2 3*3DDE\n"),  # the issue's host example
    (Ack(7, (0, 0, 3, 0, 0)), b"7 ACK 00300*9D58\n"),  # and a version-1 board's answer
]
V2_EXAMPLES = [  # the lines PROTOCOL.md shows for version 2 (their CRCs checked here)
    (Ack(7, (0, 0, 3, 0, 0), 0x1A2B), b"7 ACK 00300 1A2B*840D\n"),
    (HelloReply(1, 2, "2.0.0", 5, 0x1A2B), b"1 HELLO 2 2.0.0 5 1A2B*394B\n"),
    (Pong(2, 1234, 0x1A2B), b"2 PONG 1234 1A2B*306C\n"),
    (Btn(3, "H", 2, 0x1A2B), b"3 BTN H 2 1A2B*74BB\n"),
    (Ack(3, None, 0x1A2B), b"3 ACK 1A2B*344B\n"),
    (Boot(2, "2.0.0", boot_id=0x1A2C), b"0 BOOT 2 2.0.0 1A2C*F605\n"),
]
LONGEST = [  # every field at its widest
    HelloReply(255, 65535, "x" * 16, 255),
    HelloReply(255, 65535, "x" * 16, 255, 0xFFFF),
    Boot(65535, "x" * 16),
    Boot(65535, "x" * 16, boot_id=0xFFFF),
    Pong(255, 2**32 - 1),
    Pong(255, 2**32 - 1, 0xFFFF),
    All(255, (4, 4, 4, 4, 4)),
    Ack(255, (4, 4, 4, 4, 4)),
    Ack(255, (4, 4, 4, 4, 4), 0xFFFF),
    Btn(255, "R", 4, 0xFFFF),
]


# --- the issue's examples ------------------------------------------------------------------


def test_crc_is_ccitt_false() -> None:
    assert crc16(b"123456789") == 0x29B1  # the catalogue check value of CRC-16/CCITT-FALSE
    assert crc16(b"7 SET 2 3") == binascii.crc_hqx(b"7 SET 2 3", 0xFFFF) == 0x3DDE


@pytest.mark.parametrize(("frame", "wire"), EXAMPLES + V2_EXAMPLES)
def test_issue_examples_byte_exact(frame, wire) -> None:
    assert encode(frame) == wire
    assert decode(wire) == frame


def test_constants_match_the_fire_domain() -> None:
    # The frame sizes follow the fire MDP's fires and levels (one vocabulary for both).
    assert p.N_FIRES == fire.N_HOUSES
    assert p.N_LEVELS == fire.N_LEVELS


@pytest.mark.parametrize("frame", LONGEST)
def test_longest_frames_fit(frame) -> None:
    assert len(encode(frame)) <= p.MAX_FRAME


def test_version_1_frames_decode_without_a_boot_id() -> None:
    assert decode(b"2 PONG 1234*%04X\n" % crc16(b"2 PONG 1234")) == Pong(2, 1234)
    assert decode(encode(Btn(3, "R", 0))).boot_id is None
    assert encode(Ack(3)) == b"3 ACK*4FD3\n"  # the version-1 host ACK, unchanged


# --- round trips ---------------------------------------------------------------------------


@given(frames)
def test_every_frame_round_trips(frame) -> None:
    wire = encode(frame)
    assert wire.endswith(b"\n") and wire.count(b"\n") == 1
    assert len(wire) <= p.MAX_FRAME
    assert wire.isascii()
    assert decode(wire) == frame
    assert decode(wire[:-1]) == frame  # the newline is optional for decode
    assert wire[-6:-5] == b"*" and wire[-5:-1] == b"%04X" % crc16(wire[:-6])


# --- corruption ----------------------------------------------------------------------------
# Why every single-byte corruption is caught (and so FrameError is asserted, never "maybe"):
# * a changed byte before the "*" changes the CRC: CRC-16 is affine, crc(d ^ e) = crc(d) ^
#   crc0(e) with crc0 the zero-init CRC, and x^16 + x^12 + x^5 + 1 detects every burst of up
#   to 16 bits, so crc0(e) != 0 for any e that is one nonzero byte (checked exhaustively
#   below for every length a frame can have);
# * a changed CRC digit is either not an upper-case hex digit (framing) or another 16-bit value;
# * the "*" is found at a fixed place (five bytes before the end), so changing it, the "\n", or
#   making a body byte a "\n" or "*" breaks the framing or the CRC.


def test_crc16_detects_every_single_byte_error_at_every_frame_length() -> None:
    for length in range(1, p.MAX_FRAME - 5):
        for pos in range(length):
            for value in range(1, 256):
                error = bytearray(length)
                error[pos] = value
                assert binascii.crc_hqx(bytes(error), 0) != 0, (length, pos, value)


def _corruptions(wire: bytes):
    for pos in range(len(wire)):
        for value in range(256):
            if value != wire[pos]:
                yield wire[:pos] + bytes([value]) + wire[pos + 1 :]


@pytest.mark.parametrize(
    "wire", [w for _, w in EXAMPLES + V2_EXAMPLES] + [encode(f) for f in LONGEST]
)
def test_every_single_byte_corruption_of_examples_is_detected(wire) -> None:
    for bad in _corruptions(wire):
        with pytest.raises(FrameError):
            decode(bad)


@settings(max_examples=300)
@given(frames, st.data())
def test_every_single_byte_corruption_is_detected(frame, data) -> None:
    wire = encode(frame)
    pos = data.draw(st.integers(0, len(wire) - 1), label="pos")
    value = data.draw(st.integers(0, 255).filter(lambda v: v != wire[pos]), label="value")
    bad = wire[:pos] + bytes([value]) + wire[pos + 1 :]
    with pytest.raises(FrameError):
        decode(bad)


@settings(max_examples=100)
@given(frames, st.data())
def test_dropped_or_inserted_byte_is_detected(frame, data) -> None:
    wire = encode(frame)
    pos = data.draw(st.integers(0, len(wire) - 2), label="pos")  # the "\n" itself may go
    with pytest.raises(FrameError):
        decode(wire[:pos] + wire[pos + 1 :])
    value = data.draw(st.integers(0, 255), label="value")
    with pytest.raises(FrameError):
        decode(wire[:pos] + bytes([value]) + wire[pos:])


# --- named errors --------------------------------------------------------------------------


def _signed(body: bytes) -> bytes:
    return b"%s*%04X\n" % (body, crc16(body))


@pytest.mark.parametrize(
    ("line", "error", "nak", "names"),
    [
        (b"7 SET 2 3*3DDF\n", CrcError, "CRC", "3DDF"),
        (b"7 SET 2 3*3dde\n", FramingError, "CRC", "3dde"),
        (b"7 SET 2 3\n", FramingError, "CRC", "SET"),
        (b"", FramingError, "CRC", ""),
        (b"7 SET\n2 3*3DDE\n", FramingError, "CRC", "newline"),
        (_signed(b"7 PING " + b"x" * 40), FrameTooLongError, "CRC", "48"),
        (_signed(b"7 FIRE 2"), UnknownCommandError, "CMD", "FIRE"),
        (_signed(b"7 set 2 3"), UnknownCommandError, "CMD", "set"),
        (_signed(b"07 PING"), BadArgumentError, "ARG", "07"),
        (_signed(b"256 PING"), BadArgumentError, "ARG", "256"),
        (_signed(b"0 PING"), BadArgumentError, "ARG", "seq 0"),
        (_signed(b"3 BOOT 1 fw"), BadArgumentError, "ARG", "seq 3"),
        (_signed(b"7 SET 5 3"), BadArgumentError, "ARG", "5"),
        (_signed(b"7 SET 2"), BadArgumentError, "ARG", "SET"),
        (_signed(b"7  SET 2 3"), UnknownCommandError, "CMD", "b''"),  # an empty field
        (_signed(b"7 ALL 0123"), BadArgumentError, "ARG", "0123"),
        (_signed(b"7 ALL 01235"), BadArgumentError, "ARG", "01235"),
        (_signed(b"7 BTN X 2"), BadArgumentError, "ARG", "X"),
        (_signed(b"0 NAK WHY"), BadArgumentError, "ARG", "WHY"),
        (_signed(b"7 PONG 4294967296"), BadArgumentError, "ARG", "4294967296"),
        (_signed(b"7 HELLO 1 f/w 5"), BadArgumentError, "ARG", "f/w"),
        (_signed(b"7 PING 1"), BadArgumentError, "ARG", "PING"),
        (_signed(b"\xff7 PING"), BadArgumentError, "ARG", "seq"),
        (_signed(b"7 PONG 5 1a2b"), BadArgumentError, "ARG", "1a2b"),  # boot id: upper-case hex
        (_signed(b"7 PONG 5 12345"), BadArgumentError, "ARG", "12345"),
        (_signed(b"7 PONG 5 1A2B 1"), BadArgumentError, "ARG", "PONG"),
        (_signed(b"7 BTN H 2 XYZW"), BadArgumentError, "ARG", "XYZW"),
        (_signed(b"7 ACK 01a3"), BadArgumentError, "ARG", "01a3"),  # a host ACK: upper-case hex
        (_signed(b"7 ACK 012"), BadArgumentError, "ARG", "012"),
        (_signed(b"7 ACK 01234 1A2"), BadArgumentError, "ARG", "1A2"),
        (_signed(b"7 HELLO 2 fw 5 1A2B 0"), BadArgumentError, "ARG", "HELLO"),
        (_signed(b"0 BOOT 2 fw 1A2B 0"), BadArgumentError, "ARG", "BOOT"),
    ],
)
def test_bad_frames_raise_named_errors(line, error, nak, names) -> None:
    with pytest.raises(error) as info:
        decode(line)
    assert info.value.nak == nak
    assert names in str(info.value)


@pytest.mark.parametrize(
    ("frame", "names"),
    [
        (Set(7, 5, 0), "fire=5"),
        (Set(7, 0, 5), "level=5"),
        (Set(0, 1, 1), "seq=0"),
        (Ping(256), "seq=256"),
        (Btn(0, "H", 1), "seq=0"),
        (Btn(1, "X", 1), "who='X'"),
        (All(1, (1, 2, 3)), "(1, 2, 3)"),
        (All(1, (1, 2, 3, 4, True)), "True"),
        (Boot(1, "has space"), "has space"),
        (Boot(1, "v1", seq=4), "seq=4"),
        (Nak("WHY"), "WHY"),
        (HelloReply(1, 1, "x" * 17, 5), "xxxxxxxxxxxxxxxxx"),
        (Pong(1, 5, 0x10000), "boot_id=65536"),
        (Btn(1, "H", 1, -1), "boot_id=-1"),
        (Ack(1, None, True), "boot_id=True"),
    ],
)
def test_encode_rejects_bad_fields(frame, names) -> None:
    with pytest.raises(BadArgumentError) as info:
        encode(frame)
    assert names in str(info.value)


# --- stream splitting ----------------------------------------------------------------------


def test_reader_joins_partial_lines() -> None:
    reader = FrameReader()
    wire = encode(Ping(9)) + encode(Set(10, 1, 2))
    out = [line for byte in wire for line in reader.feed(bytes([byte]))]
    assert [decode(x) for x in out] == [Ping(9), Set(10, 1, 2)]
    assert reader.pending == 0


def test_reader_cuts_overlong_lines_and_recovers() -> None:
    reader = FrameReader()
    out = list(reader.feed(b"z" * 100))
    out += list(reader.feed(b"z" * 100 + b"\n" + encode(Ping(3))))
    assert len(out) == 2 and len(out[0]) == p.MAX_FRAME + 1
    with pytest.raises(FrameTooLongError):
        decode(out[0])
    assert decode(out[1]) == Ping(3)
    assert reader.overlong == 1 and reader.discarded == 200 + 1 - (p.MAX_FRAME + 1)


def test_reader_skips_empty_lines() -> None:
    reader = FrameReader()
    assert [decode(x) for x in reader.feed(b"\n\n" + encode(Ping(1)) + b"\n")] == [Ping(1)]
    assert reader.empty == 3


garbage = st.binary(max_size=80).filter(lambda b: b"*" not in b)


@given(st.lists(st.one_of(frames.map(encode), garbage.map(lambda g: g + b"\n")), max_size=12),
       st.lists(st.integers(1, 30), min_size=1))  # fmt: skip
def test_reader_recovers_every_frame_between_garbage(items, cuts) -> None:
    """Frames between lines of garbage (any bytes, any length) all come out, in order, however
    the stream is cut into reads, and garbage never decodes."""
    stream = b"".join(items)
    reader = FrameReader()
    decoded, start, i = [], 0, 0
    while start < len(stream):
        step = cuts[i % len(cuts)]
        for line in reader.feed(stream[start : start + step]):
            try:
                decoded.append(decode(line))
            except FrameError:
                pass
        start, i = start + step, i + 1
    assert decoded == [decode(x) for x in items if b"*" in x]
