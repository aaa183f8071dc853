"""A participant session end to end (§7.2): the schedule, the log it writes, the checkpoint, and
``resume`` after a crash at every kind of point — including a real SIGKILL of a session process."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from perturb_robot.cli import main
from perturb_robot.domains.fire import DEFAULT_INITIAL
from perturb_robot.errors import InvalidParameterError, LogFileError
from perturb_robot.team import session as session_mod
from perturb_robot.team.colearning import (
    TEST_BASE_INITIAL,
    CoLearningConfig,
    offline_base,
    training_schedule,
)
from perturb_robot.team.log import POST_SESSION, SessionLog, read_log
from perturb_robot.team.partners import make_partner
from perturb_robot.team.roles import Participant
from perturb_robot.team.session import (
    LIKERT,
    PRACTICE_LIMITS,
    STEP_LIMIT,
    SimulatedIO,
    post_statements,
    run_session,
    schedule,
    time_limit_for,
)
from perturb_robot.team.session import test_rewards as session_test_rewards

SMALL = {"offline_episodes": 3000, "round_episodes": 2000, "decision_episodes": 50}
VOLATILE = ("seq", "time", "seconds", "decision_seconds", "created")  # differ run to run


@pytest.fixture(scope="module")
def base():
    """The offline base Q of a session with seed 0 and 3,000 offline episodes."""
    return offline_base(3000, seed=0)


def small_cfg(condition: str = "perturbation-adapt") -> CoLearningConfig:
    return CoLearningConfig(condition=condition, **SMALL)


def run(path, base, condition="perturbation-adapt", partner="random", io=None, **kw):
    io = io or SimulatedIO(make_partner(partner), seed=0)
    return run_session("P01", condition, io, path, cfg=small_cfg(condition), base=base, **kw)


def strip(rec: dict) -> dict:
    return {k: v for k, v in rec.items() if k not in VOLATILE}


def steps_of(records) -> list[dict]:
    return [strip(r) for r in records if r["kind"] == "step"]


def check_complete_log(path, condition: str, practice: bool = True) -> list[dict]:
    """The log of a finished session: every round started and ended once, in schedule order,
    its steps consecutive from 0 between the markers; one questionnaire per training round, and
    the post-experiment one after the last test round."""
    records = read_log(path)
    header = records[0]
    assert header["kind"] == "header" and header["condition"] == condition
    rounds = [(r.session, r.round) for r in schedule(condition, small_cfg(condition), practice)]
    expected_q = [(r.session, r.round) for r in training_schedule(condition)]
    order, questionnaires = [], []
    current, steps, last_end = None, [], None
    for rec in records[1:]:
        kind = rec["kind"]
        if kind == "round":
            key = (rec["session"], rec["round"])
            if rec["phase"] == "start":
                assert current is None, f"{key} starts inside {current}"
                current, steps = key, []
            else:
                assert current == key, f"{key} ends but {current} is open"
                assert [s["step"] for s in steps] == list(range(len(steps)))
                assert rec["steps"] == len(steps)
                assert rec["team_reward"] == pytest.approx(sum(s["reward"] for s in steps))
                assert (steps and steps[-1]["done"]) or len(steps) == 30
                order.append(key)
                current, last_end = None, key
        elif kind == "step":
            assert current == (rec["session"], rec["round"]), "a step outside its round"
            steps.append(rec)
        elif kind == "questionnaire" and rec["session"] == POST_SESSION:
            assert current is None and last_end == rounds[-1] and rec["round"] == 0
            n_tests = sum(r.test for r in schedule(condition, small_cfg(condition), practice))
            assert list(rec["answers"]) == list(post_statements(n_tests))
            assert all(isinstance(v, int) and 1 <= v <= 5 for v in rec["answers"].values())
            questionnaires.append((rec["session"], rec["round"]))
        elif kind == "questionnaire":
            assert current is None, "a questionnaire during a round"
            assert (rec["session"], rec["round"]) == last_end
            assert set(rec["answers"]) == set(LIKERT)
            assert all(isinstance(v, int) and 1 <= v <= 5 for v in rec["answers"].values())
            questionnaires.append((rec["session"], rec["round"]))
    assert current is None
    assert order == rounds
    assert questionnaires == [*expected_q, (POST_SESSION, 0)]
    assert records[-1]["kind"] == "questionnaire"  # the post-experiment block ends the session
    positions = Counter((r["session"], r["round"], r["step"]) for r in records if "step" in r)
    assert max(positions.values()) == 1
    return records


# --- the schedule ---------------------------------------------------------------------------


@pytest.mark.parametrize("condition", ["perturbation-adapt", "perturbation-q", "procedural-q"])
def test_schedule_is_practice_training_test(condition):
    rounds = schedule(condition, small_cfg(condition))
    assert [(r.session, r.round) for r in rounds] == [
        ("practice-1", 1),
        ("practice-2", 1),
        *((f"train-{i}", k) for i in (1, 2, 3) for k in (1, 2)),
        ("test-1", 1),
        ("test-2", 1),
        ("test-3", 1),
    ]
    assert [r.task for r in rounds[:2]] == [(0, 0), (0, 0)]
    assert rounds[2:8] == training_schedule(condition)
    assert [r.task for r in rounds[8:]] == [(0, 0), (2, 9), (9, 2)]
    assert [r.initial for r in rounds[8:]] == [TEST_BASE_INITIAL, DEFAULT_INITIAL, DEFAULT_INITIAL]
    assert [r.test for r in rounds] == [False] * 8 + [True] * 3
    without = schedule(condition, small_cfg(condition), practice=False)
    assert without == rounds[2:]


def test_schedule_uses_the_configured_test_tasks():
    cfg = CoLearningConfig(test_tasks=((4, 4),))
    rounds = schedule("perturbation-adapt", cfg, practice=False)
    assert [(r.session, r.task) for r in rounds[6:]] == [("test-1", (4, 4))]


def test_time_limits_per_round():
    rounds = schedule("perturbation-adapt", small_cfg())
    assert [time_limit_for(r) for r in rounds] == [*PRACTICE_LIMITS] + [STEP_LIMIT] * 9
    assert PRACTICE_LIMITS == (15.0, 10.0) and STEP_LIMIT == 10.0


# --- a whole session ------------------------------------------------------------------------


@pytest.mark.parametrize("partner", ["rational", "semi-rational", "random", "noisy-rational"])
def test_session_with_each_partner_writes_a_complete_log(tmp_path, base, partner):
    path = tmp_path / "P01.jsonl"
    res = run(path, base, partner=partner)
    records = check_complete_log(path, "perturbation-adapt")
    header = records[0]
    assert header["participant"] == "P01"
    cfg = header["config"]
    assert cfg["partner"]["type"] == partner
    assert cfg["seed"] == 0 and cfg["practice"] is True
    assert cfg["thresholds"]["eps_sugg"] == 5.0 and cfg["thresholds"]["eps_acc"] == 5.0
    assert cfg["colearning"]["round_episodes"] == 2000
    # the result's rewards are the sums of the logged step rewards
    sums: dict[str, float] = {}
    for r in records:
        if r["kind"] == "step":
            key = f"{r['session']}/{r['round']}"
            sums[key] = sums.get(key, 0.0) + r["reward"]
    assert res.team_rewards == pytest.approx(sums)
    assert len(res.team_rewards) == 11
    assert res.resumed_from is None and res.log_path == path
    assert set(session_test_rewards(res)) == {"test-1", "test-2", "test-3"}


@pytest.mark.parametrize("condition", ["perturbation-adapt", "perturbation-q", "procedural-q"])
def test_session_per_condition(tmp_path, base, condition):
    path = tmp_path / "P01.jsonl"
    run(path, base, condition=condition, partner="semi-rational")
    records = check_complete_log(path, condition)
    starts = {
        (r["session"], r["round"]): r
        for r in records
        if r["kind"] == "round" and r["phase"] == "start"
    }
    for rnd in schedule(condition, small_cfg(condition)):
        st = starts[(rnd.session, rnd.round)]
        assert st["task"] == list(rnd.task) and st["variant"] == rnd.variant
        # the robot's model is the true task off by at most the noise (1), within 0..9
        assert all(
            abs(m - t) <= 1 and 0 <= m <= 9 for m, t in zip(st["model"], rnd.task, strict=True)
        )
    steps = [r for r in records if r["kind"] == "step"]
    for rec in steps:
        assert rec["task"] == starts[(rec["session"], rec["round"])]["task"]
        assert rec["initiator"] == ("robot" if rec["step"] % 2 == 0 else "human")
        assert rec["decided_by"] == "partner" and not rec["timed_out"]
        assert rec["messages"], "every step has at least one message"
        assert len(rec["state"]) == len(rec["next_state"]) == 5
    tests = [r for r in steps if r["session"].startswith("test")]
    assert tests and all(r["decision_seconds"] > 0 for r in tests)
    first_test = next(r for r in tests if r["session"] == "test-1")
    assert first_test["state"] == list(TEST_BASE_INITIAL)


def test_session_without_practice(tmp_path, base):
    path = tmp_path / "P01.jsonl"
    res = run(path, base, practice=False)
    check_complete_log(path, "perturbation-adapt", practice=False)
    assert read_log(path)[0]["config"]["practice"] is False
    assert not any(k.startswith("practice") for k in res.team_rewards)


def test_session_is_reproducible_from_its_seed(tmp_path, base):
    a, b, c = (tmp_path / f"{n}.jsonl" for n in "abc")
    run(a, base, seed=3)
    run(b, base, seed=3)
    run(c, base, seed=4)
    assert steps_of(read_log(a)) == steps_of(read_log(b))
    assert steps_of(read_log(a)) != steps_of(read_log(c))


def test_session_records_the_thresholds(tmp_path, base):
    path = tmp_path / "P01.jsonl"
    run(path, base, thresholds={"eps_sugg": 0.0, "eps_acc": 10.0})
    records = read_log(path)
    assert records[0]["config"]["thresholds"]["eps_sugg"] == 0.0
    steps = [r for r in records if r["kind"] == "step"]
    assert all(r["thresholds"] == {"eps_sugg": 0.0, "eps_acc": 10.0} for r in steps)


def test_session_refuses_to_create_over_an_existing_log(tmp_path, base):
    path = tmp_path / "P01.jsonl"
    run(path, base)
    before = path.read_bytes()
    with pytest.raises(LogFileError, match="already exists"):
        run(path, base)
    assert path.read_bytes() == before


def test_mismatched_cfg_condition_is_refused(tmp_path, base):
    with pytest.raises(InvalidParameterError, match=r"cfg\.condition"):
        run_session(
            "P01",
            "procedural-q",
            SimulatedIO(make_partner("random")),
            tmp_path / "x.jsonl",
            cfg=small_cfg("perturbation-q"),
            base=base,
        )
    assert not (tmp_path / "x.jsonl").exists()


def test_checkpoint_is_written_beside_the_log(tmp_path, base):
    path = tmp_path / "P01.jsonl"
    run(path, base)
    ckpt = tmp_path / "P01.jsonl.robot.npz"
    assert ckpt.exists()
    with np.load(ckpt) as d:
        assert int(d["index"]) == 10  # the last round started: test-3
        assert d["Qs"].shape == (3, 3125, 36) and d["Qrs"].shape == (3, 3125, 6)
        assert 0 <= int(d["active"]) < 3


def test_a_new_session_ignores_a_stale_checkpoint(tmp_path, base):
    path = tmp_path / "P01.jsonl"
    (tmp_path / "P01.jsonl.robot.npz").write_bytes(b"junk from a deleted log")
    run(path, base)
    check_complete_log(path, "perturbation-adapt")


def test_simulated_io_echo_prints_the_session(tmp_path, base):
    lines: list[str] = []
    io = SimulatedIO(make_partner("rational"), seed=0, echo=lines.append)
    run(tmp_path / "P01.jsonl", base, io=io)
    text = "\n".join(lines)
    assert "Five houses A-E are on fire" in text
    assert "== practice-1 round 1" in text and "== test-3 round 1" in text
    assert "team reward" in text


def test_questionnaire_runs_while_the_robot_learns():
    class IO(Participant):
        partner = make_partner("random")
        introduce = round_started = step_done = round_finished = lambda *a: None

        def ask(self, statements, context):
            order.append("ask")
            return dict.fromkeys(statements, 3)

    order: list[str] = []
    answers = IO().questionnaire(LIKERT, {}, during=lambda: order.append("work"))
    assert answers == dict.fromkeys(LIKERT, 3)
    assert sorted(order) == ["ask", "work"]


# --- resume after a crash (emulated: an exception where a kill could land) ------------------


class Crash(BaseException):
    """Stands in for a kill: not an Exception, so nothing on the way catches it."""


class CrashingIO(SimulatedIO):
    """A simulated participant whose IO raises Crash at a chosen point."""

    def __init__(self, where: str, n: int = 1, seed: int = 0, session: str | None = None):
        super().__init__(make_partner("random"), seed=seed)
        self.where, self.n, self.count = where, n, 0
        self.session, self.current = session, None  # count only the steps of ``session``

    def _tick(self, where: str) -> None:
        if where == self.where:
            self.count += 1
            if self.count == self.n:
                raise Crash(where)

    def step_done(self, task, result, texts):
        if self.where == "done-step" and result.done:
            self._tick("done-step")
        if self.session in (None, self.current):
            self._tick("step")
        super().step_done(task, result, texts)

    def ask(self, statements, context):
        self._tick("ask")
        return super().ask(statements, context)

    def round_finished(self, rnd, team_reward, steps):
        self._tick("round_finished")
        super().round_finished(rnd, team_reward, steps)

    def round_started(self, rnd, task, state):
        self.current = rnd.session
        self._tick("round_started")
        super().round_started(rnd, task, state)

    def while_robot_learns(self, work, label):
        self._tick("learns")
        super().while_robot_learns(work, label)


@pytest.fixture
def checkpoints(monkeypatch):
    """Record the robot at every round start (each checkpoint) by run label."""
    saved: dict[str, dict[int, dict]] = {}
    label = {"now": "ref"}
    real = session_mod._save_checkpoint

    def spy(path, robot, index, stamp):
        arrays = {k: np.array(v, copy=True) for k, v in robot.arrays().items()}
        saved.setdefault(label["now"], {})[index] = arrays
        real(path, robot, index, stamp)

    monkeypatch.setattr(session_mod, "_save_checkpoint", spy)
    return saved, label


def crash_then_resume(tmp_path, base, io, condition="perturbation-adapt"):
    path = tmp_path / "P01.jsonl"
    with pytest.raises(Crash):
        run(path, base, condition=condition, io=io)
    before = path.read_bytes()
    res = run(path, base, condition=condition, resume=True)
    after = path.read_bytes()
    assert after.startswith(before), "resume rewrote what was logged before the crash"
    return path, before, res


def same_robot(a: dict, b: dict) -> bool:
    return all(np.array_equal(a[k], b[k]) for k in ("Qs", "Qrs", "active"))


BOUNDARY_CRASHES = [
    ("learns", 1),  # while the robot simulates before train-1/1 (no questionnaire due)
    ("ask", 1),  # the questionnaire after train-1/1 (the robot simulates meanwhile)
    ("ask", 4),  # after train-2/2
    ("ask", 6),  # the last one, before test-1
    ("round_finished", 3),  # after the end marker of train-1/1
    ("round_finished", 8),  # after train-3/2
    ("round_finished", 11),  # after the last round
    ("round_started", 5),  # after train-2/1's start marker, before its first step
    ("done-step", 4),  # the goal step of the 4th round to reach it is logged, its end is not
]


@pytest.mark.parametrize("where, n", BOUNDARY_CRASHES)
def test_resume_at_a_round_boundary_gives_the_uninterrupted_session(
    tmp_path, base, checkpoints, where, n
):
    saved, label = checkpoints
    ref = tmp_path / "ref" / "P01.jsonl"
    run(ref, base)
    label["now"] = "crash"
    (tmp_path / "x").mkdir()
    path, _, res = crash_then_resume(tmp_path / "x", base, CrashingIO(where, n))
    records = check_complete_log(path, "perturbation-adapt")
    # The crash came between rounds, so nothing random was cut short: the resumed session
    # executes exactly the steps of the uninterrupted one, with exactly its robot.
    assert steps_of(records) == steps_of(read_log(ref))
    for index, arrays in saved["crash"].items():
        assert same_robot(arrays, saved["ref"][index]), f"robot differs at round {index}"
    assert res.team_rewards == pytest.approx(run_rewards(read_log(ref)))
    events = [r for r in records if r["kind"] == "event"]
    assert [e["message"] for e in events] == ["session resumed"]


def run_rewards(records) -> dict[str, float]:
    return {
        f"{r['session']}/{r['round']}": r["team_reward"]
        for r in records
        if r["kind"] == "round" and r["phase"] == "end"
    }


def test_resume_after_the_checkpoint_before_the_start_marker(tmp_path, base, monkeypatch):
    real = session_mod._save_checkpoint

    def crash_at_5(path, robot, index, stamp):
        real(path, robot, index, stamp)
        if index == 5 and not path.with_name("crashed").exists():
            path.with_name("crashed").touch()
            raise Crash("after checkpoint 5")

    ref = tmp_path / "ref.jsonl"
    run(ref, base)
    monkeypatch.setattr(session_mod, "_save_checkpoint", crash_at_5)
    path = tmp_path / "P01.jsonl"
    with pytest.raises(Crash):
        run(path, base)
    assert run_rewards(read_log(path)).keys() == {
        "practice-1/1",
        "practice-2/1",
        "train-1/1",
        "train-1/2",
        "train-2/1",
    }
    run(path, base, resume=True)
    records = check_complete_log(path, "perturbation-adapt")
    assert steps_of(records) == steps_of(read_log(ref))


@pytest.mark.parametrize(
    "session, offset",
    [
        ("practice-1", 1),
        ("train-1", 1),
        ("train-2", 3),
        ("train-3", 1),
        ("test-1", 1),
        ("test-3", 1),
        ("test-3", 2),
    ],
)
def test_resume_in_the_middle_of_a_round_rebuilds_the_robot(tmp_path, base, session, offset):
    """A crash after a step: the resumed session continues with the next step, with the robot
    it had. When the robot opens that step its Q-values are the uninterrupted run's (when the
    partner opens, they depend on what the partner said, drawn from a new random stream)."""
    ref = tmp_path / "ref.jsonl"
    run(ref, base)
    ref_steps = steps_of(read_log(ref))
    n = next(i for i, s in enumerate(ref_steps) if s["session"] == session) + offset + 1
    assert len(ref_steps) > n, "the reference session is long enough"
    path, _, res = crash_then_resume(tmp_path, base, CrashingIO("step", n))
    records = check_complete_log(path, "perturbation-adapt")
    steps = steps_of(records)
    assert steps[:n] == ref_steps[:n]  # what was logged before the crash
    # the first resumed step: same place, same robot, so the same values compared
    nxt, want = steps[n], ref_steps[n]
    for key in ("session", "round", "step", "state", "initiator"):
        assert nxt[key] == want[key], key
    if want["initiator"] == "robot":
        assert nxt["q_values"] == want["q_values"]
    last = ref_steps[n - 1]
    assert res.resumed_from == (last["session"], last["round"], last["step"])
    resumed = next(r for r in records if r["kind"] == "event")
    assert resumed["message"] == "session resumed"
    assert resumed["last_position"] == [last["session"], last["round"], last["step"]]


def test_resume_repairs_a_partial_last_line(tmp_path, base):
    path = tmp_path / "P01.jsonl"
    with pytest.raises(Crash):
        run(path, base, io=CrashingIO("step", 20))
    complete = path.read_bytes()
    partial = b'{"schema": 1, "kind": "step", "seq": 999, "sess'
    with open(path, "ab") as fh:
        fh.write(partial)
    with pytest.raises(LogFileError, match="incomplete last line"):
        read_log(path)
    run(path, base, resume=True)
    assert path.read_bytes().startswith(complete)
    records = check_complete_log(path, "perturbation-adapt")
    dropped = [r for r in records if r["kind"] == "event" and "dropped_bytes" in r]
    assert len(dropped) == 1 and dropped[0]["dropped_bytes"] == len(partial)


def test_resume_twice(tmp_path, base):
    path = tmp_path / "P01.jsonl"
    with pytest.raises(Crash):
        run(path, base, io=CrashingIO("step", 10))
    with pytest.raises(Crash):
        run(path, base, io=CrashingIO("step", 40), resume=True)
    run(path, base, resume=True)
    records = check_complete_log(path, "perturbation-adapt")
    assert [r["message"] for r in records if r["kind"] == "event"] == ["session resumed"] * 2


@pytest.mark.parametrize("condition", ["perturbation-q", "procedural-q"])
def test_resume_in_a_test_round_of_a_q_condition(tmp_path, base, condition):
    ref = tmp_path / "ref.jsonl"
    run(ref, base, condition=condition)
    ref_steps = steps_of(read_log(ref))
    n = next(i for i, s in enumerate(ref_steps) if s["session"] == "test-2") + 2
    path, _, _ = crash_then_resume(tmp_path, base, CrashingIO("step", n), condition=condition)
    steps = steps_of(check_complete_log(path, condition))
    assert steps[:n] == ref_steps[:n]
    assert steps[n]["step"] == 2 and steps[n]["initiator"] == "robot"
    assert steps[n]["q_values"] == ref_steps[n]["q_values"]


def test_resume_of_a_finished_session_adds_nothing_but_a_note(tmp_path, base):
    path = tmp_path / "P01.jsonl"
    first = run(path, base)
    before = read_log(path)
    res = run(path, base, resume=True)
    after = read_log(path)
    assert [strip(r) for r in after[: len(before)]] == [strip(r) for r in before]
    assert [r["kind"] for r in after[len(before) :]] == ["event"]
    assert res.team_rewards == first.team_rewards


def test_resume_uses_the_seed_and_practice_of_the_header(tmp_path, base):
    ref = tmp_path / "ref.jsonl"
    run(ref, base, seed=5, practice=False)
    path = tmp_path / "P01.jsonl"
    with pytest.raises(Crash):
        run(path, base, io=CrashingIO("ask", 2), seed=5, practice=False)
    run(path, base, resume=True)  # seed 0 and practice=True by default: the header wins
    records = check_complete_log(path, "perturbation-adapt", practice=False)
    assert steps_of(records) == steps_of(read_log(ref))


def test_resume_refuses_another_participant_or_condition(tmp_path, base):
    path = tmp_path / "P01.jsonl"
    with pytest.raises(Crash):
        run(path, base, io=CrashingIO("step", 5))
    before = path.read_bytes()
    with pytest.raises(InvalidParameterError, match="belongs to participant 'P01'"):
        run(path, base, condition="procedural-q", resume=True)
    with pytest.raises(InvalidParameterError, match="belongs to participant"):
        run_session(
            "P02",
            "perturbation-adapt",
            SimulatedIO(make_partner("random")),
            path,
            cfg=small_cfg(),
            base=base,
            resume=True,
        )
    assert path.read_bytes() == before


def test_resume_without_a_log_is_refused(tmp_path, base):
    with pytest.raises(LogFileError, match="no such log file to resume"):
        run(tmp_path / "P01.jsonl", base, resume=True)
    assert not (tmp_path / "P01.jsonl").exists()


def test_resume_without_the_checkpoint_never_duplicates_steps(tmp_path, base):
    path = tmp_path / "P01.jsonl"
    with pytest.raises(Crash):
        run(path, base, io=CrashingIO("step", 30))
    (tmp_path / "P01.jsonl.robot.npz").unlink()
    try:
        run(path, base, resume=True)
    except LogFileError:
        return  # refusing is fine
    check_complete_log(path, "perturbation-adapt")


def test_resume_keeps_the_sessions_thresholds(tmp_path, base):
    path = tmp_path / "P01.jsonl"
    th = {"eps_sugg": 2.0, "eps_acc": 2.0}
    with pytest.raises(Crash):
        run(path, base, io=CrashingIO("step", 30), thresholds=th)
    try:
        run(path, base, resume=True)  # default thresholds (5, 5)
    except InvalidParameterError:
        return  # refusing the mismatch is fine
    steps = [r for r in read_log(path) if r["kind"] == "step"]
    assert all(r["thresholds"] == th for r in steps)


# --- the CLI --------------------------------------------------------------------------------


def session_argv(log_dir, *extra, participant="P1", condition="perturbation-adapt"):
    return [
        "session",
        "--participant",
        participant,
        "--condition",
        condition,
        "--log-dir",
        str(log_dir),
        *extra,
    ]


def test_cli_resume_without_a_log_exits_2(tmp_path, capsys):
    rc = main(session_argv(tmp_path, "--partner", "random", "--resume"))
    assert rc == 2
    err = capsys.readouterr().err
    assert "nothing to resume" in err and "P1.jsonl" in err
    assert len(err.strip().splitlines()) == 1
    assert not (tmp_path / "P1.jsonl").exists()


def test_cli_refuses_to_start_over_an_existing_log(tmp_path, capsys):
    path = tmp_path / "P1.jsonl"
    path.write_text("precious data\n")
    rc = main(session_argv(tmp_path, "--partner", "random"))
    assert rc == 2
    err = capsys.readouterr().err
    assert "exists" in err and "--resume" in err
    assert len(err.strip().splitlines()) == 1
    assert path.read_text() == "precious data\n"


def test_cli_refuses_an_id_that_differs_from_a_logs_only_in_case(tmp_path, capsys):
    """'p1' and 'P1' are two files on Linux, one on macOS/Windows, one participant to a person."""
    path = tmp_path / "P1.jsonl"
    path.write_text("precious data\n")
    before = sorted(tmp_path.iterdir())
    for extra in ((), ("--resume",)):
        rc = main(session_argv(tmp_path, "--partner", "random", *extra, participant="p1"))
        err = capsys.readouterr().err
        assert rc == 2, err
        assert len(err.strip().splitlines()) == 1
        assert "'p1'" in err and "'P1'" in err and "letter case" in err
    assert sorted(tmp_path.iterdir()) == before and path.read_text() == "precious data\n"
    with pytest.raises(LogFileError, match="differ only in letter case"):  # the engine too
        SessionLog.create(tmp_path / "p1.jsonl", participant="p1", condition="procedural-q")
    assert sorted(tmp_path.iterdir()) == before


def test_cli_resume_of_another_condition_exits_2(tmp_path, base, capsys):
    path = tmp_path / "P1.jsonl"
    with pytest.raises(Crash):
        run_session(
            "P1", "perturbation-adapt", CrashingIO("step", 5), path, cfg=small_cfg(), base=base
        )
    before = path.read_bytes()
    rc = main(session_argv(tmp_path, "--partner", "random", "--resume", condition="procedural-q"))
    assert rc == 2
    err = capsys.readouterr().err
    assert "belongs to participant 'P1'" in err and len(err.strip().splitlines()) == 1
    assert path.read_bytes() == before


@pytest.mark.parametrize("condition", ["telepathy", None])
def test_cli_bad_condition_is_one_line_naming_the_valid_ones(tmp_path, capsys, condition):
    argv = session_argv(tmp_path, "--partner", "random", condition=condition)
    rc = main([x for x in argv if x is not None] if condition else argv[:3] + argv[5:])
    err = capsys.readouterr().err
    assert rc == 2 and len(err.strip().splitlines()) == 1
    assert repr(condition) in err if condition else "--condition is missing" in err
    assert "perturbation-adapt, perturbation-q, procedural-q" in err
    assert list(tmp_path.iterdir()) == []


def test_cli_session_simulated_end_to_end(tmp_path, capsys):
    js = tmp_path / "out.json"
    rc = main(
        session_argv(
            tmp_path,
            "--partner",
            "rational",
            "--quick",
            "--seed",
            "2",
            "--json",
            str(js),
            condition="procedural-q",
        )
    )
    assert rc == 0
    out = capsys.readouterr().out
    assert "P1 (procedural-q): test-1" in out
    path = tmp_path / "P1.jsonl"
    records = read_log(path)
    header = records[0]
    assert header["config"]["colearning"]["offline_episodes"] == 100_000
    assert header["config"]["colearning"]["round_episodes"] == 50_000
    assert header["config"]["seed"] == 2
    doc = json.loads(js.read_text())
    assert doc["log"] == str(path) and len(doc["team_rewards"]) == 11
    assert doc["team_rewards"] == pytest.approx(run_rewards(records))


# --- a real SIGKILL -------------------------------------------------------------------------

# A session process like `perturb-robot session --partner random --quick`, with a partner that
# takes 10 ms per answer so the kill lands mid-session.
CHILD = textwrap.dedent(
    """
    import sys, time
    from perturb_robot.team.colearning import CoLearningConfig
    from perturb_robot.team.partners import RandomPartner
    from perturb_robot.team.session import SimulatedIO, run_session

    class SlowRandom(RandomPartner):
        def initiate(self, turn):
            time.sleep(0.01)
            return super().initiate(turn)

        def respond(self, turn, suggestion):
            time.sleep(0.01)
            return super().respond(turn, suggestion)

        def choose(self, turn, robot_action):
            time.sleep(0.01)
            return super().choose(turn, robot_action)

    participant, condition, path, episodes = sys.argv[1:5]
    resume = sys.argv[5:] == ["resume"]
    offline, per_round, decision = (int(x) for x in episodes.split(","))
    cfg = CoLearningConfig(condition=condition, offline_episodes=offline,
                           round_episodes=per_round, decision_episodes=decision)
    run_session(participant, condition, SimulatedIO(SlowRandom(), seed=0), path, cfg=cfg,
                seed=0, thresholds={"eps_sugg": 5.0, "eps_acc": 5.0}, resume=resume)
    """
)


def kill_session_at(
    path: Path, lines: int, episodes: str, want=None, resume: bool = False
) -> bytes:
    """Start the child session, SIGKILL it once the log has ``lines`` complete lines (and the
    last one satisfies ``want``); return the log's bytes after the kill."""
    argv = [path.stem, "perturbation-adapt", str(path), episodes, *(["resume"] * resume)]
    proc = subprocess.Popen(
        [sys.executable, "-c", CHILD, *argv],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    try:
        deadline = time.monotonic() + 60
        while True:
            if proc.poll() is not None:
                pytest.fail(f"the session exited before the kill: {proc.stderr.read().decode()}")
            if time.monotonic() > deadline:
                pytest.fail(f"the session did not write {lines} lines in 60 s")
            data = path.read_bytes() if path.exists() else b""
            complete = data[: data.rfind(b"\n") + 1].splitlines()
            if len(complete) >= lines and (want is None or want(json.loads(complete[-1]))):
                os.kill(proc.pid, signal.SIGKILL)
                break
            time.sleep(0.002)
        assert proc.wait(timeout=10) == -signal.SIGKILL
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        proc.stderr.close()
    return path.read_bytes()


def check_after_kill(path: Path, before: bytes) -> list[dict]:
    complete = before[: before.rfind(b"\n") + 1]
    final = path.read_bytes()
    # every record complete before the kill is still there, byte for byte
    assert final.startswith(complete)
    records = check_complete_log(path, "perturbation-adapt")
    killed = [json.loads(x) for x in complete.splitlines()]
    steps_before = [r for r in killed if r["kind"] == "step"]
    resumed = next(r for r in records if r["kind"] == "event" and r["message"] == "session resumed")
    if steps_before:
        last = steps_before[-1]
        assert resumed["last_position"] == [last["session"], last["round"], last["step"]]
        # at most the step in progress was lost: the next logged step continues after it
        later = [r for r in records[resumed["seq"] :] if r["kind"] == "step"]
        nxt = later[0]
        if (nxt["session"], nxt["round"]) == (last["session"], last["round"]):
            assert nxt["step"] == last["step"] + 1
        else:
            assert nxt["step"] == 0 and last["done"]
    return records


@pytest.mark.slow
@pytest.mark.skipif(not hasattr(signal, "SIGKILL"), reason="needs SIGKILL")
def test_sigkill_then_cli_resume(tmp_path, capsys):
    path = tmp_path / "P1.jsonl"
    before = kill_session_at(path, 25, "100000,50000,1500")  # the CLI's --quick numbers
    assert before.count(b"\n") >= 25
    rc = main(session_argv(tmp_path, "--partner", "random", "--quick", "--resume"))
    assert rc == 0, capsys.readouterr().err
    records = check_after_kill(path, before)
    ends = [r for r in records if r["kind"] == "round" and r["phase"] == "end"]
    assert len(ends) == 11


@pytest.mark.slow
@pytest.mark.skipif(not hasattr(signal, "SIGKILL"), reason="needs SIGKILL")
def test_sigkill_in_a_test_round_then_resume_rebuilds_the_robot(tmp_path, base):
    ref = tmp_path / "ref" / "P1.jsonl"
    run_session(
        "P1",
        "perturbation-adapt",
        SimulatedIO(make_partner("random"), seed=0),
        ref,
        cfg=small_cfg(),
        base=base,
        seed=0,
    )
    ref_steps = steps_of(read_log(ref))
    path = tmp_path / "P1.jsonl"

    def in_a_test_round(rec):  # a partner-opened step: the robot opens the next one
        return (
            rec["kind"] == "step"
            and rec["session"].startswith("test")
            and rec["step"] % 2 == 1
            and not rec["done"]
        )

    before = kill_session_at(path, 2, "3000,2000,50", want=in_a_test_round)
    run_session(
        "P1",
        "perturbation-adapt",
        SimulatedIO(make_partner("random"), seed=0),
        path,
        cfg=small_cfg(),
        base=base,
        resume=True,
    )
    records = check_after_kill(path, before)
    steps = steps_of(records)
    n = sum(1 for x in before[: before.rfind(b"\n") + 1].splitlines() if b'"kind": "step"' in x)
    # the killed process ran the same session as the reference up to the kill ...
    assert steps[:n] == ref_steps[:n]
    # ... and the resumed one continued with the same robot (test rounds: AdaPT decisions)
    assert steps[n]["session"].startswith("test")
    for key in ("state", "step", "initiator"):
        assert steps[n][key] == ref_steps[n][key], key
    if steps[n]["initiator"] == "robot":  # nearly always: the kill lands in the next step
        assert steps[n]["q_values"] == ref_steps[n]["q_values"]


def test_a_refused_resume_releases_the_log(tmp_path, base):
    path = tmp_path / "P01.jsonl"
    with pytest.raises(Crash):
        run(path, base, io=CrashingIO("step", 5))
    with pytest.raises(InvalidParameterError) as refused:
        run(path, base, condition="procedural-q", resume=True)
    assert refused.value is not None  # the caller keeps the error ...
    run(path, base, resume=True)  # ... and resumes with the right condition
    check_complete_log(path, "perturbation-adapt")


def test_cli_resume_with_a_corrupt_checkpoint_exits_2(tmp_path, base, capsys):
    path = tmp_path / "P1.jsonl"
    with pytest.raises(Crash):
        run_session(
            "P1", "perturbation-adapt", CrashingIO("step", 5), path, cfg=small_cfg(), base=base
        )
    (tmp_path / "P1.jsonl.robot.npz").write_bytes(b"not a checkpoint")
    rc = main(session_argv(tmp_path, "--partner", "random", "--quick", "--resume"))
    err = capsys.readouterr().err
    assert rc == 2
    assert "robot.npz" in err and len(err.strip().splitlines()) == 1


def test_analysis_of_a_resumed_session_counts_each_step_once(tmp_path, base):
    from perturb_robot.experiments.analysis import participant_summary

    path, _, res = crash_then_resume(tmp_path, base, CrashingIO("step", 2, session="test-2"))
    records = check_complete_log(path, "perturbation-adapt")
    summary = participant_summary(records)
    assert summary["complete"]
    for session in ("test-1", "test-2", "test-3"):
        t = summary["tests"][session]
        assert t["team_reward"] == pytest.approx(res.team_rewards[f"{session}/1"])
        assert t["steps"] == sum(
            1 for r in records if r["kind"] == "step" and r["session"] == session
        )


@pytest.mark.filterwarnings("ignore::pytest.PytestUnhandledThreadExceptionWarning")
def test_an_error_in_the_simulation_during_the_questionnaire_is_not_swallowed():
    def failing():
        raise RuntimeError("simulation failed")

    io = SimulatedIO(make_partner("random"))
    with pytest.raises(RuntimeError, match="simulation failed"):
        io.while_robot_learns(failing, "robot simulates")  # no questionnaire: raised
    with pytest.raises(RuntimeError, match="simulation failed"):
        io.questionnaire(LIKERT, {"team_reward": -100.0}, during=failing)


# --- data integrity (issue 8): ids, checkpoints that belong to one log, disk full, abort ----


@pytest.mark.parametrize("pid", ["../../x", "/tmp/abs-id", "a/b", "..", "P 1"])
def test_participant_ids_never_leave_the_log_folder(tmp_path, base, pid):
    with pytest.raises(InvalidParameterError, match=r"is not a name: expected 1 to 64 ASCII"):
        session_mod.participant_log_path(tmp_path / "logs", pid)
    with pytest.raises(InvalidParameterError, match="is not a name"):
        run_session(pid, "perturbation-adapt", SimulatedIO(make_partner("random")),
                    tmp_path / "x.jsonl", cfg=small_cfg(), base=base)  # fmt: skip
    assert list(tmp_path.iterdir()) == []


def test_the_log_path_is_a_plain_file_in_the_folder(tmp_path):
    logs = tmp_path / "logs"
    logs.mkdir()
    assert session_mod.participant_log_path(logs, "P1") == logs / "P1.jsonl"
    (logs / "P2.jsonl").symlink_to(tmp_path / "outside.jsonl")
    with pytest.raises(InvalidParameterError, match=r"P2\.jsonl is a link"):
        session_mod.participant_log_path(logs, "P2")
    (logs / "P3.jsonl.robot.npz").symlink_to(tmp_path / "outside.npz")
    with pytest.raises(InvalidParameterError, match=r"P3.jsonl.robot.npz is a link"):
        session_mod.participant_log_path(logs, "P3")
    (tmp_path / "afile").write_text("x")
    with pytest.raises(InvalidParameterError, match="is not a directory"):
        session_mod.participant_log_path(tmp_path / "afile", "P1")


def test_the_checkpoint_names_the_log_state_it_reflects(tmp_path, base):
    path = tmp_path / "P01.jsonl"
    old = os.umask(0o022)
    try:
        run(path, base)
    finally:
        os.umask(old)
    records = read_log(path)
    ckpt = tmp_path / "P01.jsonl.robot.npz"
    assert ckpt.stat().st_mode & 0o777 == 0o644
    assert not list(tmp_path.glob("*.part"))
    with np.load(ckpt) as d:
        assert str(d["participant"]) == "P01" and str(d["condition"]) == "perturbation-adapt"
        n = int(d["records"])
        start = records[n]  # the record right after the position: its round's start marker
        assert start["kind"] == "round" and start["phase"] == "start"
        assert start["session"] == "test-3"
        lines = path.read_bytes().split(b"\n")
        assert int(d["offset"]) == sum(len(x) + 1 for x in lines[:n])
        import hashlib

        assert str(d["digest"]) == hashlib.sha256(lines[n - 1] + b"\n").hexdigest()


def test_every_checkpoint_replace_fsyncs_the_folder(tmp_path, base, monkeypatch):
    synced = []
    real = session_mod.fsync_dir
    monkeypatch.setattr(session_mod, "fsync_dir", lambda d: (synced.append(d), real(d)))
    run(tmp_path / "P01.jsonl", base)
    assert synced == [tmp_path] * 11  # one per round start


def crash_in(tmp_path, base, n, name="P01.jsonl"):
    path = tmp_path / name
    path.parent.mkdir(parents=True, exist_ok=True)
    with pytest.raises(Crash):
        run(path, base, io=CrashingIO("step", n))
    return path


def test_resume_refuses_another_participants_checkpoint(tmp_path, base):
    path = crash_in(tmp_path, base, 30)
    with open(path, "ab") as fh:
        fh.write(b'{"schema": 1, "kind": "st')  # a partial line: not repaired when refused
    before = path.read_bytes()
    other = tmp_path / "other" / "P02.jsonl"
    other.parent.mkdir()
    run_session("P02", "procedural-q", SimulatedIO(make_partner("random")), other,
                cfg=small_cfg("procedural-q"), base=base)  # fmt: skip
    own = (tmp_path / "P01.jsonl.robot.npz").read_bytes()
    (tmp_path / "P01.jsonl.robot.npz").write_bytes(
        (other.parent / "P02.jsonl.robot.npz").read_bytes()
    )
    with pytest.raises(LogFileError) as err:
        run(path, base, resume=True)
    msg = str(err.value)
    assert "participant 'P01'" in msg and "participant 'P02' (procedural-q)" in msg
    assert str(path) in msg and "P01.jsonl.robot.npz" in msg and "\n" not in msg
    assert path.read_bytes() == before
    (tmp_path / "P01.jsonl.robot.npz").write_bytes(own)
    run(path, base, resume=True)  # its own checkpoint: fine
    check_complete_log(path, "perturbation-adapt")


def test_resume_refuses_a_checkpoint_of_an_earlier_log_of_the_same_id(tmp_path, base):
    earlier = crash_in(tmp_path / "earlier", base, 10)
    path = crash_in(tmp_path, base, 30)
    before = path.read_bytes()
    (tmp_path / "P01.jsonl.robot.npz").write_bytes(
        (earlier.parent / "P01.jsonl.robot.npz").read_bytes()
    )
    with pytest.raises(LogFileError, match=r"of another log, but its record \d+ has digest"):
        run(path, base, resume=True)
    assert path.read_bytes() == before


def test_resume_refuses_a_checkpoint_without_a_log_position(tmp_path, base):
    path = crash_in(tmp_path, base, 30)
    ckpt = tmp_path / "P01.jsonl.robot.npz"
    with np.load(ckpt) as d:
        legacy = {k: d[k] for k in ("Qs", "Qrs", "active", "index")}
    with open(ckpt, "wb") as fh:
        np.savez(fh, **legacy)
    before = path.read_bytes()
    with pytest.raises(LogFileError, match="does not say which log state it reflects"):
        run(path, base, resume=True)
    assert path.read_bytes() == before


def test_an_older_checkpoint_of_the_same_log_is_rolled_forward_exactly(tmp_path, base, checkpoints):
    """Two crashes; before the last resume the checkpoint is swapped for the one of the first
    crash. The robot is rebuilt by replaying the log: the same session as with its own
    checkpoint, with the same robot at every later round start, and no round run twice."""
    saved, label = checkpoints
    logs = {}
    for name, swap in (("own", False), ("old", True)):
        d = tmp_path / name
        d.mkdir()
        path = d / "P01.jsonl"
        ckpt = d / "P01.jsonl.robot.npz"
        label["now"] = f"{name}-crashes"
        with pytest.raises(Crash):
            run(path, base, io=CrashingIO("step", 15))  # in practice-2
        first = ckpt.read_bytes()
        with pytest.raises(Crash):
            run(path, base, io=CrashingIO("step", 35), resume=True)  # rounds later
        if swap:
            ckpt.write_bytes(first)
        before = path.read_bytes()
        label["now"] = name
        run(path, base, resume=True)
        assert path.read_bytes().startswith(before)
        logs[name] = check_complete_log(path, "perturbation-adapt")
    assert steps_of(logs["old"]) == steps_of(logs["own"])
    assert run_rewards(logs["old"]) == run_rewards(logs["own"])
    own_last = [r for r in logs["own"] if r["kind"] == "event"][-1]
    old_last = [r for r in logs["old"] if r["kind"] == "event"][-1]
    assert own_last["replayed_rounds"] == 0 and old_last["replayed_rounds"] > 0
    assert old_last["checkpoint_round"] < own_last["checkpoint_round"]
    for index, arrays in saved["own"].items():  # the rounds both resumed runs started
        assert same_robot(arrays, saved["old"][index]), f"robot differs at round {index}"
    # the roll-forward re-stamped the rounds it replayed, at their positions then
    assert set(saved["old"]) > set(saved["own"])


def enospc_at(monkeypatch, n: int):
    """The n-th checkpoint write fails with ENOSPC after writing some bytes (a full disk)."""
    import errno

    real = session_mod.np.savez
    count = {"n": 0}

    def savez(fh, **arrays):
        count["n"] += 1
        if count["n"] == n:
            fh.write(b"PK\x03\x04 partial")
            raise OSError(errno.ENOSPC, "No space left on device")
        return real(fh, **arrays)

    monkeypatch.setattr(session_mod.np, "savez", savez)


def test_disk_full_during_a_checkpoint(tmp_path, base, monkeypatch):
    ref = tmp_path / "ref" / "P01.jsonl"
    run(ref, base)
    path = tmp_path / "P01.jsonl"
    enospc_at(monkeypatch, 5)  # before train-2 round 1
    with pytest.raises(LogFileError) as err:
        run(path, base)
    msg = str(err.value)
    assert "No space left on device" in msg and "P01.jsonl.robot.npz" in msg
    assert "--resume" in msg and "\n" not in msg and "train-2 round 1" in msg
    assert not list(tmp_path.glob("*.part"))
    records = read_log(path)  # valid
    assert records[-1]["message"].startswith("session stopped: the robot checkpoint")
    with np.load(tmp_path / "P01.jsonl.robot.npz") as d:
        assert int(d["index"]) == 3  # the previous checkpoint is intact
    monkeypatch.undo()  # space is free again
    run(path, base, resume=True)
    records = check_complete_log(path, "perturbation-adapt")
    assert steps_of(records) == steps_of(read_log(ref))


def test_disk_full_on_the_first_checkpoint_then_resume(tmp_path, base, monkeypatch):
    path = tmp_path / "P01.jsonl"
    enospc_at(monkeypatch, 1)
    with pytest.raises(LogFileError, match="No space left on device"):
        run(path, base)
    assert not list(tmp_path.glob("*.part")) and not (tmp_path / "P01.jsonl.robot.npz").exists()
    monkeypatch.undo()
    run(path, base, resume=True)
    check_complete_log(path, "perturbation-adapt")


def test_a_leftover_part_file_is_replaced_not_followed(tmp_path, base):
    target = tmp_path / "planted"
    (tmp_path / "P01.jsonl.robot.npz.part").symlink_to(target)
    run(tmp_path / "P01.jsonl", base)
    assert not target.exists() and not (tmp_path / "P01.jsonl.robot.npz.part").exists()


class AbortingIO(CrashingIO):
    """Input that closes at a chosen point (a SessionAborted, as the console raises)."""

    def _tick(self, where: str) -> None:
        try:
            super()._tick(where)
        except Crash:
            raise session_mod.SessionAborted("input closed (test)", {"team_fluent": 4}) from None


@pytest.mark.parametrize("where, n", [("step", 40), ("ask", 2), ("round_started", 1)])
def test_an_aborted_session_is_logged_and_resumable(tmp_path, base, where, n):
    path = tmp_path / "P01.jsonl"
    with pytest.raises(session_mod.SessionAborted):
        run(path, base, io=AbortingIO(where, n))
    records = read_log(path)
    assert records[-1]["message"] == "session aborted"
    assert records[-1]["reason"] == "input closed (test)"
    qs = [r for r in records if r["kind"] == "questionnaire"]
    if where == "ask":  # the answer given is kept, the rest is null with the reason
        assert qs[-1]["answers"]["team_fluent"] == 4
        assert [k for k, v in qs[-1]["answers"].items() if v is None] == [
            k for k in LIKERT if k != "team_fluent"
        ]
        assert qs[-1]["missing_reason"] == "not answered: input closed (test)"
    run(path, base, resume=True)
    records = read_log(path)
    positions = Counter((r["session"], r["round"], r["step"]) for r in records if "step" in r)
    assert max(positions.values()) == 1
    starts = Counter((r["session"], r["round"]) for r in records if r.get("phase") == "start")
    assert max(starts.values()) == 1  # never a second start marker


def test_an_abort_in_the_post_questionnaire_is_logged_and_not_asked_again(tmp_path, base):
    path = tmp_path / "P01.jsonl"
    with pytest.raises(session_mod.SessionAborted):
        run(path, base, io=AbortingIO("ask", 7))  # the 7th questionnaire: the post-experiment one
    records = read_log(path)
    qs = [r for r in records if r["kind"] == "questionnaire"]
    assert len(qs) == 7 and qs[-1]["session"] == POST_SESSION
    assert set(qs[-1]["answers"].values()) == {None}  # what it had was not a post statement
    assert qs[-1]["missing_reason"] == "not answered: input closed (test)"
    assert records[-1]["message"] == "session aborted"
    run(path, base, resume=True)
    after = read_log(path)
    assert [r for r in after if r["kind"] == "questionnaire"] == qs  # asked once, never again
    assert after[-1]["message"] == "session resumed"


def test_simulated_post_answers_follow_the_rule():
    """Satisfied with test task k as its reward went; adapted well as the later tasks went;
    useful suggestions as the steps that carried out a robot suggestion went."""
    rng = np.random.default_rng(0)
    statements = post_statements(3)
    good = {"test-1": -40.0, "test-2": -50.0, "test-3": -60.0}
    bad = {"test-1": -400.0, "test-2": -500.0, "test-3": -600.0}
    helped = [(True, -5.0), (False, -40.0)] * 5
    hurt = [(True, -60.0), (False, -10.0)] * 5
    hi = session_mod._post_from(statements, good, helped, rng)
    lo = session_mod._post_from(statements, bad, hurt, rng)
    assert list(hi) == list(statements)
    assert all(hi[k] >= 4 for k in hi) and all(lo[k] <= 2 for k in lo)
    assert (
        session_mod._post_from(statements, good, [(False, -5.0)], rng)[
            "teammate_useful_suggestions"
        ]
        <= 3
    )  # no suggestion carried out: none was useful


def test_a_missing_reason_comes_from_the_io(tmp_path, base):
    class NotAsked(SimulatedIO):
        missing_reason = "not asked: no device"

        def ask(self, statements, context):
            return dict.fromkeys(statements)

    path = tmp_path / "P01.jsonl"
    run(path, base, io=NotAsked(make_partner("random")))
    qs = [r for r in read_log(path) if r["kind"] == "questionnaire"]
    assert len(qs) == 7 and qs[-1]["session"] == POST_SESSION  # 6 between rounds, 1 at the end
    assert all(set(q["answers"].values()) == {None} for q in qs)
    assert all(q["missing_reason"] == "not asked: no device" for q in qs)


def test_cli_refuses_bad_ids_and_linked_logs(tmp_path, capsys):
    for pid in ("../../x", str(tmp_path / "abs")):
        rc = main(session_argv(tmp_path / "logs", "--partner", "random", participant=pid))
        err = capsys.readouterr().err
        assert rc == 2 and len(err.strip().splitlines()) == 1
        assert repr(pid) in err and "1 to 64 ASCII letters" in err
    assert not (tmp_path / "logs").exists() and not (tmp_path / "abs.jsonl").exists()


def test_cli_repair_sets_an_unfinished_header_aside(tmp_path, capsys):
    path = tmp_path / "P1.jsonl"
    path.write_bytes(b'{"schema": 1, "ki')
    # starting anew and resuming both give the same advice: the --repair command
    assert main(session_argv(tmp_path, "--partner", "random")) == 2
    start_err = capsys.readouterr().err
    assert main(session_argv(tmp_path, "--partner", "random", "--resume")) == 2
    resume_err = capsys.readouterr().err
    for err in (start_err, resume_err):
        assert len(err.strip().splitlines()) == 1
        assert f"--participant P1 --log-dir {str(tmp_path)!r} --repair" in err
    assert start_err.split("error: ")[1] == resume_err.split("error: ")[1]
    rc = main(["session", "--participant", "P1", "--log-dir", str(tmp_path), "--repair"])
    out = capsys.readouterr().out
    assert rc == 0 and "byte for byte" in out
    (moved,) = tmp_path.glob("P1.jsonl.unusable-*")
    assert moved.read_bytes() == b'{"schema": 1, "ki' and str(moved) in out
    assert not path.exists()
    # a log with a complete header is not repaired
    path.write_bytes(moved.read_bytes() + b"\n")
    assert main(["session", "--participant", "P1", "--log-dir", str(tmp_path), "--repair"]) == 2
    assert "nothing to repair" in capsys.readouterr().err


SMALL_EPISODES = "3000,2000,50"


@pytest.mark.slow
@pytest.mark.skipif(not hasattr(signal, "SIGKILL"), reason="needs SIGKILL")
def test_sigkill_then_resume_with_a_foreign_checkpoint_is_refused(tmp_path, base, capsys):
    """After a real kill, another participant's checkpoint (or one of an earlier log of the same
    id) beside the log: --resume refuses, naming both, and changes no byte of the log."""
    other = tmp_path / "other" / "P2.jsonl"
    run_session("P2", "perturbation-q", SimulatedIO(make_partner("random")), other,
                cfg=small_cfg("perturbation-q"), base=base)  # fmt: skip
    earlier = tmp_path / "earlier" / "P1.jsonl"
    kill_session_at(earlier, 12, SMALL_EPISODES)
    path = tmp_path / "P1.jsonl"
    ckpt = tmp_path / "P1.jsonl.robot.npz"
    before = kill_session_at(path, 40, SMALL_EPISODES)
    own = ckpt.read_bytes()
    for foreign, match in (
        (other.parent / "P2.jsonl.robot.npz", "it is the robot of participant 'P2'"),
        (earlier.parent / "P1.jsonl.robot.npz", "of another log"),
    ):
        ckpt.write_bytes(foreign.read_bytes())
        rc = main(session_argv(tmp_path, "--partner", "random", "--resume"))
        err = capsys.readouterr().err
        assert rc == 2 and match in err and len(err.strip().splitlines()) == 1
        assert str(path) in err and str(ckpt) in err
        assert path.read_bytes() == before  # not even the partial last line was repaired
    ckpt.write_bytes(own)
    run_session("P1", "perturbation-adapt", SimulatedIO(make_partner("random"), seed=0), path,
                cfg=small_cfg(), base=base, resume=True)  # fmt: skip
    check_after_kill(path, before)


@pytest.mark.slow
@pytest.mark.skipif(not hasattr(signal, "SIGKILL"), reason="needs SIGKILL")
def test_sigkill_twice_then_resume_with_an_older_checkpoint_rolls_it_forward(tmp_path, base):
    """Killed, resumed, killed again; then the checkpoint of the first kill is put back (a
    stale one). The resume replays the log from it: the same session as with its own."""
    a = tmp_path / "a" / "P1.jsonl"
    kill_session_at(a, 20, SMALL_EPISODES)
    stale = (a.parent / "P1.jsonl.robot.npz").read_bytes()

    def later_round(rec):
        return rec["kind"] == "round" and rec["session"] in ("train-3", "test-1")

    kill_session_at(a, 21, SMALL_EPISODES, want=later_round, resume=True)
    b = tmp_path / "b" / "P1.jsonl"
    shutil.copytree(a.parent, b.parent)
    (b.parent / "P1.jsonl.robot.npz").write_bytes(stale)
    before = a.read_bytes()
    for path in (a, b):
        run_session("P1", "perturbation-adapt", SimulatedIO(make_partner("random"), seed=0),
                    path, cfg=small_cfg(), base=base, resume=True)  # fmt: skip
        assert path.read_bytes().startswith(before[: before.rfind(b"\n") + 1])
    ra, rb = (check_complete_log(p, "perturbation-adapt") for p in (a, b))
    assert steps_of(rb) == steps_of(ra)
    assert run_rewards(rb) == run_rewards(ra)
    last_a, last_b = ([r for r in x if r["kind"] == "event"][-1] for x in (ra, rb))
    assert last_a["replayed_rounds"] == 0 < last_b["replayed_rounds"]
