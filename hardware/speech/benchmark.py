"""The held-out speech benchmark (issue 12): a benchmark that cannot be tuned to.

    python -m perturb_robot.hardware.speech.benchmark
        [--half heldout|tuning|check|festival|pico|rhvoice|mbrola]
        [--per-speaker N] [--oog-per-speaker N] [--full] [--engine pocketsphinx|commandnet|vosk]
        [--vosk-model DIR] [--min-confidence C] [--max-other P] [--weights PATH]
        [--model DIR|none] [--tune] [--tune-from JSON ...] [--target-refused R] [--json PATH]
        [--seed S]

Speakers: every English espeak-ng voice (files under ``gmw/``; not its MBROLA ones) alone,
every espeak-ng variant on one of those voices in turn, and every flite voice but ``awb_time``
(a clock-only voice that cannot say other words). They are split once, by a fixed shuffle, into
a tuning half and a held-out half; thresholds are chosen on the tuning half (``--tune``) and
results are reported on the held-out half only (the default). The command network's rule is
chosen on the tuning half's check speakers (``--half check``: those it was not trained on).
Four more synthesizers are in neither half: ``--half festival`` (festival's voices; first the
unseen test, now where choices across synthesizers are made), ``--half pico`` (SVOX Pico's: the
unseen test for one look, now spent), ``--half rhvoice`` (RHVoice's English voices but slt: the
unseen test, looked at once per recognizer) and ``--half mbrola`` (MBROLA's four English
diphone voices through espeak-ng's front end, looked at once); the last two are
optional, from Debian's contrib and non-free components.

Each speaker says the command language: every phrasing of :data:`PHRASINGS` (every form of the
table in :mod:`~perturb_robot.hardware.speech.commands`), with NATO and with plain letters, at
a speed from 0.8 to 1.4, clean or with fan noise or babble (other utterances) at 20, 10 or 5 dB
SNR; plus out-of-grammar sentences and non-speech sounds (coughs, knocks, fan, babble), which
must come back as say-again. The default run gives each held-out speaker ``--per-speaker``
utterances drawn from that design (every form, speed, SNR and style covered across speakers,
a few minutes here); ``--full`` says everything at every speed and SNR (hours).
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import random
import re
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import scipy.signal

from perturb_robot.errors import InvalidParameterError, PerturbRobotError
from perturb_robot.hardware.speech import tts
from perturb_robot.hardware.speech.audio import SAMPLE_RATE, UTTERANCE_PAD_S, active_power
from perturb_robot.hardware.speech.commands import (
    FIRES,
    LETTER_STYLES,
    WAIT,
    Command,
    parse,
    say_letter,
)
from perturb_robot.hardware.speech.errors import SpeechError
from perturb_robot.hardware.speech.recognizer import (
    ADAPTED_MODEL,
    NET_MAX_OTHER,
    SECOND_OPINION_HELP,
    SECOND_OPINIONS,
    CommandNetRecognizer,
    PocketsphinxRecognizer,
    Recognizer,
    agrees,
    instead,
    make_recognizer,
    second_opinion_arg,
)
from perturb_robot.outputs import check_output, write_json
from perturb_robot.parsing import OneLineParser

SPEEDS = (0.8, 1.0, 1.2, 1.4)
SNRS = (None, 20.0, 10.0, 5.0)  # None: clean
NOISES = ("fan", "babble")
FLITE_VOICES = ("kal", "kal16", "awb", "rms", "slt")  # awb_time speaks only clock times
# a third synthesizer, in neither half: festival's two English voices that Debian ships without
# MBROLA (kal_diphone is flite's kal); the unseen test for three looks, now where choices across
# synthesizers are made
FESTIVAL_VOICES = ("ked_diphone", "cmu_us_slt_arctic_hts")
# a fourth, in neither half: SVOX Pico's two English voices (the unseen test for one look)
PICO_VOICES = ("en-US", "en-GB")
# a fifth, in neither half, looked at once per recognizer: RHVoice's English voices but slt, whose
# speaker is flite's slt and festival's cmu_us_slt_arctic_hts, whom the recognizers have heard
RHVOICE_VOICES = ("alan", "bdl", "clb", "evgeniy-eng", "lyubov")
# a sixth, in neither half, looked at once per recognizer: MBROLA's English diphone voices
# (recorded people: an American female, two American males, a British male), said through
# espeak-ng's text front end
MBROLA_VOICES = ("mb-us1", "mb-us2", "mb-us3", "mb-en1")
OTHER_SYNTHESIZERS = {
    "festival": FESTIVAL_VOICES,
    "pico": PICO_VOICES,
    "rhvoice": RHVOICE_VOICES,
    "mbrola": MBROLA_VOICES,
}
HALVES = ("heldout", "tuning", "check", *OTHER_SYNTHESIZERS)
# the runs a choice may read (not "unseen": festival's name in the runs made before pico came)
FOR_CHOICE = ("tuning", "check")
SPLIT_SEED = 12  # the one shuffle that splits speakers into halves; never changed after tuning
CHECK_EVERY = 4  # every fourth tuning speaker of each program is a check speaker
TARGETS = {"clean": 0.95, "20": 0.95, "10": 0.85, "refused": 0.90}


# -- speakers ---------------------------------------------------------------------------------


@dataclass(frozen=True, order=True)
class Speaker:
    """One synthetic speaker: ``voice`` (espeak-ng or flite) and its ``variant`` name."""

    voice: str
    variant: str

    @property
    def name(self) -> str:
        return f"{self.voice}:{self.variant}"


def _espeak_list(kind: str) -> list[str]:
    """The files of espeak-ng's ``--voices=KIND`` listing, as ``-v`` takes them."""
    return [r[4].removeprefix("!v/") for r in tts.listing_rows(tts.espeak_listing(kind))]


def espeak_voices() -> list[str]:
    """The English espeak-ng voices (files under ``gmw/``), as ``-v`` names."""
    files = [f for f in _espeak_list("en") if f.startswith("gmw/")]
    return sorted({f.removeprefix("gmw/").lower() for f in files})


def speakers() -> list[Speaker]:
    """Every speaker of the benchmark, sorted."""
    out: list[Speaker] = []
    if tts.available("espeak-ng"):
        voices = espeak_voices()
        out += [Speaker("espeak-ng", v) for v in voices]
        variants = sorted(set(_espeak_list("variant")), key=str.lower)
        out += [
            Speaker("espeak-ng", f"{voices[i % len(voices)]}+{v}") for i, v in enumerate(variants)
        ]
    if tts.available("flite"):
        out += [Speaker("flite", v) for v in FLITE_VOICES]
    if not out:
        raise SpeechError(
            "neither espeak-ng nor flite is installed: apt-get install espeak-ng flite"
        )
    return sorted(set(out))


def check_speakers(tuning: Sequence[Speaker]) -> list[Speaker]:
    """Every :data:`CHECK_EVERY`-th tuning speaker of each program (sorted): the speakers the
    command network was not trained on, on which its recognizer's rule is chosen."""
    out = []
    for voice in sorted({s.voice for s in tuning}):
        group = sorted(s for s in tuning if s.voice == voice)
        out += group[CHECK_EVERY - 1 :: CHECK_EVERY]
    return sorted(out)


def other_speakers(voice: str) -> list[Speaker]:
    """The speakers of a synthesizer in neither half (:data:`OTHER_SYNTHESIZERS`): festival,
    pico, rhvoice or mbrola, which the shipped recognizers were not trained on."""
    if voice not in OTHER_SYNTHESIZERS:
        raise InvalidParameterError(f"voice {voice!r}: expected one of {tuple(OTHER_SYNTHESIZERS)}")
    if not tts.available(voice):
        raise SpeechError(f"{voice} is not installed: {tts.INSTALL[voice]}")
    offered = tts.installed_variants(voice) or ()
    missing = [v for v in OTHER_SYNTHESIZERS[voice] if v not in offered]
    if missing:
        raise SpeechError(f"{voice} has no voice {', '.join(missing)} here: {tts.INSTALL[voice]}")
    return [Speaker(voice, v) for v in OTHER_SYNTHESIZERS[voice]]


def split(all_speakers: Sequence[Speaker]) -> dict[str, list[Speaker]]:
    """The tuning and held-out halves: a fixed shuffle, alternating, within each program; and
    ``check``, the tuning half's :func:`check_speakers`."""
    halves: dict[str, list[Speaker]] = {"tuning": [], "heldout": []}
    for voice in sorted({s.voice for s in all_speakers}):
        group = sorted(s for s in all_speakers if s.voice == voice)
        random.Random(f"{SPLIT_SEED}:{voice}").shuffle(group)
        halves["tuning"] += group[0::2]
        halves["heldout"] += group[1::2]
    out = {k: sorted(v) for k, v in halves.items()}
    return {**out, "check": check_speakers(out["tuning"])}


# -- what is said -----------------------------------------------------------------------------


@dataclass(frozen=True)
class Phrasing:
    """One way to say a command: ``template`` with ``{r}`` (robot's fire), ``{h}`` (human's)
    or ``{x}`` (both); ``make`` builds the command meant from the letters."""

    form: str
    template: str
    make: Callable[[str | None, str | None], Command]


def _sugg(h, r):
    return Command("suggest", h, r)


PHRASINGS: tuple[Phrasing, ...] = (
    Phrasing("robot_only", "robot, extinguish fire {r}", lambda h, r: _sugg(None, r)),
    Phrasing("robot_only", "you take fire {r}", lambda h, r: _sugg(None, r)),
    Phrasing("robot_only", "take fire {r}", lambda h, r: _sugg(None, r)),
    Phrasing("robot_only", "robot, wait", lambda h, r: _sugg(None, WAIT)),
    Phrasing("robot_only", "you wait", lambda h, r: _sugg(None, WAIT)),
    Phrasing("joint_you_first", "you take {r} and I take {h}", _sugg),
    Phrasing("joint_you_first", "I suggest: you take fire {r}, I take fire {h}", _sugg),
    Phrasing("joint_me_first", "I take {h} and you take {r}", _sugg),
    Phrasing("both", "both take fire {x}", lambda h, r: _sugg(r, r)),
    Phrasing("both", "we both wait", lambda h, r: _sugg(WAIT, WAIT)),
    Phrasing("human_only", "I will take fire {h}", lambda h, r: Command("update", h)),
    Phrasing("human_only", "I take {h}", lambda h, r: Command("update", h)),
    Phrasing("human_only", "I'll extinguish fire {h}", lambda h, r: Command("update", h)),
    Phrasing("human_only", "I will wait", lambda h, r: Command("update", WAIT)),
    Phrasing("accept", "accept", lambda h, r: Command("accept")),
    Phrasing("accept", "I accept", lambda h, r: Command("accept")),
    Phrasing("accept", "yes", lambda h, r: Command("accept")),
    Phrasing("accept", "okay", lambda h, r: Command("accept")),
    Phrasing("reject", "reject", lambda h, r: Command("reject")),
    Phrasing("reject", "no", lambda h, r: Command("reject")),
    Phrasing("reject", "no, I will take fire {h} instead", lambda h, r: Command("reject", h)),
)

# said to the robot but not commands: they must come back as say-again
OUT_OF_GRAMMAR = (
    "what time is it",
    "I think we should go left",
    "take fire foxtrot",
    "robot, dance for me",
    "can you repeat that",
    "the weather is nice today",
    "let me think about it",
    "hello robot",
    "I am not sure",
    "where is the fire",
    "you take the blue one",
    "I would like a coffee",
    "maybe later",
    "turn it off",
    "bravo, well done",
    "delta is a river mouth",
    "what did you say",
    "take a break",
    "I will take a nap",
    "both of us are tired",
    "hmm, let me see",
    "fire in the hole",
    "shall we start",
    "I do not know which one",
)
SOUNDS = ("cough", "knock", "fan", "babble", "hum", "clap")


def fill(phrasing: Phrasing, letters: str, rng: random.Random) -> tuple[str, Command]:
    """The phrasing with fire letters drawn by ``rng`` (the two letters of a joint suggestion
    differ), and the command it means."""
    h, r = rng.sample(FIRES, 2)
    text = phrasing.template.format(
        r=say_letter(r, letters), h=say_letter(h, letters), x=say_letter(r, letters)
    )
    command = phrasing.make(h, r)
    assert parse(text) == command, (text, parse(text), command)  # the table and parser agree
    return text, command


def _lettered(p: Phrasing) -> bool:
    return "{" in p.template


# -- noise ------------------------------------------------------------------------------------


def fan_noise(n: int, rng: np.random.Generator) -> np.ndarray:
    """A fan: broadband rumble falling off above ~1 kHz, a blade-pass hum and its harmonics,
    slowly wavering."""
    white = rng.normal(0, 1, n)
    b, a = scipy.signal.butter(2, 1000 / (SAMPLE_RATE / 2))
    rumble = scipy.signal.lfilter(b, a, white) + 0.15 * white
    t = np.arange(n) / SAMPLE_RATE
    f0 = rng.uniform(80, 160)
    hum = sum(np.sin(2 * np.pi * k * f0 * t + rng.uniform(0, 6.3)) / k for k in (1, 2, 3))
    waver = 1 + 0.1 * np.sin(2 * np.pi * rng.uniform(0.3, 1.5) * t)
    x = (rumble / rumble.std() + 0.5 * hum) * waver
    return x / x.std()


def babble(n: int, bank: Sequence[np.ndarray], rng: np.random.Generator, talkers: int = 4):
    """Several other utterances at once, each looped from a random point."""
    x = np.zeros(n)
    for i in rng.choice(len(bank), size=min(talkers, len(bank)), replace=False):
        u = bank[i].astype(np.float64)
        u = u / (np.sqrt(active_power(u)) + 1e-9)
        reps = np.tile(np.concatenate([u, np.zeros(SAMPLE_RATE // 5)]), n // len(u) + 2)
        start = int(rng.integers(len(reps) - n))
        x += reps[start : start + n]
    return x / (x.std() + 1e-9)


def sound(kind: str, rng: np.random.Generator, bank: Sequence[np.ndarray]) -> np.ndarray:
    """A non-speech sound of ``kind`` (:data:`SOUNDS`), 0.5–2 s, int16."""
    n = int(rng.uniform(0.5, 2.0) * SAMPLE_RATE)
    t = np.arange(n) / SAMPLE_RATE
    if kind == "cough":
        x = np.zeros(n)
        for onset in np.sort(rng.uniform(0, max(0.01, t[-1] - 0.4), int(rng.integers(1, 4)))):
            m = int(0.35 * SAMPLE_RATE)
            e = np.exp(-np.arange(m) / SAMPLE_RATE * rng.uniform(8, 16))
            b, a = scipy.signal.butter(2, [300 / 8000, rng.uniform(2000, 4000) / 8000], "band")
            burst = scipy.signal.lfilter(b, a, rng.normal(0, 1, m)) * e
            i = int(onset * SAMPLE_RATE)
            x[i : i + m] += burst[: n - i]
    elif kind in ("knock", "clap"):
        x = np.zeros(n)
        for onset in np.sort(rng.uniform(0, t[-1] - 0.1, int(rng.integers(2, 6)))):
            m = int(0.08 * SAMPLE_RATE)
            f = rng.uniform(150, 400) if kind == "knock" else rng.uniform(1000, 3000)
            tt = np.arange(m) / SAMPLE_RATE
            hit = np.sin(2 * np.pi * f * tt) * np.exp(-tt * 60) + 0.3 * rng.normal(
                0, 1, m
            ) * np.exp(-tt * 120)
            i = int(onset * SAMPLE_RATE)
            x[i : i + m] += hit[: n - i]
    elif kind == "fan":
        x = fan_noise(n, rng)
    elif kind == "babble":
        x = babble(n, bank, rng)
    elif kind == "hum":
        x = np.sin(2 * np.pi * rng.uniform(50, 400) * t) * (1 + 0.3 * np.sin(2 * np.pi * 2 * t))
    else:
        raise InvalidParameterError(f"sound {kind!r}: expected one of {SOUNDS}")
    x = x / (np.abs(x).max() + 1e-9) * rng.uniform(3000, 20000)
    return x.astype(np.int16)


def mix(
    speech: np.ndarray,
    snr_db: float | None,
    noise: str,
    rng: np.random.Generator,
    bank: Sequence[np.ndarray],
) -> np.ndarray:
    """``speech`` padded with :data:`~perturb_robot.hardware.speech.audio.UTTERANCE_PAD_S` each
    side, plus ``noise`` ("fan" or "babble") at ``snr_db`` over the speech's active power
    (None: clean)."""
    pad = np.zeros(int(UTTERANCE_PAD_S * SAMPLE_RATE))
    x = np.concatenate([pad, speech.astype(np.float64), pad])
    if snr_db is not None:
        n = fan_noise(len(x), rng) if noise == "fan" else babble(len(x), bank, rng)
        x = x + n * np.sqrt(active_power(speech) / 10 ** (snr_db / 10))
    return np.clip(np.round(x), -32768, 32767).astype(np.int16)


# -- the run ----------------------------------------------------------------------------------


@dataclass(frozen=True)
class Item:
    """One utterance of the design."""

    speaker: Speaker
    text: str
    expected: Command | None  # None: out of grammar or not speech (must be say-again)
    form: str
    letters: str | None
    speed: float
    snr: float | None
    noise: str | None


#: Every phrasing in each letter style it has (None: no letter in it): what a speaker says once.
SAID: tuple[tuple[Phrasing, str | None], ...] = tuple(
    (p, lt) for p in PHRASINGS for lt in (LETTER_STYLES if _lettered(p) else (None,))
)


def design(
    half: Sequence[Speaker], per_speaker: int | None, seed: int = 0, oog_per_speaker: int = 2
) -> list[Item]:
    """The utterances for ``half``: per speaker, ``per_speaker`` drawn from every phrasing ×
    letter style × speed × SNR (None: all of them), and ``oog_per_speaker`` out-of-grammar
    sentences; conditions drawn from one seeded generator per speaker."""
    items: list[Item] = []
    for sp in half:
        rng = random.Random(f"{seed}:{sp.name}")
        said = list(SAID)
        conditions = [(s, n) for s in SPEEDS for n in SNRS]
        if per_speaker is None:
            chosen = [(p, lt, s, snr) for p, lt in said for s, snr in conditions]
        else:
            rng.shuffle(said)
            chosen = [(p, lt, *rng.choice(conditions)) for p, lt in said[:per_speaker]]
        for p, lt, speed, snr in chosen:
            text, cmd = fill(p, lt or "nato", rng)
            noise = None if snr is None else rng.choice(NOISES)
            items.append(Item(sp, text, cmd, p.form, lt, speed, snr, noise))
        for text in rng.sample(OUT_OF_GRAMMAR, oog_per_speaker):
            speed, snr = rng.choice(SPEEDS), rng.choice(SNRS[:3])
            noise = None if snr is None else rng.choice(NOISES)
            items.append(Item(sp, text, None, "out_of_grammar", None, speed, snr, noise))
    return items


def babble_bank(n: int = 16) -> list[np.ndarray]:
    """Utterances that babble is made of: out-of-grammar sentences by the default voices."""
    out = []
    for i, text in enumerate(OUT_OF_GRAMMAR[:n]):
        voice = ("espeak-ng", "flite")[i % 2] if tts.available("flite") else "espeak-ng"
        out.append(tts.synthesize(text, voice))
    return out


def run(
    half: str = "heldout",
    per_speaker: int | None = 8,
    *,
    recognizer: Recognizer | None = None,
    seed: int = 0,
    sounds: int = 30,
    speaker_limit: int | None = None,
    first_speaker: int = 0,
    progress: Callable[[int, int], object] | None = None,
    oog_per_speaker: int = 2,
) -> dict:
    """Run the benchmark on one half, the check speakers or another synthesizer's (``half`` of
    :data:`HALVES`); returns ``{"config", "records", "report"}``."""
    if half not in HALVES:
        raise InvalidParameterError(f"half={half!r}: expected one of {', '.join(HALVES)}")
    if per_speaker is not None and (isinstance(per_speaker, bool) or per_speaker < 1):
        raise InvalidParameterError(f"per_speaker={per_speaker!r}: expected an integer >= 1")
    if isinstance(oog_per_speaker, bool) or not 0 <= oog_per_speaker <= len(OUT_OF_GRAMMAR):
        raise InvalidParameterError(
            f"oog_per_speaker={oog_per_speaker!r}: expected 0 to {len(OUT_OF_GRAMMAR)}"
        )
    if speaker_limit is not None and (isinstance(speaker_limit, bool) or speaker_limit < 1):
        raise InvalidParameterError(f"speaker_limit={speaker_limit!r}: expected None or >= 1")
    everyone = other_speakers(half) if half in OTHER_SYNTHESIZERS else split(speakers())[half]
    if isinstance(first_speaker, bool) or not 0 <= first_speaker < len(everyone):
        raise InvalidParameterError(
            f"first_speaker={first_speaker!r}: no speaker of the {len(everyone)} {half} ones "
            f"there; expected 0 to {len(everyone) - 1}"
        )
    group = everyone[first_speaker:][:speaker_limit]
    rec = recognizer if recognizer is not None else make_recognizer("pocketsphinx")
    items = design(group, per_speaker, seed, oog_per_speaker)
    bank = babble_bank()
    nrng = np.random.default_rng(seed)
    records = []
    total = len(items) + sounds
    for k, it in enumerate(items):
        try:
            speech = tts.synthesize(it.text, it.speaker.voice, it.speed, it.speaker.variant)
        except SpeechError as e:  # a voice that cannot say this: recorded, not heard
            records.append({**_item(it), "outcome": "unsynthesizable", "error": str(e)})
            continue
        h = rec.recognize(mix(speech, it.snr, it.noise or "fan", nrng, bank))
        records.append(_record(it, h))
        if progress:
            progress(k + 1, total)
    srng = np.random.default_rng(seed + 1)
    for k in range(sounds):
        kind = SOUNDS[k % len(SOUNDS)]
        audio = mix(sound(kind, srng, bank), None, "fan", srng, bank)
        h = rec.recognize(audio)
        it = Item(Speaker("sound", kind), kind, None, "sound", None, 1.0, None, None)
        records.append(_record(it, h))
        if progress:
            progress(len(items) + k + 1, total)
    config = {
        "half": half,
        "speakers": [s.name for s in group],
        "per_speaker": per_speaker,
        "oog_per_speaker": oog_per_speaker,
        "seed": seed,
        "engine": rec.engine,
        "min_confidence": rec.min_confidence,
        "acoustic": dict(getattr(rec, "acoustic", {})),
        "recognizer": rec.describe(),
        "split_seed": SPLIT_SEED,
        "python": platform.python_version(),
    }
    return {"config": config, "records": records, "report": report(records)}


def _item(it: Item) -> dict:
    return {
        "speaker": it.speaker.name,
        "said": it.text,
        "expected": None if it.expected is None else it.expected.to_dict(),
        "form": it.form,
        "letters": it.letters,
        "speed": it.speed,
        "snr": "clean" if it.snr is None else f"{it.snr:g}",
        "noise": it.noise,
    }


def _outcome(expected: Command | dict | None, got: Command | dict | None) -> str:
    """What a command (or none) ``got`` for an utterance that meant ``expected`` counts as."""
    if expected is None:
        return "refused" if got is None else "false_accept"
    return "right" if got == expected else ("say_again" if got is None else "wrong")


def _record(it: Item, h) -> dict:
    got, second = h.command, h.second
    outcome = _outcome(it.expected, got)
    other = instead(second, h.third, h.third_gap)  # believed where pocketsphinx is not
    return {
        **_item(it),
        "heard": h.text,
        "command": h.result.to_dict(),
        "confidence": h.confidence,
        "second_opinion": second,
        "agrees": agrees(second, got),
        "third_opinion": h.third,
        "third_gap": h.third_gap,
        "net_agrees": agrees(h.third, got),
        "instead": other.to_dict() if other is not None and other != got else None,
        "net_other": h.other,
        "reason": getattr(h.result, "reason", None),
        "outcome": outcome,
        "latency_ms": round(1000 * h.latency, 2),
        "audio_seconds": round(h.audio_seconds, 3),
    }


# -- the report -------------------------------------------------------------------------------


def _se(k: int, n: int) -> float | None:
    """The standard error of a share ``k / n`` (binomial)."""
    return math.sqrt(k / n * (1 - k / n) / n) if n else None


def _summary(rs: list[dict]) -> dict:
    n = len(rs)
    c = {o: sum(r["outcome"] == o for r in rs) for o in ("right", "say_again", "wrong")}
    return {"n": n, **c, "accuracy": c["right"] / n if n else None, "se": _se(c["right"], n)}


def report(records: list[dict]) -> dict:
    """Accuracy by speaker, speed, SNR, noise, form and letter style (in-grammar utterances),
    the share of out-of-grammar sentences and sounds refused, and latency."""
    cmds = [r for r in records if r["expected"] is not None and r["outcome"] != "unsynthesizable"]
    others = [r for r in records if r["expected"] is None and r["outcome"] != "unsynthesizable"]
    out: dict = {"commands": _summary(cmds)}
    for key in ("speaker", "speed", "snr", "noise", "form", "letters"):
        values = sorted({str(r[key]) for r in cmds})
        out[f"by_{key}"] = {v: _summary([r for r in cmds if str(r[key]) == v]) for v in values}
    refused = {}
    for kind in ("out_of_grammar", "sound"):
        rs = [r for r in others if r["form"] == kind]
        k = sum(r["outcome"] == "refused" for r in rs)
        refused[kind] = {
            "n": len(rs),
            "refused": k,
            "share": k / len(rs) if rs else None,
            "se": _se(k, len(rs)),
            "false_accepts": [
                f"{r['speaker']}: {r['said']!r} -> {r['heard']!r}"
                for r in rs
                if r["outcome"] == "false_accept"
            ],
        }
    out["refused"] = refused
    lat = np.array([r["latency_ms"] for r in records if "latency_ms" in r] or [0.0])
    out["latency_ms"] = {
        "p50": round(float(np.percentile(lat, 50)), 1),
        "p95": round(float(np.percentile(lat, 95)), 1),
        "max": round(float(lat.max()), 1),
    }
    out["unsynthesizable"] = sum(r["outcome"] == "unsynthesizable" for r in records)
    return out


def _believed(r: dict, threshold: float) -> bool:
    """Whether record ``r``'s command stands at ``threshold``: no confidence, or one that
    reaches it, or a second opinion or the network that heard the same command."""
    c = r.get("confidence")
    return c is None or c >= threshold or bool(r.get("agrees")) or bool(r.get("net_agrees"))


def apply_threshold(records: list[dict], threshold: float) -> list[dict]:
    """The records of a run made with ``min_confidence=0`` as a run with ``threshold`` would
    have them (the threshold is the recognizer's last check, so this is exact)."""
    out = []
    for r in records:
        if r.get("command") is None or _believed(r, threshold):
            out.append(r)
            continue
        instead = r.get("instead")
        if instead is not None:  # the network and Moonshine agreed on another command
            out.append({**r, "command": instead, "outcome": _outcome(r["expected"], instead)})
            continue
        outcome = "refused" if r["expected"] is None else "say_again"
        out.append({**r, "command": None, "outcome": outcome, "reason": "unsure"})
    return out


def tune(records: list[dict], target_refused: float = TARGETS["refused"]) -> dict:
    """The lowest confidence threshold that refuses ``target_refused`` of the out-of-grammar
    sentences and sounds of a run made with ``min_confidence=0`` (the tuning half), and what it
    costs the commands."""
    others = [r for r in records if r["expected"] is None and "confidence" in r]
    cmds = [r for r in records if r["expected"] is not None and "confidence" in r]

    rows = []
    for th in np.round(np.arange(0.0, 1.0001, 0.05), 2):
        at_th = apply_threshold(others + cmds, float(th))
        o, c = at_th[: len(others)], at_th[len(others) :]
        refused = sum(r["outcome"] == "refused" for r in o) / max(1, len(o))
        right = sum(r["outcome"] == "right" for r in c) / max(1, len(c))
        wrong = sum(r["outcome"] == "wrong" for r in c) / max(1, len(c))
        rows.append({"threshold": float(th), "refused": refused, "right": right, "wrong": wrong})
    ok = [r for r in rows if r["refused"] >= target_refused]
    return {"chosen": ok[0]["threshold"] if ok else None, "rows": rows}


def apply_max_other(records: list[dict], max_other: float) -> list[dict]:
    """The records of a command-network run made with ``max_other=1`` as a run with
    ``max_other`` would have them: a command whose ``net_other`` reaches it is refused (the
    network's last check before believing, and pocketsphinx is asked no more under it, so
    this is exact)."""
    out = []
    for r in records:
        other = r.get("net_other")
        if r.get("command") is None or other is None or max_other >= 1.0 or other < max_other:
            out.append(r)
            continue
        outcome = "refused" if r["expected"] is None else "say_again"
        out.append({**r, "command": None, "outcome": outcome, "reason": "outside the language"})
    return out


MAX_OTHER_STEPS = (1.0, 0.7, 0.5, 0.4, 0.3, 0.2, 0.15, 0.1, 0.05)


def tune_max_other(records: list[dict], target_refused: float = TARGETS["refused"]) -> dict:
    """The largest ``max_other`` of :data:`MAX_OTHER_STEPS` that refuses ``target_refused`` of
    the out-of-grammar sentences **and** of the sounds (each kind alone) of command-network
    runs made with ``max_other=1``, and what each step costs the commands by SNR."""
    rows = []
    for step in MAX_OTHER_STEPS:
        rep = report(apply_max_other(records, step))
        refused = {k: v["share"] for k, v in rep["refused"].items()}
        snr = {k: v["accuracy"] for k, v in rep["by_snr"].items()}
        rows.append({"max_other": step, "refused": refused, "right": rep["commands"]["accuracy"],
                     "wrong": rep["commands"]["wrong"], "by_snr": snr})  # fmt: skip
    ok = [r for r in rows if all(v is None or v >= target_refused for v in r["refused"].values())]
    return {"chosen": ok[0]["max_other"] if ok else None, "target_refused": target_refused,
            "rows": rows}  # fmt: skip


def _pct(x, se: float | None = None) -> str:
    """A share as a percentage, with its standard error where given."""
    if x is None:
        return "–"
    return f"{100 * x:.1f} %" + ("" if se is None else f" ± {100 * se:.1f}")


def tables(rep: dict) -> str:
    """The report as Markdown tables."""
    lines = []
    c = rep["commands"]
    lines.append(
        f"commands: {c['n']}, right {_pct(c['accuracy'], c.get('se'))}, "
        f"say again {c['say_again']}, wrong {c['wrong']}"
    )
    for kind, r in rep["refused"].items():
        lines.append(f"{kind}: {r['n']}, refused {_pct(r['share'], r.get('se'))}")
    lat = rep["latency_ms"]
    lines.append(
        f"latency after the utterance's end: p50 {lat['p50']} ms, p95 {lat['p95']} ms, "
        f"max {lat['max']} ms"
    )
    for key in ("snr", "noise", "speed", "letters", "form", "speaker"):
        lines += [
            "",
            f"| {key} | n | right | say again | wrong | accuracy |",
            "|---|---|---|---|---|---|",
        ]
        for v, g in rep[f"by_{key}"].items():
            lines.append(
                f"| {v} | {g['n']} | {g['right']} | {g['say_again']} | {g['wrong']} | "
                f"{_pct(g['accuracy'], g.get('se'))} |"
            )
    return "\n".join(lines)


def build_parser() -> argparse.ArgumentParser:
    p = OneLineParser(prog="benchmark", description=__doc__.split("\n\n")[0])
    p.add_argument(
        "--half",
        type=_half,
        choices=HALVES,
        default=None,
        help="default: heldout (with --tune: tuning); check: the tuning half's check speakers; "
        "festival: festival's voices (where choices across synthesizers are made); pico: SVOX "
        "Pico's voices (looked at once); rhvoice: RHVoice's, mbrola: MBROLA's (unseen tests, "
        "looked at once per recognizer); --tune takes tuning or check",
    )
    p.add_argument(
        "--per-speaker",
        type=int,
        default=8,
        metavar="N",
        help=f"commands each speaker says (default 8; at most {len(SAID)}: every phrasing in "
        "both letter styles)",
    )
    p.add_argument(
        "--oog-per-speaker",
        type=int,
        default=2,
        metavar="N",
        help=f"out-of-grammar sentences each speaker says (default 2; 0 to {len(OUT_OF_GRAMMAR)})",
    )
    p.add_argument("--full", action="store_true", help="every phrasing at every speed and SNR")
    p.add_argument(
        "--speakers",
        type=int,
        default=None,
        metavar="N",
        help="only the half's first N speakers (N >= 1)",
    )
    p.add_argument(
        "--first-speaker", type=int, default=0, metavar="K", help="skip the half's first K (K >= 0)"
    )
    p.add_argument(
        "--sounds",
        type=int,
        default=30,
        metavar="N",
        help=f"non-speech sounds ({', '.join(SOUNDS)} in turn; default 30, N >= 0)",
    )
    p.add_argument(
        "--engine",
        choices=("pocketsphinx", "commandnet", "vosk"),
        default="pocketsphinx",
        help="the recognizer (default pocketsphinx, with --second-opinion's)",
    )
    p.add_argument(
        "--vosk-model",
        metavar="DIR",
        default=None,
        help="vosk: its model folder (default $VOSK_MODEL_PATH)",
    )
    p.add_argument(
        "--min-confidence",
        type=float,
        default=None,
        metavar="C",
        help="believe a command from this confidence, 0 to 1 (default the recognizer's)",
    )
    p.add_argument(
        "--max-other",
        type=float,
        default=None,
        metavar="P",
        help="commandnet: refuse where the network heard a word outside the language with "
        "this probability (default NET_MAX_OTHER; 1: never)",
    )
    p.add_argument(
        "--weights",
        metavar="PATH",
        default=None,
        help="commandnet: a weights file written by train_commandnet (default: the shipped one)",
    )
    p.add_argument(
        "--ps-option",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="a pocketsphinx decoder setting to try (tuning), e.g. wip=20",
    )
    p.add_argument("--mllr", metavar="PATH", default=None, help="an MLLR transform (adapt.py)")
    p.add_argument(
        "--model",
        metavar="DIR|none",
        default=None,
        help="acoustic parameter files in place of the adapted ones (none: pocketsphinx's own); "
        "with commandnet, its agreement's",
    )
    p.add_argument(
        "--second-opinion",
        choices=SECOND_OPINIONS,
        default=None,
        help=SECOND_OPINION_HELP,
    )
    p.add_argument(
        "--tune",
        action="store_true",
        help="tuning half (or --half check): choose the threshold (commandnet: max_other)",
    )
    p.add_argument(
        "--tune-from",
        nargs="+",
        metavar="JSON",
        default=None,
        help="no run: choose commandnet's max_other from the records of runs made with "
        "--max-other 1 on the tuning half or the check speakers",
    )
    p.add_argument(
        "--target-refused",
        type=float,
        default=TARGETS["refused"],
        metavar="R",
        help=f"share of non-commands --tune must refuse (default {TARGETS['refused']:g})",
    )
    p.add_argument(
        "--seed",
        type=int,
        default=0,
        help="the design's draws: letters, speeds, SNRs, noises, sounds (default 0; >= 0)",
    )
    p.add_argument(
        "--json",
        metavar="PATH",
        default=None,
        help="write the settings, every utterance's record and the report (a new file, or an "
        "earlier --json result)",
    )
    return p


def _half(value: str) -> str:
    """``--half``'s value, with the old name of festival's half pointed to its new one."""
    if value == "unseen":
        raise argparse.ArgumentTypeError(
            "'unseen' is festival's half, named festival since Pico came: --half festival"
        )
    return value


def _recognizer(args: argparse.Namespace) -> Recognizer:
    """The recognizer the arguments ask for (checked before any audio is made)."""
    second, net = second_opinion_arg(args.second_opinion, args.engine)
    if args.max_other is not None and args.engine != "commandnet":
        raise InvalidParameterError(
            f"--max-other is the command network's: leave it out with --engine {args.engine}"
        )
    if args.weights is not None:
        if args.engine != "commandnet":
            raise InvalidParameterError(
                f"--weights is the command network's: leave it out with --engine {args.engine}"
            )
        if not args.weights.strip():
            raise InvalidParameterError(
                f"--weights {args.weights!r}: expected a weights file (.npz)"
            )
    if args.max_other is not None and not 0.0 < args.max_other <= 1.0:  # (nan too)
        raise InvalidParameterError(
            f"--max-other {args.max_other!r}: expected a probability above 0, at most 1"
        )
    if args.engine != "pocketsphinx" and (args.ps_option or args.mllr):
        raise InvalidParameterError(
            f"--ps-option and --mllr are pocketsphinx's: leave them out with --engine {args.engine}"
        )
    model = None if args.model == "none" else (args.model or ADAPTED_MODEL)
    if args.engine == "commandnet":
        if args.tune and args.max_other is not None:
            raise InvalidParameterError("--tune chooses max_other: leave --max-other out")
        max_other = 1.0 if args.tune else args.max_other
        return CommandNetRecognizer(
            None if args.weights is None else Path(args.weights).expanduser(),
            acoustic_model=model,
            max_other=NET_MAX_OTHER if max_other is None else max_other,
        )
    if args.ps_option or args.mllr or args.model:
        if args.engine == "vosk":
            raise InvalidParameterError("--model is pocketsphinx's: leave it out with vosk")
        options = {}
        for kv in args.ps_option:
            key, sep, value = kv.partition("=")
            if not sep:
                raise InvalidParameterError(f"--ps-option {kv!r}: expected KEY=VALUE")
            options[key] = float(value) if re.fullmatch(r"[-+0-9.e]+", value) else value
        return PocketsphinxRecognizer(
            options=options, mllr=args.mllr, model=model, second_opinion=second, net_opinion=net
        )
    return make_recognizer(args.engine, args.vosk_model, second_opinion=second, net_opinion=net)


def _tuned_records(paths: Sequence[str]) -> list[dict]:
    """The records of earlier command-network runs made with ``--max-other 1`` (not on the
    held-out speakers or another synthesizer's)."""
    records: list[dict] = []
    if len({Path(p).resolve() for p in paths}) < len(paths):
        raise InvalidParameterError("--tune-from names a file twice: its records would count twice")
    for path in paths:
        try:
            data = json.loads(Path(path).read_text())
            config, recs = data["config"], data["records"]
            recognizer = config["recognizer"]
            if not isinstance(recs, list) or not recs:
                raise ValueError("no records")
            report(recs)  # records as a run writes them
        except (OSError, ValueError, KeyError, TypeError, AttributeError) as e:
            raise InvalidParameterError(
                f"--tune-from {path!r}: {e!r} (expected a benchmark --json result of a run)"
            ) from e
        if config.get("engine") != "commandnet" or recognizer.get("max_other") != 1.0:
            raise InvalidParameterError(
                f"--tune-from {path!r}: a run of engine {config.get('engine')!r}, max_other "
                f"{recognizer.get('max_other')!r}: expected --engine commandnet --max-other 1"
            )
        if config.get("half") not in FOR_CHOICE:
            raise InvalidParameterError(
                f"--tune-from {path!r} is a run on the {config.get('half')!r} speakers: choose "
                "on the tuning half or the check speakers"
            )
        records += recs
    return records


def _print_max_other(t: dict) -> None:
    for row in t["rows"]:
        by = row["by_snr"]
        snr = ", ".join(f"{k} {_pct(by[k])}" for k in ("clean", "20", "10", "5") if k in by)
        ref = row["refused"]
        print(
            f"max_other {row['max_other']:.2f}: out-of-grammar refused "
            f"{_pct(ref.get('out_of_grammar'))}, sounds {_pct(ref.get('sound'))}; right "
            f"{_pct(row['right'])} ({snr}), wrong {row['wrong']}"
        )
    print(f"chosen max_other: {t['chosen']} (refusing >= {_pct(t['target_refused'])} of each kind)")


def _check_run_args(args: argparse.Namespace) -> None:
    """A run's counts in range and no option another engine's (one line naming the bad one)."""
    for option, value, low in (("--speakers", args.speakers, 1), ("--first-speaker",
                               args.first_speaker, 0), ("--sounds", args.sounds, 0),
                               ("--seed", args.seed, 0)):  # fmt: skip
        if value is not None and value < low:
            raise InvalidParameterError(f"{option} {value}: expected an integer >= {low}")
    if not 0 <= args.oog_per_speaker <= len(OUT_OF_GRAMMAR):
        raise InvalidParameterError(
            f"--oog-per-speaker {args.oog_per_speaker}: expected 0 to {len(OUT_OF_GRAMMAR)}"
        )
    if not 1 <= args.per_speaker <= len(SAID):
        raise InvalidParameterError(
            f"--per-speaker {args.per_speaker}: expected 1 to {len(SAID)} (every phrasing in "
            "both letter styles; --full: each at every speed and SNR too)"
        )
    if args.engine != "vosk" and args.vosk_model is not None:
        raise InvalidParameterError(
            f"--vosk-model is vosk's: leave it out with --engine {args.engine}"
        )
    if args.model == "":
        raise InvalidParameterError("--model '': expected a model folder, or none")


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        if args.json is not None:  # checked before the run: never onto data, never lost
            check_output(args.json, inputs=args.tune_from or (), what="--json", kind="json")
        if not 0.0 < args.target_refused <= 1.0:
            raise InvalidParameterError(
                f"--target-refused {args.target_refused!r}: expected a share above 0, at most 1"
            )
        if args.tune_from:
            ignored = [f"--{k.replace('_', '-')}" for k, v in vars(args).items()
                       if k not in ("tune_from", "target_refused", "json")
                       and v != parser.get_default(k)]  # fmt: skip
            if ignored:
                raise InvalidParameterError(
                    f"--tune-from makes no run: leave out {', '.join(ignored)}"
                )
            t = tune_max_other(_tuned_records(args.tune_from), args.target_refused)
            _print_max_other(t)
            if args.json is not None:
                print(f"wrote {write_json(args.json, {'tune': t})}")
            return 0
        _check_run_args(args)
        half = args.half or ("tuning" if args.tune else "heldout")
        if args.tune and half not in FOR_CHOICE:
            raise InvalidParameterError(
                f"--tune --half {half}: choose on the tuning half or its check speakers only"
            )
        rec = _recognizer(args)
        threshold_tune = args.tune and rec.engine != "commandnet"  # else max_other
        if threshold_tune:
            rec.min_confidence = 0.0
        if isinstance(rec, PocketsphinxRecognizer) and (
            args.tune or args.min_confidence is not None
        ):
            rec.ask_always = True  # records for any threshold: every second opinion awaited
        if args.min_confidence is not None and not args.tune:
            if not 0.0 <= args.min_confidence <= 1.0:
                raise InvalidParameterError(
                    f"--min-confidence {args.min_confidence!r}: expected 0 to 1"
                )
            rec.min_confidence = args.min_confidence
        result = run(
            half,
            None if args.full else args.per_speaker,
            recognizer=rec,
            seed=args.seed,
            sounds=args.sounds,
            speaker_limit=args.speakers,
            first_speaker=args.first_speaker,
            progress=lambda k, n: k % 50 or print(f"{k}/{n}", file=sys.stderr, flush=True),
            oog_per_speaker=args.oog_per_speaker,
        )
    except (SpeechError, PerturbRobotError) as e:
        print(f"benchmark: {e}", file=sys.stderr)
        return 2
    print(file=sys.stderr)
    print(tables(result["report"]))
    if threshold_tune:
        result["tune"] = tune(result["records"], args.target_refused)
        for row in result["tune"]["rows"]:
            print(
                f"threshold {row['threshold']:.2f}: refused {_pct(row['refused'])}, "
                f"right {_pct(row['right'])}, wrong {_pct(row['wrong'])}"
            )
        print(f"chosen min_confidence: {result['tune']['chosen']}")
    elif args.tune:
        result["tune"] = tune_max_other(result["records"], args.target_refused)
        _print_max_other(result["tune"])
    if args.json is not None:
        try:
            print(f"wrote {write_json(args.json, result)}")
        except PerturbRobotError as e:
            print(f"benchmark: {e}", file=sys.stderr)
            return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
