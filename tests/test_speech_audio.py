"""Audio in: WAV and array sources, resampling, the noise gate, endpointing, and the microphone
through sounddevice (a raw file made to look like a microphone with ALSA's file plugin)."""

from __future__ import annotations

import importlib.abc
import subprocess
import sys
import textwrap
import types
from pathlib import Path

import numpy as np
import pytest
import scipy.io.wavfile

from perturb_robot.errors import InvalidParameterError
from perturb_robot.hardware.speech import audio as A
from perturb_robot.hardware.speech import tts
from perturb_robot.hardware.speech.audio import (
    SAMPLE_RATE,
    ArraySource,
    UtteranceSplitter,
    WavSource,
    check_speech,
    to_mono16k,
    uncovered_speech,
    write_wav,
)
from perturb_robot.hardware.speech.errors import AudioDeviceError, AudioFileError

REPO = Path(__file__).resolve().parents[1]
needs_espeak = pytest.mark.skipif(
    not tts.available("espeak-ng"),
    reason="espeak-ng is not installed (apt-get install espeak-ng): no synthesized speech",
)


def tone(freq: float, seconds: float, rate: int) -> np.ndarray:
    t = np.arange(round(seconds * rate)) / rate
    return np.sin(2 * np.pi * freq * t)


def dominant_hz(x: np.ndarray) -> float:
    spectrum = np.abs(np.fft.rfft(x.astype(float)))
    return float(np.fft.rfftfreq(len(x), 1 / SAMPLE_RATE)[np.argmax(spectrum)])


def test_to_mono16k_passes_16k_int16_through():
    x = (np.arange(100) * 3).astype(np.int16)
    assert to_mono16k(x, SAMPLE_RATE) is x


def test_wav_22050_stereo_is_resampled_to_16k_mono(tmp_path):
    left = tone(440, 1.0, 22050)
    data = np.stack([left, left], axis=1) * 0.5 * 32767
    path = tmp_path / "stereo.wav"
    scipy.io.wavfile.write(path, 22050, data.astype(np.int16))
    src = WavSource(path)
    assert src.original_rate == 22050 and src.original_channels == 2
    assert src.samples.dtype == np.int16 and src.samples.ndim == 1
    assert abs(len(src.samples) - SAMPLE_RATE) <= 1
    assert src.seconds == pytest.approx(1.0, abs=1e-3)
    assert dominant_hz(src.samples) == pytest.approx(440, abs=2)
    assert np.abs(src.samples).max() == pytest.approx(0.5 * 32767, rel=0.02)


@pytest.mark.parametrize(
    "dtype, scale",
    [(np.uint8, None), (np.int16, 32767), (np.int32, 2**31 - 1), (np.float32, 1.0)],
)
def test_wav_sample_types(tmp_path, dtype, scale):
    x = tone(1000, 0.5, 8000) * 0.25
    data = (x * 127 + 128).astype(np.uint8) if scale is None else (x * scale).astype(dtype)
    path = tmp_path / "t.wav"
    scipy.io.wavfile.write(path, 8000, data)
    s = WavSource(path).samples
    assert len(s) == SAMPLE_RATE // 2
    assert dominant_hz(s) == pytest.approx(1000, abs=4)
    assert np.abs(s).max() == pytest.approx(0.25 * 32768, rel=0.05)


def test_wav_errors_name_the_file(tmp_path):
    with pytest.raises(AudioFileError, match=r"nope\.wav.*does not exist"):
        WavSource(tmp_path / "nope.wav")
    bad = tmp_path / "text.wav"
    bad.write_text("not audio at all")
    with pytest.raises(AudioFileError, match=r"text\.wav.*not a WAV file"):
        WavSource(bad)
    with pytest.raises(AudioFileError, match="does not exist or is not a file"):
        WavSource(tmp_path)


def test_to_mono16k_rejects_bad_input():
    with pytest.raises(InvalidParameterError, match="sample rate 0"):
        to_mono16k(np.zeros(10), 0)
    with pytest.raises(InvalidParameterError, match="shape"):
        to_mono16k(np.zeros((2, 2, 2)), 16000)
    with pytest.raises(InvalidParameterError, match="type"):
        to_mono16k(np.array(["a", "b"]), 16000)
    assert len(to_mono16k(np.zeros(0, np.float32), 44100)) == 0


def test_array_source_chunks_and_write_wav(tmp_path):
    src = ArraySource(np.arange(2500, dtype=np.int16))
    chunks = list(src.chunks(1000))
    assert [len(c) for c in chunks] == [1000, 1000, 500]
    assert np.array_equal(src.read_all(), np.arange(2500, dtype=np.int16))
    path = write_wav(tmp_path / "x.wav", src.samples)
    assert np.array_equal(WavSource(path).samples, src.samples)
    with pytest.raises(InvalidParameterError, match="chunk_samples=0"):
        list(src.chunks(0))


# -- noise gate -------------------------------------------------------------------------------


def test_check_speech():
    rng = np.random.default_rng(0)
    assert check_speech(np.zeros(16000, np.int16)).reason == "silence"
    assert check_speech(np.zeros(100, np.int16)).reason == "too short to be speech"
    noise = np.clip(rng.normal(0, 3000, 16000), -32768, 32767).astype(np.int16)
    verdict = check_speech(noise)
    assert not verdict.speech and "steady sound" in verdict.reason
    hum = (tone(50, 1.0, SAMPLE_RATE) * 8000 * (1 + np.sin(np.arange(16000) / 800))).astype(
        np.int16
    )
    assert "rumble" in check_speech(hum).reason


@needs_espeak
def test_check_speech_passes_speech_and_uncovered_speech_measures_gaps():
    speech = tts.synthesize("you take bravo and I take delta")
    verdict = check_speech(speech)
    assert verdict.speech, verdict
    seconds = len(speech) / SAMPLE_RATE
    assert uncovered_speech(speech, [(0.0, seconds)]) == 0.0
    assert uncovered_speech(speech, []) > 0.5 * seconds
    first_half = uncovered_speech(speech, [(0.0, seconds / 2)])
    assert 0.2 * seconds < first_half < 0.6 * seconds


# -- endpointing ------------------------------------------------------------------------------


def silence(seconds: float) -> np.ndarray:
    return np.zeros(round(seconds * SAMPLE_RATE), np.int16)


@needs_espeak
@pytest.mark.parametrize("chunk", [480, 777, 4096])
def test_endpointing_splits_two_commands_separated_by_silence(chunk):
    one, two = tts.synthesize("robot, extinguish fire charlie"), tts.synthesize("accept")
    stream = np.concatenate([silence(0.6), one, silence(1.2), two, silence(0.6)])
    utts = list(UtteranceSplitter().split(ArraySource(stream).chunks(chunk)))
    assert len(utts) == 2
    first_end, second_start = 0.6 + len(one) / SAMPLE_RATE, 0.6 + len(one) / SAMPLE_RATE + 1.2
    assert utts[0].start < 0.7 and abs(utts[0].end - first_end) < 0.6
    assert abs(utts[1].start - second_start) < 0.4
    assert utts[0].seconds > 0.8 * len(one) / SAMPLE_RATE
    assert all(u.samples.dtype == np.int16 for u in utts)


@needs_espeak
def test_endpointing_at_the_end_of_a_stream_and_long_utterances():
    speech = tts.synthesize("you take bravo and I take delta and both take fire echo")
    utts = list(UtteranceSplitter().split([np.concatenate([silence(0.5), speech])]))
    assert len(utts) == 1  # the stream ends in speech: flushed
    pieces = list(UtteranceSplitter(max_seconds=0.8).split([speech, silence(1.0)]))
    assert len(pieces) >= 2 and all(p.seconds <= 0.8 + 0.05 for p in pieces)


def test_endpointing_silence_and_bad_input():
    assert list(UtteranceSplitter().split([silence(2.0)])) == []
    with pytest.raises(InvalidParameterError, match="vad_mode=7"):
        UtteranceSplitter(vad_mode=7)
    with pytest.raises(InvalidParameterError, match="expected 1-D int16"):
        list(UtteranceSplitter().split([np.zeros(1000, np.float64)]))


# -- microphone -------------------------------------------------------------------------------


class _Refuse(importlib.abc.MetaPathFinder):
    def __init__(self, error: Exception):
        self.error = error

    def find_spec(self, name, path=None, target=None):
        if name == "sounddevice":
            raise self.error
        return None


@pytest.mark.parametrize(
    "error, match",
    [
        (OSError("PortAudio library not found"), "apt-get install libportaudio2"),
        (ImportError("No module named 'sounddevice'"), "pip install sounddevice"),
    ],
)
def test_missing_portaudio_or_sounddevice_is_a_clear_error(monkeypatch, error, match):
    monkeypatch.delitem(sys.modules, "sounddevice", raising=False)
    monkeypatch.setattr(sys, "meta_path", [_Refuse(error), *sys.meta_path])
    with pytest.raises(AudioDeviceError, match=match):
        A.MicrophoneSource()


def test_no_input_device_is_a_clear_error(monkeypatch):
    fake = types.ModuleType("sounddevice")

    class PortAudioError(Exception):
        pass

    def query_devices(device=None, kind=None):
        if kind == "input":
            raise PortAudioError("Error querying device -1")
        return [{"name": "speakers", "max_input_channels": 0}]

    fake.PortAudioError = PortAudioError
    fake.query_devices = query_devices
    monkeypatch.setitem(sys.modules, "sounddevice", fake)
    with pytest.raises(AudioDeviceError, match=r"no input sound device None .*record: none"):
        A.MicrophoneSource()


ASOUNDRC = """
pcm.!default {{ type asym; playback.pcm "nullout"; capture.pcm "filein" }}
pcm.nullout {{ type null }}
pcm.filein {{ type file; slave.pcm "nullin"; file "/dev/null"; infile "{raw}"; format "raw" }}
pcm.nullin {{ type plug; slave {{ pcm "null"; rate 16000; channels 1; format S16_LE }} }}
"""

MIC_SCRIPT = """
import sys, numpy as np
try:
    import sounddevice
except OSError as e:
    print("PortAudio missing:", e); sys.exit(77)
from perturb_robot.hardware.speech.audio import MicrophoneSource
from perturb_robot.hardware.speech.errors import AudioDeviceError
try:
    got = np.concatenate(list(MicrophoneSource(max_seconds={seconds}).chunks(1024)))
except AudioDeviceError as e:
    print("no ALSA capture device:", e); sys.exit(77)
np.save(sys.argv[1], got)
mic = MicrophoneSource(max_seconds={seconds})
if {recognize}:
    from perturb_robot.hardware.speech.recognizer import PocketsphinxRecognizer
    for h in PocketsphinxRecognizer().listen(mic):
        print("HEARD", h.command.to_dict() if h.command else None)
"""


def run_as_microphone(tmp_path: Path, samples: np.ndarray, recognize: bool):
    """Run MicrophoneSource in a child whose ALSA default capture device reads ``samples``."""
    try:
        import sounddevice  # noqa: F401
    except OSError as e:
        pytest.skip(f"PortAudio is not installed (apt-get install libportaudio2): {e}")
    except ImportError:
        pytest.skip("sounddevice is not installed (pip install sounddevice)")
    raw = tmp_path / "mic.raw"
    samples.astype("<i2").tofile(raw)
    (tmp_path / ".asoundrc").write_text(ASOUNDRC.format(raw=raw))
    script = MIC_SCRIPT.format(seconds=len(samples) / SAMPLE_RATE, recognize=recognize)
    out = tmp_path / "got.npy"
    env = {"HOME": str(tmp_path), "PATH": "/usr/bin:/bin", "PYTHONPATH": str(REPO)}
    done = subprocess.run(
        [sys.executable, "-c", textwrap.dedent(script), str(out)],
        cwd=REPO,
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    if done.returncode == 77:
        pytest.skip(f"the ALSA file plugin could not be set up as a microphone: {done.stdout}")
    assert done.returncode == 0, done.stderr[-2000:]
    return np.load(out), done.stdout


def test_microphone_delivers_the_recorded_samples(tmp_path):
    samples = (np.arange(24000) % 300 * 97 - 14000).astype(np.int16)
    got, _ = run_as_microphone(tmp_path, samples, recognize=False)
    assert np.array_equal(got, samples)  # byte-identical, 16 kHz mono int16


@needs_espeak
@pytest.mark.slow
def test_microphone_to_commands(tmp_path):
    stream = np.concatenate(
        [
            silence(0.4),
            tts.synthesize("you take bravo and I take delta"),
            silence(1.0),
            # a lone "reject" is heard but mostly below the confidence threshold (README)
            tts.synthesize("no, I will take fire delta instead"),
            silence(0.6),
        ]
    )
    _, stdout = run_as_microphone(tmp_path, stream, recognize=True)
    heard = [line for line in stdout.splitlines() if line.startswith("HEARD")]
    assert heard == [
        "HEARD {'kind': 'suggest', 'human': 'D', 'robot': 'B'}",
        "HEARD {'kind': 'reject', 'human': 'D', 'robot': None}",
    ]


@pytest.mark.parametrize("rate", [1, 7_999, 192_001])
def test_to_mono16k_refuses_rates_outside_8_to_192_khz(rate):
    with pytest.raises(
        InvalidParameterError, match=f"sample rate {rate}: expected .*8000 to 192000"
    ):
        to_mono16k(np.zeros(10, np.int16), rate)


def test_noise_floor_is_fixed_per_utterance_and_sits_below_its_active_power():
    t = np.arange(16000) / SAMPLE_RATE
    voiced = (8000 * np.sin(2 * np.pi * 220 * t) * (np.sin(2 * np.pi * 3 * t) > 0)).astype(np.int16)
    x = np.concatenate([np.zeros(4000, np.int16), voiced, np.zeros(4000, np.int16)])
    y = A.with_noise_floor(x)
    assert y.dtype == np.int16 and len(y) == len(x)
    assert np.array_equal(y, A.with_noise_floor(x))  # the same audio hears the same floor
    other = x.copy()
    other[0] = 1
    assert not np.array_equal(y[1:] - x[1:], A.with_noise_floor(other)[1:] - x[1:])
    noise = (y.astype(float) - x)[:4000]  # where the input was digital silence
    below = 10 * np.log10(A.active_power(x) / np.mean(noise**2))
    assert abs(below - A.FLOOR_DB) < 1.0
    assert len(A.with_noise_floor(np.zeros(0, np.int16))) == 0


# -- spectral subtraction of the background before the speech ---------------------------------


def _fan_then_tone(seconds_lead: float = 0.25, seed: int = 0):
    from perturb_robot.hardware.speech.benchmark import fan_noise

    rng = np.random.default_rng(seed)
    n = int(1.5 * SAMPLE_RATE)
    noise = 300 * fan_noise(n, rng)
    t = np.arange(n) / SAMPLE_RATE
    tone = 6000 * np.sin(2 * np.pi * 440 * t) * (t >= seconds_lead)
    return np.clip(noise + tone, -32768, 32767).astype(np.int16), noise, tone


def test_spectral_subtraction_is_the_same_block_by_block():
    from perturb_robot.hardware.speech.audio import lead_noise, spectral_subtract

    a, _, _ = _fan_then_tone()
    noise = lead_noise(a)
    assert noise is not None
    whole = spectral_subtract(a, 0, len(a), noise)
    blocks = [spectral_subtract(a, i, min(i + 1600, len(a)), noise) for i in range(0, len(a), 1600)]
    np.testing.assert_array_equal(whole, np.concatenate(blocks))


def test_spectral_subtraction_removes_the_background_and_keeps_the_signal():
    from perturb_robot.hardware.speech.audio import lead_noise, spectral_subtract

    a, noise, tone = _fan_then_tone()
    y = spectral_subtract(a, 0, len(a), lead_noise(a)).astype(np.float64)
    lead = slice(640, 3200)  # after the first frame (the very first samples are kept)
    assert np.mean(y[lead] ** 2) < np.mean(noise[lead] ** 2) / 4  # over 6 dB less background
    later = slice(8000, 20000)
    kept = np.mean(y[later] ** 2) / np.mean(tone[later] ** 2)
    assert 0.8 < kept < 1.2  # the tone, 26 dB over the fan, passes


def test_lead_noise_only_from_a_quiet_lead():
    from perturb_robot.hardware.speech.audio import lead_noise

    a, _, _ = _fan_then_tone(seconds_lead=0.0)  # the tone from the first sample
    assert lead_noise(a) is None
    assert lead_noise(np.zeros(16000, np.int16)) is None  # digital silence: nothing to remove
    assert lead_noise(_fan_then_tone()[0][:1000]) is None  # no lead yet
    assert lead_noise(_fan_then_tone()[0]) is not None
