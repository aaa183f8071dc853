"""A participant session (§7.2): introduction, two practice rounds, three training sessions of two
rounds with a questionnaire between rounds, three test sessions, then the post-experiment
questionnaire about the test tasks (§8) — logged step by step.

The engine talks to the participant (who decides and answers: the console, the browser, a
synthetic or a spoken partner) and to a list of embodiments (what shows the state and performs
the presses: the MuJoCo table, the hardware board, the robot's voice) through the roles of
:mod:`perturb_robot.team.roles`, so each plugs in without touching the protocol or another.
Every step is one fsync'd record in the participant's JSONL log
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
import zipfile
import zlib
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import cast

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
from perturb_robot.team.records import POST_SESSION, MessageRecord, Record, StepRecord
from perturb_robot.team.roles import (
    Embodiment,
    Participant,
    Progress,
    Team,
)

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


def post_statements(n_tests: int) -> dict[str, str]:
    """The post-experiment questionnaire, asked once after the ``n_tests`` test tasks: the
    statements §8 reports tests on ("satisfied with the team's performance during test task 1",
    "the team adapted well to different scenarios", "their teammate offered useful suggestions
    during testing"), the first one for every test task (docs/readings.md)."""
    out = {
        f"satisfied_test_{k}": f"I was satisfied with the team's performance during test task {k}."
        for k in range(1, n_tests + 1)
    }
    out["team_adapted"] = "The team adapted well to different scenarios."
    out["teammate_useful_suggestions"] = "My teammate offered useful suggestions during testing."
    return out


#: What a participant's ``ask`` is told of the post-experiment block (its ``context["block"]``).
POST_BLOCK = "post-experiment"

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


def _likert_level(team_reward: float) -> float:
    """A synthetic participant's agreement (1..5) with "it went well" after a team reward."""
    return 1 + 4 / (1 + np.exp(-(team_reward + 150.0) / 60.0))


def _likert_value(v: float, rng) -> int:
    return int(min(5, max(1, round(v + rng.normal(0, 0.4)))))


def _post_from(
    statements: Mapping[str, str], test_rewards: Mapping[str, float],
    steps: Sequence[tuple[bool, float]], rng,
) -> dict[str, int]:  # fmt: skip
    """A synthetic participant's post-experiment answers (docs/readings.md): satisfied with test
    task k as its reward went; adapted well as the rewards of the tasks after the first went;
    useful suggestions as the test steps that carried out a robot suggestion went against the
    other test steps, 2 when none did (``steps``: (carried out a robot suggestion, reward) per
    test step)."""
    followed = [r for s, r in steps if s]
    other = [r for s, r in steps if not s]
    out = {}
    later = [r for k, r in sorted(test_rewards.items()) if k != "test-1"] or list(
        test_rewards.values()
    )
    for key in statements:
        if key.startswith("satisfied_test_"):
            reward = test_rewards.get("test-" + key.removeprefix("satisfied_test_"))
            level = _likert_level(reward) if reward is not None else 3.0
        elif key == "team_adapted":
            level = _likert_level(float(np.mean(later))) if later else 3.0
        elif not followed:  # teammate_useful_suggestions: none carried out, none useful
            level = 2.0
        else:  # 3 + 2 tanh(reward gap / 10)
            gap = float(np.mean(followed) - np.mean(other)) if other else 0.0
            level = 3 + 2 * float(np.tanh(gap / 10.0))
        out[key] = _likert_value(level, rng)
    return out


def _likert_from(team_reward: float, accepted: int, offered: int, rng) -> dict[str, int]:
    """A synthetic participant's answers: higher for better rounds (documented in readings)."""
    base = _likert_level(team_reward)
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


class SimulatedIO(Participant):
    """A synthetic participant: a simulated partner, answers by :func:`_likert_from`, optional
    printing. Same code path as a person at the keyboard."""

    def __init__(
        self, partner: Partner, *, seed: int = 0, echo: Callable[[str], None] | None = None
    ):
        self.partner = partner
        self.rng = np.random.default_rng(seed)
        self.echo = echo
        self._accepted = self._offered = 0
        self._test = False  # whether the round now playing is a test round
        self._test_steps: list[tuple[bool, float]] = []  # (robot's suggestion done, reward)

    def introduce(self, text: str) -> None:
        if self.echo:
            self.echo(text)

    def round_started(self, rnd, task, state) -> None:
        self._accepted = self._offered = 0
        self._test = bool(rnd.test)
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
        if self._test:
            ex = result.exchange
            first = ex.messages[0] if ex.messages else None
            done = (first is not None and first.sender == "robot" and first.type == "suggest"
                    and (first.human_action, first.robot_action)
                    == (ex.human_action, ex.robot_action))  # fmt: skip
            self._test_steps.append((done, float(result.reward)))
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
        if context.get("block") == POST_BLOCK:
            rewards = context.get("test_rewards", {})
            return _post_from(statements, rewards, self._test_steps, self.rng)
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


def _load_checkpoint(path: Path, log: SessionLog, prior: list[Record], rounds: list[Round]):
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
            if "counts" in d.files:  # the partner's counted choices (local_value="expected")
                out["counts"] = d["counts"].copy()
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
    who: Participant,
    log_path: str | os.PathLike,
    *,
    embodiments: Sequence[Embodiment] = (),
    cfg: CoLearningConfig | None = None,
    thresholds: dict | None = None,
    seed: int = 0,
    practice: bool = True,
    resume: bool = False,
    base: tuple[np.ndarray, np.ndarray] | None = None,
    progress: Progress | None = None,
) -> SessionResult:
    """Run (or, with ``resume``, continue) a whole session; returns each round's team reward.

    ``who`` decides and answers (console, browser, synthetic, spoken); ``embodiments`` show the
    state and perform the presses (the MuJoCo table, the board, a voice — any combination). ``base``
    is the offline (Q, Q_local) if already computed (it depends only on the seed and
    ``cfg.offline_episodes``). ``thresholds``: ``{"eps_sugg": .., "eps_acc": ..}`` (fixed).
    Raises :class:`SessionAborted` (after logging it) when the participant's input closes.
    """
    run = SessionRun(
        participant,
        condition,
        Team(who, embodiments),
        Path(log_path),
        cfg=cfg,
        thresholds=thresholds,
        seed=seed,
        practice=practice,
        progress=progress,
    )
    return run.run(resume=resume, base=base)


class SessionRun:
    """One run of a participant's session, new or resumed, in named steps: :meth:`open` the log
    (or :meth:`resume` it), build the robot, then per round :meth:`catch_up` (the robot's
    simulation between rounds, with the questionnaire due meanwhile), :meth:`replay` what the
    log has of the round, :meth:`play` the rest, and :meth:`questionnaire` at the end."""

    def __init__(
        self,
        participant: str,
        condition: str,
        team: Team,
        log_path: Path,
        *,
        cfg: CoLearningConfig | None,
        thresholds: dict | None,
        seed: int,
        practice: bool,
        progress: Progress | None,
    ) -> None:
        check_participant_id(participant)
        cfg = cfg or CoLearningConfig(condition=condition)
        if cfg.condition != condition:
            raise InvalidParameterError(
                f"cfg.condition {cfg.condition!r} != condition {condition!r}"
            )
        self.participant, self.condition, self.team = participant, condition, team
        self.log_path, self.ckpt = log_path, _checkpoint_path(log_path)
        self.cfg, self.seed, self.practice = cfg, seed, practice
        self.th = FixedThresholds(**(thresholds or {}))
        self.progress = progress
        self.rounds = schedule(condition, cfg, practice)
        self.log: SessionLog
        self.robot: Robot
        self.robot_state: dict | None = None
        self.pending: dict | None = None  # a questionnaire due after a training round
        self.post = True  # the post-experiment questionnaire is due after the tests
        self.rewards: dict[str, float] = {}

    # -- opening ---------------------------------------------------------------------------------
    def open(self) -> None:
        """A new log, its header saying how the session runs."""
        config = {
            "colearning": self.cfg.to_dict(),
            "thresholds": self.th.to_dict(),
            "seed": self.seed,
            "practice": self.practice,
            "partner": self.team.partner.describe(),
            "post_questionnaire": True,  # asked after the tests (older logs lack it: not asked)
        }
        self.log = SessionLog.create(
            self.log_path, participant=self.participant, condition=self.condition, config=config
        )

    def resume(self) -> None:
        """The existing log, its session's numbers, and the checkpoint verified to belong to it."""
        log = SessionLog.open_for_resume(self.log_path, repair_tail=False)
        try:
            if log.condition != self.condition or log.participant != self.participant:
                raise InvalidParameterError(
                    f"{self.log_path} belongs to participant {log.participant!r} "
                    f"({log.condition}), not {self.participant!r} ({self.condition})"
                )
            # The session goes on as it started: its seed, practice, thresholds and numbers.
            config = log.header.get("config", {})
            self.seed = config.get("seed", self.seed)
            self.practice = config.get("practice", self.practice)
            self.post = bool(config.get("post_questionnaire", False))
            if "thresholds" in config:
                t = config["thresholds"]
                self.th = FixedThresholds(t["eps_sugg"], t["eps_acc"])
            if "colearning" in config:
                self.cfg = config_from_dict(config["colearning"])
            self.rounds = schedule(self.condition, self.cfg, self.practice)
            self.robot_state = _load_checkpoint(self.ckpt, log, log.records, self.rounds)
            log.repair_tail()  # only now that the resume is accepted: a refusal changes nothing
        except BaseException:
            log.close()
            raise
        self.log = log

    def build_robot(self, base: tuple[np.ndarray, np.ndarray] | None) -> int:
        """The robot from the offline base, or as its checkpoint has it; the first round to run."""
        if base is None:
            if self.progress:
                self.progress(
                    f"offline base Q ({self.cfg.offline_episodes:,} episodes on the deterministic "
                    "base task)"
                )
            base = offline_base(self.cfg.offline_episodes, params=self.cfg.params, seed=self.seed)
        self.robot = Robot(self.condition, *base, options=self.cfg.protocol)
        if self.robot_state is None:
            return 0
        self.robot.load_arrays(self.robot_state)
        return int(self.robot_state["index"])

    # -- what the log already has ------------------------------------------------------------------
    def _read_prior(self) -> None:
        self.prior = self.log.records  # the log as it stood when the session (re)started
        self.done_rounds: set[tuple[str, int]] = set()
        self.starts: dict[tuple[str, int], int] = {}  # round -> seq of its (first) start
        for r in self.prior:
            if r["kind"] != "round":
                continue
            key = (r["session"], r["round"])
            if r["phase"] == "end":
                self.done_rounds.add(key)
                if r.get("team_reward") is not None:
                    self.rewards[f"{r['session']}/{r['round']}"] = r["team_reward"]
            else:
                self.starts.setdefault(key, r["seq"])

    def _has_record(self, kind: str, session: str, rnd_no: int) -> bool:
        return any(
            r["kind"] == kind and r.get("session") == session and r.get("round") == rnd_no
            for r in self.prior
        )

    # -- the named steps ---------------------------------------------------------------------------
    def questionnaire(
        self, due: dict, work=None, label: str = "", statements: Mapping[str, str] = LIKERT
    ) -> None:
        """The Likert questionnaire of round ``due`` (while ``work`` runs), logged as answered."""
        who = self.team.participant
        try:
            answers = who.questionnaire(dict(statements), due, during=work, label=label)
        except SessionAborted as exc:
            if exc.answers:  # what the participant did answer is kept
                self._record_answers(due, exc.answers, f"not answered: {exc.reason}", statements)
            raise
        self._record_answers(due, answers, who.missing_reason, statements)

    def post_questionnaire(self) -> None:
        """§8's post-experiment questionnaire, once after the test sessions (not asked again
        after a resume that finds it in the log, answered or not)."""
        if not self.post or self._has_record("questionnaire", POST_SESSION, 0):
            return
        tests = [r for r in self.rounds if r.test]
        rewards = {k.split("/")[0]: v for k, v in self.rewards.items() if k.startswith("test-")}
        due = {"session": POST_SESSION, "round": 0, "block": POST_BLOCK, "test_rewards": rewards}
        self.questionnaire(due, statements=post_statements(len(tests)))

    def _record_answers(
        self, due: dict, answers: Mapping[str, int | None], reason: str,
        statements: Mapping[str, str],
    ) -> None:  # fmt: skip
        full = {k: answers.get(k) for k in statements}
        why = reason if None in full.values() else None
        self.log.questionnaire(due["session"], due["round"], full, missing_reason=why)

    def _checkpoint(self, index: int, position: LogPosition) -> None:
        try:
            _save_checkpoint(self.ckpt, self.robot, index, _stamp(self.log, position))
        except OSError as exc:
            at = f"{self.rounds[index].session} round {self.rounds[index].round}"
            try:
                self.log.event("session stopped: the robot checkpoint could not be written",
                               error=str(exc), before=at)  # fmt: skip
            except LogFileError:  # the disk is full: the error below says it all
                pass
            raise LogFileError(
                f"cannot write the robot checkpoint {self.ckpt} ({exc.strerror or exc}): the "
                f"session stopped before {at}; the log {self.log_path} is valid and no .part "
                "file is left: free space, then continue with --resume"
            ) from None

    def catch_up(
        self, index: int, rnd: Round, model: FireTask, model_key: tuple, from_checkpoint: bool
    ) -> None:
        """Before round ``index``: the robot's simulation of the round's variant (training), with
        the questionnaire due meanwhile; then the checkpoint and the round's start marker. A
        round the log has but the checkpoint is older than is rolled forward exactly."""
        key = (rnd.session, rnd.round)
        if from_checkpoint:
            # The robot is as it was when this round started; the log has what came after.
            if key not in self.starts:
                self._mark_start(rnd, model_key)
            return
        work = None
        if rnd.session.startswith("train"):
            self.robot.active = rnd.variant
            sim_seed = round_seed(self.seed, index, -2)

            def work() -> None:
                self.robot.simulate(model, self.cfg.round_episodes, self.cfg.params, sim_seed)

        if key in self.starts:  # replaying: the simulation the session ran then, with its seed
            if work is not None:
                work()
            self._checkpoint(index, self.log.position(self.starts[key]))  # as it was then
            return
        label = f"robot simulates {self.cfg.round_episodes:,} episodes"
        if self.pending is not None:
            self.questionnaire(self.pending, work, label)
            self.pending = None
        elif work is not None:
            self.team.participant.while_robot_learns(work, label)
        self._checkpoint(index, self.log.position())
        self._mark_start(rnd, model_key)

    def _mark_start(self, rnd: Round, model_key: tuple) -> None:
        self.log.round_marker(rnd.session, rnd.round, "start", list(rnd.task),
                              model=list(model_key), variant=rnd.variant)  # fmt: skip

    def replay(
        self, rnd: Round, task: FireTask, model: FireTask, play_seed: int
    ) -> tuple[list[StepRecord], int, float]:
        """The round's logged steps through the robot (after a kill), rebuilding it exactly;
        returns them with the state and reward sum they reached."""
        key = (rnd.session, rnd.round)
        steps_logged = self.log.completed_steps(*key) if key in self.starts else []
        s = task.initial_states()[0]
        total = 0.0
        cfg = self.cfg
        for rec in steps_logged:
            if rnd.test and cfg.decides_at(rec["step"]):
                self.robot.decide(model, rec["step_state"], cfg.decision_episodes, cfg,
                                  round_seed(play_seed, 20_000, rec["step"]))  # fmt: skip
            if not rnd.session.startswith("practice"):
                joint = task.joint_action(*rec["joint_action"])
                self.robot.learn_step(rec["step_state"], joint, rec["reward"],
                                      rec["next_state_index"], rec["done"], cfg.params,
                                      task.n_actions, all_entries=rnd.test,
                                      observed=rec.get("decided_by") == "partner")  # fmt: skip
            s = rec["next_state_index"]
            total += rec["reward"]
        return steps_logged, s, total

    def play(
        self,
        rnd: Round,
        task: FireTask,
        model: FireTask,
        play_seed: int,
        steps_logged: list[StepRecord],
        state: int,
        total: float,
    ) -> None:
        """The rest of the round with the participant and the embodiments, each step logged."""
        cfg, log, team = self.cfg, self.log, self.team
        start_step = steps_logged[-1]["step"] + 1 if steps_logged else 0
        if steps_logged and steps_logged[-1]["done"]:
            start_step = cfg.horizon_rounds
        team.round_started(rnd, task, state)
        if steps_logged:
            team.participant.round_resumed(len(steps_logged), total)

        def on_step(res: StepResult) -> None:
            texts = [m.text(task.action_names) for m in res.exchange.messages]
            extra = team.participant.step_report() or {}
            if res.embodiment:
                extra = {"embodiment": res.embodiment, **extra}
            log.step(
                session=rnd.session,
                round=rnd.round,
                step=res.step,
                state=list(decode_fire(res.state)),
                step_state=res.state,
                initiator=res.exchange.initiator,
                messages=cast(list[MessageRecord], res.exchange.message_dicts(task.action_names)),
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
                **extra,
                task=list(rnd.task),
            )
            team.step_done(task, res, texts)

        try:
            steps = play_round(
                task,
                self.robot,
                team.partner,
                rnd,
                cfg,
                model=model,
                seed=play_seed,
                thresholds=self.th,
                start_state=state,
                start_step=start_step,
                learn=not rnd.session.startswith("practice"),
                on_step=on_step,
                time_limit=time_limit_for(rnd),
                execute=team.perform,
            )
        except SessionAborted:
            raise
        except Exception as exc:
            # e.g. a press that did not register: logged, never a silent MDP step
            log.event(f"round stopped: {exc}", session=rnd.session, round=rnd.round,
                      error=type(exc).__name__,
                      report=getattr(exc, "report", None) or {})  # fmt: skip
            raise
        total += sum(x.reward for x in steps)
        n_steps = len(steps_logged) + len(steps)
        log.round_marker(
            rnd.session, rnd.round, "end", list(rnd.task), team_reward=total, steps=n_steps
        )
        self.rewards[f"{rnd.session}/{rnd.round}"] = total
        team.round_finished(rnd, total, n_steps)
        if rnd.session.startswith("train"):
            self.pending = {"team_reward": total, "session": rnd.session, "round": rnd.round}

    # -- the whole session -------------------------------------------------------------------------
    def run(self, *, resume: bool = False, base=None) -> SessionResult:
        self.resume() if resume else self.open()
        try:
            start_index = self.build_robot(base)
        except BaseException:
            self.log.close()
            raise
        loaded = self.robot_state is not None
        self._read_prior()
        resumed_from = self.log.last_position() if resume else None
        try:
            if resume:
                self._note_resume(start_index, loaded, resumed_from)
            else:
                self.team.introduce(INTRO)
            for index, rnd in enumerate(self.rounds):
                if index < start_index:
                    continue
                task = FireTask(*rnd.task, initial=rnd.initial)
                mrng = np.random.default_rng(round_seed(self.seed, index))
                model_key = approximate_model(rnd.task, self.cfg.model_noise, mrng)
                wind, dryness = model_key
                model = FireTask(wind, dryness, initial=rnd.initial)
                play_seed = round_seed(self.seed, index, -1)
                self.catch_up(index, rnd, model, model_key, loaded and index == start_index)
                steps_logged, state, total = self.replay(rnd, task, model, play_seed)
                if (rnd.session, rnd.round) in self.done_rounds:
                    # Finished before the kill: only its questionnaire may still be due.
                    if rnd.session.startswith("train") and not self._has_record(
                        "questionnaire", rnd.session, rnd.round
                    ):
                        self.pending = {"team_reward": total, "session": rnd.session,
                                        "round": rnd.round}  # fmt: skip
                    continue
                self.play(rnd, task, model, play_seed, steps_logged, state, total)
            if self.pending is not None:
                self.questionnaire(self.pending)
                self.pending = None
            self.post_questionnaire()
        except (SessionAborted, KeyboardInterrupt) as exc:
            reason = exc.reason if isinstance(exc, SessionAborted) else "interrupted (Ctrl-C)"
            last = self.log.last_position()
            try:
                self.log.event(ABORTED, reason=reason, last_position=list(last) if last else None)
            except LogFileError:  # pragma: no cover - the log says what it can
                pass
            raise
        finally:
            self.log.close()
        return SessionResult(
            self.participant, self.condition, self.log_path, self.rewards, resumed_from
        )

    def _note_resume(self, start_index: int, loaded: bool, resumed_from) -> None:
        later = sum(
            1 for r in self.rounds[start_index + 1 :] if (r.session, r.round) in self.starts
        )
        if loaded and later and self.progress:
            self.progress(
                f"the checkpoint is of round {start_index + 1}; rebuilding the robot by "
                f"replaying the {later} later rounds logged since"
            )
        self.log.event(
            RESUMED,
            last_position=list(resumed_from) if resumed_from else None,
            checkpoint_round=start_index if loaded else None,
            replayed_rounds=later,
        )


def _finite(d: dict) -> dict:
    out: dict[str, float | list[float]] = {}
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
