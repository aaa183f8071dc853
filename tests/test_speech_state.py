"""Decoder state (issue 8 §6): a file's result does not depend on the files decoded before it;
none adapts within a live session either."""

from __future__ import annotations

import numpy as np
import pytest

from perturb_robot.hardware.speech import hear, tts
from perturb_robot.hardware.speech.audio import write_wav
from perturb_robot.hardware.speech.recognizer import PocketsphinxRecognizer

pytest.importorskip("pocketsphinx", reason="pocketsphinx is not installed")
pytestmark = pytest.mark.skipif(
    not tts.available("espeak-ng"), reason="espeak-ng is not installed (apt-get install espeak-ng)"
)

# plain letters and several voices and speeds: the decodes that a carried-over cepstral mean
# changed most (measured: 19 of 40 such utterances changed when decoded in one run)
SAID = [
    ("robot, extinguish fire C", "en-us", 1.0),
    ("you take fire D", "en-gb+f3", 1.4),
    ("I will wait", "en-029+m5", 0.8),
    ("both take fire E", "en-us", 1.2),
    ("you take E and I take B", "en-gb-scotland+klatt", 1.0),
    ("I take A", "en-us+m3", 1.4),
]


@pytest.fixture(scope="module")
def wavs(tmp_path_factory):
    d = tmp_path_factory.mktemp("order")
    return [
        write_wav(d / f"u{i}.wav", tts.synthesize(t, "espeak-ng", s, v))
        for i, (t, v, s) in enumerate(SAID)
    ]


def test_each_file_is_heard_as_if_alone(wavs):
    rec = PocketsphinxRecognizer()
    alone = [hear.hear_files([w], recognizer=PocketsphinxRecognizer())[0] for w in wavs]
    forward = hear.hear_files(wavs, recognizer=rec)
    backward = hear.hear_files(wavs[::-1], recognizer=rec)[::-1]
    twice = hear.hear_files(wavs + wavs, recognizer=rec)
    assert forward == alone
    assert backward == alone
    assert twice == alone + alone


def test_streaming_and_whole_decodes_agree_after_any_history(wavs):
    """A live session's recognizer (kept across turns, fed in chunks) hears an utterance as a
    fresh one given it whole: nothing adapts across utterances."""
    from perturb_robot.hardware.speech.audio import WavSource

    audio = [WavSource(w).samples for w in wavs]
    fresh = [PocketsphinxRecognizer().recognize(a, chunk_samples=len(a)).text for a in audio]
    live = PocketsphinxRecognizer()
    loud = np.clip(audio[0].astype(np.int32) * 8, -32768, 32767).astype(np.int16)
    for a, expected in zip(audio, fresh, strict=True):
        live.recognize(loud)  # a shouted utterance, then a quiet one, before each
        live.recognize((a // 20).astype(np.int16))
        assert live.recognize(a, chunk_samples=320).text == expected
