"""``hear``: recognize WAV files and print each one's parsed command — for checking a microphone
set-up and for tests.

    python -m perturb_robot.hardware.speech.hear FILE.wav ...
        [--engine pocketsphinx|commandnet|vosk] [--vosk-model DIR] [--acoustic-model DIR|none]
        [--pad S]
        [--second-opinion moonshine|moonshine+net|none] [--json [PATH]]

Each file is one utterance. Its entry is ``{"file": ..., "text": ..., "command": {"kind":
"suggest|update|accept|reject", "human": "A-E|WAIT|null", "robot": "A-E|WAIT|null"},
"confidence": ...}``, with the say-again's reason (``"say_again"``) when the robot would say
"say again", and the second opinion's sentence (``"second_opinion"``) and the command network's
(``"third_opinion"``, with its ``"third_gap"``) where they were asked.
"""

from __future__ import annotations

import argparse
import json
import math
import numbers
import os
import sys
import warnings
from collections.abc import Sequence

import numpy as np

from perturb_robot.errors import InvalidParameterError, PerturbRobotError
from perturb_robot.hardware.speech.audio import SAMPLE_RATE, UTTERANCE_PAD_S, WavSource
from perturb_robot.hardware.speech.commands import SayAgain
from perturb_robot.hardware.speech.errors import RecognizerFallbackWarning, SpeechError
from perturb_robot.hardware.speech.recognizer import (
    ADAPTED_MODEL,
    ENGINES,
    SECOND_OPINION_HELP,
    SECOND_OPINIONS,
    Recognizer,
    acoustic_model_arg,
    make_recognizer,
    second_opinion_arg,
)
from perturb_robot.outputs import check_output, write_json
from perturb_robot.parsing import OneLineParser

# --pad's largest: the network learned with 0.1-0.5 s of silence around each utterance, and
# hears clean files padded with a second of it wrongly
MAX_PAD_S = 0.5


def hear_files(
    paths: Sequence[str | os.PathLike],
    engine: str = "pocketsphinx",
    vosk_model: str | os.PathLike | None = None,
    *,
    recognizer: Recognizer | None = None,
    sources: Sequence[WavSource] | None = None,
    pad_s: float = 0.0,
) -> list[dict]:
    """Each file's text and parsed command (None: say again), one recognizer for all files,
    reset before each file so that no file's result depends on the files before it. Raises
    :class:`~perturb_robot.hardware.speech.errors.AudioFileError` for a missing or unreadable
    file. ``sources``: the files already read by :func:`read_wavs`. ``pad_s``: seconds of
    silence put at each end of every file first, for files cut at the speech (a synthesizer's):
    the command network loses a word that reaches an end; not for recordings, where silence
    before their background spoils what the network hears (README)."""
    if (
        isinstance(pad_s, bool)
        or not isinstance(pad_s, numbers.Real)
        or not 0 <= pad_s <= MAX_PAD_S
    ):
        raise InvalidParameterError(f"pad_s={pad_s!r}: expected seconds from 0 to {MAX_PAD_S:g}")
    sources = read_wavs(paths) if sources is None else sources
    rec = recognizer if recognizer is not None else make_recognizer(engine, vosk_model)
    pad = np.zeros(round(pad_s * SAMPLE_RATE), np.int16)
    out = []
    for path, source in zip(paths, sources, strict=True):
        rec.reset()
        samples = np.concatenate([pad, source.samples, pad]) if len(pad) else source.samples
        h = rec.recognize(samples)
        entry = {"file": str(path), "text": h.text, "command": h.result.to_dict(),
                 "confidence": h.confidence}  # fmt: skip
        if h.second is not None:
            entry["second_opinion"] = h.second
        if h.third is not None:
            entry["third_opinion"] = h.third
            entry["third_gap"] = h.third_gap
        if isinstance(h.result, SayAgain):
            entry["say_again"] = h.result.reason  # why: a microphone check needs it
        out.append(entry)
    return out


def read_wavs(paths: Sequence[str | os.PathLike]) -> list[WavSource]:
    """Every file read and checked, before any recognizer is loaded or anything decoded."""
    if isinstance(paths, str | os.PathLike):
        raise InvalidParameterError(f"paths={paths!r}: expected a list of WAV file paths")
    return [WavSource(p) for p in paths]


def describe(entry: dict) -> str:
    """One line for a person: ``file: "text" -> suggest human=D robot=B`` or ``say again``."""
    cmd = entry["command"]
    if cmd is None:
        why = entry.get("say_again")
        verdict = f"say again ({why})" if why else "say again"
    else:
        verdict = cmd["kind"] + "".join(
            f" {who}={cmd[who]}" for who in ("human", "robot") if cmd[who] is not None
        )
    return f"{entry['file']}: {entry['text']!r} -> {verdict}"


def _acoustic_model(text: str):
    try:
        return acoustic_model_arg(text)
    except PerturbRobotError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def _pad(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not 0 <= value <= MAX_PAD_S:  # nan fails too
        raise argparse.ArgumentTypeError(f"{text!r}: expected seconds from 0 to {MAX_PAD_S:g}")
    return value


def build_parser() -> argparse.ArgumentParser:
    p = OneLineParser(prog="hear", description="Recognize spoken commands in WAV files (offline).")
    p.add_argument("files", nargs="+", metavar="FILE.wav", help="one utterance per file")
    p.add_argument(
        "--engine",
        choices=[e for e in ENGINES if e != "auto"],
        default=None,
        help="recognizer (default: vosk when a model is configured, else pocketsphinx; "
        "commandnet: the command network, measured best in noise, README)",
    )
    p.add_argument(
        "--vosk-model",
        metavar="DIR",
        default=None,
        help="vosk model directory (default: $VOSK_MODEL_PATH)",
    )
    p.add_argument(
        "--acoustic-model",
        type=_acoustic_model,
        default=ADAPTED_MODEL,
        metavar="DIR|none",
        help="pocketsphinx's acoustic model: its parameter files from DIR, or none for "
        "pocketsphinx's own (default: adapted to the benchmark's tuning voices)",
    )
    p.add_argument(
        "--pad",
        type=_pad,
        default=0.0,
        metavar="S",
        help=f"seconds of silence put at each end of every file (0 to {MAX_PAD_S:g}; default 0): "
        f"{UTTERANCE_PAD_S:g} for files cut at the speech, such as a synthesizer's, which the "
        "command network would lose a word of; never for recordings",
    )
    p.add_argument(
        "--second-opinion",
        choices=SECOND_OPINIONS,
        default=None,
        help=SECOND_OPINION_HELP,
    )
    p.add_argument(
        "--json",
        nargs="?",
        const="-",
        default=None,
        metavar="PATH",
        help="write the entries as JSON to PATH (or to standard output without PATH)",
    )
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.json not in (None, "-"):  # checked before any decoding: never one of the WAVs
        try:
            check_output(args.json, inputs=args.files, what="--json", kind="json")
        except PerturbRobotError as e:
            print(f"hear: {e}", file=sys.stderr)
            return 2
    engine = args.engine or "auto"
    try:
        second, net = second_opinion_arg(args.second_opinion, engine)
    except InvalidParameterError as e:
        print(f"hear: {e}", file=sys.stderr)
        return 2
    try:
        sources = read_wavs(args.files)  # a bad file costs no model loading
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", RecognizerFallbackWarning)
            recognizer = make_recognizer(
                engine,
                args.vosk_model,
                acoustic_model=args.acoustic_model,
                second_opinion=second,
                net_opinion=net,
            )
        for w in caught:
            print(f"hear: {w.message}", file=sys.stderr)
        entries = hear_files(args.files, recognizer=recognizer, sources=sources, pad_s=args.pad)
    except SpeechError as e:
        print(f"hear: {e}", file=sys.stderr)
        return 2
    if args.json is None:
        for entry in entries:
            print(describe(entry))
    elif args.json == "-":
        print(json.dumps(entries, indent=2))
    else:
        try:
            write_json(args.json, entries, indent=2)
        except PerturbRobotError as e:
            print(f"hear: {e}", file=sys.stderr)
            return 2
        for entry in entries:
            print(describe(entry))
    return 0


if __name__ == "__main__":
    sys.exit(main())
