"""The host end of the board link: :class:`BoardLink` over any pyserial URL (a device path, a pty,
``socket://HOST:PORT``).

Threads: a reader per connection (decodes every line; bad CRCs are dropped and counted; BTN events
are acknowledged and queued once each; replies wake the waiting request) and one supervisor (a
PING every ``heartbeat_s``; reconnects when the link is down). A background error is never lost:
it is recorded in :attr:`BoardLink.errors`, counted, logged, and raised by the caller's next call
while the link is down (:class:`LinkDownError`, chained to the cause) or for good
(:class:`LinkError`, for a protocol mismatch met on reconnect or an unexpected exception).

Requests are stop-and-wait: one outstanding at a time, a reply not seen within ``reply_timeout_s``
(250 ms) is resent with the same seq (a NAK resends at once), ``tries`` (3) sends in all, then the
link is down. Reconnect reopens the port (by USB VID:PID where given, else the URL from
``url_provider`` or the same URL), says HELLO (refusing a protocol mismatch), checks whether the
board restarted, and replays ``ALL`` of the last state the caller asked to show.

Board restarts: the host says ``HELLO 2``. A version-2 board answers 2 and puts its boot id (new on
every reset) in every HELLO reply, PONG, levels ACK, BTN and BOOT: a changed id, in whatever frame
comes first, is a restart — the host forgets the event numbers it has seen (so a press numbered
again from 1 is new), shows its state again, and acknowledges each event with the boot id it
carried. A version-1 board answers 1; then a restart is told, as before, by its BOOT hint, its
millis going back, and on reconnect a SET probe. :attr:`BoardLink.protocol` says which version
was negotiated (also logged).
"""

from __future__ import annotations

import logging
import math
import os
import queue
import statistics
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import serial

from perturb_robot.errors import HardwareError, ProtocolError
from perturb_robot.hardware.ports import describe_ports, find_port
from perturb_robot.hardware.protocol import (
    BOOT_ID_VERSION,
    MAX_SEQ,
    N_FIRES,
    N_LEVELS,
    PROTO_MIN,
    PROTO_VERSION,
    Ack,
    All,
    Boot,
    Btn,
    CrcError,
    Frame,
    FrameError,
    FrameReader,
    Hello,
    HelloReply,
    Nak,
    Ping,
    Pong,
    Set,
    decode,
    encode,
)
from perturb_robot.vocabulary import FIRES as HOUSES

log = logging.getLogger(__name__)

BAUDRATE = 115200
REPLY_TIMEOUT_S = 0.25
TRIES = 3
HEARTBEAT_S = 0.5  # the protocol asks for at least one PING a second
HANDSHAKE_S = 3.0  # an Uno resets when its port opens (DTR) and boots for ~2 s
RECONNECT_S = 0.5
DEDUP_WINDOW = 64  # event numbers remembered (the firmware keeps at most 16 unacknowledged)
READ_TIMEOUT_S = 0.05
WRITE_TIMEOUT_S = 1.0
SPOKEN = range(PROTO_MIN, PROTO_VERSION + 1)  # protocol versions this host speaks
_REPLY_NAMES = {HelloReply: "a HELLO reply", Pong: "a PONG", Ack: "an ACK"}


class LinkError(HardwareError):
    """The link cannot be used: a background thread failed, or the board is incompatible."""


class LinkDownError(LinkError):
    """No working connection to the board right now (no reply after every try, the port gone or
    not openable); the supervisor keeps reconnecting unless ``auto_reconnect`` is off."""


class PortOpenError(LinkDownError):
    """The port itself cannot be opened (no such device, no permission, a bad URL)."""


class ProtocolMismatchError(LinkError):
    """The board's HELLO names a protocol version or fire count the host does not speak."""


class BoardStateError(LinkError):
    """The board acknowledged a state other than the one asked for."""


class LevelsError(ProtocolError):
    """Intensities of the wrong count or range."""


@dataclass(frozen=True)
class ButtonPress:
    """One button event, delivered once: ``who`` "H" (human) or "R" (robot), ``fire`` 0–4."""

    n: int
    who: str
    fire: int
    at: float  # time.monotonic() when it arrived

    @property
    def house(self) -> str:
        return HOUSES[self.fire]


@dataclass(frozen=True)
class LinkEvent:
    """Something that went wrong (or was repaired), kept in :attr:`BoardLink.errors`."""

    at: float  # time.monotonic()
    kind: str  # "link-down", "reconnect-failed", "reconnected", "board-reset", "fatal"
    text: str
    error: BaseException | None = None


@dataclass
class LinkStats:
    """Counters for the closing note (read them any time; written by the link's threads)."""

    requests: int = 0
    retries: int = 0  # resends after a timeout or NAK
    timeouts: int = 0  # sends that saw no reply in time
    hello_resends: int = 0  # extra HELLOs while waiting for a (resetting) board to answer
    crc_errors: int = 0  # received lines with a bad CRC, dropped
    bad_frames: int = 0  # received lines malformed otherwise (framing, too long, arguments)
    naks: int = 0  # NAKs from the board (it got a bad frame from us)
    stale_replies: int = 0  # replies to a request already answered
    unexpected: int = 0  # well-formed frames the host has no use for
    presses: int = 0  # button events delivered
    duplicates_dropped: int = 0  # BTN frames for events already delivered
    buttons_deferred: int = 0  # BTN frames left unacknowledged during a handshake (resent)
    link_downs: int = 0
    reconnects: int = 0
    reconnect_failures: int = 0
    board_resets: int = 0  # seen from a changed boot id (v2), a BOOT hint or millis going back
    resyncs: int = 0  # HELLO + ALL replays after a board reset while connected
    ping_rtt_s: deque[float] = field(default_factory=lambda: deque(maxlen=10_000))
    down_detect_s: list[float] = field(default_factory=list)  # last good reply → link down

    def summary(self) -> dict[str, float | int]:
        """Plain numbers: every counter plus ping round-trip p50/p95/max in ms."""
        out: dict[str, float | int] = {
            k: v for k, v in vars(self).items() if isinstance(v, int) and not isinstance(v, bool)
        }
        rtts = sorted(self.ping_rtt_s)
        out["pings"] = len(rtts)
        if rtts:
            out["ping_p50_ms"] = 1000 * statistics.median(rtts)
            out["ping_p95_ms"] = 1000 * rtts[min(len(rtts) - 1, int(0.95 * len(rtts)))]
            out["ping_max_ms"] = 1000 * rtts[-1]
        if self.down_detect_s:
            out["down_detect_max_s"] = max(self.down_detect_s)
        return out


class _Connection:
    """One open port and its reader thread."""

    def __init__(self, port: serial.SerialBase, url: str) -> None:
        self.port, self.url = port, url
        self.frames = FrameReader()
        self.stop = threading.Event()
        self.error: BaseException | None = None
        self.thread: threading.Thread | None = None


def _one_line(text: object) -> str:
    """``text`` on one line (an OS or pyserial message may hold newlines)."""
    return " ".join(str(text).split())


def _reason(err: BaseException) -> str:
    """What an OS or pyserial error says, without its class name or repeated errno."""
    errno = getattr(err, "errno", None) or (err.args[0] if err.args else None)
    if isinstance(errno, int) and errno > 0:
        return f"{os.strerror(errno)} (errno {errno})"
    return _one_line(err) or type(err).__name__


def _show(data: bytes) -> str:
    """A frame as text, for messages: ``5 PING`` rather than ``b'5 PING*1A2B\\n'``."""
    return data.rstrip(b"\n").decode("ascii", "replace").rsplit("*", 1)[0]


def _levels_text(levels: Sequence[int] | None) -> str:
    return "none" if levels is None else "".join(map(str, levels))


def check_levels(levels: Sequence[int]) -> tuple[int, ...]:
    """Five intensities 0–4 as a tuple, or :class:`LevelsError`."""
    values = tuple(levels)
    if len(values) != N_FIRES or not all(
        isinstance(v, int) and not isinstance(v, bool) and 0 <= v < N_LEVELS for v in values
    ):
        raise LevelsError(f"{values!r}: expected {N_FIRES} intensities 0..{N_LEVELS - 1}")
    return values


class BoardLink:
    """A framed, checked, self-healing serial link to the fire table.

    ``url`` is any pyserial URL; ``vid_pid`` (e.g. ``(0x2341, 0x0043)``) finds the device by USB
    ids instead (also on every reconnect); ``url_provider`` names the port anew on each reconnect
    (e.g. an emulator's new pty). Times are in seconds; the defaults are the protocol's.
    """

    def __init__(
        self,
        url: str | None = None,
        *,
        vid_pid: tuple[int, int] | None = None,
        url_provider: Callable[[], str] | None = None,
        baudrate: int = BAUDRATE,
        reply_timeout_s: float = REPLY_TIMEOUT_S,
        tries: int = TRIES,
        heartbeat_s: float = HEARTBEAT_S,
        handshake_s: float = HANDSHAKE_S,
        reconnect_s: float = RECONNECT_S,
        auto_reconnect: bool = True,
        proto: int = PROTO_VERSION,
    ) -> None:
        if url is None and vid_pid is None and url_provider is None:
            raise LinkError("BoardLink needs a url, a vid_pid or a url_provider: none was given")
        if isinstance(proto, bool) or not isinstance(proto, int) or proto not in SPOKEN:
            raise LinkError(f"proto={proto!r}: expected one of {list(SPOKEN)}")
        if not 0 < heartbeat_s <= 1.0:
            raise LinkError(f"heartbeat_s={heartbeat_s}: the protocol needs 0 < heartbeat_s <= 1")
        times = (reply_timeout_s, handshake_s, reconnect_s)
        if tries < 1 or not all(math.isfinite(t) and t > 0 for t in times):
            raise LinkError(
                f"tries={tries}, reply_timeout_s={reply_timeout_s}, handshake_s={handshake_s}, "
                f"reconnect_s={reconnect_s}: expected tries >= 1 and positive times"
            )
        self.url, self.vid_pid, self.url_provider = url, vid_pid, url_provider
        self.baudrate, self.proto = baudrate, proto
        self.reply_timeout_s, self.tries = reply_timeout_s, tries
        self.heartbeat_s, self.handshake_s, self.reconnect_s = heartbeat_s, handshake_s, reconnect_s
        self.auto_reconnect = auto_reconnect
        self.stats = LinkStats()
        self.board: HelloReply | None = None  # the last HELLO reply
        self.protocol: int | None = None  # the version negotiated (the board's HELLO reply)
        self.errors: deque[LinkEvent] = deque(maxlen=500)

        self._cond = threading.Condition()  # guards everything below that threads share
        self._request_lock = threading.Lock()  # one request (or reconnect) at a time
        self._write_lock = threading.Lock()
        self._conn: _Connection | None = None
        self._connected = False
        self._down_cause: BaseException | None = None
        self._down_since = 0.0
        self._fatal: BaseException | None = None
        self._closed = threading.Event()
        self._seq = 0
        self._waiting: tuple[int, type] | None = None
        self._reply: Frame | None = None
        self._nak = False
        self._last_ok = 0.0
        self._last_ping = 0.0
        self._last_millis: int | None = None  # the board's millis in the last PONG
        self._last_millis_at = 0.0  # when that PONG arrived
        # bumped where the last millis is cleared or replaced (a BOOT hint, a reconnect's check):
        # a PONG asked for before then is of a past boot, or older than the baseline
        self._millis_epoch = 0
        self._boot_id: int | None = None  # the board's boot id in its latest frame (v2)
        self._accept_buttons = False
        self._seen: deque[int] = deque()
        self._presses: queue.Queue[ButtonPress] = queue.Queue()
        self._wanted: tuple[int, ...] | None = None
        self._resync = False
        self._last_reset_at = 0.0
        self._next_reconnect = 0.0
        self._supervisor: threading.Thread | None = None

    # --- life cycle --------------------------------------------------------------------------

    def open(self) -> HelloReply:
        """Open the port and shake hands; starts the heartbeat. Raises :class:`LinkDownError`
        (no board answering) or :class:`ProtocolMismatchError`."""
        if self._supervisor is not None:
            raise LinkError("open: this link was opened before; make a new BoardLink")
        with self._request_lock:
            hello = self._connect()
        self._supervisor = threading.Thread(target=self._supervise, name="board-link", daemon=True)
        self._supervisor.start()
        return hello

    def close(self) -> None:
        """Stop the threads and close the port (idempotent)."""
        self._closed.set()
        if self._supervisor is not None and self._supervisor is not threading.current_thread():
            self._supervisor.join(timeout=5)
        with self._request_lock:
            self._drop_connection()
        with self._cond:
            self._connected = False

    def __enter__(self) -> BoardLink:
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def connected(self) -> bool:
        return self._connected

    @property
    def boot_id(self) -> int | None:
        """The board's current boot id (version 2; None for a version-1 board)."""
        return self._boot_id

    def wait_connected(self, timeout: float) -> bool:
        """Block until the link is up (True) or ``timeout`` passes (False)."""
        deadline = time.monotonic() + timeout
        with self._cond:
            while not self._connected and self._fatal is None and not self._closed.is_set():
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self._cond.wait(left)
        self._raise_fatal()
        return self._connected

    def reconnect(self) -> HelloReply:
        """Reopen, HELLO, replay the last state now (the supervisor does this by itself)."""
        self._raise_fatal()
        with self._request_lock:
            self._mark_down(self._conn, LinkDownError("reconnect asked for by the caller"))
            hello = self._connect()
        self.stats.reconnects += 1
        return hello

    # --- requests ----------------------------------------------------------------------------

    def show(self, levels: Sequence[int]) -> tuple[int, ...]:
        """Show five intensities (``ALL``, the full state, so it is safe to resend or replay);
        returns the state the board acknowledged. The state is remembered first, so if the link
        is down (:class:`LinkDownError`) the reconnect shows it."""
        wanted = check_levels(levels)
        self._wanted = wanted
        reply = self._call(lambda seq: All(seq, wanted), Ack)
        return self._verify(reply, wanted)

    def set_fire(self, fire: int, level: int) -> tuple[int, ...]:
        """Change one fire (``SET``); returns the full state the board acknowledged."""
        base = list(self._wanted or (0,) * N_FIRES)
        if not isinstance(fire, int) or not 0 <= fire < N_FIRES:
            raise LevelsError(f"fire {fire!r}: expected 0..{N_FIRES - 1}")
        base[fire] = level
        wanted = check_levels(base)
        self._wanted = wanted
        reply = self._call(lambda seq: Set(seq, fire, level), Ack)
        return self._verify(reply, wanted)

    def ping(self) -> float:
        """One PING; its round trip in seconds (also kept in ``stats.ping_rtt_s``)."""
        with self._cond:
            epoch = self._millis_epoch
        started = time.monotonic()
        reply = self._call(Ping, Pong)
        rtt = time.monotonic() - started
        self.stats.ping_rtt_s.append(rtt)
        assert isinstance(reply, Pong)
        self._note_millis(reply.millis, epoch)
        return rtt

    @property
    def wanted(self) -> tuple[int, ...] | None:
        """The last state the caller asked to show (replayed on reconnect)."""
        return self._wanted

    # --- buttons -----------------------------------------------------------------------------

    def next_press(self, timeout: float | None = None) -> ButtonPress | None:
        """The next button event (each event number once), or None after ``timeout`` seconds.
        A link that is down does not raise here (presses resume after the reconnect); a failed
        background thread does."""
        self._raise_fatal()
        try:
            return self._presses.get(timeout=timeout)
        except queue.Empty:
            self._raise_fatal()
            return None

    def presses(self) -> list[ButtonPress]:
        """Every button event received and not yet taken."""
        self._raise_fatal()
        out = []
        while True:
            try:
                out.append(self._presses.get_nowait())
            except queue.Empty:
                return out

    # --- internals: requests -----------------------------------------------------------------

    def _raise_fatal(self) -> None:
        if self._fatal is not None:
            raise LinkError(
                f"the board link failed for good: {_one_line(repr(self._fatal))}"
            ) from self._fatal

    def _usable(self) -> _Connection:
        self._raise_fatal()
        if self._closed.is_set():
            raise LinkError(f"the link to {self.url} is closed: expected an open BoardLink")
        conn = self._conn
        if not self._connected or conn is None:
            ago = time.monotonic() - self._down_since
            cause = self._down_cause
            why = _one_line(cause) if cause is not None else "not connected"
            if "expected" not in why:
                why += "; expected a board answering"
            raise LinkDownError(f"link to {self.url} down for {ago:.2f} s: {why}") from cause
        return conn

    def _call(self, make: Callable[[int], Frame], expect: type) -> Frame:
        self._usable()
        with self._request_lock:
            conn = self._usable()
            try:
                reply = self._exchange(conn, make, expect, self.tries)
                if self._resync:  # the board restarted (seen in this reply or before it)
                    replayed = self._resync_locked(conn)
                    if isinstance(reply, Ack) and replayed is not None:
                        reply = replayed  # the wanted state (this request's included), shown
                return reply
            except (LinkDownError, BoardStateError) as err:
                self._mark_down(conn, err)
                raise

    def _exchange(
        self, conn: _Connection, make: Callable[[int], Frame], expect: type, tries: int
    ) -> Frame:
        """Send one request and wait for its reply, resending up to ``tries`` sends in all."""
        self._seq = self._seq % MAX_SEQ + 1
        seq = self._seq
        request = make(seq)
        data = encode(request)
        self.stats.requests += 1
        for attempt in range(tries):
            if attempt:
                self.stats.retries += 1
            with self._cond:
                self._waiting, self._reply, self._nak = (seq, expect), None, False
            self._write(conn, data)
            deadline = time.monotonic() + self.reply_timeout_s
            with self._cond:
                while self._reply is None and conn.error is None and not self._nak:
                    left = deadline - time.monotonic()
                    if left <= 0:
                        break
                    self._cond.wait(left)
                reply, nak, self._waiting = self._reply, self._nak, None
            if conn.error is not None:
                raise LinkDownError(
                    f"port {conn.url} failed: {_reason(conn.error)}; expected an open port"
                ) from conn.error
            if reply is not None:
                self._last_ok = time.monotonic()
                return reply
            if not nak:
                self.stats.timeouts += 1
        raise LinkDownError(
            f"no reply from {conn.url} to {_show(data)!r} after {tries} tries: expected "
            f"{_REPLY_NAMES.get(expect, expect.__name__)} within "
            f"{self.reply_timeout_s * 1000:.0f} ms"
        )

    def _write(self, conn: _Connection, data: bytes) -> None:
        try:
            with self._write_lock:
                conn.port.write(data)
        except (serial.SerialException, OSError) as err:
            self._port_failed(conn, err)
            raise LinkDownError(
                f"write to {conn.url} failed: {_reason(err)}; expected an open port"
            ) from err

    def _verify(self, reply: Frame, wanted: tuple[int, ...]) -> tuple[int, ...]:
        assert isinstance(reply, Ack) and reply.applied is not None
        if reply.applied != wanted:
            with self._cond:
                self._resync = True
            raise BoardStateError(
                f"board state mismatch: the board at {self.url} applied "
                f"{_levels_text(reply.applied)}, expected {_levels_text(wanted)} (the state the "
                "host asked for)"
            )
        return reply.applied

    # --- internals: the reader thread --------------------------------------------------------

    def _read_loop(self, conn: _Connection) -> None:
        try:
            while not conn.stop.is_set():
                data = conn.port.read(max(1, conn.port.in_waiting))
                for line in conn.frames.feed(data):
                    self._on_line(conn, line)
        except (serial.SerialException, OSError) as err:  # the port is gone (EIO, disconnected)
            if not conn.stop.is_set():
                self._port_failed(conn, err)
        except LinkDownError:
            pass  # a BTN acknowledgement could not be written: recorded by _write
        except Exception as err:  # a bug: the link cannot be trusted any more
            self._set_fatal(err, f"reader thread of {conn.url}")

    def _on_line(self, conn: _Connection, line: bytes) -> None:
        try:
            frame = decode(line)
        except CrcError:
            self.stats.crc_errors += 1
            return
        except FrameError as err:
            self.stats.bad_frames += 1
            log.debug("dropped a bad frame from %s: %s", conn.url, err)
            return
        restarted = self._note_boot_id(frame)  # first: a BTN of a new boot is a new press
        match frame:
            case Btn():
                self._on_button(conn, frame)
            case Boot():
                with self._cond:
                    self._last_millis = None
                    self._millis_epoch += 1
                if not restarted and self.board is not None:  # not news on the first connection
                    self._board_reset(f"BOOT hint (protocol {frame.proto}, fw {frame.fw_version})")
            case Nak():
                self.stats.naks += 1
                with self._cond:
                    if self._waiting is not None:
                        self._nak = True
                        self._cond.notify_all()
            case HelloReply() | Pong() | Ack(applied=tuple()):
                with self._cond:
                    if self._waiting is not None and self._waiting == (frame.seq, type(frame)):
                        self._reply = frame
                        self._cond.notify_all()
                    else:
                        self.stats.stale_replies += 1
            case _:
                self.stats.unexpected += 1

    def _note_boot_id(self, frame: Frame) -> bool:
        """Record the boot id a board frame carries (v2); True if it shows a restart."""
        boot_id = getattr(frame, "boot_id", None)
        if boot_id is None or (isinstance(frame, Ack) and frame.applied is None):
            return False
        with self._cond:
            before, self._boot_id = self._boot_id, boot_id
            # a v2 board told to speak v1 sends ids again only after a reset
            told_v1 = before is None and self.protocol == 1 and self._connected
        if before == boot_id or (before is None and not told_v1):
            return False
        was = "none" if before is None else f"{before:04X}"
        self._board_reset(f"boot id {boot_id:04X} in a {type(frame).__name__} (was {was})")
        return True

    def _on_button(self, conn: _Connection, frame: Btn) -> None:
        if not self._accept_buttons:  # mid-handshake: the board resends in 200 ms
            self.stats.buttons_deferred += 1
            return
        with self._cond:
            duplicate = frame.seq in self._seen
            if not duplicate:
                self._seen.append(frame.seq)
                if len(self._seen) > DEDUP_WINDOW:
                    self._seen.popleft()
        if duplicate:
            self.stats.duplicates_dropped += 1
        else:
            self.stats.presses += 1
            self._presses.put(ButtonPress(frame.seq, frame.who, frame.fire, time.monotonic()))
        # every copy (its ack may have been lost), naming the event's boot (v2)
        self._write(conn, encode(Ack(frame.seq, None, frame.boot_id)))

    # --- internals: state changes ------------------------------------------------------------

    def _record(self, kind: str, text: str, error: BaseException | None = None) -> None:
        self.errors.append(LinkEvent(time.monotonic(), kind, text, error))
        (log.info if kind in ("reconnected", "board-reset") else log.warning)("%s: %s", kind, text)

    def _port_failed(self, conn: _Connection, err: BaseException) -> None:
        with self._cond:
            if conn.error is None:
                conn.error = err
            self._cond.notify_all()
        self._mark_down(conn, err)

    def _mark_down(self, conn: _Connection | None, err: BaseException) -> None:
        with self._cond:
            if conn is not self._conn or not self._connected:
                return
            self._connected = False
            self._down_cause, self._down_since = err, time.monotonic()
            self._next_reconnect = 0.0
            self.stats.link_downs += 1
            if self._last_ok:
                self.stats.down_detect_s.append(self._down_since - self._last_ok)
            self._cond.notify_all()
        self._record("link-down", f"{conn.url if conn else self.url}: {err}", err)

    def _set_fatal(self, err: BaseException, where: str) -> None:
        with self._cond:
            if self._fatal is None:
                self._fatal = err
            self._connected = False
            self._down_cause = err
            self._cond.notify_all()
        self._record("fatal", f"{where}: {err!r}", err)

    def _board_reset(self, why: str) -> None:
        with self._cond:
            self._last_reset_at = time.monotonic()
            self._seen.clear()  # event numbers start again at 1
            self.stats.board_resets += 1
            if self._connected:
                self._resync = True  # its LEDs are off: show the state again
        self._record("board-reset", why)

    def _note_millis(self, millis: int, epoch: int) -> None:
        """While connected: the board restarted if its millis went back (a slow clock, as in
        simavr under load, never makes it go back). Only without a boot id (v1): with one, a
        millis wrap is no restart. ``epoch`` is ``_millis_epoch`` before the PING was asked
        for: where the last millis was cleared or replaced since (a BOOT hint read after this
        PONG, a reconnect's check), this PONG may be of the boot before and is not kept (kept,
        the next PONG's millis would go back and count the restart twice)."""
        with self._cond:
            if epoch != self._millis_epoch:
                return
            before, self._last_millis = self._last_millis, millis
            self._last_millis_at = time.monotonic()
        if self._boot_id is None and before is not None and millis < before:
            self._board_reset(f"board millis went back from {before} to {millis}")

    def _restarted_since(self, conn: _Connection, known_id: int | None) -> str | None:
        """After a reconnect: why the board must have restarted since the link went down, or None.

        Where some fire is lit, a ``SET`` of one fire to its wanted level asks for certain: a
        board that kept its state acknowledges the whole wanted state, a restarted one zeros
        elsewhere. Otherwise its millis must have advanced by at least half the time the host saw
        pass (a board clock at half speed still counts as running); less means a restart.
        Where a boot id was known before and the HELLO reply carried one, the ids have told
        already (``known_id`` is the one known before this connection).
        """
        if self._boot_id is not None:
            if known_id is None:  # a board with an id where there was none: reflashed, swapped
                return f"boot id {self._boot_id:04X} from a board that had none"
            return None
        with self._cond:
            epoch = self._millis_epoch
        asked_at = time.monotonic()
        pong = self._exchange(conn, Ping, Pong, self.tries)
        assert isinstance(pong, Pong)
        with self._cond:
            before, before_at = self._last_millis, self._last_millis_at
            if epoch == self._millis_epoch:  # else of the boot before a hint (see _note_millis)
                self._last_millis, self._last_millis_at = pong.millis, time.monotonic()
                self._millis_epoch += 1  # the new baseline: a caller's older PONG is not kept
        wanted = self._wanted
        if wanted is not None and any(wanted):
            fire = 1 if wanted[0] else 0  # so that some other fire is nonzero
            reply = self._exchange(conn, lambda s: Set(s, fire, wanted[fire]), Ack, self.tries)
            assert isinstance(reply, Ack)
            if reply.applied != wanted:
                return (
                    f"board state {_levels_text(reply.applied)} after SET {fire} "
                    f"{wanted[fire]}; expected {_levels_text(wanted)}"
                )
            return None
        if before is None:
            return None
        least = before + 500 * (asked_at - before_at) - 2
        if pong.millis < least:
            return f"board millis {pong.millis} < {least:.0f} (last {before}, running on)"
        return None

    # --- internals: connecting ---------------------------------------------------------------

    def _resolve_url(self, first: bool) -> str:
        if first and self.url is not None:
            return self.url
        if self.vid_pid is not None:
            vid, pid = self.vid_pid
            device = find_port(vid, pid)
            if device is None:
                raise PortOpenError(
                    f"no serial port with USB VID:PID {vid:04X}:{pid:04X}; "
                    f"present: {describe_ports() or 'none'}"
                )
            return device
        if self.url_provider is not None and (not first or self.url is None):
            try:
                return self.url_provider()
            except Exception as err:
                raise PortOpenError(
                    f"url_provider failed: {_one_line(repr(err))}; expected a port URL"
                ) from err
        assert self.url is not None
        return self.url

    def _drop_connection(self) -> None:
        conn, self._conn = self._conn, None
        if conn is None:
            return
        conn.stop.set()
        if conn.thread is not None and conn.thread is not threading.current_thread():
            conn.thread.join(timeout=2)
        try:
            conn.port.close()
        except (serial.SerialException, OSError) as err:
            log.debug("closing %s: %r", conn.url, err)

    def _connect(self) -> HelloReply:
        """Open, HELLO, PING (board restarted?), replay ALL. Called with the request lock."""
        first = self.board is None and self.stats.link_downs == 0
        started = time.monotonic()
        known_id = self._boot_id
        self._drop_connection()
        url = self._resolve_url(first)
        try:
            port = serial.serial_for_url(
                url, baudrate=self.baudrate, timeout=READ_TIMEOUT_S, write_timeout=WRITE_TIMEOUT_S
            )
        except (serial.SerialException, OSError, ValueError) as err:
            raise PortOpenError(
                f"cannot open port {url!r}: {_reason(err)}; expected a serial device, a pty or a "
                "pyserial URL (socket://HOST:PORT, rfc2217://...)"
            ) from err
        self.url = url
        conn = _Connection(port, url)
        self._accept_buttons = False
        with self._cond:
            self._conn = conn
        conn.thread = threading.Thread(
            target=self._read_loop, args=(conn,), name=f"board-reader {url}", daemon=True
        )
        conn.thread.start()
        try:
            hello = self._handshake(conn)
            if self.board is not None and (why := self._restarted_since(conn, known_id)):
                if self._last_reset_at < started:  # else its BOOT hint told us already
                    self._board_reset(why)
            self._accept_buttons = True
            self._replay(conn)
        except BaseException:
            self._drop_connection()
            raise
        with self._cond:
            self.board = hello
            self._connected, self._down_cause, self._resync = True, None, False
            self._last_ping = time.monotonic()
            self._cond.notify_all()
        return hello

    def _replay(self, conn: _Connection) -> Ack | None:
        """Show the last wanted state again (ALL is the full state: replaying it is safe)."""
        wanted = self._wanted
        if wanted is None:
            return None
        reply = self._exchange(conn, lambda s: All(s, wanted), Ack, self.tries)
        self._verify(reply, wanted)
        assert isinstance(reply, Ack)
        return reply

    def _handshake(self, conn: _Connection) -> HelloReply:
        """HELLO until the board answers (it may be resetting) or ``handshake_s`` passes."""
        deadline = time.monotonic() + self.handshake_s
        sent = 0
        while True:
            try:
                sent += 1
                reply = self._exchange(conn, lambda s: Hello(s, self.proto), HelloReply, 1)
                break
            except LinkDownError as err:
                if conn.error is not None:
                    raise
                if time.monotonic() >= deadline:
                    raise LinkDownError(
                        f"no HELLO reply from {conn.url} in {self.handshake_s:.1f} s ({sent} "
                        f"HELLOs sent): expected a board speaking protocol "
                        f"{PROTO_MIN}..{self.proto}"
                    ) from err
                self.stats.hello_resends += 1
        assert isinstance(reply, HelloReply)
        spoken = range(PROTO_MIN, self.proto + 1)
        id_missing = reply.proto >= BOOT_ID_VERSION and reply.boot_id is None
        if reply.proto not in spoken or reply.nfires != N_FIRES or id_missing:
            what = " without a boot id" if id_missing else ""
            raise ProtocolMismatchError(
                f"board at {conn.url} speaks protocol {reply.proto}{what} with {reply.nfires} "
                f"fires (firmware {reply.fw_version}); expected protocol "
                f"{spoken.start}..{spoken.stop - 1} with {N_FIRES} fires"
            )
        if reply.proto != self.protocol:
            log.info(
                "board at %s: protocol %d negotiated (host speaks up to %d), firmware %s%s",
                conn.url,
                reply.proto,
                self.proto,
                reply.fw_version,
                "" if reply.boot_id is None else f", boot id {reply.boot_id:04X}",
            )
        self.protocol = reply.proto
        if reply.boot_id is None:  # a v1 board (or a v2 one told to speak v1): no id to go by
            with self._cond:
                self._boot_id = None
        return reply

    # --- internals: the supervisor thread ----------------------------------------------------

    def _supervise(self) -> None:
        try:
            while not self._closed.wait(0.01):
                if self._fatal is not None:
                    return
                now = time.monotonic()
                if self._connected:
                    if self._resync:
                        self._resync_now()
                    elif now - self._last_ping >= self.heartbeat_s:
                        self._last_ping = now
                        try:
                            self.ping()
                        except LinkDownError:
                            pass  # recorded by _mark_down; the next pass reconnects
                        except LinkError:
                            if not self._closed.is_set():
                                raise
                elif self.auto_reconnect and now >= self._next_reconnect:
                    self._reconnect_once()
        except Exception as err:  # a bug: surface it on the caller's next call
            if not self._closed.is_set():
                self._set_fatal(err, "supervisor thread")

    def _resync_now(self) -> None:
        with self._request_lock:
            conn = self._conn
            if conn is None or not self._connected:
                return
            try:
                self._resync_locked(conn)
            except (LinkDownError, BoardStateError) as err:
                self._mark_down(conn, err)

    def _resync_locked(self, conn: _Connection) -> Ack | None:
        """HELLO and replay after a restart (with the request lock); the replay's ACK."""
        with self._cond:
            self._resync = False
        self.stats.resyncs += 1
        try:
            self.board = self._handshake(conn)
        except ProtocolMismatchError as err:
            self._set_fatal(err, "resync")
            raise
        return self._replay(conn)

    def _reconnect_once(self) -> None:
        with self._request_lock:
            if self._connected or self._closed.is_set():
                return
            try:
                hello = self._connect()
            except ProtocolMismatchError as err:
                self._set_fatal(err, "reconnect")
                return
            except (LinkDownError, BoardStateError) as err:
                self.stats.reconnect_failures += 1
                self._next_reconnect = time.monotonic() + self.reconnect_s
                if self.stats.reconnect_failures <= 3 or self.stats.reconnect_failures % 20 == 0:
                    self._record("reconnect-failed", str(err), err)
                return
        self.stats.reconnects += 1
        self._record("reconnected", f"{self.url}: firmware {hello.fw_version}")
