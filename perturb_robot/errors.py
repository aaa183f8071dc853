"""Exception types: one root, :class:`PerturbRobotError`, and a few families under it. Each error
names the bad value and what would be valid; the command line maps every one of them to one line
on stderr and exit status 2.

- :class:`InvalidParameterError`, :class:`InvalidStateError` — bad input to the engine;
- :class:`LibraryFileError`, :class:`LogFileError` — data files (Q libraries, participant logs);
- :class:`EmbodimentError` — the MuJoCo table (scene, reach, presses);
- :class:`HardwareError` — the board, its link, its firmware build and the emulator;
- :class:`ProtocolError` — a malformed frame or an argument the board protocol cannot carry;
- ``SpeechError`` (in :mod:`perturb_robot.hardware.speech.errors`) — audio, recognizer, TTS.
"""


class PerturbRobotError(Exception):
    """Root of every error this project raises on purpose."""


class InvalidParameterError(PerturbRobotError, ValueError):
    """A parameter is out of range or of the wrong kind."""


class InvalidStateError(PerturbRobotError, ValueError):
    """A state or joint action is not part of the MDP."""


class LibraryFileError(PerturbRobotError):
    """A Q-value library file is missing, truncated, corrupt or does not match."""


class LogFileError(PerturbRobotError):
    """A participant log file or record is missing, malformed, interrupted or would be clobbered."""


class EmbodimentError(PerturbRobotError, RuntimeError):
    """The embodied table cannot do what was asked (scene, reach, a press)."""


class HardwareError(PerturbRobotError, RuntimeError):
    """The board, its serial link, the firmware build or the emulator failed."""


class ProtocolError(PerturbRobotError, ValueError):
    """A frame or argument that the board protocol cannot carry."""


def check_range(name: str, value, low, high) -> None:
    """Raise :class:`InvalidParameterError` unless ``low <= value <= high``."""
    try:
        ok = low <= value <= high
    except TypeError:
        ok = False
    if not ok:
        raise InvalidParameterError(f"{name}={value!r} is out of range: expected {low}..{high}")


def check_positive_int(name: str, value, *, allow_zero: bool = False) -> int:
    """Return ``value`` as an int, or raise if it is not a (non-negative) positive integer."""
    try:
        ok = not isinstance(value, bool) and int(value) == value
    except (TypeError, ValueError, OverflowError):
        ok = False
    if not ok:
        raise InvalidParameterError(f"{name}={value!r} must be an integer")
    value = int(value)
    if value < 0 or (value == 0 and not allow_zero):
        bound = ">= 0" if allow_zero else ">= 1"
        raise InvalidParameterError(f"{name}={value!r} must be {bound}")
    return value
