"""The synthetic study (§7–8): every condition with N simulated participants through the real
session engine, serial and parallel, then the analysis of the logs, and the `study` and
`analyze` commands."""

from __future__ import annotations

import json

import pytest

from perturb_robot.cli import main
from perturb_robot.errors import InvalidParameterError
from perturb_robot.experiments.analysis import analyze, format_analysis
from perturb_robot.experiments.study import run_study
from perturb_robot.team.colearning import CONDITIONS
from perturb_robot.team.log import read_log

CFG_KW = {"offline_episodes": 3000, "round_episodes": 2000, "decision_episodes": 50}
IDS = ["PA01", "PA02", "PQ01", "PQ02", "SQ01", "SQ02"]
VOLATILE = ("time", "seconds", "decision_seconds", "created")


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    out = tmp_path_factory.mktemp("study")
    ticks = []
    paths = run_study(out, participants=2, cfg_kw=CFG_KW, jobs=1, progress=ticks.append)
    return out, paths, ticks


def stable(path) -> list[dict]:
    return [{k: v for k, v in r.items() if k not in VOLATILE} for r in read_log(path)]


def test_study_writes_one_log_per_participant(study):
    out, paths, ticks = study
    assert [p.name for p in paths] == [f"{i}.jsonl" for i in IDS]
    assert sorted(p.name for p in out.glob("*.jsonl")) == [f"{i}.jsonl" for i in IDS]
    assert ticks == [1] * 6
    conditions = {}
    for p in paths:
        records = read_log(p)
        header = records[0]
        assert header["participant"] == p.stem
        conditions[p.stem] = header["condition"]
        assert header["config"]["colearning"]["round_episodes"] == 2000
        assert header["config"]["partner"]["type"] == "semi-rational"
        ends = [r for r in records if r["kind"] == "round" and r["phase"] == "end"]
        assert len(ends) == 11
        qs = [r for r in records if r["kind"] == "questionnaire"]
        assert len(qs) == 7 and qs[-1]["session"] == "post-experiment"  # 6 between rounds + 1
    assert conditions == dict(zip(IDS, [c for c in CONDITIONS for _ in (1, 2)], strict=True))


def test_participants_get_different_seeds(study):
    _, paths, _ = study
    seeds = [read_log(p)[0]["config"]["seed"] for p in paths]
    assert len(set(seeds)) == 6
    a, b = (stable(p) for p in paths[:2])
    assert [r for r in a if r["kind"] == "step"] != [r for r in b if r["kind"] == "step"]


def test_analyze_the_study(study):
    _, paths, _ = study
    result = analyze(paths)
    assert result["participants"] == 6
    assert list(result["conditions"]) == list(CONDITIONS)
    for c in CONDITIONS:
        block = result["conditions"][c]
        assert block["n"] == 2 and block["incomplete"] == 0
        for session in ("test-1", "test-2", "test-3"):
            assert block["tests"][session]["n"] == 2
            assert len(block["tests"][session]["rewards"]) == 2
    assert [t["task"] for t in result["test_sessions"]] == [[0, 0], [2, 9], [9, 2]]
    # each reward in the analysis is the test round's logged team reward
    pa01 = read_log(paths[0])
    logged = {
        r["session"]: r["team_reward"]
        for r in pa01
        if r["kind"] == "round" and r["phase"] == "end" and r["session"].startswith("test")
    }
    for session, reward in logged.items():
        assert reward in result["conditions"]["perturbation-adapt"]["tests"][session]["rewards"]
    assert "Participants: 6" in format_analysis(result)


def test_study_refuses_to_overwrite_logs(study):
    out, paths, _ = study
    before = {p: p.read_bytes() for p in paths}
    with pytest.raises(InvalidParameterError, match=r"PA01\.jsonl exists"):
        run_study(out, participants=2, cfg_kw=CFG_KW, jobs=1)
    assert {p: p.read_bytes() for p in paths} == before


def test_study_refuses_before_running_anyone(tmp_path):
    (tmp_path / "SQ02.jsonl").write_text("someone's data\n")
    with pytest.raises(InvalidParameterError, match=r"SQ02\.jsonl exists"):
        run_study(tmp_path, participants=2, cfg_kw=CFG_KW, jobs=1)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["SQ02.jsonl"]
    assert (tmp_path / "SQ02.jsonl").read_text() == "someone's data\n"


@pytest.mark.parametrize(
    "kw, match",
    [
        ({"participants": 0}, "participants"),
        ({"jobs": 0}, "jobs"),
        ({"partner": "telepathic"}, "telepathic"),
        ({"conditions": ("perturbation-adapt", "bogus")}, "bogus"),
        ({"cfg_kw": {"offline_episodes": 0}}, "offline_episodes"),
    ],
)
def test_study_validates_before_writing(tmp_path, kw, match):
    args = {"participants": 1, "cfg_kw": CFG_KW, **kw}
    with pytest.raises(InvalidParameterError, match=match):
        run_study(tmp_path / "out", **args)
    assert not list(tmp_path.rglob("*.jsonl"))


def test_study_of_one_condition(tmp_path):
    paths = run_study(
        tmp_path,
        participants=1,
        conditions=("procedural-q",),
        cfg_kw=CFG_KW,
        partner="random",
        seed=3,
    )
    assert [p.name for p in paths] == ["SQ01.jsonl"]
    assert read_log(paths[0])[0]["config"]["partner"]["type"] == "random"


def test_study_is_reproducible(tmp_path):
    a = run_study(tmp_path / "a", participants=1, cfg_kw=CFG_KW, seed=7)
    b = run_study(tmp_path / "b", participants=1, cfg_kw=CFG_KW, seed=7)
    for pa, pb in zip(a, b, strict=True):
        assert stable(pa) == stable(pb)


@pytest.mark.slow
def test_parallel_study_equals_the_serial_one(study, tmp_path):
    _, serial, _ = study
    parallel = run_study(tmp_path, participants=2, cfg_kw=CFG_KW, jobs=2)
    assert [p.name for p in parallel] == [p.name for p in serial]
    for ps, pp in zip(serial, parallel, strict=True):
        s, p = stable(ps), stable(pp)
        assert [r for r in s if r["kind"] == "step"] == [r for r in p if r["kind"] == "step"]
        assert s == p  # header, markers, questionnaires too


# --- the CLI --------------------------------------------------------------------------------


def test_cli_analyze_a_directory(study, tmp_path, capsys):
    out, paths, _ = study
    js, png = tmp_path / "a.json", tmp_path / "a.png"
    assert main(["analyze", str(out), "--json", str(js), "--plot", str(png)]) == 0
    text = capsys.readouterr().out
    assert "Participants: 6" in text and "Mann-Whitney" in text
    doc = json.loads(js.read_text())
    assert doc == json.loads(json.dumps(analyze(paths)))
    assert {c: v["n"] for c, v in doc["conditions"].items()} == dict.fromkeys(CONDITIONS, 2)
    assert png.read_bytes()[:4] == b"\x89PNG"


def test_cli_analyze_files(study, capsys):
    _, paths, _ = study
    assert main(["analyze", *map(str, paths[:2])]) == 0
    assert "Participants: 2" in capsys.readouterr().out


def test_cli_analyze_a_corrupted_middle_line_exits_2_naming_it(study, tmp_path, capsys):
    _, paths, _ = study
    for p in paths:
        (tmp_path / p.name).write_bytes(p.read_bytes())
    bad = tmp_path / "PQ01.jsonl"
    lines = bad.read_bytes().split(b"\n")
    lines[6] = lines[6][: len(lines[6]) // 2]  # line 7, cut in half
    bad.write_bytes(b"\n".join(lines))
    rc = main(["analyze", str(tmp_path)])
    assert rc == 2
    err = capsys.readouterr().err
    assert "PQ01.jsonl" in err and "line 7" in err
    assert len(err.strip().splitlines()) == 1


def test_cli_analyze_nothing_exits_2(tmp_path, capsys):
    assert main(["analyze", str(tmp_path)]) == 2
    assert "no participant logs" in capsys.readouterr().err


@pytest.mark.slow
def test_cli_study_end_to_end(tmp_path, capsys):
    out, js = tmp_path / "study", tmp_path / "study.json"
    argv = [
        "study",
        "--participants",
        "1",
        "--quick",
        "--jobs",
        "1",
        "--partner",
        "rational",
        "--out",
        str(out),
        "--json",
        str(js),
    ]
    assert main(argv) == 0
    assert f"logs in {out}" in capsys.readouterr().out
    assert sorted(p.name for p in out.glob("*.jsonl")) == ["PA01.jsonl", "PQ01.jsonl", "SQ01.jsonl"]
    doc = json.loads(js.read_text())
    assert doc["participants"] == 3
    header = read_log(out / "PA01.jsonl")[0]
    assert header["config"]["colearning"]["offline_episodes"] == 100_000
    assert main(argv) == 2  # the logs exist now
    assert "exists" in capsys.readouterr().err
