"""The participant log: one append-only JSONL file per participant that loses nothing.

Line 1 is a ``"header"`` record; every later line is one ``"step"``, ``"round"``,
``"questionnaire"`` or ``"event"`` record, each a typed record of
:mod:`perturb_robot.team.records` (the schema: types and checks in one table). Every record
carries ``schema``, ``kind``, ``seq`` (0, 1, 2, ... with no gaps) and ``time`` (unix seconds).
:class:`SessionLog` validates a record, writes it with one ``write`` and ``fsync``-s it before
:meth:`SessionLog.append` returns, so a record that was returned is on disk. A kill during a
write leaves at most one last line without its newline: :func:`read_log` refuses such a file (and
any malformed line, naming it), and :meth:`SessionLog.open_for_resume` repairs it, keeping the
dropped bytes in an ``"event"``.

A participant id is a name, not a path (:data:`PARTICIPANT_ID_RULE`). A log whose header line was
never completely written (the process stopped while creating it) holds nothing to resume:
:func:`set_aside` moves it to a timestamped name without deleting a byte
(``perturb-robot session --participant ID --repair``). Every record's line has a digest
(:meth:`SessionLog.position`), so a robot checkpoint can name the exact log state it reflects.
"""

from __future__ import annotations

import copy
import hashlib
import json
import os
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from time import time
from typing import IO, Any, Unpack, cast

from perturb_robot import __version__
from perturb_robot.errors import InvalidParameterError, LogFileError
from perturb_robot.team.records import (
    DECIDERS,
    INITIATORS,
    MESSAGE_TYPES,
    PARTICIPANT_ID_RULE,
    PHASES,
    POST_SESSION,
    RECORD_FIELDS,
    RECORD_KINDS,
    SCHEMA_VERSION,
    SENDERS,
    Common,
    EventRecord,
    HeaderRecord,
    QuestionnaireRecord,
    Record,
    RoundRecord,
    StepFields,
    StepRecord,
    field_checks,
    is_participant,
)

try:
    import fcntl
except ImportError:  # pragma: no cover - not POSIX: no advisory lock
    fcntl = None  # type: ignore[assignment]  # the lock is skipped where fcntl is None

__all__ = [
    "ABORTED",
    "DECIDERS",
    "INITIATORS",
    "MAX_DEPTH",
    "MESSAGE_TYPES",
    "PARTICIPANT_ID_RULE",
    "PHASES",
    "POST_SESSION",
    "RECORD_KINDS",
    "RESUMED",
    "SCHEMA_VERSION",
    "SENDERS",
    "LogPosition",
    "Record",
    "SessionLog",
    "case_twin",
    "case_twin_message",
    "check_participant_id",
    "fsync_dir",
    "header_of",
    "read_log",
    "read_logs",
    "set_aside",
    "unfinished_header",
    "validate_record",
]

RESERVED = ("schema", "kind", "seq", "time")
#: The ``message`` of the events the session engine writes (and resume and analysis read).
RESUMED = "session resumed"
ABORTED = "session aborted"
#: How deeply a record's JSON may nest (real records nest 4 levels; 100k ``[`` is not a record).
MAX_DEPTH = 64
#: Logs and checkpoints are created rw-r--r-- (less where the umask says so).
FILE_MODE = 0o644

Position = tuple[str, int, int]


def check_participant_id(participant: Any) -> str:
    """Return ``participant`` if it is a valid id (:data:`PARTICIPANT_ID_RULE`), else raise."""
    if not is_participant(participant):
        raise InvalidParameterError(
            f"participant id {_show(participant)} is not a name: expected {PARTICIPANT_ID_RULE}"
        )
    return participant


def case_twin(path: str | os.PathLike) -> Path | None:
    """Another log beside ``path`` whose name differs from it only in letter case
    (``P01.jsonl`` for ``p01.jsonl``), or None. Such ids are one participant to a person and one
    file on macOS and Windows, so a new log is never created beside one."""
    path = Path(path)
    try:
        names = sorted(os.listdir(path.parent))
    except OSError:  # no folder yet: no twin
        return None
    want = path.name.lower()
    for name in names:
        if name != path.name and name.lower() == want:
            return path.with_name(name)
    return None


def case_twin_message(path: str | os.PathLike, twin: Path) -> str:
    """One line refusing the id of ``path`` because of its twin ``twin`` (:func:`case_twin`)."""
    new, old = Path(path).name.removesuffix(".jsonl"), twin.name.removesuffix(".jsonl")
    return (
        f"participant id {new!r} and the existing {old!r} ({twin}) differ only in letter case: "
        f"they are one participant to a person and one file on macOS and Windows; continue "
        f"{old!r} (--resume) or choose another id"
    )


def _depth_exceeds(v: Any, limit: int) -> bool:
    """Whether ``v`` nests lists/objects deeper than ``limit`` (iterative: no recursion)."""
    stack = [(v, 1)]
    while stack:
        x, d = stack.pop()
        if isinstance(x, dict | list):
            if d > limit:
                return True
            stack.extend((y, d + 1) for y in (x.values() if isinstance(x, dict) else x))
    return False


def _choices(options: Sequence[str]) -> str:
    return " or ".join(repr(o) for o in options)


#: kind -> ((field, check, required), ...): read from the record classes of
#: :mod:`perturb_robot.team.records`, the one schema.
_COMMON = field_checks(Common)
_FIELDS = {kind: field_checks(cls) for kind, cls in RECORD_FIELDS.items()}


def _show(v: Any, limit: int = 80) -> str:
    """repr(v), its middle elided past `limit` characters (the head and the tail both name it)."""
    text = repr(v)
    if len(text) <= limit:
        return text
    head = (limit - 3) // 2
    return text[:head] + "..." + text[-(limit - 3 - head) :]


def validate_record(rec: Any, line: int | None = None) -> Record:
    """Check ``rec`` against the schema for its kind; return it, or raise :class:`LogFileError`.

    ``line`` (1-based), when given, is named in the message. Extra keys are allowed.
    """
    at = f"line {line}: " if line is not None else ""
    if not isinstance(rec, dict):
        raise LogFileError(f"{at}a record must be a JSON object, got {_show(rec)}")
    schema = rec.get("schema", "<missing>")
    if not isinstance(schema, int) or isinstance(schema, bool) or schema != SCHEMA_VERSION:
        raise LogFileError(
            f"{at}field 'schema' is {_show(schema)}; this perturb-robot reads schema "
            f"{SCHEMA_VERSION}"
        )
    if _depth_exceeds(rec, MAX_DEPTH):
        raise LogFileError(f"{at}the record nests deeper than {MAX_DEPTH} levels: not a log record")
    kind = rec.get("kind", "<missing>")
    if kind not in RECORD_KINDS:
        raise LogFileError(f"{at}field 'kind' is {_show(kind)}: expected {_choices(RECORD_KINDS)}")
    at = f"{at}{kind} record: "
    for name, check, required in (*_COMMON, *_FIELDS[kind]):
        if name not in rec:
            if required:
                raise LogFileError(f"{at}missing required field {name!r} ({check.expected})")
            continue
        if not check.test(rec[name]):
            raise LogFileError(
                f"{at}field {name!r} must be {check.expected}, got {_show(rec[name])}"
            )
    if kind == "step":
        if len(rec["next_state"]) != len(rec["state"]):
            raise LogFileError(
                f"{at}field 'next_state' has {len(rec['next_state'])} entries but 'state' has "
                f"{len(rec['state'])}: expected the same number of fires"
            )
        for i, msg in enumerate(rec["messages"]):
            _check_message(msg, f"{at}field 'messages[{i}]'")
    if kind == "questionnaire":
        unanswered = sorted(k for k, v in rec["answers"].items() if v is None)
        if unanswered and "missing_reason" not in rec:
            raise LogFileError(
                f"{at}answers {unanswered} are null but there is no 'missing_reason': a missing "
                "answer must say why it is missing (e.g. 'not asked: ...')"
            )
    return cast(Record, rec)


def _check_message(msg: Any, at: str) -> None:
    expected = f"{{'sender': {_choices(SENDERS)}, 'type': {_choices(MESSAGE_TYPES)}, 'text': str}}"
    if not isinstance(msg, dict):
        raise LogFileError(f"{at} must be an object {expected}, got {_show(msg)}")
    for key, ok in (
        ("sender", msg.get("sender") in SENDERS),
        ("type", msg.get("type") in MESSAGE_TYPES),
        ("text", isinstance(msg.get("text"), str)),
    ):
        if not ok:
            got = _show(msg[key]) if key in msg else "nothing"
            raise LogFileError(f"{at}: key {key!r} is {got}; a message must be {expected}")


# --- encoding and reading -------------------------------------------------------------------


def _jsonable(obj: Any) -> Any:
    """Let numpy arrays and scalars (anything with ``tolist``) into a record as plain JSON."""
    if hasattr(obj, "tolist"):
        return obj.tolist()
    raise TypeError(f"a {type(obj).__name__} is not JSON serializable")


def _encode(kind: str, seq: int, fields: Mapping[str, Any]) -> tuple[bytes, Record]:
    """Build, serialize and validate one record: its line (with newline) and the parsed record.

    The record is validated as it will be read back (tuples become lists, numpy values plain).
    """
    clash = sorted(set(fields) & set(RESERVED))
    if clash:
        raise LogFileError(f"{kind} record: {clash} are set by the log itself; leave them out")
    rec = {"schema": SCHEMA_VERSION, "kind": kind, "seq": seq, "time": time(), **fields}
    try:
        text = json.dumps(rec, default=_jsonable, allow_nan=False)
    except (TypeError, ValueError, RecursionError) as exc:  # NaN/inf, unserializable, cycles
        raise LogFileError(f"{kind} record cannot be written as strict JSON: {exc}") from exc
    parsed = validate_record(json.loads(text))
    return (text + "\n").encode(), parsed


def _reject_constant(name: str) -> Any:
    raise ValueError(f"non-standard JSON constant {name}")


def _digest(line: bytes) -> str:
    """The digest that names one record: sha256 of its line's bytes (newline included)."""
    return hashlib.sha256(line).hexdigest()


@dataclass(frozen=True)
class LogPosition:
    """A log state: its first ``records`` records, ``offset`` bytes, the last one's ``digest``."""

    records: int
    offset: int
    digest: str


def _parse(data: bytes, path: Path) -> tuple[list[Record], list[int], list[str]]:
    """Validate every newline-terminated line of ``data``: the records, each one's end offset and
    digest. Bytes after the last newline (an incomplete last line) are not parsed: the caller
    decides."""
    lines = data.split(b"\n")
    lines.pop()  # b"" when the data ends with a newline, else the incomplete last line
    records: list[Record] = []
    ends: list[int] = []
    digests: list[str] = []
    end = 0
    for number, raw in enumerate(lines, 1):
        try:
            rec = json.loads(raw.decode("utf-8"), parse_constant=_reject_constant)
        except (UnicodeDecodeError, ValueError) as exc:
            raise LogFileError(
                f"{path}: line {number}: not a valid JSON record ({exc}): {_show(raw)}"
            ) from exc
        except RecursionError:
            raise LogFileError(
                f"{path}: line {number}: JSON nested too deeply to be a log record (at most "
                f"{MAX_DEPTH} levels): {_show(raw)}"
            ) from None
        try:
            rec = validate_record(rec, number)
        except LogFileError as exc:
            raise LogFileError(f"{path}: {exc}") from None
        if number == 1 and rec["kind"] != "header":
            raise LogFileError(
                f"{path}: line 1: the first record must be the 'header', got kind {rec['kind']!r}"
            )
        if number > 1 and rec["kind"] == "header":
            raise LogFileError(f"{path}: line {number}: a second 'header'; only line 1 may be one")
        if rec["seq"] != len(records):
            raise LogFileError(
                f"{path}: line {number}: seq {rec['seq']} is not consecutive: expected "
                f"{len(records)}"
            )
        records.append(rec)
        end += len(raw) + 1
        ends.append(end)
        digests.append(_digest(raw + b"\n"))
    return records, ends, digests


def _repair_hint(path: Path) -> str:
    name = path.name.removesuffix(".jsonl")
    if path.name.endswith(".jsonl") and is_participant(name):
        return (
            f"`perturb-robot session --participant {name} --log-dir {str(path.parent)!r} "
            "--repair` moves it aside"
        )
    return "move it aside"


def unfinished_header(path: str | os.PathLike, data: bytes | None = None) -> str | None:
    """The one piece of advice for a log whose header line was never completely written (an
    empty file, or one partial line): ``None`` when the file has a complete first line."""
    path = Path(path)
    data = _read_bytes(path) if data is None else data
    if b"\n" in data:
        return None
    return (
        f"{path}: the log has no complete header line ({len(data)} bytes"
        f"{', empty' if not data else ''}): the session stopped "
        "while creating it, so there is nothing to resume or analyze; "
        f"{_repair_hint(path)} (renamed to {path.name}.unusable-<UTC time>, no byte deleted), "
        "then start the session again"
    )


def set_aside(path: str | os.PathLike) -> Path:
    """Rename a log with no complete header line (see :func:`unfinished_header`) to
    ``<name>.unusable-<UTC time>`` in its folder, byte for byte; refuse any other log."""
    path = Path(path)
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW)
    except FileNotFoundError:
        raise LogFileError(f"{path}: no such log file to repair") from None
    except OSError as exc:
        raise LogFileError(f"{path}: cannot open the log to repair it ({exc})") from exc
    with os.fdopen(fd, "rb") as fh:
        _lock(fh, path)
        data = fh.read()
        if b"\n" in data:
            n = data.count(b"\n")
            raise LogFileError(
                f"{path}: nothing to repair: its header line is complete ({n} complete lines); "
                "--repair only sets aside a log whose header was never completely written"
            )
        stamp = datetime.now(UTC).strftime("%Y%m%dT%H%M%S.%fZ")
        target = path.with_name(f"{path.name}.unusable-{stamp}")
        try:
            os.link(path, target)  # never replaces an existing file
            os.unlink(path)
        except OSError as exc:
            raise LogFileError(f"{path}: cannot move it aside to {target} ({exc})") from exc
    fsync_dir(path.parent)
    return target


def _read_bytes(path: Path) -> bytes:
    try:
        return path.read_bytes()
    except FileNotFoundError:
        raise LogFileError(f"{path}: no such log file") from None
    except OSError as exc:
        raise LogFileError(f"{path}: cannot read the log file ({exc})") from exc


def read_log(path: str | os.PathLike) -> list[Record]:
    """Read and validate every record of a log file; any bad or incomplete line is an error.

    Use this for analysis. An incomplete last line (a write interrupted by a kill) is refused
    too; :meth:`SessionLog.open_for_resume` (the session's ``--resume``) repairs it.
    """
    path = Path(path)
    data = _read_bytes(path)
    advice = unfinished_header(path, data)
    if advice:
        raise LogFileError(advice)
    records, ends, _ = _parse(data, path)
    end = ends[-1]
    if end < len(data):
        raise LogFileError(
            f"{path}: line {len(records) + 1}: incomplete last line ({len(data) - end} bytes "
            "with no newline): it looks like an interrupted write (the process was killed "
            "while writing); resuming the session (--resume, SessionLog.open_for_resume) "
            "repairs it"
        )
    return records


def header_of(records: Sequence[Record]) -> HeaderRecord:
    """The header of a log's records (line 1, as :func:`read_log` checked)."""
    first = records[0]
    if first["kind"] != "header":
        raise LogFileError(f"the first record must be the 'header', got kind {first['kind']!r}")
    return first


def read_logs(paths: Iterable[str | os.PathLike]) -> dict[str, list[Record]]:
    """Read several log files, keyed by participant id; one file per participant."""
    logs: dict[str, list[Record]] = {}
    where: dict[str, Path] = {}
    for p in paths:
        records = read_log(p)
        pid = header_of(records)["participant"]
        if pid in logs:
            raise LogFileError(
                f"participant {pid!r} has two log files, {str(where[pid])!r} and {str(p)!r}: "
                "expected one file per participant"
            )
        logs[pid], where[pid] = records, Path(p)
    return logs


# --- the writer -----------------------------------------------------------------------------


def _lock(fh: IO[bytes], path: Path) -> None:
    """Take an exclusive advisory lock so two processes never append to one log (POSIX only)."""
    if fcntl is None:  # pragma: no cover
        return
    try:
        fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        raise LogFileError(
            f"{path}: the log is already open for writing (by another process or another "
            "SessionLog); close that one first"
        ) from None


_NOFOLLOW = getattr(os, "O_NOFOLLOW", 0)
_EXCL = os.O_EXCL | _NOFOLLOW


def fsync_dir(directory: Path) -> None:
    """Make a new file's directory entry durable (skipped where directories cannot be opened)."""
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:  # pragma: no cover - e.g. Windows
        return
    try:
        os.fsync(fd)
    except OSError:  # pragma: no cover - some filesystems refuse fsync on a directory
        pass
    finally:
        os.close(fd)


class SessionLog:
    """An open participant log. Make one with :meth:`create` or :meth:`open_for_resume`."""

    def __init__(
        self,
        path: Path,
        fh: IO[bytes],
        records: list[Record],
        ends: list[int],
        digests: list[str],
        tail: bytes = b"",
    ) -> None:
        self._path = path
        self._fh: IO[bytes] | None = fh
        self._records = records
        self._ends = ends
        self._digests = digests
        self._size = ends[-1] if ends else 0
        self._tail = tail  # an incomplete last line not yet repaired (see repair_tail)
        self._broken = False

    # construction

    @classmethod
    def create(
        cls,
        path: str | os.PathLike,
        *,
        participant: str,
        condition: str,
        config: Mapping[str, Any] | None = None,
    ) -> SessionLog:
        """Create a NEW log file at ``path`` (mode 0644) and write its header; an existing file
        (or a symlink) is refused. ``participant`` must be a valid id (:data:`PARTICIPANT_ID_RULE`).
        """
        path = Path(path)
        twin = case_twin(path)
        if twin is not None:
            raise LogFileError(case_twin_message(path, twin))
        fields = {
            "participant": participant,
            "condition": condition,
            "created": datetime.now(UTC).isoformat(timespec="seconds"),
            "package_version": __version__,
            "config": dict(config) if config is not None else {},
        }
        data, header = _encode("header", 0, fields)  # a bad header creates no file
        path.parent.mkdir(parents=True, exist_ok=True)
        try:
            fh = open(path, "ab", buffering=0, opener=lambda p, f: os.open(p, f | _EXCL, FILE_MODE))
        except FileExistsError:
            raise LogFileError(
                f"{path}: a log file already exists there; refusing to overwrite a "
                "participant's data (SessionLog.open_for_resume continues it)"
            ) from None
        log = cls(path, fh, [], [], [])
        try:
            _lock(fh, path)
            log._write(data, header)
        except BaseException:
            log.close()
            if path.stat().st_size == 0:  # our own empty file: leave no trace
                path.unlink()
            raise
        fsync_dir(path.parent)
        return log

    @classmethod
    def open_for_resume(cls, path: str | os.PathLike, *, repair_tail: bool = True) -> SessionLog:
        """Open an existing log to append to, validating every line first.

        An incomplete last line (no newline: the record being written when the process was
        killed) is truncated away and an ``"event"`` records it, with ``dropped_bytes`` and the
        dropped text. ``seq`` continues from the last record. With ``repair_tail=False`` nothing
        is changed yet: check what you need, then call :meth:`repair_tail` before appending.
        """
        path = Path(path)
        try:  # mode "ab" without O_CREAT: never conjure an empty log; never follow a symlink
            fh = open(
                path, "ab", buffering=0, opener=lambda p, f: os.open(p, f & ~os.O_CREAT | _NOFOLLOW)
            )
        except FileNotFoundError:
            raise LogFileError(
                f"{path}: no such log file to resume (SessionLog.create starts a new one)"
            ) from None
        except OSError as exc:
            raise LogFileError(f"{path}: cannot open the log to resume it ({exc})") from exc
        try:
            _lock(fh, path)
            data = _read_bytes(path)
            advice = unfinished_header(path, data)
            if advice:
                raise LogFileError(advice)
            records, ends, digests = _parse(data, path)
            log = cls(path, fh, records, ends, digests, data[ends[-1] :])
            if repair_tail:
                log.repair_tail()
        except BaseException:
            fh.close()
            raise
        return log

    def repair_tail(self) -> None:
        """Cut an incomplete last line away and log an ``"event"`` keeping its bytes."""
        if not self._tail or self._fh is None:
            return
        tail = self._tail
        os.ftruncate(self._fh.fileno(), self._size)
        os.fsync(self._fh.fileno())
        self._tail = b""
        self.event(
            "resume: dropped an incomplete last line "
            f"({len(tail)} bytes, no newline) left by an interrupted write",
            dropped_bytes=len(tail),
            dropped_text=tail.decode("utf-8", "replace"),
        )

    # writing

    def append(self, kind: str, **fields: Any) -> Record:
        """Validate and durably write one record (``schema``/``kind``/``seq``/``time`` added).

        Returns the record as it will be read back. Nothing is written if validation fails.
        """
        if kind == "header":
            raise LogFileError("kind 'header' is written by SessionLog.create only")
        if kind not in RECORD_KINDS:
            raise LogFileError(f"field 'kind' is {_show(kind)}: expected {_choices(RECORD_KINDS)}")
        data, rec = _encode(kind, len(self._records), fields)
        self._write(data, rec)
        return copy.deepcopy(rec)

    def step(self, **fields: Unpack[StepFields]) -> StepRecord:
        """Append a ``"step"`` record (:class:`~perturb_robot.team.records.StepFields`; further
        keys, such as what a participant reports, are written as given)."""
        return cast(StepRecord, self.append("step", **fields))

    def round_marker(
        self,
        session: str,
        round: int,
        phase: str,
        task: Sequence[int],
        *,
        model: Sequence[int] | None = None,
        variant: int | None = None,
        steps: int | None = None,
        team_reward: float | None = None,
    ) -> RoundRecord:
        """Append a ``"round"`` record marking the ``phase`` ("start"/"end") of a round
        (:class:`~perturb_robot.team.records.RoundFields`; a field left None is left out)."""
        optional = {"model": model, "variant": variant, "steps": steps, "team_reward": team_reward}
        fields = {k: v for k, v in optional.items() if v is not None}
        rec = self.append("round", session=session, round=round, phase=phase, task=task, **fields)
        return cast(RoundRecord, rec)

    def questionnaire(
        self,
        session: str,
        round: int,
        answers: Mapping[str, int | None],
        *,
        missing_reason: str | None = None,
    ) -> QuestionnaireRecord:
        """Append a ``"questionnaire"`` record: Likert ``answers`` (statement -> 1..5, or None
        for one not answered, with ``missing_reason`` saying why)."""
        extra = {} if missing_reason is None else {"missing_reason": missing_reason}
        rec = self.append("questionnaire", session=session, round=round, answers=answers, **extra)
        return cast(QuestionnaireRecord, rec)

    def event(self, message: str, **extra: Any) -> EventRecord:
        """Append a free-form ``"event"`` note (timeout, resume, error, ...)."""
        return cast(EventRecord, self.append("event", message=message, **extra))

    def _write(self, data: bytes, rec: Record) -> None:
        if self._fh is None:
            raise LogFileError(f"{self._path}: the log is closed")
        if self._tail:
            raise LogFileError(
                f"{self._path}: the log ends with an incomplete line; repair_tail() first"
            )
        if self._broken:
            raise LogFileError(
                f"{self._path}: an earlier write failed and could not be rolled back; "
                "reopen with SessionLog.open_for_resume"
            )
        try:
            written = self._fh.write(data)
            if written != len(data):
                raise OSError(f"short write: {written} of {len(data)} bytes")
            self._fh.flush()
            os.fsync(self._fh.fileno())
        except BaseException as exc:
            self._rollback()
            if not isinstance(exc, OSError):
                raise
            left = "may end with a partial line" if self._broken else "is as it was before"
            raise LogFileError(
                f"{self._path}: could not write record seq {rec['seq']} ({exc}); the file {left}"
            ) from exc
        self._size += len(data)
        self._records.append(rec)
        self._ends.append(self._size)
        self._digests.append(_digest(data))

    def _rollback(self) -> None:
        """Cut the file back to its last complete record after a failed write."""
        assert self._fh is not None  # only _write calls this, on an open log
        try:
            os.ftruncate(self._fh.fileno(), self._size)
        except OSError:
            self._broken = True
            return
        try:
            os.fsync(self._fh.fileno())
        except OSError:  # best effort: readers already see the cut file
            pass

    # reading back

    @property
    def path(self) -> Path:
        return self._path

    @property
    def records(self) -> list[Record]:
        """A copy of every record so far, header first."""
        return copy.deepcopy(self._records)

    @property
    def header(self) -> HeaderRecord:
        return copy.deepcopy(header_of(self._records))

    @property
    def participant(self) -> str:
        return header_of(self._records)["participant"]

    @property
    def condition(self) -> str:
        return header_of(self._records)["condition"]

    @property
    def next_seq(self) -> int:
        return len(self._records)

    def position(self, records: int | None = None) -> LogPosition:
        """The log state made of its first ``records`` records (default: all of them so far)."""
        n = len(self._records) if records is None else records
        if not 1 <= n <= len(self._records):
            raise LogFileError(f"{self._path}: no position {n}: the log has {len(self._records)}")
        return LogPosition(n, self._ends[n - 1], self._digests[n - 1])

    def last_position(self) -> Position | None:
        """``(session, round, step)`` of the last step record, or None before the first step."""
        for rec in reversed(self._records):
            if rec["kind"] == "step":
                return rec["session"], rec["round"], rec["step"]
        return None

    def completed_rounds(self) -> list[tuple[str, int]]:
        """``(session, round)`` of every round with an ``"end"`` marker, in log order."""
        return [
            (r["session"], r["round"])
            for r in self._records
            if r["kind"] == "round" and r["phase"] == "end"
        ]

    def completed_steps(self, session: str, round: int) -> list[StepRecord]:
        """The step records logged for ``(session, round)``, in log order."""
        return [
            copy.deepcopy(r)
            for r in self._records
            if r["kind"] == "step" and r["session"] == session and r["round"] == round
        ]

    # lifetime

    @property
    def closed(self) -> bool:
        return self._fh is None

    def close(self) -> None:
        """Close the file (and release its lock); every record is already on disk."""
        if self._fh is not None:
            fh, self._fh = self._fh, None
            fh.close()

    def __enter__(self) -> SessionLog:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        state = "closed" if self.closed else "open"
        return f"SessionLog({str(self._path)!r}, {len(self._records)} records, {state})"
