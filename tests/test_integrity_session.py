"""Issue 8, the participant session's rows: each row runs the real CLI
(``python -m perturb_robot ...`` in a subprocess) on a bad id, a foreign or older checkpoint, a
closed console, a disk that fills up, an unfinished header, a hardware questionnaire, a log line
of 100k ``[`` or an unknown condition — and asserts the exit status, ONE line on stderr naming
the bad value, and that no byte of any existing log changed (a resumed log only grows).

The logs a row starts from are made in process with a few thousand episodes (a resume runs with
the numbers of its log's header, so the CLI resumes them quickly).
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from perturb_robot.team.colearning import CONDITIONS, CoLearningConfig, offline_base
from perturb_robot.team.log import ABORTED, PARTICIPANT_ID_RULE, SessionLog, read_log
from perturb_robot.team.partners import RandomPartner, make_partner
from perturb_robot.team.session import SimulatedIO, run_session

ROOT = Path(__file__).resolve().parents[1]
SMALL = {"offline_episodes": 3000, "round_episodes": 2000, "decision_episodes": 50}
HW_REASON = "not asked: hardware session has no questionnaire device"
NEEDS_ESPEAK = pytest.mark.skipif(
    shutil.which("espeak-ng") is None, reason="espeak-ng (Debian) is not installed"
)


# --- helpers (the lead will unify them with tests/test_integrity.py's harness) ---------------


def cli(*argv: str, stdin=subprocess.DEVNULL, preexec=None, timeout: float = 600):
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.run(
        [sys.executable, "-m", "perturb_robot", *argv],
        stdin=stdin,
        capture_output=True,
        text=True,
        timeout=timeout,
        env=env,
        cwd=ROOT,  # `-m` puts the working directory first on sys.path: run the tree under test
        preexec_fn=preexec,
    )


def error_lines(stderr: str) -> list[str]:
    """stderr without the session's progress notes ("robot: ...")."""
    return [x for x in stderr.splitlines() if x.strip() and not x.startswith("robot: ")]


def snapshot(folder: Path) -> dict[Path, bytes]:
    return {p: p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


class Stop(BaseException):
    """Stands in for a kill mid-session."""


class StopAt(RandomPartner):
    def __init__(self, n: int) -> None:
        super().__init__()
        self.n = n

    def initiate(self, turn):
        self.n -= 1
        if self.n < 0:
            raise Stop
        return super().initiate(turn)


def killed_log(folder: Path, pid: str = "P1", at: int = 12, condition="perturbation-adapt"):
    """A session of ``pid`` stopped after ``at`` opened turns; its log path."""
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{pid}.jsonl"
    cfg = CoLearningConfig(condition=condition, **SMALL)
    with pytest.raises(Stop):
        run_session(pid, condition, SimulatedIO(StopAt(at)), path, cfg=cfg, base=BASE())
    return path


def finished_log(folder: Path, pid: str, condition: str) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{pid}.jsonl"
    cfg = CoLearningConfig(condition=condition, **SMALL)
    run_session(pid, condition, SimulatedIO(make_partner("random")), path, cfg=cfg, base=BASE())
    return path


_BASE: list = []


def BASE():
    if not _BASE:
        _BASE.append(offline_base(3000, seed=0))
    return _BASE[0]


def session(log_dir: Path, pid: str = "P1", *extra: str, condition="perturbation-adapt"):
    return ("session", "--participant", pid, "--condition", condition, "--log-dir",
            str(log_dir), *extra)  # fmt: skip


# --- the rows -------------------------------------------------------------------------------


@dataclass
class Row:
    """One row of issue 8's table: ``setup(tmp) -> argv`` builds the files, then the CLI runs.

    ``says``: strings the ONE stderr line must contain (none and rc 0: no stderr line at all);
    ``grows``: logs a successful row may append to (every other byte stays as it was);
    ``check(tmp, proc)``: what else must hold afterwards."""

    name: str
    setup: Callable[[Path], tuple]
    rc: int
    says: tuple[str, ...] = ()
    grows: tuple[str, ...] = ()
    check: Callable[[Path, subprocess.CompletedProcess], None] | None = None
    stdin: object = subprocess.DEVNULL
    preexec: Callable[[], None] | None = None
    marks: tuple = field(default_factory=tuple)


def setup_relative_id(tmp: Path) -> tuple:
    killed_log(tmp / "logs", "x")  # the log that logs/a/b/../../x.jsonl would reach
    return session(tmp / "logs" / "a" / "b", "../../x", "--partner", "random", "--quick")


def setup_absolute_id(tmp: Path) -> tuple:
    killed_log(tmp / "logs")
    return session(tmp / "logs", str(tmp / "logs" / "P1"), "--partner", "random", "--quick")


def no_new_files(tmp: Path, proc) -> None:
    names = sorted(p.name for p in tmp.rglob("*"))
    assert names == ["P1.jsonl", "P1.jsonl.robot.npz", "logs"] or names == [
        "logs", "x.jsonl", "x.jsonl.robot.npz"
    ], names  # fmt: skip


def setup_foreign_checkpoint(tmp: Path) -> tuple:
    other = finished_log(tmp / "other", "P2", "perturbation-q")
    path = killed_log(tmp / "logs")
    shutil.copy(other.parent / "P2.jsonl.robot.npz", path.parent / "P1.jsonl.robot.npz")
    return session(tmp / "logs", "P1", "--partner", "random", "--resume")


def setup_earlier_log_checkpoint(tmp: Path) -> tuple:
    earlier = killed_log(tmp / "earlier", at=4)
    path = killed_log(tmp / "logs", at=20)
    shutil.copy(earlier.parent / "P1.jsonl.robot.npz", path.parent / "P1.jsonl.robot.npz")
    return session(tmp / "logs", "P1", "--partner", "random", "--resume")


def setup_older_checkpoint(tmp: Path) -> tuple:
    path = killed_log(tmp / "logs", at=6)  # in practice-1
    ckpt = path.parent / "P1.jsonl.robot.npz"
    old = ckpt.read_bytes()
    cfg = CoLearningConfig(condition="perturbation-adapt", **SMALL)
    with pytest.raises(Stop):  # resumed, then stopped again rounds later
        run_session("P1", "perturbation-adapt", SimulatedIO(StopAt(14)), path, cfg=cfg,
                    base=BASE(), resume=True)  # fmt: skip
    ckpt.write_bytes(old)  # the checkpoint of the first stop is put back
    return session(tmp / "logs", "P1", "--partner", "random", "--resume")


def rolled_forward(tmp: Path, proc) -> None:
    records = read_log(tmp / "logs" / "P1.jsonl")
    starts = Counter((r["session"], r["round"]) for r in records if r.get("phase") == "start")
    ends = [r for r in records if r.get("phase") == "end"]
    assert max(starts.values()) == 1 and len(ends) == len(starts) == 11
    steps = Counter((r["session"], r["round"], r["step"]) for r in records if r["kind"] == "step")
    assert max(steps.values()) == 1
    last = [r for r in records if r["kind"] == "event"][-1]
    assert last["message"] == "session resumed" and last["replayed_rounds"] > 0
    for end in ends:  # reward sums agree with the end markers
        own = [r for r in records if r["kind"] == "step"
               and (r["session"], r["round"]) == (end["session"], end["round"])]  # fmt: skip
        assert end["team_reward"] == pytest.approx(sum(r["reward"] for r in own))


def setup_console_eof(tmp: Path) -> tuple:
    killed_log(tmp / "logs", "P9")  # another participant's log in the same folder
    return session(tmp / "logs", "K1", "--no-practice", "--quick", condition="procedural-q")


def aborted_at_once(tmp: Path, proc) -> None:
    records = read_log(tmp / "logs" / "K1.jsonl")
    assert [r["kind"] for r in records] == ["header", "event"]
    assert records[1]["message"] == ABORTED and "input closed" in records[1]["reason"]
    out = cli("analyze", str(tmp / "logs" / "K1.jsonl"))
    assert out.returncode == 0 and "incomplete=1" in out.stdout


def setup_console_eof_mid_session(tmp: Path) -> tuple:
    killed_log(tmp / "logs", at=12)
    return session(tmp / "logs", "P1", "--resume")


def aborted_mid_session(tmp: Path, proc) -> None:
    records = read_log(tmp / "logs" / "P1.jsonl")
    assert [r["message"] for r in records if r["kind"] == "event"][-2:] == [
        "session resumed", ABORTED
    ]  # fmt: skip
    out = cli("analyze", str(tmp / "logs" / "P1.jsonl"))
    assert out.returncode == 0 and "incomplete=1" in out.stdout


def setup_disk_full(tmp: Path) -> tuple:
    killed_log(tmp / "logs", at=8)
    return session(tmp / "logs", "P1", "--partner", "random", "--resume")


def file_size_limit() -> None:  # the checkpoint (3 MB) cannot be written; log lines can
    import resource

    resource.setrlimit(resource.RLIMIT_FSIZE, (2 << 20, 2 << 20))


def resumes_once_space_is_free(tmp: Path, proc) -> None:
    logs = tmp / "logs"
    assert not list(logs.glob("*.part"))
    records = read_log(logs / "P1.jsonl")  # valid
    assert records[-1]["message"].startswith("session stopped: the robot checkpoint")
    again = cli(*session(logs, "P1", "--partner", "random", "--resume"))
    assert again.returncode == 0 and error_lines(again.stderr) == [], again.stderr
    rolled = read_log(logs / "P1.jsonl")
    assert len([r for r in rolled if r.get("phase") == "end"]) == 11


def setup_unfinished_header(tmp: Path) -> tuple:
    (tmp / "logs").mkdir()
    (tmp / "logs" / "P1.jsonl").write_bytes(b'{"schema": 1, "kind": "hea')
    return session(tmp / "logs", "P1", "--partner", "random")


def one_advice_one_repair(tmp: Path, proc) -> None:
    logs = tmp / "logs"
    advice = error_lines(proc.stderr)[0].split("error: ", 1)[1]
    resumed = cli(*session(logs, "P1", "--partner", "random", "--resume"))
    assert resumed.returncode == 2
    assert error_lines(resumed.stderr)[0].split("error: ", 1)[1] == advice  # the same advice
    analyzed = cli("analyze", str(logs / "P1.jsonl"))
    assert analyzed.returncode == 2 and advice in analyzed.stderr
    repair = ["session", "--participant", "P1", "--log-dir", str(logs), "--repair"]
    assert " ".join(repair[:-1]).replace(str(logs), repr(str(logs))) in advice
    fixed = cli(*repair)
    assert fixed.returncode == 0 and error_lines(fixed.stderr) == []
    (moved,) = logs.glob("P1.jsonl.unusable-*")
    assert moved.read_bytes() == b'{"schema": 1, "kind": "hea' and str(moved) in fixed.stdout
    assert not (logs / "P1.jsonl").exists()


def setup_hardware(tmp: Path) -> tuple:
    killed_log(tmp / "logs", "P9")
    return session(tmp / "logs", "R1", "--io", "hardware", "--port", "emulator", "--partner",
                   "rational", "--quick", "--no-practice", condition="procedural-q")  # fmt: skip


def null_answers_with_reason(tmp: Path, proc) -> None:
    qs = [r for r in read_log(tmp / "logs" / "R1.jsonl") if r["kind"] == "questionnaire"]
    assert len(qs) == 7  # 6 between rounds, the post-experiment block after the tests
    assert all(set(q["answers"].values()) == {None} for q in qs)
    assert all(q["missing_reason"] == HW_REASON for q in qs)
    out = cli("analyze", str(tmp / "logs" / "R1.jsonl"))
    assert (
        out.returncode == 0 and f"35 of 35 Likert answers missing ({HW_REASON}: 35)" in out.stdout
    )


def setup_deep_json(tmp: Path) -> tuple:
    (tmp / "logs").mkdir()
    path = tmp / "logs" / "D1.jsonl"
    SessionLog.create(path, participant="D1", condition="procedural-q").close()
    with open(path, "ab") as fh:
        fh.write(b"[" * 100_000 + b"\n")
    return ("analyze", str(path))


def setup_unknown_condition(tmp: Path) -> tuple:
    (tmp / "logs").mkdir()
    finished_log(tmp / "logs", "P1", "procedural-q")
    path = tmp / "logs" / "T1.jsonl"
    with SessionLog.create(path, participant="T1", condition="telepathy") as log:
        log.event("no robot can read minds")
    return ("analyze", str(tmp / "logs"))


def setup_session_unknown_condition(tmp: Path) -> tuple:
    killed_log(tmp / "logs", "P9")
    return session(tmp / "logs", "P1", "--partner", "random", condition="telepathy")


def setup_log_dir_a_file(tmp: Path) -> tuple:
    killed_log(tmp / "logs", "P9")
    return session(tmp / "logs" / "P9.jsonl", "P1", "--partner", "random")


def nothing_new(tmp: Path, proc) -> None:
    assert sorted(p.name for p in (tmp / "logs").iterdir()) == ["P9.jsonl", "P9.jsonl.robot.npz"]


ROWS = [
    Row("session --participant ../../x", setup_relative_id, 2,
        ("'../../x'", PARTICIPANT_ID_RULE), check=no_new_files),
    Row("session --participant /absolute/id", setup_absolute_id, 2,
        ("/logs/P1'", PARTICIPANT_ID_RULE), check=no_new_files),
    Row("--resume with another participant's checkpoint", setup_foreign_checkpoint, 2,
        ("participant 'P1'", "participant 'P2' (perturbation-q)", "P1.jsonl.robot.npz")),
    Row("--resume with the checkpoint of an earlier log of the same id",
        setup_earlier_log_checkpoint, 2, ("of another log", "P1.jsonl.robot.npz")),
    Row("--resume with an older checkpoint of the same log", setup_older_checkpoint, 0,
        grows=("logs/P1.jsonl",), check=rolled_forward),
    Row("console session with stdin closed", setup_console_eof, 3,
        ("aborted: input closed", "--resume"), grows=("logs/K1.jsonl",), check=aborted_at_once),
    Row("console closed in the middle of a resumed session", setup_console_eof_mid_session, 3,
        ("aborted: input closed", "--resume"), grows=("logs/P1.jsonl",),
        check=aborted_mid_session),
    Row("disk full (file size limit) during a checkpoint", setup_disk_full, 2,
        ("cannot write the robot checkpoint", "File too large", "no .part", "--resume"),
        grows=("logs/P1.jsonl",), check=resumes_once_space_is_free, preexec=file_size_limit),
    Row("a log whose header was never completely written", setup_unfinished_header, 2,
        ("no complete header line (26 bytes)", "--repair", "no byte deleted"),
        check=one_advice_one_repair),
    Row("hardware session questionnaire", setup_hardware, 0, grows=("logs/R1.jsonl",),
        check=null_answers_with_reason, marks=(NEEDS_ESPEAK,)),
    Row("session --condition telepathy", setup_session_unknown_condition, 2,
        ("'telepathy'", ", ".join(CONDITIONS)), check=nothing_new),
    Row("session --log-dir onto a log file", setup_log_dir_a_file, 2,
        ("--log-dir", "P9.jsonl' is a file, not a folder"), check=nothing_new),
    Row("analyze a line of 100k '['", setup_deep_json, 2,
        ("D1.jsonl: line 2: JSON nested too deeply",)),
    Row("analyze an unknown condition", setup_unknown_condition, 2,
        ("T1.jsonl", "condition 'telepathy'", ", ".join(CONDITIONS))),
]  # fmt: skip


@pytest.mark.parametrize("row", [pytest.param(r, id=r.name, marks=r.marks) for r in ROWS])
def test_row(row: Row, tmp_path: Path) -> None:
    argv = row.setup(tmp_path)
    before = snapshot(tmp_path)
    proc = cli(*argv, stdin=row.stdin, preexec=row.preexec)
    assert proc.returncode == row.rc, proc.stderr[-3000:]
    lines = error_lines(proc.stderr)
    if row.says:
        assert len(lines) == 1, proc.stderr[-3000:]
        for text in row.says:
            assert text in lines[0], (text, lines[0])
    else:
        assert lines == [], proc.stderr[-3000:]
    after = snapshot(tmp_path)
    for p, data in before.items():  # no byte of an existing file changed
        rel = p.relative_to(tmp_path).as_posix()
        if rel in row.grows:
            assert after[p].startswith(data[: data.rfind(b"\n") + 1]), rel
        elif rel.removesuffix(".robot.npz") not in row.grows:  # (its log's checkpoint moves on)
            assert after.get(p) == data, rel
    if row.check:
        row.check(tmp_path, proc)
