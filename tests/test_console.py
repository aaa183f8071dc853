"""The keyboard console: KeyboardPartner's keys and countdown through real pipes and plain
streams, ConsoleIO, and a whole keyboard session as a subprocess fed a script on stdin."""

from __future__ import annotations

import io
import itertools
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from perturb_robot.domains.fire import DEFAULT_INITIAL, FireTask, encode_fire
from perturb_robot.team.colearning import CoLearningConfig, offline_base
from perturb_robot.team.console import ConsoleIO, KeyboardPartner, parse_action, render_fires
from perturb_robot.team.exchange import communicate
from perturb_robot.team.log import ABORTED, RESUMED, read_log
from perturb_robot.team.partners import Turn
from perturb_robot.team.protocol import FixedThresholds, Message
from perturb_robot.team.session import LIKERT, SessionAborted, post_statements, run_session

TASK = FireTask(0, 0)
NAMES = TASK.action_names  # A B C D E WAIT
S0 = encode_fire(DEFAULT_INITIAL)


def turn(limit: float | None = 5.0) -> Turn:
    feas = TASK.feasible_actions(S0)
    return Turn(S0, np.zeros((6, 6)), feas, feas, np.random.default_rng(0), NAMES, limit)


def partner_on(text: str) -> tuple[KeyboardPartner, io.StringIO]:
    out = io.StringIO()
    return KeyboardPartner(io.StringIO(text), out), out


@pytest.fixture
def pipe():
    """A real pipe: (a text stream on its read end, a function writing to its write end)."""
    r, w = os.pipe()
    reader = os.fdopen(r, "r")
    state = {"w": w}

    def write(text: str) -> None:
        os.write(state["w"], text.encode())

    def close() -> None:
        if state["w"] is not None:
            os.close(state["w"])
            state["w"] = None

    write.close = close
    yield reader, write
    close()
    reader.close()


# --- parsing and rendering ------------------------------------------------------------------


@pytest.mark.parametrize(
    "token, index",
    [
        ("A", 0),
        ("b", 1),
        (" C ", 2),
        ("e", 4),
        ("W", 5),
        ("wait", 5),
        ("WAIT", 5),
        ("F", None),
        ("", None),
        ("AB", None),
        ("1", None),
    ],
)
def test_parse_action(token, index):
    assert parse_action(token, NAMES) == index


def test_render_fires():
    text = render_fires(encode_fire((1, 3, 0, 2, 4)))
    for cell in ("A:1 *", "B:3 ***", "C:0", "(out)", "D:2 **", "E:4 ###", "(BURNED)", "(high)"):
        assert cell in text


# --- the keys, from a plain stream (no select) ----------------------------------------------


def test_suggest_both_actions():
    p, out = partner_on("s B D\n")
    assert p.initiate(turn()) == Message("human", "suggest", 1, 3)
    assert "Your turn to open" in out.getvalue()


def test_update_own_action():
    p, _ = partner_on("u C\n")
    assert p.initiate(turn()) == Message("human", "update", 2, None)


def test_lower_case_and_wait():
    p, _ = partner_on("S b w\n")
    assert p.initiate(turn()) == Message("human", "suggest", 1, 5)


def test_accept_the_robots_suggestion():
    p, out = partner_on("y\n")
    sugg = Message("robot", "suggest", 0, 4)
    assert p.respond(turn(), sugg) == Message("human", "accept", 0, 4)
    assert "Robot: I suggest: you take fire A, I take fire E." in out.getvalue()


def test_reject_naming_own_action():
    p, _ = partner_on("n C\n")
    assert p.respond(turn(), Message("robot", "suggest", 0, 4)) == Message(
        "human", "reject", 2, None
    )


def test_choose_after_the_robots_update():
    p, out = partner_on("C\n")
    assert p.choose(turn(), 3) == 2
    assert "Robot: I will take fire D." in out.getvalue()


def test_invalid_input_then_valid():
    p, out = partner_on("hello\ns B\nu Z\nx y z w\ns B D\n")
    assert p.initiate(turn()) == Message("human", "suggest", 1, 3)
    assert out.getvalue().count("not understood") == 4


def test_invalid_answers_to_a_suggestion_and_an_update():
    p, _ = partner_on("maybe\nn\nn Q\nyes\n")
    assert p.respond(turn(), Message("robot", "suggest", 2, 2)).type == "accept"
    p, _ = partner_on("s A B\nA B\nZ\nE\n")
    assert p.choose(turn(), 0) == 4


def test_closed_input_stops_the_session_instead_of_letting_the_robot_decide():
    p, out = partner_on("")
    with pytest.raises(SessionAborted, match="input closed"):
        p.initiate(turn())
    assert "input closed: the session stops" in out.getvalue()
    p, _ = partner_on("garbage\n")
    with pytest.raises(SessionAborted, match="input closed"):
        p.choose(turn(), 0)


def test_a_stream_without_fileno_and_no_time_limit():
    class Lines:  # a bare text source: readline only
        def __init__(self, lines):
            self.lines = list(lines)

        def readline(self):
            return self.lines.pop(0) if self.lines else ""

    p = KeyboardPartner(Lines(["u A\n"]), io.StringIO())
    assert p.initiate(turn(None)) == Message("human", "update", 0, None)


# --- the countdown, through a real pipe (select) --------------------------------------------


def test_a_real_timeout_returns_none(pipe):
    reader, _ = pipe
    out = io.StringIO()
    p = KeyboardPartner(reader, out)
    t0 = time.monotonic()
    assert p.initiate(turn(0.3)) is None
    elapsed = time.monotonic() - t0
    assert 0.25 <= elapsed < 1.0
    assert "time is up" in out.getvalue()
    assert "0.3 s >" in out.getvalue()  # the countdown prompt


def test_an_answer_typed_before_the_deadline_through_a_pipe(pipe):
    reader, write = pipe
    p = KeyboardPartner(reader, io.StringIO())
    timer = threading.Timer(0.1, write, args=("s B D\n",))
    timer.start()
    t0 = time.monotonic()
    try:
        assert p.initiate(turn(5.0)) == Message("human", "suggest", 1, 3)
    finally:
        timer.cancel()
    assert time.monotonic() - t0 < 2.0


def test_invalid_then_valid_lines_typed_one_by_one_through_a_pipe(pipe):
    reader, write = pipe
    out = io.StringIO()
    p = KeyboardPartner(reader, out)

    def typist():
        for line in ("what\n", "n\n", "n C\n"):
            time.sleep(0.1)
            write(line)

    th = threading.Thread(target=typist)
    th.start()
    try:
        assert p.respond(turn(5.0), Message("robot", "suggest", 0, 1)) == Message(
            "human", "reject", 2, None
        )
    finally:
        th.join()
    assert out.getvalue().count("not understood") == 2


def test_answers_already_waiting_in_a_closed_pipe(pipe):
    reader, write = pipe
    write("u A\ny\nC\n")
    write.close()
    p = KeyboardPartner(reader, io.StringIO())
    assert p.initiate(turn(1.0)) == Message("human", "update", 0, None)
    assert p.respond(turn(1.0), Message("robot", "suggest", 0, 0)).type == "accept"
    assert p.choose(turn(1.0), 0) == 2
    with pytest.raises(SessionAborted):  # then the input is closed
        p.choose(turn(1.0), 0)


def test_a_valid_line_arriving_with_an_invalid_one_is_not_lost(pipe):
    reader, write = pipe
    write("oops\ns B D\n")  # one chunk, the writer stays open (a GUI or a pasted answer)
    p = KeyboardPartner(reader, io.StringIO())
    t0 = time.monotonic()
    assert p.initiate(turn(1.0)) == Message("human", "suggest", 1, 3)
    assert time.monotonic() - t0 < 0.5


def test_a_timeout_inside_the_protocol_is_a_robot_timeout(pipe):
    reader, _ = pipe
    p = KeyboardPartner(reader, io.StringIO())
    q = np.arange(36.0).reshape(6, 6)
    ex = communicate("human", q, q.max(axis=0), p, turn(0.2), FixedThresholds())
    assert ex.decided_by == "robot-timeout" and ex.timed_out
    assert (ex.human_action, ex.robot_action) == (5, 5)  # argmax of q


# --- ConsoleIO ------------------------------------------------------------------------------


def test_console_io_introduce_waits_for_enter():
    out = io.StringIO()
    c = ConsoleIO(io.StringIO("\nleft over\n"), out)
    c.introduce("Hello participant")
    assert "Hello participant" in out.getvalue() and "Press Enter" in out.getvalue()
    assert c.readline() == "left over\n"


def test_console_io_questionnaire_skips_bad_answers():
    out = io.StringIO()
    c = ConsoleIO(io.StringIO("0\n6\nyes\n5\n4\n 3 \n2\n1\n"), out)
    answers = c.ask(LIKERT, {})
    assert answers == dict(zip(LIKERT, [5, 4, 3, 2, 1], strict=True))
    for text in LIKERT.values():
        assert text in out.getvalue()


def test_console_io_questionnaire_stops_at_closed_input_keeping_the_answers_given():
    c = ConsoleIO(io.StringIO("4\n"), io.StringIO())
    with pytest.raises(SessionAborted, match="during the questionnaire") as stop:
        c.ask(LIKERT, {})
    assert stop.value.answers == {"team_fluent": 4}


def test_console_io_introduce_at_closed_input_aborts():
    with pytest.raises(SessionAborted, match="before the session began"):
        ConsoleIO(io.StringIO(""), io.StringIO()).introduce("Hello")


def test_console_io_shows_the_robot_learning_while_the_questionnaire_is_asked():
    out = io.StringIO()
    c = ConsoleIO(io.StringIO("3\n" * 5), out)
    done = []
    answers = c.questionnaire(LIKERT, {}, during=lambda: done.append(1), label="robot practises")
    assert answers == dict.fromkeys(LIKERT, 3) and done == [1]
    assert "robot practises: finished in" in out.getvalue()
    c.while_robot_learns(lambda: done.append(2), "simulating")
    assert done == [1, 2] and "simulating: finished in" in out.getvalue()


def script_lines(n: int) -> str:
    """A participant who accepts, picks A, updates with A and answers 3, over and over."""
    return "\n" + "".join(
        f"{x}\n" for x in itertools.islice(itertools.cycle(["y", "A", "u A", "3"]), n)
    )


def test_console_session_in_process(tmp_path):
    cfg = CoLearningConfig(
        condition="procedural-q", offline_episodes=3000, round_episodes=2000, decision_episodes=50
    )
    out = io.StringIO()
    console = ConsoleIO(io.StringIO(script_lines(4000)), out)
    path = tmp_path / "K0.jsonl"
    res = run_session(
        "K0", "procedural-q", console, path, cfg=cfg, practice=False, base=offline_base(3000)
    )
    records = read_log(path)
    steps = [r for r in records if r["kind"] == "step"]
    assert steps and all(r["decided_by"] == "partner" for r in steps)
    assert {r["joint_action"][0] for r in steps} == {0}  # the participant always took A
    qs = [r for r in records if r["kind"] == "questionnaire"]
    assert len(qs) == 7 and all(set(q["answers"].values()) == {3} for q in qs)
    assert qs[-1]["session"] == "post-experiment" and list(qs[-1]["answers"]) == list(
        post_statements(3)
    )
    assert len(res.team_rewards) == 9
    text = out.getvalue()
    assert "=== train-1, round 1: wind 0, dryness 0 ===" in text
    assert "=== test-2, round 1: wind 2, dryness 9 ===" in text
    assert "Round over: team reward" in text and "-> you: A, robot:" in text
    assert "The tests are over. About the test tasks, rate each statement" in text
    assert "I was satisfied with the team's performance during test task 3. [1-5]" in text


SMALL_CFG = {"offline_episodes": 3000, "round_episodes": 2000, "decision_episodes": 50}


@pytest.mark.parametrize("lines", [3, 40, 200])
def test_input_closed_mid_session_aborts_and_resume_finishes_it(tmp_path, lines):
    """EOF after ``lines`` lines: no step is decided for the absent person, the questionnaire
    keeps what was answered (the rest null, with the reason), an aborted event ends the log."""
    cfg = CoLearningConfig(condition="procedural-q", **SMALL_CFG)
    base = offline_base(3000)
    path = tmp_path / "K0.jsonl"
    console = ConsoleIO(io.StringIO(script_lines(lines)), io.StringIO())
    with pytest.raises(SessionAborted, match="input closed"):
        run_session("K0", "procedural-q", console, path, cfg=cfg, practice=False, base=base)
    records = read_log(path)  # valid
    assert records[-1]["kind"] == "event" and records[-1]["message"] == ABORTED
    assert "input closed" in records[-1]["reason"]
    steps = [r for r in records if r["kind"] == "step"]
    assert all(r["decided_by"] == "partner" for r in steps)  # nothing decided after EOF
    for q in (r for r in records if r["kind"] == "questionnaire"):
        if None in q["answers"].values():
            assert q["missing_reason"].startswith("not answered: input closed")
            assert set(q["answers"].values()) - {None} == {3}
    before = path.read_bytes()
    res = run_session(
        "K0", "procedural-q", ConsoleIO(io.StringIO(script_lines(4000)), io.StringIO()), path,
        cfg=cfg, practice=False, base=base, resume=True,
    )  # fmt: skip
    assert path.read_bytes().startswith(before) and len(res.team_rewards) == 9
    after = read_log(path)
    assert [r["message"] for r in after if r["kind"] == "event"] == [ABORTED, RESUMED]
    positions = [(r["session"], r["round"], r["step"]) for r in after if r["kind"] == "step"]
    assert len(positions) == len(set(positions))


def test_cli_console_with_closed_stdin_exits_3(tmp_path):
    """`perturb-robot session` at a console whose stdin is closed: exit 3, one line, the log
    ends with the aborted event."""
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])}
    cmd = [sys.executable, "-m", "perturb_robot", "session", "--participant", "K2",
           "--condition", "procedural-q", "--no-practice", "--quick",
           "--log-dir", str(tmp_path)]  # fmt: skip
    root = Path(__file__).resolve().parents[1]
    proc = subprocess.run(cmd, stdin=subprocess.DEVNULL, capture_output=True, text=True,
                          timeout=300, env=env, cwd=root)  # fmt: skip
    assert proc.returncode == 3, proc.stderr[-2000:]
    err = [x for x in proc.stderr.splitlines() if not x.startswith("robot: ")]
    assert len(err) == 1 and "aborted: input closed" in err[0] and "--resume" in err[0]
    records = read_log(tmp_path / "K2.jsonl")
    assert [r["kind"] for r in records] == ["header", "event"]
    assert records[-1]["message"] == ABORTED


def test_keyboard_session_subprocess(tmp_path):
    """`perturb-robot session` with no --partner: a person at the keyboard, here a script."""
    cmd = [
        sys.executable,
        "-m",
        "perturb_robot",
        "session",
        "--participant",
        "K1",
        "--condition",
        "procedural-q",
        "--no-practice",
        "--quick",
        "--log-dir",
        str(tmp_path),
    ]
    proc = subprocess.run(
        cmd, input=script_lines(4000), capture_output=True, text=True, timeout=300
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "K1 (procedural-q): test-1" in proc.stdout
    assert "Your turn to open" in proc.stdout and "Robot: " in proc.stdout
    records = read_log(tmp_path / "K1.jsonl")
    header = records[0]
    assert header["config"]["partner"] == {"type": "human-keyboard"}
    assert header["config"]["practice"] is False
    rounds = [(r["session"], r["phase"]) for r in records if r["kind"] == "round"]
    sessions = [f"train-{i}" for i in (1, 2, 3) for _ in (1, 2)] + ["test-1", "test-2", "test-3"]
    assert rounds == [(s, ph) for s in sessions for ph in ("start", "end")]
    steps = [r for r in records if r["kind"] == "step"]
    by_partner = sum(r["decided_by"] == "partner" for r in steps)
    assert by_partner >= 0.9 * len(steps)
    human_opened = [r for r in steps if r["initiator"] == "human"]
    assert human_opened and all(
        r["messages"][0]
        == {"sender": "human", "type": "update", "text": "I will take fire A.", "human_action": 0}
        for r in human_opened
        if not r["timed_out"]
    )
    qs = [r for r in records if r["kind"] == "questionnaire"]
    assert len(qs) == 7 and all(q["answers"] == dict.fromkeys(LIKERT, 3) for q in qs[:6])
    assert qs[6]["answers"] == dict.fromkeys(post_statements(3), 3)


@pytest.mark.filterwarnings("ignore::pytest.PytestUnhandledThreadExceptionWarning")
def test_console_io_does_not_swallow_an_error_in_the_simulation():
    def failing():
        raise RuntimeError("simulation failed")

    c = ConsoleIO(io.StringIO(), io.StringIO())
    with pytest.raises(RuntimeError, match="simulation failed"):
        c.while_robot_learns(failing, "robot simulates")
