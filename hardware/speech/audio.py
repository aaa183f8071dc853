"""Audio in: one source interface for WAV files, arrays and the microphone, and endpointing.

Every source yields 16 kHz mono int16 chunks (:data:`SAMPLE_RATE`), whatever it reads.
:class:`UtteranceSplitter` cuts such a stream into utterances with pocketsphinx's
voice-activity endpointer.
"""

from __future__ import annotations

import math
import os
import queue
import struct
import warnings
import zlib
from abc import ABC, abstractmethod
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import scipy.io.wavfile
import scipy.signal

from perturb_robot.errors import InvalidParameterError
from perturb_robot.hardware.speech.errors import AudioDeviceError, AudioFileError

SAMPLE_RATE = 16_000
CHUNK = 1024  # samples per chunk handed to a recognizer (64 ms)
# silence (or background) before and after an utterance as a microphone and the endpointer
# deliver it; the benchmark's utterances and a rehearsal voice's have it too
UTTERANCE_PAD_S = 0.25
RATE_RANGE = (8_000, 192_000)  # sample rates accepted (Hz): telephone to studio audio
MAX_CHANNELS = 32
SAMPLE_BITS = (8, 16, 24, 32, 64)
MAX_WAV_SECONDS = 600.0  # a WAV file is one utterance (or a short recording), not hours


def to_mono16k(data: np.ndarray, rate: int) -> np.ndarray:
    """``data`` (samples × channels, any WAV sample type) as 16 kHz mono int16.

    Integers are scaled by their full range, floats taken as −1…1; channels are averaged;
    the rate is changed by polyphase resampling."""
    low, high = RATE_RANGE
    if isinstance(rate, bool) or not isinstance(rate, int | np.integer) or not low <= rate <= high:
        raise InvalidParameterError(
            f"sample rate {rate!r}: expected an integer from {low} to {high} Hz"
        )
    a = np.asarray(data)
    if a.ndim not in (1, 2):
        raise InvalidParameterError(
            f"audio of shape {a.shape}: expected (samples,) or (samples, channels)"
        )
    if a.dtype == np.int16 and a.ndim == 1 and rate == SAMPLE_RATE:
        return a
    if a.dtype == np.uint8:
        x = (a.astype(np.float64) - 128.0) / 128.0
    elif np.issubdtype(a.dtype, np.integer):
        x = a.astype(np.float64) / float(-np.iinfo(a.dtype).min)
    elif np.issubdtype(a.dtype, np.floating):
        x = a.astype(np.float64)
    else:
        raise InvalidParameterError(f"audio samples of type {a.dtype}: expected integers or floats")
    if x.ndim == 2:
        x = x.mean(axis=1)
    if len(x) and rate != SAMPLE_RATE:
        g = math.gcd(SAMPLE_RATE, int(rate))
        x = scipy.signal.resample_poly(x, SAMPLE_RATE // g, int(rate) // g)
    return np.clip(np.round(x * 32768.0), -32768, 32767).astype(np.int16)


def active_power(samples: np.ndarray) -> float:
    """Mean power of the 25 ms frames within 30 dB of the loudest (the speech, not pauses)."""
    x = np.asarray(samples, dtype=np.float64)
    if len(x) < 400:
        return float(np.mean(x**2) + 1e-9) if len(x) else 1e-9
    frames = np.lib.stride_tricks.sliding_window_view(x, 400)[::160]
    p = (frames**2).mean(axis=1)
    return float(p[p >= p.max() / 1000].mean() + 1e-9)


# The floor a recognizer's front end hears under every utterance (see with_noise_floor).
FLOOR_DB = 25.0  # below the utterance's active power (chosen on the benchmark's tuning half)
FLOOR_CUTOFF_HZ = 1000.0  # falling off above this (first order), as room noise does


def _floor_noise(samples: np.ndarray, index: int = 0) -> np.ndarray:
    """The floor's noise at unit power for ``samples`` (block ``index`` of an utterance): drawn
    from a generator seeded by their bytes and the index, so the same audio always hears the
    same floor while different utterances (and the silent blocks of one) hear independent ones
    (one shared noise draw would bias every result the same way)."""
    seed = (zlib.crc32(np.ascontiguousarray(samples).tobytes()), index)
    white = np.random.default_rng(seed).normal(0, 1, len(samples))
    b, a = scipy.signal.butter(1, FLOOR_CUTOFF_HZ / (SAMPLE_RATE / 2))
    x = scipy.signal.lfilter(b, a, white)
    return x / (x.std() + 1e-12)


def with_noise_floor(
    samples: np.ndarray,
    below_db: float = FLOOR_DB,
    level_from: np.ndarray | None = None,
    index: int = 0,
) -> np.ndarray:
    """``samples`` with a steady noise ``below_db`` under the active power of ``level_from``
    (default: ``samples`` themselves) added; ``index``: which block of an utterance they are.

    The acoustic model was trained on recordings, which always have a noise floor. Digital
    silence and empty frequency bands (synthetic speech; 8 kHz audio resampled) put log mel
    energies at the front end's floor, and the cepstra and their deltas far outside what the
    model knows: the first word after silence is heard as silence ("I take C" as "take c."). A
    floor 25 dB down changes nothing a real microphone does not already add."""
    a = np.asarray(samples)
    if not len(a):
        return a
    noise = _floor_noise(a, index)
    ref = a if level_from is None else level_from
    level = np.sqrt(active_power(ref) / 10 ** (below_db / 10))
    return np.clip(np.round(a + level * noise), -32768, 32767).astype(np.int16)


# spectral subtraction of the background heard before the speech (issue 12: noise)
DENOISE_FRAME = 640  # samples per analysis frame (40 ms, Hann)
DENOISE_HOP = 160  # 10 ms: 75 % overlap, and a whole number of hops per 0.1 s block
DENOISE_LEAD = 3200  # the first 0.2 s of an utterance: the background before the speech
DENOISE_OVER = 2.0  # noise power subtracted twice over (musical noise stays lower) ...
DENOISE_GAIN_FLOOR = 0.05  # ... down to this power gain at most
DENOISE_MARGIN_DB = 6.0  # the lead must be this much quieter than the loudest 0.1 s after it


def lead_noise(raw: np.ndarray) -> np.ndarray | None:
    """The background's power spectrum from the first :data:`DENOISE_LEAD` samples of an
    utterance (the mean over its whole frames), or None where that lead is not background: no
    lead yet, silence, or not :data:`DENOISE_MARGIN_DB` quieter than the loudest 0.1 s of
    ``raw`` (speech from the first sample)."""
    x = np.asarray(raw, np.float64)
    if len(x) < DENOISE_LEAD:
        return None
    lead = x[:DENOISE_LEAD]
    p_lead = float(np.mean(lead**2))
    blocks = [float(np.mean(x[i : i + 1600] ** 2)) for i in range(0, len(x) - 1599, 1600)]
    if p_lead <= 1.0 or not blocks or 10 * np.log10(max(blocks) / p_lead) < DENOISE_MARGIN_DB:
        return None
    w = np.hanning(DENOISE_FRAME)
    starts = range(0, DENOISE_LEAD - DENOISE_FRAME + 1, DENOISE_HOP)
    spectra = [np.abs(np.fft.rfft(w * lead[s : s + DENOISE_FRAME])) ** 2 for s in starts]
    return np.mean(spectra, axis=0)


def spectral_subtract(raw: np.ndarray, start: int, end: int, noise: np.ndarray) -> np.ndarray:
    """Samples ``start:end`` of ``raw`` with the power spectrum ``noise`` subtracted (weighted
    overlap-add of Hann frames on a fixed grid of :data:`DENOISE_HOP`): the same samples
    whatever block they are computed in, needing ``raw`` only to ``end`` + one frame."""
    x = np.asarray(raw, np.float64)
    n, hop = DENOISE_FRAME, DENOISE_HOP
    w = np.hanning(n)
    first, last = max(0, (start - n) // hop + 1), (end - 1) // hop
    starts = np.arange(first, last + 1) * hop
    padded = np.concatenate([x, np.zeros(n)])
    frames = padded[starts[:, None] + np.arange(n)] * w  # one row per frame
    spec = np.fft.rfft(frames, axis=1)
    power = np.abs(spec) ** 2
    gain = np.sqrt(np.maximum(1 - DENOISE_OVER * noise / np.maximum(power, 1e-12),
                              DENOISE_GAIN_FLOOR))  # fmt: skip
    y = np.fft.irfft(gain * spec, n, axis=1) * w
    span = np.arange(starts[0], starts[-1] + n)
    out_all = np.zeros(len(span))
    norm_all = np.zeros(len(span))
    for k, s in enumerate(starts - starts[0]):
        out_all[s : s + n] += y[k]
        norm_all[s : s + n] += w**2
    out = out_all[start - starts[0] : end - starts[0]]
    norm = norm_all[start - starts[0] : end - starts[0]]
    # the first samples of an utterance lie under the rising edge of the first frames only:
    # kept as they were rather than divided by a near-zero window sum
    full = norm > 0.5 * np.sum(w[::hop] ** 2)
    out = np.where(full, out / np.maximum(norm, 1e-6), x[start:end])
    return np.clip(np.round(out), -32768, 32767).astype(np.int16)


def check_audio(audio: np.ndarray) -> np.ndarray:
    """``audio`` as an array, refused unless 1-D int16 (16 kHz mono)."""
    a = np.asarray(audio)
    if a.dtype != np.int16 or a.ndim != 1:
        raise InvalidParameterError(
            f"audio of {a.dtype} {a.shape}: expected 1-D int16 samples at {SAMPLE_RATE} Hz "
            "(see perturb_robot.hardware.speech.audio.to_mono16k)"
        )
    return a


def check_chunk(chunk_samples: int) -> int:
    if isinstance(chunk_samples, bool) or not isinstance(chunk_samples, int) or chunk_samples < 1:
        raise InvalidParameterError(f"chunk_samples={chunk_samples!r}: expected an integer >= 1")
    return chunk_samples


class AudioSource(ABC):
    """Something that yields 16 kHz mono int16 audio in chunks."""

    sample_rate: int = SAMPLE_RATE

    @abstractmethod
    def chunks(self, chunk_samples: int = CHUNK) -> Iterator[np.ndarray]:
        """The audio in chunks of ``chunk_samples`` (the last may be shorter)."""

    def read_all(self) -> np.ndarray:
        parts = list(self.chunks())
        return np.concatenate(parts) if parts else np.zeros(0, np.int16)

    def close(self) -> None:  # noqa: B027 (optional hook, not abstract)
        """Release what the source holds (nothing by default)."""

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class ArraySource(AudioSource):
    """Audio already in memory (any rate and sample type; converted on construction)."""

    def __init__(self, samples: np.ndarray, sample_rate: int = SAMPLE_RATE):
        self.samples = to_mono16k(samples, sample_rate)

    @property
    def seconds(self) -> float:
        return len(self.samples) / SAMPLE_RATE

    def chunks(self, chunk_samples: int = CHUNK) -> Iterator[np.ndarray]:
        check_chunk(chunk_samples)
        for i in range(0, len(self.samples), chunk_samples):
            yield self.samples[i : i + chunk_samples]


@dataclass(frozen=True)
class WavHeader:
    """What a WAV file's header declares."""

    format_code: int
    channels: int
    rate: int
    bits: int
    data_bytes: int | None  # None: no data chunk before the end of the file (or RF64)

    @property
    def seconds(self) -> float | None:
        frame = self.channels * max(1, self.bits // 8)
        return None if self.data_bytes is None else self.data_bytes / frame / self.rate


def read_wav_header(path: str | os.PathLike) -> WavHeader:
    """The RIFF/WAVE header of ``path``, checked before any sample is read: a readable ``fmt``
    chunk, 1–32 channels, a sample rate in :data:`RATE_RANGE`, 8/16/24/32/64-bit samples and at
    most :data:`MAX_WAV_SECONDS` of audio. Raises :class:`AudioFileError` naming the bad value
    and what would be valid."""
    name = repr(str(path))
    with open(path, "rb") as f:
        riff = f.read(12)
        if len(riff) < 12 or riff[:4] not in (b"RIFF", b"RIFX", b"RF64") or riff[8:] != b"WAVE":
            raise AudioFileError(
                f"{name} is not a WAV file (starts {riff[:12]!r}, {len(riff)} bytes): expected a "
                "RIFF/WAVE header"
            )
        order = ">" if riff[:4] == b"RIFX" else "<"
        fmt = None
        data_bytes = None
        while True:
            head = f.read(8)
            if len(head) < 8:
                break
            cid, size = head[:4], struct.unpack(order + "I", head[4:])[0]
            if cid == b"fmt ":
                fmt = f.read(size)
                if len(fmt) < min(size, 16):
                    raise AudioFileError(
                        f"{name} ends inside its fmt chunk ({len(fmt)} of {size} bytes): "
                        "expected a complete RIFF/WAVE header"
                    )
                if len(fmt) < 16:
                    raise AudioFileError(
                        f"{name}: fmt chunk of {len(fmt)} bytes: expected at least 16 (format, "
                        "channels, rate, bytes per second, block size, bits)"
                    )
            elif cid == b"data":
                data_bytes = None if riff[:4] == b"RF64" else size
                break
            else:
                f.seek(size + (size & 1), os.SEEK_CUR)
    if fmt is None:
        raise AudioFileError(f"{name} has no fmt chunk: expected a RIFF/WAVE header with one")
    code, channels, rate, _, _, bits = struct.unpack(order + "HHIIHH", fmt[:16])
    if not 1 <= channels <= MAX_CHANNELS:
        raise AudioFileError(f"{name} declares {channels} channels: expected 1 to {MAX_CHANNELS}")
    low, high = RATE_RANGE
    if not low <= rate <= high:
        raise AudioFileError(
            f"{name} declares a sample rate of {rate} Hz: expected {low} to {high} Hz"
        )
    if bits not in SAMPLE_BITS:
        raise AudioFileError(
            f"{name} declares {bits}-bit samples: expected one of "
            + ", ".join(map(str, SAMPLE_BITS))
        )
    header = WavHeader(code, channels, rate, bits, data_bytes)
    if header.seconds is not None and header.seconds > MAX_WAV_SECONDS:
        raise AudioFileError(
            f"{name} declares {header.seconds:.0f} s of audio: expected at most "
            f"{MAX_WAV_SECONDS:g} s (one utterance per file)"
        )
    return header


class WavSource(ArraySource):
    """A WAV file, resampled to 16 kHz mono int16 if it is not already. The header is checked
    (:func:`read_wav_header`) before the samples are read."""

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        if not self.path.is_file():
            raise AudioFileError(f"WAV file {str(self.path)!r} does not exist or is not a file")
        try:
            self.header = read_wav_header(self.path)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # a short data chunk: read what is there
                rate, data = scipy.io.wavfile.read(self.path)
        except (ValueError, OSError, EOFError, struct.error, ZeroDivisionError) as e:
            raise AudioFileError(
                f"{str(self.path)!r} is not a readable WAV file ({e}): expected RIFF/WAVE PCM "
                "or float audio"
            ) from e
        if np.asarray(data).ndim == 2 and data.shape[1] == 0:
            raise AudioFileError(f"{str(self.path)!r} has no audio channels")
        super().__init__(data, int(rate))
        self.original_rate = int(rate)
        self.original_channels = 1 if np.asarray(data).ndim == 1 else int(data.shape[1])


def write_wav(path: str | os.PathLike, samples: np.ndarray) -> Path:
    """Write 16 kHz mono int16 ``samples`` as a WAV file."""
    path = Path(path)
    scipy.io.wavfile.write(path, SAMPLE_RATE, to_mono16k(samples, SAMPLE_RATE))
    return path


# -- the microphone ---------------------------------------------------------------------------


def import_sounddevice():
    """``sounddevice``, imported on first use, or :class:`AudioDeviceError` saying what to
    install."""
    try:
        import sounddevice
    except ImportError as e:
        raise AudioDeviceError(
            f"the Python package sounddevice is missing ({e}): pip install sounddevice"
        ) from e
    except OSError as e:  # sounddevice raises OSError when libportaudio cannot be loaded
        raise AudioDeviceError(
            f"sounddevice cannot load PortAudio ({e}): apt-get install libportaudio2"
        ) from e
    return sounddevice


def input_devices() -> list[str]:
    """Names of the sound devices that can record (empty when there are none)."""
    sd = import_sounddevice()
    return [d["name"] for d in sd.query_devices() if d["max_input_channels"] > 0]


class MicrophoneSource(AudioSource):
    """The microphone through sounddevice/PortAudio, 16 kHz mono int16.

    ``device`` is a sounddevice device name or index (None: the default input).
    :meth:`chunks` records until ``max_seconds`` of audio have arrived (None: until
    :meth:`stop`). A device that cannot record at 16 kHz is opened at its own rate and each
    block resampled."""

    def __init__(
        self,
        device: int | str | None = None,
        *,
        max_seconds: float | None = None,
        timeout: float = 2.0,
    ):
        if max_seconds is not None and not (
            isinstance(max_seconds, int | float) and max_seconds > 0
        ):
            raise InvalidParameterError(
                f"max_seconds={max_seconds!r}: expected a number > 0 or None"
            )
        self._sd = import_sounddevice()
        self.device = device
        self.max_seconds = max_seconds
        self.timeout = timeout
        self.overflows = 0
        self._stopped = False
        try:
            info = self._sd.query_devices(device, kind="input")
        except (ValueError, self._sd.PortAudioError) as e:
            names = input_devices()
            raise AudioDeviceError(
                f"no input sound device {device!r} ({e}); devices that can record: "
                f"{names or 'none'}"
            ) from e
        self.device_name = str(info["name"])
        self.device_rate = int(info["default_samplerate"])

    def stop(self) -> None:
        """End :meth:`chunks` after the block being recorded."""
        self._stopped = True

    def _open(self, rate: int, chunk_samples: int, blocks: queue.Queue):
        def callback(indata, frames, time, status) -> None:
            if status.input_overflow:
                self.overflows += 1
            blocks.put(indata[:, 0].copy())

        blocksize = max(1, round(chunk_samples * rate / SAMPLE_RATE))
        return self._sd.InputStream(
            samplerate=rate,
            channels=1,
            dtype="int16",
            blocksize=blocksize,
            device=self.device,
            callback=callback,
        )

    def chunks(self, chunk_samples: int = CHUNK) -> Iterator[np.ndarray]:
        check_chunk(chunk_samples)
        blocks: queue.Queue = queue.Queue()
        self._stopped = False
        rate = SAMPLE_RATE
        try:
            stream = self._open(rate, chunk_samples, blocks)
        except self._sd.PortAudioError:
            rate = self.device_rate
            try:
                stream = self._open(rate, chunk_samples, blocks)
            except self._sd.PortAudioError as e:
                raise AudioDeviceError(
                    f"cannot record from {self.device_name!r} at {SAMPLE_RATE} or "
                    f"{rate} Hz mono: {e}"
                ) from e
        limit = None if self.max_seconds is None else round(self.max_seconds * SAMPLE_RATE)
        got = 0
        with stream:
            while not self._stopped and (limit is None or got < limit):
                try:
                    block = blocks.get(timeout=self.timeout)
                except queue.Empty:
                    raise AudioDeviceError(
                        f"no audio from {self.device_name!r} for {self.timeout} s"
                    ) from None
                block = to_mono16k(block, rate)
                if limit is not None:
                    block = block[: limit - got]
                got += len(block)
                yield block


# -- is it speech? ---------------------------------------------------------------------------

GATE_FRAME = 400  # 25 ms analysis frames
GATE_HOP = 160  # every 10 ms
GATE_RANGE_DB = 30.0  # frames within this of the loudest are "active"
GATE_FLOOR_RMS = 30.0  # below this (int16 units) a frame is silence
GATE_MIN_STD_DB = 3.0  # speech rises and falls by syllable; steady noise does not
GATE_MAX_FLATNESS = 0.35  # white noise is spectrally flat (≈0.53); voiced speech is not
GATE_MIN_BAND = 0.1  # share of power in 200–4000 Hz; rumble has next to none


@dataclass(frozen=True)
class SpeechCheck:
    """A noise gate's verdict on one utterance. ``reason`` is None when it may be speech.

    ``level_std_db``: spread of frame levels over the active frames; ``flatness``: the 20th
    percentile of their spectral flatness; ``band``: the share of their power in 200–4000 Hz."""

    reason: str | None
    level_std_db: float = 0.0
    flatness: float = 0.0
    band: float = 0.0

    @property
    def speech(self) -> bool:
        return self.reason is None


def check_speech(samples: np.ndarray) -> SpeechCheck:
    """Whether 16 kHz int16 ``samples`` may hold speech: some frame above the silence floor,
    and over the active frames a level that varies (≥ 3 dB spread), a spectrum that is not
    flat and power in the speech band. Steady white, pink or brown noise fails; so does
    silence. A grammar decoder maps any sound onto some command, so recognizers ask this
    before they believe one."""
    x = np.asarray(samples, dtype=np.float64)
    if len(x) < GATE_FRAME:
        return SpeechCheck("too short to be speech")
    frames = np.lib.stride_tricks.sliding_window_view(x, GATE_FRAME)[::GATE_HOP]
    level = 10.0 * np.log10((frames**2).mean(axis=1) + 1e-3)
    active = level > max(level.max() - GATE_RANGE_DB, 20.0 * np.log10(GATE_FLOOR_RMS))
    if active.sum() < 5:
        return SpeechCheck("silence")
    power = np.abs(np.fft.rfft(frames[active] * np.hanning(GATE_FRAME), axis=1)) ** 2 + 1e-6
    flat = np.exp(np.mean(np.log(power), axis=1)) / np.mean(power, axis=1)
    freqs = np.fft.rfftfreq(GATE_FRAME, 1.0 / SAMPLE_RATE)
    band = float(power[:, (freqs >= 200) & (freqs <= 4000)].sum() / power.sum())
    std = float(level[active].std())
    flatness = float(np.percentile(flat, 20))
    reason = None
    if std < GATE_MIN_STD_DB:
        reason = f"steady sound, not speech (level spread {std:.1f} dB < {GATE_MIN_STD_DB})"
    elif flatness > GATE_MAX_FLATNESS:
        reason = f"noise, not speech (spectral flatness {flatness:.2f} > {GATE_MAX_FLATNESS})"
    elif band < GATE_MIN_BAND:
        reason = f"rumble, not speech ({band:.2f} of the power in 200-4000 Hz < {GATE_MIN_BAND})"
    return SpeechCheck(reason, std, flatness, band)


COVER_RANGE_DB = 20.0  # frames within this of the loudest count as speech for coverage
COVER_ABOVE_FLOOR_DB = 6.0  # ... and this far above the noise floor (its 10th percentile)


def uncovered_speech(samples: np.ndarray, words: list[tuple[float, float]]) -> float:
    """Seconds of loud audio (within 20 dB of the loudest 10 ms frame and 6 dB above the noise
    floor, so that steady background noise is not counted) that lie outside every word span
    ``(start, end)`` in seconds. A decoder whose grammar search did not reach its end
    returns a shorter command and labels the rest silence; this measures that rest."""
    x = np.asarray(samples, dtype=np.float64)
    if len(x) < GATE_FRAME:
        return 0.0
    padded = np.concatenate([np.zeros(GATE_FRAME // 2 - GATE_HOP // 2), x, np.zeros(GATE_FRAME)])
    frames = np.lib.stride_tricks.sliding_window_view(padded, GATE_FRAME)[::GATE_HOP]
    frames = frames[: len(x) // GATE_HOP + 1]
    level = 10.0 * np.log10((frames**2).mean(axis=1) + 1e-3)
    floor = np.percentile(level, 10)
    loud = level > max(level.max() - COVER_RANGE_DB, floor + COVER_ABOVE_FLOOR_DB)
    covered = np.zeros(len(level), dtype=bool)
    hop_s = GATE_HOP / SAMPLE_RATE
    for start, end in words:
        covered[max(0, int(start / hop_s)) : int(np.ceil(end / hop_s)) + 1] = True
    return float((loud & ~covered).sum() * hop_s)


# -- endpointing ------------------------------------------------------------------------------


@dataclass(frozen=True)
class Utterance:
    """One stretch of speech: its samples and where it lies in the stream (seconds)."""

    samples: np.ndarray
    start: float
    end: float

    @property
    def seconds(self) -> float:
        return len(self.samples) / SAMPLE_RATE


class UtteranceSplitter:
    """Cuts a 16 kHz stream into utterances with ``pocketsphinx.Endpointer``.

    ``window`` seconds of which a fraction ``ratio`` must be speech (or silence) switch state;
    ``vad_mode`` 0–3 is the voice-activity detector's strictness; an utterance longer than
    ``max_seconds`` is cut there."""

    def __init__(
        self,
        window: float = 0.3,
        ratio: float = 0.9,
        vad_mode: int = 0,
        max_seconds: float = 15.0,
    ):
        if vad_mode not in (0, 1, 2, 3):
            raise InvalidParameterError(f"vad_mode={vad_mode!r}: expected 0, 1, 2 or 3")
        if not (isinstance(max_seconds, int | float) and max_seconds > 0):
            raise InvalidParameterError(f"max_seconds={max_seconds!r}: expected a number > 0")
        self.window, self.ratio, self.vad_mode = window, ratio, vad_mode
        self.max_seconds = float(max_seconds)
        self._endpointer()  # check window and ratio now

    def _endpointer(self):
        from pocketsphinx import Endpointer

        try:
            return Endpointer(
                window=self.window,
                ratio=self.ratio,
                vad_mode=self.vad_mode,
                sample_rate=SAMPLE_RATE,
            )
        except (ValueError, TypeError) as e:
            raise InvalidParameterError(
                f"endpointer window={self.window!r} ratio={self.ratio!r}: {e}; expected a "
                "window of a few frames (e.g. 0.3 s) and 0 < ratio < 1"
            ) from e

    def split(self, chunks: Iterable[np.ndarray]) -> Iterator[Utterance]:
        """The utterances in a stream of int16 chunks of any length."""
        ep = self._endpointer()
        n = ep.frame_bytes // 2
        limit = round(self.max_seconds * SAMPLE_RATE)
        pending = np.zeros(0, np.int16)
        parts: list[bytes] = []
        size = 0
        start = 0.0

        def cut(end: float) -> Utterance:
            samples = np.frombuffer(b"".join(parts), dtype=np.int16).copy()
            parts.clear()
            return Utterance(samples, start, end)

        for chunk in chunks:
            chunk = np.asarray(chunk)
            if chunk.dtype != np.int16 or chunk.ndim != 1:
                raise InvalidParameterError(
                    f"audio chunk of {chunk.dtype} {chunk.shape}: expected 1-D int16 at 16 kHz"
                )
            pending = np.concatenate([pending, chunk])
            offset = 0
            while len(pending) - offset >= n:
                was_speech = ep.in_speech
                speech = ep.process(pending[offset : offset + n].tobytes())
                offset += n
                if speech is None:
                    continue
                if not was_speech:
                    start, size = ep.speech_start, 0
                parts.append(speech)
                size += len(speech) // 2
                if not ep.in_speech:
                    yield cut(ep.speech_end)
                elif size >= limit:
                    yield cut(start + size / SAMPLE_RATE)
                    start, size = start + size / SAMPLE_RATE, 0
            pending = pending[offset:]
        if ep.in_speech:
            speech = ep.end_stream(pending.tobytes())
            if speech is not None:
                parts.append(speech)
        if parts:
            yield cut(ep.speech_end)
