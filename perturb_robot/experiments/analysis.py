"""Analysis of the human-subject study (§7.2–7.3, §8): participant logs in, Fig. 13 and tests out.

Every participant's JSONL log (:mod:`perturb_robot.team.log`) is summarized by
:func:`participant_summary`: the team reward of each test session (``"test-1"``, ...), the mean
Likert answer per statement (over the answers given: a missing one, ``null`` in the log, is
counted as missing, never averaged), and how the robot's and the human's suggestions were
answered in the test sessions. A session that was aborted (and not resumed), or a test session
where every step timed out (nobody answered), is not complete; an unknown condition is refused.

:func:`analyze` groups the summaries by condition and runs the paper's tests: two-sided
Mann–Whitney U on test rewards, on the Likert answers between rounds and on the post-experiment
questionnaire about the test tasks (§8: "we used the two-sided Mann-Whitney U test to compare
Likert-scale answers from the post-experiment questionnaire"), two-tailed Fisher's exact test on
accepted vs rejected robot suggestions. :func:`format_analysis` prints it; :func:`plot_analysis`
draws Fig. 13. ``scipy`` (a dev dependency) is imported only when the tests run.
"""

from __future__ import annotations

import math
import os
import re
import statistics
from collections.abc import Iterable, Mapping, Sequence
from itertools import combinations
from pathlib import Path
from typing import Any

from perturb_robot.errors import InvalidParameterError, LogFileError
from perturb_robot.team.log import ABORTED, RESUMED, header_of, read_logs, validate_record
from perturb_robot.team.records import (
    POST_SESSION,
    MessageRecord,
    Record,
    RoundRecord,
    StepRecord,
)
from perturb_robot.team.session import post_statements

__all__ = [
    "CONDITIONS",
    "FISHER_TEST",
    "MWU_TEST",
    "analyze",
    "format_analysis",
    "participant_summary",
    "plot_analysis",
    "task_label",
]

#: The study conditions in canonical order (as in ``perturb_robot.team.colearning``).
from perturb_robot.vocabulary import CONDITIONS

LABELS = {
    "perturbation-adapt": "perturbation AdaPT",
    "perturbation-q": "perturbation Q-learning",
    "procedural-q": "procedural Q-learning",
}
COLORS = {"perturbation-adapt": "#1b9e77", "perturbation-q": "#7570b3", "procedural-q": "#666666"}
MWU_TEST = "Mann-Whitney U, two-sided"
FISHER_TEST = "Fisher's exact, two-tailed"
TEST_PREFIX = "test-"
ALL_TESTS = "all"

#: One participant's log: the typed records of :mod:`perturb_robot.team.records`.
Records = Sequence[Record]


# --- one participant ------------------------------------------------------------------------


def _is_test(session: str) -> bool:
    return session.startswith(TEST_PREFIX)


def _session_key(session: str) -> tuple[int, int | str]:
    """Order "test-2" before "test-10"; names without a number after them, alphabetically."""
    m = re.fullmatch(r"test-(\d+)", session)
    return (0, int(m.group(1))) if m else (1, session)


def _checked(records: Records) -> list[Record]:
    """Validate ``records`` as one participant's log (header first), naming the bad line."""
    if isinstance(records, (str, os.PathLike)) or not isinstance(records, Sequence):
        raise InvalidParameterError(
            f"records={records!r}: expected a list of log records (use read_log on a path)"
        )
    if not records:
        raise InvalidParameterError("records=[]: expected a header record and what followed it")
    checked = [validate_record(rec, line) for line, rec in enumerate(records, 1)]
    for line, rec in enumerate(checked, 1):
        if (line == 1) != (rec["kind"] == "header"):
            where = "the first record must be" if line == 1 else "only line 1 may be"
            raise LogFileError(f"line {line}: {where} the 'header', got kind {rec['kind']!r}")
    header = header_of(checked)
    if header["condition"] not in CONDITIONS:
        raise LogFileError(
            f"participant {header['participant']!r}: condition {header['condition']!r} is not a "
            f"study condition: expected one of {', '.join(CONDITIONS)}"
        )
    return checked


def _counts() -> dict[str, int]:
    return {"accepted": 0, "rejected": 0, "unanswered": 0, "returned": 0}


def _classify(messages: Sequence[MessageRecord], timed_out: bool) -> tuple[str, str] | None:
    """``(who suggested, outcome)`` of a step whose messages open with a suggestion, else None.

    The outcome is "accepted"/"rejected" when the other teammate's next message accepts or
    rejects; without an answer it is "unanswered" when the step timed out, and "returned" when
    the suggestion was carried out as the joint action (Fig. 9 line 4 as printed, ``line4``
    returned: nobody was asked).
    """
    if not messages or messages[0]["type"] != "suggest":
        return None
    sender = messages[0]["sender"]
    if len(messages) > 1:
        answer = messages[1]["type"]
        if answer in ("accept", "reject"):
            return sender, "accepted" if answer == "accept" else "rejected"
    return sender, "unanswered" if timed_out else "returned"


def participant_summary(records: Records) -> dict:
    """Summarize one participant's log: test rewards, mean Likert answers, suggestion counts.

    A test session's ``team_reward`` is the sum of its rounds' "end" markers (one round in the
    study); a session with a round that started but has no "end" after its last "start" is
    ``complete: False`` with ``team_reward: None``. Suggestion and timeout counts cover the test
    sessions only (the paper's measure). A round started again (a resumed session) counts from
    its last "start": earlier steps of that round are dropped; a test round's "end" must agree
    with its steps (``team_reward`` their sum, ``steps`` their number). Likert means are over
    every answer given in the log; ``likert_missing`` counts the null ones per statement and
    ``missing_reasons`` says why. ``aborted``: the log's last "session aborted" event was not
    followed by a resume; such a participant is not complete. A test session whose every step
    timed out is ``timed_out_throughout`` and not complete.
    """
    recs = _checked(records)
    header = header_of(recs)
    pid = header["participant"]
    # session -> round -> [task, its "end" marker or None]
    rounds: dict[str, dict[int, list[Any]]] = {}
    steps: dict[tuple[str, int, int], StepRecord] = {}
    answers: dict[str, list[int]] = {}
    post: dict[str, int] = {}  # the post-experiment block: one answer per statement
    missing: dict[str, int] = {}
    reasons: dict[str, int] = {}
    n_questionnaires = 0
    aborted = False
    for line, rec in enumerate(recs, 1):
        if rec["kind"] == "event":
            if rec["message"] == ABORTED:
                aborted = True
            elif rec["message"] == RESUMED:
                aborted = False
        elif rec["kind"] == "questionnaire":
            n_questionnaires += 1
            for statement, value in rec["answers"].items():
                if value is None:
                    missing[statement] = missing.get(statement, 0) + 1
                    reasons[rec["missing_reason"]] = reasons.get(rec["missing_reason"], 0) + 1
                elif rec["session"] == POST_SESSION:
                    post[statement] = value
                else:
                    answers.setdefault(statement, []).append(value)
        elif rec["kind"] == "step" and _is_test(rec["session"]):
            steps[(rec["session"], rec["round"], rec["step"])] = rec
            rounds.setdefault(rec["session"], {}).setdefault(rec["round"], [None, None])
        elif rec["kind"] == "round" and _is_test(rec["session"]):
            session, rnd = rec["session"], rec["round"]
            entry = rounds.setdefault(session, {}).setdefault(rnd, [None, None])
            entry[0] = entry[0] or list(rec["task"])
            if rec["phase"] == "start":
                entry[1] = None
                steps = {k: v for k, v in steps.items() if k[:2] != (session, rnd)}
            else:
                if "team_reward" not in rec:
                    raise LogFileError(
                        f"participant {pid!r}: line {line}: the 'end' marker of {session} round "
                        f"{rnd} has no 'team_reward': expected the round's accumulated reward"
                    )
                _check_end(pid, line, rec, [v for k, v in steps.items() if k[:2] == (session, rnd)])
                entry[1] = rec

    tests: dict[str, dict] = {}
    for session in sorted(rounds, key=_session_key):
        by_round = rounds[session]
        done = all(entry[1] is not None for entry in by_round.values())
        task = next((e[0] for _, e in sorted(by_round.items()) if e[0] is not None), None)
        reward = float(sum(e[1]["team_reward"] for e in by_round.values())) if done else None
        tests[session] = {
            "task": task,
            "team_reward": reward,
            "complete": done,
            "rounds": len(by_round),
            "steps": 0,
            "robot_suggestions": _counts(),
            "human_suggestions": _counts(),
            "timeouts": 0,
            "timed_out_throughout": False,
        }
    robot, human, timeouts = _counts(), _counts(), 0
    for (session, _, _), step in steps.items():
        t = tests[session]
        t["steps"] += 1
        if step["timed_out"]:
            t["timeouts"] += 1
            timeouts += 1
        got = _classify(step["messages"], bool(step["timed_out"]))
        if got is not None:
            sender, outcome = got
            t[f"{sender}_suggestions"][outcome] += 1
            (robot if sender == "robot" else human)[outcome] += 1
    for t in tests.values():
        if t["steps"] and t["timeouts"] == t["steps"]:  # nobody answered: not a team's result
            t["timed_out_throughout"], t["complete"] = True, False
    return {
        "participant": pid,
        "condition": header["condition"],
        "tests": tests,
        "complete": bool(tests) and all(t["complete"] for t in tests.values()) and not aborted,
        "aborted": aborted,
        "likert": {s: statistics.fmean(v) for s, v in sorted(answers.items())},
        "likert_answers": sum(len(v) for v in answers.values()) + len(post),
        "post_experiment": dict(sorted(post.items(), key=lambda kv: _statement_key(kv[0]))),
        "likert_missing": dict(sorted(missing.items())),
        "missing_reasons": dict(sorted(reasons.items())),
        "questionnaires": n_questionnaires,
        "robot_suggestions": robot,
        "human_suggestions": human,
        "suggestions_unanswered": robot["unanswered"],
        "timeouts": timeouts,
    }


def _check_end(pid: str, line: int, end: RoundRecord, steps: list[StepRecord]) -> None:
    """An "end" marker must agree with the round's steps: reward sum and count."""
    total = math.fsum(s["reward"] for s in steps)
    where = f"participant {pid!r}: line {line}: the 'end' marker of {end['session']} round "
    if not math.isclose(end["team_reward"], total, rel_tol=1e-9, abs_tol=1e-9):
        raise LogFileError(
            f"{where}{end['round']} says team_reward {end['team_reward']:g} but its "
            f"{len(steps)} steps sum to {total:g}: the log mixes two runs of the round"
        )
    if "steps" in end and end["steps"] != len(steps):
        raise LogFileError(
            f"{where}{end['round']} says {end['steps']!r} steps but the log has {len(steps)}: "
            "the log mixes two runs of the round"
        )


# --- statistics -----------------------------------------------------------------------------


def _stats():
    try:
        from scipy import stats
    except ImportError as exc:  # pragma: no cover - scipy is a dev dependency
        raise ImportError(
            "the study analysis needs scipy (pip install 'perturb-robot[dev]' or scipy>=1.11)"
        ) from exc
    return stats


def _finite(x: Any) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def _mwu(a: Sequence[float], b: Sequence[float]) -> dict:
    """Two-sided Mann–Whitney U of ``a`` vs ``b`` (U is scipy's, for ``a``); p None if undefined."""
    out: dict[str, Any] = {"U": None, "p": None, "n_a": len(a), "n_b": len(b), "test": MWU_TEST}
    if not a or not b:
        out["note"] = f"undefined: needs >= 1 value per group, got n_a={len(a)}, n_b={len(b)}"
        return out
    res = _stats().mannwhitneyu(a, b, alternative="two-sided")
    out["U"], out["p"] = _finite(res.statistic), _finite(res.pvalue)
    if out["p"] is None:
        out["note"] = "undefined: scipy returned no p-value for these values"
    return out


def _fisher(table: list[list[int]], names: Sequence[str] = ("a", "b")) -> dict:
    """Two-tailed Fisher's exact test; p None when a condition has no answered suggestion."""
    out: dict[str, Any] = {"table": table, "odds_ratio": None, "p": None, "test": FISHER_TEST}
    empty = [i for i, row in enumerate(table) if sum(row) == 0]
    if empty:
        which = " and ".join(names[i] for i in empty)
        out["note"] = f"undefined: no accepted or rejected suggestion for {which}"
        return out
    res = _stats().fisher_exact(table, alternative="two-sided")
    out["odds_ratio"], out["p"] = _finite(res.statistic), _finite(res.pvalue)
    if out["odds_ratio"] is None:
        out["note"] = "odds ratio undefined (a zero cell makes it 0/0 or x/0)"
    return out


def _describe(values: Sequence[float]) -> dict:
    """Mean and sample standard deviation (ddof=1); None where there are too few values."""
    return {
        "mean": statistics.fmean(values) if values else None,
        "std": statistics.stdev(values) if len(values) > 1 else None,
    }


def _rate(counts: Mapping[str, int]) -> float | None:
    answered = counts["accepted"] + counts["rejected"]
    return counts["accepted"] / answered if answered else None


# --- the whole study ------------------------------------------------------------------------


def _load(paths_or_records: Any) -> list[tuple[str | None, Records]]:
    """Each participant's records from paths (via read_logs), a read_logs dict or record lists,
    with the path it came from (None for records)."""
    src = paths_or_records
    if isinstance(src, (str, os.PathLike)):
        src = [src]
    if isinstance(src, Mapping):
        src = list(src.values())
    if not isinstance(src, Iterable):
        raise InvalidParameterError(
            f"paths_or_records={src!r}: expected a list of log file paths or of record lists"
        )
    items = list(src)
    if not items:
        raise InvalidParameterError(
            "no participant logs given: expected at least one log file path (or record list)"
        )
    if all(isinstance(x, (str, os.PathLike)) for x in items):
        return list(zip((str(p) for p in items), read_logs(items).values(), strict=True))
    if all(isinstance(x, Sequence) and not isinstance(x, str) for x in items):
        return [(None, x) for x in items]
    bad = repr(next(x for x in items if not isinstance(x, (str, os.PathLike))))
    bad = bad if len(bad) <= 80 else bad[:77] + "..."
    raise InvalidParameterError(
        f"paths_or_records holds {bad}: expected all log file paths or all record lists "
        "(one list of records per participant)"
    )


def _condition_order(conditions: Iterable[str]) -> list[str]:
    """Canonical conditions first, in the paper's order; any others after, alphabetically."""
    present = set(conditions)
    return [c for c in CONDITIONS if c in present] + sorted(present - set(CONDITIONS))


def _cohort_tasks(summaries: Sequence[dict]) -> dict[str, list[int] | None]:
    """Every test session of the cohort and its task; participants must agree on the task."""
    tasks: dict[str, list[int] | None] = {}
    owner: dict[str, str] = {}
    for s in summaries:
        for session, t in s["tests"].items():
            known = tasks.get(session)
            if t["task"] is not None and known is not None and t["task"] != known:
                raise LogFileError(
                    f"{session} is task {t['task']} for participant {s['participant']!r} but "
                    f"{known} for {owner[session]!r}: expected every team to get the same test "
                    "tasks"
                )
            if known is None:
                tasks[session] = t["task"]
                if t["task"] is not None:
                    owner[session] = s["participant"]
    return {k: tasks[k] for k in sorted(tasks, key=_session_key)}


def _statement_key(statement: str) -> tuple[int, int, str]:
    """The post-experiment statements in the order they are asked (test tasks 1, 2, ..., 10)."""
    m = re.fullmatch(r"satisfied_test_(\d+)", statement)
    return (0, int(m.group(1)), "") if m else (1, 0, statement)


def _condition_block(members: Sequence[dict], tasks: Mapping[str, list[int] | None]) -> dict:
    tests = {}
    for session, task in tasks.items():
        rewards = [
            m["tests"][session]["team_reward"]
            for m in members
            if session in m["tests"] and m["tests"][session]["complete"]
        ]
        tests[session] = {"task": task, "n": len(rewards), **_describe(rewards), "rewards": rewards}
    incomplete = [
        m["participant"]
        for m in members
        if m["aborted"] or not all(s in m["tests"] and m["tests"][s]["complete"] for s in tasks)
    ]
    statements = sorted({k for m in members for k in m["likert"]})
    likert = {
        k: statistics.fmean(m["likert"][k] for m in members if k in m["likert"]) for k in statements
    }
    post_keys = sorted({k for m in members for k in m["post_experiment"]}, key=_statement_key)
    post = {
        k: {
            **_describe([m["post_experiment"][k] for m in members if k in m["post_experiment"]]),
            "n": sum(k in m["post_experiment"] for m in members),
        }
        for k in post_keys
    }
    missing: dict[str, int] = {}
    reasons: dict[str, int] = {}
    for m in members:
        for k, n in m["likert_missing"].items():
            missing[k] = missing.get(k, 0) + n
        for k, n in m["missing_reasons"].items():
            reasons[k] = reasons.get(k, 0) + n
    robot, human = _counts(), _counts()
    by_session = {session: _counts() for session in tasks}
    for m in members:
        for outcome in robot:
            robot[outcome] += m["robot_suggestions"][outcome]
            human[outcome] += m["human_suggestions"][outcome]
        for session, t in m["tests"].items():
            for outcome in robot:
                by_session[session][outcome] += t["robot_suggestions"][outcome]
    return {
        "n": len(members),
        "incomplete": len(incomplete),
        "incomplete_participants": incomplete,
        "aborted_participants": [m["participant"] for m in members if m["aborted"]],
        "tests": tests,
        "likert": likert,
        "likert_answers": sum(m["likert_answers"] for m in members),
        "post_experiment": post,
        "likert_missing": dict(sorted(missing.items())),
        "missing_reasons": dict(sorted(reasons.items())),
        "suggestions": {
            **robot,
            "acceptance_rate": _rate(robot),
            "by_session": {k: {**v, "acceptance_rate": _rate(v)} for k, v in by_session.items()},
        },
        "human_suggestions": {**human, "acceptance_rate": _rate(human)},
        "timeouts": sum(m["timeouts"] for m in members),
    }


def _by_a_person(records: Records) -> bool:
    """Whether a log's human side was a person (console, page, voice), from its header."""
    config = header_of(records).get("config", {}) if records else {}
    kind = (config.get("partner") or {}).get("type", "") if isinstance(config, dict) else ""
    return isinstance(kind, str) and kind.startswith("human")


def analyze(paths_or_records: Any) -> dict:
    """Summarize every participant and compare the conditions pairwise; JSON-ready.

    ``paths_or_records``: a list of log file paths (read with :func:`read_logs`), or the dict
    ``read_logs`` returns, or a list of record lists. Rewards of incomplete test sessions are left
    out (the participant still counts in ``n`` and in ``incomplete``), and so are those of test
    sessions where every step timed out; an aborted participant is ``incomplete`` too. Missing
    Likert answers are counted (``likert_missing``, ``missing_reasons``), never averaged. ``U``
    is scipy's statistic for condition ``a``. ``post_experiment_tests`` compare the answers to
    the post-experiment questionnaire (one per participant and statement). ``suggestion_tests``
    compare accepted vs rejected robot suggestions over all test sessions (``session: "all"``)
    and per test session.
    """
    summaries = []
    kinds: dict[str, list[str]] = {"people": [], "simulated partners": []}
    for where, records in _load(paths_or_records):
        try:
            summaries.append(participant_summary(records))
        except LogFileError as exc:
            raise LogFileError(f"{where}: {exc}" if where else str(exc)) from None
        kinds["people" if _by_a_person(records) else "simulated partners"].append(
            str(where or summaries[-1]["participant"])
        )
    if kinds["people"] and kinds["simulated partners"]:
        raise InvalidParameterError(
            "these logs mix people ("
            + ", ".join(kinds["people"][:3])
            + ") with simulated partners ("
            + ", ".join(kinds["simulated partners"][:3])
            + "): analyze each group on its own"
        )
    tasks = _cohort_tasks(summaries)
    order = _condition_order(s["condition"] for s in summaries)
    groups = {c: [s for s in summaries if s["condition"] == c] for c in order}
    conditions = {c: _condition_block(groups[c], tasks) for c in order}
    pairs = list(combinations(order, 2))

    reward_tests = []
    for session, task in tasks.items():
        for a, b in pairs:
            ra = conditions[a]["tests"][session]["rewards"]
            rb = conditions[b]["tests"][session]["rewards"]
            reward_tests.append({"session": session, "task": task, "a": a, "b": b, **_mwu(ra, rb)})
    likert_tests = []
    statements = sorted({k for s in summaries for k in s["likert"]})
    for statement in statements:
        for a, b in pairs:
            va = [m["likert"][statement] for m in groups[a] if statement in m["likert"]]
            vb = [m["likert"][statement] for m in groups[b] if statement in m["likert"]]
            likert_tests.append({"statement": statement, "a": a, "b": b, **_mwu(va, vb)})
    post_tests = []
    post_keys = {k for s in summaries for k in s["post_experiment"]}
    for statement in sorted(post_keys, key=_statement_key):
        for a, b in pairs:
            va, vb = (
                [m["post_experiment"][statement] for m in groups[c]
                 if statement in m["post_experiment"]]
                for c in (a, b)
            )  # fmt: skip
            post_tests.append({"statement": statement, "a": a, "b": b, **_mwu(va, vb)})
    suggestion_tests = []
    for session in (ALL_TESTS, *tasks):
        for a, b in pairs:
            ca, cb = (
                conditions[c]["suggestions"]
                if session == ALL_TESTS
                else conditions[c]["suggestions"]["by_session"][session]
                for c in (a, b)
            )
            table = [[ca["accepted"], ca["rejected"]], [cb["accepted"], cb["rejected"]]]
            suggestion_tests.append({"session": session, "a": a, "b": b, **_fisher(table, (a, b))})
    return {
        "participants": len(summaries),
        "test_sessions": [{"session": k, "task": v} for k, v in tasks.items()],
        "conditions": conditions,
        "reward_tests": reward_tests,
        "likert_tests": likert_tests,
        "post_experiment_tests": post_tests,
        "suggestion_tests": suggestion_tests,
    }


# --- output ---------------------------------------------------------------------------------


def task_label(task: Sequence[int] | None) -> str:
    """A test task as Fig. 13 labels it: ``[2,9]`` (wind, dryness); ``[?]`` when unknown."""
    return "[?]" if task is None else "[" + ",".join(str(x) for x in task) + "]"


def _num(x: float | None, spec: str = ".2f") -> str:
    return "n/a" if x is None else format(x, spec)


def _p(t: Mapping[str, Any]) -> str:
    return f"p={_num(t['p'], '.4g')}" + (f"  ({t['note']})" if "note" in t else "")


def post_text(statement: str) -> str:
    """The words of a post-experiment statement (its key when it is not one of ours)."""
    m = re.fullmatch(r"satisfied_test_(\d+)", statement)
    return post_statements(int(m.group(1)) if m else 0).get(statement, statement)


def format_analysis(result: Mapping[str, Any]) -> str:
    """The analysis as plain-text tables: rewards per test task, the tests, the suggestions."""
    conds = list(result["conditions"])
    sessions = result["test_sessions"]
    width = max([18, *(len(c) for c in conds)]) + 2
    lines = [f"Participants: {result['participants']}  (" + ", ".join(
        f"{c}: n={v['n']}, incomplete={v['incomplete']}" for c, v in result["conditions"].items()
    ) + ")"]  # fmt: skip
    for c, v in result["conditions"].items():
        n_missing = sum(v["likert_missing"].values())
        if n_missing:
            why = "; ".join(f"{k}: {n}" for k, n in v["missing_reasons"].items())
            lines.append(f"  {c}: {n_missing} of {n_missing + v['likert_answers']} Likert "
                         f"answers missing ({why}): left out of the means and tests")  # fmt: skip
        if v["aborted_participants"]:
            lines.append(f"  {c}: aborted (not complete): {', '.join(v['aborted_participants'])}")
    lines += ["", "Team reward per test task (mean ± std, n)"]
    lines.append(f"{'task':<16}" + "".join(f"{c:>{width}}" for c in conds))
    for t in sessions:
        cells = []
        for c in conds:
            d = result["conditions"][c]["tests"][t["session"]]
            cells.append(f"{_num(d['mean'], '.1f')} ± {_num(d['std'], '.1f')} (n={d['n']})")
        head = f"{t['session']} {task_label(t['task'])}"
        lines.append(f"{head:<16}" + "".join(f"{x:>{width}}" for x in cells))
    lines += ["", f"Reward tests ({MWU_TEST})"]
    for t in result["reward_tests"]:
        lines.append(f"  {t['session']} {task_label(t['task'])}  {t['a']} vs {t['b']}: "
                     f"U={_num(t['U'], '.1f')}  {_p(t)}")  # fmt: skip
    if result["likert_tests"]:
        lines += ["", f"Likert tests ({MWU_TEST})"]
        for t in result["likert_tests"]:
            lines.append(f"  {t['statement']!r}  {t['a']} vs {t['b']}: "
                         f"U={_num(t['U'], '.1f')}  {_p(t)}")  # fmt: skip
    if result.get("post_experiment_tests"):
        lines += ["", f"Post-experiment questionnaire (mean ± std, n; {MWU_TEST})"]
        keys = list(dict.fromkeys(t["statement"] for t in result["post_experiment_tests"]))
        for k in keys:
            cells = []
            for c in conds:
                d = result["conditions"][c]["post_experiment"].get(k)
                cells.append(f"{c}: n/a" if d is None else
                             f"{c}: {_num(d['mean'])} ± {_num(d['std'])} (n={d['n']})")  # fmt: skip
            lines.append(f"  {post_text(k)!r}  " + "; ".join(cells))
            for t in (t for t in result["post_experiment_tests"] if t["statement"] == k):
                lines.append(f"    {t['a']} vs {t['b']}: U={_num(t['U'], '.1f')}  {_p(t)}")
    lines += ["", "Robot suggestions answered by the human (test sessions)"]
    lines.append(f"{'condition':<{width}}{'accepted':>10}{'rejected':>10}{'unanswered':>12}"
                 f"{'returned':>10}{'rate':>8}")  # fmt: skip
    for c in conds:
        s = result["conditions"][c]["suggestions"]
        lines.append(f"{c:<{width}}{s['accepted']:>10}{s['rejected']:>10}{s['unanswered']:>12}"
                     f"{s['returned']:>10}{_num(s['acceptance_rate']):>8}")  # fmt: skip
    lines += ["", f"Suggestion tests ({FISHER_TEST}, accepted vs rejected)"]
    for t in result["suggestion_tests"]:
        lines.append(f"  {t['session']}  {t['a']} vs {t['b']}: table={t['table']}  "
                     f"odds ratio={_num(t['odds_ratio'], '.3g')}  {_p(t)}")  # fmt: skip
    return "\n".join(lines) + "\n"


def plot_analysis(
    result: Mapping[str, Any], path: str | os.PathLike, title: str | None = None
) -> Path:
    """Fig. 13: grouped bars of the mean test reward per condition, sample-std error bars.

    Returns the written file's :class:`~pathlib.Path` (its suffix picks the format).
    """
    sessions = result["test_sessions"]
    conds = list(result["conditions"])
    if not sessions or not conds:
        raise InvalidParameterError(
            f"nothing to plot: {len(sessions)} test sessions and {len(conds)} conditions in the "
            "result; expected logs with at least one test session"
        )
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    width = 0.8 / len(conds)
    fig, ax = plt.subplots(figsize=(max(6.0, 1.4 * len(sessions) + 2), 4.2), dpi=120)
    for i, c in enumerate(conds):
        cells = [result["conditions"][c]["tests"][t["session"]] for t in sessions]
        means = [math.nan if d["mean"] is None else d["mean"] for d in cells]
        err = [0.0 if d["std"] is None else d["std"] for d in cells]
        xs = [j + (i - (len(conds) - 1) / 2) * width for j in range(len(sessions))]
        n = result["conditions"][c]["n"]
        ax.bar(xs, means, width, yerr=err, capsize=3, label=f"{LABELS.get(c, c)} (n={n})",
               color=COLORS.get(c))  # fmt: skip
    ax.set_xticks(range(len(sessions)), [task_label(t["task"]) for t in sessions])
    ax.set_xlabel("test task [wind, dryness]")
    ax.set_ylabel("average accumulated reward")
    ax.axhline(0, color="black", lw=0.6)
    ax.set_title(title or "Test-task reward by training condition (bars: ± 1 std)", fontsize=9)
    ax.legend(fontsize=8, loc="best")
    from perturb_robot.experiments.plots import save_figure

    return save_figure(fig, path)
