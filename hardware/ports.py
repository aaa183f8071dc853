"""Finding the board's serial port by USB vendor and product id (the device path may change after
a replug; the ids do not)."""

from __future__ import annotations

import re

from serial.tools import list_ports

from perturb_robot.errors import HardwareError

_VID_PID = re.compile(r"([0-9A-Fa-f]{4}):([0-9A-Fa-f]{4})")


class VidPidError(HardwareError, ValueError):
    """A VID:PID that is not two four-digit hex numbers."""


def parse_vid_pid(text: str) -> tuple[int, int]:
    """``"2341:0043"`` (an Arduino Uno R3) → ``(0x2341, 0x0043)``."""
    match = _VID_PID.fullmatch(text.strip())
    if not match:
        raise VidPidError(f"VID:PID {text!r}: expected two 4-digit hex numbers, e.g. 2341:0043")
    return int(match[1], 16), int(match[2], 16)


def find_port(vid: int, pid: int) -> str | None:
    """The device path of the first serial port with this USB VID:PID, or None."""
    for port in sorted(list_ports.comports(), key=lambda p: p.device):
        if port.vid == vid and port.pid == pid:
            return port.device
    return None


def describe_ports() -> list[str]:
    """Every serial port present, as ``device (VID:PID description)``, for error messages."""
    out = []
    for port in sorted(list_ports.comports(), key=lambda p: p.device):
        ids = f"{port.vid:04X}:{port.pid:04X}" if port.vid is not None else "no USB ids"
        out.append(f"{port.device} ({ids} {port.description})")
    return out
