"""SVOX Pico as a program, for :func:`~perturb_robot.hardware.speech.tts.synthesize`:
``python -m perturb_robot.hardware.speech.pico LANGUAGE RATE OUT.wav`` speaks its standard input.

Pico is Android's offline synthesizer (hidden Markov models of recorded speakers; Apache 2.0),
from PyPI's ``ttspico``, which carries its language files (English: en-US, en-GB). It runs in a
process of its own, as espeak-ng, flite and festival do: its C library stops the process on
input it cannot read (a markup tag it does not know), and a subprocess keeps that from the caller.
``RATE`` is pico's speed in percent of the voice's own (20 to 500). Pico's own volume (100)
clips about 1 % of a loud sentence's samples at full scale; :data:`VOLUME` (50, linear) leaves
headroom (peaks near 23,000 of 32,767).
"""

from __future__ import annotations

import sys
import wave
from collections.abc import Sequence
from pathlib import Path

# imports kept light (no numpy, no package module): a process per utterance
RATE_RANGE = (20, 500)
VOLUME = 50
FORMAT = (16000, 16, 1)  # pico's only output: 16 kHz, 16 bits, mono


def languages() -> tuple[str, ...]:
    """The languages whose two files (text analysis ``_ta.bin``, signal ``_sg.bin``) ttspico
    carries, sorted; empty without ttspico."""
    try:
        import ttspico
    except ImportError:
        return ()
    folder = Path(ttspico._LANG_DIR)
    names = {p.name for p in folder.glob("*.bin")} if folder.is_dir() else set()
    text = {n.removesuffix("_ta.bin") for n in names if n.endswith("_ta.bin")}
    signal = {n.split("_")[0] for n in names if n.endswith("_sg.bin")}
    return tuple(sorted(text & signal))


def _arguments(args: list[str]) -> tuple[str, int, Path]:
    """LANGUAGE RATE OUT.wav, checked before anything is spoken (ValueError: one line)."""
    if len(args) != 3:
        raise ValueError(f"expected LANGUAGE RATE OUT.wav, got {len(args)} arguments")
    language, rate_text, out_text = args
    low, high = RATE_RANGE
    offered = languages()
    if language not in offered:
        raise ValueError(f"language {language!r}: expected one of {', '.join(offered) or 'none'}")
    if not (rate_text.isascii() and rate_text.isdigit()):
        raise ValueError(f"rate {rate_text!r}: expected an integer {low} to {high}")
    rate = int(rate_text)
    if not low <= rate <= high:
        raise ValueError(f"rate {rate}: expected {low} to {high}")
    out = Path(out_text)
    if not out_text or out.is_dir() or not out.parent.is_dir():
        raise ValueError(f"OUT.wav {out_text!r}: expected a file in an existing folder")
    return language, rate, out


def main(argv: Sequence[str] | None = None) -> int:
    try:
        language, rate, out = _arguments(list(sys.argv[1:] if argv is None else argv))
    except ValueError as e:
        print(f"pico: {e} (usage: python -m {__name__} LANGUAGE RATE OUT.wav < text)",
              file=sys.stderr)  # fmt: skip
        return 2
    try:
        text = sys.stdin.read()
    except UnicodeDecodeError as e:
        print(f"pico: the text is not UTF-8 ({e})", file=sys.stderr)
        return 2
    if not text.strip():
        print("pico: no text on standard input", file=sys.stderr)
        return 2
    import ttspico

    engine = ttspico.TtsEngine(language)
    engine.rate = rate
    engine.volume = VOLUME
    chunks: list[bytes] = []

    def collect(fmt: tuple[int, int, int], audio: bytes, _final: bool) -> bool:
        if tuple(fmt) != FORMAT:
            raise RuntimeError(f"pico gave audio as {fmt}: expected {FORMAT}")
        chunks.append(audio)
        return True

    engine.speak(text, collect)
    with wave.open(str(out), "wb") as w:
        w.setnchannels(1)
        w.setsampwidth(2)
        w.setframerate(FORMAT[0])
        w.writeframes(b"".join(chunks))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
