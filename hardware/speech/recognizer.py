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
(``bestpath=False``), each utterance with a steady noise floor added
(:func:`~perturb_robot.hardware.speech.audio.with_noise_floor`: digital silence and empty bands
make the front end hear the first word as silence) and normalized by its own cepstral mean, so
that no utterance's result depends on the ones before it. Its confidence compares the command's path
score with pocketsphinx's phone loop over the same audio (any phone sequence); a command
under ``min_confidence`` (chosen on the benchmark's tuning half) is a say-again.

:class:`VoskRecognizer` loads a Kaldi model directory and restricts it to the language's phrase
list; its confidence is the mean of its word confidences. :func:`make_recognizer` picks the
engine: vosk asked for by name without a usable model is an error naming what is missing and
where to get a model; "auto" falls back to pocketsphinx with a
:class:`~perturb_robot.hardware.speech.errors.RecognizerFallbackWarning`.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import re
import time
import warnings
from abc import ABC, abstractmethod
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from perturb_robot import fd2
from perturb_robot.errors import InvalidParameterError
from perturb_robot.hardware.speech.audio import (
    FLOOR_DB,
    SAMPLE_RATE,
    AudioSource,
    UtteranceSplitter,
    check_audio,
    check_chunk,
    check_speech,
    lead_noise,
    spectral_subtract,
    uncovered_speech,
    with_noise_floor,
)
from perturb_robot.hardware.speech.commandnet import CommandNet, shared_net
from perturb_robot.hardware.speech.commands import Command, SayAgain, parse
from perturb_robot.hardware.speech.errors import RecognizerError, RecognizerFallbackWarning
from perturb_robot.hardware.speech.grammar import jsgf, phrases
from perturb_robot.hardware.speech.model_files import (
    MODEL_FILES,
    check_model_files,
    model_entries,
)
from perturb_robot.hardware.speech.moonshine import shared

ENGINES = ("pocketsphinx", "commandnet", "vosk", "auto")
VOSK_MODEL_ENV = "VOSK_MODEL_PATH"
FEED_CHUNK = 1024
VOSK_MIN_CONFIDENCE = 0.6  # not tuned: no English vosk model can be had here (README)
MAX_UNCOVERED_S = 0.5  # more loud audio than this outside the words heard: only part was heard


@dataclass(frozen=True)
class Hypothesis:
    """What was heard: the engine's ``text``, its ``confidence`` (0–1, None where the engine
    gives none), the processing time of the utterance in ``seconds`` (``latency``: the part
    after its end), the utterance's length, and the parser's ``result``."""

    text: str
    confidence: float | None
    seconds: float
    result: Command | SayAgain
    audio_seconds: float = 0.0
    engine: str = ""
    start: float | None = None  # where the utterance began in a listened stream (seconds)
    latency: float = 0.0
    second: str | None = None  # a second opinion's sentence (Moonshine's for pocketsphinx,
    # pocketsphinx's for the command network)
    third: str | None = None  # the command network's sentence (pocketsphinx with it)
    third_gap: float | None = None  # ... and its gap (nats, commandnet.Heard.gap)
    other: float | None = None  # the command network's Heard.other (the commandnet engine)

    @property
    def command(self) -> Command | None:
        return self.result if isinstance(self.result, Command) else None

    def to_dict(self) -> dict:
        d = {
            "text": self.text,
            "confidence": self.confidence,
            "seconds": self.seconds,
            "audio_seconds": self.audio_seconds,
            "latency": self.latency,
            "engine": self.engine,
            "command": self.result.to_dict(),
        }
        if self.second is not None:
            d["second_opinion"] = self.second
        if self.third is not None:
            d["third_opinion"] = self.third
            d["third_gap"] = self.third_gap
        if self.other is not None:
            d["net_other"] = self.other
        if isinstance(self.result, SayAgain):
            d["say_again"] = self.result.reason
        return d


class Recognizer(ABC):
    """Speech to a parsed :class:`Hypothesis`. Subclasses implement ``_start``, ``_feed`` and
    ``_end`` (returning the text heard and a confidence or None), and may tell where the words
    lay (``_word_spans``). ``noise_gate``: believe a command only in an utterance that
    :func:`~perturb_robot.hardware.speech.audio.check_speech` passes and whose loud audio the
    words cover (less than :data:`MAX_UNCOVERED_S` outside them). ``min_confidence``: a command
    heard with a lower confidence is a say-again."""

    engine = ""
    fallback_reason: str | None = None  # set by make_recognizer when it fell back

    def __init__(self, noise_gate: bool = True, min_confidence: float = 0.0) -> None:
        if (
            isinstance(min_confidence, bool)
            or not isinstance(min_confidence, int | float)
            or not 0.0 <= min_confidence <= 1.0
        ):
            raise InvalidParameterError(
                f"min_confidence={min_confidence!r}: expected a number from 0 to 1"
            )
        self.noise_gate = bool(noise_gate)
        self.min_confidence = float(min_confidence)
        self._open = False
        self._busy = 0.0
        self._chunks: list[np.ndarray] = []
        self._second: str | None = None  # a second opinion on the last utterance, if asked
        self._third: str | None = None  # the command network's, if asked
        self._third_gap: float | None = None
        self._other: float | None = None  # the command network's Heard.other, if it heard

    def describe(self) -> dict:
        """What a session log records of the recognizer."""
        out: dict = {"engine": self.engine, "min_confidence": self.min_confidence}
        if self.fallback_reason:
            out["fallback_reason"] = self.fallback_reason
        return out

    @abstractmethod
    def _start(self) -> None: ...

    @abstractmethod
    def _feed(self, chunk: np.ndarray) -> None: ...

    @abstractmethod
    def _end(self) -> tuple[str, float | None]: ...

    def _word_spans(self) -> list[tuple[float, float]] | None:
        """Where the words of the last utterance lie (seconds), if the engine tells."""
        return None

    def _sure(self, confidence: float | None) -> bool:
        """Whether ``confidence`` (None: the engine gives none) reaches ``min_confidence``."""
        return confidence is None or confidence >= self.min_confidence

    def _doubt(self, text: str, command: Command, confidence: float) -> str | None:
        """Why ``command``, heard as ``text`` with ``confidence``, is not believed (None: it
        is): under ``min_confidence``."""
        return None if self._sure(confidence) else self._unsure(text, confidence)

    def _instead(self, command: Command) -> Command | None:
        """A command to believe in place of ``command``, which is not believed (None:
        none)."""
        return None

    def _unsure(self, text: str, confidence: float, also: str = "") -> str:
        return f"unsure of {text!r} (confidence {confidence:.2f} < {self.min_confidence:g}{also})"

    def start_utterance(self) -> None:
        """Begin an utterance (an unfinished one is dropped)."""
        t = time.perf_counter()
        if self._open:
            self._end()
        self._start()
        self._open, self._chunks, self._second = True, [], None
        self._third = self._third_gap = self._other = None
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
        try:
            text, confidence = self._end()
        finally:  # closed even if the engine failed: the next utterance starts afresh
            self._open = False
        audio = self._utterance()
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
        if isinstance(result, Command) and confidence is not None:
            doubt = self._doubt(text, result, confidence)
            if doubt is not None:
                result = self._instead(result) or SayAgain(text, doubt)
        latency = time.perf_counter() - t
        return Hypothesis(
            text,
            confidence,
            self._busy + latency,
            result,
            len(audio) / SAMPLE_RATE,
            self.engine,
            start,
            latency,
            self._second,
            self._third,
            self._third_gap,
            self._other,
        )

    def _utterance(self) -> np.ndarray:
        """The open utterance's audio so far as one array (joined once, however often asked)."""
        if len(self._chunks) != 1:
            self._chunks = [np.concatenate(self._chunks) if self._chunks else np.zeros(0, np.int16)]
        return self._chunks[0]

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
            yield dataclasses.replace(h, start=utt.start)

    def reset(self) -> None:  # noqa: B027 (optional hook, not abstract)
        """Forget whatever earlier utterances taught the engine (nothing by default): the next
        utterance is decoded as by a fresh recognizer."""

    def close(self) -> None:  # noqa: B027 (optional hook, not abstract)
        """Release the engine (nothing by default)."""

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


# -- pocketsphinx -----------------------------------------------------------------------------


# The cepstral mean an utterance's feature pass starts from (a typical mean of speech under this
# model); the utterance's own mean replaces it before the search (see PocketsphinxRecognizer).
CMN_PRIOR = (
    57.04, 9.66, -9.62, 37.36, -12.82, -2.63, -4.12, -15.29, 3.78, -14.38, 6.19, -3.02, -3.2
)  # fmt: skip
CMN_WINDOW = 500  # frames of weight pocketsphinx's live CMN gives the mean it starts from
CMN_FULL_FRAMES = 100  # from 1 s of audio on, the utterance's own mean is used alone
# confidence = logistic((grammar path score - phone loop score) per frame / CONFIDENCE_SCALE)
CONFIDENCE_SCALE = 2e-4
DECODER_OPTIONS: dict = {}  # pocketsphinx settings of the command decoder (tuning half)
FLOOR_BLOCK = 1600  # samples (0.1 s) the noise floor is added to at a time
FLOOR_LOOKAHEAD = 5  # blocks of audio after a block that its floor level also measures
# the model adapted to the tuning speakers (adapt.py --map): files that replace pocketsphinx's
ADAPTED_MODEL = Path(__file__).with_name("en-us-synthetic")
PS_MIN_CONFIDENCE = 0.6  # refuses >= 90 % of non-commands on both tuning folds (README)
# with the second opinion: a command it agrees with is believed at any confidence (README)
PS_MIN_CONFIDENCE_SECOND = 0.7
# with the command network too: a command it or Moonshine heard is believed at any confidence,
# others from PS_MIN_CONFIDENCE_NET; under it, a command the network (within NET_MAX_GAP nats)
# and Moonshine agree on is believed instead (chosen on the tuning half's check speakers, README)
PS_MIN_CONFIDENCE_NET = 0.95
NET_MAX_GAP = 1.0


def agrees(second: str | None, command: Command | None) -> bool:
    """Whether the second opinion's sentence is ``command`` ("robot take fire bravo" is "you
    take bravo": the parsed commands are compared)."""
    return second is not None and command is not None and parse(second) == command


def instead(second: str | None, third: str | None, gap: float | None) -> Command | None:
    """The command Moonshine (``second``) and the command network (``third``, with its
    ``gap``) agree on, where the network is within :data:`NET_MAX_GAP` (None: none)."""
    if third is None or gap is None or gap > NET_MAX_GAP:
        return None
    command = parse(third)
    return command if isinstance(command, Command) and agrees(second, command) else None


def _log_score(hyp) -> float:
    """The path score of a pocketsphinx hypothesis as a log (its ``best_score`` is the
    exponentiated score)."""
    return math.log(max(hyp.best_score, 1e-300))


def _restart_stream(decoder) -> None:
    """Forget the noise estimate of earlier audio. pocketsphinx 5 calls ``start_stream``
    deprecated and unnecessary, but without it the front end's noise estimate carries from one
    utterance to the next (measured: the same WAV decoded differently after others)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        decoder.start_stream()


class PocketsphinxRecognizer(Recognizer):
    """The embedded default: pocketsphinx's US English model (shipped in its wheel) with the
    command grammar. ``letters`` ("both", "nato", "plain") chooses which fire names the grammar
    hears.

    No state crosses utterances. pocketsphinx normalizes features by a running cepstral mean
    (CMN) that it updates after every utterance, so one decoder kept across utterances hears the
    same audio differently depending on what came before (issue 8 §6). Here each utterance is
    normalized by its own mean instead (and the noise estimate of its front end restarts).
    While the utterance streams in, a noise floor is added to it (``floor_db`` under its
    active power so far, looking 0.5 s ahead; None: none) and a second decoder runs
    pocketsphinx's phone loop over it from :data:`CMN_PRIOR`, measuring its mean; at its end
    the command decoder, set to that mean (blended with the prior for utterances under 1 s),
    searches the same floored audio. The latency after its end (``Hypothesis.latency``) is
    that search and the phone loop over the last 0.5 s. Nothing adapts across utterances, in
    ``hear`` or in a live session.

    ``second_opinion`` (default): at the utterance's end, while pocketsphinx searches, Moonshine
    tiny-en decodes the same audio as it came, restricted to the command language
    (:class:`~perturb_robot.hardware.speech.moonshine.MoonshineCommands`, in a worker process:
    :func:`~perturb_robot.hardware.speech.moonshine.shared`).
    A command the two agree on is believed at any confidence; otherwise it needs
    ``min_confidence`` (default :data:`PS_MIN_CONFIDENCE_SECOND`; without the second opinion
    :data:`PS_MIN_CONFIDENCE`). Its answer is waited for only where it can change the result
    (a command under ``min_confidence``), or always with ``ask_always`` (the benchmark's records
    for other thresholds).

    ``net_opinion`` (opt-in, with the second opinion; its rule was chosen for the first network
    and measured not better on the held-out half, README): the command network
    (:class:`~perturb_robot.hardware.speech.commandnet.CommandNet`) hears the same audio where
    Moonshine is asked; a command either heard is believed at any confidence, others from
    :data:`PS_MIN_CONFIDENCE_NET`, and under it a command the network (within
    :data:`NET_MAX_GAP`) and Moonshine agree on is believed instead (:func:`instead`)."""

    engine = "pocketsphinx"

    def describe(self) -> dict:
        """The base's, and the acoustic model: pocketsphinx's own, or the files replacing it."""
        acoustic = sorted(set(self.acoustic.values())) or "pocketsphinx's own"
        second = "moonshine tiny-en" if self.second_opinion else None
        net = str(self._net.path) if self._net is not None else None
        return {
            **super().describe(),
            "acoustic_model": acoustic,
            "second_opinion": second,
            "command_network": net,
        }

    def __init__(
        self,
        letters: str = "both",
        *,
        noise_gate: bool = True,
        min_confidence: float | None = None,
        options: dict | None = None,
        floor_db: float | None = FLOOR_DB,
        mllr: str | os.PathLike | None = None,
        model: str | os.PathLike | None = ADAPTED_MODEL,
        denoise: bool = True,
        second_opinion: bool = True,
        net_opinion: bool = False,
    ):
        default = (
            PS_MIN_CONFIDENCE_NET
            if net_opinion
            else PS_MIN_CONFIDENCE_SECOND
            if second_opinion
            else PS_MIN_CONFIDENCE
        )
        super().__init__(noise_gate, default if min_confidence is None else min_confidence)
        if net_opinion and not second_opinion:
            raise InvalidParameterError(
                "net_opinion=True needs second_opinion=True: the network's own command is "
                "believed only where Moonshine heard it too"
            )
        self.second_opinion = bool(second_opinion)
        self.ask_always = False  # wait for the second opinion even where it changes nothing
        if self.second_opinion:
            shared()  # started now: a missing model is refused before any audio
        self._net = shared_net() if net_opinion else None
        self._phone_score: float | None = None
        self.floor_db = floor_db
        self.denoise = bool(denoise)
        try:
            from pocketsphinx import Decoder, get_model_path
        except ImportError as e:
            raise RecognizerError(f"pocketsphinx is missing ({e}): pip install pocketsphinx") from e
        self.letters = letters
        self.grammar = jsgf(letters)
        self.options = dict(DECODER_OPTIONS, **(options or {}))
        # the acoustic model, shared by both passes: pocketsphinx's own with the parameter
        # files of ``model`` in place of its own (default: adapted to the tuning speakers, see
        # adapt.py; None: none) and an MLLR transform (``mllr``)
        acoustic: dict = {}
        if model is not None:
            m = Path(model)
            found = model_entries(m)
            if not m.is_dir() or not found:
                raise InvalidParameterError(
                    f"model {str(m)!r}: expected a directory with some of {sorted(MODEL_FILES)}"
                )
            check_model_files(found)
            acoustic.update({MODEL_FILES[f]: str(v) for f, v in found.items()})
        if mllr is not None:
            if not Path(mllr).is_file():
                raise InvalidParameterError(f"mllr {str(mllr)!r} does not exist")
            acoustic["mllr"] = str(mllr)
        self.acoustic = acoustic
        self.options.update(acoustic)
        try:
            self._decoder = Decoder(lm=None, bestpath=False, loglevel="FATAL", **self.options)
        except (KeyError, ValueError, TypeError, RuntimeError) as e:
            if acoustic:
                raise InvalidParameterError(
                    f"pocketsphinx could not load the acoustic model or transform "
                    f"{sorted(set(acoustic.values()))} ({e}): expected files as adapt.py "
                    "writes them"
                ) from e
            raise InvalidParameterError(
                f"pocketsphinx options {options!r}: {e} (expected decoder settings such as "
                "{'wip': 20.0})"
            ) from e
        self._decoder.add_jsgf_string("command", self.grammar)
        self._decoder.activate_search("command")
        self._fps = float(self._decoder.get_config()["frate"])  # frames per second (100)
        # the first pass: any phone sequence (pocketsphinx's phone loop), for the utterance's
        # cepstral mean and the score the grammar is compared with
        model = Path(get_model_path()) / "en-us"
        self._phones = Decoder(
            lm=None,
            allphone=str(model / "en-us-phone.lm.bin"),
            bestpath=False,
            loglevel="FATAL",
            **acoustic,
        )

    @staticmethod
    def _cmn_text(mean) -> str:
        return ",".join(f"{x:.4f}" for x in mean)

    def _start(self) -> None:
        self._raw = np.zeros(0, np.int16)
        self._floored: list[np.ndarray] = []
        self._fed = 0
        self._noise: np.ndarray | None = None
        f = self._phones
        _restart_stream(f)
        f.set_cmn(self._cmn_text(CMN_PRIOR))
        f.start_utt()

    def _feed(self, chunk: np.ndarray) -> None:
        self._raw = np.concatenate([self._raw, chunk])
        self._advance(final=False)

    @staticmethod
    def _heard_block(
        raw: np.ndarray, start: int, noise: np.ndarray | None, floor_db: float | None
    ) -> np.ndarray:
        """The :data:`FLOOR_BLOCK` samples of ``raw`` from ``start`` as both passes hear them:
        the background spectrum ``noise`` subtracted (None: not), then the noise floor, its
        level from the audio up to :data:`FLOOR_LOOKAHEAD` blocks after them."""
        block = raw[start : start + FLOOR_BLOCK]
        if noise is not None:
            block = spectral_subtract(raw, start, start + len(block), noise)
        if floor_db is not None:
            ahead = FLOOR_BLOCK * (1 + FLOOR_LOOKAHEAD)
            block = with_noise_floor(block, floor_db, raw[: start + ahead], start // FLOOR_BLOCK)
        return block

    @staticmethod
    def heard_utterance(
        raw: np.ndarray, floor_db: float | None = FLOOR_DB, denoise: bool = True
    ) -> np.ndarray:
        """A whole utterance as :meth:`_advance` prepares it while it streams in (the
        background subtracted where ``denoise``, the noise floor added: the same blocks and
        look-ahead), e.g. to adapt the acoustic model to what the recognizer hears."""
        ahead = FLOOR_BLOCK * (1 + FLOOR_LOOKAHEAD)
        noise = lead_noise(raw[:ahead]) if denoise else None
        blocks = [
            PocketsphinxRecognizer._heard_block(raw, i, noise, floor_db)
            for i in range(0, len(raw), FLOOR_BLOCK)
        ]
        return np.concatenate(blocks) if blocks else raw

    def _advance(self, final: bool) -> None:
        """Prepare the next blocks of :data:`FLOOR_BLOCK` samples (:meth:`_heard_block`) and
        stream them to the phone loop pass. A block's floor level is the active power of the
        audio up to :data:`FLOOR_LOOKAHEAD` blocks after it (at the end: of the whole
        utterance), so the blocks, their floor and both passes are the same however the audio
        was chunked."""
        raw, ahead = self._raw, FLOOR_BLOCK * (1 + FLOOR_LOOKAHEAD)
        while self._fed < len(raw) and (final or len(raw) - self._fed >= ahead):
            if self.denoise and self._fed == 0:  # the background before the speech
                self._noise = lead_noise(raw[:ahead])
            block = self._heard_block(raw, self._fed, self._noise, self.floor_db)
            self._phones.process_raw(block.tobytes())
            self._floored.append(block)
            self._fed += len(block)

    def _utterance_cmn(self) -> np.ndarray:
        """The cepstral mean of the utterance, from the phone loop pass over it: pocketsphinx's
        live estimate weighs the prior it started from as :data:`CMN_WINDOW` frames, which is
        taken out again. Also keeps that pass's score per frame."""
        f = self._phones
        seen = np.array([float(x) for x in f.get_cmn(True).split(",")])
        n = f.n_frames()
        f.end_utt()
        hyp = f.hyp()
        self._phone_score = _log_score(hyp) / n if hyp is not None and n else None
        prior = np.array(CMN_PRIOR)
        if n == 0:
            return prior
        own = ((CMN_WINDOW + n) * seen - CMN_WINDOW * prior) / n
        return prior + min(1.0, n / CMN_FULL_FRAMES) * (own - prior)

    def _end(self) -> tuple[str, float | None]:
        self._advance(final=True)
        cmn = self._utterance_cmn()
        if not self._floored:
            return "", None
        if not self.second_opinion:  # and so no network either
            return self._search(cmn)
        worker = shared()  # this process's (a forked child's own; restarted if it stopped)
        with worker.lock:  # on the other core while pocketsphinx searches
            key = worker.send(self._raw)
            text, confidence = self._search(cmn)
            asks = self.ask_always or (
                not self._sure(confidence) and isinstance(parse(text), Command)
            )
            if asks:  # else the opinions would change nothing: Moonshine's answer is not waited
                # for (dropped at the next send), the network not run
                if self._net is not None:  # while Moonshine decodes
                    heard = self._net.hear(self._raw)
                    if heard.words:  # none for audio too short for any sentence
                        self._third, self._third_gap = " ".join(heard.words), heard.gap
                self._second = worker.receive(key)
        return text, confidence

    def _search(self, cmn: np.ndarray) -> tuple[str, float | None]:
        """The command search over the floored audio, from the utterance's mean ``cmn``."""
        d = self._decoder
        _restart_stream(d)
        d.set_cmn(self._cmn_text(cmn))
        d.start_utt()
        d.process_raw(np.concatenate(self._floored).tobytes())
        d.end_utt()
        hyp = d.hyp()
        n = d.n_frames()
        if hyp is None or not n or self._phone_score is None:
            return (hyp.hypstr if hyp is not None else ""), None
        margin = (_log_score(hyp) / n - self._phone_score) / CONFIDENCE_SCALE
        return hyp.hypstr, float(1.0 / (1.0 + math.exp(-max(-50.0, min(50.0, margin)))))

    def _doubt(self, text: str, command: Command, confidence: float) -> str | None:
        """The base's rule, but a command the second opinion or the network heard too is
        believed."""
        doubt = super()._doubt(text, command, confidence)
        if doubt is None or (self._second is None and self._third is None):
            return doubt
        if agrees(self._second, command) or agrees(self._third, command):
            return None
        others = (("the second opinion", self._second), ("the network", self._third))
        heard = [f"{who} heard {x!r}" for who, x in others if x]
        return self._unsure(text, confidence, "; " + ", ".join(heard))

    def _instead(self, command: Command) -> Command | None:
        """The command the network (its gap within :data:`NET_MAX_GAP`) and Moonshine both
        heard, if they agree."""
        return instead(self._second, self._third, self._third_gap)

    def _word_spans(self) -> list[tuple[float, float]] | None:
        fps = self._fps
        return [
            (s.start_frame / fps, (s.end_frame + 1) / fps)
            for s in self._decoder.seg() or []
            if s.word[0] not in "<[+("
        ]


# -- the command network ----------------------------------------------------------------------


# the command network's command is believed within NET_BELIEVED_GAP nats of what it heard, or
# within NET_AGREED_GAP where pocketsphinx heard the same command, and never where the network
# gave a word outside the language NET_MAX_OTHER at some step: for the shipped weights, chosen
# together on two draws of the tuning half's check speakers (gaps in steps of 0.5): the most
# commands right refusing >= 95 % of out-of-grammar sentences and of sounds, then the fewest
# wrong, then the smallest gaps (README). The equal gaps mean pocketsphinx's agreement adds
# nothing for this network: it is never asked.
NET_BELIEVED_GAP = 1.5
NET_AGREED_GAP = 1.5
NET_MIN_CONFIDENCE = math.exp(-NET_BELIEVED_GAP)
NET_MAX_OTHER = 0.2


class CommandNetRecognizer(Recognizer):
    """The command network (:class:`~perturb_robot.hardware.speech.commandnet.CommandNet`):
    at the utterance's end its best command sentence, with the confidence ``exp(-gap)`` (the
    best command path's probability over that of the best path with no constraint), believed
    from ``min_confidence`` (default :data:`NET_MIN_CONFIDENCE`: a gap of
    :data:`NET_BELIEVED_GAP`). Under it, with ``agreement`` (default), pocketsphinx (the
    ``acoustic_model``, alone) hears the same audio, and a command it heard too is believed
    up to a gap of :data:`NET_AGREED_GAP`; pocketsphinx's sentence is the hypothesis'
    ``second``. Neither is believed where the network heard a word outside the language
    (:attr:`~perturb_robot.hardware.speech.commandnet.Heard.other`) with a probability of
    ``max_other`` (default :data:`NET_MAX_OTHER`; 1: never refused for it) or more: "take fire
    foxtrot" is not "take fire delta". The network is run once at construction, so that the
    first utterance does not wait for its search to compile."""

    engine = "commandnet"

    def __init__(
        self,
        weights: str | os.PathLike | None = None,
        *,
        noise_gate: bool = True,
        min_confidence: float = NET_MIN_CONFIDENCE,
        agreement: bool = True,
        acoustic_model: str | os.PathLike | None = ADAPTED_MODEL,
        max_other: float = NET_MAX_OTHER,
    ):
        super().__init__(noise_gate, min_confidence)
        if (
            isinstance(max_other, bool)
            or not isinstance(max_other, int | float)
            or not (0.0 < max_other <= 1.0)
        ):
            raise InvalidParameterError(
                f"max_other={max_other!r}: expected a probability above 0, at most 1"
            )
        self.max_other = float(max_other)
        self._net = shared_net() if weights is None else CommandNet(Path(weights))
        self._ps = (
            PocketsphinxRecognizer(model=acoustic_model, min_confidence=0.0, second_opinion=False)
            if agreement
            else None
        )
        self._net.hear(np.zeros(SAMPLE_RATE // 4, np.int16))  # compiled (0.2-3 s) now

    def _vetoed(self) -> bool:
        """Whether the network heard a word outside the language in the last utterance."""
        return self._other is not None and self.max_other < 1.0 and self._other >= self.max_other

    def describe(self) -> dict:
        ps = self._ps.describe() if self._ps is not None else None
        return {
            **super().describe(),
            "command_network": str(self._net.path),
            "agreement": ps,
            "max_other": self.max_other,
        }

    def _start(self) -> None:
        pass

    def _feed(self, chunk: np.ndarray) -> None:
        pass  # heard whole at the end (the base keeps the chunks)

    def _end(self) -> tuple[str, float | None]:
        audio = self._utterance()
        heard = self._net.hear(audio)
        self._other = heard.other
        if not heard.words:  # too short for any sentence
            return "", None
        text, confidence = " ".join(heard.words), math.exp(-heard.gap)
        # (every sentence of the word graph is a command) pocketsphinx is asked only where it
        # can change the result, and so its sentence is there only up to NET_AGREED_GAP
        if (
            self._ps is not None
            and not self._sure(confidence)
            and heard.gap <= NET_AGREED_GAP
            and not self._vetoed()
        ):
            self._second = self._ps.recognize(audio).text
        return text, confidence

    def _doubt(self, text: str, command: Command, confidence: float) -> str | None:
        """Not where the network heard a word outside the language; else the base's rule,
        but a command pocketsphinx heard too is believed up to a gap of
        :data:`NET_AGREED_GAP`."""
        if self._vetoed():
            return (
                f"heard a word outside the language in {text!r} (probability "
                f"{self._other:.2f} >= {self.max_other:g})"
            )
        doubt = super()._doubt(text, command, confidence)
        if doubt is None or self._second is None:
            return doubt
        if agrees(self._second, command):
            return None
        return self._unsure(text, confidence, f"; pocketsphinx heard {self._second!r}")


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
        min_confidence: float = VOSK_MIN_CONFIDENCE,
    ):
        super().__init__(noise_gate, min_confidence)
        path = Path(model_dir)
        if not path.is_dir():
            what = "is a file, not a directory" if path.exists() else "does not exist"
            raise RecognizerError(f"vosk model directory {str(path)!r} {what}")
        try:
            import vosk
        except ImportError as e:
            raise RecognizerError(f"vosk is missing ({e}): pip install vosk") from e
        vosk.SetLogLevel(-1)
        with fd2.captured() as said:  # Kaldi writes its reason to fd 2, past sys.stderr
            try:
                self._model = vosk.Model(str(path))
                failure = None
            except Exception as e:  # vosk raises a bare Exception for any unusable model
                failure = e
        if failure is not None:
            reason = _kaldi_error(said[0].decode(errors="replace")) or str(failure)
            raise RecognizerError(
                f"vosk cannot load a model from {str(path)!r} ({reason}): expected an unpacked "
                "Kaldi model directory (am/, conf/, graph/ …)"
            ) from failure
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


VOSK_MODELS_URL = "https://alphacephei.com/vosk/models"
VOSK_MODEL_HINT = (
    f"get an English model from {VOSK_MODELS_URL} (e.g. vosk-model-small-en-us-0.15.zip), "
    f"unzip it and pass its directory with --vosk-model DIR or ${VOSK_MODEL_ENV}"
)


SECOND_OPINIONS = ("moonshine", "moonshine+net", "none")
SECOND_OPINION_HELP = (
    "moonshine (default): believe a command Moonshine tiny-en also heard at any confidence, "
    f"others from {PS_MIN_CONFIDENCE_SECOND:g}; moonshine+net: the command network's too, others "
    f"from {PS_MIN_CONFIDENCE_NET:g}, and a command the two agree on where pocketsphinx is not "
    f"believed (the rule chosen for the first network: hardware/speech/README.md); none: "
    f"pocketsphinx alone, others from {PS_MIN_CONFIDENCE:g} (a little faster)"
)


def second_opinion_arg(
    text: str | None, engine: str = "pocketsphinx", flag: str = "--engine"
) -> tuple[bool, bool]:
    """``--second-opinion moonshine|moonshine+net|none`` (None: the default, moonshine) as
    PocketsphinxRecognizer's flags (``second_opinion``, ``net_opinion``); given with an
    ``engine`` (named by ``flag``) that has no second opinion, refused."""
    if text is not None and engine in ("vosk", "commandnet"):
        raise InvalidParameterError(
            f"--second-opinion is pocketsphinx's: leave it out with {flag} {engine}"
        )
    text = SECOND_OPINIONS[0] if text is None else text
    if text not in SECOND_OPINIONS:
        raise InvalidParameterError(
            f"--second-opinion {text!r}: expected one of {', '.join(SECOND_OPINIONS)}"
        )
    return text != "none", text == "moonshine+net"


def acoustic_model_arg(text: str) -> Path | None:
    """``--acoustic-model DIR|none``: pocketsphinx's parameter files from DIR (as written by
    adapt.py), or ``none`` for pocketsphinx's own model."""
    if text == "none":
        return None
    path = Path(text)
    entries = model_entries(path)
    missing = [name for name in ("means", "variances") if not (path / name).is_file()]
    if missing:
        odd = [repr(str(entries[n])) for n in missing if n in entries]
        what = f" ({', '.join(odd)}: not a file)" if odd else ""
        raise InvalidParameterError(
            f"--acoustic-model {text!r}{what}: expected a folder with pocketsphinx's means and "
            f"variances (as adapt.py writes), or 'none' for pocketsphinx's own model"
        )
    check_model_files(entries)
    return path


def _kaldi_error(text: str) -> str:
    """The first sentence of Kaldi's first ``ERROR (...)`` line in ``text``, or ""."""
    for line in text.splitlines():
        found = re.match(r"\s*ERROR \(.*?:\d+\)\s*(.*)", line)  # (VoskAPI:Model():model.cc:122)
        if found and found.group(1).strip():
            return found.group(1).strip().split(". ")[0].rstrip(".")
    return ""


def make_recognizer(
    engine: str = "pocketsphinx",
    vosk_model: str | os.PathLike | None = None,
    *,
    letters: str = "both",
    acoustic_model: str | os.PathLike | None = ADAPTED_MODEL,
    second_opinion: bool = True,
    net_opinion: bool = False,
) -> Recognizer:
    """The recognizer for ``engine``: "pocketsphinx", "vosk" (model from ``vosk_model`` or
    ``$VOSK_MODEL_PATH``) or "auto" (vosk when a model is configured, else pocketsphinx).
    pocketsphinx loads ``acoustic_model`` (default: adapted to the benchmark's tuning speakers;
    None: pocketsphinx's own, trained on recorded speech) and asks Moonshine for a second
    opinion unless ``second_opinion`` is False, and the command network for a third where
    ``net_opinion``.

    vosk asked for by name and not usable (no model configured, a missing or broken directory,
    not an English model, vosk not installed) raises
    :class:`~perturb_robot.hardware.speech.errors.RecognizerError` naming what is missing and
    where to get a model: asked for, it is never silently replaced. With "auto", a configured
    model that cannot be used gives a warning saying why, and the pocketsphinx recognizer
    returned carries the same text in ``fallback_reason``."""
    if engine not in ENGINES:
        raise InvalidParameterError(f"engine {engine!r}: expected one of {ENGINES}")
    if engine in ("pocketsphinx", "commandnet") and vosk_model:
        raise RecognizerError(
            f"vosk model {str(vosk_model)!r} given with engine {engine!r}, which does not "
            "read it: use engine 'vosk' (or 'auto'), or leave the vosk model out"
        )
    if engine == "commandnet":
        return CommandNetRecognizer(acoustic_model=acoustic_model)
    model = vosk_model or os.environ.get(VOSK_MODEL_ENV) or None
    if engine == "pocketsphinx" or (engine == "auto" and model is None):
        return PocketsphinxRecognizer(
            letters=letters,
            model=acoustic_model,
            second_opinion=second_opinion,
            net_opinion=net_opinion,
        )
    if model is None:
        raise RecognizerError(
            f"--engine vosk needs a vosk model directory, none given: {VOSK_MODEL_HINT}"
        )
    try:
        return VoskRecognizer(model)
    except RecognizerError as e:
        if engine == "vosk":
            raise RecognizerError(f"{e}; {VOSK_MODEL_HINT}") from e
        reason = str(e)
    message = f"{reason}; falling back to pocketsphinx"
    warnings.warn(message, RecognizerFallbackWarning, stacklevel=2)
    recognizer = PocketsphinxRecognizer(
        letters=letters,
        model=acoustic_model,
        second_opinion=second_opinion,
        net_opinion=net_opinion,
    )
    recognizer.fallback_reason = message
    return recognizer
