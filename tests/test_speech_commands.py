"""The spoken command language: parser, spoken sentences and the JSGF grammar from one tree."""

from __future__ import annotations

import random
import re

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from perturb_robot.errors import InvalidParameterError
from perturb_robot.hardware.speech import commands as C
from perturb_robot.hardware.speech.commands import (
    ACTIONS,
    FIRES,
    NATO,
    WAIT,
    Command,
    SayAgain,
    command_sentence,
    message_sentence,
    normalize,
    parse,
    utterances,
)
from perturb_robot.hardware.speech.grammar import jsgf, phrases, vocabulary
from perturb_robot.team.protocol import Message

FIRE_NAMES = ("A", "B", "C", "D", "E", "WAIT")  # the fire task's action names

# phrase, (kind, human, robot)
PHRASES = [
    ("robot, extinguish fire C", ("suggest", None, "C")),
    ("robot, extinguish fire charlie", ("suggest", None, "C")),
    ("Robot, extinguish fire Charlie.", ("suggest", None, "C")),
    ("robot extinguish c", ("suggest", None, "C")),
    ("extinguish fire delta", ("suggest", None, "D")),
    ("you take fire B", ("suggest", None, "B")),
    ("you take fire bravo", ("suggest", None, "B")),
    ("robot you take bravo", ("suggest", None, "B")),
    ("take fire E", ("suggest", None, "E")),
    ("robot, wait", ("suggest", None, WAIT)),
    ("you wait", ("suggest", None, WAIT)),
    ("Robot... WAIT!", ("suggest", None, WAIT)),
    ("I will take fire A", ("update", "A", None)),
    ("I will take fire alpha", ("update", "A", None)),
    ("I'll take alpha", ("update", "A", None)),
    ("i take fire e", ("update", "E", None)),
    ("I will extinguish fire echo", ("update", "E", None)),
    ("I will wait", ("update", WAIT, None)),
    ("I wait.", ("update", WAIT, None)),
    ("you take B and I take D", ("suggest", "D", "B")),
    ("you take bravo and I take delta", ("suggest", "D", "B")),
    ("you take fire bravo, I take fire delta", ("suggest", "D", "B")),
    ("I suggest: you take fire bravo, I take fire delta.", ("suggest", "D", "B")),
    ("robot, take alpha and I will wait", ("suggest", WAIT, "A")),
    ("you wait and I take charlie", ("suggest", "C", WAIT)),
    ("I take D and you take B", ("suggest", "D", "B")),
    ("I will take delta and robot take fire bravo", ("suggest", "D", "B")),
    ("both take fire E", ("suggest", "E", "E")),
    ("both take fire echo", ("suggest", "E", "E")),
    ("we both take echo", ("suggest", "E", "E")),
    ("both wait", ("suggest", WAIT, WAIT)),
    ("accept", ("accept", None, None)),
    ("Accept.", ("accept", None, None)),
    ("I accept", ("accept", None, None)),
    ("yes", ("accept", None, None)),
    ("OK", ("accept", None, None)),
    ("okay, I accept", ("accept", None, None)),
    ("reject", ("reject", None, None)),
    ("I reject", ("reject", None, None)),
    ("no", ("reject", None, None)),
    ("No, I will take fire bravo instead.", ("reject", "B", None)),
    ("reject, I will wait", ("reject", WAIT, None)),
    # fillers, recognizer markers, case and punctuation
    ("um, you take bravo and, uh, I'll take delta please", ("suggest", "D", "B")),
    ("<s> robot extinguish fire c. </s>", ("suggest", None, "C")),
    ("[noise] <sil> I will take fire b. ++NOISE++", ("update", "B", None)),
    ("ROBOT,  EXTINGUISH   FIRE   ECHO!!!", ("suggest", None, "E")),
    ("robot, take the fire alpha", ("suggest", None, "A")),
    # sound-alikes a free-form recognizer may write
    ("you take fire bee", ("suggest", None, "B")),
    ("I will take fire see", ("update", "C", None)),
    ("robot take fire alfa", ("suggest", None, "A")),
]


@pytest.mark.parametrize("text, expected", PHRASES)
def test_every_phrase_form_parses(text, expected):
    assert parse(text) == Command(*expected)


@pytest.mark.parametrize("fire", FIRES)
def test_letters_and_nato_words_are_the_same_fire(fire):
    for name in (fire, fire.lower(), NATO[fire], NATO[fire].upper()):
        assert parse(f"robot, extinguish fire {name}") == Command("suggest", None, fire)
        assert parse(f"I will take fire {name}") == Command("update", fire, None)
        assert parse(f"both take {name}") == Command("suggest", fire, fire)


GARBAGE = [
    "",
    "   ",
    "...",
    "<sil>",
    "[noise] <sil> ++breath++",
    "um uh please",
    "hello world",
    "robot",
    "you",
    "fire",
    "take fire",
    "take fire F",
    "take fire foxtrot",
    "take fire 3",
    "you take fire alpha bravo",
    "I will",
    "accept reject",
    "you take B and",
    "and I take D",
    "both",
    "robot, extinguish fire C " * 30,
    "ロボット",
    "\x00\x01\x02",
    "I will take fire alpha instead instead",
]


@pytest.mark.parametrize("text", GARBAGE)
def test_anything_else_is_say_again(text):
    result = parse(text)
    assert isinstance(result, SayAgain)
    assert result.text == text
    assert result.reason
    assert result.to_dict() is None


def test_say_again_reasons():
    assert parse("").reason == "nothing heard"
    assert parse("<sil>").reason == "nothing heard"
    assert "not a command" in parse("hello world").reason
    assert "too long" in parse("robot " * 50).reason


def test_parse_rejects_non_strings():
    with pytest.raises(InvalidParameterError, match="expected a string"):
        parse(None)  # type: ignore[arg-type]


def test_normalize():
    assert normalize("I'll take fire A.") == ["i", "will", "take", "fire", "a"]
    assert normalize("<s> um [NOISE] the ok </s>") == ["okay"]
    assert normalize("Fire  b. , c!") == ["fire", "b", "c"]


@pytest.mark.parametrize("letters", C.LETTER_STYLES)
def test_every_benchmark_utterance_parses_to_its_command(letters):
    pairs = utterances(letters)
    assert len(pairs) == 62
    for text, command in pairs:
        assert parse(text) == command, text
    said = {c for _, c in pairs}
    # every distinct command of the language is there
    assert len(said) == 6 + 6 + 36 + 1 + 7


def all_commands() -> list[Command]:
    out = [Command("accept"), Command("reject")]
    for a in ACTIONS:
        out += [Command("suggest", None, a), Command("update", a), Command("reject", a)]
        out += [Command("suggest", h, a) for h in ACTIONS]
    return out


@pytest.mark.parametrize("letters", C.LETTER_STYLES)
def test_command_sentence_round_trips(letters):
    for command in all_commands():
        assert parse(command_sentence(command, letters)) == command


def test_command_sentence_examples():
    assert command_sentence(Command("suggest", "D", "B")) == "you take bravo and I take delta"
    assert command_sentence(Command("suggest", None, "C"), "plain") == "robot, extinguish fire C"
    assert command_sentence(Command("suggest", "E", "E")) == "both take fire echo"
    assert command_sentence(Command("update", WAIT)) == "I will wait"
    assert command_sentence(Command("reject", "B")) == "no, I will take fire bravo instead"


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"kind": "shout"}, "command kind 'shout'"),
        ({"kind": "suggest", "robot": "F"}, "robot='F'"),
        ({"kind": "update", "human": "wait"}, "human='wait'"),
        ({"kind": "suggest", "human": "A"}, "names the robot's action"),
        ({"kind": "update", "human": "A", "robot": "B"}, "human's action only"),
        ({"kind": "update"}, "human's action only"),
        ({"kind": "accept", "human": "A"}, "accept names no action"),
        ({"kind": "reject", "robot": "A"}, "at most the human's own action"),
    ],
)
def test_command_validation_names_the_bad_value(kwargs, match):
    with pytest.raises(InvalidParameterError, match=re.escape(match)):
        Command(**kwargs)


def test_command_to_dict_and_message_round_trip():
    cmd = Command("suggest", "D", "B")
    assert cmd.to_dict() == {"kind": "suggest", "human": "D", "robot": "B"}
    for command in all_commands():
        msg = command.to_message(FIRE_NAMES)
        assert msg.sender == "human" and msg.type == command.kind
        assert Command.from_message(msg, FIRE_NAMES) == command
    assert Command("update", WAIT).to_message(FIRE_NAMES).human_action == 5


def test_command_to_message_checks_the_task_actions():
    with pytest.raises(InvalidParameterError, match="'A' is not one of this task's actions"):
        Command("update", "A").to_message(("UP", "DOWN", "LEFT", "RIGHT", "WAIT"))
    with pytest.raises(InvalidParameterError, match="only the human's messages"):
        Command.from_message(Message("robot", "accept"), FIRE_NAMES)
    with pytest.raises(InvalidParameterError, match="action index 9"):
        Command.from_message(Message("human", "update", 9), FIRE_NAMES)


def test_message_sentence_uses_nato_letters():
    suggest = Message("robot", "suggest", human_action=1, robot_action=3)
    assert message_sentence(suggest, FIRE_NAMES) == (
        "I suggest: you take fire bravo, I take fire delta."
    )
    assert (
        message_sentence(suggest, FIRE_NAMES, "plain")
        == "I suggest: you take fire B, I take fire D."
    )
    assert (
        message_sentence(Message("robot", "update", robot_action=5), FIRE_NAMES) == "I will wait."
    )
    assert message_sentence(Message("robot", "accept"), FIRE_NAMES) == "OK, I accept."
    assert message_sentence(Message("robot", "reject", robot_action=0), FIRE_NAMES) == (
        "No, I will take fire alpha instead."
    )
    grid = ("UP", "DOWN", "LEFT", "RIGHT", "WAIT")
    assert message_sentence(Message("robot", "update", robot_action=0), grid) == "I will move up."
    with pytest.raises(InvalidParameterError, match="letters='greek'"):
        message_sentence(suggest, FIRE_NAMES, "greek")


# -- property tests ---------------------------------------------------------------------------

WORDS = [
    *vocabulary(),
    *C.FILLERS,
    "fire",
    "foxtrot",
    "zulu",
    "robots",
    "i'll",
    "<sil>",
    "[noise]",
    "ok",
    "A.",
    "B,",
    "the",
    "",
    "!",
    "and and",
]


@settings(max_examples=300, deadline=None)
@given(st.lists(st.sampled_from(WORDS), max_size=14))
def test_random_word_sequences_never_crash(words):
    result = parse(" ".join(words))
    assert isinstance(result, Command | SayAgain)


@settings(max_examples=200, deadline=None)
@given(st.text(max_size=80))
def test_random_text_never_crashes(text):
    assert isinstance(parse(text), Command | SayAgain)


def expand(element, rng: random.Random) -> list[str]:
    """One random sentence of the language tree (parser spellings)."""
    if isinstance(element, C.Word):
        return [element.text]
    if isinstance(element, C.Seq):
        return [w for item in element.items for w in expand(item, rng)]
    if isinstance(element, C.Alt):
        return expand(rng.choice(element.options), rng)
    if isinstance(element, C.Opt):
        return expand(element.item, rng) if rng.random() < 0.5 else []
    if isinstance(element, C.Ref):
        return expand(C.RULES[element.rule], rng)
    if isinstance(element, C.Slot):
        return expand(element.item, rng)
    raise TypeError(element)


@settings(max_examples=300, deadline=None)
@given(st.randoms(use_true_random=False))
def test_every_sentence_of_the_grammar_parses(rng):
    form = rng.choice(C.FORMS)
    sentence = " ".join(expand(form.element, rng))
    result = parse(sentence)
    assert isinstance(result, Command), sentence
    assert result.kind == form.kind


@settings(max_examples=200, deadline=None)
@given(st.sampled_from(all_commands()), st.sampled_from(C.LETTER_STYLES))
def test_spoken_sentences_parse_back(command, letters):
    assert parse(command_sentence(command, letters)) == command


# -- the grammar ------------------------------------------------------------------------------


def test_jsgf_is_generated_from_the_language():
    text = jsgf()
    assert text.startswith("#JSGF V1.0;")
    assert "public <command> = " in text
    for form in C.FORMS:
        assert f"<{form.name}> = " in text
    assert "a. | b. | c. | d. | e." in text  # letters as the dictionary's letter words
    assert "alpha" not in jsgf("plain") and "a." not in jsgf("nato")
    with pytest.raises(InvalidParameterError, match="letters='greek'"):
        jsgf("greek")


def test_grammar_words_are_in_the_pocketsphinx_dictionary():
    pocketsphinx = pytest.importorskip("pocketsphinx")
    decoder = pocketsphinx.Decoder(lm=None, loglevel="FATAL")
    missing = [w for w in vocabulary(spoken=True) if decoder.lookup_word(w) is None]
    assert missing == []
    decoder.add_jsgf_string("command", jsgf())  # compiles


def test_vosk_phrases_cover_the_language():
    p = phrases()
    assert p[-1] == "[unk]"
    assert "you take bravo and i take delta" in p
    assert "robot extinguish fire c" in p
    assert set(vocabulary()) <= {w for phrase in p for w in phrase.split()}
    sentences = {" ".join(normalize(t)) for lt in C.LETTER_STYLES for t, _ in utterances(lt)}
    assert sentences <= set(p)
    assert all(isinstance(parse(s), Command) for s in sentences)
    assert len(p) == len(set(p))
