"""The second opinion: Moonshine tiny-en restricted to the command language, on synthesized
speech, and how pocketsphinx's result uses it."""

from __future__ import annotations

import functools
import subprocess
import sys

import numpy as np
import pytest

from perturb_robot.errors import InvalidParameterError
from perturb_robot.hardware.speech import benchmark, commands, tts
from perturb_robot.hardware.speech.commands import Command, SayAgain, normalize, parse, utterances
from perturb_robot.hardware.speech.errors import RecognizerError

pytest.importorskip("onnxruntime", reason="onnxruntime is not installed (pip install onnxruntime)")
moonshine = pytest.importorskip("perturb_robot.hardware.speech.moonshine")
try:
    moonshine.model_dir()
except RecognizerError as e:  # pragma: no cover - the README's set-up installs it
    pytest.skip(str(e), allow_module_level=True)
needs_espeak = pytest.mark.skipif(
    not tts.available("espeak-ng"), reason="espeak-ng is not installed (apt-get install espeak-ng)"
)


@functools.cache
def _decoder():
    return moonshine.MoonshineCommands()


def _sentences(node: dict, prefix: tuple = ()) -> set[str]:
    out = {" ".join(prefix)} if commands.END in node else set()
    for w, child in node.items():
        if w != commands.END:
            out |= _sentences(child, (*prefix, w))
    return out


def test_the_trie_holds_exactly_the_languages_sentences():
    sentences = _sentences(commands.sentence_trie())
    assert len(sentences) == 81849
    for letters in ("nato", "plain"):
        for text, command in utterances(letters):
            words = " ".join(normalize(text))
            assert words in sentences, text
            assert parse(words) == command
    assert "take fire foxtrot" not in sentences and "i will take a nap" not in sentences
    assert all(isinstance(parse(s), Command) for s in list(sentences)[::97])


def test_the_tokenizer_file_reads_as_the_decoder_expects():
    tokens = moonshine.read_tokens(moonshine.model_dir() / "tokenizer.bin")
    assert len(tokens) == 32768
    assert tokens[moonshine.BOS] == b"<s>" and tokens[moonshine.EOS] == b"</s>"
    assert b"." in tokens and "\u2581take".encode() in tokens


@needs_espeak
@pytest.mark.parametrize(
    "text",
    ["you take bravo and I take delta", "accept", "both take fire echo", "I will take charlie"],
)
def test_synthesized_commands_are_decoded_as_said(text):
    words = _decoder().decode(tts.synthesize(text, "espeak-ng"))
    assert parse(words) == parse(text)


@needs_espeak
def test_out_of_grammar_speech_still_comes_out_as_a_sentence_of_the_language():
    """It always answers with a command: refusing is pocketsphinx's and the rule's job."""
    words = _decoder().decode(tts.synthesize("I will take a nap", "espeak-ng"))
    assert isinstance(parse(words), Command)


def test_silence_decodes_to_some_sentence_or_none_without_error():
    words = _decoder().decode(np.zeros(16000, np.int16))
    assert words == "" or isinstance(parse(words), Command)


def test_a_folder_without_the_model_is_refused_in_one_line(tmp_path):
    with pytest.raises(RecognizerError, match=r"has no encoder_model\.ort.*--second-opinion none"):
        moonshine.MoonshineCommands(tmp_path)
    (tmp_path / "encoder_model.ort").write_bytes(b"not a model")
    (tmp_path / "decoder_model_merged.ort").write_bytes(b"not a model")
    (tmp_path / "tokenizer.bin").write_bytes(b"")
    with pytest.raises(RecognizerError, match="moonshine model"):
        moonshine.MoonshineCommands(tmp_path)


def test_a_model_that_is_not_moonshines_is_refused_in_one_line(tmp_path):
    import shutil

    for name in moonshine.MODEL_FILES:
        shutil.copy(moonshine.model_dir() / name, tmp_path / name)
    (tmp_path / "tokenizer.bin").write_bytes(b"junk")
    with pytest.raises(RecognizerError, match=r"tokenizer\.bin holds 1 tokens and no '\.'"):
        moonshine.MoonshineCommands(tmp_path)
    shutil.copy(moonshine.model_dir() / "tokenizer.bin", tmp_path / "tokenizer.bin")
    shutil.copy(tmp_path / "encoder_model.ort", tmp_path / "decoder_model_merged.ort")
    with pytest.raises(RecognizerError, match=r"and its decoder .*expected Moonshine's"):
        moonshine.MoonshineCommands(tmp_path)
    with pytest.raises(InvalidParameterError, match="beam"):
        moonshine.MoonshineCommands(beam=0)


def test_audio_shorter_than_the_encoder_takes_holds_no_sentence():
    d = _decoder()
    assert d.decode(np.zeros(moonshine.MIN_SAMPLES - 1, np.int16)) == ""
    assert d.decode(np.zeros(0, np.int16)) == ""
    words = d.decode(np.zeros(moonshine.MIN_SAMPLES, np.int16))  # the shortest it takes
    assert words == "" or isinstance(parse(words), Command)


def test_a_fire_letter_is_written_upper_case_only():
    """A lower-case "a" is the article: "I will take a nap" is no "I will take A"."""
    d = _decoder()
    assert d._spellings("a") == {d._tokenize(" A")} and d._spellings("i") == {d._tokenize(" I")}
    assert d._spellings("bravo") == {d._tokenize(" bravo"), d._tokenize(" Bravo")}


def test_the_worker_drops_unread_replies_and_is_replaced_when_it_stops(monkeypatch):
    worker = moonshine.shared()
    assert moonshine.shared() is worker and worker.alive
    blip = np.zeros(1600, np.int16)
    keys = [worker.send(blip) for _ in range(30)]  # nobody waits for these
    assert worker.receive(keys[-1]) == moonshine.MoonshineCommands().decode(blip)
    last = worker.send(blip)  # reads and drops whatever came back unasked
    assert worker._buffer == b"" or b"\n" not in worker._buffer
    worker.receive(last)
    monkeypatch.setattr(moonshine.os, "getpid", lambda: -1)  # as in a forked child
    child = moonshine.shared()
    assert child is not worker and child.alive
    monkeypatch.undo()
    child._proc.kill()
    child._proc.wait()
    with pytest.raises(RecognizerError, match=r"stopped.*--second-opinion none"):
        child.receive(child.send(blip))
    fresh = moonshine.shared()
    assert fresh is not child and fresh.alive
    worker.close()


def test_a_command_the_second_opinion_heard_too_is_believed_at_any_confidence():
    from perturb_robot.hardware.speech.recognizer import (
        PS_MIN_CONFIDENCE,
        PS_MIN_CONFIDENCE_SECOND,
        PocketsphinxRecognizer,
    )

    rec = PocketsphinxRecognizer()
    assert rec.min_confidence == PS_MIN_CONFIDENCE_SECOND
    assert rec.describe()["second_opinion"] == "moonshine tiny-en"
    cmd = parse("you take bravo")
    assert isinstance(cmd, Command)
    rec._second = "you take bravo"
    assert rec._doubt("you take bravo", cmd, 0.05) is None
    rec._second = "robot take fire bravo"  # the same command in other words
    assert rec._doubt("you take bravo", cmd, 0.05) is None
    rec._second = "you take delta"
    why = rec._doubt("you take bravo", cmd, 0.5)
    assert why is not None and "second opinion heard 'you take delta'" in why
    assert rec._doubt("you take bravo", cmd, 0.8) is None  # sure enough alone
    alone = PocketsphinxRecognizer(second_opinion=False)
    assert alone.min_confidence == PS_MIN_CONFIDENCE and alone.second_opinion is False
    assert alone.describe()["second_opinion"] is None


@needs_espeak
def test_the_recognizer_records_the_second_opinion():
    from perturb_robot.hardware.speech.recognizer import PocketsphinxRecognizer

    rec = PocketsphinxRecognizer()
    audio = tts.synthesize("you take bravo and I take delta", "espeak-ng")
    sure = rec.recognize(audio)
    assert sure.confidence is not None and sure.confidence >= rec.min_confidence
    assert sure.second is None  # sure alone: its answer is not waited for
    rec.ask_always = True
    h = rec.recognize(audio)
    assert h.second is not None and parse(h.second) == h.command == sure.command
    assert h.to_dict()["second_opinion"] == h.second
    assert rec.recognize(audio).second == h.second  # no state crosses utterances


def test_the_benchmark_re_thresholds_with_the_agreement():
    rec = {"command": {"kind": "suggest"}, "confidence": 0.1, "expected": {"kind": "suggest"}}
    agreed, disagreed = {**rec, "agrees": True}, {**rec, "agrees": False}
    out = benchmark.apply_threshold([agreed, disagreed, {**rec, "expected": None}], 0.75)
    assert out[0] is agreed
    assert out[1]["command"] is None and out[1]["outcome"] == "say_again"
    assert out[2]["outcome"] == "refused"
    rows = {r["threshold"]: r for r in benchmark.tune([{**agreed, "outcome": "right"}])["rows"]}
    assert rows[0.95]["right"] == 1.0


@needs_espeak
def test_hear_writes_the_second_opinion_where_it_was_asked(tmp_path):
    from perturb_robot.hardware.speech import hear
    from perturb_robot.hardware.speech.audio import write_wav
    from perturb_robot.hardware.speech.recognizer import PocketsphinxRecognizer

    path = write_wav(tmp_path / "a.wav", tts.synthesize("you take bravo", "espeak-ng"))
    rec = PocketsphinxRecognizer()
    rec.ask_always = True
    (entry,) = hear.hear_files([path], recognizer=rec)
    assert parse(entry["second_opinion"]) == parse("you take bravo")
    (alone,) = hear.hear_files([path], recognizer=PocketsphinxRecognizer(second_opinion=False))
    assert "second_opinion" not in alone


def test_a_bad_second_opinion_is_refused_in_one_line():
    from perturb_robot.hardware.speech.recognizer import second_opinion_arg

    with pytest.raises(InvalidParameterError, match=r"one of moonshine, moonshine\+net, none"):
        second_opinion_arg("whisper")
    assert second_opinion_arg("none") == (False, False)
    assert second_opinion_arg("moonshine") == (True, False)
    assert second_opinion_arg("moonshine+net") == (True, True)
    for argv in (["hear", "x.wav", "--second-opinion", "whisper"],
                 ["hear", "x.wav", "--engine", "vosk", "--second-opinion", "none"],
                 ["hear", "x.wav", "--engine", "commandnet", "--second-opinion", "none"],
                 ["session", "--io", "hardware", "--port", "emulator", "--participant", "X",
                  "--condition", "procedural-q",
                  "--speech-engine", "commandnet", "--second-opinion", "none"],
                 ["session", "--second-opinion", "none"]):  # fmt: skip
        p = subprocess.run(
            [sys.executable, "-m", "perturb_robot.cli", *argv], capture_output=True, text=True
        )
        assert p.returncode == 2, p.stderr
        assert len(p.stderr.strip().splitlines()) == 1, p.stderr
    assert isinstance(parse("take fire foxtrot"), SayAgain)
