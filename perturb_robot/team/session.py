"""A participant session (§7.2): introduction, two practice rounds, three training sessions of two
rounds with a questionnaire between rounds, three test sessions — logged step by step.

The engine talks to the person (or a simulated partner) and to the embodiment only through
:class:`SessionIO`, so the console, the MuJoCo tabletop and the hardware table plug in without
touching the protocol. Every step is one fsync'd record in the participant's JSONL log
(:mod:`perturb_robot.team.log`); the robot's knowledge is checkpointed when each round starts, so
``resume=True`` continues a killed session at the step after the last logged one, replaying the
logged steps of the interrupted round to rebuild exactly the robot it had.

A checkpoint (``<id>.jsonl.robot.npz``) belongs to one log state: it records the participant, the
condition, and the position (record count, byte offset, digest of the last record) of the log
when its round started. Resume refuses a checkpoint of another log; an older checkpoint of the
same log is rolled forward exactly, by re-running the seeded simulations and replaying the logged
steps of every round after it. A session whose input ends (or Ctrl-C) stops with a
``"session aborted"`` event (:class:`SessionAborted`); the log stays valid for ``resume``.
"""

from __future__ import annotations

import os
import threading
import zipfile
import zlib
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from perturb_robot.domains.fire import FireTask, decode_fire
from perturb_robot.errors import InvalidParameterError, LogFileError, PerturbRobotError
from perturb_robot.learning.params import QParams
from perturb_robot.team.colearning import (
    BASE_TASK,
    CoLearningConfig,
    Robot,
    Round,
    StepResult,
    approximate_model,
    offline_base,
    play_round,
    round_seed,
    test_schedule,
    training_schedule,
)
from perturb_robot.team.log import (
    ABORTED,
    FILE_MODE,
    RESUMED,
    LogPosition,
    SessionLog,
    check_participant_id,
    fsync_dir,
)
from perturb_robot.team.partners import Partner
from perturb_robot.team.protocol import FixedThresholds

#: Seconds per step: first practice 15 s, from the second practice on 10 s (§7.2.1).
PRACTICE_LIMITS = (15.0, 10.0)
STEP_LIMIT = 10.0

#: Likert statements asked between rounds (after Nikolaidis & Shah 2013's questionnaire).
LIKERT = {
    "team_fluent": "The robot and I worked well together as a team.",
    "robot_good_suggestions": "The robot's suggestions were good for the team.",
    "trust_robot": "I trusted the robot to make the right decisions.",
    "team_improved": "Our team improved over the rounds.",
    "robot_understood": "The robot understood how I wanted to fight the fires.",
}

INTRO = """\
Five houses A-E are on fire. Each fire has an intensity: 1 low, 2 medium, 3 high; 4 means the house
burned down, 0 means no fire. You and the robot put the fires out together, one step at a time.
Working on the same fire brings it down faster than working apart. Wind spreads fires to
neighbours; dryness makes high fires burn houses down. Goal: put every fire out fast, with as few
houses lost as possible.

Every step one of you opens: either SUGGEST an action for both of you, or UPDATE the other with
your own action. The other then accepts or rejects a suggestion, or picks an action after an
update. Who opens alternates every step; you have a few seconds per step, then the robot decides.
"""


class SessionAborted(PerturbRobotError):
    """The session stopped before its end: the participant's input closed (or Ctrl-C). The log
    is valid and ends with a ``"session aborted"`` event; ``resume`` continues it. ``answers``:
    the questionnaire answers given before the input closed, if it closed during one."""

    def __init__(self, reason: str, answers: dict | None = None) -> None:
        super().__init__(reason)
        self.reason = reason
        self.answers = dict(answers or {})


def schedule(condition: str, cfg: CoLearningConfig, practice: bool = True) -> list[Round]:
    """The whole session's rounds in order."""
    rounds = []
    if practice:
        rounds += [Round("practice-1", 1, BASE_TASK, 0), Round("practice-2", 1, BASE_TASK, 0)]
    return rounds + training_schedule(condition) + test_schedule(cfg.test_tasks)


def time_limit_for(rnd: Round) -> float:
    if rnd.session == "practice-1":
        return PRACTICE_LIMITS[0]
    if rnd.session == "practice-2":
        return PRACTICE_LIMITS[1]
    return STEP_LIMIT


def run_in_thread(work: Callable[[], None], meanwhile: Callable[[threading.Thread], None]) -> None:
    """Run ``work`` in a thread while ``meanwhile(thread)`` runs here; re-raise its error."""
    errors: list[BaseException] = []

    def target() -> None:
        try:
            work()
        except BaseException as exc:  # handed to the caller below
            errors.append(exc)

    worker = threading.Thread(target=target, daemon=True)
    worker.start()
    try:
        meanwhile(worker)
    finally:
        worker.join()
    if errors:
        raise errors[0]


class SessionIO(ABC):
    """What the session engine needs from the person and the embodiment."""

    #: The human side of the protocol (a keyboard, or a simulated partner).
    partner: Partner
    #: Why an answer :meth:`ask` returns as None is missing (logged as ``missing_reason``).
    missing_reason: str = "not answered"

    @abstractmethod
    def introduce(self, text: str) -> None: ...

    @abstractmethod
    def round_started(self, rnd: Round, task: FireTask, state: int) -> None: ...

    @abstractmethod
    def step_done(self, task: FireTask, result: StepResult, texts: list[str]) -> None:
        """Show (and, for an embodiment, perform) the step: messages, joint action, new state."""

    @abstractmethod
    def round_finished(self, rnd: Round, team_reward: float, steps: int) -> None: ...

    @abstractmethod
    def ask(self, statements: dict[str, str], context: dict) -> dict[str, int | None]:
        """The Likert answers (1–5) for one round; None (or leaving a statement out) for one the
        participant was not asked, with :attr:`missing_reason` saying why. Never invent one."""

    def questionnaire(self, statements, context, during=None, label: str = "") -> dict[str, int]:
        """Ask the questionnaire while ``during`` (the robot's catch-up simulation) runs."""
        if during is None:
            return self.ask(statements, context)
        out: dict = {}

        def ask_then_wait(worker: threading.Thread) -> None:
            out["answers"] = self.ask(statements, context)
            self.wait_for(worker, label)

        run_in_thread(during, ask_then_wait)
        return out["answers"]

    def wait_for(self, worker: threading.Thread, label: str) -> None:
        worker.join()

    def while_robot_learns(self, work: Callable[[], None], label: str) -> None:
        """Run the robot's catch-up simulation when no questionnaire is due."""
        work()

    def perform(self, state: int, human_action: int, robot_action: int) -> dict | None:
        """Carry out the joint action in the embodiment before the MDP steps (presses). The
        abstract task has no embodiment: nothing to do. Raise to refuse the step."""
        return None


def _likert_from(team_reward: float, accepted: int, offered: int, rng) -> dict[str, int]:
    """A synthetic participant's answers: higher for better rounds (documented in readings)."""
    base = 1 + 4 / (1 + np.exp(-(team_reward + 150.0) / 60.0))
    out = {}
    for k in LIKERT:
        v = (
            base
            + (
                0.5
                if k == "robot_good_suggestions" and offered and accepted / offered > 0.5
                else 0.0
            )
            + rng.normal(0, 0.4)
        )
        out[k] = int(min(5, max(1, round(v))))
    return out


class SimulatedIO(SessionIO):
    """A synthetic participant: a simulated partner, answers by :func:`_likert_from`, optional
    printing. Same code path as a person at the keyboard."""

    def __init__(
        self, partner: Partner, *, seed: int = 0, echo: Callable[[str], None] | None = None
    ):
        self.partner = partner
        self.rng = np.random.default_rng(seed)
        self.echo = echo
        self._accepted = self._offered = 0

    def introduce(self, text: str) -> None:
        if self.echo:
            self.echo(text)

    def round_started(self, rnd, task, state) -> None:
        self._accepted = self._offered = 0
        if self.echo:
            self.echo(
                f"== {rnd.session} round {rnd.round}: {task.task_label()} "
                f"fires {list(decode_fire(state))}"
            )

    def step_done(self, task, result, texts) -> None:
        outcome = result.exchange.suggestion_outcome
        if outcome:
            self._offered += 1
            self._accepted += outcome == "accepted"
        if self.echo:
            self.echo(
                f"  {list(decode_fire(result.state))} "
                + " / ".join(texts)
                + f" -> {list(decode_fire(result.next_state))} r={result.reward:g}"
            )

    def round_finished(self, rnd, team_reward, steps) -> None:
        self._last = team_reward
        if self.echo:
            self.echo(f"  team reward {team_reward:g} in {steps} steps")

    def ask(self, statements, context) -> dict[str, int]:
        return _likert_from(
            context.get("team_reward", 0.0), self._accepted, self._offered, self.rng
        )


@dataclass
class SessionResult:
    participant: str
    condition: str
    log_path: Path
    team_rewards: dict[str, float]
    resumed_from: tuple | None


def _checkpoint_path(log_path: Path) -> Path:
    return log_path.with_name(log_path.name + ".robot.npz")


def participant_log_path(log_dir: str | os.PathLike, participant: str) -> Path:
    """``log_dir/<participant>.jsonl`` for a valid participant id (see
    :data:`~perturb_robot.team.log.PARTICIPANT_ID_RULE`); the log and its checkpoint are plain
    files directly in ``log_dir`` (a symlink, or anything resolving elsewhere, is refused)."""
    check_participant_id(participant)
    folder = Path(log_dir)
    if folder.exists() and not folder.is_dir():
        raise InvalidParameterError(
            f"log folder {str(folder)!r} is not a directory: expected a folder for <id>.jsonl logs"
        )
    root = folder.resolve()
    path = folder / f"{participant}.jsonl"
    for p in (path, _checkpoint_path(path)):
        if p.is_symlink() or p.resolve().parent != root:
            raise InvalidParameterError(
                f"{p} is a link (to {p.resolve()}): a participant's log and checkpoint must be "
                f"plain files in the log folder {root}"
            )
    return path


def config_from_dict(d: dict) -> CoLearningConfig:
    """A CoLearningConfig from its ``to_dict()`` (a log header)."""
    d = dict(d)
    params = QParams(**d.pop("params")) if "params" in d else QParams()
    d["test_tasks"] = tuple(tuple(t) for t in d.get("test_tasks", ()))
    return CoLearningConfig(params=params, **d)


#: What a checkpoint says about the log state it reflects (besides ``index``, the round).
STAMP = ("participant", "condition", "records", "offset", "digest")
ROBOT_ARRAYS = ("Qs", "Qrs", "active")


def _stamp(log: SessionLog, position: LogPosition) -> dict:
    return {
        "participant": log.participant,
        "condition": log.condition,
        "records": position.records,
        "offset": position.offset,
        "digest": position.digest,
    }


def _load_checkpoint(path: Path, log: SessionLog, prior: list[dict], rounds: list[Round]):
    """The robot as it was when round ``index`` started, verified to belong to this log's state;
    None when no round has started (the robot is rebuilt from its start, exactly)."""
    marks = [r for r in prior if r["kind"] == "round"]
    if not marks:
        return None
    if not path.exists():
        raise LogFileError(
            f"cannot resume {log.path}: its robot checkpoint {path} is missing, and without "
            "it the robot's knowledge cannot be rebuilt exactly (restore the file, or start "
            "a new participant id)"
        )
    try:
        with np.load(path, allow_pickle=False) as d:
            missing = [k for k in (*ROBOT_ARRAYS, "index", *STAMP) if k not in d.files]
            if missing:
                raise LogFileError(
                    f"cannot resume {log.path}: checkpoint {path} does not say which log state "
                    f"it reflects (no {', '.join(missing)}): restore the checkpoint written "
                    "with this log"
                )
            out = {k: d[k].copy() for k in (*ROBOT_ARRAYS, "index")}
            stamp = {k: d[k].item() for k in STAMP}
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile, zlib.error) as exc:
        raise LogFileError(
            f"cannot resume {log.path}: checkpoint {path} is unreadable ({exc})"
        ) from None
    mine = f"{log.path} (participant {log.participant!r}, {log.condition})"
    if (stamp["participant"], stamp["condition"]) != (log.participant, log.condition):
        raise LogFileError(
            f"cannot resume {mine} with checkpoint {path}: it is the robot of participant "
            f"{stamp['participant']!r} ({stamp['condition']}); restore this log's own checkpoint"
        )
    n = int(stamp["records"])
    want = LogPosition(n, int(stamp["offset"]), str(stamp["digest"]))
    here = log.position(n) if 1 <= n <= log.next_seq else None
    if here != want:
        seen = (
            f"its record {n} has digest {here.digest[:12]} at byte {here.offset}"
            if here is not None
            else f"it has only {log.next_seq} records"
        )
        raise LogFileError(
            f"cannot resume {mine} with checkpoint {path}: the checkpoint reflects record {n} "
            f"(digest {want.digest[:12]}, byte {want.offset}) of another log, but {seen}; "
            "restore this log's own checkpoint"
        )
    index = int(out["index"])
    where = {(r.session, r.round): i for i, r in enumerate(rounds)}
    for r in marks:
        i = where.get((r["session"], r["round"]), -1)
        if i < 0 or (i >= index) != (r["seq"] >= n):
            raise LogFileError(
                f"cannot resume {mine} with checkpoint {path}: its round {index} does not fit the "
                f"log ({r['session']} round {r['round']} {r['phase']} is record {r['seq']}, the "
                f"checkpoint's position is record {n}); restore this log's own checkpoint"
            )
    return out


def _save_checkpoint(path: Path, robot: Robot, index: int, stamp: dict) -> None:
    """Write the robot as it is when round ``index`` starts, with the log state it reflects:
    a new ``.part`` file (never through a symlink), fsync, rename, fsync of the folder. On an
    OSError (disk full) the ``.part`` is removed and the old checkpoint stays."""
    tmp = path.with_name(path.name + ".part")
    try:
        tmp.unlink(missing_ok=True)  # a killed save's leftover (unlink never follows a link)
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | _NOFOLLOW, FILE_MODE)
        with os.fdopen(fd, "wb") as fh:
            np.savez(fh, index=np.array(index), **stamp, **robot.arrays())
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            tmp.unlink(missing_ok=True)
        except OSError:  # pragma: no cover - nothing more to do
            pass
        raise
    fsync_dir(path.parent)


_NOFOLLOW = getattr(os, "O_NOFOLLOW", 0)


def run_session(
    participant: str,
    condition: str,
    io: SessionIO,
    log_path: str | os.PathLike,
    *,
    cfg: CoLearningConfig | None = None,
    thresholds: dict | None = None,
    seed: int = 0,
    practice: bool = True,
    resume: bool = False,
    base: tuple[np.ndarray, np.ndarray] | None = None,
    progress: Callable[[str], None] | None = None,
) -> SessionResult:
    """Run (or, with ``resume``, continue) a whole session; returns each round's team reward.

    ``base`` is the offline (Q, Q_local) if already computed (it depends only on the seed and
    ``cfg.offline_episodes``). ``thresholds``: ``{"eps_sugg": .., "eps_acc": ..}`` (fixed).
    Raises :class:`SessionAborted` (after logging it) when the participant's input closes.
    """
    check_participant_id(participant)
    cfg = cfg or CoLearningConfig(condition=condition)
    if cfg.condition != condition:
        raise InvalidParameterError(f"cfg.condition {cfg.condition!r} != condition {condition!r}")
    log_path = Path(log_path)
    ckpt = _checkpoint_path(log_path)
    th = FixedThresholds(**(thresholds or {}))
    rounds = schedule(condition, cfg, practice)
    config = {
        "colearning": cfg.to_dict(),
        "thresholds": th.to_dict(),
        "seed": seed,
        "practice": practice,
        "partner": io.partner.describe(),
    }
    robot_state = None
    if resume:
        log = SessionLog.open_for_resume(log_path, repair_tail=False)
        try:
            if log.condition != condition or log.participant != participant:
                raise InvalidParameterError(
                    f"{log_path} belongs to participant {log.participant!r} ({log.condition}), "
                    f"not {participant!r} ({condition})"
                )
            # The session goes on as it started: its seed, practice, thresholds and numbers.
            config = log.header.get("config", config)
            seed, practice = config.get("seed", seed), config.get("practice", practice)
            if "thresholds" in config:
                th = FixedThresholds(
                    config["thresholds"]["eps_sugg"], config["thresholds"]["eps_acc"]
                )
            if "colearning" in config:
                cfg = config_from_dict(config["colearning"])
            rounds = schedule(condition, cfg, practice)
            robot_state = _load_checkpoint(ckpt, log, log.records, rounds)
            log.repair_tail()  # only now that the resume is accepted: a refusal changes nothing
        except BaseException:
            log.close()
            raise
    else:
        log = SessionLog.create(
            log_path, participant=participant, condition=condition, config=config
        )
    try:
        if base is None:
            if progress:
                progress(
                    f"offline base Q ({cfg.offline_episodes:,} episodes on the deterministic "
                    "base task)"
                )
            base = offline_base(cfg.offline_episodes, params=cfg.params, seed=seed)
    except BaseException:
        log.close()
        raise
    robot = Robot(condition, *base)
    prior = log.records  # the log as it stood when the session (re)started: one copy
    done_rounds: set[tuple[str, int]] = set()
    starts: dict[tuple[str, int], int] = {}  # round -> seq of its (first) start marker
    for r in prior:
        if r["kind"] == "round" and r["phase"] == "end":
            done_rounds.add((r["session"], r["round"]))
        elif r["kind"] == "round":
            starts.setdefault((r["session"], r["round"]), r["seq"])
    rewards: dict[str, float] = {}
    for r in prior:
        if r["kind"] == "round" and r["phase"] == "end" and r.get("team_reward") is not None:
            rewards[f"{r['session']}/{r['round']}"] = r["team_reward"]
    resumed_from = log.last_position() if resume else None
    start_index = 0
    pending: dict | None = None  # a questionnaire due after a training round
    loaded = robot_state is not None
    if loaded:
        robot.load_arrays(robot_state)
        start_index = int(robot_state["index"])

    def has_record(kind: str, session: str, rnd_no: int) -> bool:
        return any(
            r["kind"] == kind and r.get("session") == session and r.get("round") == rnd_no
            for r in prior
        )

    def record_answers(due: dict, answers: dict, reason: str) -> None:
        full = {k: answers.get(k) for k in LIKERT}
        extra = {"missing_reason": reason} if None in full.values() else {}
        log.questionnaire(due["session"], due["round"], full, **extra)

    def questionnaire(due: dict, work=None, label: str = "") -> None:
        try:
            answers = io.questionnaire(LIKERT, due, during=work, label=label)
        except SessionAborted as exc:
            if exc.answers:  # what the participant did answer is kept
                record_answers(due, exc.answers, f"not answered: {exc.reason}")
            raise
        record_answers(due, answers, io.missing_reason)

    def checkpoint(index: int, position: LogPosition) -> None:
        try:
            _save_checkpoint(ckpt, robot, index, _stamp(log, position))
        except OSError as exc:
            at = f"{rounds[index].session} round {rounds[index].round}"
            try:
                log.event("session stopped: the robot checkpoint could not be written",
                          error=str(exc), before=at)  # fmt: skip
            except LogFileError:  # the disk is full: the error below says it all
                pass
            raise LogFileError(
                f"cannot write the robot checkpoint {ckpt} ({exc.strerror or exc}): the session "
                f"stopped before {at}; the log {log_path} is valid and no .part file is left: "
                "free space, then continue with --resume"
            ) from None

    try:
        if resume:
            later = sum(1 for r in rounds[start_index + 1 :] if (r.session, r.round) in starts)
            if loaded and later and progress:
                progress(
                    f"the checkpoint is of round {start_index + 1}; rebuilding the robot by "
                    f"replaying the {later} later rounds logged since"
                )
            log.event(
                RESUMED,
                last_position=list(resumed_from) if resumed_from else None,
                checkpoint_round=start_index if loaded else None,
                replayed_rounds=later,
            )
        else:
            io.introduce(INTRO)
        for index, rnd in enumerate(rounds):
            if index < start_index:
                continue
            key = (rnd.session, rnd.round)
            task = FireTask(*rnd.task, initial=rnd.initial)
            mrng = np.random.default_rng(round_seed(seed, index))
            model_key = approximate_model(rnd.task, cfg.model_noise, mrng)
            model = FireTask(*model_key, initial=rnd.initial)
            play_seed = round_seed(seed, index, -1)

            def mark_start(rnd=rnd, model_key=model_key) -> None:
                log.round_marker(
                    rnd.session,
                    rnd.round,
                    "start",
                    list(rnd.task),
                    model=list(model_key),
                    variant=rnd.variant,
                )

            from_checkpoint = loaded and index == start_index
            # A round the log has but the checkpoint is older than: rolled forward exactly.
            replaying = resume and not from_checkpoint and key in starts
            if from_checkpoint:
                # The robot is as it was when this round started; the log has what came after.
                if key not in starts:
                    mark_start()
            else:
                work = None
                if rnd.session.startswith("train"):
                    robot.active = rnd.variant

                    def work(robot=robot, model=model, index=index):
                        robot.simulate(
                            model, cfg.round_episodes, cfg.params, round_seed(seed, index, -2)
                        )

                label = f"robot simulates {cfg.round_episodes:,} episodes"
                if replaying:
                    if work is not None:
                        work()  # the simulation the session ran then, with its seed
                    checkpoint(index, log.position(starts[key]))  # as it was then
                else:
                    if pending is not None:
                        questionnaire(pending, work, label)
                        pending = None
                    elif work is not None:
                        io.while_robot_learns(work, label)
                    checkpoint(index, log.position())
                    mark_start()
            steps_logged = log.completed_steps(*key) if key in starts else []
            # Replay the logged steps of this round (after a kill) to rebuild the robot exactly.
            s = task.initial_states()[0]
            total = 0.0
            for rec in steps_logged:
                if rnd.test:
                    robot.decide(
                        model,
                        rec["step_state"],
                        cfg.decision_episodes,
                        cfg,
                        round_seed(play_seed, 20_000, rec["step"]),
                    )
                if not rnd.session.startswith("practice"):
                    joint = task.joint_action(*rec["joint_action"])
                    robot.learn_step(
                        rec["step_state"],
                        joint,
                        rec["reward"],
                        rec["next_state_index"],
                        rec["done"],
                        cfg.params,
                        task.n_actions,
                        all_entries=rnd.test,
                    )
                s = rec["next_state_index"]
                total += rec["reward"]
            if key in done_rounds:
                # Finished before the kill: only its questionnaire may still be due.
                if rnd.session.startswith("train") and not has_record(
                    "questionnaire", rnd.session, rnd.round
                ):
                    pending = {"team_reward": total, "session": rnd.session, "round": rnd.round}
                continue
            start_step = steps_logged[-1]["step"] + 1 if steps_logged else 0
            if steps_logged and steps_logged[-1]["done"]:
                start_step = cfg.horizon_rounds
            io.round_started(rnd, task, s)

            def on_step(res: StepResult, rnd=rnd, task=task) -> None:
                texts = [m.text(task.action_names) for m in res.exchange.messages]
                log.step(
                    session=rnd.session,
                    round=rnd.round,
                    step=res.step,
                    state=list(decode_fire(res.state)),
                    step_state=res.state,
                    initiator=res.exchange.initiator,
                    messages=res.exchange.message_dicts(task.action_names),
                    joint_action=[res.exchange.human_action, res.exchange.robot_action],
                    next_state=list(decode_fire(res.next_state)),
                    next_state_index=res.next_state,
                    reward=res.reward,
                    done=res.done,
                    seconds=res.seconds,
                    decision_seconds=res.decision_seconds,
                    thresholds={
                        "eps_sugg": res.exchange.thresholds["eps_sugg"],
                        "eps_acc": res.exchange.thresholds["eps_acc"],
                    },
                    q_values=_finite(res.exchange.q_values),
                    timed_out=res.exchange.timed_out,
                    decided_by=res.exchange.decided_by,
                    robot_q=res.active,
                    **({"embodiment": res.embodiment} if res.embodiment else {}),
                    task=list(rnd.task),
                )
                io.step_done(task, res, texts)

            try:
                steps = play_round(
                    task,
                    robot,
                    io.partner,
                    rnd,
                    cfg,
                    model=model,
                    seed=play_seed,
                    thresholds=th,
                    start_state=s,
                    start_step=start_step,
                    learn=not rnd.session.startswith("practice"),
                    on_step=on_step,
                    time_limit=time_limit_for(rnd),
                    execute=io.perform,
                )
            except SessionAborted:
                raise
            except Exception as exc:
                # e.g. a press that did not register: logged, never a silent MDP step
                log.event(
                    f"round stopped: {exc}",
                    session=rnd.session,
                    round=rnd.round,
                    error=type(exc).__name__,
                    report=getattr(exc, "report", None) or {},
                )
                raise
            total += sum(x.reward for x in steps)
            n_steps = len(steps_logged) + len(steps)
            log.round_marker(
                rnd.session, rnd.round, "end", list(rnd.task), team_reward=total, steps=n_steps
            )
            rewards[f"{rnd.session}/{rnd.round}"] = total
            io.round_finished(rnd, total, n_steps)
            if rnd.session.startswith("train"):
                pending = {"team_reward": total, "session": rnd.session, "round": rnd.round}
        if pending is not None:
            questionnaire(pending)
    except (SessionAborted, KeyboardInterrupt) as exc:
        reason = exc.reason if isinstance(exc, SessionAborted) else "interrupted (Ctrl-C)"
        last = log.last_position()
        try:
            log.event(ABORTED, reason=reason, last_position=list(last) if last else None)
        except LogFileError:  # pragma: no cover - the log says what it can
            pass
        raise
    finally:
        log.close()
    return SessionResult(participant, condition, log_path, rewards, resumed_from)


def _finite(d: dict) -> dict:
    out = {}
    for k, v in d.items():
        if isinstance(v, bool):
            out[k] = int(v)
        elif isinstance(v, int | float | np.integer | np.floating):
            if np.isfinite(v):
                out[k] = float(v)
        elif isinstance(v, list | tuple):
            out[k] = [float(x) for x in v]
    return out


def test_rewards(result: SessionResult) -> dict[str, float]:
    """The three test sessions' team rewards."""
    return {k.split("/")[0]: v for k, v in result.team_rewards.items() if k.startswith("test")}
