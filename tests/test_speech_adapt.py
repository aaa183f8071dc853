"""Speaker adaptation of pocketsphinx's model (adapt.py): the file formats SphinxTrain needs, the
transcripts, the floor the adaptation audio hears, and the whole pipeline on a few utterances."""

from __future__ import annotations

import shutil
import struct

import numpy as np
import pytest

from perturb_robot.errors import InvalidParameterError
from perturb_robot.hardware.speech import adapt, model_files, tts
from perturb_robot.hardware.speech.recognizer import (
    ADAPTED_MODEL,
    MODEL_FILES,
    PocketsphinxRecognizer,
    acoustic_model_arg,
    make_recognizer,
)

pytest.importorskip("pocketsphinx", reason="pocketsphinx is not installed")
needs_espeak = pytest.mark.skipif(
    not tts.available("espeak-ng"), reason="espeak-ng is not installed (apt-get install espeak-ng)"
)
needs_sphinxtrain = pytest.mark.skipif(
    not (adapt.SPHINXTRAIN / "bw").is_file() or shutil.which("sphinx_fe") is None,
    reason="apt-get install sphinxtrain sphinxbase-utils pocketsphinx",
)


def _string(text: str) -> bytes:
    b = text.encode() + b"\0"
    return struct.pack("<I", len(b)) + b


def test_read_sendump_decodes_known_weights(tmp_path):
    # 2 senones, 1 stream, 3 codewords; stored byte b means weight 1.0001 ** -(b << shift)
    raw = np.array([[0, 10], [5, 0], [40, 1]], np.uint8)  # codeword × senone
    body = _string("title") + _string("feature_count 1") + _string("mixw_shift 10")
    body += struct.pack("<I", 0) + struct.pack("<II", 3, 2) + raw.tobytes()
    path = tmp_path / "sendump"
    path.write_bytes(body)
    w = adapt.read_sendump(path)
    assert w.shape == (2, 1, 3)
    expected = np.power(1.0001, -(raw.T.astype(float) * 1024))
    expected /= expected.sum(axis=1, keepdims=True)
    np.testing.assert_allclose(w[:, 0, :], expected)


def test_read_sendump_of_the_shipped_model():
    w = adapt.read_sendump(adapt.model_dir() / "en-us" / "sendump")
    assert w.shape == (5126, 3, 128)
    np.testing.assert_allclose(w.sum(axis=2), 1.0)
    assert (w > 0).all()


def test_read_sendump_refuses_a_truncated_file(tmp_path):
    body = _string("title") + _string("feature_count 1") + struct.pack("<I", 0)
    (tmp_path / "s").write_bytes(body + struct.pack("<II", 3, 2) + b"\0" * 5)
    with pytest.raises(InvalidParameterError, match="expected 6"):
        adapt.read_sendump(tmp_path / "s")


def test_write_s3_layout(tmp_path):
    a = np.arange(24, dtype=np.float32).reshape(2, 3, 4)
    adapt.write_s3(tmp_path / "m", a)
    data = (tmp_path / "m").read_bytes()
    end = data.index(b"endhdr\n") + len(b"endhdr\n")
    assert data.startswith(b"s3\nversion 1.0\n") and b"chksum0" not in data[:end]
    assert end % 4 == 0
    assert struct.unpack_from("=i", data, end)[0] == 0x11223344
    assert struct.unpack_from("=IIII", data, end + 4) == (2, 3, 4, 24)
    np.testing.assert_array_equal(np.frombuffer(data[end + 20 :], np.float32), a.ravel())
    with pytest.raises(InvalidParameterError):
        adapt.write_s3(tmp_path / "x", np.zeros((2, 2)))


def test_transcript_spells_as_the_dictionary():
    assert adapt.transcript("robot, extinguish fire C") == "robot extinguish fire c."
    assert adapt.transcript("I'll take E and you take alpha") == "i'll take e. and you take alpha"
    assert adapt.transcript("I suggest: you take fire B, I take fire D") == (
        "i suggest you take fire b. i take fire d."
    )


@needs_espeak
@pytest.mark.parametrize("denoise", [True, False])
def test_heard_utterance_is_what_the_recognizer_hears(denoise):
    from perturb_robot.hardware.speech.benchmark import mix

    speech = tts.synthesize("you take fire bravo and I take delta")
    a = mix(speech, 10.0, "fan", np.random.default_rng(3), [])  # background before the speech
    r = PocketsphinxRecognizer(denoise=denoise)
    r.start_utterance()
    for i in range(0, len(a), 1000):
        r.feed(a[i : i + 1000])
    r._advance(final=True)
    heard = PocketsphinxRecognizer.heard_utterance(a, denoise=denoise)
    np.testing.assert_array_equal(np.concatenate(r._floored), heard)
    assert not np.array_equal(heard, a)
    lead = slice(0, 3200)  # the fan noise alone: subtracted only with denoise
    plain = PocketsphinxRecognizer.heard_utterance(a, denoise=False)
    power = [float(np.mean(x[lead].astype(float) ** 2)) for x in (heard, plain)]
    assert (power[0] < 0.5 * power[1]) == denoise


@needs_espeak
@pytest.mark.skipif(not tts.available("flite"), reason="flite is not installed")
def test_flite_speakers_say_their_commands_again():
    once = list(adapt.utterances(2, speaker_limit=2, first_speaker=54))
    names = [sp.name for sp, _, _ in once]
    assert sorted(names) == ["espeak-ng:en-us-nyc+robert"] * 4 + ["flite:awb"] * 4
    thrice = list(adapt.utterances(2, speaker_limit=2, first_speaker=54, flite_repeats=3))
    # R = 1 is a prefix of R = 3; the repeats are flite's, other draws
    assert len(thrice) == 4 + 2 * 3 + 2
    for (sp, text, audio), (sp2, text2, audio2) in zip(once, thrice[: len(once)], strict=True):
        assert (sp, text) == (sp2, text2) and np.array_equal(audio, audio2)
    assert {sp.name for sp, _, _ in thrice[len(once) :]} == {"flite:awb"}
    with pytest.raises(InvalidParameterError, match="flite_repeats=0"):
        list(adapt.utterances(2, speaker_limit=1, flite_repeats=0))


def test_recognizer_refuses_a_missing_transform_or_model(tmp_path):
    with pytest.raises(InvalidParameterError, match="mllr"):
        PocketsphinxRecognizer(mllr=tmp_path / "none")
    with pytest.raises(InvalidParameterError, match="model"):
        PocketsphinxRecognizer(model=tmp_path)  # a directory with none of the files
    (tmp_path / "means").write_text("junk\n")  # pocketsphinx would stop the process on it
    with pytest.raises(InvalidParameterError, match="not a SphinxTrain parameter file"):
        PocketsphinxRecognizer(model=tmp_path)


def _gaussians(tmp_path, **files):
    """A model folder holding the shipped model's files under other names, or bytes given."""
    folder = tmp_path / f"model{len(list(tmp_path.iterdir()))}"  # a new one per call
    folder.mkdir()
    for name, what in files.items():
        data = what if isinstance(what, bytes) else (ADAPTED_MODEL / what).read_bytes()
        (folder / name).write_bytes(data)
    return folder


def _refused(folder, match):
    with pytest.raises(InvalidParameterError, match=match):
        PocketsphinxRecognizer(model=folder)
    with pytest.raises(InvalidParameterError, match=match):
        acoustic_model_arg(str(folder))


def test_swapped_means_and_variances_are_refused(tmp_path):
    _refused(_gaussians(tmp_path, means="variances", variances="means"),
             r"variance of -\d.* \(are means and variances swapped\?\)")  # fmt: skip


def _s3(words: np.ndarray, order: str = "<") -> bytes:
    """A SphinxTrain file of these 32-bit words after the mark, with its checksum."""
    w = np.asarray(words, np.uint32)
    head = b"s3\nversion 1.0\nchksum0 yes\n      endhdr\n"
    tail = np.array([model_files._checksum(w)], np.uint32)
    return head + np.concatenate([[0x11223344], w, tail]).astype(f"{order}u4").tobytes()


def _words(name: str) -> np.ndarray:
    """The shipped model file's words after the mark (checksum dropped), native order."""
    data = (ADAPTED_MODEL / name).read_bytes()
    return np.frombuffer(data[data.index(b"endhdr\n") + 11 : -4], "<u4").copy()


def test_model_files_cut_edited_or_shaped_otherwise_are_refused(tmp_path):
    means = (ADAPTED_MODEL / "means").read_bytes()
    assert _s3(_words("means")) == means  # the checksum as sphinxbase computes it
    _refused(_gaussians(tmp_path, means=means[:-100], variances="variances"), "truncated")
    edited = bytearray(means)
    edited[200:204] = np.float32(1.2345).tobytes()  # pocketsphinx: FATAL checksum error
    _refused(_gaussians(tmp_path, means=bytes(edited), variances="variances"), "fails its checksum")
    w = _words("means")
    n_mgau, n_feat, n_density = w[:3]
    veclen = w[3 : 3 + n_feat]
    fewer = n_density // 2  # a well-formed file of another model
    blk = n_mgau * fewer * veclen.sum()
    other = np.concatenate(
        [[n_mgau, n_feat, fewer], veclen, [blk], np.ones(blk, np.float32).view(np.uint32)]
    )
    _refused(_gaussians(tmp_path, means=_s3(other), variances="variances"), r"shaped \(42, 3, 64,")
    v = _words("variances")
    v[100] = np.array([np.nan], np.float32).view(np.uint32)[0]
    _refused(_gaussians(tmp_path, means="means", variances=_s3(v)), "not finite")
    tmat = _words("transition_matrices")
    ok = {"means": "means", "variances": "variances"}
    _refused(_gaussians(tmp_path, **ok, transition_matrices=_s3(tmat[:-7])), "truncated")
    tmat[10] = np.array([1.5], np.float32).view(np.uint32)[0]
    _refused(_gaussians(tmp_path, **ok, transition_matrices=_s3(tmat)), r"outside \[0, 1\]")
    sendump = (ADAPTED_MODEL / "sendump").read_bytes()
    for cut in (3000, sendump.index(b"\0\0\0\0") + 2, len(sendump) - 1):  # pocketsphinx: a crash
        _refused(_gaussians(tmp_path, **ok, sendump=sendump[:cut]), "truncated")
    linked = _gaussians(tmp_path, **ok)
    (linked / "sendump").symlink_to(tmp_path / "nothing")
    _refused(linked, "is not a file")
    (linked / "sendump").unlink()
    (linked / "transition_matrices").mkdir()
    _refused(linked, "is not a file")
    (odd := _gaussians(tmp_path, variances="variances")).joinpath("means").mkdir()
    with pytest.raises(InvalidParameterError, match="means': not a file"):
        acoustic_model_arg(str(odd))
    # the shipped files, copied, load; so do big-endian copies of them
    folder = _gaussians(tmp_path, means="means", variances="variances",
                        transition_matrices="transition_matrices", sendump="sendump")  # fmt: skip
    assert acoustic_model_arg(str(folder))
    for name in ("means", "variances", "transition_matrices"):
        (folder / name).write_bytes(_s3(_words(name), ">"))
    assert acoustic_model_arg(str(folder)) and PocketsphinxRecognizer(model=folder).acoustic


def test_the_default_recognizer_loads_the_adapted_model():
    r = PocketsphinxRecognizer()
    assert set(r.acoustic) == {"mean", "var", "tmat", "sendump"}
    assert all(str(ADAPTED_MODEL) in v for v in r.acoustic.values())
    assert PocketsphinxRecognizer(model=None).acoustic == {}
    assert make_recognizer("pocketsphinx", acoustic_model=None).acoustic == {}
    assert make_recognizer("pocketsphinx", acoustic_model=None).describe()["acoustic_model"] == (
        "pocketsphinx's own"
    )
    assert str(ADAPTED_MODEL) in str(r.describe()["acoustic_model"])
    assert acoustic_model_arg("none") is None and acoustic_model_arg(str(ADAPTED_MODEL))
    shipped = adapt.model_dir() / "en-us"
    for f in ("means", "variances", "sendump"):
        a, b = (ADAPTED_MODEL / f).read_bytes(), (shipped / f).read_bytes()
        assert len(a) == len(b) and a != b  # same shapes, other values
    w = adapt.read_sendump(ADAPTED_MODEL / "sendump")
    np.testing.assert_allclose(w.sum(axis=2), 1.0)


@needs_espeak
@needs_sphinxtrain
def test_adapt_builds_a_model_and_transform_pocketsphinx_loads(tmp_path):
    mllr, model = tmp_path / "t.mllr", tmp_path / "model"
    done = adapt.adapt(model, per_speaker=2, speaker_limit=2, work=tmp_path / "w", mllr=mllr)
    assert done["utterances"] == 2 * (2 + 2)
    lines = mllr.read_text().split()
    assert lines[:3] == ["1", "3", "13"]  # one class, three streams of 13
    a = np.array([float(x) for x in lines[3 : 3 + 169]]).reshape(13, 13)
    assert not np.allclose(a, np.eye(13))  # the counts moved the means
    assert sorted(p.name for p in model.iterdir()) == sorted(MODEL_FILES)
    base = adapt.model_dir() / "en-us" / "means"
    assert (model / "means").read_bytes() != base.read_bytes()
    transcription = (tmp_path / "w" / "transcription").read_text().splitlines()
    assert all(t.startswith("<s> ") and t.endswith(")") for t in transcription)
    for r in (PocketsphinxRecognizer(mllr=mllr, model=None), PocketsphinxRecognizer(model=model)):
        assert r.recognize(tts.synthesize("you take fire bravo")).text == "you take fire bravo"


@needs_sphinxtrain
def test_a_second_map_iteration_aligns_with_the_adapted_model(tmp_path):
    one, two = tmp_path / "one", tmp_path / "two"
    adapt.adapt(one, per_speaker=2, speaker_limit=1, work=tmp_path / "w1", iterations=1)
    adapt.adapt(two, per_speaker=2, speaker_limit=1, work=tmp_path / "w2", iterations=2)
    assert (tmp_path / "w2" / "acc2" / "gauden_counts").is_file()
    assert not (tmp_path / "w1" / "acc2").exists()
    assert (one / "means").read_bytes() != (two / "means").read_bytes()
    r = PocketsphinxRecognizer(model=two)
    assert r.recognize(tts.synthesize("you take fire bravo")).text == "you take fire bravo"


def test_adapt_command_refuses_bad_input_in_one_line(capsys):
    assert adapt.main(["--per-speaker", "0"]) == 2
    assert adapt.main(["--map", "none"]) == 2  # neither a model nor a transform asked for
    assert adapt.main(["--flite-repeats", "0"]) == 2
    assert adapt.main(["--iterations", "0"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 4 and all(line.startswith("adapt: ") for line in err)
    assert "per_speaker=0" in err[0] and "nothing to build" in err[1]
    assert "flite_repeats=0" in err[2] and "iterations=0" in err[3]
