"""The participant log: round trip, durability, validation, malformed files, real SIGKILL."""

from __future__ import annotations

import importlib.util
import json
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

from perturb_robot import __version__
from perturb_robot.errors import InvalidParameterError, LogFileError
from perturb_robot.team.log import (
    RECORD_KINDS,
    SCHEMA_VERSION,
    SessionLog,
    check_participant_id,
    read_log,
    read_logs,
    set_aside,
    unfinished_header,
    validate_record,
)


def step_fields(i: int = 0, **over) -> dict:
    """A valid step record's fields (step ``i`` of round 0 of "train-1")."""
    fields = {
        "session": "train-1",
        "round": 0,
        "step": i,
        "state": [1, 2, 3, 0, 1],
        "initiator": "robot" if i % 2 == 0 else "human",
        "messages": [
            {"sender": "robot", "type": "suggest", "text": "I take fire 2, you take fire 1"},
            {"sender": "human", "type": "accept", "text": "ok", "latency": 1.5},
        ],
        "joint_action": [1, 2],
        "next_state": [1, 1, 2, 0, 1],
        "reward": -10.0,
        "seconds": 2.5,
        "thresholds": {"eps_sugg": 2.0, "eps_acc": 5},
        "q_values": {"joint_best": -40.5, "expected_over_humans": [-50.0, -60.25]},
        "timed_out": False,
        "decided_by": "partner",
    }
    fields.update(over)
    return fields


def lines_of(path) -> list[dict]:
    """Every complete line of a file, parsed independently of the module under test."""
    data = path.read_bytes()
    return [json.loads(raw) for raw in data[: data.rfind(b"\n") + 1].split(b"\n")[:-1]]


@pytest.fixture
def log(tmp_path):
    with SessionLog.create(tmp_path / "p01.jsonl", participant="p01", condition="adapt") as lg:
        yield lg


def test_round_trip(tmp_path):
    path = tmp_path / "sub" / "p01.jsonl"
    with SessionLog.create(path, participant="p01", condition="adapt", config={"k": 2}) as log:
        log.round_marker("train-1", 0, "start", (3, 0))
        s0 = log.step(**step_fields(0))
        log.step(**step_fields(1, timed_out=True, decided_by="robot-timeout"))
        log.round_marker("train-1", 0, "end", [3, 0], team_reward=-20.0)
        log.questionnaire("train-1", 0, {"The team performed well": 4, "The robot helped": 5})
        log.event("participant asked a question", note="free extra key")
        written = log.records
    assert s0 == written[2]
    back = read_log(path)
    assert back == written == lines_of(path)
    assert [r["seq"] for r in back] == list(range(7))
    assert all(r["schema"] == SCHEMA_VERSION for r in back)
    assert [r["kind"] for r in back] == [
        "header",
        "round",
        "step",
        "step",
        "round",
        "questionnaire",
        "event",
    ]
    assert set(r["kind"] for r in back) == set(RECORD_KINDS)
    head = back[0]
    assert (head["participant"], head["condition"], head["config"]) == ("p01", "adapt", {"k": 2})
    assert head["package_version"] == __version__
    assert "team_reward" not in back[1] and back[4]["team_reward"] == -20.0
    assert back[1]["task"] == [3, 0]
    assert all(isinstance(r["time"], float) for r in back)
    assert back[6]["note"] == "free extra key"


def test_positions(log):
    assert log.last_position() is None and log.completed_rounds() == []
    for rnd in (0, 1):
        log.round_marker("train-1", rnd, "start", [0, 0])
        for i in range(3):
            log.step(**step_fields(i, round=rnd))
        if rnd == 0:
            log.round_marker("train-1", rnd, "end", [0, 0], team_reward=-30)
    assert log.last_position() == ("train-1", 1, 2)
    assert log.completed_rounds() == [("train-1", 0)]
    assert [r["step"] for r in log.completed_steps("train-1", 1)] == [0, 1, 2]
    assert log.completed_steps("test-1", 0) == []
    assert log.next_seq == len(log.records) == 10
    assert (log.participant, log.condition) == ("p01", "adapt")


def test_numpy_values_are_written_as_plain_json(log):
    rec = log.step(
        **step_fields(
            0, state=np.array([1, 2, 3]), next_state=np.array([0, 2, 3]), reward=np.float64(-1)
        )
    )
    assert rec["state"] == [1, 2, 3] and rec["reward"] == -1.0
    assert lines_of(log.path)[-1] == rec


def test_fsync_once_per_append(tmp_path, monkeypatch):
    calls = []
    real = os.fsync

    def spy(fd):
        calls.append(fd)
        real(fd)

    monkeypatch.setattr(os, "fsync", spy)
    log = SessionLog.create(tmp_path / "p.jsonl", participant="p", condition="c")
    assert len(calls) >= 1  # the header (and the new directory entry)
    calls.clear()
    for i in range(5):
        log.step(**step_fields(i))
        assert len(calls) == i + 1
    log.event("done")
    assert len(calls) == 6
    log.close()


def test_refuses_to_overwrite(tmp_path):
    path = tmp_path / "p01.jsonl"
    SessionLog.create(path, participant="p01", condition="adapt").close()
    before = path.read_bytes()
    with pytest.raises(LogFileError, match="already exists"):
        SessionLog.create(path, participant="p01", condition="other")
    assert path.read_bytes() == before


def test_bad_header_creates_no_file(tmp_path):
    path = tmp_path / "p.jsonl"
    with pytest.raises(LogFileError, match="'participant'"):
        SessionLog.create(path, participant="", condition="adapt")
    with pytest.raises(LogFileError, match="JSON"):
        SessionLog.create(path, participant="p", condition="adapt", config={"f": object()})
    assert not path.exists()


@pytest.mark.parametrize(
    ("over", "match"),
    [
        ({"joint_action": [1, 2, 3]}, r"'joint_action' must be a list of 2 ints.*\[1, 2, 3\]"),
        ({"initiator": "alien"}, r"'initiator' must be 'robot' or 'human', got 'alien'"),
        ({"seconds": -0.5}, r"'seconds' must be a finite number >= 0, got -0.5"),
        ({"reward": float("nan")}, r"step record cannot be written as strict JSON"),
        ({"round": True}, r"'round' must be an int >= 0, got True"),
        ({"state": [1, "2"]}, r"'state' must be a list of ints"),
        ({"next_state": [1]}, r"'next_state' has 1 entries but 'state' has 5"),
        ({"thresholds": {"eps_sugg": 1}}, r"'thresholds' must be \{'eps_sugg'"),
        ({"q_values": {"a": "x"}}, r"'q_values' must be an object"),
        ({"timed_out": 0}, r"'timed_out' must be true or false, got 0"),
        ({"decided_by": "human"}, r"'decided_by' must be 'partner' or 'robot' or 'robot-timeout'"),
        (
            {"messages": [{"sender": "robot", "type": "shout", "text": ""}]},
            r"messages\[0\].*'type'",
        ),
        (
            {"messages": [{"sender": "robot", "type": "update"}]},
            r"messages\[0\].*'text' is nothing",
        ),
        ({"seq": 7}, r"set by the log itself"),
    ],
)
def test_invalid_step_writes_nothing(log, over, match):
    size = log.path.stat().st_size
    with pytest.raises(LogFileError, match=match):
        log.step(**step_fields(0, **over))
    assert log.path.stat().st_size == size
    assert log.step(**step_fields(0))["seq"] == 1  # a failed append uses no seq


@pytest.mark.parametrize("missing", ["state", "messages", "q_values", "decided_by", "timed_out"])
def test_missing_step_field(log, missing):
    fields = step_fields(0)
    del fields[missing]
    size = log.path.stat().st_size
    with pytest.raises(LogFileError, match=f"missing required field '{missing}'"):
        log.step(**fields)
    assert log.path.stat().st_size == size


def test_invalid_other_records(log):
    size = log.path.stat().st_size
    with pytest.raises(LogFileError, match=r"'kind' is 'chat': expected 'header' or 'step'"):
        log.append("chat", message="hi")
    with pytest.raises(LogFileError, match=r"SessionLog\.create only"):
        log.append("header", participant="x")
    with pytest.raises(LogFileError, match=r"'answers' must be .*1\.\.5"):
        log.questionnaire("train-1", 0, {"The robot helped": 6})
    with pytest.raises(LogFileError, match=r"'phase' must be 'start' or 'end', got 'middle'"):
        log.round_marker("train-1", 0, "middle", [0, 0])
    with pytest.raises(LogFileError, match=r"'task' must be a list of 2 ints \[wind, dryness\]"):
        log.round_marker("train-1", 0, "start", [0, 0, 0])
    with pytest.raises(LogFileError, match="'message'"):
        log.event("")
    assert log.path.stat().st_size == size


def test_validate_record_names_line_and_schema():
    rec = {"schema": SCHEMA_VERSION, "kind": "event", "seq": 3, "time": 1.0, "message": "m"}
    assert validate_record(rec) is rec
    with pytest.raises(LogFileError, match=r"^line 9: field 'schema' is 2; .* reads schema 1"):
        validate_record({**rec, "schema": 2}, line=9)
    with pytest.raises(LogFileError, match="field 'schema' is '<missing>'"):
        validate_record({k: v for k, v in rec.items() if k != "schema"})
    with pytest.raises(LogFileError, match=r"^line 2: event record: missing required field 'seq'"):
        validate_record({k: v for k, v in rec.items() if k != "seq"}, line=2)
    with pytest.raises(LogFileError, match="must be a JSON object"):
        validate_record([1, 2], line=1)


def test_fsync_failure_rolls_back(log, monkeypatch):
    size = log.path.stat().st_size

    def failing(fd):
        raise OSError(5, "Input/output error")

    monkeypatch.setattr(os, "fsync", failing)
    with pytest.raises(LogFileError, match=r"could not write record seq 1 .*as it was before"):
        log.step(**step_fields(0))
    monkeypatch.undo()
    assert log.path.stat().st_size == size
    assert log.step(**step_fields(0))["seq"] == 1
    assert len(read_log(log.path)) == 2


def written_log(tmp_path, n_steps: int = 4):
    path = tmp_path / "p01.jsonl"
    with SessionLog.create(path, participant="p01", condition="adapt") as log:
        for i in range(n_steps):
            log.step(**step_fields(i))
    return path


def replace_line(path, number: int, new: bytes) -> None:
    lines = path.read_bytes().split(b"\n")
    lines[number - 1] = new
    path.write_bytes(b"\n".join(lines))


def test_malformed_middle_line(tmp_path):
    path = written_log(tmp_path)
    bad = tmp_path / "bad.jsonl"
    shutil.copy(path, bad)
    replace_line(bad, 3, b"{garbage")
    with pytest.raises(LogFileError, match="line 3: not a valid JSON record"):
        read_log(bad)
    with pytest.raises(LogFileError, match="line 3"):
        SessionLog.open_for_resume(bad)
    replace_line(bad, 3, b"")
    with pytest.raises(LogFileError, match="line 3: not a valid JSON record"):
        read_log(bad)
    rec = json.loads(path.read_bytes().split(b"\n")[3])
    rec["joint_action"] = [1]
    replace_line(bad, 3, json.dumps(rec).encode())
    with pytest.raises(LogFileError, match=r"line 3: step record: field 'joint_action'"):
        read_log(bad)
    rec = json.loads(path.read_bytes().split(b"\n")[3])
    rec["reward"] = float("inf")
    replace_line(bad, 3, json.dumps(rec).encode())
    with pytest.raises(LogFileError, match=r"line 3: .*Infinity"):
        read_log(bad)
    assert len(read_log(path)) == 5  # the original is fine


def test_non_consecutive_seq_and_header_order(tmp_path):
    path = written_log(tmp_path)
    lines = path.read_bytes().split(b"\n")
    rec = json.loads(lines[3])
    rec["seq"] = 7
    replace_line(path, 4, json.dumps(rec).encode())
    with pytest.raises(LogFileError, match="line 4: seq 7 is not consecutive: expected 3"):
        read_log(path)
    path.write_bytes(b"\n".join([lines[1], lines[0], *lines[2:]]))
    with pytest.raises(LogFileError, match="line 1: the first record must be the 'header'"):
        read_log(path)
    path.write_bytes(b"\n".join([lines[0], lines[0], *lines[2:]]))
    with pytest.raises(LogFileError, match="line 2: a second 'header'"):
        read_log(path)
    path.write_bytes(b"")
    with pytest.raises(LogFileError, match=r"no complete header line \(0 bytes, empty\)"):
        read_log(path)


def test_missing_file(tmp_path):
    with pytest.raises(LogFileError, match="no such log file"):
        read_log(tmp_path / "nope.jsonl")
    with pytest.raises(LogFileError, match="no such log file to resume"):
        SessionLog.open_for_resume(tmp_path / "nope.jsonl")
    assert not (tmp_path / "nope.jsonl").exists()


def test_partial_last_line_is_repaired_by_resume_only(tmp_path):
    path = written_log(tmp_path)
    complete = path.read_bytes()
    partial = b'{"schema": 1, "kind": "step", "seq": 5, "time": 17.5, "sess'
    with open(path, "ab") as fh:
        fh.write(partial)
    with pytest.raises(LogFileError, match=r"line 6: incomplete last line \(59 bytes") as err:
        read_log(path)
    assert "interrupted write" in str(err.value) and "--resume" in str(err.value)

    with SessionLog.open_for_resume(path) as log:
        records = log.records
        assert records[:-1] == lines_of(tmp_path / "p01.jsonl")[:-1] == read_complete(complete)
        event = records[-1]
        assert event["kind"] == "event" and event["seq"] == 5
        assert event["dropped_bytes"] == len(partial) == 59
        assert event["dropped_text"] == partial.decode()
        assert "59 bytes" in event["message"]
        assert log.step(**step_fields(4))["seq"] == 6
    data = path.read_bytes()
    assert data.startswith(complete) and partial not in data
    assert [r["seq"] for r in read_log(path)] == list(range(7))


def read_complete(data: bytes) -> list[dict]:
    return [json.loads(x) for x in data.split(b"\n")[:-1]]


def test_resume_clean_file_appends_nothing(tmp_path):
    path = written_log(tmp_path)
    before = path.read_bytes()
    with SessionLog.open_for_resume(path) as log:
        assert path.read_bytes() == before
        assert log.last_position() == ("train-1", 0, 3)
        assert log.event("resumed")["seq"] == 5


def test_resume_without_a_complete_header(tmp_path):
    path = tmp_path / "p.jsonl"
    path.write_bytes(b'{"schema": 1, "kind": "hea')
    with pytest.raises(LogFileError, match="no complete header line"):
        SessionLog.open_for_resume(path)
    assert path.read_bytes() == b'{"schema": 1, "kind": "hea'  # nothing touched


@pytest.mark.skipif(os.name != "posix", reason="advisory lock is POSIX only")
def test_one_writer_at_a_time(log):
    with pytest.raises(LogFileError, match="already open for writing"):
        SessionLog.open_for_resume(log.path)
    log.close()
    with pytest.raises(LogFileError, match="closed"):
        log.event("late")
    SessionLog.open_for_resume(log.path).close()


CHILD = textwrap.dedent(
    """
    import sys, time
    from perturb_robot.team.log import SessionLog
    log = SessionLog.create(sys.argv[1], participant="p07", condition="adapt")
    fields = {fields!r}
    i = 0
    while True:
        log.step(**{{**fields, "step": i, "q_values": {{"pad": [float(i)] * 2000}}}})
        i += 1
        time.sleep(0.0005)
    """
).format(fields=step_fields())


@pytest.mark.skipif(not hasattr(signal, "SIGKILL"), reason="needs SIGKILL")
def test_real_sigkill_then_resume(tmp_path):
    path = tmp_path / "p07.jsonl"
    proc = subprocess.Popen(
        [sys.executable, "-c", CHILD, str(path)], stderr=subprocess.PIPE, stdout=subprocess.DEVNULL
    )
    try:
        deadline = time.monotonic() + 30
        while not (path.exists() and path.read_bytes().count(b"\n") >= 20):
            if proc.poll() is not None:
                pytest.fail(f"the writer exited early: {proc.stderr.read().decode()}")
            if time.monotonic() > deadline:
                pytest.fail("the writer did not write 20 records in 30 s")
            time.sleep(0.005)
        os.kill(proc.pid, signal.SIGKILL)
        assert proc.wait(timeout=10) == -signal.SIGKILL
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        proc.stderr.close()

    data = path.read_bytes()
    complete = read_complete(data[: data.rfind(b"\n") + 1])
    tail = len(data) - data.rfind(b"\n") - 1
    assert len(complete) >= 20
    with SessionLog.open_for_resume(path) as log:
        records = log.records
        assert records[: len(complete)] == complete
        assert len(records) == len(complete) + (1 if tail else 0)
        if tail:
            assert records[-1]["kind"] == "event" and records[-1]["dropped_bytes"] == tail
        last = complete[-1]
        assert log.last_position() == ("train-1", 0, last["step"])
        rec = log.step(**step_fields(last["step"] + 1))
        assert rec["seq"] == len(records)
    assert [r["seq"] for r in read_log(path)] == list(range(len(records) + 1))


def test_read_logs(tmp_path):
    a, b, c = (tmp_path / f"{n}.jsonl" for n in "abc")
    for path, pid in ((a, "p01"), (b, "p02"), (c, "p01")):
        with SessionLog.create(path, participant=pid, condition="adapt") as log:
            log.event("x")
    logs = read_logs([a, b])
    assert sorted(logs) == ["p01", "p02"] and len(logs["p02"]) == 2
    with pytest.raises(
        LogFileError, match=r"participant 'p01' has two log files.*a\.jsonl.*c\.jsonl"
    ):
        read_logs([a, b, c])


# --- data integrity (issue 8) ---------------------------------------------------------------

BAD_IDS = ["../../x", "/tmp/abs", "", "a" * 65, "-x", "_x", "P 1", "P1/..", "Ü1", "p.1", "P1\n"]


@pytest.mark.parametrize("pid", BAD_IDS)
def test_a_participant_id_is_a_name_not_a_path(pid):
    with pytest.raises(InvalidParameterError, match=r"is not a name: expected 1 to 64 ASCII"):
        check_participant_id(pid)


@pytest.mark.parametrize("pid", ["P1", "p01", "a" * 64, "PA-01_b", "7"])
def test_valid_participant_ids(pid):
    assert check_participant_id(pid) == pid


def test_the_header_schema_enforces_the_id(tmp_path):
    with pytest.raises(LogFileError, match=r"'participant' must be 1 to 64 ASCII.*'\.\./x'"):
        SessionLog.create(tmp_path / "x.jsonl", participant="../x", condition="adapt")
    assert list(tmp_path.iterdir()) == []


def test_logs_are_created_0644_and_never_through_a_symlink(tmp_path):
    old = os.umask(0o022)
    try:
        SessionLog.create(tmp_path / "p01.jsonl", participant="p01", condition="adapt").close()
    finally:
        os.umask(old)
    assert (tmp_path / "p01.jsonl").stat().st_mode & 0o777 == 0o644
    target = tmp_path / "elsewhere.jsonl"
    (tmp_path / "p02.jsonl").symlink_to(target)  # dangling: create must not follow it
    with pytest.raises(LogFileError, match="already exists"):
        SessionLog.create(tmp_path / "p02.jsonl", participant="p02", condition="adapt")
    assert not target.exists()
    (tmp_path / "p03.jsonl").symlink_to(tmp_path / "p01.jsonl")
    before = (tmp_path / "p01.jsonl").read_bytes()
    with pytest.raises(LogFileError, match="cannot open the log to resume"):
        SessionLog.open_for_resume(tmp_path / "p03.jsonl")
    assert (tmp_path / "p01.jsonl").read_bytes() == before


def test_deeply_nested_json_is_one_log_file_error(tmp_path):
    path = written_log(tmp_path)
    before = path.read_bytes()
    with open(path, "ab") as fh:
        fh.write(b"[" * 100_000 + b"\n")
    with pytest.raises(LogFileError, match=r"line 6: JSON nested too deeply") as err:
        read_log(path)
    assert "\n" not in str(err.value) and len(str(err.value)) < 400
    deep = step_fields(4, q_values={"x": json.loads("[" * 70 + "1" + "]" * 70)})
    path.write_bytes(before + json.dumps({"schema": 1, "kind": "step", "seq": 5, "time": 1.0,
                                          **deep}).encode() + b"\n")  # fmt: skip
    with pytest.raises(LogFileError, match=r"line 6: the record nests deeper than 64 levels"):
        read_log(path)
    path.write_bytes(before)
    with SessionLog.open_for_resume(path) as log:
        with pytest.raises(LogFileError, match="nests deeper than 64"):
            log.event("deep", payload=json.loads("[" * 100 + "]" * 100))
    assert path.read_bytes() == before


def test_a_null_answer_needs_a_reason(log):
    size = log.path.stat().st_size
    with pytest.raises(LogFileError, match=r"answers \['b'\] are null but there is no"):
        log.questionnaire("train-1", 1, {"a": 3, "b": None})
    assert log.path.stat().st_size == size
    rec = log.questionnaire("train-1", 1, {"a": 3, "b": None}, missing_reason="not asked: x")
    assert rec["answers"] == {"a": 3, "b": None} and rec["missing_reason"] == "not asked: x"
    with pytest.raises(LogFileError, match="Likert answer"):
        log.questionnaire("train-1", 1, {"a": 0})


def test_positions_name_each_record_by_offset_and_digest(tmp_path):
    import hashlib

    path = written_log(tmp_path)
    data = path.read_bytes()
    lines = data.split(b"\n")[:-1]
    with SessionLog.open_for_resume(path) as log:
        for n in range(1, len(lines) + 1):
            pos = log.position(n)
            assert pos.offset == sum(len(x) + 1 for x in lines[:n])
            assert pos.digest == hashlib.sha256(lines[n - 1] + b"\n").hexdigest()
        assert log.position() == log.position(len(lines))
        rec = log.event("more")
        assert log.position().records == rec["seq"] + 1
        assert log.position().offset == path.stat().st_size
        with pytest.raises(LogFileError, match="no position 0"):
            log.position(0)


def test_resume_can_check_before_it_repairs_the_tail(tmp_path):
    path = written_log(tmp_path)
    with open(path, "ab") as fh:
        fh.write(b'{"schema": 1, "ki')
    before = path.read_bytes()
    with SessionLog.open_for_resume(path, repair_tail=False) as log:
        assert path.read_bytes() == before and log.next_seq == 5
        with pytest.raises(LogFileError, match="repair_tail"):
            log.event("too early")
        assert path.read_bytes() == before
        log.repair_tail()
        assert log.records[-1]["dropped_bytes"] == 17
    assert [r["seq"] for r in read_log(path)] == list(range(6))


@pytest.mark.parametrize("data", [b"", b'{"schema": 1, "kind": "hea'])
def test_an_unfinished_header_gets_one_advice_and_one_repair(tmp_path, data):
    path = tmp_path / "P7.jsonl"
    path.write_bytes(data)
    advice = unfinished_header(path)
    assert "--participant P7" in advice and "--repair" in advice and "no byte deleted" in advice
    with pytest.raises(LogFileError) as by_read:
        read_log(path)
    with pytest.raises(LogFileError) as by_resume:
        SessionLog.open_for_resume(path)
    assert str(by_read.value) == str(by_resume.value) == advice  # the same advice everywhere
    assert "--resume" not in advice
    moved = set_aside(path)
    assert not path.exists() and moved.parent == tmp_path
    assert moved.name.startswith("P7.jsonl.unusable-") and moved.read_bytes() == data
    SessionLog.create(path, participant="P7", condition="adapt").close()  # a fresh start
    with pytest.raises(LogFileError, match="nothing to repair: its header line is complete"):
        set_aside(path)
    assert moved.read_bytes() == data and unfinished_header(path) is None


@pytest.mark.slow
@pytest.mark.skipif(
    importlib.util.find_spec("mypy") is None,
    reason="mypy is not installed (pip install -e '.[dev]')",
)
def test_a_misspelt_field_is_a_type_error_for_writer_and_readers(tmp_path):
    """The records are typed (perturb_robot.team.records): a field name the schema does not have
    is a mypy error where a log is written and where one is read."""
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    snippet = tmp_path / "uses_the_log.py"
    snippet.write_text(
        textwrap.dedent(
            """
            from perturb_robot.team.log import SessionLog, read_log

            for r in read_log("x.jsonl"):
                if r["kind"] == "step":
                    print(r["sesion"])
                elif r["kind"] == "round":
                    print(r["team_reward"], r["phase"])


            def write(log: SessionLog) -> None:
                log.step(sesion="train-1")
            """
        )
    )
    proc = subprocess.run(
        [sys.executable, "-m", "mypy", "--config-file", str(root / "pyproject.toml"),
         "--cache-dir", str(tmp_path / "cache"), "--follow-imports=silent", str(snippet)],
        cwd=root, capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    out = proc.stdout
    assert proc.returncode == 1, out + proc.stderr
    assert 'TypedDict "StepRecord" has no key "sesion"' in out
    assert 'Unexpected keyword argument "sesion" for "step" of "SessionLog"' in out
    assert "team_reward" not in out  # the fields the schema has type-check


def test_every_field_of_the_schema_carries_its_check():
    """The record classes are the one table: a field with no check is refused at import."""
    from typing import Annotated, NotRequired, TypedDict

    from perturb_robot.team.records import NAT, field_checks

    # The functional form: real annotations (this module's are strings, __future__).
    fields = {"round": Annotated[int, NAT], "steps": NotRequired[Annotated[int, NAT]]}
    good = TypedDict("good", fields)  # type: ignore[misc]
    bad = TypedDict("bad", {"round": int})  # noqa: UP013
    assert field_checks(good) == (("round", NAT, True), ("steps", NAT, False))
    with pytest.raises(TypeError, match=r"bad.round: expected Annotated\[type, Check"):
        field_checks(bad)
