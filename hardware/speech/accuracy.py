"""The speech accuracy benchmark (issue 5 §8): every command of the language, synthesized offline
by espeak-ng and flite at two speeds, with NATO and with plain fire letters, recognized by one
recognizer kept for the whole run, parsed, and compared with the command that was said.

    python -m perturb_robot.hardware.speech.accuracy [--speeds 1.0 1.3] [--voices espeak-ng flite]
        [--letters nato plain] [--engine pocketsphinx|vosk] [--json PATH] [--check 0.95]

Per voice, speed and letter style it reports how many commands came out right, how many as
"say again" (safe: the robot asks) and how many as a *different* command (wrong), and the
decoding time per utterance (the recognizer's processing time; synthesis is not counted).
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from perturb_robot.errors import InvalidParameterError
from perturb_robot.hardware.speech import tts
from perturb_robot.hardware.speech.commands import LETTER_STYLES, Command, utterances
from perturb_robot.hardware.speech.errors import SpeechError
from perturb_robot.hardware.speech.recognizer import Recognizer, make_recognizer
from perturb_robot.parsing import OneLineParser

SPEEDS = (1.0, 1.3)
TARGET = 0.95  # share of commands right with NATO letters (issue 5 §8)


def run(
    voices: Sequence[str] = ("espeak-ng", "flite"),
    speeds: Sequence[float] = SPEEDS,
    letter_styles: Sequence[str] = LETTER_STYLES,
    *,
    variants: dict[str, str] | None = None,
    recognizer: Recognizer | None = None,
) -> dict:
    """Run the benchmark; returns ``{"config", "groups", "totals", "utterances"}``."""
    for letters in letter_styles:
        if letters not in LETTER_STYLES:
            raise InvalidParameterError(f"letters {letters!r}: expected one of {LETTER_STYLES}")
    variants = dict(tts.DEFAULT_VARIANT, **(variants or {}))
    for v in voices:
        tts.check_voice(v)
    for s in speeds:
        tts.check_speed(s)
    rec = recognizer if recognizer is not None else make_recognizer("pocketsphinx")
    records: list[dict] = []
    for voice in voices:
        for speed in speeds:
            for letters in letter_styles:
                for text, expected in utterances(letters):
                    audio = tts.synthesize(text, voice, speed, variants[voice])
                    h = rec.recognize(audio)
                    records.append(
                        _record(voice, variants[voice], speed, letters, text, expected, h)
                    )
    groups = [
        _summary(rs, voice=v, variant=variants[v], speed=s, letters=lt)
        for v in voices
        for s in speeds
        for lt in letter_styles
        if (rs := [r for r in records if (r["voice"], r["speed"], r["letters"]) == (v, s, lt)])
    ]
    totals = [
        _summary([r for r in records if r["letters"] == lt], letters=lt) for lt in letter_styles
    ]
    config = {
        "engine": rec.engine,
        "voices": list(voices),
        "variants": variants,
        "speeds": list(speeds),
        "letters": list(letter_styles),
        "commands_per_style": len(utterances()),
        "python": platform.python_version(),
        "machine": platform.machine(),
    }
    return {"config": config, "groups": groups, "totals": totals, "utterances": records}


def _record(voice, variant, speed, letters, text, expected: Command, h) -> dict:
    got = h.command
    outcome = "right" if got == expected else ("say_again" if got is None else "wrong")
    return {
        "voice": voice,
        "variant": variant,
        "speed": speed,
        "letters": letters,
        "said": text,
        "expected": expected.to_dict(),
        "heard": h.text,
        "command": h.result.to_dict(),
        "outcome": outcome,
        "seconds": round(h.seconds, 5),
        "audio_seconds": round(h.audio_seconds, 3),
    }


def _summary(records: list[dict], **key) -> dict:
    n = len(records)
    count = {o: sum(r["outcome"] == o for r in records) for o in ("right", "say_again", "wrong")}
    secs = np.array([r["seconds"] for r in records]) if records else np.zeros(1)
    audio = sum(r["audio_seconds"] for r in records) or 1.0
    return {
        **key,
        "n": n,
        **count,
        "accuracy": count["right"] / n if n else 0.0,
        "latency_ms_mean": round(1000 * float(secs.mean()), 1),
        "latency_ms_p95": round(1000 * float(np.percentile(secs, 95)), 1),
        "real_time_factor": round(float(secs.sum()) / audio, 4),
    }


def table(result: dict) -> str:
    """The groups and totals as a Markdown table."""
    head = (
        "| voice | speed | letters | n | right | say again | wrong | accuracy | "
        "latency ms (mean / p95) |"
    )
    lines = [head, "|---|---|---|---|---|---|---|---|---|"]

    def row(g: dict, voice: str, speed: str) -> str:
        return (
            f"| {voice} | {speed} | {g['letters']} | {g['n']} | {g['right']} | "
            f"{g['say_again']} | {g['wrong']} | {100 * g['accuracy']:.1f} % | "
            f"{g['latency_ms_mean']:.0f} / {g['latency_ms_p95']:.0f} |"
        )

    for g in result["groups"]:
        lines.append(row(g, f"{g['voice']} ({g['variant']})", f"{g['speed']:g}"))
    for g in result["totals"]:
        lines.append(row(g, "**all**", "all"))
    return "\n".join(lines)


def misses(result: dict) -> list[str]:
    """One line per utterance not heard right."""
    return [
        f"{r['voice']} {r['speed']:g} {r['letters']}: {r['said']!r} -> {r['heard']!r} "
        f"({r['outcome']})"
        for r in result["utterances"]
        if r["outcome"] != "right"
    ]


def build_parser() -> argparse.ArgumentParser:
    p = OneLineParser(prog="accuracy", description=__doc__.split("\n\n")[0])
    p.add_argument("--voices", nargs="+", choices=tts.VOICES, default=["espeak-ng", "flite"])
    p.add_argument("--speeds", nargs="+", type=float, default=list(SPEEDS))
    p.add_argument("--letters", nargs="+", choices=LETTER_STYLES, default=list(LETTER_STYLES))
    p.add_argument("--espeak-variant", default=tts.DEFAULT_VARIANT["espeak-ng"])
    p.add_argument("--flite-variant", default=tts.DEFAULT_VARIANT["flite"])
    p.add_argument("--engine", choices=("pocketsphinx", "vosk"), default="pocketsphinx")
    p.add_argument("--vosk-model", metavar="DIR", default=None)
    p.add_argument("--json", metavar="PATH", default=None, help="write the full result here")
    p.add_argument("--misses", action="store_true", help="list every utterance not heard right")
    p.add_argument(
        "--check",
        type=float,
        metavar="SHARE",
        default=None,
        help=f"exit 1 unless NATO accuracy >= SHARE (issue target {TARGET})",
    )
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        rec = make_recognizer(args.engine, args.vosk_model)
        result = run(
            args.voices,
            args.speeds,
            args.letters,
            recognizer=rec,
            variants={"espeak-ng": args.espeak_variant, "flite": args.flite_variant},
        )
    except (SpeechError, InvalidParameterError) as e:
        print(f"accuracy: {e}", file=sys.stderr)
        return 2
    print(table(result))
    if args.misses:
        print("\n".join(misses(result)))
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=1) + "\n")
    if args.check is not None:
        nato = [g for g in result["totals"] if g["letters"] == "nato"]
        if not nato or nato[0]["accuracy"] < args.check:
            got = f"{100 * nato[0]['accuracy']:.1f} %" if nato else "not measured"
            print(f"accuracy: NATO accuracy {got} < {100 * args.check:.1f} %", file=sys.stderr)
            return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
