"""Guards found by trying the station and the CLI as a new user would: the station's registry is
never an output, one station per log folder, a broken registry is one line, an answer that is
not an object is refused, logs of people and of simulated partners are not analysed together,
bad seeds, ports and tokens are one line."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from perturb_robot.errors import InvalidParameterError, LogFileError
from perturb_robot.experiments.analysis import analyze
from perturb_robot.outputs import OutputPathError, check_output, write_json
from perturb_robot.team.colearning import CoLearningConfig
from perturb_robot.team.partners import make_partner
from perturb_robot.team.session import SimulatedIO, run_session
from perturb_robot.web.channel import Channel
from perturb_robot.web.station import Station

ROOT = Path(__file__).resolve().parents[1]
QUICK = {"offline_episodes": 2000, "round_episodes": 200, "decision_episodes": 20,
         "horizon_rounds": 2, "test_tasks": ((9, 2),)}  # fmt: skip


def _cli(*argv: str, cwd: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.run([sys.executable, "-m", "perturb_robot", *argv], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=120)  # fmt: skip


def test_the_station_registry_is_never_an_output(tmp_path):
    station = Station(tmp_path / "logs", cfg=QUICK)
    station.create("P1")
    registry = tmp_path / "logs" / "station.json"
    before = registry.read_bytes()
    with pytest.raises(OutputPathError, match="registry"):
        check_output(registry, what="--json", kind="json")
    with pytest.raises(OutputPathError, match="registry"):
        write_json(registry, {"not": "a registry"})
    assert registry.read_bytes() == before
    assert oct(registry.stat().st_mode & 0o777) == "0o600"
    station.shutdown()


def test_one_station_per_log_folder(tmp_path):
    first = Station(tmp_path / "logs", cfg=QUICK)
    with pytest.raises(InvalidParameterError, match="already served by another station"):
        Station(tmp_path / "logs", cfg=QUICK)
    first.shutdown()
    Station(tmp_path / "logs", cfg=QUICK).shutdown()  # free again once the first is gone


@pytest.mark.parametrize("text", ['{"participants": 5}', '{"participants": [{"secret": 1}]}',
                                  "[", '{"participants": [5]}'])  # fmt: skip
def test_a_broken_registry_is_one_line_and_left_alone(tmp_path, text):
    logs = tmp_path / "logs"
    logs.mkdir()
    (logs / "station.json").write_text(text)
    with pytest.raises(LogFileError, match=r"station registry .* is unreadable"):
        Station(logs, cfg=QUICK)
    assert (logs / "station.json").read_text() == text


@pytest.mark.parametrize("value", ["zzz", [1], 5, None])
def test_an_answer_that_is_not_an_object_is_refused(value):
    ch = Channel()
    got = {}
    t = threading.Thread(
        target=lambda: got.setdefault("v", ch.ask("choose", {}, None, lambda v: v.get("human")))
    )
    t.start()
    while ch.snapshot()["prompt"] is None:
        pass
    pid = ch.snapshot()["prompt"]["id"]
    assert ch.answer(pid, value) == f"not a valid answer here: {value!r}"
    assert ch.answer(pid, {"human": 2}) is None
    t.join(5)
    assert got["v"] == 2


def test_logs_of_people_and_of_simulated_partners_are_not_analysed_together(tmp_path):
    cfg = CoLearningConfig(condition="perturbation-adapt", **QUICK)
    sim = tmp_path / "S1.jsonl"
    run_session("S1", "perturbation-adapt", SimulatedIO(make_partner("random")), sim, cfg=cfg,
                practice=False)  # fmt: skip
    person = tmp_path / "H1.jsonl"
    lines = sim.read_text().splitlines()
    header = json.loads(lines[0])
    header["participant"] = "H1"
    header["config"]["partner"] = {"type": "human-keyboard"}
    person.write_text("\n".join([json.dumps(header), *lines[1:]]) + "\n")
    assert analyze([str(sim)])["participants"] == 1
    with pytest.raises(InvalidParameterError, match=r"mix people .* with simulated partners"):
        analyze([str(sim), str(person)])


@pytest.mark.parametrize(
    ("argv", "named"),
    [
        (("train", "--seed", "-1", "--out", "x.npz"), "--seed: -1 is negative"),
        (("study", "--seed", "abc"), "--seed: 'abc' is not an integer"),
        (("serve", "--port", "99999"), "99999 is not a port number 1..65535"),
        (("serve", "--token", "abc", "--log-dir", "logs"), "--token of 3 characters"),
    ],
)
def test_bad_seeds_ports_and_tokens_are_one_line(tmp_path, argv, named):
    proc = _cli(*argv, cwd=tmp_path)
    assert proc.returncode == 2, proc.stderr
    lines = [x for x in proc.stderr.splitlines() if x.strip()]
    assert len(lines) == 1 and named in lines[0], proc.stderr
    assert not (tmp_path / "x.npz").exists()


def test_study_refuses_a_json_where_its_logs_go(tmp_path):
    proc = _cli("study", "--participants", "1", "--quick", "--out", "s", "--json", "s/PA01.jsonl",
                cwd=tmp_path)  # fmt: skip
    assert proc.returncode == 2 and "where study writes" in proc.stderr, proc.stderr
    assert not (tmp_path / "s").exists() or not any((tmp_path / "s").iterdir())


def test_stopping_a_participant_who_is_not_running_is_refused(tmp_path):
    station = Station(tmp_path / "logs", cfg=QUICK)
    station.create("P1")
    with pytest.raises(InvalidParameterError, match="not running"):
        station.stop("P1")
    station.shutdown()


def test_a_resumed_round_shows_its_reward_so_far():
    from perturb_robot.web.participant import BrowserIO

    io = BrowserIO(Channel())
    io.round_resumed(3, -41.0)
    screen = io.channel.snapshot()["screen"]
    assert screen["step"] == 3 and screen["team_reward"] == -41.0
    assert io._total == -41.0


def test_video_without_the_table_is_one_line(tmp_path):
    proc = _cli("session", "--participant", "V1", "--condition", "procedural-q", "--partner",
                "random", "--video", "v.mp4", "--log-dir", "logs", cwd=tmp_path)  # fmt: skip
    assert proc.returncode == 2 and "--embodiment tabletop" in proc.stderr, proc.stderr
    assert not (tmp_path / "logs" / "V1.jsonl").exists()


def test_the_station_refuses_an_id_that_differs_only_in_case(tmp_path):
    station = Station(tmp_path / "logs", cfg=QUICK)
    station.create("P1")
    (tmp_path / "logs" / "Q7.jsonl").write_text("a log the station does not know\n")
    logs = tmp_path / "logs"
    before = sorted(logs.iterdir()), (logs / "station.json").read_bytes()
    for pid, other in (("p1", "P1"), ("q7", "Q7")):
        with pytest.raises(InvalidParameterError) as err:
            station.create(pid)
        line = str(err.value)
        assert f"{pid!r}" in line and f"{other!r}" in line and "letter case" in line
        assert "\n" not in line
    after = sorted(logs.iterdir()), (logs / "station.json").read_bytes()
    assert after == before and [e.participant for e in station.entries.values()] == ["P1"]
    station.shutdown()
