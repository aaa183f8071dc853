"""The hardware-in-loop session end to end against the emulated board: a scripted partner *says*
its choices (synthesized speech, recognized by pocketsphinx) and presses its buttons; the board's
lights follow the MDP; the log is the same crash-safe JSONL."""

from __future__ import annotations

import shutil

import pytest

from perturb_robot.cli import main
from perturb_robot.domains.fire import decode_fire
from perturb_robot.hardware.emulator import Emulator
from perturb_robot.hardware.link import BoardLink
from perturb_robot.hardware.session_io import (
    YES,
    BoardEmbodiment,
    PressTimeoutError,
    SpokenParticipant,
    SpokenPartner,
    VoiceEmbodiment,
    scripted_voice,
)
from perturb_robot.hardware.speech.commands import Command, SayAgain
from perturb_robot.hardware.speech.tts import Speaker
from perturb_robot.team.colearning import CoLearningConfig
from perturb_robot.team.log import read_log
from perturb_robot.team.partners import Turn, make_partner
from perturb_robot.team.protocol import Message
from perturb_robot.team.session import run_session

needs_espeak = pytest.mark.skipif(
    shutil.which("espeak-ng") is None, reason="espeak-ng (Debian) is not installed"
)
SMALL = {"offline_episodes": 20_000, "round_episodes": 5_000, "decision_episodes": 200}


@pytest.fixture()
def board():
    emu = Emulator().start()
    link = BoardLink(emu.url)
    link.open()
    yield emu, link
    link.close()
    emu.stop()


@needs_espeak
@pytest.mark.slow
def test_a_whole_session_with_speech_and_buttons(board, tmp_path):
    from perturb_robot.hardware.speech.recognizer import make_recognizer

    emu, link = board
    heard = []
    voice = scripted_voice(make_partner("rational"), make_recognizer("pocketsphinx"), log=heard)
    board_ = BoardEmbodiment(link, press_hook=lambda fire: emu.press("H", fire))
    path = tmp_path / "P1.jsonl"
    res = run_session(
        "P1",
        "perturbation-adapt",
        SpokenParticipant(SpokenPartner(voice)),
        path,
        embodiments=[board_, VoiceEmbodiment(Speaker(play=False))],
        cfg=CoLearningConfig(condition="perturbation-adapt", **SMALL),
        practice=False,
    )
    records = read_log(path)
    steps = [r for r in records if r["kind"] == "step"]
    assert len(res.team_rewards) == 9 and steps
    # every utterance the partner said was heard as said
    assert heard and sum(h["said"].lower() == h["heard"].lower() for h in heard) >= 0.95 * len(
        heard
    )
    # each step's human action was pressed on the board (WAIT needs no press)
    assert all(r["human_press_registered"] in (True, None) for r in board_.reports)
    assert all(r["embodiment"]["board"]["human_press_registered"] in (True, None) for r in steps)
    # the board shows the last MDP state
    last = steps[-1]["next_state"]
    assert emu.lights == tuple(x if 1 <= x <= 3 else 0 for x in last)
    assert link.stats.crc_errors == 0 and link.stats.duplicates_dropped == 0


def test_spoken_partner_maps_commands_to_messages():
    said = iter(
        [
            Command("suggest", "B", "D"),
            SayAgain("mumble", "no parse"),
            Command("reject", None, None),
            Command("update", "C", None),
        ]
    )
    p = SpokenPartner(lambda kind, turn, msg: next(said), confirm=())
    turn = Turn(0, None, [0, 1, 2, 5], [0, 1, 2, 5], None, ("A", "B", "C", "D", "E", "WAIT"))
    assert p.initiate(turn) == Message("human", "suggest", 1, 3)
    # "mumble" → say again; then a reject without an action → asked which fire: C
    reply = p.respond(turn, Message("robot", "suggest", 0, 0))
    assert reply == Message("human", "reject", 2, None) and p.say_again == 1


def test_no_press_within_the_timeout_stops_the_step(board):
    _emu, link = board
    io = BoardEmbodiment(link, press_timeout=0.2)
    with pytest.raises(PressTimeoutError, match=r"fire B within 0\.2 s"):
        io.perform(0, 1, 5)
    assert io.perform(0, 5, 5) == {"human_press_registered": None}  # WAIT: no press needed


def test_step_done_shows_the_state_on_the_board(board):
    emu, link = board
    io = BoardEmbodiment(link)

    class R:
        exchange = type("E", (), {"messages": []})()
        next_state = 3 * 125 + 4 * 25 + 2  # fires (0, 3, 4, 0, 2)

    io.step_done(type("T", (), {"action_names": ()})(), R(), [])
    assert tuple(decode_fire(R.next_state)) == (0, 3, 4, 0, 2)
    assert emu.lights == (0, 3, 0, 0, 2)


@needs_espeak
@pytest.mark.slow
def test_cli_rehearsal_against_the_emulator(tmp_path, capsys):
    rc = main(
        [
            "session",
            "--participant",
            "R1",
            "--condition",
            "procedural-q",
            "--io",
            "hardware",
            "--port",
            "emulator",
            "--partner",
            "rational",
            "--quick",
            "--no-practice",
            "--log-dir",
            str(tmp_path),
        ]
    )
    assert rc == 0
    assert "R1 (procedural-q): test-1" in capsys.readouterr().out
    assert [r for r in read_log(tmp_path / "R1.jsonl") if r["kind"] == "step"]


def test_hardware_io_needs_a_port(capsys):
    assert (
        main(["session", "--participant", "X", "--condition", "procedural-q", "--io", "hardware"])
        == 2
    )
    assert "--port" in capsys.readouterr().err


@pytest.mark.parametrize("flag", [["--acoustic-model", "none"], ["--vosk-model", "/tmp"],
                                  ["--port", "emulator"],
                                  ["--speech-engine", "commandnet"]])  # fmt: skip
def test_speech_and_board_options_without_the_hardware_are_refused(tmp_path, capsys, flag):
    argv = ["session", "--participant", "X", "--condition", "procedural-q", "--partner",
            "rational", "--quick", "--log-dir", str(tmp_path / "logs"), *flag]  # fmt: skip
    assert main(argv) == 2
    assert "only with --io hardware" in capsys.readouterr().err
    assert not (tmp_path / "logs").exists()


def test_the_header_names_the_recognizer():
    info = {"engine": "pocketsphinx", "acoustic_model": "pocketsphinx's own"}
    assert SpokenPartner(lambda *a: None, recognizer=info).describe()["recognizer"] == info
    assert "recognizer" not in SpokenPartner(lambda *a: None).describe()


def test_the_hardware_questionnaire_is_never_invented():
    io = SpokenParticipant(SpokenPartner(lambda *a: None))
    assert io.ask({"a": "A?", "b": "B?"}, {}) == {"a": None, "b": None}
    assert io.missing_reason == "not asked: hardware session has no questionnaire device"


def direct_voice(partner):
    """A rehearsal voice without speech: the simulated partner's choice as a parsed command."""

    def speak(kind, turn, msg):
        if kind == "confirm":  # heard exactly as said: "yes"
            return YES
        if kind == "open":
            said = partner.initiate(turn)
        elif kind == "respond":
            said = partner.respond(turn, msg)
        else:
            said = Message("human", "update", partner.choose(turn, msg.robot_action), None)
        return Command.from_message(said, turn.action_names)

    return speak


def test_a_hardware_session_logs_null_answers_with_the_reason(board, tmp_path):
    from perturb_robot.experiments.analysis import participant_summary

    emu, link = board
    who = SpokenParticipant(SpokenPartner(direct_voice(make_partner("rational"))))
    board_ = BoardEmbodiment(link, press_hook=lambda fire: emu.press("H", fire))
    path = tmp_path / "H1.jsonl"
    cfg = CoLearningConfig(
        condition="procedural-q", offline_episodes=3000, round_episodes=2000, decision_episodes=50
    )
    run_session("H1", "procedural-q", who, path, embodiments=[board_], cfg=cfg, practice=False)
    qs = [r for r in read_log(path) if r["kind"] == "questionnaire"]
    assert len(qs) == 7 and qs[-1]["session"] == "post-experiment"  # 6 between rounds, 1 after
    for q in qs:
        assert set(q["answers"].values()) == {None}
        assert q["missing_reason"] == "not asked: hardware session has no questionnaire device"
    s = participant_summary(read_log(path))
    assert s["likert"] == {} and s["post_experiment"] == {}
    assert sum(s["likert_missing"].values()) == 30 + 5  # 5 post statements: 3 test tasks + 2
