"""Speech out, offline: espeak-ng (default), flite, festival, SVOX Pico, RHVoice or MBROLA, as
16 kHz mono int16 audio.

espeak-ng, flite and festival are Debian programs (``apt-get install espeak-ng flite
festival``, festival's voices ``festvox-kdlpc16k festvox-us-slt-hts``), Pico is PyPI's
``ttspico`` (:mod:`~perturb_robot.hardware.speech.pico`), RHVoice is in Debian's non-free
component (``apt-get install rhvoice rhvoice-english``, optional), and so are MBROLA's diphone
voices, spoken through espeak-ng's text front end (``apt-get install mbrola mbrola-us1
mbrola-us2 mbrola-us3 mbrola-en1``, optional); each runs as a subprocess writing a WAV file.
``speed`` is relative to each voice's natural rate (1.0): espeak-ng (MBROLA too) gets ``-s
round(175·speed)`` words per minute (its audio 1.47 times shorter at 1.4 and 2.3 at 2.0;
MBROLA's 1.55 and 2.8), flite ``duration_stretch = 1/speed``, festival
``Duration_Stretch 1/speed`` (a voice named ``*_hts``: its HTS engine's rate ``-r speed``),
Pico and RHVoice the rate ``round(100·speed)`` %. ``variant`` is the program's own voice name
(espeak-ng ``-v``, e.g. "en-us+f2"; flite ``-voice``, e.g. "kal16"; festival's ``voice_NAME``,
e.g. "ked_diphone"; Pico's language, "en-US" or "en-GB"; RHVoice's voice, e.g. "bdl"; MBROLA's
espeak-ng voice, e.g. "mb-us1").
"""

from __future__ import annotations

import importlib.util
import re
import shutil
import subprocess
import sys
import tempfile
from collections.abc import Sequence
from functools import cache
from pathlib import Path
from typing import TextIO

import numpy as np

from perturb_robot.errors import InvalidParameterError
from perturb_robot.hardware.speech import pico
from perturb_robot.hardware.speech.audio import SAMPLE_RATE, WavSource, import_sounddevice
from perturb_robot.hardware.speech.commands import message_sentence
from perturb_robot.hardware.speech.errors import AudioDeviceError, AudioFileError, SynthesisError
from perturb_robot.team.protocol import Message

VOICES = ("espeak-ng", "flite", "festival", "pico", "rhvoice", "mbrola")
PROGRAMS = {
    "espeak-ng": "espeak-ng",
    "flite": "flite",
    "festival": "text2wave",
    "pico": "ttspico",
    "rhvoice": "RHVoice-test",
    "mbrola": "mbrola",  # run by espeak-ng
}
# the Debian packages behind each (festival's two English voices without MBROLA)
PACKAGES = {
    "espeak-ng": "espeak-ng",
    "flite": "flite",
    "festival": "festival festvox-kdlpc16k festvox-us-slt-hts",
}
# what installs each
INSTALL = {v: f"apt-get install {p}" for v, p in PACKAGES.items()} | {
    "pico": "pip install ttspico",
    "rhvoice": "apt-get install rhvoice rhvoice-english (Debian's non-free component)",
    "mbrola": "apt-get install espeak-ng mbrola mbrola-us1 mbrola-us2 mbrola-us3 mbrola-en1 "
    "(Debian's contrib and non-free components)",
}
# where RHVoice keeps its voices, each a folder with a voice.info naming its language
RHVOICE_VOICES = Path("/usr/share/RHVoice/voices")
# where MBROLA's diphone databases lie, each NAME as NAME/NAME
MBROLA_DATABASES = Path("/usr/share/mbrola")
# espeak-ng's own default "en" (British) is recognized far worse by pocketsphinx's US model, and
# so is plain "en-us"; the "+m3" variant is a US male voice it hears well (see accuracy.py)
DEFAULT_VARIANT = {
    "espeak-ng": "en-us+m3",
    "flite": "slt",
    "festival": "ked_diphone",
    "pico": "en-US",
    "rhvoice": "bdl",
    "mbrola": "mb-us1",
}
ESPEAK_WPM = 175
SPEED_RANGE = (0.5, 2.0)
TIMEOUT_S = 30.0
# one utterance (audio longer than audio.MAX_WAV_SECONDS is refused after its synthesis)
MAX_TEXT = 2000
# audio whose loudest sample is this or under (-54 dBFS) is silence, not speech
SILENT_PEAK = 64
# espeak-ng reads a lone capital A before another word as the article ("a#"); a comma after it
# makes it the letter, as a person would say it
_LONE_A = re.compile(r"\bA\b(?=\s+\w)")
# Pico reads a lone capital A anywhere as the article; "eh" is the letter's sound to it
_PICO_A = re.compile(r"\bA\b")


def _shown(text: str, width: int = 60) -> str:
    """``text`` as a message shows it: quoted, cut to about ``width`` characters."""
    return repr(text) if len(text) <= width else f"{text[: width - 3]!r}..."


def _encodable(text: str) -> bool:
    try:
        text.encode("utf-8")
    except UnicodeEncodeError:
        return False
    return True


def check_voice(voice: str) -> str:
    if voice not in VOICES:
        raise InvalidParameterError(f"voice {voice!r}: expected one of {VOICES}")
    return voice


def check_speed(speed: float) -> float:
    low, high = SPEED_RANGE
    if isinstance(speed, bool) or not isinstance(speed, int | float) or not low <= speed <= high:
        raise InvalidParameterError(f"speed={speed!r}: expected a number in {low}..{high}")
    return float(speed)


def available(voice: str = "espeak-ng") -> bool:
    """Whether the program behind ``voice`` is installed."""
    if check_voice(voice) == "pico":
        return importlib.util.find_spec(PROGRAMS[voice]) is not None
    if voice == "mbrola" and shutil.which(PROGRAMS["espeak-ng"]) is None:
        return False
    return shutil.which(PROGRAMS[voice]) is not None


@cache
def installed_variants(voice: str) -> tuple[str, ...] | None:
    """The voice names ``voice``'s program offers (flite ``-lv``, festival's ``voice.list``;
    pico's languages; RHVoice's English voices; MBROLA's English voices with their database
    here; None for espeak-ng, whose variants combine freely): flite speaks an unknown name with
    its default voice without a word, festival fails on it, RHVoice speaks it with its default
    voice, espeak-ng an MBROLA voice without its database not at all."""
    if check_voice(voice) == "pico":
        return pico.languages()
    if voice == "rhvoice":
        return _rhvoice_english()
    if voice == "mbrola":
        return _mbrola_english(espeak_listing("mb"))
    if voice == "flite":
        argv, stdin = ["flite", "-lv"], None
    elif voice == "festival":
        argv, stdin = ["festival", "--pipe"], "(print (voice.list))\n"
    else:
        return None
    try:
        done = subprocess.run(argv, input=stdin, capture_output=True, text=True, timeout=TIMEOUT_S)
    except (OSError, subprocess.TimeoutExpired) as e:
        raise SynthesisError(f"{argv[0]} could not list its voices: {e}") from e
    names = re.findall(r"[A-Za-z0-9_]+", done.stdout.replace("Voices available:", ""))
    return tuple(names)


def _rhvoice_english(folder: Path = RHVOICE_VOICES) -> tuple[str, ...]:
    """The voices under ``folder`` whose ``voice.info`` says ``language=English``."""
    names = []
    for info in sorted(folder.glob("*/voice.info")):
        try:
            lines = info.read_text(errors="replace").splitlines()
        except OSError:
            continue
        if "language=english" in (line.strip().lower() for line in lines):
            names.append(info.parent.name)
    return tuple(names)


@cache
def espeak_listing(kind: str) -> str:
    """espeak-ng's ``--voices=KIND`` listing ("en", "variant", "mb"), as it prints it."""
    try:
        done = subprocess.run(
            ["espeak-ng", f"--voices={kind}"],
            capture_output=True,
            text=True,
            timeout=TIMEOUT_S,
            check=True,
        )
    except (OSError, subprocess.SubprocessError) as e:
        raise SynthesisError(f"espeak-ng could not list its voices (--voices={kind}): {e}") from e
    return done.stdout


def listing_rows(listing: str) -> list[list[str]]:
    """An espeak-ng voice ``listing``'s rows, its header left out, each as its columns
    (priority, language, age/gender, voice name, file, other languages)."""
    return [fields for line in listing.splitlines()[1:] if len(fields := line.split()) >= 5]


def _mbrola_english(listing: str, folder: Path = MBROLA_DATABASES) -> tuple[str, ...]:
    """The English voices in espeak-ng's ``--voices=mb`` ``listing`` (their language "en" or
    "en-..."; a file ``mb/mb-NAME`` or ``mb/mb-NAME-en``) whose database ``folder/NAME/NAME``
    is installed, as ``-v`` names."""
    names = []
    for fields in listing_rows(listing):
        if not re.fullmatch(r"en(-.*)?", fields[1].lower()):
            continue
        found = re.fullmatch(r"mb/(mb-([a-z]+[0-9]+)(-en)?)", fields[4])
        if found and (folder / found[2] / found[2]).is_file():
            names.append(found[1])
    return tuple(sorted(names))


def _command(
    text: str, voice: str, variant: str, speed: float, out: Path
) -> tuple[list[str], str | None]:
    """The argv and the standard input that synthesize ``text`` into ``out``."""
    if voice in ("espeak-ng", "mbrola"):  # MBROLA: espeak-ng's front end, its diphones
        argv = [
            "espeak-ng",
            "-v",
            variant,
            "-s",
            str(round(ESPEAK_WPM * speed)),
            "-w",
            str(out),
            "--stdin",
        ]
        return argv, _LONE_A.sub("A,", text)
    if voice == "festival":  # a diphone voice stretches durations, an HTS voice its rate (-r)
        rate = (
            f'(set! hts_engine_params (append hts_engine_params (list (list "-r" {speed:.4f}))))'
            if variant.endswith("_hts")
            else f"(Parameter.set 'Duration_Stretch {1.0 / speed:.4f})"
        )
        return ["text2wave", "-eval", f"(begin (voice_{variant}) {rate})", "-o", str(out)], text
    if voice == "pico":
        argv = [sys.executable, "-m", pico.__name__, variant, str(round(100 * speed)), str(out)]
        return argv, _PICO_A.sub("eh", text)
    if voice == "rhvoice":  # plain text on stdin (SSML only with -s)
        return ["RHVoice-test", "-p", variant, "-r", str(round(100 * speed)), "-o", str(out)], text
    argv = [
        "flite",
        "-voice",
        variant,
        "--setf",
        f"duration_stretch={1.0 / speed:.4f}",
        "-t",
        text,
        "-o",
        str(out),
    ]
    return argv, None


def _check_text(text: object, voice: str) -> None:
    """Refuse text no voice should be given (one line naming it), before any program runs."""
    if not isinstance(text, str) or not text.strip():
        shown = _shown(text) if isinstance(text, str) else repr(text)
        raise InvalidParameterError(f"text={shown}: expected a non-empty string to speak")
    if len(text) > MAX_TEXT:
        raise InvalidParameterError(
            f"text of {len(text)} characters ({_shown(text)}): expected at most {MAX_TEXT}, "
            "one utterance"
        )
    if "\x00" in text or not _encodable(text):
        raise InvalidParameterError(
            f"text={_shown(text)}: expected text without NUL or lone surrogates"
        )
    if not any(ch.isalnum() for ch in text):  # pico says near-silence, RHVoice nothing
        raise InvalidParameterError(f"text={_shown(text)}: expected words to speak, not only marks")
    if voice == "pico" and re.search(r"[<>]", text):
        raise InvalidParameterError(
            f"text={_shown(text)}: pico reads < and > as markup; leave them out"
        )


def synthesize(
    text: str, voice: str = "espeak-ng", speed: float = 1.0, variant: str | None = None
) -> np.ndarray:
    """``text`` spoken by ``voice`` at relative ``speed``: 16 kHz mono int16 samples. The text
    must hold a letter or a digit ("&" or "%" alone is refused) and at most :data:`MAX_TEXT`
    characters."""
    check_voice(voice)
    speed = check_speed(speed)
    variant = DEFAULT_VARIANT[voice] if variant is None else variant
    if not isinstance(variant, str) or not re.fullmatch(r"[A-Za-z0-9_+\-.]+", variant):
        raise InvalidParameterError(
            f"variant={variant!r}: expected a {voice} voice name such as {DEFAULT_VARIANT[voice]!r}"
        )
    _check_text(text, voice)
    program = PROGRAMS[voice]
    if not available(voice):
        raise SynthesisError(f"{program} is not installed: {INSTALL[voice]}")
    offered = installed_variants(voice)
    if offered is not None and variant not in offered:
        raise InvalidParameterError(
            f"variant={variant!r}: {voice} has no such voice here; expected one of "
            f"{', '.join(offered) or 'none'} ({INSTALL[voice]})"
        )
    with tempfile.TemporaryDirectory(prefix="tts-") as tmp:
        out = Path(tmp) / "speech.wav"
        argv, stdin = _command(text, voice, variant, speed, out)
        try:
            done = subprocess.run(
                argv, input=stdin, capture_output=True, text=True, timeout=TIMEOUT_S, check=False
            )
        except subprocess.TimeoutExpired as e:
            raise SynthesisError(f"{program} took over {TIMEOUT_S} s on {_shown(text)}") from e
        if done.returncode == 0 and not out.is_file():  # RHVoice, on text it cannot read
            raise SynthesisError(
                f"{program} made no audio of {_shown(text)} and no error: nothing in it it could "
                "say, as it seems"
            )
        if done.returncode != 0 or not out.is_file():
            raise SynthesisError(
                f"{program} failed on {_shown(text)} (exit {done.returncode}): "
                f"{done.stderr.strip()}"
            )
        try:
            samples = WavSource(out).samples
        except AudioFileError as e:  # e.g. digits read one by one at a slow speed: too long
            raise SynthesisError(
                f"{program} on {_shown(text)}: {e}".replace(repr(str(out)), "its audio")
            ) from e
    if not len(samples) or int(np.abs(samples.astype(np.int32)).max()) <= SILENT_PEAK:
        raise SynthesisError(  # e.g. espeak-ng on a digit of another script
            f"{program} made only silence of {_shown(text)}: nothing in it it could say"
        )
    return samples


def play(samples: np.ndarray, device: int | str | None = None) -> None:
    """Play 16 kHz mono audio on the sound device (blocking)."""
    sd = import_sounddevice()
    try:
        sd.play(samples, SAMPLE_RATE, device=device, blocking=True)
    except (sd.PortAudioError, ValueError) as e:
        raise AudioDeviceError(f"cannot play audio on device {device!r}: {e}") from e


def speak(
    text: str, voice: str = "espeak-ng", speed: float = 1.0, device: int | str | None = None
) -> np.ndarray:
    """Synthesize ``text`` and play it; returns the samples played."""
    samples = synthesize(text, voice, speed)
    play(samples, device)
    return samples


class Speaker:
    """The robot's voice: shows each sentence as text on ``out`` and, with ``play``, speaks it."""

    def __init__(
        self,
        voice: str = "espeak-ng",
        speed: float = 1.0,
        *,
        play: bool = True,
        device: int | str | None = None,
        out: TextIO | None = None,
        prefix: str = "robot: ",
    ):
        self.voice, self.speed = check_voice(voice), check_speed(speed)
        self.play, self.device, self.prefix = play, device, prefix
        self.out = out if out is not None else sys.stdout
        self.spoken: list[str] = []

    def say(self, text: str) -> np.ndarray | None:
        """Show and speak ``text``; returns the audio (None when not playing)."""
        self.out.write(f"{self.prefix}{text}\n")
        self.out.flush()
        self.spoken.append(text)
        if not self.play:
            return None
        return speak(text, self.voice, self.speed, self.device)

    def say_message(self, message: Message, action_names: Sequence[str]) -> np.ndarray | None:
        """Speak a team-protocol message with NATO fire letters."""
        return self.say(message_sentence(message, action_names))
