"""The study station: participants, their conditions, their running sessions and their logs.

One :class:`Station` per log directory. The experimenter creates participants (a validated id,
a condition by counterbalanced assignment or by hand); each gets an unguessable page link. A
participant's session runs the same engine as ``perturb-robot session``
(:func:`~perturb_robot.team.session.run_session`) in its own thread, with the browser as the
participant, and writes the same log, ``LOG_DIR/ID.jsonl``. The log is the truth: starting a
participant whose log exists resumes it, and a station started on a directory with unfinished
logs resumes each of them (each waits, at the step it was on, until its page reconnects).

The registry ``LOG_DIR/station.json`` holds only what the station itself made: ids, conditions,
link secrets, seeds. Nothing a participant types ever becomes a path.
"""

from __future__ import annotations

import json
import os
import secrets
import threading
import time
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from perturb_robot.errors import InvalidParameterError, LogFileError, PerturbRobotError
from perturb_robot.outputs import check_output_dir, write_atomic
from perturb_robot.team.colearning import CONDITIONS, CoLearningConfig
from perturb_robot.team.log import (
    POST_SESSION,
    case_twin,
    case_twin_message,
    check_participant_id,
    header_of,
    read_log,
)
from perturb_robot.team.session import (
    config_from_dict,
    participant_log_path,
    run_session,
    schedule,
)
from perturb_robot.web.channel import Channel, SessionStopped
from perturb_robot.web.live import LiveFrames
from perturb_robot.web.participant import BrowserIO

REGISTRY = "station.json"
LOCK = ".station.lock"
#: What can embody a browser session: nothing (the abstract task), the MuJoCo table, or the
#: hardware board (lights, the person's button presses; the page is then the tablet beside it).
EMBODIMENTS = ("none", "tabletop", "hardware")
#: What the registry keeps of each participant (made by the station, never typed by them).
PERSISTED = ("participant", "condition", "secret", "seed", "created", "assignment", "speech")


@dataclass
class Entry:
    """One participant as the station knows them."""

    participant: str
    condition: str
    secret: str
    seed: int
    created: str
    assignment: str  # "counterbalanced" or "manual"
    speech: bool = False  # the page may send microphone audio (recognized, then confirmed)
    state: str = "created"  # created | running | complete | stopped | error
    error: str | None = None
    channel: Channel = field(default_factory=Channel, repr=False)
    live: LiveFrames | None = field(default=None, repr=False)
    thread: threading.Thread | None = field(default=None, repr=False)

    def record(self) -> dict:
        return {k: getattr(self, k) for k in PERSISTED}


def log_complete(path: Path) -> bool:
    """Whether a participant log holds the end of every round of its schedule (and the
    post-experiment questionnaire, when its session asks one)."""
    recs = read_log(path)
    header = header_of(recs)
    cfg = header.get("config", {})
    colearning = config_from_dict(cfg["colearning"]) if "colearning" in cfg else None
    rounds = schedule(header["condition"], colearning or CoLearningConfig(header["condition"]),
                      cfg.get("practice", True))  # fmt: skip
    ended = {
        (r["session"], r["round"]) for r in recs if r["kind"] == "round" and r["phase"] == "end"
    }
    asked = any(r["kind"] == "questionnaire" and r["session"] == POST_SESSION for r in recs)
    post_due = bool(cfg.get("post_questionnaire")) and not asked
    return all((r.session, r.round) in ended for r in rounds) and not post_due


class Station:
    """Participants, sessions and logs under one log directory (see module docstring)."""

    def __init__(
        self,
        log_dir: str | os.PathLike,
        *,
        cfg: dict[str, Any] | None = None,
        practice: bool = True,
        embodiment: str = "none",
        board: str | None = None,
        voice: bool = False,
        press_hook=None,
        make_io=None,
    ) -> None:
        self.log_dir = check_output_dir(log_dir, what="--log-dir")
        self.log_dir.mkdir(parents=True, exist_ok=True)
        self._hold_folder()
        self.cfg = dict(cfg or {})
        CoLearningConfig(**self.cfg)  # refuse bad numbers now, not when a participant starts
        self.practice = practice
        if embodiment not in EMBODIMENTS:
            raise InvalidParameterError(
                f"embodiment {embodiment!r} is not valid: expected one of {', '.join(EMBODIMENTS)}"
            )
        self.embodiment = embodiment
        if embodiment == "hardware" and not board:
            raise InvalidParameterError(
                "--embodiment hardware needs --board URL (a serial device, a pty or socket://)"
            )
        self.board, self.voice = board, voice
        self.press_hook = press_hook  # rehearsals: press the person's button on an emulated board
        self.make_io = make_io or self._make_io
        self._lock = threading.RLock()
        self.entries: dict[str, Entry] = {}
        self._by_secret: dict[str, Entry] = {}
        self._load_registry()

    def _hold_folder(self) -> None:
        """One station per log folder: a second one would overwrite the first one's registry."""
        import fcntl

        self._lock_fh = open(self.log_dir / LOCK, "a")  # held while the station serves
        try:
            fcntl.flock(self._lock_fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            self._lock_fh.close()
            raise InvalidParameterError(
                f"--log-dir {self.log_dir} is already served by another station: stop it, or "
                "serve another folder"
            ) from None

    def check_board(self) -> None:
        """Open the board once and close it: a station whose board does not answer is refused
        at start, not when its first participant starts."""
        from perturb_robot.hardware.link import BoardLink

        assert self.board is not None
        link = BoardLink(self.board)
        try:
            link.open()
        finally:
            link.close()

    def release(self) -> None:
        """Let another station serve this folder (after :meth:`shutdown`)."""
        fh = getattr(self, "_lock_fh", None)
        if fh is not None and not fh.closed:
            fh.close()

    # -- registry -----------------------------------------------------------------------------
    def _registry_path(self) -> Path:
        return self.log_dir / REGISTRY

    def _load_registry(self) -> None:
        path = self._registry_path()
        if not path.exists():
            return
        try:
            doc = json.loads(path.read_text())
            rows = doc["participants"]
            entries = [Entry(**{k: row[k] for k in PERSISTED if k in row}) for row in rows]
        except (OSError, ValueError, KeyError, TypeError, RecursionError) as exc:
            raise LogFileError(
                f"station registry {path} is unreadable ({exc}): restore it from a backup (the "
                "logs beside it are untouched), or serve another --log-dir"
            ) from None
        for entry in entries:
            check_participant_id(entry.participant)
            self._add(entry)
            log = self.log_path(entry.participant)
            if log.exists():
                entry.state = "complete" if self._complete(log) else "created"

    def _save_registry(self) -> None:
        doc = {"participants": [e.record() for e in self.entries.values()]}
        # The link secrets are in it: readable by the experimenter only.
        write_atomic(self._registry_path(), json.dumps(doc, indent=1), mode=0o600)

    def _add(self, entry: Entry) -> None:
        self.entries[entry.participant] = entry
        self._by_secret[entry.secret] = entry

    @staticmethod
    def _complete(log: Path) -> bool:
        try:
            return log_complete(log)
        except (PerturbRobotError, KeyError, IndexError):
            return False

    # -- the experimenter's actions -------------------------------------------------------------
    def log_path(self, participant: str) -> Path:
        return participant_log_path(self.log_dir, participant)

    def next_condition(self) -> str:
        """Counterbalanced: the condition with the fewest participants so far (ties in order)."""
        counts = {c: 0 for c in CONDITIONS}
        for e in self.entries.values():
            counts[e.condition] = counts.get(e.condition, 0) + 1
        return min(CONDITIONS, key=lambda c: counts[c])

    def create(self, participant: object, condition: object = None, speech: bool = False) -> Entry:
        participant = check_participant_id(participant)
        with self._lock:
            if participant in self.entries:
                raise InvalidParameterError(f"participant {participant!r} exists already")
            known = next((p for p in self.entries if p.lower() == participant.lower()), None)
            if known is not None:
                raise InvalidParameterError(
                    f"participant id {participant!r} and the existing {known!r} differ only in "
                    "letter case: they are one participant to a person and one file on macOS "
                    "and Windows; choose another id"
                )
            twin = case_twin(self.log_path(participant))
            if twin is not None:
                raise InvalidParameterError(case_twin_message(self.log_path(participant), twin))
            if self.log_path(participant).exists():
                raise InvalidParameterError(
                    f"a log for {participant!r} exists in {self.log_dir} but the station does "
                    "not know it: choose another id (the log is left as it is)"
                )
            if condition in (None, "", "auto"):
                condition, how = self.next_condition(), "counterbalanced"
            elif condition in CONDITIONS:
                how = "manual"
            else:
                raise InvalidParameterError(
                    f"condition {condition!r} is not valid: expected auto or one of "
                    + ", ".join(CONDITIONS)
                )
            entry = Entry(
                participant=participant,
                condition=condition,
                secret=secrets.token_urlsafe(18),
                seed=zlib.crc32(participant.encode()) % 1_000_000,
                created=time.strftime("%Y-%m-%dT%H:%M:%S%z"),
                assignment=how,
                speech=bool(speech),
            )
            self._add(entry)
            self._save_registry()
            return entry

    def start(self, participant: str) -> Entry:
        """Start (or, when its log exists, resume) a participant's session."""
        with self._lock:
            entry = self.get(participant)
            if entry.thread is not None and entry.thread.is_alive():
                raise InvalidParameterError(f"participant {participant!r} is running already")
            busy = [e.participant for e in self.entries.values()
                    if e.thread is not None and e.thread.is_alive()]  # fmt: skip
            if self.embodiment != "none" and busy:
                raise InvalidParameterError(
                    f"the {self.embodiment} is in use by {busy[0]}: one participant at a time "
                    "on one table (stop or finish that session first)"
                )
            log = self.log_path(participant)
            twin = None if log.exists() else case_twin(log)
            if twin is not None:  # a log made beside the station since this id was created
                raise InvalidParameterError(case_twin_message(log, twin))
            if log.exists() and self._complete(log):
                entry.state = "complete"
                raise InvalidParameterError(f"participant {participant!r} has completed the study")
            entry.channel.restart()
            entry.channel.show(speech=entry.speech)
            entry.state, entry.error = "running", None
            resume = log.exists()
            entry.thread = threading.Thread(
                target=self._run, args=(entry, resume), name=f"session-{participant}", daemon=True
            )
            entry.thread.start()
            return entry

    def stop(self, participant: str, reason: str = "stopped by the experimenter") -> Entry:
        entry = self.get(participant)
        if entry.thread is None or not entry.thread.is_alive():
            raise InvalidParameterError(
                f"participant {participant!r} is not running ({entry.state})"
            )
        entry.channel.stop(reason)
        if entry.thread is not None:
            entry.thread.join(5.0)
        return entry

    def resume_unfinished(self) -> list[str]:
        """Resume every registered participant whose log exists and is not complete."""
        started = []
        for pid, entry in list(self.entries.items()):
            log = self.log_path(pid)
            if entry.state == "created" and log.exists() and not self._complete(log):
                self.start(pid)
                started.append(pid)
        return started

    def shutdown(self) -> None:
        for entry in self.entries.values():
            if entry.thread is not None and entry.thread.is_alive():
                entry.channel.stop("the station shut down")
        for entry in self.entries.values():
            if entry.thread is not None:
                entry.thread.join(5.0)
        self.release()

    # -- lookups ---------------------------------------------------------------------------------
    def get(self, participant: str) -> Entry:
        check_participant_id(participant)
        try:
            return self.entries[participant]
        except KeyError:
            raise InvalidParameterError(f"no participant {participant!r} at this station") from None

    def by_secret(self, secret: str) -> Entry | None:
        return self._by_secret.get(secret)

    def status(self) -> list[dict]:
        rows = []
        for e in self.entries.values():
            snap = e.channel.snapshot()
            screen, prompt = snap["screen"], snap["prompt"]
            rnd = screen.get("round") or {}
            log = self.log_path(e.participant)
            size = log.stat().st_size if log.exists() else None
            rows.append(
                {
                    "participant": e.participant,
                    "condition": e.condition,
                    "assignment": e.assignment,
                    "state": e.state,
                    "error": e.error,
                    "phase": screen.get("phase"),
                    "session": rnd.get("session"),
                    "round": rnd.get("round"),
                    "step": screen.get("step"),
                    "team_reward": screen.get("team_reward"),
                    "time_left": None if prompt is None else prompt.get("remaining"),
                    "waiting_for": None if prompt is None else prompt.get("kind"),
                    "connected": snap["pages"] > 0,
                    "log": log.name if size is not None else None,
                    "log_bytes": size or 0,
                    "link": f"/p/{e.secret}",
                }
            )
        return rows

    def _make_io(self, entry: Entry) -> tuple[BrowserIO, list]:
        """The participant's page, and the MuJoCo table when asked (built in the session's
        thread, where its GL context then lives)."""
        embodiments: list = []
        if self.embodiment == "tabletop":
            from perturb_robot.tabletop.embodiment import TabletopEmbodiment

            entry.live = entry.live or LiveFrames()
            entry.channel.show(live=True)
            embodiments.append(TabletopEmbodiment(on_frame=entry.live.push, shadows=False))
        elif self.embodiment == "hardware":
            from perturb_robot.hardware.link import BoardLink
            from perturb_robot.hardware.session_io import BoardEmbodiment, VoiceEmbodiment

            assert self.board is not None
            link = BoardLink(self.board)
            link.open()
            embodiments.append(BoardEmbodiment(link, press_hook=self.press_hook))
            if self.voice:
                from perturb_robot.hardware.speech.tts import Speaker

                embodiments.append(VoiceEmbodiment(Speaker()))
            entry.channel.show(board=True)
        return BrowserIO(entry.channel), embodiments

    # -- the session thread ----------------------------------------------------------------------
    def _run(self, entry: Entry, resume: bool) -> None:
        embodiments: list = []
        try:
            who, embodiments = self.make_io(entry)
        except PerturbRobotError as exc:  # e.g. the board does not answer: shown, nothing logged
            entry.state, entry.error = "error", str(exc)
            entry.channel.show(phase="error", message=str(exc))
            return
        cfg = CoLearningConfig(condition=entry.condition, **self.cfg)
        try:
            run_session(
                entry.participant,
                entry.condition,
                who,
                self.log_path(entry.participant),
                embodiments=embodiments,
                cfg=cfg,
                seed=entry.seed,
                practice=self.practice,
                resume=resume,
            )
            entry.state = "complete"
            entry.channel.show(phase="done")
        except SessionStopped as exc:
            entry.state = "stopped"
            entry.error = str(exc)
            entry.channel.show(phase="stopped", message=str(exc))
        except PerturbRobotError as exc:
            entry.state, entry.error = "error", str(exc)
            entry.channel.show(phase="error", message=str(exc))
        except Exception as exc:  # shown to the experimenter; the log stays as it was
            entry.state, entry.error = "error", f"{type(exc).__name__}: {exc}"
            entry.channel.show(phase="error", message=entry.error)
        finally:
            for e in embodiments:
                e.close()
