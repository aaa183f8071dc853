"""The two roles around the session engine, kept apart so none wraps another:

- the **participant** decides and answers — the human side of the protocol (:attr:`partner`),
  the questionnaires — and is shown what happens: a person at the console or in the browser, a
  synthetic partner, a spoken partner;
- the **embodiments** show the state and perform the presses: none (the abstract task), the
  MuJoCo table, the hardware board, the robot's voice — any combination, in a list.

The engine calls both through :class:`Team`: every step the embodiments perform the joint action
(a press that fails raises, so the MDP never steps silently), then the MDP steps, then the
embodiments show the new state and the participant sees the step. Progress of the robot's own
work (its catch-up simulation between rounds) is the participant's :meth:`Participant.wait_for`
and the engine's ``progress`` hook, neither of which an embodiment can swallow.
"""

from __future__ import annotations

import threading
from abc import ABC, abstractmethod
from collections.abc import Callable, Mapping, Sequence
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from perturb_robot.domains.fire import FireTask
    from perturb_robot.team.colearning import Round, StepResult
    from perturb_robot.team.partners import Partner

#: Where the engine reports what it is doing (offline learning, a rebuild on resume).
Progress = Callable[[str], None]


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


class Participant(ABC):
    """Who decides and answers (see module docstring)."""

    #: The human side of the protocol (a keyboard, a page, a voice, or a simulated partner).
    partner: Partner
    #: Why an answer :meth:`ask` returns as None is missing (logged as ``missing_reason``).
    missing_reason: str = "not answered"

    @abstractmethod
    def introduce(self, text: str) -> None: ...

    @abstractmethod
    def round_started(self, rnd: Round, task: FireTask, state: int) -> None: ...

    def round_resumed(self, steps: int, team_reward: float) -> None:  # noqa: B027 (optional)
        """The round was resumed after ``steps`` logged steps worth ``team_reward`` so far."""

    @abstractmethod
    def step_done(self, task: FireTask, result: StepResult, texts: list[str]) -> None:
        """Show the step: messages, joint action, new state."""

    @abstractmethod
    def round_finished(self, rnd: Round, team_reward: float, steps: int) -> None: ...

    @abstractmethod
    def ask(self, statements: dict[str, str], context: dict) -> Mapping[str, int | None]:
        """The Likert answers (1–5) to ``statements``: after a training round, or the
        post-experiment block (``context["block"] == "post-experiment"``, with the tests'
        ``test_rewards``); None (or leaving a statement out) for one the participant was not
        asked, with :attr:`missing_reason` saying why. Never invent one."""

    def questionnaire(
        self, statements, context, during=None, label: str = ""
    ) -> Mapping[str, int | None]:
        """Ask the questionnaire while ``during`` (the robot's catch-up simulation) runs."""
        if during is None:
            return self.ask(statements, context)
        out: dict = {}

        def ask_then_wait(worker: threading.Thread) -> None:
            out["answers"] = self.ask(statements, context)
            self.wait_for(worker, label)

        run_in_thread(during, ask_then_wait)
        return out["answers"]

    def step_report(self) -> dict[str, Any] | None:
        """Fields this participant adds to the step's record (e.g. what speech heard and how it
        was confirmed), taken once per step; None for nothing."""
        return None

    def wait_for(self, worker: threading.Thread, label: str) -> None:
        """Show the robot's catch-up (``worker``) until it ends."""
        worker.join()

    def while_robot_learns(self, work: Callable[[], None], label: str) -> None:
        """Run the robot's catch-up simulation when no questionnaire is due (here; a person's
        front end runs it in a thread and shows :meth:`wait_for`)."""
        work()


class Embodiment:
    """What shows the state and performs the presses. Every hook does nothing by default."""

    #: The key of this embodiment's report in a step record's ``embodiment`` field.
    name: str = "embodiment"

    def introduce(self, text: str) -> None:
        """The session begins (a voice may greet the person)."""

    def round_started(self, rnd: Round, task: FireTask, state: int) -> None:
        """Show the round's first state."""

    def perform(self, state: int, human_action: int, robot_action: int) -> dict | None:
        """Carry out the joint action before the MDP steps; raise to refuse the step."""
        return None

    def step_done(self, task: FireTask, result: StepResult, texts: list[str]) -> None:
        """Show the new state (and say the robot's messages)."""

    def round_finished(self, rnd: Round, team_reward: float, steps: int) -> None:
        """The round ended."""

    def close(self) -> None:
        """Release what it holds (a video, a renderer)."""


class Team:
    """The participant and the embodiments as the engine sees them: one call fans out."""

    def __init__(self, participant: Participant, embodiments: Sequence[Embodiment] = ()) -> None:
        names = [e.name for e in embodiments]
        if len(set(names)) != len(names):
            raise ValueError(f"two embodiments share a name: {names}")
        self.participant = participant
        self.embodiments = list(embodiments)

    @property
    def partner(self) -> Partner:
        return self.participant.partner

    def introduce(self, text: str) -> None:
        for e in self.embodiments:
            e.introduce(text)
        self.participant.introduce(text)

    def round_started(self, rnd: Round, task: FireTask, state: int) -> None:
        for e in self.embodiments:
            e.round_started(rnd, task, state)
        self.participant.round_started(rnd, task, state)

    def perform(self, state: int, human_action: int, robot_action: int) -> dict[str, Any] | None:
        reports = {}
        for e in self.embodiments:
            report = e.perform(state, human_action, robot_action)
            if report is not None:
                reports[e.name] = report
        return reports or None

    def step_done(self, task: FireTask, result: StepResult, texts: list[str]) -> None:
        for e in self.embodiments:
            e.step_done(task, result, texts)
        self.participant.step_done(task, result, texts)

    def round_finished(self, rnd: Round, team_reward: float, steps: int) -> None:
        for e in self.embodiments:
            e.round_finished(rnd, team_reward, steps)
        self.participant.round_finished(rnd, team_reward, steps)
