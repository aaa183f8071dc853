"""A participant session (§7.2): introduction, two practice rounds, three training sessions of two
rounds with a questionnaire between rounds, three test sessions — logged step by step.

The engine talks to the person (or a simulated partner) and to the embodiment only through
:class:`SessionIO`, so the console, the MuJoCo tabletop and the hardware table plug in without
touching the protocol. Every step is one fsync'd record in the participant's JSONL log
(:mod:`perturb_robot.team.log`); the robot's knowledge is checkpointed when each round starts, so
``resume=True`` continues a killed session at the step after the last logged one, replaying the
logged steps of the interrupted round to rebuild exactly the robot it had.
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
from perturb_robot.errors import InvalidParameterError, LogFileError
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
from perturb_robot.team.log import SessionLog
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
    def ask(self, statements: dict[str, str], context: dict) -> dict[str, int]:
        """The Likert answers (1–5) for one round."""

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


def config_from_dict(d: dict) -> CoLearningConfig:
    """A CoLearningConfig from its ``to_dict()`` (a log header)."""
    d = dict(d)
    params = QParams(**d.pop("params")) if "params" in d else QParams()
    d["test_tasks"] = tuple(tuple(t) for t in d.get("test_tasks", ()))
    return CoLearningConfig(params=params, **d)


def _load_checkpoint(path: Path, log: SessionLog) -> dict | None:
    """The robot as it was when its last round started; refuse to guess without one."""
    started = any(r["kind"] == "round" for r in log.records)
    if not path.exists():
        if started:
            raise LogFileError(
                f"cannot resume {log.path}: its robot checkpoint {path} is missing, and without "
                "it the robot's knowledge cannot be rebuilt exactly (restore the file, or start "
                "a new participant id)"
            )
        return None
    try:
        with np.load(path, allow_pickle=False) as d:
            out = {k: d[k].copy() for k in ("Qs", "Qrs", "active", "index")}
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile, zlib.error) as exc:
        raise LogFileError(
            f"cannot resume {log.path}: checkpoint {path} is unreadable ({exc})"
        ) from None
    return out


def _save_checkpoint(path: Path, robot: Robot, index: int) -> None:
    tmp = path.with_name(path.name + ".part")
    with open(tmp, "wb") as fh:
        np.savez(fh, index=np.array(index), **robot.arrays())
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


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
    """
    cfg = cfg or CoLearningConfig(condition=condition)
    if cfg.condition != condition:
        raise InvalidParameterError(f"cfg.condition {cfg.condition!r} != condition {condition!r}")
    log_path = Path(log_path)
    th = FixedThresholds(**(thresholds or {}))
    rounds = schedule(condition, cfg, practice)
    config = {
        "colearning": cfg.to_dict(),
        "thresholds": th.to_dict(),
        "seed": seed,
        "practice": practice,
        "partner": io.partner.describe(),
    }
    if resume:
        log = SessionLog.open_for_resume(log_path)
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
            robot_state = _load_checkpoint(_checkpoint_path(log_path), log)
        except BaseException:
            log.close()
            raise
    else:
        log = SessionLog.create(
            log_path, participant=participant, condition=condition, config=config
        )
        _checkpoint_path(log_path).unlink(missing_ok=True)  # a stale one from a deleted log
    ckpt = _checkpoint_path(log_path)
    if not resume:
        robot_state = None
    if base is None:
        if progress:
            progress(
                f"offline base Q ({cfg.offline_episodes:,} episodes on the deterministic base task)"
            )
        base = offline_base(cfg.offline_episodes, params=cfg.params, seed=seed)
    robot = Robot(condition, *base)
    done_rounds = set(log.completed_rounds()) if resume else set()
    prior = log.records  # the log as it stood when the session (re)started: one copy
    rewards: dict[str, float] = {}
    for r in prior:
        if r["kind"] == "round" and r["phase"] == "end" and r.get("team_reward") is not None:
            rewards[f"{r['session']}/{r['round']}"] = r["team_reward"]
    resumed_from = log.last_position() if resume else None
    if resume:
        log.event("session resumed", last_position=list(resumed_from) if resumed_from else None)
    else:
        io.introduce(INTRO)
    start_index = 0
    pending: dict | None = None  # a questionnaire due after a training round
    loaded = False
    if resume and robot_state is not None:
        robot.load_arrays(robot_state)
        start_index = int(robot_state["index"])
        loaded = True

    def has_record(kind: str, session: str, rnd_no: int, phase: str | None = None) -> bool:
        return any(
            r["kind"] == kind
            and r.get("session") == session
            and r.get("round") == rnd_no
            and (phase is None or r.get("phase") == phase)
            for r in prior
        )

    try:
        for index, rnd in enumerate(rounds):
            if index < start_index:
                continue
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

            from_checkpoint = resume and index == start_index and loaded
            if from_checkpoint:
                # The robot is as it was when this round started; the log has what came after.
                steps_logged = log.completed_steps(rnd.session, rnd.round)
                if not has_record("round", rnd.session, rnd.round, "start"):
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
                if pending is not None:
                    answers = io.questionnaire(LIKERT, pending, during=work, label=label)
                    log.questionnaire(pending["session"], pending["round"], answers)
                    pending = None
                elif work is not None:
                    io.while_robot_learns(work, label)
                _save_checkpoint(ckpt, robot, index)
                mark_start()
                steps_logged = []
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
            if (rnd.session, rnd.round) in done_rounds:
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
            answers = io.questionnaire(LIKERT, pending)
            log.questionnaire(pending["session"], pending["round"], answers)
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
