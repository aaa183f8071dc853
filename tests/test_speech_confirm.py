"""Confirmation of what was heard (issue 12 §3): a heard command is echoed and needs a yes; a
"no" or a correction is asked again within the same step; configurable; logged."""

from __future__ import annotations

import shutil

import pytest

from perturb_robot.errors import InvalidParameterError
from perturb_robot.hardware.session_io import (
    CONFIRM_KINDS,
    SpokenPartner,
    echo_sentence,
    scripted_voice,
)
from perturb_robot.hardware.speech.commands import WAIT, Command, SayAgain
from perturb_robot.team.partners import Turn
from perturb_robot.team.protocol import Message

NAMES = ("A", "B", "C", "D", "E", "WAIT")
TURN = Turn(0, None, [0, 1, 2, 5], [0, 1, 2, 5], None, NAMES)
YES, NO = Command("accept"), Command("reject")


class Script:
    """A voice that answers from a list and records what it was asked."""

    def __init__(self, *answers):
        self.answers = list(answers)
        self.asked: list[tuple[str, Message | None]] = []

    def __call__(self, kind, turn, msg):
        self.asked.append((kind, msg))
        return self.answers.pop(0)


def partner(*answers, **kw) -> tuple[SpokenPartner, Script, list[str]]:
    said: list[str] = []
    script = Script(*answers)
    return SpokenPartner(script, say=said.append, **kw), script, said


def test_a_heard_suggestion_is_echoed_and_needs_a_yes():
    p, script, said = partner(Command("suggest", "B", "D"), YES)
    assert p.initiate(TURN) == Message("human", "suggest", 1, 3)
    assert said == ["You take fire bravo, I take fire delta — right?"]
    assert [k for k, _ in script.asked] == ["open", "confirm"]
    assert script.asked[1][1] == Message("human", "suggest", 1, 3)  # what is being confirmed
    assert p.take_log()[-1] == {
        "turn": "open",
        "confirmed": {"kind": "suggest", "human": "B", "robot": "D"},
        "echo": "You take fire bravo, I take fire delta — right?",
    }
    assert p.take_log() == []


def test_no_asks_again_in_the_same_step():
    # misheard D as B; the person says no, repeats, and confirms the right one
    p, _, said = partner(Command("update", "B"), NO, Command("update", "D"), YES)
    assert p.initiate(TURN) == Message("human", "update", 3, None)
    assert p.corrections == 1
    assert said[1] == "Sorry. Say it again, please."
    log = p.take_log()
    assert {"turn": "open", "denied": {"kind": "update", "human": "B", "robot": None},
            "echo": "You take fire bravo — right?"} in log  # fmt: skip


def test_a_correction_in_place_of_yes_is_confirmed_in_turn():
    suggestion = Message("robot", "suggest", 0, 0)
    p, _, said = partner(YES, Command("reject", "B"), YES)  # heard accept; "no, I take B"
    assert p.respond(TURN, suggestion) == Message("human", "reject", 1, None)
    assert said == [
        "You accept my suggestion — right?",
        "You reject my suggestion and take fire bravo — right?",
    ]


def test_say_again_while_confirming():
    p, _, said = partner(Command("update", WAIT), SayAgain("mm", "noise"), YES)
    assert p.initiate(TURN) == Message("human", "update", 5, None)
    assert said == ["You wait — right?", "Say again, please."]


def test_no_answer_while_confirming_is_no_answer():
    p, _, _ = partner(Command("update", "A"), None)
    assert p.initiate(TURN) is None


def test_corrections_are_bounded():
    answers = []
    for _ in range(3):
        answers += [Command("update", "B"), NO]
    p, _, _ = partner(*answers, max_corrections=2)
    assert p.initiate(TURN) is None and p.corrections == 3


def test_confirmation_can_be_turned_off_per_study():
    p, script, said = partner(Command("suggest", "B", "D"), confirm=())
    assert p.initiate(TURN) == Message("human", "suggest", 1, 3)
    assert said == [] and len(script.asked) == 1
    assert p.describe() == {"type": "human-speech", "confirm": [], "tries": 3}
    p, script, said = partner(YES, confirm=("suggest", "reject"))
    assert p.respond(TURN, Message("robot", "suggest", 0, 0)).type == "accept"
    assert said == []  # accept not in this study's confirm list


@pytest.mark.parametrize(
    "bad", ["suggest", ["suggest", "greet"], {"kind": 1}], ids=["str", "unknown", "dict"]
)
def test_bad_confirm_setting(bad):
    with pytest.raises(InvalidParameterError, match="confirm="):
        SpokenPartner(lambda *a: None, confirm=bad)


def test_echo_sentences():
    assert echo_sentence(Command("suggest", "E", "E")) == "We both take fire echo — right?"
    assert echo_sentence(Command("suggest", None, "C")) == "I take fire charlie — right?"
    assert echo_sentence(Command("reject")) == "You reject my suggestion — right?"
    assert echo_sentence(Command("suggest", WAIT, "A")) == "You wait, I take fire alpha — right?"
    assert set(CONFIRM_KINDS) == {"suggest", "update", "accept", "reject"}


# -- a whole synthetic spoken session ---------------------------------------------------------


class Recording(SpokenPartner):
    """A spoken partner that keeps every message it handed to the protocol."""

    def __init__(self, *a, **kw):
        super().__init__(*a, **kw)
        self.handed: list[tuple[str, Message | None]] = []

    def initiate(self, turn):
        m = super().initiate(turn)
        self.handed.append(("open", m))
        return m

    def respond(self, turn, suggestion):
        m = super().respond(turn, suggestion)
        self.handed.append(("respond", m))
        return m


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("espeak-ng") is None, reason="espeak-ng is not installed")
def test_no_wrong_command_reaches_the_mdp_in_a_spoken_session(tmp_path):
    from perturb_robot.hardware.speech.recognizer import make_recognizer
    from perturb_robot.team.colearning import CoLearningConfig
    from perturb_robot.team.partners import make_partner
    from perturb_robot.team.session import SimulatedIO, run_session

    heard: list[dict] = []
    # a held-out voice, a little fast: it is misheard now and then
    voice = scripted_voice(
        make_partner("semi-rational"),
        make_recognizer("pocketsphinx"),
        variant="en-029+m5",
        speed=1.2,
        log=heard,
    )
    p = Recording(voice, tries=6, max_corrections=6)
    small = {"offline_episodes": 20_000, "round_episodes": 2_000, "decision_episodes": 100}
    run_session(
        "S1",
        "procedural-q",
        SimulatedIO(p),
        tmp_path / "S1.jsonl",
        cfg=CoLearningConfig(condition="procedural-q", **small),
        practice=False,
    )
    # pair each message handed over with what the partner meant in that turn
    meant = [h for h in heard if h["turn"] != "confirm"]
    assert p.handed
    wrong = []
    for kind, msg in p.handed:
        if msg is None:
            continue
        last = next(h for h in reversed(meant) if h["turn"] in (kind, "choose"))
        got = Command.from_message(msg, NAMES).to_dict()
        if msg.type == "reject":
            got = {"kind": "reject", "human": got["human"], "robot": None}
        if got != last["meant"] and last["turn"] == kind:
            wrong.append((msg, last))
    assert wrong == []
    misheard = sum(h["said"].lower().rstrip(".") != h["heard"] for h in meant)
    print(f"{len(meant)} utterances, {misheard} misheard, {p.corrections} corrections")
