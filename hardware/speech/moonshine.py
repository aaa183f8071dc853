"""A second opinion on a command: Moonshine tiny-en (an English encoder-decoder trained on recorded
speech, run with onnxruntime) decoding only sentences of the command language.

Its decoder writes text a token at a time. Here every token it may write must continue a sentence
of the language (:func:`sentence_trie`, every form of ``commands.FORMS`` expanded: 81,849
sentences), so its answer is always a command: a beam search over those continuations (``beam``
hypotheses a step), each finished sentence scored by its log-probability per token (a length
bias otherwise favours "okay" and "no"); the search stops when no hypothesis left scores as well
per token as the best finished one. Words are written as the model writes them: with a
leading space, lower-case or capitalized, a fire letter upper-case only, "I" for "i" and
"I'll" for "i will"; a sentence may end with a full stop.

It is a second opinion, not an engine of its own: alone it hears the synthetic voices worse than
the adapted pocketsphinx model (the tuning folds, no threshold: 49.6 / 55.6 % of commands right
against 73.3 / 73.3 %), but where the two agree they are rarely wrong (of 115 / 110 agreements
4 / 0 wrong commands and 4 / 4 non-commands; ``hardware/speech/README.md``). The weights are
the tiny-en files that moonshine-voice 0.1.0 ships in its wheel (later releases download them);
:func:`model_dir` finds them.
"""

from __future__ import annotations

import importlib.util
import json
import os
import select
import struct
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np

from perturb_robot.errors import check_positive_int
from perturb_robot.hardware.speech.commands import END, sentence_trie
from perturb_robot.hardware.speech.errors import RecognizerError

MODEL_FILES = ("encoder_model.ort", "decoder_model_merged.ort", "tokenizer.bin")
MOONSHINE_HINT = (
    "pip install 'moonshine-voice==0.1.0' onnxruntime (0.1.0 carries the weights), "
    "or --second-opinion none for pocketsphinx alone"
)
BEAM = 3  # hypotheses kept per decoder step (tuning half: 2, 3, 4 and 8 tried)
MAX_TOKENS = 40  # the longest sentence is 20 tokens with its end
BOS, EOS = 1, 2  # the decoder's start and end tokens
#: The shortest audio the encoder takes: its convolutions (kernel 127 stride 64, 7 stride 3,
#: 3 stride 2) need 127 + 12 · 64 samples (56 ms); shorter audio holds no sentence.
MIN_SAMPLES = 895
DECODER_INPUTS = ("input_ids", "encoder_hidden_states", "use_cache_branch")
SPACE = "\u2581"  # the tokenizer's word-start mark


def model_dir() -> Path:
    """The folder of tiny-en's files inside the installed moonshine-voice package."""
    spec = importlib.util.find_spec("moonshine_voice")
    if spec is None or not spec.submodule_search_locations:
        raise RecognizerError(f"moonshine-voice is not installed: {MOONSHINE_HINT}")
    return _check_folder(Path(next(iter(spec.submodule_search_locations))) / "assets" / "tiny-en")


def _check_folder(folder: Path) -> Path:
    missing = [f for f in MODEL_FILES if not (folder / f).is_file()]
    if missing:
        raise RecognizerError(
            f"moonshine model folder {str(folder)!r} has no {', '.join(missing)}: {MOONSHINE_HINT}"
        )
    return folder


def read_tokens(path: Path) -> list[bytes]:
    """tokenizer.bin: each token's UTF-8 bytes after a one-byte length, in id order."""
    data, out, i = path.read_bytes(), [], 0
    while i < len(data):
        n = data[i]
        out.append(data[i + 1 : i + 1 + n])
        i += 1 + n
    return out


class MoonshineCommands:
    """tiny-en restricted to the command language: :meth:`decode` gives the words of the most
    likely command sentence for 16 kHz int16 audio."""

    def __init__(self, folder: str | Path | None = None, *, beam: int = BEAM) -> None:
        try:
            import onnxruntime as ort
        except ImportError as e:
            raise RecognizerError(f"onnxruntime is missing ({e}): {MOONSHINE_HINT}") from e
        self.folder = _check_folder(Path(folder)) if folder is not None else model_dir()
        self.beam = check_positive_int("beam", beam)
        options = ort.SessionOptions()
        options.intra_op_num_threads = options.inter_op_num_threads = 1
        options.log_severity_level = 3
        try:
            self._encoder = ort.InferenceSession(str(self.folder / MODEL_FILES[0]), options)
            self._decoder = ort.InferenceSession(str(self.folder / MODEL_FILES[1]), options)
        except Exception as e:  # onnxruntime raises its own exception types
            raise RecognizerError(f"moonshine model {str(self.folder)!r}: {e}") from e
        self._outputs = [o.name.replace("present", "past_key_values") for o in
                         self._decoder.get_outputs()[1:]]  # fmt: skip
        inputs = {i.name: i.shape for i in self._decoder.get_inputs()}
        # as the model has them (tiny-en and base-en differ): the caches' shapes (hypotheses,
        # heads, length, head size), and whether the encoder and the decoder take the mask
        self._past = {k: v for k, v in inputs.items() if k.startswith("past_key_values.")}
        encoder_inputs = {i.name for i in self._encoder.get_inputs()}
        if (
            "input_values" not in encoder_inputs
            or any(k not in inputs for k in DECODER_INPUTS)
            or not self._past
            or not all(isinstance(v[1], int) and isinstance(v[3], int) for v in self._past.values())
        ):
            raise RecognizerError(
                f"moonshine model {str(self.folder)!r}: its encoder takes "
                f"{', '.join(sorted(encoder_inputs))} and its decoder {', '.join(sorted(inputs))}:"
                f" expected Moonshine's (input_values; {', '.join(DECODER_INPUTS)} and caches "
                "past_key_values.N.* of fixed heads and head size)"
            )
        self._encoder_mask = "attention_mask" in encoder_inputs
        self._decoder_mask = "encoder_attention_mask" in inputs
        tokens = read_tokens(self.folder / MODEL_FILES[2])
        self._ids = {t: k for k, t in enumerate(tokens)}
        if b"." not in self._ids or len(tokens) <= max(BOS, EOS):
            raise RecognizerError(
                f"moonshine model {str(self.folder)!r}: {MODEL_FILES[2]} holds {len(tokens)} "
                "tokens and no '.': expected Moonshine's tokenizer"
            )
        self._dot = self._ids[b"."]
        self._options: dict[int, list] = {}

    def _tokenize(self, text: str) -> tuple[int, ...]:
        """Longest pieces first (the words here are whole tokens or two)."""
        s, out, i = text.replace(" ", SPACE).encode(), [], 0
        while i < len(s):
            j = next(j for j in range(min(len(s), i + 32), i, -1) if s[i:j] in self._ids)
            out.append(self._ids[s[i:j]])
            i = j
        return tuple(out)

    def _spellings(self, word: str) -> set[tuple[int, ...]]:
        if len(word) == 1:  # "I"; a fire letter upper-case only ("take a nap" is no fire A)
            forms = {word.upper()}
        else:
            forms = {word, word.capitalize()}
        return {self._tokenize(" " + f) for f in forms}

    def _next(self, node: dict) -> list:
        """(tokens, node after, words) for every word that may come next at ``node``."""
        key = id(node)
        if key not in self._options:
            out: list[tuple[tuple[int, ...], dict, tuple[str, ...]]] = []
            for w, child in node.items():
                if w == END:
                    continue
                out += [(t, child, (w,)) for t in self._spellings(w)]
                if w == "i" and "will" in child:
                    out.append((self._tokenize(" I'll"), child["will"], ("i", "will")))
            self._options[key] = out
        return self._options[key]

    def _step(self, hidden, mask, ids, past, cross):
        """One decoder step for every hypothesis: log-probabilities of the next token and the
        self-attention cache. ``cross``: the cross-attention cache for this many hypotheses
        (None at the first step, which computes it)."""
        feed = {  # the audio's states once: after the first step only the caches read them
            "input_ids": ids,
            "encoder_hidden_states": hidden,
            "use_cache_branch": np.array([cross is not None]),
            **past,
            **(cross or {}),
        }
        if self._decoder_mask:
            feed["encoder_attention_mask"] = mask
        logits, *present = self._decoder.run(None, feed)
        new = dict(zip(self._outputs, present, strict=True))
        z = logits[:, -1, :]
        z = z - z.max(axis=1, keepdims=True)
        return z - np.log(np.exp(z).sum(axis=1, keepdims=True)), new

    def decode(self, audio: np.ndarray) -> str:
        """The words of the best command sentence for ``audio`` ("" for none, and for audio
        shorter than :data:`MIN_SAMPLES`)."""
        if np.size(audio) < MIN_SAMPLES:
            return ""
        x = (np.asarray(audio, dtype=np.float32) / 32768.0)[None, :]
        mask = np.ones(x.shape, dtype=np.int64)
        audio_in = {"input_values": x, **({"attention_mask": mask} if self._encoder_mask else {})}
        hidden = self._encoder.run(None, audio_in)[0]
        past = {
            k: np.zeros((0, shape[1], 1, shape[3]), np.float32) for k, shape in self._past.items()
        }
        one: dict = {}  # the cross-attention cache of one hypothesis (from the first step)
        cross: dict[int, dict] = {}  # ... repeated for as many hypotheses, as they are needed
        root, dot_end = sentence_trie(), {END: True}
        # a hypothesis: score, trie node, words, the spellings it is inside (or None), last token
        hyps: list[tuple] = [(0.0, root, (), None, BOS)]
        best: tuple[float, tuple] | None = None  # the best finished: score per token, words
        for n in range(1, MAX_TOKENS + 1):
            ids = np.array([[h[4]] for h in hyps], dtype=np.int64)
            if n > 1 and len(ids) not in cross:
                cross[len(ids)] = {k: np.repeat(v, len(ids), axis=0) for k, v in one.items()}
            logp, new = self._step(hidden, mask, ids, past, cross[len(ids)] if n > 1 else None)
            if n == 1:
                one = {k: v for k, v in new.items() if ".encoder." in k}
            past = {k: v for k, v in new.items() if ".decoder." in k}
            grown: list[tuple] = []
            for k, (score, node, words, inside, _) in enumerate(hyps):
                row = logp[k]
                if inside is None:
                    if END in node:
                        finished = ((score + row[EOS]) / n, words)
                        best = finished if best is None else max(best, finished)
                        if node is not dot_end:
                            grown.append(
                                (score + row[self._dot], dot_end, words, None, self._dot, k)
                            )
                    if node is dot_end:
                        continue
                    inside = self._next(node)
                by_token: dict[int, list] = {}
                for toks, child, ws in inside:
                    by_token.setdefault(toks[0], []).append((toks[1:], child, ws))
                for t, rests in by_token.items():
                    s = score + row[t]
                    grown += [(s, c, words + ws, None, t, k) for r, c, ws in rests if not r]
                    if any(r for r, _, _ in rests):
                        grown.append((s, node, words, [x for x in rests if x[0]], t, k))
            if not grown:
                break
            grown.sort(key=lambda g: -g[0])
            grown = grown[: self.beam]
            if best is not None and grown[0][0] / (n + 1) < best[0]:
                break  # no hypothesis left scores as well per token as a finished one
            keep = np.array([g[5] for g in grown])
            past = {k: v[keep] for k, v in past.items()}  # the self-attention cache
            hyps = [g[:5] for g in grown]
        return " ".join(best[1]) if best is not None else ""


def _reply(out, message: dict) -> None:
    out.write((json.dumps(message) + "\n").encode())
    out.flush()


def serve(beam: int = BEAM) -> None:
    """The worker (``python -m perturb_robot.hardware.speech.moonshine``): load the model, run
    it once, and reply ``{"ready": true}`` or ``{"error": ...}``; then, for each request on
    standard input (an 8-byte key, a 4-byte sample count, the int16 samples), one line
    ``{"key": k, "words": ...}``."""
    inp, out = sys.stdin.buffer, sys.stdout.buffer
    try:
        decoder = MoonshineCommands(beam=beam)
        decoder.decode(np.zeros(8000, np.int16))  # onnxruntime's first run is slow
    except RecognizerError as e:
        _reply(out, {"error": str(e)})
        return
    _reply(out, {"ready": True})
    while len(head := inp.read(12)) == 12:
        key, n = struct.unpack("<QI", head)
        audio = np.frombuffer(inp.read(2 * n), dtype="<i2")
        try:
            _reply(out, {"key": key, "words": decoder.decode(audio)})
        except Exception as e:  # sent back, raised there
            _reply(out, {"key": key, "error": f"moonshine: {e}"})


class MoonshineProcess:
    """:class:`MoonshineCommands` in a process of its own, so that it runs beside pocketsphinx
    without sharing the interpreter lock (in a thread the two took as long as both in turn:
    each decoder step waited for the lock). :meth:`send` an utterance, then :meth:`receive`
    its words, or leave them: replies nobody waits for are read and dropped at the next
    :meth:`send`. ``lock`` keeps one caller's pair together."""

    def __init__(self, beam: int = BEAM) -> None:
        self._proc = subprocess.Popen(
            [sys.executable, "-m", __name__, str(beam)],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL,
            bufsize=0,
        )
        self.lock = threading.Lock()
        self._sent = 0
        self._buffer = b""
        reply = self._recv(block=True)
        if reply is None or "error" in reply:
            raise RecognizerError(reply["error"] if reply else "the moonshine process stopped")

    @property
    def alive(self) -> bool:
        return self._proc.poll() is None

    def _stopped(self, why: object = None) -> RecognizerError:
        code = self._proc.poll()
        detail = f"exit {code}" if why is None else f"{why}; exit {code}"
        return RecognizerError(f"the moonshine process stopped ({detail}): {MOONSHINE_HINT}")

    def _recv(self, block: bool) -> dict | None:
        """The next reply line (None: none has come, when not ``block``)."""
        assert self._proc.stdout is not None
        fd = self._proc.stdout.fileno()
        while b"\n" not in self._buffer:
            if not block and not select.select([fd], [], [], 0)[0]:
                return None
            chunk = os.read(fd, 1 << 16)
            if not chunk:
                raise self._stopped()
            self._buffer += chunk
        line, self._buffer = self._buffer.split(b"\n", 1)
        return json.loads(line)

    def send(self, audio: np.ndarray) -> int:
        """Start decoding ``audio`` (16 kHz int16); returns the key to :meth:`receive` with."""
        assert self._proc.stdin is not None
        while self._recv(block=False) is not None:  # answers nobody waited for
            pass
        a = np.ascontiguousarray(audio, dtype="<i2")
        self._sent += 1
        data = memoryview(struct.pack("<QI", self._sent, len(a)) + a.tobytes())
        try:
            while data:
                data = data[self._proc.stdin.write(data) or 0 :]
        except OSError as e:
            raise self._stopped(e) from e
        return self._sent

    def receive(self, key: int) -> str:
        """The words for request ``key`` (replies to earlier, abandoned requests skipped)."""
        while True:
            reply = self._recv(block=True)
            assert reply is not None
            if reply.get("key") == key:
                if "error" in reply:
                    raise RecognizerError(reply["error"])
                return reply["words"]

    def close(self) -> None:
        if self._proc.stdin is not None:
            self._proc.stdin.close()
        self._proc.wait(timeout=10)


_SHARED: dict[int, MoonshineProcess] = {}
_SHARED_LOCK = threading.Lock()


def shared() -> MoonshineProcess:
    """One worker per process, shared by its recognizers, who ask for it at each use: a forked
    child gets its own (the parent's pipes are not its to use), and a worker that stopped is
    replaced."""
    pid = os.getpid()
    with _SHARED_LOCK:
        if pid not in _SHARED or not _SHARED[pid].alive:  # a stopped worker is started again
            _SHARED.clear()
            _SHARED[pid] = MoonshineProcess()
        return _SHARED[pid]


if __name__ == "__main__":
    serve(int(sys.argv[1]) if len(sys.argv) > 1 else BEAM)
