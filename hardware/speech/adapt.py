"""Adapting pocketsphinx's US English model to the benchmark's tuning speakers (issue 12).

    python -m perturb_robot.hardware.speech.adapt [--per-speaker N] [--repeats R]
        [--flite-repeats R] [--iterations N] [--no-denoise] [--seed S] [--map DIR|none]
        [--mllr PATH] [--first-speaker K] [--speakers N] [--work DIR]

The acoustic model was trained on recorded American speech; the speakers here are synthetic
(espeak-ng, flite) and mostly British or robotic. Speaker adaptation is the standard remedy:
the tuning half's speakers say the command language and some everyday sentences, the model is
aligned to what they said (SphinxTrain's ``bw``: Baum-Welch counts against the known
transcripts) and its Gaussians re-estimated by MAP (``map_adapt``: every Gaussian moves toward
the data in proportion to how much of it it saw), written to ``--map DIR`` (default: the
model the recognizer loads, :data:`~perturb_robot.hardware.speech.recognizer.ADAPTED_MODEL`)
as the parameter files that replace pocketsphinx's; ``--mllr PATH`` also writes one global
MLLR transform (``mllr_solve``; measured weaker, README). Only tuning speakers are used, so the
held-out half stays unseen; ``--first-speaker K`` leaves out the first K of them too, to compare
methods on tuning speakers the adaptation did not hear. ``--flite-repeats R`` has each flite
speaker say its commands R times (other draws of speed and noise; default
:data:`FLITE_REPEATS`): three flite speakers against 55 espeak-ng ones; ``--iterations N``
collects the counts again with the adapted model and re-estimates from the same prior
(default :data:`MAP_ITERATIONS`). The defaults rebuild the shipped model.

Each utterance is prepared exactly as :class:`~perturb_robot.hardware.speech.recognizer.
PocketsphinxRecognizer` hears it (the benchmark's speeds, padding and noise, the background
subtracted, the same block-wise noise floor:
:meth:`~perturb_robot.hardware.speech.recognizer.PocketsphinxRecognizer.heard_utterance`;
``--no-denoise``: not subtracted, as the first models were built) and normalized by its own
cepstral mean (``-cmn batch``), as the recognizer does.

Needs Debian ``sphinxtrain`` (``bw``, ``map_adapt``, ``mllr_solve``, ``mk_s2sendump``),
``sphinxbase-utils`` (``sphinx_fe``) and ``pocketsphinx`` (``pocketsphinx_mdef_convert``:
SphinxTrain reads text model definitions, pocketsphinx 5 ships a binary one).
"""

from __future__ import annotations

import random
import re
import shutil
import struct
import subprocess
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from perturb_robot.errors import InvalidParameterError
from perturb_robot.hardware.speech import tts
from perturb_robot.hardware.speech.audio import FLOOR_DB, write_wav
from perturb_robot.hardware.speech.errors import SpeechError
from perturb_robot.hardware.speech.model_files import read_sendump_bytes
from perturb_robot.hardware.speech.recognizer import ADAPTED_MODEL
from perturb_robot.parsing import OneLineParser

SPHINXTRAIN = Path("/usr/lib/sphinxtrain")
ADAPT_SEED = 1  # the benchmark measures the tuning half with seed 0: other utterances here
# the shipped recipe, chosen on the two tuning folds (README): flite's three speakers say their
# commands this many times (against 55 espeak-ng speakers), and MAP is iterated this often
FLITE_REPEATS = 4
MAP_ITERATIONS = 2

# everyday sentences said besides the commands, so that the transform is not only the commands'
# words (none is one of the benchmark's out-of-grammar sentences)
EVERYDAY = (
    "the quick brown fox jumps over the lazy dog",
    "please put the red cup on the table",
    "we should meet again next week",
    "it is getting dark outside",
    "can you hear me now",
    "my phone is on the kitchen counter",
    "there are seven apples in the basket",
    "the train leaves at nine thirty",
    "open the window a little",
    "she sells sea shells by the sea shore",
    "how far is the station from here",
    "thank you very much for your help",
    "the water is too cold to swim",
    "he bought a new bicycle yesterday",
    "turn left at the second corner",
    "this room needs more light",
)


def _tool(name: str) -> str:
    for cand in (SPHINXTRAIN / name, shutil.which(name)):
        if cand and Path(cand).is_file():
            return str(cand)
    raise SpeechError(
        f"{name} is missing: apt-get install sphinxtrain sphinxbase-utils pocketsphinx"
    )


def _run(argv: list[str], log: Path) -> None:
    with open(log, "a") as fh:
        fh.write("$ " + " ".join(argv) + "\n")
        fh.flush()
        done = subprocess.run(argv, stdout=fh, stderr=subprocess.STDOUT, check=False)
    if done.returncode != 0:
        raise SpeechError(f"{Path(argv[0]).name} failed (exit {done.returncode}): see {log}")


def model_dir() -> Path:
    from pocketsphinx import get_model_path

    return Path(get_model_path()) / "en-us"


def read_sendump(path: str | Path) -> np.ndarray:
    """The mixture weights of a pocketsphinx ``sendump`` file (8-bit negated logs, base
    1.0001, shifted by ``mixw_shift``) as senone × stream × codeword probabilities (the file
    read by :func:`~perturb_robot.hardware.speech.model_files.read_sendump_bytes`)."""
    path = Path(path)
    header, raw = read_sendump_bytes(path)
    if header.get("cluster_count", 0) != 0:
        raise SpeechError(f"{path}: clustered sendump files are not supported")
    shift = header.get("mixw_shift", 10)
    w = np.power(1.0001, -(raw.astype(np.float64) * (1 << shift)))
    w = w.transpose(2, 0, 1)
    return w / w.sum(axis=2, keepdims=True)


def write_s3(path: str | Path, array: np.ndarray) -> None:
    """A SphinxTrain binary parameter file (3-D float array, native byte order, no
    checksum)."""
    a = np.ascontiguousarray(array, np.float32)
    if a.ndim != 3:
        raise InvalidParameterError(f"array of shape {a.shape}: expected 3-D")
    head = b"s3\nversion 1.0\n"  # a chksum0 line at all means a checksum follows
    pad = (-(len(head) + len(b"endhdr\n"))) % 4
    with open(path, "wb") as fh:
        fh.write(head + b" " * pad + b"endhdr\n")
        fh.write(struct.pack("=i", 0x11223344))
        fh.write(struct.pack("=IIII", *a.shape, a.size))
        fh.write(a.tobytes())


def transcript(text: str) -> str:
    """The words of ``text`` as the pocketsphinx dictionary spells them (letters A–E as
    ``a.`` … ``e.``)."""
    words = re.sub(r"[^a-z' ]+", " ", text.lower()).split()
    return " ".join(f"{w}." if re.fullmatch(r"[a-e]", w) else w for w in words)


def heard(audio: np.ndarray, floor_db: float | None = FLOOR_DB, denoise: bool = True):
    """``audio`` as the recognizer hears it (background subtracted, noise floor added)."""
    from perturb_robot.hardware.speech.recognizer import PocketsphinxRecognizer

    return PocketsphinxRecognizer.heard_utterance(audio, floor_db, denoise)


def _repeats(repeats: int, flite_repeats: int | None) -> int:
    """``flite_repeats`` (default: ``repeats``), both checked."""
    flite = repeats if flite_repeats is None else flite_repeats
    if repeats < 1 or flite < 1:
        raise InvalidParameterError(
            f"repeats={repeats!r}, flite_repeats={flite_repeats!r}: expected >= 1"
        )
    return flite


def utterances(
    per_speaker: int,
    seed: int = ADAPT_SEED,
    speaker_limit: int | None = None,
    first_speaker: int = 0,
    repeats: int = 1,
    flite_repeats: int | None = None,
):
    """(speaker, text, audio) of the adaptation set: the tuning half (its speakers from
    ``first_speaker``, at most ``speaker_limit``), each speaker ``per_speaker`` commands from
    the benchmark's design (its speeds and noise) and two everyday sentences; each espeak-ng
    speaker says its commands ``repeats`` times, each flite one ``flite_repeats`` times
    (default: ``repeats``), the repeats with other draws of letters, speed and noise."""
    from perturb_robot.hardware.speech import benchmark as bm

    flite_repeats = _repeats(repeats, flite_repeats)
    tuning = bm.split(bm.speakers())["tuning"][first_speaker:]
    group = tuning[:speaker_limit]
    items = bm.design(group, per_speaker, seed, oog_per_speaker=0)
    bank = bm.babble_bank()
    nrng = np.random.default_rng(seed)
    said = [(it.speaker, it.text, it.speed, it.snr, it.noise) for it in items]
    for sp in group:
        rng = random.Random(f"{seed}:{sp.name}:everyday")
        for text in rng.sample(EVERYDAY, 2):
            said.append((sp, text, rng.choice(bm.SPEEDS), None, None))
    for r in range(1, max(repeats, flite_repeats)):  # after the rest: R = 1 is unchanged
        again = [sp for sp in group if r < (flite_repeats if sp.voice == "flite" else repeats)]
        for it in bm.design(again, per_speaker, seed + 1000 * r, oog_per_speaker=0):
            said.append((it.speaker, it.text, it.speed, it.snr, it.noise))
    for sp, text, speed, snr, noise in said:
        try:
            speech = tts.synthesize(text, sp.voice, speed, sp.variant)
        except SpeechError:
            continue
        yield sp, text, bm.mix(speech, snr, noise or "fan", nrng, bank)


def _bw(hmm: Path, base: Path, work: Path, wav: Path, name: str, log: Path) -> Path:
    """Baum-Welch counts of the features in ``wav`` against their transcripts under the
    model in ``hmm``, in ``work / name``."""
    acc = work / name
    acc.mkdir(exist_ok=True)
    _run([_tool("bw"), "-hmmdir", str(hmm), "-moddeffn", str(hmm / "mdef.txt"),
          "-ts2cbfn", ".ptm.", "-feat", "1s_c_d_dd", "-svspec", "0-12/13-25/26-38",
          "-cmn", "batch", "-agc", "none", "-dictfn", str(base / "cmudict-en-us.dict"),
          "-fdictfn", str(hmm / "noisedict"), "-ctlfn", str(work / "ids"),
          "-lsnfn", str(work / "transcription"), "-cepdir", str(wav), "-cepext", "mfc",
          "-accumdir", str(acc)], log)  # fmt: skip
    return acc


def _map_adapt(prior: Path, acc: Path, out: Path, mixw: Path, log: Path) -> None:
    """MAP re-estimation of the model in ``prior`` from the counts in ``acc``: means,
    variances and transitions to ``out``, the mixture weights to ``mixw``."""
    _run([_tool("map_adapt"), "-moddeffn", str(prior / "mdef.txt"), "-ts2cbfn", ".ptm.",
          "-meanfn", str(prior / "means"), "-varfn", str(prior / "variances"),
          "-mixwfn", str(prior / "mixture_weights"), "-tmatfn",
          str(prior / "transition_matrices"), "-accumdir", str(acc),
          "-mapmeanfn", str(out / "means"), "-mapvarfn", str(out / "variances"),
          "-mapmixwfn", str(mixw), "-maptmatfn", str(out / "transition_matrices")],
         log)  # fmt: skip


def adapt(
    map_dir: str | Path | None = None,
    per_speaker: int = 31,
    *,
    seed: int = ADAPT_SEED,
    work: str | Path | None = None,
    speaker_limit: int | None = None,
    mllr: str | Path | None = None,
    first_speaker: int = 0,
    repeats: int = 1,
    flite_repeats: int | None = FLITE_REPEATS,
    denoise: bool = True,
    iterations: int = MAP_ITERATIONS,
    progress=None,
) -> dict:
    """From the tuning speakers, a MAP-adapted model in ``map_dir`` (the parameter files
    that replace pocketsphinx's: means, variances, transition_matrices, sendump) and/or a
    global MLLR transform at ``mllr``; returns what was used. ``iterations`` > 1: the counts
    collected again with the adapted model and MAP re-estimated from the same prior (EM
    toward the MAP estimate)."""
    if per_speaker < 1:
        raise InvalidParameterError(f"per_speaker={per_speaker!r}: expected >= 1")
    if map_dir is None and mllr is None:
        raise InvalidParameterError("adapt: nothing to build (expected map_dir and/or mllr)")
    _repeats(repeats, flite_repeats)
    if iterations < 1:
        raise InvalidParameterError(f"iterations={iterations!r}: expected >= 1")
    base = model_dir()
    own_tmp = work is None
    work = Path(tempfile.mkdtemp(prefix="adapt-")) if work is None else Path(work)
    work.mkdir(parents=True, exist_ok=True)
    log = work / "adapt.log"
    try:
        hmm = work / "hmm"
        if hmm.exists():
            shutil.rmtree(hmm)
        shutil.copytree(base / "en-us", hmm)
        _run([_tool("pocketsphinx_mdef_convert"), "-text", str(hmm / "mdef"),
              str(hmm / "mdef.txt")], log)  # fmt: skip
        write_s3(hmm / "mixture_weights", read_sendump(hmm / "sendump"))
        wav = work / "wav"
        wav.mkdir(exist_ok=True)
        ids, lines = [], []
        said = utterances(per_speaker, seed, speaker_limit, first_speaker, repeats, flite_repeats)
        for k, (_sp, text, audio) in enumerate(said):
            uid = f"u{k:05d}"
            write_wav(wav / f"{uid}.wav", heard(audio, denoise=denoise))
            ids.append(uid)
            lines.append(f"<s> {transcript(text)} </s> ({uid})")
            if progress:
                progress(k + 1)
        (work / "ids").write_text("\n".join(ids) + "\n")
        (work / "transcription").write_text("\n".join(lines) + "\n")
        _run([_tool("sphinx_fe"), "-argfile", str(hmm / "feat.params"), "-samprate", "16000",
              "-c", str(work / "ids"), "-di", str(wav), "-do", str(wav), "-ei", "wav",
              "-eo", "mfc", "-mswav", "yes", "-remove_silence", "no"], log)  # fmt: skip
        acc = _bw(hmm, base, work, wav, "acc", log)
        if mllr is not None:
            _run([_tool("mllr_solve"), "-meanfn", str(hmm / "means"), "-varfn",
                  str(hmm / "variances"), "-outmllrfn", str(mllr), "-accumdir", str(acc)],
                 log)  # fmt: skip
        if map_dir is not None:
            m = Path(map_dir)
            m.mkdir(parents=True, exist_ok=True)
            mixw = work / "map_mixture_weights"
            _map_adapt(hmm, acc, m, mixw, log)
            for i in range(2, iterations + 1):  # align with the adapted model, same prior
                again = work / f"hmm{i}"
                if again.exists():
                    shutil.rmtree(again)
                shutil.copytree(hmm, again)
                for f in ("means", "variances", "transition_matrices"):
                    shutil.copyfile(m / f, again / f)
                shutil.copyfile(mixw, again / "mixture_weights")
                _map_adapt(hmm, _bw(again, base, work, wav, f"acc{i}", log), m, mixw, log)
            # pocketsphinx's quantized weights again: a quarter of the size, and its fast path
            _run([_tool("mk_s2sendump"), "-pocketsphinx", "yes", "-moddeffn",
                  str(hmm / "mdef.txt"), "-mixwfn", str(mixw),
                  "-sendumpfn", str(m / "sendump")], log)  # fmt: skip
        return {"utterances": len(ids), "map": map_dir and str(map_dir),
                "mllr": mllr and str(mllr), "work": str(work)}  # fmt: skip
    finally:
        if own_tmp:
            shutil.rmtree(work, ignore_errors=True)


def main(argv: Sequence[str] | None = None) -> int:
    p = OneLineParser(prog="adapt", description=__doc__.split("\n\n")[0])
    p.add_argument("--per-speaker", type=int, default=31, metavar="N")
    p.add_argument("--speakers", type=int, default=None, metavar="N", help="only the first N")
    p.add_argument(
        "--first-speaker",
        type=int,
        default=0,
        metavar="K",
        help="leave out the first K tuning speakers (to compare methods on them)",
    )
    p.add_argument(
        "--repeats", type=int, default=1, metavar="R",
        help="each espeak-ng speaker says its commands R times",
    )  # fmt: skip
    p.add_argument(
        "--flite-repeats", type=int, default=FLITE_REPEATS, metavar="R",
        help=f"each flite speaker says its commands R times (default {FLITE_REPEATS})",
    )  # fmt: skip
    p.add_argument(
        "--no-denoise", action="store_true",
        help="adapt to audio without the background subtracted (as the first models were)",
    )  # fmt: skip
    p.add_argument(
        "--iterations", type=int, default=MAP_ITERATIONS, metavar="N",
        help=f"MAP iterations: counts collected again with the adapted model ({MAP_ITERATIONS})",
    )  # fmt: skip
    p.add_argument("--seed", type=int, default=ADAPT_SEED)
    p.add_argument("--mllr", default=None, metavar="PATH", help="also a global MLLR transform")
    p.add_argument("--work", default=None, metavar="DIR", help="keep the features and counts")
    p.add_argument("--map", default=str(ADAPTED_MODEL), metavar="DIR|none",
                   help="the MAP-adapted model (default: the one the recognizer uses)")  # fmt: skip
    args = p.parse_args(argv)
    try:
        done = adapt(
            None if args.map == "none" else args.map,
            args.per_speaker,
            seed=args.seed,
            work=args.work,
            speaker_limit=args.speakers,
            mllr=args.mllr,
            first_speaker=args.first_speaker,
            repeats=args.repeats,
            flite_repeats=args.flite_repeats,
            denoise=not args.no_denoise,
            iterations=args.iterations,
            progress=lambda k: k % 100 or print(k, file=sys.stderr, flush=True),
        )
    except (SpeechError, InvalidParameterError) as e:
        print(f"adapt: {e}", file=sys.stderr)
        return 2
    print(f"{done['utterances']} utterances -> {done['map'] or ''} {done['mllr'] or ''}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
