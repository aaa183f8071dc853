"""The real fire-table firmware in the loop: build it, run it under simavr, press its buttons.

``build_firmware()`` compiles the Arduino sketch (``hardware/firmware``) and the simavr harness
(``hardware/simavr/harness.c``) with ``make``; ``SimavrBoard`` runs the harness as a subprocess,
whose UART0 is a pty that any pyserial client opens by path, and drives it over the harness's
stdin/stdout command channel (buttons in, 74HC595 LED states out).

    url, board = start_board()        # builds if needed
    link = serial.serial_for_url(url, baudrate=115200)
    board.press("H", 2); board.release("H", 2)
    board.leds()                      # 15 booleans, LED i belongs to fire i // 3
    board.close()

``simavr_table(failsafe_s)`` is the same board behind the host tests' controller interface
(``FirmwareTable``: one debounced ``press``, ``lights()``, the byte faults of the harness).

The simulation is throttled to real time; on a loaded machine it runs slower than real time
(``sim_time()`` says how far it has got), so host timeouts against it need slack.
"""

from __future__ import annotations

import fcntl
import os
import queue
import shutil
import subprocess
import tempfile
import threading
import time
from pathlib import Path

from perturb_robot.errors import HardwareError
from perturb_robot.vocabulary import LIGHTS_PER_FIRE, N_FIRES

HARDWARE_DIR = Path(__file__).resolve().parents[1]
FIRMWARE_DIR = HARDWARE_DIR / "firmware"
SIMAVR_DIR = HARDWARE_DIR / "simavr"
ELF_PATH = FIRMWARE_DIR / "build" / "fire_table.elf"
HEX_PATH = FIRMWARE_DIR / "build" / "fire_table.hex"
HARNESS_PATH = SIMAVR_DIR / "build" / "harness"

BAUD = 115200
NFIRES = N_FIRES
NLEDS = NFIRES * LIGHTS_PER_FIRE
APT_PACKAGES = "gcc-avr avr-libc arduino-core-avr simavr libsimavr-dev libelf-dev"
BOOT_SETTLE_S = 0.05  # simulated seconds: setup() and the BOOT line are done by then
ARDUINO_CORE = Path("/usr/share/arduino/hardware/arduino/avr/cores/arduino/Arduino.h")


class BuildError(HardwareError):
    """The firmware or the harness could not be built (message names the missing package)."""


class HarnessError(HardwareError):
    """The harness process failed, died or did not answer."""


def missing_packages() -> list[str]:
    """The Debian packages (of ``APT_PACKAGES``, plus make and a C compiler) that are absent."""
    checks = [
        ("make", shutil.which("make") is not None),
        ("gcc", shutil.which("cc") is not None or shutil.which("gcc") is not None),
        ("gcc-avr", shutil.which("avr-gcc") is not None and shutil.which("avr-g++") is not None),
        ("avr-libc", Path("/usr/lib/avr/include/util/crc16.h").is_file()),
        ("arduino-core-avr", ARDUINO_CORE.is_file()),
        ("libsimavr-dev", Path("/usr/include/simavr/parts/uart_pty.h").is_file()),
        ("libelf-dev", Path("/usr/include/libelf.h").is_file()),
    ]
    return [name for name, ok in checks if not ok]


def _make(directory: Path) -> None:
    proc = subprocess.run(
        ["make", "-C", str(directory)], capture_output=True, text=True, check=False
    )
    if proc.returncode != 0:
        raise BuildError(f"make -C {directory} failed:\n{proc.stdout[-2000:]}{proc.stderr[-4000:]}")


def build_firmware() -> tuple[Path, Path]:
    """Build the firmware ELF/HEX and the simavr harness (incrementally); return (elf, harness).

    Raises BuildError naming the Debian packages to install when the tools are absent. Safe to
    call from several processes at once (a file lock serialises the builds).
    """
    missing = missing_packages()
    if missing:
        raise BuildError(
            "cannot build the firmware: missing Debian package(s) "
            + " ".join(missing)
            + f" (apt-get install -y {APT_PACKAGES})"
        )
    lock_path = Path(tempfile.gettempdir()) / "perturb_robot_firmware_build.lock"
    with open(lock_path, "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            _make(FIRMWARE_DIR)
            _make(SIMAVR_DIR)
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)
    return ELF_PATH, HARNESS_PATH


def _check_button(side: str, fire: int) -> None:
    if side not in ("H", "R"):
        raise ValueError(f"side must be 'H' or 'R', not {side!r}")
    if not isinstance(fire, int) or not 0 <= fire < NFIRES:
        raise ValueError(f"fire must be 0-{NFIRES - 1}, not {fire!r}")


class SimavrBoard:
    """The compiled firmware running in the simavr harness.

    ``url`` is the pty of the board's UART (open it with pyserial at any baud rate; the pty
    ignores it). Commands wait for the harness's reply, so a ``press`` has been applied to the
    simulated pin when it returns.
    """

    def __init__(
        self,
        elf: str | os.PathLike[str] | None = None,
        harness: str | os.PathLike[str] | None = None,
        *,
        throttle: bool = True,
        timeout: float = 10.0,
    ) -> None:
        self.elf = Path(elf) if elf is not None else ELF_PATH
        self.harness = Path(harness) if harness is not None else HARNESS_PATH
        for path in (self.elf, self.harness):
            if not path.is_file():
                raise HarnessError(f"{path} not found: run build_firmware() first")
        self.timeout = timeout
        self._lock = threading.Lock()
        self._lines: queue.Queue[str | None] = queue.Queue()
        self._stderr = tempfile.TemporaryFile(mode="w+")
        argv = [str(self.harness), *([] if throttle else ["--no-throttle"]), str(self.elf)]
        self._proc = subprocess.Popen(
            argv,
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=self._stderr,
            text=True,
            bufsize=1,
        )
        self._reader = threading.Thread(target=self._read_stdout, daemon=True)
        self._reader.start()
        first = self._next_line()
        if not first.startswith("PTY "):
            self.close()
            raise HarnessError(f"harness did not report its pty: {first!r}")
        self.url = first.split(" ", 1)[1].strip()
        # Let the firmware finish its BOOT line first: a host that opens the pty (pyserial
        # flushes its input on open) in the middle of that line would read a fragment.
        self._settle(0.0)

    # -- plumbing -----------------------------------------------------------------------------

    def _read_stdout(self) -> None:
        assert self._proc.stdout is not None
        for line in self._proc.stdout:
            self._lines.put(line.rstrip("\n"))
        self._lines.put(None)

    def _stderr_tail(self) -> str:
        try:
            self._stderr.seek(0)
            return self._stderr.read()[-2000:]
        except (OSError, ValueError):
            return ""

    def _next_line(self) -> str:
        try:
            line = self._lines.get(timeout=self.timeout)
        except queue.Empty:
            raise HarnessError(f"harness silent for {self.timeout} s") from None
        if line is None:
            self._lines.put(None)
            raise HarnessError(f"harness exited ({self._proc.poll()}): {self._stderr_tail()}")
        return line

    def command(self, line: str) -> str:
        """Send one harness command (see harness.c) and return its reply line."""
        with self._lock:
            if self._proc.poll() is not None or self._proc.stdin is None:
                raise HarnessError(f"harness not running: {self._stderr_tail()}")
            try:
                self._proc.stdin.write(line + "\n")
                self._proc.stdin.flush()
            except (BrokenPipeError, OSError) as exc:
                raise HarnessError(f"harness gone: {self._stderr_tail()}") from exc
            reply = self._next_line()
        if reply.startswith("ERR"):
            raise HarnessError(f"{line!r}: {reply}")
        return reply

    # -- the table ---------------------------------------------------------------------------

    def press(self, side: str, fire: int, ms: float | None = None) -> None:
        """Hold button (side, fire) down; with ``ms``, release it after that much simulated time."""
        _check_button(side, fire)
        self.command(f"press {side} {fire}" + (f" {ms:g}" if ms is not None else ""))

    def release(self, side: str, fire: int) -> None:
        _check_button(side, fire)
        self.command(f"release {side} {fire}")

    def tap(self, side: str, fire: int, ms: float = 50.0) -> None:
        """One press of ``ms`` simulated milliseconds (longer than the 20 ms debounce), queued in
        the harness: taps start in call order at least 5 ms apart, and a button is up at least
        30 ms between two of its taps, so every tap is one debounced press, in order."""
        _check_button(side, fire)
        self.command(f"tap {side} {fire} {ms:g}")

    def leds(self) -> list[bool]:
        """The 15 LEDs as latched in the 74HC595s; LED i is light i % 3 of fire i // 3."""
        bits = self.command("leds?").split()[1]
        return [b == "1" for b in bits]

    def lights(self) -> list[int]:
        """Lit LEDs per fire (0-3)."""
        leds = self.leds()
        return [sum(leds[f * LIGHTS_PER_FIRE : (f + 1) * LIGHTS_PER_FIRE]) for f in range(NFIRES)]

    def sim_time(self) -> float:
        """Simulated seconds since the harness started."""
        return int(self.command("time?").split()[1]) / 1e6

    def latch_count(self) -> int:
        """How many times the firmware has latched the 595s."""
        return int(self.command("time?").split()[2])

    def set_millis(self, value: int) -> None:
        """Overwrite the firmware's millis() counter (to test the 32-bit wrap)."""
        self.command(f"millis {int(value) & 0xFFFFFFFF}")

    def reset(self, *, lose_hint: bool = False) -> None:
        """Reset the MCU (a watchdog or brown-out reset; there is no bootloader delay; the EEPROM
        keeps the boot counter). Returns once the firmware has booted again: LEDs cleared,
        ``0 BOOT`` sent — or, with ``lose_hint``, swallowed on its way to the host."""
        start = self.sim_time()
        self.command("reset quiet" if lose_hint else "reset")
        self._settle(start)

    def _settle(self, start: float) -> None:
        deadline = time.monotonic() + self.timeout
        while self.sim_time() < start + BOOT_SETTLE_S:
            if time.monotonic() > deadline:
                raise HarnessError(f"simulation stalled: {self._stderr_tail()}")
            time.sleep(0.005)

    # -- faults (see harness.c) ---------------------------------------------------------------

    def corrupt(self, direction: str, nth: int = 1, mask: int = 0x01) -> None:
        """XOR ``mask`` into the ``nth`` byte (1 = the next) passing ``direction``: "rx" host →
        board, "tx" board → host."""
        if direction not in ("rx", "tx") or nth < 1 or not 1 <= mask <= 0xFF:
            raise ValueError(f"corrupt({direction!r}, {nth}, {mask}): 'rx'|'tx', nth >= 1, 1..255")
        self.command(f"corrupt {direction} {nth} {mask}")

    def mute(self) -> None:
        """Hang the firmware: the simulation stops, bytes from the host are discarded, the LEDs
        stay as they are."""
        self.command("mute")

    def unmute(self) -> None:
        self.command("unmute")

    def lose_acks(self, count: int = 1) -> None:
        """The next ``count`` ``<n> ACK`` lines from the host never reach the firmware."""
        self.command(f"lose_acks {int(count)}")

    def duplicate_buttons(self, copies: int = 2) -> None:
        """Every BTN line goes to the host ``copies`` times in a row (1: normal)."""
        self.command(f"duplicate {int(copies)}")

    def inject(self, data: bytes) -> None:
        """Raw bytes to the host, at the next line boundary of the firmware's output."""
        for i in range(0, len(data), 1024):
            self.command(f"inject {data[i : i + 1024].hex()}")

    @property
    def running(self) -> bool:
        return self._proc.poll() is None

    def close(self) -> None:
        """Stop the harness (idempotent)."""
        if self._proc.poll() is None:
            try:
                assert self._proc.stdin is not None
                self._proc.stdin.write("quit\n")
                self._proc.stdin.close()
            except (BrokenPipeError, OSError, ValueError):
                pass
            try:
                self._proc.wait(timeout=3)
            except subprocess.TimeoutExpired:
                self._proc.kill()
                self._proc.wait()
        elif self._proc.stdin is not None and not self._proc.stdin.closed:
            try:
                self._proc.stdin.close()
            except (BrokenPipeError, OSError):
                pass
        self._reader.join(timeout=1)
        self._stderr.close()

    stop = close

    def __enter__(self) -> SimavrBoard:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def start_board(*, build: bool = True, throttle: bool = True) -> tuple[str, SimavrBoard]:
    """(pyserial URL of the board's UART, the SimavrBoard). With ``build`` the firmware and the
    harness are (re)built first."""
    if build:
        elf, harness = build_firmware()
    else:
        elf, harness = ELF_PATH, HARNESS_PATH
    board = SimavrBoard(elf, harness, throttle=throttle)
    return board.url, board


class FirmwareTable:
    """The controller the host tests expect (tests/test_hw_link.py's board interface), for the
    compiled firmware in simavr: ``press`` is one debounced press, ``lights()`` a tuple."""

    FAILSAFE_S = 3.0  # compiled into the firmware (config.h FT_FAILSAFE_MS)
    faults = frozenset(
        {"corrupt", "mute", "duplicate", "lose_acks", "reset", "inject", "burst"}
    )  # no "unplug": the harness keeps one pty for its life
    slack = 4.0  # simavr is throttled to real time, and falls behind it on a loaded machine

    def __init__(self, board: SimavrBoard) -> None:
        self.board = board
        self.failsafe_s = self.FAILSAFE_S

    @property
    def url(self) -> str:
        return self.board.url

    def press(self, who: str, fire: int) -> None:
        self.board.tap(who, fire)

    def burst(self, presses) -> list[None]:
        """Presses back to back, 5 ms apart in simulated time, in order."""
        presses = list(presses)
        for who, fire in presses:
            self.board.tap(who, fire, ms=30)
        return [None] * len(presses)

    def lights(self) -> tuple[int, ...]:
        return tuple(self.board.lights())

    def leds(self) -> tuple[bool, ...]:
        return tuple(self.board.leds())

    def reset(self, *, lose_hint: bool = False) -> None:
        self.board.reset(lose_hint=lose_hint)

    def corrupt(self, direction: str, nth: int = 1, mask: int = 0x01) -> None:
        self.board.corrupt(direction, nth, mask)

    def mute(self) -> None:
        self.board.mute()

    def unmute(self) -> None:
        self.board.unmute()

    def lose_acks(self, count: int = 1) -> None:
        self.board.lose_acks(count)

    def duplicate_buttons(self, copies: int = 2) -> None:
        self.board.duplicate_buttons(copies)

    def inject(self, data: bytes) -> None:
        self.board.inject(data)

    def close(self) -> None:
        self.board.close()


def simavr_table(failsafe_s: float = FirmwareTable.FAILSAFE_S) -> tuple[str, FirmwareTable]:
    """Factory ``factory(failsafe_s) -> (url, controller)`` for the host tests' ``BOARDS``.

    The firmware's fail-safe is fixed at 3 s: ``failsafe_s`` is accepted and ignored, and the
    controller's ``failsafe_s`` says the real value. Builds first (incrementally); raises
    BuildError when the Debian packages are missing (``missing_packages()`` tells beforehand).
    """
    del failsafe_s
    elf, harness = build_firmware()
    table = FirmwareTable(SimavrBoard(elf, harness))
    return table.url, table
