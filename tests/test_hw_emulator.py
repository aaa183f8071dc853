"""The board emulator: the firmware's rules as a pure model (fake clock), then the emulator on a
pty, a TCP socket and an fd pair, driven byte for byte with pyserial, its faults, and its command
line. The model speaks protocol 2 (boot ids) unless a host's HELLO 1 asks for version 1."""

from __future__ import annotations

import itertools
import os
import socket
import subprocess
import sys
import time

import pytest
import serial

from perturb_robot.errors import InvalidParameterError
from perturb_robot.hardware.board_model import BoardModel, PressError
from perturb_robot.hardware.emulator import Emulator, EmulatorError
from perturb_robot.hardware.emulator_ports import FdPort
from perturb_robot.hardware.lights import led_pattern, lights_from_leds, lights_of
from perturb_robot.hardware.protocol import (
    Ack,
    All,
    Boot,
    Btn,
    HelloReply,
    Nak,
    Ping,
    Pong,
    Set,
    crc16,
    decode,
    encode,
)
from perturb_robot.hardware.protocol import Hello as HelloFrame

# --- the model -----------------------------------------------------------------------------


def _signed(body: bytes) -> bytes:
    return b"%s*%04X\n" % (body, crc16(body))


@pytest.fixture
def board() -> BoardModel:
    model = BoardModel(fw_version="t-1")
    model.boot(0.0)
    return model


def test_boot_hint_and_dark_until_the_host_speaks(board) -> None:
    model = BoardModel(fw_version="t-1")
    assert model.boot(5.0) == [Boot(2, "t-1", boot_id=model.boot_id)]
    assert board.failsafe and board.lights == (0,) * 5
    b = board.boot_id
    assert board.receive(encode(HelloFrame(1, 2)), 0.1) == [HelloReply(1, 2, "t-1", 5, b)]
    assert not board.failsafe


def test_every_boot_has_a_new_id() -> None:
    model = BoardModel(seed=1)
    ids = []
    for k in range(2000):
        boot = model.boot(float(k))[0]
        assert isinstance(boot, Boot) and boot.boot_id == model.boot_id
        ids.append(model.boot_id)
    assert all(a != b for a, b in itertools.pairwise(ids))  # never the previous boot's
    assert len(set(ids)) > 1900 and all(0 <= i <= 0xFFFF for i in ids)


def test_a_version_1_host_gets_version_1_frames_until_a_reset(board) -> None:
    b = board.boot_id
    assert board.receive(encode(HelloFrame(1, 1)), 0.0) == [HelloReply(1, 1, "t-1", 5)]
    assert board.receive(encode(Ping(2)), 0.0) == [Pong(2, 0)]
    assert board.press("H", 1, 0.0) == [Btn(1, "H", 1)]
    assert board.receive(encode(HelloFrame(3, 7)), 0.0) == [HelloReply(3, 2, "t-1", 5, b)]
    assert board.receive(encode(Ping(4)), 0.0) == [Pong(4, 0, b)]  # a future host: 2
    board.receive(encode(HelloFrame(5, 1)), 0.0)
    boot = board.boot(1.0)[0]
    assert isinstance(boot, Boot) and boot.proto == 2 and boot.boot_id not in (None, b)
    assert board.receive(encode(Ping(6)), 1.0) == [Pong(6, 0, board.boot_id)]  # 2 again


def test_a_version_1_board_has_no_boot_id() -> None:
    model = BoardModel(proto=1, fw_version="old")
    assert model.boot(0.0) == [Boot(1, "old")] and model.boot_id is None
    assert model.receive(encode(HelloFrame(1, 2)), 0.0) == [HelloReply(1, 1, "old", 5)]
    assert model.receive(encode(Ping(2)), 0.0) == [Pong(2, 0)]


def test_an_ack_naming_another_boot_leaves_the_event_pending(board) -> None:
    (btn,) = board.press("R", 2, 0.0)
    assert btn == Btn(1, "R", 2, board.boot_id)
    other = (board.boot_id + 1) % 0x10000
    assert board.receive(encode(Ack(1, None, other)), 0.1) == []  # an event of an older boot
    assert board.pending_events == (1,) and board.stats["btn_ack_other_boot"] == 1
    board.receive(encode(Ack(1, None, board.boot_id)), 0.1)
    assert board.pending_events == ()


@pytest.mark.parametrize(
    "options",
    [
        {"failsafe_s": float("nan")},
        {"failsafe_s": -1.0},
        {"failsafe_s": 1e9},
        {"resend_s": float("inf")},
        {"pending_max": 0},
        {"proto": -1},
    ],
)
def test_bad_model_options_are_named(options) -> None:
    (name,) = options
    with pytest.raises(InvalidParameterError, match=name):
        BoardModel(**options)


def test_all_and_set_are_acknowledged_with_the_applied_state(board) -> None:
    b = board.boot_id
    assert board.receive(encode(All(4, (1, 2, 3, 4, 0))), 0.0) == [Ack(4, (1, 2, 3, 4, 0), b)]
    assert board.lights == (1, 2, 3, 0, 0)  # 4 (burned out) shows no lights
    assert board.receive(encode(Set(5, 4, 3)), 0.0) == [Ack(5, (1, 2, 3, 4, 3), b)]
    assert board.leds == led_pattern((1, 2, 3, 4, 3))
    assert lights_from_leds(board.leds) == lights_of((1, 2, 3, 4, 3)) == (1, 2, 3, 0, 3)


def test_ping_answers_millis_since_boot(board) -> None:
    assert board.receive(encode(Ping(9)), 1.234) == [Pong(9, 1234, board.boot_id)]


@pytest.mark.parametrize(
    ("line", "reason"),
    [
        (b"7 SET 2 3*3DDF\n", "CRC"),  # bad CRC
        (b"7 SET 2 3\n", "CRC"),  # no CRC
        (_signed(b"7 PING " + b"x" * 40), "CRC"),  # too long
        (_signed(b"7 FIRE"), "CMD"),
        (_signed(b"7 PONG 5"), "CMD"),  # a board frame sent to the board
        (_signed(b"7 BTN H 1"), "CMD"),
        (_signed(b"7 SET 9 9"), "ARG"),
        (_signed(b"0 PING"), "ARG"),  # seq 0 is the board's own
        (_signed(b"0 NAK CRC"), "ARG"),
        (_signed(b"7 HELLO 1 fw 5"), "ARG"),  # a reply, not a request
        (_signed(b"7 ACK 00000"), "ARG"),
    ],
)
def test_bad_frames_get_a_nak_and_change_nothing(board, line, reason) -> None:
    board.receive(encode(All(1, (1, 1, 1, 1, 1))), 0.0)
    assert board.receive(line, 0.5) == [Nak(reason)]
    assert board.levels == [1, 1, 1, 1, 1]
    assert board.last_frame_at == 0.0  # a bad frame does not feed the fail-safe


def test_events_are_resent_every_200_ms_until_acked(board) -> None:
    b = board.boot_id
    assert board.press("H", 2, 0.0) == [Btn(1, "H", 2, b)]
    assert board.press("R", 0, 0.05) == [Btn(2, "R", 0, b)]
    assert board.poll(0.1) == []
    assert board.poll(0.2) == [Btn(1, "H", 2, b)]
    assert board.poll(0.25) == [Btn(2, "R", 0, b)]
    assert board.receive(encode(Ack(1)), 0.3) == []  # (a version-1 ACK, without an id)
    assert board.poll(0.45) == [Btn(2, "R", 0, b)]
    board.receive(encode(Ack(2)), 0.5)
    assert board.poll(5.0) == [] and board.pending_events == ()


def test_event_numbers_wrap_from_255_to_1(board) -> None:
    for n in range(1, 256):
        assert board.press("H", 0, 0.0) == [Btn(n, "H", 0, board.boot_id)]
        board.receive(encode(Ack(n, None, board.boot_id)), 0.0)
    assert board.press("R", 4, 0.0) == [Btn(1, "R", 4, board.boot_id)]


def test_presses_beyond_the_pending_slots_are_dropped_and_counted() -> None:
    model = BoardModel(pending_max=3)
    sent = [model.press("H", 1, 0.0) for _ in range(5)]
    assert [len(s) for s in sent] == [1, 1, 1, 0, 0]
    assert model.stats["presses_dropped"] == 2


def test_unknown_button_is_refused(board) -> None:
    with pytest.raises(PressError, match="'X'"):
        board.press("X", 1, 0.0)
    with pytest.raises(PressError, match="5"):
        board.press("H", 5, 0.0)


def test_failsafe_turns_the_lights_off_after_3_s_until_the_host_speaks(board) -> None:
    board.receive(encode(All(1, (3, 3, 3, 3, 3))), 0.0)
    board.poll(2.9)
    assert board.lights == (3, 3, 3, 3, 3)
    board.receive(b"garbage*0000\n", 2.95)  # not a valid frame
    board.poll(3.0)
    assert board.failsafe and board.lights == (0,) * 5 and not any(board.leds)
    board.receive(encode(Ping(2)), 4.0)
    assert board.lights == (3, 3, 3, 3, 3)


# --- the emulator on a pty -----------------------------------------------------------------


@pytest.fixture
def emu():
    with Emulator(fw_version="t-1", failsafe_s=0.5) as e:
        yield e


def _open(url: str) -> serial.SerialBase:
    port = serial.serial_for_url(url, timeout=0.5)
    time.sleep(0.02)
    port.reset_input_buffer()  # the BOOT hint may or may not be there
    return port


def _ask(port: serial.SerialBase, line: bytes) -> bytes:
    """Send a line, return the next line back (skipping a BOOT hint that may come first)."""
    port.write(line)
    reply = port.readline()
    return port.readline() if reply.startswith(b"0 BOOT ") else reply


def test_pty_answers_byte_for_byte(emu) -> None:
    with _open(emu.url) as port:
        b = emu.boot_id
        assert decode(_ask(port, encode(HelloFrame(8, 2)))) == HelloReply(8, 2, "t-1", 5, b)
        assert _ask(port, b"7 SET 2 3*3DDE\n") == encode(Ack(7, (0, 0, 3, 0, 0), b))
        assert emu.lights == (0, 0, 3, 0, 0) and emu.leds[6:9] == (True, True, True)
        assert decode(_ask(port, encode(HelloFrame(8, 1)))) == HelloReply(8, 1, "t-1", 5)
        assert _ask(port, b"7 SET 2 3*3DDE\n") == b"7 ACK 00300*9D58\n"  # the issue's, v1


def test_corrupted_byte_in_each_direction(emu) -> None:
    with _open(emu.url) as port:
        emu.corrupt("rx", nth=3)
        assert _ask(port, encode(Ping(1))) == encode(Nak("CRC"))
        emu.corrupt("tx", nth=5)
        reply = _ask(port, encode(Ping(2)))
        assert reply.startswith(b"2 PO") and reply != encode(Pong(2, 0))
        with pytest.raises(ValueError):
            decode(reply)
        assert emu.stats["corrupted_rx"] == emu.stats["corrupted_tx"] == 1


def test_mute_stops_answering_until_unmute(emu) -> None:
    with _open(emu.url) as port:
        _ask(port, encode(All(1, (1, 2, 3, 0, 0))))
        emu.mute()
        port.timeout = 0.3
        assert _ask(port, encode(Ping(2))) == b""
        assert emu.lights == (1, 2, 3, 0, 0)  # hung: frozen, not even the fail-safe runs
        emu.unmute()
        assert decode(_ask(port, encode(Ping(3)))).seq == 3


def test_unplug_fails_the_host_and_replug_gives_a_fresh_board(emu) -> None:
    port = _open(emu.url)
    _ask(port, encode(All(1, (1, 2, 3, 0, 0))))
    emu.unplug()
    with pytest.raises(serial.SerialException):
        port.read(1)
    port.close()
    assert emu.press("H", 1) is None  # no power, no press
    url = emu.replug()
    assert url == emu.url and os.path.exists(url)
    with _open(url) as port:
        assert decode(_ask(port, encode(Ping(2)))).seq == 2
        assert emu.levels == (0, 0, 0, 0, 0)  # it rebooted
    with pytest.raises(EmulatorError, match="still plugged in"):
        emu.replug()


def test_unplug_powered_keeps_the_board_running(emu) -> None:
    with _open(emu.url) as port:
        _ask(port, encode(All(1, (1, 2, 3, 0, 0))))
    emu.unplug(powered=True)
    n = emu.press("R", 4)
    with _open(emu.replug()) as port:
        assert emu.levels == (1, 2, 3, 0, 0)
        assert decode(port.readline()) == Btn(n, "R", 4, emu.boot_id)  # still pending: resent


def test_buttons_duplicates_and_lost_acks(emu) -> None:
    with _open(emu.url) as port:
        emu.duplicate_buttons(3)
        n = emu.press("H", 0)
        btn = encode(Btn(n, "H", 0, emu.boot_id))
        assert [port.readline() for _ in range(3)] == [btn] * 3
        emu.duplicate_buttons(1)
        emu.lose_acks(1)
        port.write(encode(Ack(n)))
        assert port.readline() == btn  # the ack was lost: resent
        port.write(encode(Ack(n)))
        time.sleep(0.3)
        assert emu.pending_events == ()
        assert emu.burst([("H", 1), ("R", 2)]) == [n + 1, n + 2]


def test_reset_in_place_sends_boot(emu) -> None:
    with _open(emu.url) as port:
        _ask(port, encode(All(1, (2, 2, 2, 2, 2))))
        before = emu.boot_id
        emu.reset()
        assert decode(port.readline()) == Boot(2, "t-1", boot_id=emu.boot_id)
        assert emu.levels == (0,) * 5 and emu.boot_id != before


def test_failsafe_over_the_pty(emu) -> None:
    with _open(emu.url) as port:
        _ask(port, encode(All(1, (1, 1, 1, 1, 1))))
        time.sleep(0.7)  # failsafe_s = 0.5 in this fixture
        assert emu.failsafe and emu.lights == (0,) * 5
        _ask(port, encode(Ping(2)))
        assert emu.lights == (1, 1, 1, 1, 1)


def test_overlong_garbage_gets_one_nak(emu) -> None:
    with _open(emu.url) as port:
        assert _ask(port, b"x" * 200 + b"\n") == encode(Nak("CRC"))
        assert decode(_ask(port, encode(Ping(4)))).seq == 4


# --- other transports ----------------------------------------------------------------------


def test_tcp_transport() -> None:
    with Emulator(transport="tcp") as emu:
        assert emu.url.startswith("socket://127.0.0.1:")
        with serial.serial_for_url(emu.url, timeout=0.5) as port:
            assert decode(_ask(port, encode(Ping(3)))).seq == 3  # (the BOOT hint may come first)
            emu.unplug()
            with pytest.raises(serial.SerialException):
                port.read(1)
        assert emu.replug() != ""


def test_any_fd_pair() -> None:
    host, board = socket.socketpair()
    with Emulator(port=FdPort(board.detach())) as emu:
        host.settimeout(1)
        buf = b""
        host.sendall(encode(Ping(5)))
        while b"PONG" not in buf:
            buf += host.recv(100)
        assert decode(buf.splitlines(keepends=True)[-1]).seq == 5
        with pytest.raises(EmulatorError, match="no URL"):
            _ = emu.url
    host.close()


def test_bad_fault_arguments_are_named() -> None:
    emu = Emulator()
    with pytest.raises(EmulatorError, match="'up'"):
        emu.corrupt("up", 1)  # type: ignore[arg-type]
    with pytest.raises(EmulatorError, match="copies=0"):
        emu.duplicate_buttons(0)
    with pytest.raises(EmulatorError, match="'usb'"):
        Emulator(transport="usb")  # type: ignore[arg-type]


# --- the command line ----------------------------------------------------------------------


def test_command_line_prints_its_pty_and_serves_until_killed() -> None:
    proc = subprocess.Popen(
        [sys.executable, "-m", "perturb_robot.hardware.emulator", "--fw-version", "cli-1"],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        url = proc.stdout.readline().strip()
        assert url.startswith("/dev/")
        with _open(url) as port:
            hello = encode(HelloFrame(1, 1))  # a version-1 host: no boot ids from here on
            assert decode(_ask(port, hello)) == HelloReply(1, 1, "cli-1", 5)
            proc.stdin.write("press R 3\n")
            proc.stdin.flush()
            assert proc.stdout.readline().strip() == "event 1"
            assert decode(port.readline()) == Btn(1, "R", 3)
            proc.stdin.close()  # stdin gone: it keeps serving
            assert decode(_ask(port, encode(Ping(2)))).seq == 2
        assert proc.poll() is None
    finally:
        proc.terminate()
        proc.wait(timeout=5)


@pytest.mark.parametrize(
    ("args", "names"),
    [
        (["--failsafe-s", "nan"], "'nan'"),
        (["--failsafe-s", "-1"], "'-1'"),
        (["--failsafe-s", "0"], "'0'"),
        (["--failsafe-s", "1e9"], "'1e9'"),
        (["--failsafe-s", "inf"], "'inf'"),
        (["--proto", "3"], "'3'"),
        (["--tcp", "70000"], "'70000'"),
        (["--fw-version", "has space"], "'has space'"),
        (["--bogus"], "unrecognized arguments: --bogus"),
    ],
)
def test_command_line_refuses_bad_arguments_in_one_line(args, names) -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "perturb_robot.hardware.emulator", *args],
        stdin=subprocess.DEVNULL,
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert proc.returncode == 2
    (line,) = proc.stderr.splitlines()
    assert names in line and ("expected" in line or "unrecognized" in line), line
    assert proc.stdout == ""
