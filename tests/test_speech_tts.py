"""Speech out: espeak-ng, flite, festival and pico synthesis, the Speaker, and their errors."""

from __future__ import annotations

import io
import sys
import types

import numpy as np
import pytest

from perturb_robot.errors import InvalidParameterError
from perturb_robot.hardware.speech import tts
from perturb_robot.hardware.speech.audio import MAX_WAV_SECONDS, SAMPLE_RATE
from perturb_robot.hardware.speech.errors import AudioDeviceError, SynthesisError
from perturb_robot.team.protocol import Message

FIRE_NAMES = ("A", "B", "C", "D", "E", "WAIT")
needs_espeak = pytest.mark.skipif(
    not tts.available("espeak-ng"), reason="espeak-ng is not installed (apt-get install espeak-ng)"
)
needs_flite = pytest.mark.skipif(
    not tts.available("flite"), reason="flite is not installed (apt-get install flite)"
)
needs_pico = pytest.mark.skipif(
    not tts.available("pico"), reason="pico is not installed (pip install ttspico)"
)
needs_rhvoice = pytest.mark.skipif(
    not tts.available("rhvoice") or "bdl" not in tts.installed_variants("rhvoice"),
    reason=f"RHVoice's English voices are not installed ({tts.INSTALL['rhvoice']})",
)
needs_mbrola = pytest.mark.skipif(
    not tts.available("mbrola") or "mb-us1" not in tts.installed_variants("mbrola"),
    reason=f"MBROLA's English voices are not installed ({tts.INSTALL['mbrola']})",
)
SENTENCE = "I suggest: you take fire bravo, I take fire delta."


def voiced(samples: np.ndarray) -> float:
    """Seconds of the signal above a tenth of its peak."""
    return float((np.abs(samples) > 0.1 * np.abs(samples).max()).sum()) / SAMPLE_RATE


@pytest.mark.parametrize(
    "voice",
    [
        pytest.param("espeak-ng", marks=needs_espeak),
        pytest.param("flite", marks=needs_flite),
        pytest.param("pico", marks=needs_pico),
        pytest.param("rhvoice", marks=needs_rhvoice),
        pytest.param("mbrola", marks=needs_mbrola),
    ],
)
def test_synthesize_gives_16k_mono_int16_speech(voice):
    samples = tts.synthesize(SENTENCE, voice)
    assert samples.dtype == np.int16 and samples.ndim == 1
    assert 1.5 < len(samples) / SAMPLE_RATE < 8
    assert np.abs(samples).max() > 3000
    faster = tts.synthesize(SENTENCE, voice, speed=1.5)
    assert len(faster) < 0.85 * len(samples)


@needs_espeak
def test_espeak_variant_and_errors():
    other = tts.synthesize("robot, wait", variant="en-us+f2")
    assert len(other) > 0 and not np.array_equal(other, tts.synthesize("robot, wait"))
    with pytest.raises(SynthesisError, match="espeak-ng failed on 'robot, wait'"):
        tts.synthesize("robot, wait", variant="zz-no-such-voice")
    with pytest.raises(InvalidParameterError, match="variant='en us; rm'"):
        tts.synthesize("robot, wait", variant="en us; rm")


@needs_espeak
def test_text_longer_than_one_utterance_is_refused_before_synthesis():
    longest = ("I take fire bravo, you take fire delta. " * 60)[: tts.MAX_TEXT]
    assert len(tts.synthesize(longest, speed=0.5)) / SAMPLE_RATE < MAX_WAV_SECONDS
    with pytest.raises(InvalidParameterError, match=f"expected at most {tts.MAX_TEXT}, one"):
        tts.synthesize(longest + "x")
    if tts.available("pico"):  # digits one by one at half speed: more than a WAV file holds
        with pytest.raises(SynthesisError, match=r"\.\.\.: its audio declares \d+ s of audio"):
            tts.synthesize(("1234567890 " * 200)[: tts.MAX_TEXT], "pico", 0.5)
    for marks in ("...", "?! -", "\u2014"):
        with pytest.raises(InvalidParameterError, match="expected words to speak, not only marks"):
            tts.synthesize(marks)


def test_espeak_says_a_lone_capital_a_as_the_letter(tmp_path):
    argv, stdin = tts._command("you take A and I take E", "espeak-ng", "en-us", 1.0, tmp_path)
    assert stdin == "you take A, and I take E"
    assert "--stdin" in argv and "-w" in argv
    _, stdin = tts._command("I will take fire A", "espeak-ng", "en-us", 1.0, tmp_path)
    assert stdin == "I will take fire A"


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"voice": "sam"}, "voice 'sam'"),
        ({"speed": 0.1}, "speed=0.1"),
        ({"speed": True}, "speed=True"),
        ({"text": "  "}, "non-empty string"),
    ],
)
def test_synthesize_rejects_bad_arguments(kwargs, match):
    args = {"text": "accept", **kwargs}
    with pytest.raises(InvalidParameterError, match=match):
        tts.synthesize(**args)


def test_missing_program_says_what_to_install(monkeypatch):
    monkeypatch.setattr(tts.shutil, "which", lambda name: None)
    assert not tts.available("flite")
    with pytest.raises(SynthesisError, match="flite is not installed: apt-get install flite"):
        tts.synthesize("accept", "flite")


def test_speaker_shows_text_without_playing():
    out = io.StringIO()
    speaker = tts.Speaker(play=False, out=out)
    assert speaker.say_message(Message("robot", "suggest", 1, 3), FIRE_NAMES) is None
    assert speaker.say("OK, I accept.") is None
    assert out.getvalue() == f"robot: {SENTENCE}\nrobot: OK, I accept.\n"
    assert speaker.spoken == [SENTENCE, "OK, I accept."]
    with pytest.raises(InvalidParameterError, match="voice 'sam'"):
        tts.Speaker("sam")


def fake_sounddevice(monkeypatch, fail: bool) -> list:
    played: list = []
    fake = types.ModuleType("sounddevice")

    class PortAudioError(Exception):
        pass

    def play(samples, rate, device=None, blocking=False):
        if fail:
            raise PortAudioError("Error querying device -1")
        played.append((samples, rate, device, blocking))

    fake.PortAudioError, fake.play = PortAudioError, play
    monkeypatch.setitem(sys.modules, "sounddevice", fake)
    return played


@needs_espeak
def test_speaker_plays_through_sounddevice(monkeypatch):
    played = fake_sounddevice(monkeypatch, fail=False)
    samples = tts.Speaker(out=io.StringIO()).say("robot, wait")
    ((got, rate, device, blocking),) = played
    assert got is samples and rate == SAMPLE_RATE and device is None and blocking


def test_playing_without_a_device_is_a_clear_error(monkeypatch):
    fake_sounddevice(monkeypatch, fail=True)
    with pytest.raises(AudioDeviceError, match="cannot play audio on device None"):
        tts.play(np.zeros(100, np.int16))


@pytest.mark.skipif(not tts.available("festival"), reason="festival is not installed")
@pytest.mark.parametrize("variant", ["ked_diphone", "cmu_us_slt_arctic_hts"])
def test_festival_speaks_at_the_speed_asked(variant):
    """A diphone voice stretches its durations, an HTS voice (32 kHz, resampled) its rate."""
    slow, fast = (tts.synthesize("you take fire bravo", "festival", s, variant) for s in (0.8, 1.4))
    assert slow.dtype == np.int16 and np.abs(fast).max() > 1000
    assert 1.5 < len(slow) / len(fast) < 2.0  # 1.4 / 0.8 = 1.75


@pytest.mark.parametrize(
    "voice",
    [
        pytest.param(
            "festival",
            marks=pytest.mark.skipif(
                not tts.available("festival"), reason="festival is not installed"
            ),
        ),
        pytest.param("flite", marks=needs_flite),
        pytest.param("pico", marks=needs_pico),
        pytest.param("rhvoice", marks=needs_rhvoice),
        pytest.param("mbrola", marks=needs_mbrola),
    ],
)
def test_a_voice_the_program_does_not_offer_is_refused(voice):
    """flite would speak an unknown name with its default voice, RHVoice with its default one,
    festival and pico fail on it."""
    with pytest.raises(InvalidParameterError, match="no such voice here; expected one of"):
        tts.synthesize("accept", voice, 1.0, "no_such_voice")
    assert tts.DEFAULT_VARIANT[voice] in tts.installed_variants(voice)


@needs_rhvoice
def test_rhvoice_speaks_its_english_voices_at_the_speed_asked():
    offered = tts.installed_variants("rhvoice")
    assert {"alan", "bdl", "clb"} <= set(offered)
    slow, fast = (tts.synthesize("you take fire bravo", "rhvoice", s, "clb") for s in (0.8, 1.4))
    assert 1.5 < len(slow) / len(fast) < 2.0  # 1.4 / 0.8 = 1.75
    assert not np.array_equal(tts.synthesize("reject", "rhvoice", 1.0, "alan"),
                              tts.synthesize("reject", "rhvoice", 1.0, "bdl"))  # fmt: skip
    with pytest.raises(SynthesisError, match=r"made no audio of '.*' and no error: nothing in it"):
        tts.synthesize("\u043f\u0440\u0438\u0432\u0435\u0442", "rhvoice")  # Cyrillic


@needs_espeak
def test_text_the_program_says_only_silence_of_is_refused():
    """espeak-ng (and MBROLA through it) says nothing for a digit of another script."""
    with pytest.raises(SynthesisError, match="made only silence of '\u0663'"):
        tts.synthesize("\u0663", "espeak-ng")
    with pytest.raises(InvalidParameterError, match="voice 'MBROLA'"):
        tts.installed_variants("MBROLA")


@needs_mbrola
def test_mbrola_speaks_its_diphone_voices_through_espeak_ng():
    a, b = (tts.synthesize("you take fire bravo", "mbrola", 1.0, v) for v in ("mb-us1", "mb-us2"))
    assert not np.array_equal(a, b)
    plain = tts.synthesize("you take fire bravo", "espeak-ng", 1.0, "en-us")
    assert not np.array_equal(a[: len(plain)], plain[: len(a)])
    slow, fast = (tts.synthesize("you take fire bravo", "mbrola", s, "mb-us3") for s in (0.8, 1.4))
    assert 1.4 < len(slow) / len(fast) < 2.1  # 1.4 / 0.8 = 1.75


def test_mbrola_english_voices_are_those_listed_with_their_database(tmp_path):
    listing = """Pty Language       Age/Gender VoiceName          File                 Other
 7  af              --/M      afrikaans-mbrola-1 mb/mb-af1
11  en              --/M      en-afrikaans       mb/mb-af1-en
 3  en-uk           --/M      english-mb-en1     mb/mb-en1            (en-gb 3)(en 2)
 5  en-us           --/F      us-mbrola-1        mb/mb-us1            (en 8)
 5  en-us           --/M      us-mbrola-2        mb/mb-us2            (en 7)
"""
    for name in ("af1", "en1", "us1"):
        (tmp_path / name).mkdir()
        (tmp_path / name / name).write_bytes(b"db")
    (tmp_path / "us2").mkdir()  # a folder without its database
    assert tts._mbrola_english(listing, tmp_path) == ("mb-af1-en", "mb-en1", "mb-us1")
    assert tts._mbrola_english("", tmp_path) == ()


def test_rhvoice_english_voices_are_read_from_their_info_files(tmp_path):
    for name, info in [("bdl", "name=Bdl\nlanguage=English\n"), ("anna", "language=Russian\n"),
                       ("lyubov", "gender=female\nLanguage=English\n"), ("empty", "")]:  # fmt: skip
        (tmp_path / name).mkdir()
        (tmp_path / name / "voice.info").write_text(info)
    (tmp_path / "no-info").mkdir()
    assert tts._rhvoice_english(tmp_path) == ("bdl", "lyubov")
    assert tts._rhvoice_english(tmp_path / "missing") == ()


@needs_pico
@pytest.mark.parametrize("variant", ["en-US", "en-GB"])
def test_pico_speaks_at_the_speed_asked(variant):
    slow, fast = (tts.synthesize("you take fire bravo", "pico", s, variant) for s in (0.8, 1.4))
    loud = tts.synthesize("you take fire bravo and I take fire delta", "pico", 1.0, variant)
    assert 1000 < np.abs(loud).max() < 30000  # pico's own volume clips; tts's does not
    assert 1.5 < len(slow) / len(fast) < 2.0  # 1.4 / 0.8 = 1.75


@needs_pico
def test_pico_says_the_letter_a_not_the_article():
    """Pico reads a lone capital A as "a" (the article, shorter than the letter); tts gives it
    the letter's sound, as a person reads a fire's name."""
    letter = tts.synthesize("take fire A", "pico")
    assert len(letter) > len(tts.synthesize("take fire a", "pico")) + 0.05 * SAMPLE_RATE
    assert np.array_equal(letter, tts.synthesize("take fire eh", "pico"))


@needs_pico
def test_pico_refuses_markup_it_would_stop_on():
    """Pico's library stops its process on a tag it does not know; the text is refused first."""
    with pytest.raises(InvalidParameterError, match="pico reads < and > as markup"):
        tts.synthesize("take fire <spell>A</spell>", "pico")


@needs_pico
def test_pico_stopping_is_a_synthesis_error(monkeypatch):
    """Whatever ends pico's process without a WAV file is one SynthesisError, not a crash."""
    real = tts._command

    def marked(text, voice, variant, speed, out):
        argv, stdin = real(text, voice, variant, speed, out)
        return argv, "<spell>" + stdin  # what pico stops on

    monkeypatch.setattr(tts, "_command", marked)
    with pytest.raises(SynthesisError, match="failed on 'take fire B'"):
        tts.synthesize("take fire B", "pico")


@needs_pico
def test_the_pico_program_refuses_bad_arguments(tmp_path, capsys, monkeypatch):
    """Each in one line, exit 2, before anything is spoken (and no file made)."""
    from perturb_robot.hardware.speech import pico

    out = tmp_path / "x.wav"
    monkeypatch.setattr(sys, "stdin", io.StringIO("take fire B"))
    for argv, said in [
        (["en-US", "999", str(out)], "rate 999: expected 20 to 500"),
        (["en-US", "fast", str(out)], "rate 'fast': expected an integer 20 to 500"),
        (["en-US", "\u00b2", str(out)], "expected an integer"),
        (["en-us", "100", str(out)], "language 'en-us': expected one of de-DE, en-GB, en-US"),
        (["en-US", "100", str(tmp_path / "no" / "x.wav")], "expected a file in an existing folder"),
        (["en-US", "100", str(tmp_path)], "expected a file in an existing folder"),
        (["en-US", "100"], "expected LANGUAGE RATE OUT.wav, got 2 arguments"),
    ]:
        assert pico.main(argv) == 2, argv
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and said in err[0], (argv, err)
    monkeypatch.setattr(sys, "stdin", io.StringIO("  "))
    assert pico.main(["en-US", "100", str(out)]) == 2
    assert "no text" in capsys.readouterr().err
    assert not out.exists()


@pytest.mark.parametrize("text", ["hello\x00world", "\udcff"])
def test_text_no_program_can_take_is_refused(text):
    with pytest.raises(InvalidParameterError, match="without NUL or lone surrogates"):
        tts.synthesize(text, "espeak-ng")
