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
from perturb_robot.hardware.speech.commands import WAIT, Command, SayAgain, parse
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
    """A spoken partner that keeps every message it hands to the protocol, with what the
    scripted voice meant in that turn (the last thing it said that was not a yes or no)."""

    def __init__(self, voice, heard: list[dict], **kw):
        super().__init__(voice, **kw)
        self.heard = heard
        self.handed: list[tuple[dict | None, dict]] = []

    def _keep(self, message: Message | None) -> None:
        meant = [h for h in self.heard if h["turn"] != "confirm"][-1]
        got = None if message is None else Command.from_message(message, NAMES).to_dict()
        self.handed.append((got, meant))

    def initiate(self, turn):
        m = super().initiate(turn)
        self._keep(m)
        return m

    def respond(self, turn, suggestion):
        m = super().respond(turn, suggestion)
        self._keep(m)
        return m

    def choose(self, turn, robot_action):
        a = super().choose(turn, robot_action)
        self._keep(None if a is None else Message("human", "update", a, None))
        return a


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("espeak-ng") is None, reason="espeak-ng is not installed")
@pytest.mark.parametrize("engine", ["pocketsphinx", "commandnet"])
def test_no_wrong_command_reaches_the_mdp_in_a_spoken_session(tmp_path, engine):
    from perturb_robot.hardware.speech.recognizer import make_recognizer
    from perturb_robot.team.colearning import CoLearningConfig
    from perturb_robot.team.partners import make_partner
    from perturb_robot.team.session import SimulatedIO, run_session

    heard: list[dict] = []
    # plain US English a little fast: heard wrong now and then, refused more often
    voice = scripted_voice(
        make_partner("semi-rational"),
        make_recognizer(engine),
        variant="en-us",
        speed=1.1,
        log=heard,
    )
    p = Recording(voice, heard, tries=6, max_corrections=6)
    small = {"offline_episodes": 20_000, "round_episodes": 2_000, "decision_episodes": 100}
    run_session(
        "S1",
        "procedural-q",
        SimulatedIO(p),
        tmp_path / "S1.jsonl",
        cfg=CoLearningConfig(condition="procedural-q", **small),
        practice=False,
    )
    assert p.handed
    wrong = [(got, meant) for got, meant in p.handed if got is not None and got != meant["meant"]]
    assert wrong == []
    meant = [h for h in heard if h["turn"] != "confirm"]
    misheard = sum(parse(h["heard"]) not in (parse(h["said"]),) for h in meant)
    unanswered = sum(got is None for got, _ in p.handed)
    print(
        f"{engine}: {len(p.handed)} turns, {len(meant)} commands said, {misheard} not heard "
        "as said, "
        f"{p.corrections} corrections, {unanswered} turns without an answer"
    )
    assert unanswered <= len(p.handed) / 2  # the safety is not bought by refusing everything
