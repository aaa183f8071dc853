"""The host link (perturb_robot.hardware.link.BoardLink) against a board over a pty: handshake,
lights, buttons, heartbeat, the reliability cases of issue 5 §8, and board resets (issue 8 §5:
protocol 2's boot id; a reset within 0.5 s of open, a lost BOOT hint, presses right after) — each
checks that nothing is lost, nothing doubled, and the lights are back in step with the last state
shown. A version-2 host against a version-1 board, and the other way round, at the end.

Board interface — how the same tests run against another board (the real firmware in simavr)
---------------------------------------------------------------------------------------------
``BOARDS`` maps a name to a factory ``factory(failsafe_s: float) -> (url, controller)`` that
starts a board (fail-safe after ``failsafe_s`` where the board lets it be set) and returns the
pyserial URL to open and a controller with:

    url -> str                      the URL to open now (a replug may change it)
    press(who, fire) -> None        one debounced press; who "H" (human) or "R" (robot), fire 0-4
    lights() -> tuple[int, ...]     lit LEDs per fire (0-3), as read from the LED outputs
    close() -> None                 stop the board
    failsafe_s: float               the board's actual fail-safe time
    slack: float                    multiplier for every timing bound (simavr lags under load)
    protocol: int                   the protocol version the board speaks (1: no boot id)
    faults: frozenset[str]          which optional faults it offers (tests needing others skip):
        "corrupt"    corrupt(direction "rx" host→board | "tx" board→host, nth: int) -> None
        "mute"       mute(), unmute()            the firmware hangs / resumes
        "unplug"     unplug(powered=False), replug() -> str (the new URL)
        "duplicate"  duplicate_buttons(copies: int) -> None
        "lose_acks"  lose_acks(count: int) -> None  the host's next BTN acks never arrive
        "reset"      reset(lose_hint=False)      a reset in place (watchdog, brown-out); with
                                                 lose_hint its BOOT hint never reaches the host
        "inject"     inject(data: bytes) -> None raw bytes to the host
        "burst"      burst([(who, fire), ...])   presses back to back

To add simavr, write a factory returning ``(url, controller)`` (``pytest.skip`` inside it when
simavr or the compiled firmware is missing) and add it to ``BOARDS``. The heartbeat test idles for
1.5 × ``failsafe_s`` (about 5 s with the firmware's fixed 3 s): mark that case slow there.
"""

from __future__ import annotations

import json
import os
import random
import statistics
import time
from collections.abc import Callable

import pytest
import serial

from perturb_robot.hardware import link as link_module
from perturb_robot.hardware.board_model import BoardModel
from perturb_robot.hardware.emulator import Emulator
from perturb_robot.hardware.lights import lights_of
from perturb_robot.hardware.link import (
    BoardLink,
    BoardStateError,
    ButtonPress,
    LevelsError,
    LinkDownError,
    LinkError,
    ProtocolMismatchError,
)
from perturb_robot.hardware.ports import VidPidError, parse_vid_pid
from perturb_robot.hardware.protocol import Ack, All, Hello, HelloReply, Ping

HANDSHAKE_S = 1.0  # the default 3 s waits out an Uno's reset; no board here needs that long
RECONNECT_S = 0.1
FIGURES: dict[str, object] = {}  # fault figures, written to $HW_FIGURES (JSON) if set


class EmulatorBoard:
    """The controller for :class:`perturb_robot.hardware.emulator.Emulator` (every fault)."""

    faults = frozenset(
        {"corrupt", "mute", "unplug", "duplicate", "lose_acks", "reset", "inject", "burst"}
    )
    slack = 1.0

    def __init__(self, failsafe_s: float = 3.0, **options: object) -> None:
        self.emulator = Emulator(failsafe_s=failsafe_s, **options).start()  # type: ignore[arg-type]
        self.failsafe_s = failsafe_s
        self.protocol = self.emulator.model.proto

    @property
    def url(self) -> str:
        return self.emulator.url

    def press(self, who: str, fire: int) -> None:
        assert self.emulator.press(who, fire) is not None, "the board dropped the press"

    def lights(self) -> tuple[int, ...]:
        return self.emulator.lights

    def close(self) -> None:
        self.emulator.stop()
        assert self.emulator.error is None, f"the emulator's thread failed: {self.emulator.error!r}"

    def __getattr__(self, name: str):  # the faults
        return getattr(self.emulator, name)


def _emulator(failsafe_s: float = 3.0) -> tuple[str, EmulatorBoard]:
    board = EmulatorBoard(failsafe_s=failsafe_s)
    return board.url, board


def _emulator_v1(failsafe_s: float = 3.0) -> tuple[str, EmulatorBoard]:
    """A version-1 board (no boot id) behind the version-2 host."""
    board = EmulatorBoard(failsafe_s=failsafe_s, proto=1)
    return board.url, board


def _simavr(failsafe_s: float = 3.0):
    from perturb_robot.hardware.simavr.board import missing_packages, simavr_table

    missing = missing_packages()
    if missing:
        pytest.skip(f"the real firmware under simavr needs Debian packages: {' '.join(missing)}")
    return simavr_table(failsafe_s)


BOARDS: dict[str, Callable[..., tuple[str, object]]] = {
    "emulator": _emulator,
    "emulator-v1": _emulator_v1,
    "simavr": _simavr,
}


# --- fixtures and helpers ------------------------------------------------------------------


@pytest.fixture(scope="module", autouse=True)
def _write_figures():
    yield
    if path := os.environ.get("HW_FIGURES"):
        with open(path, "w") as f:
            json.dump(FIGURES, f, indent=2, default=str)


@pytest.fixture(params=sorted(BOARDS))
def board_factory(request):
    started = []

    def start(failsafe_s: float = 3.0):
        url, controller = BOARDS[request.param](failsafe_s=failsafe_s)
        started.append(controller)
        return url, controller

    yield start
    for controller in started:
        controller.close()


@pytest.fixture
def board(board_factory):
    return board_factory()[1]


def _open_link(board, **options) -> BoardLink:
    options = {"handshake_s": HANDSHAKE_S * board.slack, "reconnect_s": RECONNECT_S} | options
    link = BoardLink(board.url, url_provider=lambda: board.url, **options)
    link.open()
    return link


@pytest.fixture
def link(board):
    link = _open_link(board)
    yield link
    link.close()


def needs(board, *faults: str) -> None:
    missing = set(faults) - board.faults
    if missing:
        pytest.skip(f"this board offers no {sorted(missing)}")


def needs_boot_id(board) -> None:
    if getattr(board, "protocol", 2) < 2:
        pytest.skip("a version-1 board has no boot id: its limits are in PROTOCOL.md")


#: How long a test waits for something the link does on its own (notice an unplug, retry, a
#: light change): generous, as the whole suite loads both cores — waiting ends once it holds.
EVENTUALLY = 10.0


def wait_for(predicate: Callable[[], bool], timeout: float = EVENTUALLY) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.005)
    return predicate()


def assert_lights(board, levels, timeout: float = 1.0) -> None:
    want = lights_of(levels)
    assert wait_for(lambda: board.lights() == want, timeout * board.slack), (
        f"lights {board.lights()} != {want} for {tuple(levels)}"
    )


def take(link: BoardLink, count: int, timeout: float = 2.0, quiet: float = 0.5):
    """``count`` presses, then proof that no more come for ``quiet`` s (past two resends)."""
    got: list[ButtonPress] = []
    deadline = time.monotonic() + timeout
    while len(got) < count and time.monotonic() < deadline:
        press = link.next_press(timeout=max(0.0, deadline - time.monotonic()))
        if press is not None:
            got.append(press)
    extra = link.next_press(timeout=quiet)
    assert extra is None, f"a press more than the {count} expected: {extra}"
    assert len(got) == count, f"{len(got)} presses of {count}: {got}"
    return [(p.who, p.fire) for p in got]


def _press_all(board) -> list[tuple[str, int]]:
    keys = [(who, fire) for who in "HR" for fire in range(5)]
    for who, fire in keys:
        board.press(who, fire)
    return keys


# --- the basics ----------------------------------------------------------------------------


def test_handshake(board, link) -> None:
    assert link.connected
    protocol = getattr(board, "protocol", 2)
    assert link.board.proto == protocol and link.board.nfires == 5 and link.board.fw_version
    assert link.protocol == protocol and link.boot_id == link.board.boot_id
    assert (link.boot_id is None) == (protocol == 1)
    assert link.stats.link_downs == 0


def test_show_many_patterns(board, link) -> None:
    rng = random.Random(5)
    patterns = [tuple(lv if i == f else 0 for i in range(5)) for f in range(5) for lv in range(5)]
    patterns += [(lv,) * 5 for lv in range(5)]
    patterns += [tuple(rng.randrange(5) for _ in range(5)) for _ in range(60)]
    for levels in patterns:
        assert link.show(levels) == levels
        assert_lights(board, levels)
    assert link.stats.crc_errors == 0
    # simavr lags under load: a reply may miss the 250 ms once and be retried (never lost)
    assert link.stats.retries == 0 or board.slack > 1


def test_set_fire_changes_one_fire(board, link) -> None:
    link.show((1, 2, 3, 0, 0))
    assert link.set_fire(4, 3) == (1, 2, 3, 0, 3)
    assert_lights(board, (1, 2, 3, 0, 3))
    assert link.wanted == (1, 2, 3, 0, 3)


def test_each_button_delivered_once(board, link) -> None:
    keys = _press_all(board)
    assert sorted(take(link, len(keys))) == sorted(keys)
    assert link.stats.presses == len(keys)


def test_ping_round_trips(board, link) -> None:
    rtts = [link.ping() for _ in range(100)]
    p95 = sorted(rtts)[94]
    FIGURES["ping_ms"] = {
        "n": len(rtts),
        "p50": 1000 * statistics.median(rtts),
        "p95": 1000 * p95,
        "max": 1000 * max(rtts),
    }
    assert p95 < 0.05 * board.slack


def test_heartbeat_keeps_the_lights_on_and_failsafe_turns_them_off(board_factory) -> None:
    _, board = board_factory(failsafe_s=0.6)
    link = _open_link(board)
    link.show((3, 2, 1, 0, 4))
    pings = len(link.stats.ping_rtt_s)
    time.sleep(max(1.5, 1.5 * board.failsafe_s))  # idle: only the heartbeat speaks
    assert board.lights() == lights_of((3, 2, 1, 0, 4))
    assert len(link.stats.ping_rtt_s) - pings >= 2
    link.close()  # the host is gone: the board falls dark
    assert_lights(board, (0,) * 5, timeout=board.failsafe_s + 0.5)


# --- reliability (issue 5 §8) --------------------------------------------------------------


@pytest.mark.parametrize("nth", [1, 3, 7, 13, 16, 17])  # seq, command, levels, CRC, "\n"
def test_corrupted_byte_host_to_board(board, link, nth) -> None:
    needs(board, "corrupt")
    link.show((1, 1, 1, 1, 1))
    retries = link.stats.retries
    board.corrupt("rx", nth)  # "N ALL 12340*XXXX\n" is 17 bytes: nth 17 hits the "\n"
    assert link.show((1, 2, 3, 4, 0)) == (1, 2, 3, 4, 0)
    assert_lights(board, (1, 2, 3, 4, 0))
    assert wait_for(lambda: link.stats.retries > retries)  # (or the heartbeat's PING)
    assert link.connected and link.stats.link_downs == 0
    FIGURES.setdefault("corrupt_rx_retries", []).append(link.stats.retries - retries)


@pytest.mark.parametrize("nth", [1, 5, 12, 17])
def test_corrupted_byte_board_to_host(board, link, nth) -> None:
    needs(board, "corrupt")
    link.show((0, 0, 0, 0, 0))
    before = link.stats.crc_errors + link.stats.bad_frames
    retries = link.stats.retries
    board.corrupt("tx", nth)  # the ACK ("N ACK 12340*XXXX\n"), or the heartbeat's PONG
    assert link.show((4, 3, 2, 1, 0)) == (4, 3, 2, 1, 0)
    assert_lights(board, (4, 3, 2, 1, 0))
    assert wait_for(lambda: link.stats.crc_errors + link.stats.bad_frames > before)
    assert wait_for(lambda: link.stats.retries > retries)
    assert link.stats.link_downs == 0


def test_corrupted_button_frame_is_resent_and_delivered_once(board, link) -> None:
    needs(board, "corrupt")
    board.corrupt("tx", 3)
    board.press("H", 2)
    assert take(link, 1) == [("H", 2)]
    board.corrupt("rx", 2)  # the host's ACK of the next event: the board resends
    board.press("R", 3)
    assert take(link, 1) == [("R", 3)]


def test_lost_acks_do_not_double_presses(board, link) -> None:
    needs(board, "lose_acks")
    board.lose_acks(3)
    board.press("H", 4)
    board.press("R", 0)
    assert sorted(take(link, 2, quiet=0.8)) == [("H", 4), ("R", 0)]
    assert link.stats.duplicates_dropped >= 3


def test_duplicate_button_frames_are_delivered_once(board, link) -> None:
    needs(board, "duplicate")
    board.duplicate_buttons(3)
    keys = _press_all(board)
    assert sorted(take(link, len(keys))) == sorted(keys)
    assert link.stats.duplicates_dropped >= 2 * len(keys)


def test_burst_of_presses_all_delivered_none_doubled(board, link) -> None:
    needs(board, "burst")
    keys = [("H" if i % 3 else "R", i % 5) for i in range(16)]  # the firmware keeps 16 pending
    board.burst(keys)
    assert take(link, len(keys)) == keys  # in order, too
    if "corrupt" in board.faults:
        board.corrupt("tx", 40)  # one frame mid-burst: resent later, so only the set is checked
    board.burst(keys)
    assert sorted(take(link, len(keys))) == sorted(keys)
    assert link.stats.presses == 2 * len(keys)


def test_unplug_and_replug_mid_step(board, link) -> None:
    needs(board, "unplug")
    link.show((1, 2, 3, 0, 0))
    board.press("H", 1)
    assert take(link, 1) == [("H", 1)]
    board.unplug()
    assert wait_for(lambda: not link.connected)
    with pytest.raises(LinkDownError):  # the MDP moves on while the cable is out
        link.show((2, 3, 0, 0, 1))
    board.replug()
    assert link.wait_connected(3 * board.slack)
    assert_lights(board, (2, 3, 0, 0, 1))  # the replay shows the latest state
    assert link.stats.reconnects == 1 and link.stats.board_resets == 1
    board.press("H", 1)  # event 1 again from the rebooted board: a new press, not a repeat
    board.press("R", 2)
    assert take(link, 2) == [("H", 1), ("R", 2)]
    assert link.show((0, 0, 0, 0, 3)) == (0, 0, 0, 0, 3)
    FIGURES["unplug"] = {
        "reconnects": link.stats.reconnects,
        "reconnect_failures": link.stats.reconnect_failures,
        "events": [e.kind for e in link.errors],
    }


@pytest.mark.parametrize("shown", [True, False])  # restart judged by SET probe / by millis
def test_replug_of_a_powered_board_keeps_its_pending_events(board, link, shown) -> None:
    needs(board, "unplug", "lose_acks")
    time.sleep(0.3)  # let the board's clock run past the pause that follows
    if shown:
        link.show((0, 4, 0, 0, 0))
    board.lose_acks(1000)  # the board keeps resending: it never hears the ack
    board.press("R", 1)
    assert take(link, 1, quiet=0.1) == [("R", 1)]
    board.unplug(powered=True)
    board.lose_acks(0)
    board.replug()
    assert link.wait_connected(3 * board.slack)
    assert link.next_press(timeout=0.6) is None  # its resend is recognised as a repeat
    assert link.stats.duplicates_dropped >= 1 and link.stats.board_resets == 0
    if shown:
        assert_lights(board, (0, 4, 0, 0, 0))


def test_hung_firmware(board, link) -> None:
    needs(board, "mute")
    link.show((2, 2, 2, 2, 2))
    board.mute()
    hung = time.monotonic()
    limit = link.heartbeat_s + link.tries * link.reply_timeout_s + 0.5
    assert wait_for(lambda: not link.connected, limit * board.slack)
    detected = time.monotonic() - hung
    with pytest.raises(LinkDownError) as info:
        link.show((3, 0, 3, 0, 3))
    assert "down" in str(info.value)
    time.sleep(0.5)
    board.unmute()
    unmuted = time.monotonic()
    assert link.wait_connected((HANDSHAKE_S + RECONNECT_S + 1) * board.slack)
    recovered = time.monotonic() - unmuted
    assert_lights(board, (3, 0, 3, 0, 3))
    board.press("H", 0)
    assert take(link, 1) == [("H", 0)]
    FIGURES["hung"] = {
        "detect_s": detected,
        "recover_after_unmute_s": recovered,
        "reconnect_failures": link.stats.reconnect_failures,
        "timeouts": link.stats.timeouts,
    }


def test_board_reset_in_place_is_repaired(board, link) -> None:
    needs(board, "reset")
    link.show((1, 3, 1, 3, 1))
    board.press("H", 3)
    assert take(link, 1) == [("H", 3)]
    board.reset()  # BOOT hint: the host shows its state again and forgets old event numbers
    assert_lights(board, (1, 3, 1, 3, 1))
    board.press("R", 3)  # event 1 again
    assert take(link, 1) == [("R", 3)]
    assert link.stats.resyncs == 1 and link.stats.board_resets == 1


def test_board_reset_with_lost_boot_hint_is_seen_by_the_heartbeat(board, link) -> None:
    needs(board, "reset", "corrupt")
    link.show((1, 3, 1, 3, 1))
    time.sleep(2 * link.heartbeat_s)  # the board's millis must outgrow one heartbeat period
    board.corrupt("tx", 2)
    board.reset()
    assert_lights(board, (1, 3, 1, 3, 1), timeout=link.heartbeat_s + 1)
    assert link.stats.board_resets == 1 and link.stats.crc_errors >= 1


# --- board resets and the boot id (issue 8 §5) ----------------------------------------------


def test_reset_within_half_a_second_of_open_loses_no_press(board_factory) -> None:
    """Millis cannot tell a restart this early; the boot id does, in the first BTN after it."""
    _, board = board_factory()
    needs(board, "reset")
    needs_boot_id(board)
    time.sleep(0.3)  # a board running a while, so that event numbers and millis are in use
    opened = time.monotonic()
    link = _open_link(board)
    try:
        link.show((2, 0, 2, 0, 2))
        board.press("H", 3)
        assert take(link, 1, quiet=0.05) == [("H", 3)]  # event 1
        first = link.boot_id
        board.reset(lose_hint=True)
        reset_after = time.monotonic() - opened
        board.press("R", 3)  # event 1 again, from the new boot, before any heartbeat
        board.press("H", 0)
        assert take(link, 2) == [("R", 3), ("H", 0)]
        assert link.boot_id != first and link.stats.duplicates_dropped == 0
        assert_lights(board, (2, 0, 2, 0, 2))  # shown again
        assert link.stats.board_resets == 1 and link.connected
        FIGURES.setdefault("reset_after_open_s", []).append(reset_after)
        assert reset_after < 0.5 or board.slack > 1  # simavr lags under load
    finally:
        link.close()


def test_reset_with_lost_boot_hint_and_presses_right_after(board, link) -> None:
    needs(board, "reset")
    needs_boot_id(board)
    link.show((1, 3, 1, 3, 1))
    keys = [("H", 0), ("R", 1), ("H", 2)]
    for key in keys:
        board.press(*key)
    assert take(link, 3, quiet=0.1) == keys  # events 1-3
    time.sleep(2 * link.heartbeat_s)
    board.reset(lose_hint=True)
    board.press("R", 4)  # events 1 and 2 again: new presses, not repeats
    board.press("H", 1)
    assert take(link, 2) == [("R", 4), ("H", 1)]
    assert_lights(board, (1, 3, 1, 3, 1))
    assert link.stats.board_resets == 1 and link.stats.duplicates_dropped == 0
    assert any(e.kind == "board-reset" and "boot id" in e.text for e in link.errors)


def test_set_right_after_a_reset_is_repaired_not_refused(board, link) -> None:
    needs(board, "reset")
    needs_boot_id(board)
    link.show((1, 2, 3, 0, 0))
    board.reset(lose_hint=True)
    assert link.set_fire(4, 3) == (1, 2, 3, 0, 3)  # no BoardStateError: the id told
    assert_lights(board, (1, 2, 3, 0, 3))
    assert link.stats.board_resets == 1 and link.connected


def test_resets_in_a_row_each_seen(board, link) -> None:
    needs(board, "reset")
    needs_boot_id(board)
    link.show((0, 0, 0, 0, 1))
    ids = {link.boot_id}
    for k in range(3):
        board.reset(lose_hint=True)
        board.press("H", k)
        assert take(link, 1, quiet=0.1) == [("H", k)]
        ids.add(link.boot_id)
    assert len(ids) == 4 and link.stats.board_resets == 3
    assert_lights(board, (0, 0, 0, 0, 1))


def test_garbage_from_the_board_is_dropped_and_counted(board, link) -> None:
    needs(board, "inject")
    board.inject(b"\x00\xff\x7f noise\n" + b"#" * 120 + b"\n1 ACK 12345*0000\n")
    assert link.show((0, 1, 0, 1, 0)) == (0, 1, 0, 1, 0)
    assert wait_for(lambda: link.stats.bad_frames >= 2 and link.stats.crc_errors >= 1)
    assert link.connected


# --- errors surface ------------------------------------------------------------------------


def test_a_reader_error_surfaces_on_the_next_call(board) -> None:
    needs(board, "unplug")
    link = _open_link(board, auto_reconnect=False)
    link.show((1, 0, 0, 0, 0))
    board.unplug()
    assert wait_for(lambda: not link.connected)
    for _ in range(2):  # and keeps surfacing while the link is down
        with pytest.raises(LinkDownError) as info:
            link.ping()
        # the port's I/O error: pyserial's SerialException from a read, or the OSError (EIO)
        # a write meets first on an unplugged pty — whichever notices the unplug
        assert isinstance(info.value.__cause__, serial.SerialException | OSError)
    assert [e.kind for e in link.errors] == ["link-down"]
    board.replug()
    link.reconnect()
    assert_lights(board, (1, 0, 0, 0, 0))
    link.close()


def test_a_failed_thread_surfaces_for_good(board, link, monkeypatch) -> None:
    needs(board, "inject")

    def broken(conn, line):
        raise ZeroDivisionError("a bug in the reader")

    monkeypatch.setattr(link, "_on_line", broken)
    board.inject(b"anything\n")
    assert wait_for(lambda: link.errors and link.errors[-1].kind == "fatal")
    with pytest.raises(LinkError, match="for good") as info:
        link.show((0,) * 5)
    assert isinstance(info.value.__cause__, ZeroDivisionError)
    with pytest.raises(LinkError):
        link.next_press(timeout=0)


# --- emulator-only cases -------------------------------------------------------------------


def test_protocol_mismatch_is_refused(monkeypatch) -> None:
    with Emulator(nfires=6, fw_version="six-1") as emu:
        link = BoardLink(emu.url, handshake_s=0.5)
        with pytest.raises(ProtocolMismatchError) as info:
            link.open()
        message = str(info.value)
        assert "6 fires" in message and "expected protocol 1..2 with 5 fires" in message
        assert "six-1" in message and "\n" not in message
        link.close()
    handle = BoardModel._handle

    def insists(self, frame, now):  # a board that will not speak the host's version
        replies = handle(self, frame, now)
        return [HelloReply(frame.seq, 7, "future-7", 5, 1)] if isinstance(frame, Hello) else replies

    monkeypatch.setattr(BoardModel, "_handle", insists)
    with Emulator() as emu:
        with pytest.raises(ProtocolMismatchError, match=r"protocol 7 .*expected protocol 1\.\.2"):
            BoardLink(emu.url, handshake_s=0.5).open()


def test_a_version_1_board_still_works_and_the_version_is_said(caplog) -> None:
    caplog.set_level("INFO", logger="perturb_robot.hardware.link")
    with Emulator(proto=1, fw_version="old-1") as emu:
        link = BoardLink(emu.url, url_provider=lambda: emu.url, handshake_s=0.5, reconnect_s=0.1)
        link.open()
        try:
            assert link.protocol == 1 and link.board.proto == 1 and link.boot_id is None
            assert "protocol 1 negotiated" in caplog.text
            assert link.show((1, 2, 3, 0, 0)) == (1, 2, 3, 0, 0)
            emu.press("H", 2)
            assert take(link, 1) == [("H", 2)]
            emu.reset()  # version 1: the BOOT hint tells
            assert wait_for(lambda: emu.lights == lights_of((1, 2, 3, 0, 0)))
            emu.press("R", 0)
            assert take(link, 1) == [("R", 0)]
            assert link.stats.board_resets == 1
        finally:
            link.close()


def test_a_pong_read_before_a_boot_hint_does_not_count_the_restart_twice(monkeypatch) -> None:
    """Version 1: the reader may read a PONG and then a BOOT hint before the pinging thread
    notes that PONG's millis; noted, the next PONG's millis would go back, a second restart."""
    with Emulator(proto=1, fw_version="old-1") as emu:
        link = BoardLink(emu.url, url_provider=lambda: emu.url, handshake_s=0.5, reconnect_s=0.1)
        link.open()
        try:
            time.sleep(1.5)  # the old boot's millis well above the new one's at its next PONG
            call, armed = link._call, [True]

            def pong_then_reset(factory, reply_type):
                reply = call(factory, reply_type)
                if factory is Ping and armed[0]:
                    armed[0] = False
                    emu.reset()
                    assert wait_for(lambda: link.stats.board_resets == 1)
                return reply

            monkeypatch.setattr(link, "_call", pong_then_reset)
            link.ping()
            assert not armed[0]
            for _ in range(3):
                link.ping()
            assert link.stats.board_resets == 1
            time.sleep(1.5)  # (its millis go back only from well above the new boot's)
            emu.reset(lose_hint=True)  # a restart with no hint is still told by its millis
            assert wait_for(lambda: link.stats.board_resets == 2)
            link.ping()
            assert link.stats.board_resets == 2
        finally:
            link.close()


def test_a_version_1_board_replaced_by_a_version_2_one_is_a_restart() -> None:
    """Reflashed (or swapped) while unplugged: its event numbers start again, its id is new."""
    old, new = Emulator(proto=1).start(), Emulator().start()
    current = [old]
    link = BoardLink(old.url, url_provider=lambda: current[0].url, handshake_s=0.5, reconnect_s=0.1)
    try:
        link.open()
        assert link.protocol == 1
        old.press("H", 1)
        assert take(link, 1) == [("H", 1)]  # event 1
        old.unplug()
        current[0] = new
        assert wait_for(lambda: link.connected and link.protocol == 2, 3.0)
        new.press("R", 2)  # event 1 of the new board: a new press
        assert take(link, 1) == [("R", 2)]
        assert link.stats.board_resets == 1 and link.stats.duplicates_dropped == 0
    finally:
        link.close()
        old.stop()
        new.stop()


def test_a_version_1_host_against_a_version_2_board() -> None:
    with Emulator() as emu:
        link = BoardLink(
            emu.url, url_provider=lambda: emu.url, proto=1, handshake_s=0.5, reconnect_s=0.1
        )
        link.open()
        try:
            assert link.protocol == 1 and link.boot_id is None
            link.show((0, 1, 0, 1, 0))
            emu.press("H", 4)
            assert take(link, 1) == [("H", 4)]
            emu.reset(lose_hint=True)  # the board speaks 2 again: its ids show the restart
            emu.press("R", 4)
            assert take(link, 1) == [("R", 4)]
            assert wait_for(lambda: emu.lights == lights_of((0, 1, 0, 1, 0)))
            assert link.stats.board_resets >= 1
        finally:
            link.close()


def test_board_state_mismatch_is_an_error(monkeypatch) -> None:
    with Emulator() as emu:
        handle = BoardModel._handle

        def stuck(self, frame, now):
            replies = handle(self, frame, now)
            return [Ack(frame.seq, (0,) * 5)] if isinstance(frame, All) else replies

        monkeypatch.setattr(BoardModel, "_handle", stuck)
        link = BoardLink(emu.url, handshake_s=0.5)
        link.open()
        with pytest.raises(BoardStateError, match=r"state mismatch: .* 00000, expected 11111"):
            link.show((1, 1, 1, 1, 1))
        link.close()


def test_socket_url() -> None:
    with Emulator(transport="tcp") as emu:
        link = BoardLink(emu.url, url_provider=lambda: emu.url, handshake_s=0.5, reconnect_s=0.1)
        link.open()
        assert link.show((3, 3, 0, 0, 0)) == (3, 3, 0, 0, 0)
        emu.press("R", 4)
        assert take(link, 1) == [("R", 4)]
        emu.unplug()
        new_url = emu.replug()
        assert link.wait_connected(3) and link.url == new_url
        assert emu.lights == (3, 3, 0, 0, 0)
        link.close()


def test_reconnect_finds_the_board_by_vid_pid(monkeypatch) -> None:
    with Emulator() as emu:
        uno = (0x2341, 0x0043)
        monkeypatch.setattr(link_module, "find_port", lambda *ids: emu.url if ids == uno else None)
        link = BoardLink(vid_pid=(0x2341, 0x0043), handshake_s=0.5, reconnect_s=0.1)
        link.open()
        link.show((0, 0, 2, 0, 0))
        emu.unplug()
        emu.replug()
        assert link.wait_connected(3) and link.url == emu.url
        assert emu.lights == (0, 0, 2, 0, 0)
        link.close()
    missing = BoardLink(vid_pid=(0x1234, 0xABCD))
    with pytest.raises(LinkDownError, match=r"1234:ABCD.*present"):
        missing.open()


def test_parse_vid_pid() -> None:
    assert parse_vid_pid("2341:0043") == (0x2341, 0x0043)
    with pytest.raises(VidPidError, match="'2341-43'"):
        parse_vid_pid("2341-43")


def test_bad_arguments_are_named() -> None:
    with pytest.raises(LinkError, match="url"):
        BoardLink()
    with pytest.raises(LinkError, match="heartbeat_s=2"):
        BoardLink("loop://", heartbeat_s=2)
    link = BoardLink("loop://")
    with pytest.raises(LevelsError, match=r"\(1, 2, 3\)"):
        link.show((1, 2, 3))
    with pytest.raises(LevelsError, match="5"):
        link.set_fire(5, 1)
    with pytest.raises(LinkDownError):  # loop:// echoes our own frames: no board answers
        BoardLink("loop://", handshake_s=0.3).open()


def test_stats_summary_for_the_closing_note(board, link) -> None:
    link.ping()
    summary = link.stats.summary()
    for key in ("retries", "crc_errors", "reconnects", "duplicates_dropped", "ping_p95_ms"):
        assert key in summary
