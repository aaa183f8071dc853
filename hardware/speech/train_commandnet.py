"""Train the command network (:mod:`~perturb_robot.hardware.speech.commandnet`) on the tuning
half: ``python -m perturb_robot.hardware.speech.train_commandnet [--out PATH] [--epochs N]
[--repeats R] [--seed S] [--vtlp W] [--festival-repeats R] [--pico-repeats R]``.

Speakers: the benchmark's tuning half, less its **check speakers** (every fourth of each
program, :func:`~perturb_robot.hardware.speech.benchmark.check_speakers`: the recognizer's rule
is chosen on them; nothing of the held-out half is used), and by default festival's and Pico's
two voices each (``--half festival``, ``--half pico``; RHVoice and MBROLA stay unseen). Each
training speaker says every phrasing of the benchmark in both letter styles ``repeats`` times
(letters and speed drawn, speed 0.75–1.5) and :data:`OTHER_SENTENCES` (everyday sentences and
near-commands such as "take fire golf"; none is one of the benchmark's out-of-grammar
sentences, and they share only common words with those), and :data:`SOUNDS` non-speech sounds
of the benchmark's kinds (drawn from a generator of their own) taught as ``<other>``. Every
epoch hears each utterance with a fresh background: clean (a quarter), or fan noise or babble
(other speakers' everyday sentences) at 0–25 dB SNR, 0.1–0.5 s of it before and after, some
band-limited to 4 kHz (an 8 kHz voice), with time and band masks. CTC loss (optax), Adam, in
JAX on the CPU.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import random
import sys
import tempfile
import time
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import IO, Any

import numpy as np
import scipy.signal

from perturb_robot.errors import InvalidParameterError, PerturbRobotError
from perturb_robot.hardware.speech import benchmark as bm
from perturb_robot.hardware.speech import commandnet as cn
from perturb_robot.hardware.speech import tts
from perturb_robot.hardware.speech.adapt import EVERYDAY
from perturb_robot.hardware.speech.audio import SAMPLE_RATE, active_power
from perturb_robot.hardware.speech.commands import LETTER_STYLES
from perturb_robot.hardware.speech.errors import SpeechError
from perturb_robot.outputs import OutputPathError, check_output, write_atomic
from perturb_robot.parsing import OneLineParser

TRAIN_SEED = 7
# the shipped weights' recipe: each tuning speaker says every phrasing REPEATS times, festival's
# and Pico's two voices each FESTIVAL_REPEATS and PICO_REPEATS times (README: "The third
# network (shipped)")
REPEATS = 5
FESTIVAL_REPEATS = 12
PICO_REPEATS = 12
# the options' upper bounds (every utterance is held in memory while training)
MAX_EPOCHS = 500
MAX_REPEATS = 32
MAX_OTHER_REPEATS = 64  # --festival-repeats, --pico-repeats
CHANNELS = 160
SOUNDS = 360  # non-speech sounds of the benchmark's kinds (other draws), taught as OTHER
SOUND_SEED = 424242  # their generator (the benchmark's sounds are drawn from others)
# said by the training speakers besides the commands: everyday sentences and sentences near the
# language (its words around words outside it); none is a benchmark out-of-grammar sentence, and
# they share only common words with those (the, is, in, for ...)
OTHER_SENTENCES = (
    *EVERYDAY,
    "take fire golf",
    "you take fire hotel",
    "I will take fire kilo",
    "take a seat",
    "I will take a shower",
    "you take the green cup",
    "robot, sing a song",
    "robot, stop moving",
    "I take the train home",
    "we both like music",
    "no idea",
    "yes, of course, later",
    "okay, one more time",
    "both doors are open",
    "I will be right back",
    "you are standing in my way",
    "echo is an old story",
    "alpha and omega",
    "I accept your apology tomorrow",
    "reject the old plan",
    "wait for me at the door",
    "fire the engine up",
    "extinguish the candles on the cake",
    "charlie went to the market",
    "I suggest we have lunch",
    "take it easy",
)


def training_speakers() -> list[bm.Speaker]:
    halves = bm.split(bm.speakers())
    held = set(halves["check"])
    return [s for s in halves["tuning"] if s not in held]


def _said(speakers: Sequence[bm.Speaker], repeats: int, seed: int) -> list[tuple]:
    out = []
    for sp in speakers:
        rng = random.Random(f"{seed}:{sp.name}")
        for _ in range(repeats):
            for p in bm.PHRASINGS:
                for lt in LETTER_STYLES if bm._lettered(p) else ("nato",):
                    text, _ = bm.fill(p, lt, rng)
                    out.append((sp.voice, sp.variant, text, round(rng.uniform(0.75, 1.5), 2)))
        for text in OTHER_SENTENCES:
            out.append((sp.voice, sp.variant, text, round(rng.uniform(0.75, 1.5), 2)))
    return out


def _synth(job: tuple) -> tuple[str, np.ndarray | None]:
    voice, variant, text, speed = job
    try:
        return text, tts.synthesize(text, voice, speed, variant)
    except SpeechError:
        return text, None


def sounds(n: int, bank: Sequence[np.ndarray], seed: int = SOUND_SEED) -> list:
    """``n`` sounds of :data:`benchmark.SOUNDS`' kinds in turn, each labelled ``<kind>`` (its
    label is :data:`commandnet.OTHER`)."""
    rng = np.random.default_rng(seed)
    kinds = [bm.SOUNDS[k % len(bm.SOUNDS)] for k in range(n)]
    return [(f"<{kind}>", bm.sound(kind, rng, bank)) for kind in kinds]


def synthesize_all(jobs: list[tuple], workers: int = 2) -> list[tuple[str, np.ndarray]]:
    out = []
    with ProcessPoolExecutor(workers) as pool:
        for k, (text, audio) in enumerate(pool.map(_synth, jobs, chunksize=16)):
            if audio is not None and len(audio) > cn.FRAME * 4:
                out.append((text, audio))
            if (k + 1) % 500 == 0:
                print(f"synthesized {k + 1}/{len(jobs)}", file=sys.stderr, flush=True)
    return out


# -- what each epoch hears --------------------------------------------------------------------


def augment(speech: np.ndarray, rng: np.random.Generator, bank: Sequence[np.ndarray]) -> np.ndarray:
    """``speech`` as one epoch hears it (module docstring)."""
    x = speech.astype(np.float64) * rng.uniform(0.3, 1.5)
    if rng.random() < 0.15:  # an 8 kHz voice
        x = scipy.signal.resample_poly(scipy.signal.resample_poly(x, 1, 2), 2, 1)[: len(x)]
    pads = [int(rng.uniform(0.1, 0.5) * SAMPLE_RATE) for _ in range(2)]
    x = np.concatenate([np.zeros(pads[0]), x, np.zeros(pads[1])])
    if rng.random() >= 0.25:
        snr = rng.uniform(0.0, 25.0)
        n = bm.fan_noise(len(x), rng) if rng.random() < 0.5 else bm.babble(len(x), bank, rng)
        x = x + n * np.sqrt(active_power(speech) / 10 ** (snr / 10))
    return np.clip(np.round(x), -32768, 32767).astype(np.int16)


def masked(f: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    f = f.copy()
    w = int(rng.integers(0, 7))
    b = int(rng.integers(0, cn.N_MELS - w + 1))
    f[:, b : b + w] = 0.0
    for _ in range(2):
        w = int(rng.integers(0, 11))
        t = int(rng.integers(0, max(1, len(f) - w)))
        f[t : t + w] = 0.0
    return f


def warp(rng: np.random.Generator, vtlp: float) -> float:
    """A VTLP factor in 1 ± ``vtlp`` (steps of 0.01: few filterbanks), 1 when ``vtlp`` is 0."""
    return round(float(rng.uniform(1 - vtlp, 1 + vtlp)), 2) if vtlp else 1.0


def epoch_inputs(
    data: list[tuple[str, np.ndarray]],
    rng: np.random.Generator,
    bank,
    scale: float | None,
    vtlp: float = 0.0,
):
    xs = [
        cn.stack(masked(cn.features(augment(a, rng, bank), warp(rng, vtlp)), rng)) for _, a in data
    ]
    if scale is None:
        scale = float(np.sqrt(np.mean(np.concatenate(xs) ** 2)))
    return [x / scale for x in xs], scale


# -- the network in JAX (the same arithmetic as commandnet.forward) ---------------------------


def init_params(key, n_in: int, n_out: int, channels: int = CHANNELS) -> dict:
    import jax

    keys = iter(jax.random.split(key, 4 + 2 * len(cn.BLOCKS)))
    p = {
        "in_w": jax.random.normal(next(keys), (n_in, channels)) / math.sqrt(n_in),
        "in_b": np.zeros(channels, np.float32),
    }
    for i, _ in enumerate(cn.BLOCKS):
        p[f"ln{i}_g"] = np.ones(channels, np.float32)
        p[f"ln{i}_b"] = np.zeros(channels, np.float32)
        scale = 0.5 / math.sqrt(cn.KERNEL * channels)
        p[f"conv{i}_w"] = jax.random.normal(next(keys), (cn.KERNEL, channels, channels)) * scale
        p[f"conv{i}_b"] = np.zeros(channels, np.float32)
    p["out_ln_g"] = np.ones(channels, np.float32)
    p["out_ln_b"] = np.zeros(channels, np.float32)
    p["out_w"] = jax.random.normal(next(keys), (channels, n_out)) / math.sqrt(channels)
    p["out_b"] = np.zeros(n_out, np.float32)
    return p


def jax_logits(p, x, valid, dropout_key=None, rate: float = 0.0):
    """Logits for a batch ``x`` (B, T, F); ``valid`` (B, T) marks real steps (padding is
    zeroed before every convolution, as numpy's 'same' padding sees it)."""
    import jax
    import jax.numpy as jnp

    def ln(h, g, b):
        m = h.mean(-1, keepdims=True)
        v = ((h - m) ** 2).mean(-1, keepdims=True)
        return (h - m) / jnp.sqrt(v + 1e-5) * g + b

    mask = valid[..., None]
    h = x @ p["in_w"] + p["in_b"]
    for i, d in enumerate(cn.BLOCKS):
        y = jax.nn.relu(ln(h, p[f"ln{i}_g"], p[f"ln{i}_b"])) * mask
        pad = d * (cn.KERNEL // 2)
        yp = jnp.pad(y, ((0, 0), (pad, pad), (0, 0)))
        t = y.shape[1]
        out = p[f"conv{i}_b"] + sum(
            yp[:, j * d : j * d + t] @ p[f"conv{i}_w"][j] for j in range(cn.KERNEL)
        )
        if dropout_key is not None and rate > 0:
            dropout_key, sub = jax.random.split(dropout_key)
            out = out * jax.random.bernoulli(sub, 1 - rate, out.shape) / (1 - rate)
        h = h + out
    h = ln(h, p["out_ln_g"], p["out_ln_b"])
    return h @ p["out_w"] + p["out_b"]


def batches(xs, labels, size: int, rng: np.random.Generator):
    """Padded batches of similar lengths (lengths rounded up to 16 steps: few shapes)."""
    order = np.argsort([len(x) + rng.uniform(0, 8) for x in xs])
    groups = [order[i : i + size] for i in range(0, len(order), size)]
    rng.shuffle(groups)
    max_label = max(len(y) for y in labels)
    for g in groups:
        t = int(math.ceil(max(len(xs[i]) for i in g) / 16) * 16)
        x = np.zeros((size, t, xs[0].shape[1]), np.float32)
        valid = np.zeros((size, t), np.float32)
        y = np.zeros((size, max_label), np.int32)
        ypad = np.ones((size, max_label), np.float32)
        for r, i in enumerate(g):
            x[r, : len(xs[i])] = xs[i]
            valid[r, : len(xs[i])] = 1
            y[r, : len(labels[i])] = labels[i]
            ypad[r, : len(labels[i])] = 0
        yield x, valid, y, ypad, len(g)


def save_weights(out: Path, params: dict, meta: dict) -> Path:
    """Write the network's parameters and ``meta`` to ``out`` (.npz), checked again (the
    training took long) and atomically: an interrupted write leaves the file before it whole.
    Where ``out`` cannot take them, they are written to a new file beside it (or in the
    temporary folder) and the error names it: a trained network is never lost."""
    # (no allow_pickle: numpy 1.26's savez would store it as an array)
    arrays: dict[str, Any] = {k: np.asarray(v, np.float32) for k, v in params.items()}
    arrays["meta"] = np.frombuffer(json.dumps(meta).encode(), np.uint8)

    def write(f: IO[bytes]) -> None:
        np.savez_compressed(f, **arrays)

    try:
        check_output(out, what="--out", kind="network")
        return write_atomic(out, write)
    except OutputPathError as e:
        for folder in (out.parent, Path(tempfile.gettempdir())):
            rescue = None
            try:
                fd, rescue = tempfile.mkstemp(".npz", f"{out.stem}-rescued-", folder)
                with os.fdopen(fd, "wb") as f:
                    write(f)
            except OSError:
                if rescue is not None:
                    Path(rescue).unlink(missing_ok=True)
                continue
            raise OutputPathError(f"{e}; the trained network is kept in {rescue}") from e
        raise


def train(
    out: Path,
    epochs: int = 32,
    repeats: int = REPEATS,
    seed: int = TRAIN_SEED,
    batch_size: int = 32,
    lr: float = 2e-3,
    vtlp: float = 0.0,
    festival_repeats: int = FESTIVAL_REPEATS,
    pico_repeats: int = PICO_REPEATS,
) -> dict:
    t0 = time.time()
    speakers = training_speakers()
    jobs = _said(speakers, repeats, seed)
    # a third and a fourth synthesizer's voices, said more often (two voices each of 45)
    for voice, times in (("festival", festival_repeats), ("pico", pico_repeats)):
        if times:
            more = bm.other_speakers(voice)
            jobs += _said(more, times, seed)
            speakers = [*speakers, *more]
    data = synthesize_all(jobs)
    brng = random.Random(seed)
    bank = [a for t, a in data if t in EVERYDAY]
    bank = brng.sample(bank, min(64, len(bank)))
    data += sounds(SOUNDS, bank)
    index = {w: k for k, w in enumerate(cn.vocabulary())}
    labels = [np.array([index[w] for w in cn.label_words(t)], np.int32) for t, _ in data]
    print(f"{len(data)} utterances of {len(speakers)} speakers in {time.time() - t0:.0f} s",
          file=sys.stderr, flush=True)  # fmt: skip
    rng = np.random.default_rng(seed)
    xs, scale = epoch_inputs(data, rng, bank, None, vtlp)
    import jax  # after the synthesis workers were forked (JAX's threads and fork do not mix)
    import jax.numpy as jnp
    import optax

    params = init_params(jax.random.PRNGKey(seed), xs[0].shape[1], len(cn.vocabulary()))
    steps = epochs * math.ceil(len(xs) / batch_size)
    schedule = optax.warmup_cosine_decay_schedule(0.0, lr, min(300, steps // 10), steps, lr / 50)
    opt = optax.chain(optax.clip_by_global_norm(5.0), optax.adam(schedule))
    state = opt.init(params)

    def loss_fn(p, x, valid, y, ypad, key):
        logits = jax_logits(p, x, valid, key, 0.1)
        per = optax.ctc_loss(logits, 1.0 - valid, y, ypad, blank_id=0)
        real = (valid.sum(1) > 0).astype(jnp.float32)
        return (per * real).sum() / jnp.maximum(real.sum(), 1.0)

    @jax.jit
    def step(p, s, x, valid, y, ypad, key):
        loss, grads = jax.value_and_grad(loss_fn)(p, x, valid, y, ypad, key)
        updates, s = opt.update(grads, s, p)
        return optax.apply_updates(p, updates), s, loss

    key = jax.random.PRNGKey(seed + 1)
    history = []
    for epoch in range(epochs):
        if epoch:  # each later epoch's background from a generator of its own
            xs, _ = epoch_inputs(
                data, np.random.default_rng(seed * 1000 + epoch), bank, scale, vtlp
            )
        losses = []
        for x, valid, y, ypad, _n in batches(xs, labels, batch_size, rng):
            key, sub = jax.random.split(key)
            params, state, loss = step(params, state, x, valid, y, ypad, sub)
            losses.append(float(loss))
        history.append(float(np.mean(losses)))
        print(f"epoch {epoch + 1}/{epochs}: loss {history[-1]:.3f}, {time.time() - t0:.0f} s",
              file=sys.stderr, flush=True)  # fmt: skip
    meta = {
        "vocabulary": list(cn.vocabulary()),
        "feature_scale": scale,
        "channels": CHANNELS,
        "blocks": list(cn.BLOCKS),
        "epochs": epochs,
        "repeats": repeats,
        "seed": seed,
        "vtlp": vtlp,
        "festival_repeats": festival_repeats,
        "pico_repeats": pico_repeats,
        "utterances": len(data),
        "sounds": SOUNDS,
        "speakers": [s.name for s in speakers],
        "loss": history,
        "seconds": round(time.time() - t0, 1),
    }
    save_weights(out, params, meta)
    return meta


def build_parser() -> argparse.ArgumentParser:
    p = OneLineParser(
        prog="python -m perturb_robot.hardware.speech.train_commandnet",
        description="Train the command network on the benchmark's tuning half.",
    )
    p.add_argument(
        "--out",
        default=str(cn.WEIGHTS),
        help="weights file, .npz (default: the shipped one, which the recognizer loads)",
    )
    p.add_argument(
        "--epochs",
        type=int,
        default=32,
        help=f"passes over the data (default 32; 1 to {MAX_EPOCHS})",
    )
    p.add_argument(
        "--repeats",
        type=int,
        default=REPEATS,
        help=f"times each phrasing is said (default {REPEATS}; 1 to {MAX_REPEATS}: all of it is "
        "held in memory)",
    )
    p.add_argument(
        "--seed", type=int, default=TRAIN_SEED, help=f"default {TRAIN_SEED}; 0 to {2**31 - 1}"
    )
    p.add_argument(
        "--vtlp",
        type=float,
        default=0.0,
        help="vocal tract length perturbation: each epoch hears each utterance warped by a "
        "factor in 1 +- VTLP (0 to 0.2; default 0: none)",
    )
    p.add_argument(
        "--festival-repeats",
        type=int,
        default=FESTIVAL_REPEATS,
        metavar="R",
        help="festival's two voices (the benchmark's --half festival) also train, saying "
        f"every phrasing R times (default {FESTIVAL_REPEATS}; 0: not trained on; at most "
        f"{MAX_OTHER_REPEATS})",
    )
    p.add_argument(
        "--pico-repeats",
        type=int,
        default=PICO_REPEATS,
        metavar="R",
        help="Pico's two voices (the benchmark's --half pico) also train, saying every phrasing "
        f"R times (default {PICO_REPEATS}; 0: not trained on; at most {MAX_OTHER_REPEATS})",
    )
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:  # everything checked before the first utterance is synthesized
        for name, high in (("epochs", MAX_EPOCHS), ("repeats", MAX_REPEATS)):
            if not 1 <= getattr(args, name) <= high:
                raise InvalidParameterError(f"--{name} {getattr(args, name)}: expected 1 to {high}")
        for voice in ("festival", "pico"):
            times = getattr(args, f"{voice}_repeats")
            if not 0 <= times <= MAX_OTHER_REPEATS:
                raise InvalidParameterError(
                    f"--{voice}-repeats {times}: expected 0 to {MAX_OTHER_REPEATS}"
                )
            if times:
                try:
                    bm.other_speakers(voice)
                except SpeechError as e:
                    raise InvalidParameterError(f"--{voice}-repeats {times}: {e}") from e
        if not 0 <= args.vtlp <= 0.2:
            raise InvalidParameterError(f"--vtlp {args.vtlp}: expected 0 to 0.2")
        if not 0 <= args.seed < 2**31:
            raise InvalidParameterError(f"--seed {args.seed}: expected 0 to {2**31 - 1}")
        if not args.out.endswith(".npz") or Path(args.out).name == ".npz":
            raise InvalidParameterError(f"--out {args.out!r}: expected a file name ending .npz")
        out = check_output(args.out, what="--out", kind="network")
    except PerturbRobotError as e:
        print(f"train_commandnet: {e}", file=sys.stderr)
        return 2
    try:
        meta = train(
            out,
            args.epochs,
            args.repeats,
            args.seed,
            vtlp=args.vtlp,
            festival_repeats=args.festival_repeats,
            pico_repeats=args.pico_repeats,
        )
    except OutputPathError as e:  # after the training: where the network is kept instead
        print(f"train_commandnet: {e}", file=sys.stderr)
        return 2
    print(json.dumps({k: meta[k] for k in ("utterances", "epochs", "seconds")}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
