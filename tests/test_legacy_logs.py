"""Logs written by an older perturb-robot (tests/data/legacy_logs, made by its make.py before the
typed record schema) still read, analyze and resume; a new session writes the same records, key
for key in the same order, as the old code did (and then the post-experiment questionnaire)."""

from __future__ import annotations

import gzip
import shutil
from pathlib import Path

import pytest

from perturb_robot.experiments.analysis import analyze
from perturb_robot.team.colearning import CoLearningConfig, offline_base
from perturb_robot.team.log import read_log
from perturb_robot.team.partners import make_partner
from perturb_robot.team.session import SimulatedIO, run_session

DATA = Path(__file__).parent / "data" / "legacy_logs"
SMALL = {"offline_episodes": 3000, "round_episodes": 2000, "decision_episodes": 50}
#: What the robot learns may move by float rounding between versions (the Q-update became the
#: kernels' own in 80b26de), and with it every later decision and a round's length; what must not
#: move is each kind of record's keys, in order, and the order of the rounds and questionnaires.
MARKER_FIELDS = ("kind", "session", "round")


@pytest.fixture(scope="module")
def base():
    return offline_base(3000, seed=0)


def _layout(records: list[dict]) -> tuple[dict[str, set[tuple[str, ...]]], list[tuple]]:
    """Each record kind's key orders, and the sequence of every record that is not a step."""
    keys: dict[str, set[tuple[str, ...]]] = {}
    for r in records:
        keys.setdefault(r["kind"], set()).add(tuple(r))
    markers = [tuple(r.get(k) for k in MARKER_FIELDS) for r in records if r["kind"] != "step"]
    return keys, markers


def test_old_logs_read_and_analyze():
    logs = [DATA / f"L0{i}.jsonl" for i in (1, 2, 3)]
    records = [read_log(p) for p in logs]
    assert [r[0]["participant"] for r in records] == ["L01", "L02", "L03"]
    result = analyze(logs)
    assert result["participants"] == 3
    assert result["conditions"]["perturbation-adapt"]["incomplete_participants"] == ["L03"]
    assert result["conditions"]["procedural-q"]["tests"]["test-1"]["n"] == 1
    assert result["reward_tests"] and result["likert_tests"]


def test_a_new_session_writes_the_old_records(tmp_path, base):
    cfg = CoLearningConfig(condition="perturbation-adapt", **SMALL)
    io = SimulatedIO(make_partner("random"), seed=0)
    run_session("L01", cfg.condition, io, tmp_path / "L01.jsonl", cfg=cfg, base=base, seed=0)
    new, old = read_log(tmp_path / "L01.jsonl"), read_log(DATA / "L01.jsonl")
    # What the post-experiment questionnaire (§8) added since: the header's flag, its record.
    assert new[0]["config"].pop("post_questionnaire") is True
    post = new.pop()
    assert post["kind"] == "questionnaire" and post["session"] == "post-experiment"
    assert _layout(new) == _layout(old)


def test_an_old_aborted_log_resumes_to_the_end(tmp_path, base):
    path = tmp_path / "L03.jsonl"
    shutil.copy(DATA / "L03.jsonl", path)
    with (
        gzip.open(DATA / "L03.jsonl.robot.npz.gz", "rb") as src,
        open(tmp_path / "L03.jsonl.robot.npz", "wb") as dst,
    ):
        shutil.copyfileobj(src, dst)
    old = path.read_bytes()
    cfg = CoLearningConfig(condition="perturbation-adapt", **SMALL)
    io = SimulatedIO(make_partner("random"), seed=0)
    run_session("L03", cfg.condition, io, path, cfg=cfg, base=base, resume=True)
    assert path.read_bytes().startswith(old)  # not a byte of the old log changed
    records = read_log(path)
    assert records[len(old.splitlines())]["message"] == "session resumed"
    # Its session ran without the post-experiment block (the header does not ask it): not added.
    assert records[-1]["kind"] == "round" and records[-1]["session"] == "test-3"
    assert not any(r["kind"] == "questionnaire" and r["session"] == "post-experiment"
                   for r in records)  # fmt: skip
    summary = analyze([path])["conditions"]["perturbation-adapt"]
    assert summary["incomplete"] == 0
    assert [t["n"] for t in summary["tests"].values()] == [1, 1, 1]
