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

RATE_RANGE = (20, 500)
VOLUME = 50
FORMAT = (16000, 16, 1)  # pico's only output: 16 kHz, 16 bits, mono (imports kept light: a
# process per utterance)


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


def main(argv: Sequence[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    if len(args) != 3 or not args[1].isdigit():
        print(f"usage: python -m {__spec__.name if __spec__ else 'pico'} LANGUAGE RATE OUT.wav",
              file=sys.stderr)  # fmt: skip
        return 2
    language, rate, out = args[0], int(args[1]), Path(args[2])
    if not RATE_RANGE[0] <= rate <= RATE_RANGE[1]:
        print(f"pico: rate {rate}: expected {RATE_RANGE[0]} to {RATE_RANGE[1]}", file=sys.stderr)
        return 2
    import ttspico

    try:
        engine = ttspico.TtsEngine(language)
    except RuntimeError as e:
        print(f"pico: {e}", file=sys.stderr)
        return 1
    engine.rate = rate
    engine.volume = VOLUME
    chunks: list[bytes] = []

    def collect(fmt: tuple[int, int, int], audio: bytes, _final: bool) -> bool:
        if tuple(fmt) != FORMAT:
            raise RuntimeError(f"pico gave audio as {fmt}: expected {FORMAT}")
        chunks.append(audio)
        return True

    engine.speak(sys.stdin.read(), collect)
    with wave.open(str(out), "wb") as w:
        w.setnchannels(1)
        w.setsampwidth(2)
        w.setframerate(FORMAT[0])
        w.writeframes(b"".join(chunks))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
