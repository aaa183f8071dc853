"""Study analysis: participant summaries, the paper's tests against scipy, text and Fig. 13."""

from __future__ import annotations

import json
from itertools import combinations

import pytest
from scipy.stats import fisher_exact, mannwhitneyu

from perturb_robot.errors import InvalidParameterError, LogFileError
from perturb_robot.experiments.analysis import (
    CONDITIONS,
    analyze,
    format_analysis,
    participant_summary,
    plot_analysis,
)
from perturb_robot.team.log import SessionLog, read_log

TASKS = {"test-1": [0, 0], "test-2": [2, 9], "test-3": [9, 2]}
SATISFIED, USEFUL = "satisfied with team", "useful suggestions"

ROBOT_SUGGEST = {"sender": "robot", "type": "suggest", "text": "you take 1, I take 2"}
HUMAN_SUGGEST = {"sender": "human", "type": "suggest", "text": "you take 3, I take 4"}
MESSAGES = {
    "r-acc": [ROBOT_SUGGEST, {"sender": "human", "type": "accept", "text": "ok"}],
    "r-rej": [
        ROBOT_SUGGEST,
        {"sender": "human", "type": "reject", "text": "no, I take 0"},
        {"sender": "robot", "type": "update", "text": "then I take 3"},
    ],
    "r-none": [ROBOT_SUGGEST],  # the human did not answer in time
    "r-ret": [ROBOT_SUGGEST],  # Fig. 9 line 4: the suggestion carried out, nobody asked
    "h-acc": [HUMAN_SUGGEST, {"sender": "robot", "type": "accept", "text": "OK, I accept."}],
    "h-rej": [HUMAN_SUGGEST, {"sender": "robot", "type": "reject", "text": "I take 1"}],
    "update": [{"sender": "robot", "type": "update", "text": "I take fire 2"}],
}


def step_fields(session: str, rnd: int, i: int, kind: str, reward: float = -10.0) -> dict:
    """A valid step record whose messages are ``MESSAGES[kind]``."""
    timed_out = kind == "r-none"
    return {
        "session": session,
        "round": rnd,
        "step": i,
        "state": [1, 2, 3, 0, 1],
        "initiator": "human" if kind.startswith("h-") else "robot",
        "messages": MESSAGES[kind],
        "joint_action": [1, 2],
        "next_state": [1, 1, 2, 0, 1],
        "reward": reward,
        "seconds": 2.0,
        "thresholds": {"eps_sugg": 2.0, "eps_acc": 5.0},
        "q_values": {"gap": 1.5},
        "timed_out": timed_out,
        "decided_by": "robot-timeout" if timed_out else "partner",
    }


def write_participant(
    path,
    pid: str,
    condition: str,
    rewards: dict,
    *,
    steps: dict | None = None,
    likert: list[dict] | None = None,
    tasks: dict | None = None,
    train_steps: tuple = ("r-acc", "r-acc", "h-rej"),
):
    """A synthetic participant: a practice/train round, then each test session in ``rewards``.

    ``rewards[session]`` is the team reward of its end marker, or None for a session with no end
    marker (interrupted). ``steps[session]`` lists the kinds of its steps (see ``MESSAGES``).
    """
    steps = steps or {}
    tasks = tasks or TASKS
    with SessionLog.create(path, participant=pid, condition=condition, config={"seed": 1}) as log:
        log.round_marker("train-1", 1, "start", [0, 0])
        for i, kind in enumerate(train_steps):
            log.step(**step_fields("train-1", 1, i, kind))
        log.round_marker("train-1", 1, "end", [0, 0], team_reward=-30.0)
        for q, answers in enumerate(likert or []):
            log.questionnaire("train-1", q, answers)
        for session, reward in rewards.items():
            log.round_marker(session, 1, "start", tasks[session])
            kinds = steps.get(session, ("update",))
            for i, kind in enumerate(kinds):  # the steps sum to the end marker's reward
                each = -10.0 if reward is None else reward / len(kinds)
                log.step(**step_fields(session, 1, i, kind, each))
            if reward is not None:
                log.round_marker(session, 1, "end", tasks[session], team_reward=reward)
        log.event("session over")
    return path


# --- participant_summary --------------------------------------------------------------------


def test_summary_counts_rewards_and_likert(tmp_path):
    path = write_participant(
        tmp_path / "p01.jsonl",
        "p01",
        "perturbation-adapt",
        {"test-1": -120.0, "test-2": -250.5, "test-3": -300},
        steps={
            "test-1": ("r-acc", "r-acc", "r-rej", "h-acc", "update"),
            "test-2": ("r-none", "r-acc", "h-rej", "h-rej"),
            "test-3": ("r-rej", "r-none", "r-ret"),
        },
        likert=[{SATISFIED: 4, USEFUL: 2}, {SATISFIED: 5}, {SATISFIED: 3, USEFUL: 5}],
    )
    s = participant_summary(read_log(path))
    assert s["participant"] == "p01" and s["condition"] == "perturbation-adapt"
    assert list(s["tests"]) == ["test-1", "test-2", "test-3"]
    assert [s["tests"][k]["task"] for k in s["tests"]] == [[0, 0], [2, 9], [9, 2]]
    assert [s["tests"][k]["team_reward"] for k in s["tests"]] == [-120.0, -250.5, -300.0]
    assert s["complete"] and all(t["complete"] for t in s["tests"].values())
    # the training round's suggestions are not part of the test measure
    assert s["robot_suggestions"] == {"accepted": 3, "rejected": 2, "unanswered": 2, "returned": 1}
    assert s["suggestions_unanswered"] == 2
    assert s["human_suggestions"] == {"accepted": 1, "rejected": 2, "unanswered": 0, "returned": 0}
    assert s["timeouts"] == 2
    t1 = s["tests"]["test-1"]
    assert t1["robot_suggestions"] == {"accepted": 2, "rejected": 1, "unanswered": 0, "returned": 0}
    assert t1["steps"] == 5 and t1["timeouts"] == 0
    assert s["tests"]["test-3"]["robot_suggestions"]["unanswered"] == 1
    assert s["tests"]["test-3"]["robot_suggestions"]["returned"] == 1
    assert s["likert"] == {SATISFIED: 4.0, USEFUL: 3.5}
    assert s["questionnaires"] == 3


def test_summary_incomplete_test_session(tmp_path):
    path = write_participant(
        tmp_path / "p02.jsonl", "p02", "procedural-q", {"test-1": -100.0, "test-2": None}
    )
    s = participant_summary(read_log(path))
    assert s["tests"]["test-1"] == {**s["tests"]["test-1"], "complete": True, "team_reward": -100.0}
    assert s["tests"]["test-2"]["complete"] is False
    assert s["tests"]["test-2"]["team_reward"] is None
    assert s["tests"]["test-2"]["task"] == [2, 9]
    assert s["complete"] is False


def test_summary_counts_a_restarted_round_once_and_refuses_end_without_reward(tmp_path):
    path = write_participant(tmp_path / "p03.jsonl", "p03", "perturbation-q", {"test-1": None},
                             steps={"test-1": ("r-acc", "h-acc")})  # fmt: skip
    with SessionLog.open_for_resume(path) as log:  # the round is run again from its start
        log.round_marker("test-1", 1, "start", [0, 0])
        log.step(**step_fields("test-1", 1, 0, "r-rej", -55.0))
        log.round_marker("test-1", 1, "end", [0, 0], team_reward=-55.0)
        log.round_marker("test-2", 1, "start", [2, 9])
        log.round_marker("test-2", 1, "end", [2, 9])
    records = read_log(path)
    with pytest.raises(LogFileError, match=r"line \d+: the 'end' marker of test-2 round 1"):
        participant_summary(records)
    s = participant_summary(records[:-2])
    assert s["tests"]["test-1"]["team_reward"] == -55.0
    assert s["robot_suggestions"] == {"accepted": 0, "rejected": 1, "unanswered": 0, "returned": 0}
    assert s["human_suggestions"]["accepted"] == 0  # step 1 of the first attempt is dropped
    assert s["tests"]["test-1"]["steps"] == 1


def test_summary_validates_records():
    with pytest.raises(InvalidParameterError, match="records"):
        participant_summary([])
    with pytest.raises(LogFileError, match="line 1"):
        participant_summary([{"kind": "header"}])


# --- analyze --------------------------------------------------------------------------------

REWARDS = {  # condition -> per participant (test-1, test-2, test-3)
    "perturbation-adapt": [(-100, -200, -300), (-110, -190, -310), (-95, -230, -280),
                           (-105, -205, -295)],
    "perturbation-q": [(-150, -210, -350), (-160, -200, -340), (-140, -215, -360),
                       (-155, -195, -345)],
    "procedural-q": [(-120, -400, -320), (-100, -380, -330), (-130, -420, -300),
                     (-125, -390, -335)],
}  # fmt: skip
STEPS = {  # condition -> test-1 step kinds of every participant
    "perturbation-adapt": ("r-acc", "r-acc", "r-acc", "r-rej", "r-none"),
    "perturbation-q": ("r-acc", "r-rej", "r-rej", "r-rej", "h-acc"),
    "procedural-q": ("r-acc", "r-acc", "r-rej", "update"),
}
LIKERT = {"perturbation-adapt": 5, "perturbation-q": 3, "procedural-q": 2}


@pytest.fixture
def study(tmp_path):
    paths = []
    for c, rows in REWARDS.items():
        for j, row in enumerate(rows):
            pid = f"{c}-{j}"
            answers = [{SATISFIED: LIKERT[c] - (j % 2)}, {SATISFIED: LIKERT[c], USEFUL: 1 + j}]
            paths.append(write_participant(
                tmp_path / f"{pid}.jsonl", pid, c, dict(zip(TASKS, row, strict=True)),
                steps={"test-1": STEPS[c], "test-2": ("r-acc",)}, likert=answers,
            ))  # fmt: skip
    return paths


def test_analyze_matches_scipy(study):
    result = analyze(study[::-1])  # file order does not matter
    json.dumps(result, allow_nan=False)  # JSON-ready
    assert result["participants"] == 12
    assert list(result["conditions"]) == list(CONDITIONS)
    assert result["test_sessions"] == [{"session": k, "task": v} for k, v in TASKS.items()]
    for c, rows in REWARDS.items():
        block = result["conditions"][c]
        assert block["n"] == 4 and block["incomplete"] == 0
        for i, (session, task) in enumerate(TASKS.items()):
            t = block["tests"][session]
            assert t["task"] == task and t["n"] == 4
            assert sorted(t["rewards"]) == sorted(float(r[i]) for r in rows)
            assert t["mean"] == pytest.approx(sum(r[i] for r in rows) / 4)
    pairs = list(combinations(CONDITIONS, 2))
    assert len(result["reward_tests"]) == 3 * len(pairs)
    for t in result["reward_tests"]:
        i = list(TASKS).index(t["session"])
        a = [r[i] for r in REWARDS[t["a"]]]
        b = [r[i] for r in REWARDS[t["b"]]]
        expected = mannwhitneyu(a, b, alternative="two-sided")
        assert (t["U"], t["p"]) == (float(expected.statistic), float(expected.pvalue))
        assert (t["n_a"], t["n_b"], t["test"]) == (4, 4, "Mann-Whitney U, two-sided")
        assert t["task"] == TASKS[t["session"]]


def test_analyze_suggestions_fisher(study):
    result = analyze(study)
    counts = {}
    for c, kinds in STEPS.items():
        acc = 4 * (kinds.count("r-acc") + 1)  # + test-2's one accepted suggestion
        rej = 4 * kinds.count("r-rej")
        counts[c] = (acc, rej)
        s = result["conditions"][c]["suggestions"]
        assert (s["accepted"], s["rejected"]) == (acc, rej)
        assert s["unanswered"] == 4 * kinds.count("r-none")
        assert s["acceptance_rate"] == pytest.approx(acc / (acc + rej))
        assert s["by_session"]["test-1"]["accepted"] == 4 * kinds.count("r-acc")
    pooled = [t for t in result["suggestion_tests"] if t["session"] == "all"]
    assert [(t["a"], t["b"]) for t in pooled] == list(combinations(CONDITIONS, 2))
    for t in pooled:
        table = [list(counts[t["a"]]), list(counts[t["b"]])]
        expected = fisher_exact(table, alternative="two-sided")
        assert t["table"] == table
        assert (t["odds_ratio"], t["p"]) == (float(expected.statistic), float(expected.pvalue))
        assert t["test"] == "Fisher's exact, two-tailed"
    per_session = [t for t in result["suggestion_tests"] if t["session"] == "test-1"]
    assert len(per_session) == 3
    t = per_session[0]
    assert t["table"] == [[12, 4], [4, 12]]
    assert t["p"] == float(fisher_exact(t["table"]).pvalue)
    # test-3 had no suggestions at all: undefined, not a crash
    t3 = [t for t in result["suggestion_tests"] if t["session"] == "test-3"]
    assert all(t["p"] is None and "undefined" in t["note"] for t in t3)


def test_analyze_likert_tests(study):
    result = analyze(study)
    means = {}  # condition -> per-participant mean of SATISFIED
    for c in CONDITIONS:
        means[c] = [(LIKERT[c] - (j % 2) + LIKERT[c]) / 2 for j in range(4)]
        assert result["conditions"][c]["likert"][SATISFIED] == pytest.approx(sum(means[c]) / 4)
        assert result["conditions"][c]["likert"][USEFUL] == pytest.approx(2.5)
    tests = [t for t in result["likert_tests"] if t["statement"] == SATISFIED]
    assert len(tests) == 3 and len(result["likert_tests"]) == 6
    for t in tests:
        expected = mannwhitneyu(means[t["a"]], means[t["b"]], alternative="two-sided")
        assert (t["U"], t["p"]) == (float(expected.statistic), float(expected.pvalue))


def test_analyze_incomplete_participant(study, tmp_path):
    extra = write_participant(tmp_path / "late.jsonl", "late", "perturbation-q",
                              {"test-1": -170.0, "test-2": None})  # fmt: skip
    gone = write_participant(tmp_path / "gone.jsonl", "gone", "procedural-q", {})
    result = analyze([*study, extra, gone])
    q = result["conditions"]["perturbation-q"]
    assert (q["n"], q["incomplete"], q["incomplete_participants"]) == (5, 1, ["late"])
    assert q["tests"]["test-1"]["n"] == 5 and -170.0 in q["tests"]["test-1"]["rewards"]
    assert q["tests"]["test-2"]["n"] == 4 and q["tests"]["test-3"]["n"] == 4
    p = result["conditions"]["procedural-q"]
    assert (p["n"], p["incomplete"], p["tests"]["test-1"]["n"]) == (5, 1, 4)
    key = ("test-1", "perturbation-adapt", "perturbation-q")
    t = next(t for t in result["reward_tests"] if (t["session"], t["a"], t["b"]) == key)
    assert t["n_b"] == 5
    b = [r[0] for r in REWARDS["perturbation-q"]] + [-170.0]
    expected = mannwhitneyu([r[0] for r in REWARDS["perturbation-adapt"]], b)
    assert t["p"] == float(expected.pvalue)


def test_analyze_group_without_rewards(tmp_path):
    paths = [
        write_participant(tmp_path / "a.jsonl", "a", "perturbation-adapt", {"test-1": -90.0}),
        write_participant(tmp_path / "b.jsonl", "b", "procedural-q", {"test-1": None}),
    ]
    result = analyze(paths)
    json.dumps(result, allow_nan=False)
    assert list(result["conditions"]) == ["perturbation-adapt", "procedural-q"]
    (t,) = result["reward_tests"]
    assert t["p"] is None and t["U"] is None and "n_b=0" in t["note"]
    blk = result["conditions"]["procedural-q"]["tests"]["test-1"]
    assert (blk["n"], blk["mean"], blk["std"], blk["rewards"]) == (0, None, None, [])
    assert result["conditions"]["perturbation-adapt"]["tests"]["test-1"]["std"] is None
    assert all(t["p"] is None for t in result["suggestion_tests"])  # all-zero tables
    text = format_analysis(result)
    assert "n/a" in text and "undefined" in text


def test_analyze_accepts_read_logs_output_and_record_lists(study):
    from perturb_robot.team.log import read_logs

    by_paths = analyze(study)
    assert analyze(read_logs(study)) == by_paths
    assert analyze([read_log(p) for p in study]) == by_paths


def test_analyze_bad_input(tmp_path, study):
    with pytest.raises(InvalidParameterError, match="no participant logs"):
        analyze([])
    with pytest.raises(InvalidParameterError, match="expected all log file paths"):
        analyze([study[0], 3])
    with pytest.raises(LogFileError, match="no such log file"):
        analyze([tmp_path / "missing.jsonl"])
    other = write_participant(tmp_path / "x.jsonl", "x", "perturbation-q", {"test-1": -1.0},
                              tasks={"test-1": [1, 1]})  # fmt: skip
    with pytest.raises(LogFileError, match=r"test-1 is task \[1, 1\] for participant 'x'"):
        analyze([*study, other])


def test_malformed_log_line_names_the_line(study):
    path = study[0]
    lines = path.read_text().splitlines(keepends=True)
    lines[2] = '{"kind": "step", "oops"\n'
    path.write_text("".join(lines))
    with pytest.raises(LogFileError, match=r"line 3: not a valid JSON record"):
        analyze(study)


# --- output ---------------------------------------------------------------------------------


def test_format_analysis(study):
    text = format_analysis(analyze(study))
    for label in ("[0,0]", "[2,9]", "[9,2]", *CONDITIONS, "Mann-Whitney U", "Fisher's exact"):
        assert label in text
    assert " ± " in text and "U=" in text and "p=" in text


def test_plot_analysis_writes_png(study, tmp_path):
    out = plot_analysis(analyze(study), tmp_path / "figs" / "fig13.png")
    assert out == tmp_path / "figs" / "fig13.png"
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_plot_analysis_refuses_empty_result(tmp_path):
    path = write_participant(tmp_path / "a.jsonl", "a", "perturbation-adapt", {})
    with pytest.raises(InvalidParameterError, match="nothing to plot"):
        plot_analysis(analyze([path]), tmp_path / "x.png")


# --- data integrity (issue 8) ---------------------------------------------------------------


def test_missing_answers_are_counted_not_averaged(tmp_path):
    reason = "not asked: hardware session has no questionnaire device"
    path = tmp_path / "h1.jsonl"
    write_participant(path, "h1", "procedural-q", {"test-1": -50.0})
    with SessionLog.open_for_resume(path) as log:
        log.questionnaire("train-1", 1, {SATISFIED: None, USEFUL: None}, missing_reason=reason)
        log.questionnaire("train-1", 2, {SATISFIED: 2, USEFUL: None}, missing_reason="not answered")
    s = participant_summary(read_log(path))
    assert s["likert"] == {SATISFIED: 2.0}  # only the answer given
    assert s["likert_missing"] == {SATISFIED: 1, USEFUL: 2} and s["likert_answers"] == 1
    assert s["missing_reasons"] == {reason: 2, "not answered": 1}
    result = analyze([path])
    block = result["conditions"]["procedural-q"]
    assert block["likert"] == {SATISFIED: 2.0}
    assert block["likert_missing"] == {SATISFIED: 1, USEFUL: 2}
    text = format_analysis(result)
    assert f"3 of 4 Likert answers missing (not answered: 1; {reason}: 2)" in text


def test_an_aborted_session_is_not_complete_unless_resumed(tmp_path):
    path = write_participant(tmp_path / "a1.jsonl", "a1", "perturbation-q",
                             {"test-1": -40.0, "test-2": -60.0, "test-3": -70.0})  # fmt: skip
    with SessionLog.open_for_resume(path) as log:
        log.event("session aborted", reason="input closed")
    s = participant_summary(read_log(path))
    assert s["aborted"] and not s["complete"]
    result = analyze([path])
    q = result["conditions"]["perturbation-q"]
    assert q["incomplete_participants"] == ["a1"] and q["aborted_participants"] == ["a1"]
    assert "aborted (not complete): a1" in format_analysis(result)
    with SessionLog.open_for_resume(path) as log:
        log.event("session resumed", last_position=None)
    assert participant_summary(read_log(path))["complete"]


def test_a_test_session_where_every_step_timed_out_is_not_complete(tmp_path):
    steps = {"test-1": ("r-none", "r-none"), "test-2": ("r-none", "r-acc")}
    path = write_participant(tmp_path / "t1.jsonl", "t1", "perturbation-adapt",
                             {"test-1": -90.0, "test-2": -80.0}, steps=steps)  # fmt: skip
    s = participant_summary(read_log(path))
    assert s["tests"]["test-1"]["timed_out_throughout"] and not s["tests"]["test-1"]["complete"]
    assert s["tests"]["test-2"]["complete"] and not s["complete"]
    block = analyze([path])["conditions"]["perturbation-adapt"]
    assert block["tests"]["test-1"]["n"] == 0 and block["tests"]["test-2"]["rewards"] == [-80.0]


def test_an_unknown_condition_is_refused(tmp_path, study):
    odd = write_participant(tmp_path / "x9.jsonl", "x9", "telepathy", {"test-1": -1.0})
    with pytest.raises(LogFileError) as err:
        analyze([*study, odd])
    msg = str(err.value)
    assert str(odd) in msg and "'telepathy'" in msg and ", ".join(CONDITIONS) in msg
    with pytest.raises(LogFileError, match="condition 'telepathy' is not a study condition"):
        participant_summary(read_log(odd))


def test_an_end_marker_that_disagrees_with_its_steps_is_refused(tmp_path):
    path = tmp_path / "m1.jsonl"
    with SessionLog.create(path, participant="m1", condition="procedural-q") as log:
        log.round_marker("test-1", 1, "start", [0, 0])
        log.step(**step_fields("test-1", 1, 0, "r-acc", -10.0))
        log.step(**step_fields("test-1", 1, 1, "r-acc", -10.0))
        log.round_marker("test-1", 1, "end", [0, 0], team_reward=-30.0)
    with pytest.raises(LogFileError, match=r"says team_reward -30 but its 2 steps sum to -20"):
        analyze([path])


def test_deeply_nested_json_in_a_log_is_one_line(tmp_path, study):
    with open(study[0], "ab") as fh:
        fh.write(b"[" * 100_000 + b"\n")
    with pytest.raises(LogFileError, match="JSON nested too deeply") as err:
        analyze(study)
    assert "\n" not in str(err.value)


# --- the post-experiment questionnaire (§8) --------------------------------------------------

ADAPTED = "team_adapted"
POST_ANSWERS = {  # the team adapted well to different scenarios (1..5), per participant
    "perturbation-adapt": [5, 5, 4, 4, 5],
    "procedural-q": [2, 3, 2, 1, 3],
}


def _post_study(tmp_path) -> list:
    paths = []
    for c, answers in POST_ANSWERS.items():
        for j, a in enumerate(answers):
            pid = f"{c}-{j}"
            path = write_participant(tmp_path / f"{pid}.jsonl", pid, c, {"test-1": -100.0},
                                     likert=[{SATISFIED: 3}])  # fmt: skip
            with SessionLog.open_for_resume(path) as log:
                log.questionnaire("post-experiment", 0, {"satisfied_test_1": 6 - a, ADAPTED: a})
            paths.append(path)
    return paths


def test_analyze_tests_the_post_experiment_block_between_conditions(tmp_path):
    result = analyze(_post_study(tmp_path))
    adapt, proc = (result["conditions"][c] for c in POST_ANSWERS)
    assert adapt["likert"] == proc["likert"] == {SATISFIED: 3.0}  # between rounds: apart
    assert [t["statement"] for t in result["likert_tests"]] == [SATISFIED]
    assert adapt["post_experiment"][ADAPTED] == {"mean": 4.6, "std": pytest.approx(0.5477, 1e-3),
                                                 "n": 5}  # fmt: skip
    tests = result["post_experiment_tests"]
    assert [t["statement"] for t in tests] == ["satisfied_test_1", ADAPTED]  # as asked
    t = tests[1]
    assert (t["a"], t["b"], t["n_a"], t["n_b"]) == ("perturbation-adapt", "procedural-q", 5, 5)
    # every AdaPT answer is above every procedural one: U = 5 * 5 pairs
    assert t["U"] == 25.0 and t["test"] == "Mann-Whitney U, two-sided"
    expected = mannwhitneyu(POST_ANSWERS["perturbation-adapt"], POST_ANSWERS["procedural-q"],
                            alternative="two-sided")  # fmt: skip
    assert t["p"] == float(expected.pvalue) < 0.05
    assert tests[0]["U"] == 0.0  # the mirrored answers: no pair above
    text = format_analysis(result)
    assert "Post-experiment questionnaire" in text
    assert "'The team adapted well to different scenarios.'  perturbation-adapt: 4.60" in text
    assert "I was satisfied with the team's performance during test task 1." in text


def test_a_post_block_not_asked_is_counted_missing_never_averaged(tmp_path):
    reason = "not asked: hardware session has no questionnaire device"
    path = write_participant(tmp_path / "h1.jsonl", "h1", "procedural-q", {"test-1": -50.0})
    with SessionLog.open_for_resume(path) as log:
        log.questionnaire("post-experiment", 0, {"satisfied_test_1": None, ADAPTED: None},
                          missing_reason=reason)  # fmt: skip
    s = participant_summary(read_log(path))
    assert s["post_experiment"] == {} and s["likert_missing"] == {"satisfied_test_1": 1, ADAPTED: 1}
    result = analyze([path])
    assert result["post_experiment_tests"] == []
    assert f"2 of 2 Likert answers missing ({reason}: 2)" in format_analysis(result)
