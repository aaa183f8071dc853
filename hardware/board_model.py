"""The firmware's rules as a pure state machine (no I/O, no threads, the clock passed in).

It mirrors ``hardware/firmware/fire_table/fire_table.ino``: replies echo the request's seq; a bad
frame gets ``0 NAK CRC|CMD|ARG``; each press becomes a BTN event n = 1–255 (wrapping past 255 to
1), up to ``pending_max`` unacknowledged at once, each resent every ``resend_s`` until the host
answers ``<n> ACK`` (further presses are dropped and counted); no valid frame for ``failsafe_s``
turns every LED off until the next valid frame, which shows the kept state again (the LEDs are
also off from boot until the host first speaks). :class:`perturb_robot.hardware.emulator.Emulator`
puts it on a pty or a socket.

Protocol version 2: every boot draws a new *boot id* (random, never the previous boot's), carried
by the HELLO reply, PONG, the levels ACK, BTN and BOOT. The board speaks the version the host's
HELLO asks for, at most its own ``proto`` (a version-1 host gets frames without the id); after a
reset it speaks its own version again until the next HELLO.
"""

from __future__ import annotations

import math
import random
from collections import Counter
from dataclasses import dataclass

from perturb_robot.errors import InvalidParameterError, ProtocolError
from perturb_robot.hardware.lights import dark, led_pattern, lights_of
from perturb_robot.hardware.protocol import (
    BOOT_ID_VERSION,
    MAX_BOOT_ID,
    MAX_MILLIS,
    MAX_PROTO,
    MAX_SEQ,
    N_FIRES,
    PROTO_MIN,
    PROTO_VERSION,
    WHO,
    Ack,
    All,
    BadArgumentError,
    Boot,
    Btn,
    Frame,
    FrameError,
    Hello,
    HelloReply,
    Nak,
    Ping,
    Pong,
    Set,
    UnknownCommandError,
    decode,
)

FW_VERSION = "emu-1.0"
FAILSAFE_S = 3.0
RESEND_S = 0.2
PENDING_MAX = 16
MAX_FAILSAFE_S = 3600.0  # an hour: anything longer is no fail-safe


class PressError(ProtocolError):
    """A press of a button the board does not have."""


@dataclass
class _Pending:
    n: int
    who: str
    fire: int
    sent_at: float


class BoardModel:
    """One board: fire levels, fail-safe, pending button events. Every method takes ``now``
    (seconds, monotonic) and returns the frames the board sends in response."""

    def __init__(
        self,
        *,
        proto: int = PROTO_VERSION,
        fw_version: str = FW_VERSION,
        nfires: int = N_FIRES,
        failsafe_s: float = FAILSAFE_S,
        resend_s: float = RESEND_S,
        pending_max: int = PENDING_MAX,
        now: float = 0.0,
        seed: int | None = None,
    ) -> None:
        check_times(failsafe_s=failsafe_s, resend_s=resend_s)
        if isinstance(pending_max, bool) or not isinstance(pending_max, int) or pending_max < 1:
            raise InvalidParameterError(f"pending_max={pending_max!r}: expected an int >= 1")
        if isinstance(proto, bool) or not isinstance(proto, int) or not 0 <= proto <= MAX_PROTO:
            raise InvalidParameterError(f"proto={proto!r}: expected an int 0..{MAX_PROTO}")
        self.proto, self.fw_version, self.nfires = proto, fw_version, nfires
        self.failsafe_s, self.resend_s, self.pending_max = failsafe_s, resend_s, pending_max
        self.stats: Counter[str] = Counter()
        self._rng = random.Random(seed)
        self.boot_id: int | None = None
        self._reset(now)

    # --- life cycle --------------------------------------------------------------------------

    def boot(self, now: float) -> list[Frame]:
        """Power-on or reset: levels 0, LEDs off, no pending events, event numbers from 1; the
        BOOT hint to send."""
        self._reset(now)
        self.stats["boots"] += 1
        return [Boot(self.proto, self.fw_version, boot_id=self._id())]

    def _new_boot_id(self) -> int | None:
        """A random id unlike the previous boot's (v2 boards); None for a v1 board."""
        if self.proto < BOOT_ID_VERSION:
            return None
        while (boot_id := self._rng.randrange(MAX_BOOT_ID + 1)) == self.boot_id:
            pass
        return boot_id

    def _id(self) -> int | None:
        """The boot id to put in a frame: only while speaking version 2 or later."""
        return self.boot_id if self.speaking >= BOOT_ID_VERSION else None

    def _reset(self, now: float) -> None:
        self.boot_id = self._new_boot_id()
        self.speaking = self.proto  # until a HELLO asks for an older version
        self.levels = [0] * N_FIRES
        self.failsafe = True
        self.booted_at = now
        self.last_frame_at = now
        self.pending: list[_Pending] = []
        self.next_event = 1

    def millis(self, now: float) -> int:
        return int((now - self.booted_at) * 1000) & MAX_MILLIS

    # --- what the board shows ----------------------------------------------------------------

    @property
    def lights(self) -> tuple[int, ...]:
        return dark() if self.failsafe else lights_of(self.levels)

    @property
    def leds(self) -> tuple[bool, ...]:
        return led_pattern((0,) * N_FIRES if self.failsafe else self.levels)

    # --- input -------------------------------------------------------------------------------

    def receive(self, line: bytes, now: float) -> list[Frame]:
        """One line from the host (its ``\\n`` included or not)."""
        try:
            frame = decode(line)
            replies = self._handle(frame, now)
        except FrameError as err:
            self.stats[f"nak_{err.nak}"] += 1
            return [Nak(err.nak)]
        self.stats["frames_ok"] += 1
        self.last_frame_at = now
        self.failsafe = False  # the host speaks: show its state again
        return replies

    def _handle(self, frame: Frame, now: float) -> list[Frame]:
        if not 1 <= frame.seq <= MAX_SEQ:
            raise BadArgumentError(f"seq {frame.seq}: host frames use 1..{MAX_SEQ}")
        match frame:
            case Hello(proto=asked):
                self.speaking = min(max(asked, PROTO_MIN), self.proto)
                return [
                    HelloReply(frame.seq, self.speaking, self.fw_version, self.nfires, self._id())
                ]
            case All(levels=levels):
                self.levels = list(levels)
                return [Ack(frame.seq, tuple(self.levels), self._id())]
            case Set(fire=fire, level=level):
                self.levels[fire] = level
                return [Ack(frame.seq, tuple(self.levels), self._id())]
            case Ping():
                return [Pong(frame.seq, self.millis(now), self._id())]
            case Ack(applied=None, boot_id=boot_id):
                if boot_id is not None and boot_id != self.boot_id:
                    self.stats["btn_ack_other_boot"] += 1  # for an event of an earlier boot
                    return []
                self.pending = [p for p in self.pending if p.n != frame.seq]
                self.stats["btn_acked"] += 1
                return []
            case HelloReply() | Ack():
                raise BadArgumentError(f"{frame!r}: a board reply, not a host request")
        raise UnknownCommandError(f"{type(frame).__name__}: not a host → board command")

    def press(self, who: str, fire: int, now: float) -> list[Frame]:
        """A debounced press of button (who, fire); the BTN frame to send, or none if dropped."""
        if who not in WHO or not isinstance(fire, int) or not 0 <= fire < N_FIRES:
            raise PressError(f"button ({who!r}, {fire!r}): expected who in {WHO}, fire 0..4")
        self.stats["presses"] += 1
        if len(self.pending) >= self.pending_max:
            self.stats["presses_dropped"] += 1
            return []
        event = _Pending(self.next_event, who, fire, now)
        self.next_event = 1 if self.next_event == MAX_SEQ else self.next_event + 1
        self.pending.append(event)
        self.stats["btn_sent"] += 1
        return [Btn(event.n, who, fire, self._id())]

    def poll(self, now: float) -> list[Frame]:
        """Time passes: resend due events; fall dark after ``failsafe_s`` without a valid frame."""
        out: list[Frame] = []
        for event in self.pending:
            if now - event.sent_at >= self.resend_s:
                event.sent_at = now
                self.stats["btn_resent"] += 1
                out.append(Btn(event.n, event.who, event.fire, self._id()))
        if not self.failsafe and now - self.last_frame_at >= self.failsafe_s:
            self.failsafe = True
            self.stats["failsafes"] += 1
        return out

    @property
    def pending_events(self) -> tuple[int, ...]:
        return tuple(p.n for p in self.pending)


def check_times(**times: float) -> None:
    """Each named time a finite number of seconds in (0, :data:`MAX_FAILSAFE_S`], or
    :class:`InvalidParameterError` naming it."""
    for name, value in times.items():
        ok = isinstance(value, int | float) and not isinstance(value, bool)
        if not ok or not math.isfinite(value) or not 0 < value <= MAX_FAILSAFE_S:
            raise InvalidParameterError(
                f"{name}={value!r}: expected a number of seconds in (0, {MAX_FAILSAFE_S:g}]"
            )
