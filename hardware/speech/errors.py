"""Exception types of the speech layer. Each message names the bad value and what would be valid."""

from __future__ import annotations

from perturb_robot.errors import PerturbRobotError


class SpeechError(PerturbRobotError):
    """Base class for every error the speech layer raises on purpose."""


class AudioFileError(SpeechError):
    """A WAV file is missing, unreadable or not audio this layer can use."""


class AudioDeviceError(SpeechError):
    """PortAudio or a sound device is missing, or a device cannot record or play."""


class RecognizerError(SpeechError):
    """A speech recognizer cannot be set up (for example a missing or broken vosk model)."""


class SynthesisError(SpeechError):
    """Offline text-to-speech failed: the program is missing or it returned an error."""


class RecognizerFallbackWarning(UserWarning):
    """The configured recognizer could not be used; the embedded default took its place."""
