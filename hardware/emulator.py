"""A Python stand-in for the board: :class:`~perturb_robot.hardware.board_model.BoardModel` on a
pty (default),
a TCP socket or any fd pair, run by a thread, with fault injection for the reliability tests.

Faults: :meth:`Emulator.corrupt` flips the n-th byte from now in either direction; :meth:`mute`
hangs the firmware (input discarded, nothing sent, LEDs frozen) until :meth:`unmute`;
:meth:`unplug` closes the port (the host's reads fail) and :meth:`replug` opens a new one (a new
pty path or TCP port), rebooting the board unless it stayed powered; :meth:`duplicate_buttons`
sends every BTN frame more than once; :meth:`lose_acks` loses the host's next BTN
acknowledgements; :meth:`reset` restarts the board in place; :meth:`press` and :meth:`burst` press
buttons; :meth:`inject` writes raw bytes to the host. Every boot (start, :meth:`reset`, a replug
after power loss) draws a new boot id (:attr:`boot_id`, protocol version 2).

Command line: ``python -m perturb_robot.hardware.emulator [--tcp PORT]`` prints the URL to open and
runs until
killed; lines on stdin (``press H 2``, ``mute``, ``unplug``, ``replug``, ``corrupt rx 3``,
``leds``, ``help``) drive it by hand. Bad arguments are refused with one line and exit status 2.
"""

from __future__ import annotations

import argparse
import math
import sys
import threading
import time
from collections import Counter, deque
from collections.abc import Callable, Iterable
from typing import Literal, Protocol, TypeVar, cast

from perturb_robot.errors import HardwareError, PerturbRobotError
from perturb_robot.hardware.board_model import (
    FAILSAFE_S,
    FW_VERSION,
    MAX_FAILSAFE_S,
    PENDING_MAX,
    RESEND_S,
    BoardModel,
)
from perturb_robot.hardware.emulator_ports import FdPort, PtyPort, TcpPort
from perturb_robot.hardware.protocol import (
    MAX_FW_VERSION,
    N_FIRES,
    PROTO_MIN,
    PROTO_VERSION,
    Ack,
    Btn,
    Frame,
    FrameError,
    FrameReader,
    decode,
    encode,
)
from perturb_robot.parsing import OneLineParser

Direction = Literal["rx", "tx"]  # rx: host → board, tx: board → host
TICK_S = 0.002
T = TypeVar("T")


class Port(Protocol):
    @property
    def url(self) -> str | None: ...

    def read(self, timeout: float) -> bytes: ...

    def write(self, data: bytes) -> None: ...

    def close(self) -> None: ...


class EmulatorError(HardwareError):
    """An emulator used out of order (unplugged twice, replugged while plugged in, ...)."""


class Emulator:
    """The board on a port, served by a background thread. Use as a context manager or call
    :meth:`start` and :meth:`stop`. ``transport`` is ``"pty"`` or ``"tcp"``; pass ``port`` to run
    on another :class:`Port` (e.g. an :class:`~perturb_robot.hardware.emulator_ports.FdPort`)."""

    def __init__(
        self,
        *,
        transport: Literal["pty", "tcp"] = "pty",
        tcp_port: int = 0,
        port: Port | None = None,
        proto: int = PROTO_VERSION,
        fw_version: str = FW_VERSION,
        failsafe_s: float = FAILSAFE_S,
        resend_s: float = RESEND_S,
        pending_max: int = PENDING_MAX,
        nfires: int = N_FIRES,
        seed: int | None = None,
        trace: int = 500,
    ) -> None:
        if transport not in ("pty", "tcp"):
            raise EmulatorError(f"transport={transport!r}: expected 'pty' or 'tcp'")
        self.transport, self._tcp_port = transport, tcp_port
        self.model = BoardModel(
            proto=proto,
            fw_version=fw_version,
            failsafe_s=failsafe_s,
            resend_s=resend_s,
            pending_max=pending_max,
            nfires=nfires,
            now=time.monotonic(),
            seed=seed,
        )
        self._lock = threading.RLock()  # model, faults, outbox; the port is the thread's alone
        self._calls: deque[tuple[Callable[[], object], threading.Event, list[object]]] = deque()
        self._port: Port | None = port
        self._url = port.url if port is not None else None
        self._reader = FrameReader()
        self._outbox: list[bytes] = []
        self._rx_count = self._tx_count = 0
        self._corrupt: dict[Direction, dict[int, int]] = {"rx": {}, "tx": {}}
        self._muted = False
        self._powered = True
        self._btn_copies = 1
        self._lose_acks = 0
        self.stats: Counter[str] = Counter()
        self.trace: deque[tuple[float, Direction, bytes]] = deque(maxlen=trace)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.error: BaseException | None = None

    # --- life cycle --------------------------------------------------------------------------

    def start(self) -> Emulator:
        if self._thread is not None:
            raise EmulatorError("emulator already started")
        if self._port is None:
            self._open_port()
        with self._lock:
            self._send(self.model.boot(time.monotonic()))
        self._thread = threading.Thread(target=self._run, name="board-emulator", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2)
        if self._port is not None:
            self._port.close()
            self._port = None

    def __enter__(self) -> Emulator:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    @property
    def url(self) -> str:
        """What the host opens (the latest port's, also while unplugged)."""
        if self._url is None:
            raise EmulatorError("this port has no URL (an fd pair): hand its other end over")
        return self._url

    def _open_port(self) -> None:
        port: Port = PtyPort() if self.transport == "pty" else TcpPort(port=self._tcp_port)
        self._port, self._url = port, port.url

    # --- the board thread --------------------------------------------------------------------

    def _run(self) -> None:
        try:
            while not self._stop.is_set():
                self._step()
        except BaseException as err:  # recorded for the tests, and re-raised on the thread
            self.error = err
            raise

    def _step(self) -> None:
        while self._calls:  # port changes asked for by other threads
            fn, done, box = self._calls.popleft()
            try:
                box.append(fn())
            except Exception as err:
                box.append(err)
            done.set()
        port = self._port
        if port is None:
            time.sleep(TICK_S)
        data = port.read(TICK_S) if port is not None else b""
        with self._lock:
            now = time.monotonic()
            if data:
                data = self._fault("rx", data)
                self.trace.append((now, "rx", data))
            if self._muted or not self._powered:
                self.stats["rx_discarded"] += len(data)
            else:
                out: list[Frame] = []
                for line in self._reader.feed(data):
                    if self._lose_acks and _is_btn_ack(line):
                        self._lose_acks -= 1
                        self.stats["acks_lost"] += 1
                        continue
                    out += self.model.receive(line, now)
                out += self.model.poll(now)
                self._send(out)
            pending, self._outbox = b"".join(self._outbox), []
        if pending and port is not None:
            port.write(pending)

    def _in_loop(self, fn: Callable[[], T]) -> T:
        """Run ``fn`` on the board thread (which alone touches the port) and return its result."""
        if self._thread is None or not self._thread.is_alive():
            return fn()
        done, box = threading.Event(), cast(list[object], [])
        self._calls.append((fn, done, box))
        if not done.wait(timeout=5):
            raise EmulatorError(f"the board thread did not run {fn.__name__} within 5 s")
        if isinstance(box[0], Exception):
            raise box[0]
        return box[0]  # type: ignore[return-value]

    def _send(self, frames: Iterable[Frame]) -> None:
        """Queue frames for the wire (under the lock), applying duplication and tx faults."""
        for frame in frames:
            data = encode(frame)
            copies = self._btn_copies if isinstance(frame, Btn) else 1
            for _ in range(copies):
                wire = self._fault("tx", data)
                self.trace.append((time.monotonic(), "tx", wire))
                self._outbox.append(wire)
            self.stats["frames_out"] += copies
            self.stats["btn_duplicates"] += copies - 1

    def _fault(self, direction: Direction, data: bytes) -> bytes:
        start = self._rx_count if direction == "rx" else self._tx_count
        if direction == "rx":
            self._rx_count += len(data)
        else:
            self._tx_count += len(data)
        plan = self._corrupt[direction]
        if not plan:
            return data
        buf = bytearray(data)
        for at in [a for a in plan if start <= a < start + len(data)]:
            buf[at - start] ^= plan.pop(at)
            self.stats[f"corrupted_{direction}"] += 1
        return bytes(buf)

    # --- what the board shows ----------------------------------------------------------------

    @property
    def leds(self) -> tuple[bool, ...]:
        with self._lock:
            return self.model.leds

    @property
    def lights(self) -> tuple[int, ...]:
        with self._lock:
            return self.model.lights

    @property
    def levels(self) -> tuple[int, ...]:
        with self._lock:
            return tuple(self.model.levels)

    @property
    def boot_id(self) -> int | None:
        """This boot's id (None for a version-1 board)."""
        with self._lock:
            return self.model.boot_id

    @property
    def failsafe(self) -> bool:
        with self._lock:
            return self.model.failsafe

    # --- buttons -----------------------------------------------------------------------------

    def press(self, who: str, fire: int) -> int | None:
        """Press button (who = "H" or "R", fire 0–4); the event number, or None if the board
        dropped the press (no free slot, or unpowered)."""
        return self.burst([(who, fire)])[0]

    def burst(self, presses: Iterable[tuple[str, int]]) -> list[int | None]:
        """Many presses at once, their BTN frames back to back on the wire."""
        numbers: list[int | None] = []
        with self._lock:
            for who, fire in presses:
                if not self._powered or self._muted:
                    self.stats["presses_ignored"] += 1
                    numbers.append(None)
                    continue
                frames = self.model.press(who, fire, time.monotonic())
                self._send(frames)
                numbers.append(frames[0].seq if frames else None)
        return numbers

    @property
    def pending_events(self) -> tuple[int, ...]:
        """Event numbers sent but not yet acknowledged by the host."""
        with self._lock:
            return self.model.pending_events

    # --- faults ------------------------------------------------------------------------------

    def corrupt(self, direction: Direction, nth: int = 1, mask: int = 0x01) -> None:
        """XOR ``mask`` into the ``nth`` byte (1 = the next) passing ``direction`` from now."""
        if direction not in ("rx", "tx") or nth < 1 or not 1 <= mask <= 0xFF:
            raise EmulatorError(
                f"corrupt({direction!r}, nth={nth}, mask={mask}): expected 'rx' or 'tx', "
                "nth >= 1, mask 1..255"
            )
        with self._lock:
            start = self._rx_count if direction == "rx" else self._tx_count
            self._corrupt[direction][start + nth - 1] = mask

    def mute(self) -> None:
        """Hang the firmware: it reads and discards, sends nothing, its LEDs stay as they are."""
        with self._lock:
            self._muted = True

    def unmute(self) -> None:
        with self._lock:
            self._muted = False
            self._reader.reset()

    def duplicate_buttons(self, copies: int = 2) -> None:
        """Send every BTN frame ``copies`` times in a row (1 restores normal behaviour)."""
        if copies < 1:
            raise EmulatorError(f"copies={copies}: expected at least 1")
        with self._lock:
            self._btn_copies = copies

    def lose_acks(self, count: int = 1) -> None:
        """The next ``count`` BTN acknowledgements from the host are lost on the way (the board
        keeps resending those events)."""
        if count < 0:
            raise EmulatorError(f"count={count}: expected >= 0")
        with self._lock:
            self._lose_acks = count

    def reset(self, *, lose_hint: bool = False) -> None:
        """A reset while plugged in (watchdog, brown-out): levels 0, LEDs off, pending events
        gone, event numbers from 1, a new boot id, a BOOT hint sent (lost with ``lose_hint``)."""
        with self._lock:
            hint = self.model.boot(time.monotonic())
            if lose_hint:
                self.stats["boot_hints_lost"] += 1
            else:
                self._send(hint)

    def inject(self, data: bytes) -> None:
        """Raw bytes to the host (garbage, a hand-made frame)."""
        with self._lock:
            self._outbox.append(data)

    def unplug(self, *, powered: bool = False) -> None:
        """Pull the cable: the port closes (the host's next read fails). ``powered=False`` (an Uno
        on USB power) stops the board until :meth:`replug` boots it; ``powered=True`` (its own
        supply) keeps it running, pending events and all."""

        def pull() -> None:
            if self._port is None:
                raise EmulatorError("unplug: already unplugged")
            self._port.close()
            self._port = None
            with self._lock:
                self._powered = powered
                self._outbox.clear()
                self.stats["unplugs"] += 1

        self._in_loop(pull)

    def replug(self) -> str:
        """Plug back in on a new port; boots the board if it lost power. Returns the new URL."""

        def plug() -> str:
            if self._port is not None:
                raise EmulatorError(f"replug: still plugged in at {self._url}")
            self._open_port()
            with self._lock:
                self._reader.reset()
                if not self._powered:
                    self._powered = True
                    self._send(self.model.boot(time.monotonic()))
                self.stats["replugs"] += 1
            return self.url

        return self._in_loop(plug)


def _is_btn_ack(line: bytes) -> bool:
    try:
        frame = decode(line)
    except FrameError:
        return False
    return isinstance(frame, Ack) and frame.applied is None


# --- command line ------------------------------------------------------------------------------

_HELP = (
    "commands: press H|R 0-4 | burst H0 R3 ... | mute | unmute | unplug [powered] | replug |"
    " reset [quiet] | corrupt rx|tx N | dup N | leds | stats | help | quit"
)


def _command(emu: Emulator, words: list[str]) -> str:
    match words:
        case ["press", who, fire]:
            return f"event {emu.press(who.upper(), int(fire))}"
        case ["burst", *keys]:
            return f"events {emu.burst([(k[0].upper(), int(k[1:])) for k in keys])}"
        case ["mute"]:
            emu.mute()
            return "muted"
        case ["unmute"]:
            emu.unmute()
            return "unmuted"
        case ["unplug", *rest]:
            emu.unplug(powered=rest == ["powered"])
            return "unplugged"
        case ["replug"]:
            return emu.replug()
        case ["reset", *rest] if rest in ([], ["quiet"]):
            emu.reset(lose_hint=rest == ["quiet"])
            return f"reset, boot id {emu.boot_id}"
        case ["corrupt", direction, nth]:
            emu.corrupt(direction, int(nth))  # type: ignore[arg-type]
            return f"will corrupt {direction} byte {nth}"
        case ["dup", copies]:
            emu.duplicate_buttons(int(copies))
            return f"BTN frames x{copies}"
        case ["leds"]:
            return f"lights {emu.lights} levels {emu.levels} failsafe {emu.failsafe}"
        case ["stats"]:
            return str(dict(emu.stats) | dict(emu.model.stats))
    return _HELP


def _seconds(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not math.isfinite(value) or not 0 < value <= MAX_FAILSAFE_S:
        raise argparse.ArgumentTypeError(
            f"{text!r}: expected a number of seconds in (0, {MAX_FAILSAFE_S:g}]"
        )
    return value


def _bounded(low: int, high: int) -> Callable[[str], int]:
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            value = low - 1
        if not low <= value <= high:
            raise argparse.ArgumentTypeError(f"{text!r}: expected an integer {low}..{high}")
        return value

    parse.__name__ = f"integer {low}..{high}"
    return parse


def main(argv: list[str] | None = None) -> int:
    parser = OneLineParser(
        prog="python -m perturb_robot.hardware.emulator",
        description="Emulate the fire-table board; prints the URL to open and runs until killed.",
    )
    parser.add_argument(
        "--tcp", type=_bounded(0, 65535), metavar="PORT", help="serve socket://127.0.0.1:PORT"
    )
    parser.add_argument(
        "--fw-version", default=FW_VERSION, help=f"1..{MAX_FW_VERSION} of [0-9A-Za-z._+-]"
    )
    parser.add_argument(
        "--proto",
        type=_bounded(PROTO_MIN, PROTO_VERSION),
        default=PROTO_VERSION,
        help=f"protocol version the board speaks ({PROTO_MIN}: no boot id)",
    )
    parser.add_argument("--failsafe-s", type=_seconds, default=FAILSAFE_S, metavar="S")
    args = parser.parse_args(argv)
    try:
        emu = Emulator(
            transport="pty" if args.tcp is None else "tcp",
            tcp_port=args.tcp or 0,
            proto=args.proto,
            fw_version=args.fw_version,
            failsafe_s=args.failsafe_s,
        ).start()
    except (PerturbRobotError, OSError) as err:
        print(f"{parser.prog}: error: {err}", file=sys.stderr)
        return 2
    try:
        print(emu.url, flush=True)
        try:
            for line in sys.stdin:
                words = line.split()
                if words == ["quit"]:
                    return 0
                if words:
                    try:
                        print(_command(emu, words), flush=True)
                    except (ValueError, IndexError, PerturbRobotError) as err:
                        print(f"error: {err}", flush=True)
            threading.Event().wait()  # stdin closed: serve until killed
        except KeyboardInterrupt:
            pass
    finally:
        emu.stop()
    return 0


if __name__ == "__main__":
    sys.exit(main())

__all__ = ["Emulator", "EmulatorError", "FdPort", "Port", "PtyPort", "TcpPort", "main"]
