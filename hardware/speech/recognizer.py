"""Speech in: one recognizer interface, pocketsphinx (embedded default) and vosk.

A recognizer takes 16 kHz mono int16 audio — a whole utterance (:meth:`Recognizer.recognize`),
chunks of one (:meth:`~Recognizer.start_utterance`, :meth:`~Recognizer.feed`,
:meth:`~Recognizer.end_utterance`), or a whole source cut into utterances
(:meth:`~Recognizer.listen`) — and returns a :class:`Hypothesis` whose ``result`` is the
parser's verdict: a :class:`~perturb_robot.hardware.speech.commands.Command` or a ``SayAgain``.
Every
hypothesis goes through the parser, whatever the engine.

A grammar-constrained decoder maps any sound onto *some* command (white noise often decodes as
"accept" or "no"), so a command is believed only when the utterance also passes the noise gate
:func:`~perturb_robot.hardware.speech.audio.check_speech` and, where the engine says where its
words lie, the
words cover the loud part of the audio (a pocketsphinx grammar search that does not reach its
end returns a shorter, valid-looking command such as "you take b." for "you take D and I take
A"). Otherwise the result is a say-again naming why.

:class:`PocketsphinxRecognizer` decodes against the JSGF grammar of the command language
(``bestpath=False``), streaming, with one decoder kept for the session. It reports no
confidence (``None``): without a lattice pass pocketsphinx has no posterior to give.

:class:`VoskRecognizer` loads a Kaldi model directory and restricts it to the language's phrase
list; its confidence is the mean of its word confidences. :func:`make_recognizer` picks the
engine; a missing or broken vosk model gives a
:class:`~perturb_robot.hardware.speech.errors.RecognizerFallbackWarning` naming the problem and the
pocketsphinx recognizer instead.
"""

from __future__ import annotations

import json
import os
import time
import warnings
from abc import ABC, abstractmethod
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from perturb_robot.errors import InvalidParameterError
from perturb_robot.hardware.speech.audio import (
    SAMPLE_RATE,
    AudioSource,
    UtteranceSplitter,
    check_chunk,
    check_speech,
    uncovered_speech,
)
from perturb_robot.hardware.speech.commands import Command, SayAgain, parse
from perturb_robot.hardware.speech.errors import RecognizerError, RecognizerFallbackWarning
from perturb_robot.hardware.speech.grammar import jsgf, phrases

ENGINES = ("pocketsphinx", "vosk", "auto")
VOSK_MODEL_ENV = "VOSK_MODEL_PATH"
FEED_CHUNK = 1024
MAX_UNCOVERED_S = 0.5  # more loud audio than this outside the words heard: only part was heard


@dataclass(frozen=True)
class Hypothesis:
    """What was heard: the engine's ``text``, its ``confidence`` (0–1, None where the engine
    gives none), the processing time of the utterance in ``seconds``, the utterance's length,
    and the parser's ``result``."""

    text: str
    confidence: float | None
    seconds: float
    result: Command | SayAgain
    audio_seconds: float = 0.0
    engine: str = ""
    start: float | None = None  # where the utterance began in a listened stream (seconds)

    @property
    def command(self) -> Command | None:
        return self.result if isinstance(self.result, Command) else None

    def to_dict(self) -> dict:
        d = {
            "text": self.text,
            "confidence": self.confidence,
            "seconds": self.seconds,
            "audio_seconds": self.audio_seconds,
            "engine": self.engine,
            "command": self.result.to_dict(),
        }
        if isinstance(self.result, SayAgain):
            d["say_again"] = self.result.reason
        return d


def check_audio(audio: np.ndarray) -> np.ndarray:
    a = np.asarray(audio)
    if a.dtype != np.int16 or a.ndim != 1:
        raise InvalidParameterError(
            f"audio of {a.dtype} {a.shape}: expected 1-D int16 samples at {SAMPLE_RATE} Hz "
            "(see perturb_robot.hardware.speech.audio.to_mono16k)"
        )
    return a


class Recognizer(ABC):
    """Speech to a parsed :class:`Hypothesis`. Subclasses implement ``_start``, ``_feed`` and
    ``_end`` (returning the text heard and a confidence or None), and may tell where the words
    lay (``_word_spans``). ``noise_gate``: believe a command only in an utterance that
    :func:`~perturb_robot.hardware.speech.audio.check_speech` passes and whose loud audio the words
    cover
    (less than :data:`MAX_UNCOVERED_S` outside them)."""

    engine = ""
    fallback_reason: str | None = None  # set by make_recognizer when it fell back

    def __init__(self, noise_gate: bool = True) -> None:
        self.noise_gate = bool(noise_gate)
        self._open = False
        self._busy = 0.0
        self._chunks: list[np.ndarray] = []

    @abstractmethod
    def _start(self) -> None: ...

    @abstractmethod
    def _feed(self, chunk: np.ndarray) -> None: ...

    @abstractmethod
    def _end(self) -> tuple[str, float | None]: ...

    def _word_spans(self) -> list[tuple[float, float]] | None:
        """Where the words of the last utterance lie (seconds), if the engine tells."""
        return None

    def start_utterance(self) -> None:
        """Begin an utterance (an unfinished one is dropped)."""
        t = time.perf_counter()
        if self._open:
            self._end()
        self._start()
        self._open, self._chunks = True, []
        self._busy = time.perf_counter() - t

    def feed(self, chunk: np.ndarray) -> None:
        """Decode the next chunk of the utterance (starting one if none is open)."""
        chunk = check_audio(chunk)
        if not self._open:
            self.start_utterance()
        t = time.perf_counter()
        if len(chunk):
            self._feed(chunk)
        self._chunks.append(chunk)
        self._busy += time.perf_counter() - t

    def end_utterance(self, start: float | None = None) -> Hypothesis:
        """Finish the utterance and parse what was heard."""
        if not self._open:
            self.start_utterance()
        t = time.perf_counter()
        text, confidence = self._end()
        self._open = False
        audio = np.concatenate(self._chunks) if self._chunks else np.zeros(0, np.int16)
        self._chunks = []
        result = parse(text)
        if self.noise_gate and isinstance(result, Command):
            check = check_speech(audio)
            spans = self._word_spans()
            missed = uncovered_speech(audio, spans) if spans is not None else 0.0
            if not check.speech:
                result = SayAgain(text, f"heard {text!r} in {check.reason}")
            elif missed > MAX_UNCOVERED_S:
                result = SayAgain(
                    text, f"heard only {text!r}: {missed:.2f} s of the speech matched no word"
                )
        seconds = self._busy + time.perf_counter() - t
        return Hypothesis(
            text, confidence, seconds, result, len(audio) / SAMPLE_RATE, self.engine, start
        )

    def recognize(self, audio: np.ndarray, chunk_samples: int = FEED_CHUNK) -> Hypothesis:
        """One whole utterance, streamed to the engine in chunks."""
        audio = check_audio(audio)
        check_chunk(chunk_samples)
        self.start_utterance()
        for i in range(0, len(audio), chunk_samples):
            self.feed(audio[i : i + chunk_samples])
        return self.end_utterance()

    def listen(
        self, source: AudioSource, splitter: UtteranceSplitter | None = None
    ) -> Iterator[Hypothesis]:
        """Each utterance of ``source``, cut by endpointing, recognized as it ends."""
        splitter = splitter or UtteranceSplitter()
        for utt in splitter.split(source.chunks()):
            h = self.recognize(utt.samples)
            yield Hypothesis(
                h.text, h.confidence, h.seconds, h.result, h.audio_seconds, h.engine, utt.start
            )

    def close(self) -> None:  # noqa: B027 (optional hook, not abstract)
        """Release the engine (nothing by default)."""

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


# -- pocketsphinx -----------------------------------------------------------------------------


class PocketsphinxRecognizer(Recognizer):
    """The embedded default: pocketsphinx's US English model (shipped in its wheel) with the
    command grammar. ``letters`` ("both", "nato", "plain") chooses which fire names the grammar
    hears."""

    engine = "pocketsphinx"

    def __init__(self, letters: str = "both", *, noise_gate: bool = True):
        super().__init__(noise_gate)
        try:
            from pocketsphinx import Decoder
        except ImportError as e:
            raise RecognizerError(f"pocketsphinx is missing ({e}): pip install pocketsphinx") from e
        self.letters = letters
        self.grammar = jsgf(letters)
        self._decoder = Decoder(lm=None, bestpath=False, loglevel="FATAL")
        self._decoder.add_jsgf_string("command", self.grammar)
        self._decoder.activate_search("command")
        self._fps = float(self._decoder.get_config()["frate"])  # frames per second (100)

    def _start(self) -> None:
        self._decoder.start_utt()

    def _feed(self, chunk: np.ndarray) -> None:
        self._decoder.process_raw(chunk.tobytes())

    def _end(self) -> tuple[str, float | None]:
        self._decoder.end_utt()
        hyp = self._decoder.hyp()
        return (hyp.hypstr if hyp is not None else ""), None

    def _word_spans(self) -> list[tuple[float, float]] | None:
        fps = self._fps
        return [
            (s.start_frame / fps, (s.end_frame + 1) / fps)
            for s in self._decoder.seg() or []
            if s.word[0] not in "<[+("
        ]


# -- vosk -------------------------------------------------------------------------------------


class VoskRecognizer(Recognizer):
    """vosk with a Kaldi model directory, restricted to the language's phrase list. vosk may
    still emit word sequences outside the list: the parser decides.

    A model that knows none of the command words (not an English model) is refused unless
    ``require_vocabulary=False``; one that lacks some gives a warning naming them, and the
    phrases with them are left out."""

    engine = "vosk"

    def __init__(
        self,
        model_dir: str | os.PathLike,
        phrase_list: list[str] | None = None,
        *,
        noise_gate: bool = True,
        require_vocabulary: bool = True,
    ):
        super().__init__(noise_gate)
        path = Path(model_dir)
        if not path.is_dir():
            raise RecognizerError(f"vosk model directory {str(path)!r} does not exist")
        try:
            import vosk
        except ImportError as e:
            raise RecognizerError(f"vosk is missing ({e}): pip install vosk") from e
        vosk.SetLogLevel(-1)
        try:
            self._model = vosk.Model(str(path))
        except Exception as e:  # vosk raises a bare Exception for any unusable model
            raise RecognizerError(
                f"vosk cannot load a model from {str(path)!r} ({e}): expected an unpacked "
                "Kaldi model directory (am/, conf/, graph/ …)"
            ) from e
        self.model_dir = path
        wanted = phrase_list if phrase_list is not None else phrases()
        words = sorted({w for p in wanted for w in p.split() if w != "[unk]"})
        self.missing_words = [w for w in words if not self._knows(w)]
        if self.missing_words and len(self.missing_words) == len(words) and require_vocabulary:
            raise RecognizerError(
                f"the vosk model in {str(path)!r} knows none of the command words "
                f"({', '.join(words[:6])}, …): expected an English model"
            )
        if self.missing_words:
            warnings.warn(
                f"the vosk model in {str(path)!r} lacks {self.missing_words}: commands with "
                "them cannot be heard",
                stacklevel=2,
            )
        missing = set(self.missing_words)
        # vosk would drop unknown words from a phrase and so invent phrases: leave them out
        self.phrase_list = [p for p in wanted if not missing.intersection(p.split())]
        if "[unk]" not in self.phrase_list:
            self.phrase_list.append("[unk]")
        self._rec = vosk.KaldiRecognizer(self._model, SAMPLE_RATE, json.dumps(self.phrase_list))
        self._rec.SetWords(True)
        self._parts: list[dict] = []

    def _knows(self, word: str) -> bool:
        find = getattr(self._model, "vosk_model_find_word", None)
        return True if find is None else find(word) >= 0

    def _start(self) -> None:
        self._rec.Reset()
        self._parts = []

    def _feed(self, chunk: np.ndarray) -> None:
        if self._rec.AcceptWaveform(chunk.tobytes()):  # vosk found an endpoint: keep that part
            self._parts.append(json.loads(self._rec.Result()))

    def _end(self) -> tuple[str, float | None]:
        self._parts.append(json.loads(self._rec.FinalResult()))
        text = " ".join(p.get("text", "") for p in self._parts).strip()
        confs = [w["conf"] for p in self._parts for w in p.get("result", []) if "conf" in w]
        self._parts = []
        return text, (float(np.mean(confs)) if confs else None)


# -- choosing ---------------------------------------------------------------------------------


def make_recognizer(
    engine: str = "pocketsphinx",
    vosk_model: str | os.PathLike | None = None,
    *,
    letters: str = "both",
) -> Recognizer:
    """The recognizer for ``engine``: "pocketsphinx", "vosk" (model from ``vosk_model`` or
    ``$VOSK_MODEL_PATH``) or "auto" (vosk when a model is configured, else pocketsphinx).

    When vosk cannot be used the warning says why, and the pocketsphinx recognizer returned
    carries the same text in ``fallback_reason``."""
    if engine not in ENGINES:
        raise InvalidParameterError(f"engine {engine!r}: expected one of {ENGINES}")
    model = vosk_model or os.environ.get(VOSK_MODEL_ENV) or None
    if engine == "auto":
        engine = "vosk" if model else "pocketsphinx"
    if engine == "pocketsphinx":
        return PocketsphinxRecognizer(letters=letters)
    if model is None:
        reason = f"no vosk model directory given (use --vosk-model DIR or set {VOSK_MODEL_ENV})"
    else:
        try:
            return VoskRecognizer(model)
        except RecognizerError as e:
            reason = str(e)
    message = f"{reason}; falling back to pocketsphinx"
    warnings.warn(message, RecognizerFallbackWarning, stacklevel=2)
    recognizer = PocketsphinxRecognizer(letters=letters)
    recognizer.fallback_reason = message
    return recognizer
