"""The compiled Arduino firmware (hardware/firmware) under simavr, spoken to over its pty.

The frame codec is written out here (CRC-16/CCITT-FALSE = ``binascii.crc_hqx(data, 0xFFFF)``) so
that these tests depend on nothing but the protocol text of issue 5 and the firmware itself.
Timings are checked in simulated time (the harness reports it), since simavr falls behind the
wall clock on a loaded machine.

Protocol 2 (issue 8 §5): the board ends its HELLO reply, PONG, levels ACK, BTN and BOOT with a
boot id (four upper-case hex digits) that changes on every reset. ``Port`` checks and strips it
from every frame it returns (``Port.boots`` lists the ids seen), so the version-1 expectations
below read as before; the boot-id tests look at the raw lines.
"""

from __future__ import annotations

import binascii
import importlib.util
import itertools
import re
import statistics
import sys
import time
from pathlib import Path

import pytest
import serial

ROOT = Path(__file__).resolve().parents[1]

try:
    from perturb_robot.hardware.simavr import board as simboard
except ImportError:  # `hardware` not importable as a package here: load the module by path
    _spec = importlib.util.spec_from_file_location(
        "hardware_simavr_board", ROOT / "hardware" / "simavr" / "board.py"
    )
    assert _spec is not None and _spec.loader is not None
    simboard = importlib.util.module_from_spec(_spec)
    sys.modules[_spec.name] = simboard
    _spec.loader.exec_module(simboard)

pytestmark = pytest.mark.slow

FW_PROTOCOL = "2"
NFIRES = 5
MAX_FRAME = 48
TWO_32 = 1 << 32


# ---- the frame codec, from the protocol table ---------------------------------------------------


def crc(body: bytes) -> int:
    return binascii.crc_hqx(body, 0xFFFF)


def frame(body: str) -> bytes:
    data = body.encode("ascii")
    return data + b"*%04X\n" % crc(data)


def check_frame(line: bytes) -> str:
    """The body of one received line; every frame from the board must be well formed."""
    assert line.endswith(b"\n"), line
    assert len(line) <= MAX_FRAME, line
    body, star, tail = line[:-1].rpartition(b"*")
    assert star and len(tail) == 4 and tail == tail.upper(), line
    assert int(tail, 16) == crc(body), f"bad CRC from the board: {line!r}"
    return body.decode("ascii")


PLAIN_FIELDS = {"HELLO": 5, "PONG": 3, "ACK": 3, "BTN": 4, "BOOT": 4}  # version 1, with seq
HEX4 = re.compile(r"[0-9A-F]{4}")


def split_boot(body: str) -> tuple[str, int | None]:
    """A frame body without its trailing boot id (protocol 2), and the id (None: version 1)."""
    fields = body.split(" ")
    plain = PLAIN_FIELDS.get(fields[1] if len(fields) > 1 else "")
    if plain is not None and len(fields) == plain + 1 and HEX4.fullmatch(fields[-1]):
        return " ".join(fields[:-1]), int(fields[-1], 16)
    return body, None


class Port:
    """The host end of the pty: frames out, well-formed frames in (each with its arrival time),
    their boot ids stripped and kept in ``boots``."""

    def __init__(self, url: str) -> None:
        self.ser = serial.serial_for_url(url, baudrate=simboard.BAUD, timeout=0.01)
        self.buf = bytearray()
        self.boots: list[int] = []

    def close(self) -> None:
        self.ser.close()

    def sync(self, timeout: float = 10.0) -> None:
        """Wait until the board answers a PING. Opening the pty flushes its input, possibly in
        the middle of the BOOT line: fragments before the first reply are skipped."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            self.send("1 PING")
            retry = time.monotonic() + 0.5
            while (got := self.next_line(retry - time.monotonic())) is not None:
                if got[1].startswith(b"1 PONG "):
                    check_frame(got[1])
                    return
        raise AssertionError("the board never answered PING")

    def send(self, body: str) -> None:
        self.ser.write(frame(body))

    def send_raw(self, data: bytes) -> None:
        self.ser.write(data)

    def next_line(self, timeout: float) -> tuple[float, bytes] | None:
        deadline = time.monotonic() + timeout
        while True:
            nl = self.buf.find(b"\n")
            if nl >= 0:
                line = bytes(self.buf[: nl + 1])
                del self.buf[: nl + 1]
                return time.monotonic(), line
            if time.monotonic() > deadline:
                return None
            self.buf += self.ser.read(max(1, self.ser.in_waiting))

    def next_frame(self, timeout: float) -> tuple[float, str] | None:
        got = self.next_line(timeout)
        if got is None:
            return None
        body, boot = split_boot(check_frame(got[1]))
        if boot is not None:
            self.boots.append(boot)
        return got[0], body

    def wait_for(self, pred, timeout: float = 3.0) -> tuple[float, str] | None:
        """The first frame matching ``pred`` within ``timeout`` s (others are dropped)."""
        deadline = time.monotonic() + timeout
        while (left := deadline - time.monotonic()) > 0:
            got = self.next_frame(left)
            if got is not None and pred(got[1]):
                return got
        return None

    def request(self, seq: int, body: str, timeout: float = 3.0) -> str:
        """Send ``<seq> <body>`` and return the reply's fields after the seq."""
        self.send(f"{seq} {body}")
        got = self.wait_for(lambda b: b.split(" ")[0] == str(seq) and " BTN " not in b, timeout)
        assert got is not None, f"no reply to {seq} {body}"
        return got[1].split(" ", 1)[1]

    def nak(self, raw: bytes, timeout: float = 3.0) -> str:
        """Send raw bytes; return the NAK reason the board answers with."""
        self.send_raw(raw)
        got = self.wait_for(lambda b: b.startswith("0 NAK "), timeout)
        assert got is not None, f"no NAK for {raw!r}"
        return got[1].split(" ")[2]


def collect(board, port: Port, sim_seconds: float, timeout: float = 20.0):
    """All frames that arrive while the simulation advances ``sim_seconds``; also returns the
    wall/sim rate seen meanwhile (to turn wall-clock intervals into simulated ones)."""
    frames = []
    t0, s0 = time.monotonic(), board.sim_time()
    while (s := board.sim_time()) - s0 < sim_seconds:
        assert time.monotonic() - t0 < timeout, "simulation stalled"
        got = port.next_frame(0.02)
        if got is not None:
            frames.append(got)
    while (got := port.next_frame(0.05)) is not None:  # what was on its way
        frames.append(got)
    rate = (s - s0) / max(time.monotonic() - t0, 1e-6)
    return frames, rate


def btn_frames(frames, side: str | None = None, fire: int | None = None):
    out = []
    for t, body in frames:
        fields = body.split(" ")
        if len(fields) == 4 and fields[1] == "BTN":
            if (side is None or fields[2] == side) and (fire is None or fields[3] == str(fire)):
                out.append((t, int(fields[0]), fields[2], int(fields[3])))
    return out


# ---- fixtures -----------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def built():
    missing = simboard.missing_packages()
    if missing:
        pytest.skip(
            "firmware tests need the Debian package(s) "
            + " ".join(missing)
            + f" (apt-get install -y {simboard.APT_PACKAGES})"
        )
    return simboard.build_firmware()


@pytest.fixture
def table(built):
    elf, harness = built
    board = simboard.SimavrBoard(elf, harness)
    port = Port(board.url)
    port.sync()
    try:
        yield board, port
    finally:
        port.close()
        board.close()


# ---- the issue's examples -----------------------------------------------------------------------


def test_issue_example_crcs_are_right():
    assert crc(b"123456789") == 0x29B1  # the CRC-16/CCITT-FALSE check value
    assert frame("7 SET 2 3") == b"7 SET 2 3*3DDE\n"
    assert frame("7 ACK 00300") == b"7 ACK 00300*9D58\n"


def test_issue_example_byte_for_byte(table):
    board, port = table
    assert port.request(1, "HELLO 1") == "HELLO 1 2.0.0 5"  # a version-1 host: no boot ids
    port.send_raw(b"7 SET 2 3*3DDE\n")  # the issue's frame, from the power-up state
    deadline = time.monotonic() + 3.0
    while (got := port.next_line(deadline - time.monotonic())) is not None:
        if got[1].startswith(b"7 "):
            break
    assert got is not None, "no reply to the issue's example"
    assert got[1] == b"7 ACK 00300*9D58\n"  # the issue's answer, byte for byte
    assert board.lights() == [0, 0, 3, 0, 0]


# ---- requests and replies -----------------------------------------------------------------------


def test_boot_and_hello(table):
    board, port = table
    # the fixture's PING has passed: the board is idle (a reset mid-line truncates a frame)
    board.reset()  # as the DTR line does when a host opens a real Uno
    got = port.wait_for(lambda b: b.startswith("0 BOOT "))
    assert got is not None, "no 0 BOOT after reset"
    _, _, proto, fw = got[1].split(" ")
    assert proto == FW_PROTOCOL
    boot = port.boots[-1]
    reply = port.request(1, "HELLO 2").split(" ")
    assert reply == ["HELLO", FW_PROTOCOL, fw, str(NFIRES)] and port.boots[-1] == boot
    # the board speaks the host's version, at most its own
    assert port.request(255, "HELLO 3").split(" ") == ["HELLO", FW_PROTOCOL, fw, str(NFIRES)]
    assert port.request(254, "HELLO 1").split(" ") == ["HELLO", "1", fw, str(NFIRES)]


def test_all_sets_the_lights(table):
    board, port = table
    assert board.lights() == [0] * NFIRES
    assert port.request(2, "ALL 31204") == "ACK 31204"
    assert board.lights() == [3, 1, 2, 0, 0]  # intensity 4 (burned out) shows no light
    expected = [True, True, True, True, False, False, True, True, False] + [False] * 6
    assert board.leds() == expected  # LED i = light i % 3 of fire i // 3
    assert port.request(3, "ALL 33333") == "ACK 33333"
    assert board.leds() == [True] * 15
    assert port.request(4, "ALL 44444") == "ACK 44444"
    assert board.leds() == [False] * 15
    assert port.request(4, "ALL 12340") == "ACK 12340"  # a replayed seq is simply answered
    assert board.lights() == [1, 2, 3, 0, 0]


def test_set_changes_one_fire(table):
    board, port = table
    assert port.request(10, "SET 0 2") == "ACK 20000"
    assert port.request(11, "SET 4 3") == "ACK 20003"
    assert port.request(12, "SET 2 4") == "ACK 20403"
    assert port.request(13, "SET 0 1") == "ACK 10403"
    assert board.lights() == [1, 0, 0, 0, 3]


def test_ping_pong_reports_millis(table):
    board, port = table
    s0, m0 = board.sim_time(), int(port.request(20, "PING").split(" ")[1])
    collect(board, port, 0.5)
    s1, m1 = board.sim_time(), int(port.request(21, "PING").split(" ")[1])
    assert 0 < m0 < m1
    assert abs((m1 - m0) - (s1 - s0) * 1000) < 60  # millis() is simulated time


# ---- bad frames ---------------------------------------------------------------------------------


def test_bad_crc_is_nakked_and_ignored(table):
    board, port = table
    good = frame("5 ALL 33333")
    assert port.nak(good[:-5] + b"%04X\n" % (crc(b"5 ALL 33333") ^ 0x0001)) == "CRC"
    assert port.nak(good.replace(b"ALL", b"ALM")) == "CRC"  # a corrupted byte in the body
    assert port.nak(good[:-5] + good[-5:].lower()) == "CRC"  # hex must be upper case
    assert port.nak(b"5 ALL 33333\n") == "CRC"  # no CRC at all
    assert port.nak(good[:-2] + b"\n") == "CRC"  # CRC too short
    assert port.nak(good.replace(b"*", b"#")) == "CRC"
    assert board.lights() == [0] * NFIRES  # none of them was applied
    assert port.request(5, "ALL 33333") == "ACK 33333"  # and the link is still in step


def test_unknown_command_is_nak_cmd(table):
    _, port = table
    for body in ("5 FOO", "5 ping", "5 BTN H 2", "5 PONG 7", "5  PING"):
        assert port.nak(frame(body)) == "CMD", body
    assert port.request(5, "PING").startswith("PONG ")


def test_bad_arguments_are_nak_arg(table):
    board, port = table
    bodies = [
        "5 ALL 3120",
        "5 ALL 312040",
        "5 ALL 31205",
        "5 ALL 3120x",
        "5 ALL",
        "5 ALL 31204 1",
        "5 ALL 31204 ",
        "5 SET 5 1",
        "5 SET 1 5",
        "5 SET 1",
        "5 SET 1 1 1",
        "5 SET 01 1",
        "5 SET -1 1",
        "5 PING 1",
        "5 HELLO",
        "5 HELLO x",
        "5 ACK 1",
        "0 PING",  # host requests use seq 1-255
        "256 PING",
        "007 PING",
        "x PING",
        " 5 PING",
        "5",
    ]
    for body in bodies:
        assert port.nak(frame(body)) == "ARG", body
    assert board.lights() == [0] * NFIRES
    assert port.request(6, "ALL 01234") == "ACK 01234"


def test_overlong_line_rejected(table):
    board, port = table
    # 48 bytes with the newline: still a frame (CRC good, command unknown)
    at_limit = frame("9 " + "X" * 40)
    assert len(at_limit) == MAX_FRAME
    assert port.nak(at_limit) == "CMD"
    over = frame("9 " + "X" * 41)  # 49 bytes, CRC good: rejected unread
    assert len(over) == MAX_FRAME + 1
    assert port.nak(over) == "CRC"
    assert port.nak(b"Q" * 300 + b"\n") == "CRC"  # one NAK per line, however long
    assert port.wait_for(lambda b: "NAK" in b, timeout=0.3) is None
    # and it resynchronises at the next newline
    assert port.request(9, "ALL 22222") == "ACK 22222"
    assert board.lights() == [2] * NFIRES


# ---- buttons ------------------------------------------------------------------------------------


def test_button_event_resent_until_acked(table):
    board, port = table
    board.press("H", 2)
    first = port.wait_for(lambda b: " BTN " in b)
    assert first is not None, "no BTN event for a press"
    n, side, fire = first[1].split(" ")[0], *first[1].split(" ")[2:]
    assert (side, fire) == ("H", "2") and 1 <= int(n) <= 255
    frames, rate = collect(board, port, 1.05)
    resent = [first] + [(t, b) for t, b in frames if b.split(" ")[:2] == [n, "BTN"]]
    assert all(b == first[1] for _, b in resent)  # the same frame, same n
    gaps = [(b[0] - a[0]) * rate for a, b in itertools.pairwise(resent)]
    assert 4 <= len(gaps) <= 6, gaps  # every 200 ms of simulated time
    assert 0.17 < statistics.median(gaps) < 0.25, gaps
    port.send("99 ACK")  # someone else's event: changes nothing
    frames, _ = collect(board, port, 0.45)
    assert len(btn_frames(frames)) >= 2
    port.send(f"{n} ACK")
    frames, _ = collect(board, port, 0.15)  # what was already on its way
    frames, _ = collect(board, port, 0.6)
    assert btn_frames(frames) == [], "resent after its ACK"
    board.release("H", 2)  # a release is no event
    board.tap("R", 0)
    nxt = port.wait_for(lambda b: " BTN " in b)
    assert nxt is not None and nxt[1].split(" ")[1:] == ["BTN", "R", "0"]
    assert int(nxt[1].split(" ")[0]) == int(n) % 255 + 1  # the next event number


def test_debounce_ignores_a_glitch(table):
    board, port = table
    board.press("H", 1, ms=2)  # 2 ms of simulated time, then released
    board.press("R", 3, ms=8)
    frames, _ = collect(board, port, 0.4)
    assert btn_frames(frames) == []
    board.tap("H", 1, ms=40)
    frames, _ = collect(board, port, 0.15)
    assert {(s, f) for _, _, s, f in btn_frames(frames)} == {("H", 1)}  # (a resend or not)
    assert len({n for _, n, _, _ in btn_frames(frames)}) == 1


def ack_until_quiet(board, port: Port, quiet: float = 0.5, timeout: float = 20.0):
    """Act as the host: ACK every BTN frame (resends too) until none comes for ``quiet``
    simulated seconds. Returns {n: (side, fire)} and asserts a resend never changes its event."""
    events: dict[int, tuple[str, int]] = {}
    t0 = time.monotonic()
    while True:
        assert time.monotonic() - t0 < timeout, "BTN frames never stopped"
        frames, _ = collect(board, port, quiet)
        seen = btn_frames(frames)
        if not seen:
            return events
        for _, n, side, fire in seen:
            assert events.setdefault(n, (side, fire)) == (side, fire)
            port.send(f"{n} ACK")


def test_burst_of_presses_nothing_lost_nothing_doubled(table):
    board, port = table
    # every button held at once, including PB0/PB1 while LED updates write that port
    for fire in range(NFIRES):
        board.press("H", fire)
        board.press("R", fire)
    assert port.request(30, "ALL 12321") == "ACK 12321"
    assert port.request(31, "ALL 32123") == "ACK 32123"
    events = ack_until_quiet(board, port)
    assert sorted(events.values()) == [(s, f) for s in "HR" for f in range(NFIRES)]
    assert sorted(events) == list(range(1, 11))  # consecutive event numbers from boot
    # still held through those port writes: pressing a held button again is no new press
    for fire in range(NFIRES):
        board.press("H", fire)
        board.press("R", fire)
    assert port.request(32, "ALL 00000") == "ACK 00000"
    assert ack_until_quiet(board, port, quiet=0.3) == {}
    # releasing gives no event; a second burst of taps is numbered on
    for fire in range(NFIRES):
        board.release("H", fire)
        board.release("R", fire)
    frames, _ = collect(board, port, 0.3)
    assert btn_frames(frames) == []
    for fire in range(NFIRES):
        board.tap("R", fire)
        board.tap("H", fire)
    events = ack_until_quiet(board, port)
    assert sorted(events) == list(range(11, 21))
    assert sorted(events.values()) == [(s, f) for s in "HR" for f in range(NFIRES)]


# ---- fail-safe and the millis() wrap ------------------------------------------------------------


def _watch_lights(board, port, seconds: float):
    """(simulated seconds, lit LEDs) samples while the simulation runs ``seconds``."""
    samples = []
    s0 = board.sim_time()
    t0 = time.monotonic()
    while (s := board.sim_time()) - s0 < seconds:
        assert time.monotonic() - t0 < 30, "simulation stalled"
        samples.append((s - s0, sum(board.leds())))
        port.next_frame(0.03)
    return samples


def _assert_failsafe(samples, lit: int) -> None:
    on = [t for t, n in samples if n == lit]
    off = [t for t, n in samples if n == 0]
    assert on and off, samples
    assert all(n in (0, lit) for _, n in samples), samples
    assert max(on) < min(off), "lights came back without a frame"
    assert 2.85 <= min(off) <= 3.2, f"fail-safe after {min(off):.3f} s, not 3 s"


def test_failsafe_after_3_s_without_frames(table):
    board, port = table
    assert port.request(40, "ALL 33333") == "ACK 33333"
    _assert_failsafe(_watch_lights(board, port, 3.4), lit=15)
    # the host speaks again: the state comes back
    assert port.request(41, "PING").startswith("PONG ")
    assert board.lights() == [3] * NFIRES
    # a NAKked frame is not the host speaking
    collect(board, port, 3.1)
    assert board.lights() == [0] * NFIRES
    assert port.nak(frame("42 FOO")) == "CMD"
    assert board.lights() == [0] * NFIRES
    assert port.request(43, "SET 1 1") == "ACK 31333"
    assert board.lights() == [3, 1, 3, 3, 3]


def test_millis_wrap(table):
    board, port = table
    # the fail-safe timer across the wrap: armed 1.5 s before millis() overflows
    board.set_millis(TWO_32 - 1500)
    assert port.request(50, "ALL 21000") == "ACK 21000"
    _assert_failsafe(_watch_lights(board, port, 3.4), lit=3)
    pong = int(port.request(51, "PING").split(" ")[1])
    assert 1500 < pong < 2500  # wrapped
    assert board.lights() == [2, 1, 0, 0, 0]
    # BTN resends across the wrap, every 200 ms, neither a flood nor a stop
    board.set_millis(TWO_32 - 300)
    board.press("R", 4)
    frames, rate = collect(board, port, 1.0)
    events = btn_frames(frames, "R", 4)
    assert len({n for _, n, _, _ in events}) == 1
    gaps = [(b[0] - a[0]) * rate for a, b in itertools.pairwise(events)]
    assert 4 <= len(gaps) <= 6 and all(0.1 < g < 0.35 for g in gaps), gaps
    port.send(f"{events[0][1]} ACK")
    collect(board, port, 0.1)  # let the ACK land before time jumps again
    # a debounce that straddles the wrap
    board.set_millis(TWO_32 - 5)
    board.press("H", 0, ms=50)
    frames, _ = collect(board, port, 0.3)
    assert {(n, s, f) for _, n, s, f in btn_frames(frames)} == {(events[0][1] + 1, "H", 0)}


# ---- the harness's fault injection (used by the host tests against this firmware) -------------


def test_harness_faults(table):
    board, port = table
    board.corrupt("rx", 3)  # host → board: the firmware sees a bad CRC
    assert port.nak(frame("60 ALL 11111")) == "CRC"
    assert board.lights() == [0] * NFIRES
    board.corrupt("tx", 3)  # board → host: the reply arrives damaged
    port.send("61 PING")
    got = port.next_line(3.0)
    assert got is not None and got[1].startswith(b"61!PONG ")  # byte 3, " " ^ 0x01 = "!"
    assert port.request(62, "ALL 22222") == "ACK 22222"
    board.mute()  # hung: no reply, the LEDs stay as they were
    port.send("63 ALL 33333")
    assert port.next_line(0.5) is None
    assert board.lights() == [2] * NFIRES
    board.unmute()  # what the host sent meanwhile is gone
    assert port.request(64, "PING").startswith("PONG ")
    assert board.lights() == [2] * NFIRES
    board.duplicate_buttons(3)
    board.lose_acks(1)
    board.tap("H", 4)
    first = port.wait_for(lambda b: " BTN " in b)
    assert first is not None
    n = first[1].split(" ")[0]
    copies = [first] + [f for f in (port.next_frame(0.2) for _ in range(2)) if f is not None]
    assert [b for _, b in copies] == [first[1]] * 3
    port.send(f"{n} ACK")  # lost: the board resends
    assert port.wait_for(lambda b: b == first[1], timeout=2.0) is not None
    port.send(f"{n} ACK")
    board.duplicate_buttons(1)
    collect(board, port, 0.15)
    frames, _ = collect(board, port, 0.5)
    assert btn_frames(frames) == []
    board.inject(b"garbage\n")
    assert port.next_line(2.0)[1] == b"garbage\n"


# ---- protocol 2: the boot id (issue 8 §5) ----------------------------------------------------


def _raw_reply(port: Port, seq: int, body: str) -> bytes:
    port.send(f"{seq} {body}")
    deadline = time.monotonic() + 3.0
    while (got := port.next_line(deadline - time.monotonic())) is not None:
        if got[1].startswith(b"%d " % seq):
            return got[1]
    raise AssertionError(f"no reply to {seq} {body}")


def test_boot_id_ends_every_board_frame_and_changes_on_every_reset(table):
    board, port = table
    hello = _raw_reply(port, 1, "HELLO 2")
    boot = int(check_frame(hello).split(" ")[-1], 16)
    assert hello == frame(f"1 HELLO 2 2.0.0 5 {boot:04X}")
    assert _raw_reply(port, 2, "SET 2 3") == frame(f"2 ACK 00300 {boot:04X}")
    assert check_frame(_raw_reply(port, 3, "PING")).endswith(f" {boot:04X}")
    board.tap("R", 1)
    btn = port.wait_for(lambda b: " BTN " in b)
    assert btn is not None and btn[1] == "1 BTN R 1" and port.boots[-1] == boot
    ids = [boot]
    for _ in range(4):
        board.reset()  # the EEPROM counter steps: never the previous boot's id
        got = port.wait_for(lambda b: b.startswith("0 BOOT "))
        assert got is not None and got[1] == "0 BOOT 2 2.0.0", got
        ids.append(port.boots[-1])
        pong = check_frame(_raw_reply(port, 4, "PING"))
        assert pong.endswith(f" {ids[-1]:04X}")
    assert all(a != b for a, b in itertools.pairwise(ids)) and len(set(ids)) == len(ids)


def test_an_ack_naming_another_boot_leaves_the_event_pending(table):
    board, port = table
    boot = int(check_frame(_raw_reply(port, 1, "HELLO 2")).split(" ")[-1], 16)
    board.tap("H", 3)
    first = port.wait_for(lambda b: " BTN " in b)
    assert first is not None
    n = first[1].split(" ")[0]
    port.send(f"{n} ACK {(boot + 1) % 0xFFFF:04X}")  # an event of an earlier boot: not this one
    frames, _ = collect(board, port, 0.5)
    assert len(btn_frames(frames, "H", 3)) >= 2  # still resent
    port.send(f"{n} ACK {boot:04X}")
    collect(board, port, 0.15)
    frames, _ = collect(board, port, 0.5)
    assert btn_frames(frames) == []
    assert port.nak(frame(f"{n} ACK {boot:04x}")) == "ARG"  # upper-case hex only


def test_a_version_1_host_gets_no_boot_id_until_a_reset(table):
    board, port = table
    assert _raw_reply(port, 1, "HELLO 1") == frame("1 HELLO 1 2.0.0 5")
    assert _raw_reply(port, 2, "ALL 12340") == frame("2 ACK 12340")
    board.tap("H", 0)
    deadline = time.monotonic() + 3.0
    while (got := port.next_line(deadline - time.monotonic())) is not None:
        if b" BTN " in got[1]:
            break
    assert got is not None, "no BTN event"
    n = got[1].split(b" ")[0].decode()
    assert got[1] == frame(f"{n} BTN H 0")  # version 1: no boot id
    port.send(f"{n} ACK")
    board.reset()
    assert port.wait_for(lambda b: b.startswith("0 BOOT ")) is not None
    assert check_frame(_raw_reply(port, 3, "PING")).count(" ") == 3  # "3 PONG m id": 2 again
