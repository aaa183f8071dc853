"""The wire protocol between host and board: one CRC-checked ASCII line per frame.

A frame is ``<seq> <CMD> <arg> ...*<CRC>\\n``: fields separated by single spaces, ``seq`` decimal
0–255 without leading zeros, a literal ``*``, then the CRC-16/CCITT-FALSE (poly 0x1021, init
0xFFFF) of every byte before the ``*`` as four upper-case hex digits; at most 48 bytes including
the ``\\n``. Host requests and the board's replies use seq 1–255 (a reply echoes its request's);
the board's own ``BOOT`` and ``NAK`` use seq 0; a ``BTN`` event carries its event number 1–255 as
its seq. The full table is in ``hardware/PROTOCOL.md``.

Protocol version 2 adds a *boot id* (four upper-case hex digits, 0000–FFFF, new on every reset of
the board) as the last field of every board frame the host acts on: the HELLO reply, PONG, the
levels ACK, BTN and BOOT. Version-1 frames (without it) still decode, with ``boot_id`` None.

:func:`encode` turns a typed frame into bytes, :func:`decode` checks and parses one line, and
:class:`FrameReader` cuts a byte stream into lines, discarding overlong ones.
"""

from __future__ import annotations

import binascii
import re
from collections.abc import Iterator
from dataclasses import dataclass

from perturb_robot.errors import ProtocolError
from perturb_robot.vocabulary import N_FIRES, N_LEVELS  # intensities 0-4

PROTO_VERSION = 2  # the newest version this code speaks
PROTO_MIN = 1  # the oldest it still speaks (boards without a boot id)
BOOT_ID_VERSION = 2  # the first version whose board frames carry a boot id
MAX_BOOT_ID = 0xFFFF
MAX_FRAME = 48  # bytes, including the terminating "\n"
MAX_SEQ = 255
MAX_MILLIS = 2**32 - 1
MAX_PROTO = 65535
MAX_FW_VERSION = 16
WHO = ("H", "R")  # human, robot
NAK_REASONS = ("CRC", "CMD", "ARG")


class FrameError(ProtocolError):
    """A line that is not a valid frame. ``nak`` is the reason a board answers with (NAK ...)."""

    nak = "CRC"


class FrameTooLongError(FrameError):
    """A line longer than :data:`MAX_FRAME` bytes."""


class FramingError(FrameError):
    """A line without the ``*XXXX`` trailer, with a malformed CRC field or a stray newline."""


class CrcError(FrameError):
    """The CRC field does not match the bytes before the ``*``."""


class UnknownCommandError(FrameError):
    """A CRC-valid frame whose command is not in the protocol."""

    nak = "CMD"


class BadArgumentError(FrameError):
    """A CRC-valid frame with a malformed seq or arguments."""

    nak = "ARG"


def crc16(data: bytes) -> int:
    """CRC-16/CCITT-FALSE of ``data`` (0x29B1 for ``b"123456789"``)."""
    return binascii.crc_hqx(data, 0xFFFF)


# --- typed frames ---------------------------------------------------------------------------


@dataclass(frozen=True)
class Hello:
    """host → board: ``<seq> HELLO <proto>``."""

    seq: int
    proto: int = PROTO_VERSION


@dataclass(frozen=True)
class HelloReply:
    """board → host: ``<seq> HELLO <proto> <fw-version> <nfires> [<boot-id>]`` (boot id: v2)."""

    seq: int
    proto: int
    fw_version: str
    nfires: int
    boot_id: int | None = None


@dataclass(frozen=True)
class All:
    """host → board: ``<seq> ALL <ddddd>``, the full state (five intensities 0–4)."""

    seq: int
    levels: tuple[int, ...]


@dataclass(frozen=True)
class Set:
    """host → board: ``<seq> SET <fire 0-4> <level 0-4>``."""

    seq: int
    fire: int
    level: int


@dataclass(frozen=True)
class Ping:
    """host → board: ``<seq> PING``."""

    seq: int


@dataclass(frozen=True)
class Pong:
    """board → host: ``<seq> PONG <millis> [<boot-id>]``."""

    seq: int
    millis: int
    boot_id: int | None = None


@dataclass(frozen=True)
class Ack:
    """``<seq> ACK <ddddd> [<boot-id>]`` (board → host, the applied state) or ``<n> ACK
    [<boot-id>]`` (host → board, acknowledging BTN event n of that boot; ``applied`` None)."""

    seq: int
    applied: tuple[int, ...] | None = None
    boot_id: int | None = None


@dataclass(frozen=True)
class Boot:
    """board → host: ``0 BOOT <proto> <fw-version> [<boot-id>]``, a hint after reset."""

    proto: int
    fw_version: str
    seq: int = 0
    boot_id: int | None = None


@dataclass(frozen=True)
class Btn:
    """board → host: ``<n> BTN <H or R> <fire 0-4> [<boot-id>]``, button event n (1–255)."""

    seq: int
    who: str
    fire: int
    boot_id: int | None = None


@dataclass(frozen=True)
class Nak:
    """board → host: ``0 NAK CRC|CMD|ARG`` for a bad frame."""

    reason: str
    seq: int = 0


Frame = Hello | HelloReply | All | Set | Ping | Pong | Ack | Boot | Btn | Nak
REQUESTS = (Hello, All, Set, Ping)  # host requests that the board answers

# --- fields ---------------------------------------------------------------------------------

_NUMBER = re.compile(rb"0|[1-9][0-9]{0,9}")
_LEVELS = re.compile(rb"[0-4]{%d}" % N_FIRES)
_DIGIT = re.compile(rb"[0-4]")
_FW = re.compile(rb"[0-9A-Za-z._+-]{1,%d}" % MAX_FW_VERSION)
_HEX = re.compile(rb"[0-9A-F]{4}")


def _check_int(name: str, value: object, low: int, high: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
        raise BadArgumentError(f"{name}={value!r} is out of range: expected an int {low}..{high}")
    return value


def _check_levels(name: str, levels: object) -> tuple[int, ...]:
    if not isinstance(levels, tuple | list) or len(levels) != N_FIRES:
        raise BadArgumentError(
            f"{name}={levels!r}: expected {N_FIRES} intensities 0..{N_LEVELS - 1}"
        )
    for value in levels:
        _check_int(f"{name} entry", value, 0, N_LEVELS - 1)
    return tuple(levels)


def _check_fw(value: object) -> str:
    if not isinstance(value, str) or not _FW.fullmatch(value.encode("ascii", "replace")):
        raise BadArgumentError(
            f"fw_version={value!r}: expected 1..{MAX_FW_VERSION} characters of [0-9A-Za-z._+-]"
        )
    return value


def _boot_field(frame: Frame) -> list[str]:
    """The boot-id field of a board frame (v2), or nothing (v1)."""
    boot_id = getattr(frame, "boot_id", None)
    if boot_id is None:
        return []
    return [f"{_check_int('boot_id', boot_id, 0, MAX_BOOT_ID):04X}"]


def _seq_range(frame: Frame) -> tuple[int, int]:
    return (0, 0) if isinstance(frame, Boot | Nak) else (1, MAX_SEQ)


def _fields(frame: Frame) -> list[str]:
    """The command and argument fields of ``frame``, validated."""
    return _plain_fields(frame) + _boot_field(frame)


def _plain_fields(frame: Frame) -> list[str]:
    match frame:
        case Hello(proto=proto):
            return ["HELLO", str(_check_int("proto", proto, 0, MAX_PROTO))]
        case HelloReply(proto=proto, fw_version=fw, nfires=nfires):
            return [
                "HELLO",
                str(_check_int("proto", proto, 0, MAX_PROTO)),
                _check_fw(fw),
                str(_check_int("nfires", nfires, 1, 255)),
            ]
        case All(levels=levels):
            return ["ALL", "".join(map(str, _check_levels("levels", levels)))]
        case Set(fire=fire, level=level):
            fire = _check_int("fire", fire, 0, N_FIRES - 1)
            return ["SET", str(fire), str(_check_int("level", level, 0, N_LEVELS - 1))]
        case Ping():
            return ["PING"]
        case Pong(millis=millis):
            return ["PONG", str(_check_int("millis", millis, 0, MAX_MILLIS))]
        case Ack(applied=None):
            return ["ACK"]  # (+ the boot id of the event acknowledged, v2)
        case Ack(applied=applied):
            return ["ACK", "".join(map(str, _check_levels("applied", applied)))]
        case Boot(proto=proto, fw_version=fw):
            return ["BOOT", str(_check_int("proto", proto, 0, MAX_PROTO)), _check_fw(fw)]
        case Btn(who=who, fire=fire):
            if who not in WHO:
                raise BadArgumentError(f"who={who!r}: expected one of {WHO}")
            return ["BTN", who, str(_check_int("fire", fire, 0, N_FIRES - 1))]
        case Nak(reason=reason):
            if reason not in NAK_REASONS:
                raise BadArgumentError(f"reason={reason!r}: expected one of {NAK_REASONS}")
            return ["NAK", reason]
    raise BadArgumentError(f"{frame!r} is not a frame: expected one of {Frame}")


def encode(frame: Frame) -> bytes:
    """The bytes of ``frame``, ``\\n`` included. Raises :class:`BadArgumentError` for a field out
    of range and :class:`FrameTooLongError` if the frame would exceed :data:`MAX_FRAME`."""
    low, high = _seq_range(frame)
    seq = _check_int("seq", getattr(frame, "seq", None), low, high)
    body = " ".join([str(seq), *_fields(frame)]).encode("ascii")
    line = b"%s*%04X\n" % (body, crc16(body))
    if len(line) > MAX_FRAME:
        raise FrameTooLongError(f"{line!r} is {len(line)} bytes: at most {MAX_FRAME} allowed")
    return line


# --- decoding -------------------------------------------------------------------------------


def _number(token: bytes, name: str, high: int) -> int:
    if not _NUMBER.fullmatch(token) or int(token) > high:
        raise BadArgumentError(f"{name} {token!r}: expected a decimal 0..{high}, no leading zero")
    return int(token)


def _levels(token: bytes, name: str) -> tuple[int, ...]:
    if not _LEVELS.fullmatch(token):
        raise BadArgumentError(f"{name} {token!r}: expected {N_FIRES} digits 0-4")
    return tuple(d - 0x30 for d in token)


def _digit(token: bytes, name: str) -> int:
    if not _DIGIT.fullmatch(token):
        raise BadArgumentError(f"{name} {token!r}: expected one digit 0-4")
    return token[0] - 0x30


def _fw(token: bytes) -> str:
    if not _FW.fullmatch(token):
        raise BadArgumentError(
            f"fw-version {token!r}: expected 1..{MAX_FW_VERSION} characters of [0-9A-Za-z._+-]"
        )
    return token.decode("ascii")


def _boot_id(args: list[bytes], plain: int) -> int | None:
    """The boot id after the ``plain`` (v1) arguments, or None when absent."""
    if len(args) == plain:
        return None
    if not _HEX.fullmatch(args[plain]):
        raise BadArgumentError(f"boot id {args[plain]!r}: expected 4 upper-case hex digits")
    return int(args[plain], 16)


def _arity(cmd: str, args: list[bytes], *counts: int) -> None:
    if len(args) not in counts:
        want = " or ".join(map(str, counts))
        raise BadArgumentError(f"{cmd} with {len(args)} arguments {args!r}: expected {want}")


def _parse(seq: int, cmd: bytes, args: list[bytes]) -> Frame:
    match cmd:
        case b"HELLO":
            _arity("HELLO", args, 1, 3, 4)
            proto = _number(args[0], "proto", MAX_PROTO)
            if len(args) == 1:
                return Hello(seq, proto)
            nfires = _number(args[2], "nfires", 255)
            return HelloReply(seq, proto, _fw(args[1]), nfires, _boot_id(args, 3))
        case b"ALL":
            _arity("ALL", args, 1)
            return All(seq, _levels(args[0], "levels"))
        case b"SET":
            _arity("SET", args, 2)
            return Set(seq, _digit(args[0], "fire"), _digit(args[1], "level"))
        case b"PING":
            _arity("PING", args, 0)
            return Ping(seq)
        case b"PONG":
            _arity("PONG", args, 1, 2)
            return Pong(seq, _number(args[0], "millis", MAX_MILLIS), _boot_id(args, 1))
        case b"ACK":
            _arity("ACK", args, 0, 1, 2)
            if not args:
                return Ack(seq)
            if len(args) == 1 and len(args[0]) == 4:  # the host's, with its event's boot id
                return Ack(seq, None, _boot_id(args, 0))
            return Ack(seq, _levels(args[0], "applied"), _boot_id(args, 1))
        case b"BOOT":
            _arity("BOOT", args, 2, 3)
            proto = _number(args[0], "proto", MAX_PROTO)
            return Boot(proto, _fw(args[1]), seq, _boot_id(args, 2))
        case b"BTN":
            _arity("BTN", args, 2, 3)
            if args[0] not in (b"H", b"R"):
                raise BadArgumentError(f"BTN who {args[0]!r}: expected H or R")
            return Btn(seq, args[0].decode(), _digit(args[1], "fire"), _boot_id(args, 2))
        case b"NAK":
            _arity("NAK", args, 1)
            if args[0] not in (b"CRC", b"CMD", b"ARG"):
                raise BadArgumentError(f"NAK reason {args[0]!r}: expected one of {NAK_REASONS}")
            return Nak(args[0].decode(), seq)
    raise UnknownCommandError(
        f"command {cmd!r}: expected one of HELLO ALL SET PING PONG ACK BOOT BTN NAK"
    )


def decode(line: bytes) -> Frame:
    """Check and parse one line (its trailing ``\\n`` optional). Raises a :class:`FrameError`
    subclass naming what is wrong; its ``nak`` attribute is the NAK reason a board would send."""
    if len(line) > MAX_FRAME or (len(line) == MAX_FRAME and not line.endswith(b"\n")):
        raise FrameTooLongError(f"a {len(line)}-byte line: at most {MAX_FRAME} bytes with its \\n")
    body = line[:-1] if line.endswith(b"\n") else line
    if len(body) < 6 or body[-5:-4] != b"*":
        raise FramingError(f"{line!r}: expected <seq> <CMD> <arg> ...*XXXX")
    if b"\n" in body:
        raise FramingError(f"{line!r}: a newline inside a frame")
    data, crc_field = body[:-5], body[-4:]
    if not _HEX.fullmatch(crc_field):
        raise FramingError(f"CRC field {crc_field!r} of {line!r}: expected 4 upper-case hex digits")
    if int(crc_field, 16) != (crc := crc16(data)):
        raise CrcError(f"{line!r}: CRC field {crc_field.decode()} but the data give {crc:04X}")
    tokens = data.split(b" ")
    if len(tokens) < 2:
        raise BadArgumentError(f"{line!r}: expected <seq> <CMD> separated by a single space")
    seq = _number(tokens[0], "seq", MAX_SEQ)
    if seq == 0 and tokens[1] not in (b"BOOT", b"NAK"):  # as the firmware: seq before command
        raise BadArgumentError(f"{line!r}: seq 0 is the board's own (BOOT, NAK): expected 1..255")
    frame = _parse(seq, tokens[1], tokens[2:])
    low, high = _seq_range(frame)
    if not low <= seq <= high:
        cmd = tokens[1].decode()
        raise BadArgumentError(f"{line!r}: seq {seq} for {cmd}: expected {low}..{high}")
    return frame


# --- stream framing -------------------------------------------------------------------------


class FrameReader:
    """Cuts a byte stream into lines at ``\\n``.

    :meth:`feed` yields each complete line with its ``\\n``. A partial line waits for more bytes.
    A line that grows past :data:`MAX_FRAME` bytes is cut: its first ``MAX_FRAME + 1`` bytes are
    yielded once (so :func:`decode` rejects it as too long) and the rest up to the next ``\\n`` is
    discarded; :attr:`overlong` counts such lines and :attr:`discarded` the bytes dropped. Empty
    lines are skipped and counted in :attr:`empty`.
    """

    def __init__(self, max_len: int = MAX_FRAME) -> None:
        self.max_len = max_len
        self._buf = bytearray()
        self._skipping = False
        self.lines = 0
        self.overlong = 0
        self.empty = 0
        self.discarded = 0

    def feed(self, data: bytes) -> Iterator[bytes]:
        start = 0
        while start < len(data):
            end = data.find(b"\n", start)
            chunk = data[start:] if end < 0 else data[start : end + 1]
            start = len(data) if end < 0 else end + 1
            if self._skipping:
                self.discarded += len(chunk)
                self._skipping = end < 0
                continue
            self._buf += chunk
            if len(self._buf) > self.max_len:
                self.overlong += 1
                self.discarded += len(self._buf) - self.max_len - 1
                line = bytes(self._buf[: self.max_len + 1])
                self._buf.clear()
                self._skipping = end < 0
                yield line
            elif end >= 0:
                line = bytes(self._buf)
                self._buf.clear()
                if line == b"\n":
                    self.empty += 1
                    continue
                self.lines += 1
                yield line

    @property
    def pending(self) -> int:
        """Bytes of an incomplete line held back."""
        return len(self._buf)

    def reset(self) -> None:
        """Forget a partial line (after a reconnect)."""
        self._buf.clear()
        self._skipping = False
