"""The command network: its language graph, the exact constrained decoding, features, and the
trained weights heard on synthetic speech."""

from __future__ import annotations

import importlib.util
import json
import random
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from perturb_robot.hardware.speech import commandnet as cn
from perturb_robot.hardware.speech import tts
from perturb_robot.hardware.speech.audio import SAMPLE_RATE
from perturb_robot.hardware.speech.commands import FORMS, Command, parse, sentence_trie, sentences
from perturb_robot.hardware.speech.errors import RecognizerError

ALL = [s for f in FORMS for s in sentences(f.element)]


def _graph_sentences(limit_words: int = 24) -> set[tuple[str, ...]]:
    g = cn.word_graph()
    out: set[tuple[str, ...]] = set()

    def walk(state: int, prefix: tuple[str, ...]) -> None:
        if g.final[state]:
            out.add(prefix)
        if len(prefix) >= limit_words:
            return
        for k in np.flatnonzero(g.src == state):
            walk(int(g.dst[k]), (*prefix, g.words[g.word[k]]))

    walk(0, ())
    return out


def test_the_word_graph_holds_exactly_the_languages_sentences():
    assert _graph_sentences() == {tuple(s) for s in ALL}
    assert len(cn.word_graph().final) < 100  # the trie's equal subtrees merged
    assert sentence_trie() is sentence_trie()


def test_vocabulary_and_labels():
    v = cn.vocabulary()
    assert v[0] == cn.BLANK and v[-1] == cn.OTHER and len(set(v)) == len(v)
    assert cn.label_words("I'll extinguish fire A") == ["i", "will", "extinguish", "fire", "a"]
    assert cn.label_words("I will take a nap") == ["i", "will", "take", cn.OTHER]
    assert cn.label_words("the weather is nice today") == [cn.OTHER]
    assert cn.label_words("I suggest: you take fire bravo, I take fire D")[:3] == [
        "i",
        "suggest",
        "you",
    ]


def _ctc_path_score(logp: np.ndarray, labels: list[int]) -> float:
    """The best CTC path of one label sequence (the textbook recursion)."""
    ext = [0]
    for lab in labels:
        ext += [lab, 0]
    a = np.full(len(ext), -np.inf)
    a[0] = logp[0, 0]
    a[1] = logp[0, ext[1]]
    for t in range(1, len(logp)):
        b = a.copy()
        b[1:] = np.maximum(b[1:], a[:-1])
        for s in range(2, len(ext)):
            if ext[s] != 0 and ext[s] != ext[s - 2]:
                b[s] = max(b[s], a[s - 2])
        a = b + logp[t, ext]
    return float(max(a[-1], a[-2]))


@pytest.mark.parametrize("trial", range(12))
def test_best_sentence_is_the_exact_best_path(trial):
    rng = np.random.default_rng(trial)
    idx = {w: k for k, w in enumerate(cn.vocabulary())}
    meant = random.Random(trial).choice(ALL)
    steps = int(rng.integers(len(meant), 3 * len(meant) + 4))
    logp = rng.normal(0, 2, (steps, len(idx)))
    for i, w in enumerate(meant):
        logp[int(i * steps / len(meant)), idx[w]] += 3
    logp -= np.log(np.exp(logp).sum(axis=1, keepdims=True))
    words, score = cn.best_sentence(logp)
    assert words in ALL
    assert score == pytest.approx(_ctc_path_score(logp, [idx[w] for w in words]), abs=1e-9)
    others = [*random.Random(-trial).sample(ALL, 200), meant]
    assert all(_ctc_path_score(logp, [idx[w] for w in s]) <= score + 1e-9 for s in others)
    _free_words, free = cn.free_path(logp)
    assert free >= score


def test_a_path_too_short_for_any_sentence():
    logp = np.log(np.full((1, len(cn.vocabulary())), 1 / len(cn.vocabulary())))
    words, score = cn.best_sentence(logp)  # one step: a one-word sentence ("yes", "no" ...)
    assert len(words) == 1 and np.isfinite(score)
    assert cn.best_sentence(np.zeros((0, len(cn.vocabulary())))) == ([], -np.inf)


def test_features():
    assert cn.features(np.zeros(100, np.int16)).shape == (0, cn.N_MELS)
    x = (np.sin(np.arange(16000) * 0.3) * 3000).astype(np.int16)
    f = cn.features(x)
    assert f.shape == (1 + (16000 - cn.FRAME) // cn.HOP, cn.N_MELS)
    assert np.allclose(f.mean(axis=0), 0, atol=1e-4)  # each band less its mean
    assert cn.stack(f).shape == (len(f) // 2, 2 * cn.N_MELS)
    assert np.array_equal(cn.features(x, 1.0), f)


@pytest.mark.parametrize("warp", [0.9, 0.95, 1.05, 1.1])
def test_vtlp_warps_frequencies_and_keeps_the_band(warp):
    """VTLP (training only): f heard at warp * f below the boundary, continuous, increasing, 0
    and the Nyquist frequency fixed; a tone's energy moves to the warped band."""
    f = np.linspace(0, SAMPLE_RATE / 2, 2001)
    g = cn.vtlp(f, warp)
    assert g[0] == 0 and g[-1] == pytest.approx(SAMPLE_RATE / 2)
    assert np.all(np.diff(g) > 0) and np.max(np.abs(np.diff(g))) < 2 * warp * (f[1] - f[0])
    low = f < cn.VTLP_BOUNDARY * min(warp, 1) / warp
    assert np.allclose(g[low], warp * f[low])
    tone = (np.sin(2 * np.pi * 1000 * np.arange(cn.FRAME) / SAMPLE_RATE) * 3000).astype(np.int16)
    power = np.abs(np.fft.rfft(tone * cn._window(), cn.N_FFT)) ** 2
    bands = np.arange(cn.N_MELS)

    def centre(w):  # the band the tone's energy centres on
        e = cn._mel_filters(w) @ power
        return float((bands * e).sum() / e.sum())

    assert (centre(warp) > centre(1.0)) == (warp > 1)


def test_a_bad_weights_file_is_refused(tmp_path):
    with pytest.raises(RecognizerError, match="command network"):
        cn.CommandNet(tmp_path / "missing.npz")
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a zip")
    with pytest.raises(RecognizerError, match="command network"):
        cn.CommandNet(bad)
    with np.load(cn.WEIGHTS) as z:
        arrays = {k: z[k] for k in z.files}
    meta = json.loads(bytes(arrays["meta"]).decode())
    for blocks, match in (([1, 0], "blocks"), ("12", "blocks"), ([1, 2], "conv2_w")):
        arrays["meta"] = np.frombuffer(json.dumps({**meta, "blocks": blocks}).encode(), np.uint8)
        np.savez(bad, **arrays)
        with pytest.raises(RecognizerError, match=match):
            cn.CommandNet(bad)


@pytest.mark.skipif(not tts.available("espeak-ng"), reason="espeak-ng is not installed")
def test_the_shipped_network_hears_commands_and_doubts_other_speech():
    net = cn.CommandNet()
    for text in ("you take fire bravo and I take fire delta", "I will wait", "accept"):
        heard = net.hear(tts.synthesize(text, "espeak-ng", 1.0, "en-us+m3"))
        assert parse(" ".join(heard.words)) == parse(text), (text, heard)
    pad = np.zeros(4000, np.int16)  # as an utterance cut from a stream has (trained on 0.1-0.5 s)
    nap = net.hear(np.concatenate([pad, tts.synthesize("I will take a nap"), pad]))
    alpha = np.concatenate([pad, tts.synthesize("I will take fire alpha"), pad])
    assert nap.gap > net.hear(alpha).gap


def training_pieces() -> None:
    """What training optimizes is what inference computes: JAX's logits on a padded batch
    equal numpy's forward pass on each utterance alone; one Adam step lowers the CTC loss."""
    import jax
    import optax

    from perturb_robot.hardware.speech import benchmark as bm
    from perturb_robot.hardware.speech import train_commandnet as tc

    rng = np.random.default_rng(0)
    n_in, vocab = 2 * cn.N_MELS, cn.vocabulary()
    params = tc.init_params(jax.random.PRNGKey(0), n_in, len(vocab), channels=32)
    xs = [rng.normal(0, 1, (t, n_in)).astype(np.float32) for t in (7, 19, 12)]
    index = {w: k for k, w in enumerate(vocab)}
    labels = [np.array([index[w] for w in cn.label_words(s)], np.int32)
              for s in ("take fire B", "I will wait", "yes")]  # fmt: skip
    x, valid, y, ypad, n = next(tc.batches(xs, labels, 4, rng))
    logits = np.asarray(jax.nn.log_softmax(tc.jax_logits(params, x, valid)))
    numpy_params = {k: np.asarray(v) for k, v in params.items()}
    for row in range(n):
        t = int(valid[row].sum())
        mine = xs[[len(u) for u in xs].index(t)]
        assert np.abs(logits[row, :t] - cn.forward(numpy_params, mine)).max() < 1e-4

    def loss(p):
        return optax.ctc_loss(tc.jax_logits(p, x, valid), 1 - valid, y, ypad).mean()

    opt = optax.adam(1e-2)
    state = opt.init(params)
    before, grads = jax.value_and_grad(loss)(params)
    updates, state = opt.update(grads, state, params)
    assert float(loss(optax.apply_updates(params, updates))) < float(before)
    # what an epoch hears: padded, noisy, as int16; masks zero some frames and bands
    speech = (np.sin(np.arange(8000) * 0.2) * 4000).astype(np.int16)
    bank = [speech]
    heard = tc.augment(speech, np.random.default_rng(1), bank)
    assert heard.dtype == np.int16 and len(heard) > len(speech)
    f = tc.masked(np.ones((50, cn.N_MELS), np.float32), np.random.default_rng(2))
    assert f.shape == (50, cn.N_MELS) and f.min() == 0.0
    assert not set(tc.OTHER_SENTENCES) & set(bm.OUT_OF_GRAMMAR)
    check = bm.split(bm.speakers())["check"]
    assert check and not set(check) & set(tc.training_speakers())


@pytest.mark.skipif(importlib.util.find_spec("jax") is None, reason="jax is not installed")
def test_training_pieces_match_the_numpy_network():
    """In a process of its own: JAX's threads would make every later fork of this test process
    warn."""
    done = subprocess.run(
        [sys.executable, __file__, "training-pieces"], capture_output=True, text=True, timeout=600
    )
    assert done.returncode == 0, done.stdout + done.stderr


def test_the_network_and_moonshine_agreeing_instead():
    from perturb_robot.hardware.speech.commands import Command
    from perturb_robot.hardware.speech.recognizer import NET_MAX_GAP, instead

    d = Command("suggest", None, "D")
    assert instead("you take delta", "robot take fire d", NET_MAX_GAP) == d
    assert instead("you take delta", "robot take fire d", NET_MAX_GAP + 0.01) is None
    assert instead("you take bravo", "robot take fire d", 0.0) is None
    assert instead(None, "robot take fire d", 0.0) is None
    assert instead("you take delta", None, None) is None


@pytest.mark.skipif(not tts.available("espeak-ng"), reason="espeak-ng is not installed")
def test_pocketsphinx_with_the_network_opinion():
    from perturb_robot.errors import InvalidParameterError
    from perturb_robot.hardware.speech.recognizer import (
        PS_MIN_CONFIDENCE_NET,
        PocketsphinxRecognizer,
        make_recognizer,
    )

    with pytest.raises(InvalidParameterError, match="needs second_opinion=True"):
        PocketsphinxRecognizer(second_opinion=False, net_opinion=True)
    rec = make_recognizer("pocketsphinx", net_opinion=True)
    assert rec.min_confidence == PS_MIN_CONFIDENCE_NET
    assert rec.describe()["command_network"] == str(cn.WEIGHTS)
    rec.ask_always = True
    audio = tts.synthesize("you take fire bravo", "espeak-ng", 1.0, "en-us+m3")
    h = rec.recognize(np.concatenate([np.zeros(4000, np.int16), audio, np.zeros(4000, np.int16)]))
    assert parse(h.third) == parse("you take fire bravo") and h.third_gap is not None
    assert h.to_dict()["third_opinion"] == h.third
    assert make_recognizer("pocketsphinx").describe()["command_network"] is None


if __name__ == "__main__":
    assert sys.argv[1:] == ["training-pieces"], sys.argv
    training_pieces()


def test_bad_weights_audio_and_arguments_are_refused_in_one_line(tmp_path, capsys):
    from perturb_robot.errors import InvalidParameterError
    from perturb_robot.hardware.speech import benchmark as bm
    from perturb_robot.hardware.speech import train_commandnet as tc

    good = np.load(cn.WEIGHTS)
    arrays = {k: good[k] for k in good.files}

    def saved(name, **change):
        path = tmp_path / name
        np.savez(path, **{k: v for k, v in (arrays | change).items() if v is not None})
        return path

    truncated = tmp_path / "cut.npz"
    truncated.write_bytes(cn.WEIGHTS.read_bytes()[:5000])
    meta = json.loads(bytes(arrays["meta"]).decode())
    no_scale = np.frombuffer(json.dumps({**meta, "feature_scale": 0}).encode(), np.uint8)
    no_words = np.frombuffer(json.dumps({**meta, "vocabulary": None}).encode(), np.uint8)
    one_array = tmp_path / "one.npz"
    with one_array.open("wb") as f:
        np.save(f, arrays["out_b"])  # an .npy file named .npz
    for path, match in [
        (truncated, "command network"),
        (one_array, "one array, not an archive"),
        (saved("nowords.npz", meta=no_words), "another vocabulary"),
        (saved("scalar.npz", in_w=np.float32(1)), r"in_w of shape \(\): expected a 2-D input"),
        (saved("noscale.npz", meta=no_scale), "feature_scale 0"),
        (saved("missing.npz", conv3_w=None), "conv3_w missing"),
        (saved("shape.npz", out_w=arrays["out_w"][:, :5]), "out_w"),
    ]:
        with pytest.raises(RecognizerError, match=match):
            cn.CommandNet(path)
    with pytest.raises(InvalidParameterError, match="expected \\(steps, 30\\)"):
        cn.best_sentence(np.zeros((10, 1)))
    with pytest.raises(InvalidParameterError, match="expected 1-D int16"):
        cn.CommandNet().hear(np.zeros((100, 2), np.int16))
    assert cn.label_words("I\u2019ll take b") == ["i", "will", "take", "b"]
    assert cn.CommandNet().hear(np.zeros(4000, np.int16)).gap >= 0.0
    log = tmp_path / "log.txt"
    log.write_text("participant data\n")
    for argv in (
        ["--epochs", "0"],
        ["--seed", "-1"],
        ["--out", str(log)],
        ["--vtlp", "0.3"],
        ["--festival-repeats", "-1"],
        ["--festival-repeats", "65"],
        ["--pico-repeats", "65"],
        ["--repeats", "33"],
        ["--epochs", "501"],
        ["--out", ""],
    ):
        assert tc.main(argv) == 2
        assert len(capsys.readouterr().err.strip().splitlines()) == 1
    assert bm.main(["--json", str(log)]) == 2 and log.read_text() == "participant data\n"
    assert bm.main(["--engine", "vosk", "--second-opinion", "none"]) == 2
    assert bm.main(["--engine", "commandnet", "--second-opinion", "none"]) == 2
    capsys.readouterr()
    for argv, said in [
        (["--max-other", "0.5"], "--max-other is the command network's"),
        (["--engine", "commandnet", "--max-other", "0"], "--max-other 0.0: expected"),
        (["--engine", "commandnet", "--tune", "--max-other", "0.5"], "leave --max-other out"),
        (["--engine", "commandnet", "--mllr", "x"], "--ps-option and --mllr are pocketsphinx's"),
        (["--engine", "vosk", "--model", "none"], "--model is pocketsphinx's"),
        (["--tune", "--half", "heldout"], "check speakers only"),
        (["--target-refused", "0"], "--target-refused 0.0: expected"),
        (["--tune-from", str(log)], "expected a benchmark --json result"),
        (["--seed", "-1"], "--seed -1: expected an integer >= 0"),
        (["--speakers", "0"], "--speakers 0: expected an integer >= 1"),
        (["--per-speaker", "999"], "--per-speaker 999: expected 1 to 32"),
        (["--engine", "commandnet", "--vosk-model", "x"], "--vosk-model is vosk's"),
        (["--model", ""], "--model '': expected a model folder"),
        (["--json", ""], "--json '': an empty path"),
        (["--max-other", "abc"], "invalid float value: 'abc'"),
        (["--engine", "commandnet", "--first-speaker", "999"], "no speaker of the"),
        (["--oog-per-speaker", "99"], "--oog-per-speaker 99: expected 0 to 24"),
        (["--engine", "commandnet", "--weights", ""], "--weights '': expected a weights file"),
        (
            ["--tune-from", str(log), "--seed", "-5", "--engine", "vosk"],
            "--tune-from makes no run: leave out --engine, --seed",
        ),
        (["--weights", "net.npz"], "--weights is the command network's"),
        (["--half", "unseen"], "named festival since Pico came: --half festival"),
        (["--engine", "commandnet", "--weights", str(log)], "expected an .npz train_commandnet"),
    ]:
        try:
            rc = bm.main(argv)
        except SystemExit as e:  # argparse's own (one line: OneLineParser)
            rc = e.code
        assert rc == 2, argv
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and said in err[0], (argv, err)


@pytest.mark.skipif(not tts.available("espeak-ng"), reason="espeak-ng is not installed")
def test_the_benchmark_hears_with_a_network_of_ones_own(tmp_path):
    """``--weights``: a network train_commandnet wrote is benchmarked, and the run says which."""
    from perturb_robot.hardware.speech import benchmark as bm

    mine, out = tmp_path / "mine.npz", tmp_path / "run.json"
    mine.write_bytes(cn.WEIGHTS.read_bytes())
    argv = ["--engine", "commandnet", "--weights", str(mine), "--speakers", "1", "--sounds", "0"]
    assert bm.main([*argv, "--per-speaker", "2", "--oog-per-speaker", "1", "--json", str(out)]) == 0
    data = json.loads(out.read_text())
    assert data["config"]["recognizer"]["command_network"] == str(mine)
    assert len(data["records"]) == 3


def test_trained_weights_are_written_whole_and_never_onto_other_data(tmp_path, monkeypatch):
    """save_weights: the file loads as the network; a failed write leaves the network before it
    whole; a file that is no network is kept, and the new network is written beside it."""
    from perturb_robot.hardware.speech import train_commandnet as tc
    from perturb_robot.outputs import OutputPathError

    with np.load(cn.WEIGHTS) as z:
        params = {k: z[k] for k in z.files if k != "meta"}
        meta = json.loads(bytes(z["meta"]).decode())
    out = tmp_path / "net.npz"
    assert tc.save_weights(out, params, {**meta, "seed": 1}) == out
    again = cn.CommandNet(out)
    assert again.meta["seed"] == 1 and np.array_equal(again.params["out_b"], params["out_b"])
    before = out.read_bytes()

    def full(*a, **k):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(np, "savez_compressed", full)
    with pytest.raises(OutputPathError, match="No space left"):
        tc.save_weights(out, params, meta)
    monkeypatch.undo()
    assert out.read_bytes() == before and [p.name for p in tmp_path.iterdir()] == ["net.npz"]
    log = tmp_path / "log.npz"
    log.write_text("participant data\n")
    with pytest.raises(OutputPathError, match=r"is not a command network.*kept in") as refused:
        tc.save_weights(log, params, {**meta, "seed": 2})
    assert log.read_text() == "participant data\n"
    rescued = refused.value.args[0].rsplit("kept in ", 1)[1]
    assert cn.CommandNet(rescued).meta["seed"] == 2 and Path(rescued).parent == tmp_path


@pytest.mark.parametrize("voice", ["festival", "pico"])
def test_training_with_another_synthesizer_not_here_is_refused_first(voice, tmp_path, monkeypatch,
                                                                     capsys):  # fmt: skip
    """A synthesizer asked to train that is not installed is refused before any synthesis."""
    from perturb_robot.hardware.speech import train_commandnet as tc

    monkeypatch.setattr(tts, "available", lambda v: v != voice)
    monkeypatch.setattr(tc, "train", lambda *a, **k: pytest.fail("trained"))
    out = tmp_path / "net.npz"
    assert tc.main([f"--{voice}-repeats", "2", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"--{voice}-repeats 2: {voice} is not installed" in err[0]
    assert not out.exists()


def _said(text: str, variant: str = "en-us+m3") -> np.ndarray:
    audio = tts.synthesize(text, "espeak-ng", 1.0, variant)
    pad = np.zeros(4000, np.int16)
    return np.concatenate([pad, audio, pad])


@pytest.mark.skipif(not tts.available("espeak-ng"), reason="espeak-ng is not installed")
def test_the_network_recognizer_believes_what_it_is_sure_of():
    import math

    from perturb_robot.hardware.speech.recognizer import (
        NET_BELIEVED_GAP,
        NET_MIN_CONFIDENCE,
        CommandNetRecognizer,
        make_recognizer,
    )

    rec = make_recognizer("commandnet")
    assert isinstance(rec, CommandNetRecognizer)
    assert rec.min_confidence == pytest.approx(math.exp(-NET_BELIEVED_GAP)) == NET_MIN_CONFIDENCE
    assert rec.describe()["command_network"] == str(cn.WEIGHTS)
    for text in ("you take fire bravo and I take fire delta", "I will wait", "reject"):
        h = rec.recognize(_said(text))
        assert h.command == parse(text), (text, h)
        heard = cn.shared_net().hear(_said(text))
        assert h.text == " ".join(heard.words)
        assert h.confidence == pytest.approx(math.exp(-heard.gap))
    assert rec.recognize(_said("what time is it")).command is None
    short = rec.recognize(np.zeros(300, np.int16))  # too short for any sentence
    assert short.command is None and short.text == ""
    with pytest.raises(RecognizerError, match="commandnet"):
        make_recognizer("commandnet", "some/vosk/model")


@pytest.mark.skipif(not tts.available("espeak-ng"), reason="espeak-ng is not installed")
def test_the_network_recognizer_asks_pocketsphinx_where_unsure():
    """With every command unsure, pocketsphinx is asked up to NET_AGREED_GAP and a command it
    heard too is believed; without the agreement none is."""
    import math

    from perturb_robot.hardware.speech import benchmark as bm
    from perturb_robot.hardware.speech.recognizer import (
        NET_AGREED_GAP,
        CommandNetRecognizer,
        agrees,
    )

    rec = CommandNetRecognizer(min_confidence=1.0)
    alone = CommandNetRecognizer(min_confidence=1.0, agreement=False)
    assert alone.describe()["agreement"] is None
    asked = 0
    rng = np.random.default_rng(3)
    for text in ("you take fire charlie", "I will take fire echo", "accept", "take fire B"):
        for snr in (None, 5.0):
            audio = bm.mix(tts.synthesize(text, "espeak-ng", 1.0, "en+m1"), snr, "fan", rng, [])
            h = rec.recognize(audio)
            parsed = parse(h.text)
            if h.confidence >= rec.min_confidence:  # a gap of 0
                assert h.command == parsed and h.second is None
            elif cn.shared_net().hear(audio).other >= rec.max_other:  # never believed
                assert h.second is None and h.command is None
                assert "outside the language" in h.result.reason
            elif h.confidence >= math.exp(-NET_AGREED_GAP):
                assert h.second is not None  # pocketsphinx's sentence
                assert (h.command == parsed) == agrees(h.second, parsed), h
                assert alone.recognize(audio).command is None
                asked += 1
            else:
                assert h.second is None and h.command is None
    assert asked


@pytest.mark.skipif(not tts.available("espeak-ng"), reason="espeak-ng is not installed")
def test_a_word_outside_the_language_is_refused():
    """ "take fire foxtrot" is heard as some command (every sentence of the network's graph is
    one), but the network gave a word outside the language a high probability at some step:
    believed from any gap, at the default max_other it is a say-again naming that
    probability; at 1 it is believed."""
    import math

    from perturb_robot.errors import InvalidParameterError
    from perturb_robot.hardware.speech.recognizer import NET_MAX_OTHER, CommandNetRecognizer

    audio = _said("take fire foxtrot")
    heard = cn.shared_net().hear(audio)
    said = " ".join(heard.words)
    assert isinstance(parse(said), Command) and heard.gap > 0
    assert heard.other >= NET_MAX_OTHER
    sure = math.exp(-(heard.gap + 1.0))
    vetoed = CommandNetRecognizer(min_confidence=sure, agreement=False)
    h = vetoed.recognize(audio)
    assert h.command is None and h.other == heard.other
    assert h.result.reason == (
        f"heard a word outside the language in {said!r} (probability "
        f"{heard.other:.2f} >= {NET_MAX_OTHER:g})"
    )
    assert h.to_dict()["net_other"] == heard.other
    never = CommandNetRecognizer(min_confidence=sure, agreement=False, max_other=1.0)
    assert never.recognize(audio).command == parse(said)
    assert never.describe()["max_other"] == 1.0
    commands = _said("you take fire bravo and I take fire delta")
    assert cn.shared_net().hear(commands).other < 0.01  # a command: nothing outside heard
    assert vetoed.recognize(commands).command == parse("you take fire bravo and I take fire delta")
    for bad in (0, -0.1, 1.5, True, "0.3"):
        with pytest.raises(InvalidParameterError, match="max_other="):
            CommandNetRecognizer(max_other=bad, agreement=False)
