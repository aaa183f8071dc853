"""A third opinion: a small word-level CTC network trained on the tuning speakers.

The network reads 40 log-mel bands every 10 ms (each band less its mean over the utterance),
stacks pairs of frames (20 ms), and passes them through :data:`BLOCKS` residual blocks of
dilated 1-D convolutions; for every 20 ms it gives log-probabilities over the words of the
command language, a CTC blank and :data:`OTHER` (any word outside the language, trained on
everyday sentences). It was trained by
:mod:`~perturb_robot.hardware.speech.train_commandnet` on synthetic voices of the benchmark's
tuning half only (a model of *these* synthesizers, not of people).

Decoding is held to the language: the exact best CTC path (Viterbi) through the language's
word graph (:func:`word_graph`: the sentence trie with equal subtrees merged) against the best
path with no constraint at all. Their difference over the utterance, the **gap** (nats, ≥ 0),
is how much the best command costs against whatever the network heard (the recognizer's rule
reads it: ``recognizer.NET_MAX_GAP``). Inference is numpy only (a few ms per utterance).
"""

from __future__ import annotations

import json
import re
import zipfile
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from perturb_robot._jit import njit
from perturb_robot.errors import InvalidParameterError
from perturb_robot.hardware.speech import grammar
from perturb_robot.hardware.speech.audio import SAMPLE_RATE, check_audio
from perturb_robot.hardware.speech.commands import CONTRACTIONS, END, sentence_trie
from perturb_robot.hardware.speech.errors import RecognizerError

N_MELS = 40
FRAME = 400  # 25 ms analysis window
HOP = 160  # 10 ms
N_FFT = 512
STACK = 2  # frames stacked per network step (20 ms)
BLOCKS = (1, 2, 4, 8, 16, 1, 2, 4)  # the dilations of the residual blocks (3 s of context)
KERNEL = 5
BLANK = "<blank>"
OTHER = "<other>"  # any word outside the language
WEIGHTS = Path(__file__).with_name("commandnet") / "weights.npz"


@lru_cache(maxsize=1)
def vocabulary() -> tuple[str, ...]:
    """The network's outputs: blank, the language's words (sorted), :data:`OTHER`."""
    return (BLANK, *grammar.vocabulary(), OTHER)


def label_words(text: str) -> list[str]:
    """The words of a sentence as the network is taught them: contractions expanded, a
    lower-case "a" (the article) and every word outside the language :data:`OTHER`, runs of
    :data:`OTHER` merged."""
    vocab = set(vocabulary())
    out: list[str] = []
    for raw in re.findall(r"[A-Za-z']+", text.replace("\u2019", "'")):
        low = raw.lower()
        words = CONTRACTIONS.get(low, low).split()
        for w in words:
            w = OTHER if (raw == "a" or w not in vocab) else w
            if not (w == OTHER and out and out[-1] == OTHER):
                out.append(w)
    return out


@lru_cache(maxsize=64)
def _mel_filters(warp: float = 1.0) -> np.ndarray:
    """The mel filterbank; ``warp`` ≠ 1 is vocal tract length perturbation (VTLP, Jaitly &
    Hinton 2013): frequency f is heard at ``warp`` · f, piecewise linear above 4.8 kHz so that
    the band's top stays put (a longer or shorter vocal tract; training only)."""

    def mel(f):
        return 2595.0 * np.log10(1.0 + np.asarray(f) / 700.0)

    def hz(m):
        return 700.0 * (10 ** (np.asarray(m) / 2595.0) - 1.0)

    edges = hz(np.linspace(mel(64.0), mel(7600.0), N_MELS + 2))
    bins = np.fft.rfftfreq(N_FFT, 1.0 / SAMPLE_RATE)
    if warp != 1.0:
        bins = vtlp(bins, warp)
    fb = np.zeros((N_MELS, len(bins)))
    for i in range(N_MELS):
        lo, mid, hi = edges[i : i + 3]
        fb[i] = np.clip(np.minimum((bins - lo) / (mid - lo), (hi - bins) / (hi - mid)), 0, None)
    return fb.astype(np.float32)


VTLP_BOUNDARY = 4800.0  # Hz: warped frequencies stay linear (warp · f) up to it


def vtlp(f: np.ndarray, warp: float) -> np.ndarray:
    """Frequencies ``f`` (Hz) as a vocal tract ``warp`` times shorter hears them: ``warp`` · f
    up to a boundary, then linear to the Nyquist frequency (which maps to itself)."""
    nyquist = SAMPLE_RATE / 2
    b = VTLP_BOUNDARY * min(warp, 1.0) / warp
    high = nyquist - (nyquist - warp * b) * (nyquist - f) / (nyquist - b)
    return np.where(f <= b, warp * f, high)


@lru_cache(maxsize=1)
def _window() -> np.ndarray:
    return np.hanning(FRAME).astype(np.float32)


def features(audio: np.ndarray, warp: float = 1.0) -> np.ndarray:
    """(frames, :data:`N_MELS`) log-mel energies of 16 kHz int16 ``audio``, each band less its
    mean over the utterance (empty for audio shorter than one window); ``warp``: VTLP
    (:func:`_mel_filters`, training only)."""
    x = np.asarray(audio, dtype=np.float32)
    n = 1 + (len(x) - FRAME) // HOP if len(x) >= FRAME else 0
    if n == 0:
        return np.zeros((0, N_MELS), np.float32)
    idx = np.arange(FRAME)[None, :] + HOP * np.arange(n)[:, None]
    frames = x[idx] * _window()
    power = np.abs(np.fft.rfft(frames, N_FFT)) ** 2
    logmel = np.log(power @ _mel_filters(warp).T + 1.0)
    return (logmel - logmel.mean(axis=0, keepdims=True)).astype(np.float32)


def stack(f: np.ndarray) -> np.ndarray:
    """Pairs of frames side by side (the last odd frame dropped)."""
    n = len(f) // STACK
    return f[: n * STACK].reshape(n, STACK * f.shape[1])


# -- the network ------------------------------------------------------------------------------


def _layer_norm(x: np.ndarray, g: np.ndarray, b: np.ndarray) -> np.ndarray:
    m = x.mean(axis=-1, keepdims=True)
    v = ((x - m) ** 2).mean(axis=-1, keepdims=True)
    return (x - m) / np.sqrt(v + 1e-5) * g + b


def _conv(x: np.ndarray, w: np.ndarray, b: np.ndarray, dilation: int) -> np.ndarray:
    """'Same' 1-D convolution of (T, C) by (KERNEL, C, C') with ``dilation``."""
    k = w.shape[0]
    pad = dilation * (k // 2)
    xp = np.pad(x, ((pad, pad), (0, 0)))
    out = np.broadcast_to(b, (len(x), w.shape[2])).copy()
    for j in range(k):
        out += xp[j * dilation : j * dilation + len(x)] @ w[j]
    return out


def forward(
    params: dict[str, np.ndarray], x: np.ndarray, blocks: tuple[int, ...] = BLOCKS
) -> np.ndarray:
    """(steps, vocabulary) log-probabilities for stacked, scaled features ``x`` through
    residual blocks of dilations ``blocks``."""
    h = x @ params["in_w"] + params["in_b"]
    for i, d in enumerate(blocks):
        y = np.maximum(_layer_norm(h, params[f"ln{i}_g"], params[f"ln{i}_b"]), 0.0)
        h = h + _conv(y, params[f"conv{i}_w"], params[f"conv{i}_b"], d)
    h = _layer_norm(h, params["out_ln_g"], params["out_ln_b"])
    z = h @ params["out_w"] + params["out_b"]
    z = z - z.max(axis=1, keepdims=True)
    return z - np.log(np.exp(z).sum(axis=1, keepdims=True))


# -- the language as a word graph -------------------------------------------------------------


@dataclass(frozen=True)
class WordGraph:
    """The language as a DFA over words: edge ``k`` goes from ``src[k]`` to ``dst[k]`` with
    word index ``word[k]``; state 0 is the start; ``final`` marks where a sentence may end."""

    src: np.ndarray
    dst: np.ndarray
    word: np.ndarray
    final: np.ndarray
    words: tuple[str, ...]


@lru_cache(maxsize=1)
def word_graph() -> WordGraph:
    """The sentence trie with equal subtrees merged (a minimal DFA of the finite language)."""
    vocab = vocabulary()
    index = {w: k for k, w in enumerate(vocab)}
    ids: dict[tuple, int] = {}
    edges: list[tuple[int, int, int]] = []
    finals: list[bool] = []

    def visit(node: dict) -> int:
        children = tuple(sorted((w, visit(c)) for w, c in node.items() if w != END))
        key = (END in node, children)
        if key not in ids:
            ids[key] = len(finals)
            finals.append(END in node)
            edges.extend((ids[key], index[w], c) for w, c in children)
        return ids[key]

    root = visit(sentence_trie())
    # renumber so that the start is 0
    order = [root] + [s for s in range(len(finals)) if s != root]
    new = {s: k for k, s in enumerate(order)}
    src = np.array([new[s] for s, _, _ in edges])
    word = np.array([w for _, w, _ in edges])
    dst = np.array([new[d] for _, _, d in edges])
    for s in range(len(finals)):  # CTC needs a blank between equal words: none here
        into = set(word[dst == s])
        out = set(word[src == s])
        assert not (into & out), f"a word may follow itself at state {s}"
    final = np.array([finals[s] for s in order])
    return WordGraph(src, dst, word, final, vocab)


@njit
def _viterbi(logp, src, dst, word, final):  # pragma: no cover - compiled
    """Forward pass of :func:`best_sentence`: the end (0 blank / 1 saying a word, state or
    edge, score) and the back pointers (blank: -1 stayed, k from edge k; saying: -1 stayed,
    -2 from the blank at its source, k from edge k)."""
    n_t, n_states, n_edges = logp.shape[0], final.shape[0], src.shape[0]
    neg = -np.inf
    blank = np.full(n_states, neg)
    emit = np.full(n_edges, neg)
    back_blank = np.zeros((n_t, n_states), np.int32)
    back_emit = np.zeros((n_t, n_edges), np.int32)
    blank[0] = logp[0, 0]
    for k in range(n_edges):
        if src[k] == 0:
            emit[k] = logp[0, word[k]]
    arrive = np.empty(n_states)
    arrive_from = np.empty(n_states, np.int32)
    nb = np.empty(n_states)
    ne = np.empty(n_edges)
    for t in range(1, n_t):
        arrive[:] = neg
        arrive_from[:] = -1
        for k in range(n_edges):  # the best arrival at each state over a word still said
            if emit[k] > arrive[dst[k]]:
                arrive[dst[k]] = emit[k]
                arrive_from[dst[k]] = k
        for s in range(n_states):
            if blank[s] >= arrive[s]:
                nb[s] = blank[s] + logp[t, 0]
                back_blank[t, s] = -1
            else:
                nb[s] = arrive[s] + logp[t, 0]
                back_blank[t, s] = arrive_from[s]
        for k in range(n_edges):
            best, how = emit[k], -1
            if blank[src[k]] > best:
                best, how = blank[src[k]], -2
            if arrive[src[k]] > best:
                best, how = arrive[src[k]], arrive_from[src[k]]
            ne[k] = best + logp[t, word[k]]
            back_emit[t, k] = how
        blank[:] = nb
        emit[:] = ne
    where, at, score = 0, -1, neg
    for s in range(n_states):
        if final[s] and blank[s] > score:
            where, at, score = 0, s, blank[s]
    for k in range(n_edges):
        if final[dst[k]] and emit[k] > score:
            where, at, score = 1, k, emit[k]
    return where, at, score, back_blank, back_emit


def best_sentence(logp: np.ndarray) -> tuple[list[str], float]:
    """The exact best CTC path through :func:`word_graph` for (steps, vocabulary)
    log-probabilities: its words and its log-probability (−inf for no steps)."""
    g = word_graph()
    logp = np.asarray(logp, dtype=np.float64)
    if logp.ndim != 2 or logp.shape[1] != len(g.words):
        raise InvalidParameterError(
            f"log-probabilities of shape {logp.shape}: expected (steps, {len(g.words)})"
        )
    if len(logp) == 0:
        return [], -np.inf
    where, at, score, back_blank, back_emit = _viterbi(
        np.ascontiguousarray(logp), g.src, g.dst, g.word, g.final
    )
    if at < 0:
        return [], -np.inf
    words: list[str] = []
    for t in range(len(logp) - 1, 0, -1):
        if where == 0:
            k = back_blank[t, at]
            if k >= 0:
                where, at = 1, int(k)
        else:
            k = back_emit[t, at]
            if k == -2:
                words.append(g.words[g.word[at]])
                where, at = 0, int(g.src[at])
            elif k >= 0:
                words.append(g.words[g.word[at]])
                at = int(k)
    if where == 1:
        words.append(g.words[g.word[at]])
    return words[::-1], float(score)


@dataclass(frozen=True)
class Heard:
    """The network's best command sentence for an utterance, the best path's log-probability
    with no constraint, the gap between the two (nats), and ``other``: the highest probability
    it gave :data:`OTHER` at any step (that some word outside the language was said there)."""

    words: list[str]
    score: float
    free: float
    free_words: list[str]
    other: float

    @property
    def gap(self) -> float:
        """(≥ 0: the free path is the best path; rounding below 0 is taken as 0)"""
        return max(0.0, self.free - self.score)


def free_path(logp: np.ndarray) -> tuple[list[str], float]:
    """The best path with no constraint: its collapsed words and log-probability."""
    vocab = vocabulary()
    best = logp.argmax(axis=1)
    words = [vocab[k] for i, k in enumerate(best) if k != 0 and (i == 0 or best[i - 1] != k)]
    return words, float(logp.max(axis=1).sum())


class CommandNet:
    """The trained network: :meth:`hear` gives the best command sentence for 16 kHz int16
    audio, with its gap."""

    def __init__(self, path: str | Path | None = None) -> None:
        self.path = Path(path) if path is not None else WEIGHTS
        where = f"command network {str(self.path)!r}"
        try:
            loaded = np.load(self.path, allow_pickle=False)
            if not isinstance(loaded, np.lib.npyio.NpzFile):  # an .npy file: one array
                raise ValueError("one array, not an archive")
            with loaded as z:
                self.params = {k: z[k].astype(np.float32) for k in z.files if k != "meta"}
                meta = json.loads(bytes(z["meta"]).decode())
        except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as e:
            raise RecognizerError(f"{where}: {e} (expected an .npz train_commandnet wrote)") from e
        said = meta.get("vocabulary") if isinstance(meta, dict) else None
        if not isinstance(said, list) or tuple(said) != vocabulary():
            raise RecognizerError(
                f"{where} was trained on another vocabulary than the command language's: train "
                "it again (python -m perturb_robot.hardware.speech.train_commandnet)"
            )
        scale = meta.get("feature_scale")
        if isinstance(scale, bool) or not isinstance(scale, int | float) or not 0 < scale < 1e6:
            raise RecognizerError(f"{where}: feature_scale {scale!r}: expected a positive number")
        blocks = meta.get("blocks", list(BLOCKS))
        if not (isinstance(blocks, list) and blocks and len(blocks) <= 32
                and all(type(d) is int and 1 <= d <= 64 for d in blocks)):  # fmt: skip
            raise RecognizerError(f"{where}: blocks {blocks!r}: expected a list of dilations 1-64")
        self.blocks = tuple(blocks)
        if "in_w" in self.params and self.params["in_w"].ndim != 2:
            raise RecognizerError(
                f"{where}: in_w of shape {self.params['in_w'].shape}: expected a 2-D input layer"
            )
        shapes = self.shapes()
        wrong = [f"{k} {self.params[k].shape if k in self.params else 'missing'} (expected {s})"
                 for k, s in shapes.items()
                 if k not in self.params or self.params[k].shape != s]  # fmt: skip
        wrong += [f"{k} (not a parameter)" for k in self.params if k not in shapes]
        if wrong or not all(np.isfinite(v).all() for v in self.params.values()):
            raise RecognizerError(
                f"{where}: {', '.join(wrong[:3]) or 'non-finite weights'}: expected the "
                f"parameters of this network ({len(self.blocks)} blocks, dilations {blocks})"
            )
        self.meta = meta
        self.scale = np.float32(scale)

    def shapes(self) -> dict[str, tuple[int, ...]]:
        """Every parameter's shape, for the channels of the file's input layer."""
        c = self.params["in_w"].shape[-1] if "in_w" in self.params else 0
        v = len(vocabulary())
        out: dict[str, tuple[int, ...]] = {"in_w": (STACK * N_MELS, c), "in_b": (c,)}
        for i, _ in enumerate(self.blocks):
            out |= {f"ln{i}_g": (c,), f"ln{i}_b": (c,), f"conv{i}_w": (KERNEL, c, c),
                    f"conv{i}_b": (c,)}  # fmt: skip
        return out | {"out_ln_g": (c,), "out_ln_b": (c,), "out_w": (c, v), "out_b": (v,)}

    def log_probs(self, audio: np.ndarray) -> np.ndarray:
        """(steps, vocabulary) log-probabilities for 16 kHz mono int16 ``audio``."""
        x = stack(features(check_audio(audio))) / self.scale
        return forward(self.params, x, self.blocks)

    def hear(self, audio: np.ndarray) -> Heard:
        logp = self.log_probs(audio)
        words, score = best_sentence(logp)
        free_words, free = free_path(logp)
        other = float(np.exp(logp[:, -1].max())) if len(logp) else 0.0  # OTHER is the last
        return Heard(words, score, free, free_words, other)


@lru_cache(maxsize=1)
def shared_net() -> CommandNet:
    """The shipped network, loaded once per process."""
    return CommandNet()
