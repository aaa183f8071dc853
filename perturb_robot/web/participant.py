"""The participant in the browser: the human side of the protocol (Fig. 9) and the questionnaire
answered on the page, through a :class:`~perturb_robot.web.channel.Channel`.

Answers come from the page as small JSON objects naming the prompt they answer:

- opening a step: ``{"type": "suggest", "human": h, "robot": r}`` or ``{"type": "update",
  "human": h}``;
- after the robot's suggestion: ``{"type": "accept"}`` or ``{"type": "reject", "human": h}``;
- after the robot's update: ``{"type": "choose", "human": h}``;
- a questionnaire: ``{"answers": {statement key: 1..5, ...}}`` — every statement, each 1..5;
- the introduction: ``{"type": "continue"}``.

Actions are indices into the task's action names (fires A–E, then WAIT). Anything else is refused
and the prompt stays open; a countdown that ends returns None, so the robot decides, as at the
console.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Any

from perturb_robot.domains.fire import FireTask, decode_fire
from perturb_robot.team.partners import Partner, Turn
from perturb_robot.team.protocol import Message
from perturb_robot.team.roles import Participant, run_in_thread
from perturb_robot.team.session import POST_BLOCK
from perturb_robot.web.channel import Channel


def _action(value: Any, n: int) -> int | None:
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value < n:
        return None
    return value


def _fires(state: int) -> list[int]:
    return [int(x) for x in decode_fire(state)]


class BrowserPartner(Partner):
    """The human side of the protocol, answered on the participant's page."""

    kind = "human-browser"

    def __init__(self, channel: Channel) -> None:
        self.channel = channel

    def _turn_payload(self, turn: Turn) -> dict[str, Any]:
        return {
            "fires": _fires(turn.state),
            "actions": list(turn.action_names),
            "feasible_human": [int(h) for h in turn.feasible_h],
        }

    def initiate(self, turn: Turn) -> Message | None:
        n = len(turn.action_names)

        def parse(v: dict) -> Message | None:
            h = _action(v.get("human"), n)
            if v.get("type") == "suggest":
                r = _action(v.get("robot"), n)
                return None if h is None or r is None else Message("human", "suggest", h, r)
            if v.get("type") == "update":
                return None if h is None else Message("human", "update", h, None)
            return None

        self.channel.show(opener="you", robot_message=None)
        return self.channel.ask("initiate", self._turn_payload(turn), turn.time_limit, parse)

    def respond(self, turn: Turn, suggestion: Message) -> Message | None:
        n = len(turn.action_names)
        text = suggestion.text(turn.action_names)

        def parse(v: dict) -> Message | None:
            if v.get("type") == "accept":
                return Message("human", "accept", suggestion.human_action, suggestion.robot_action)
            h = _action(v.get("human"), n)
            if v.get("type") == "reject" and h is not None:
                return Message("human", "reject", h, None)
            return None

        self.channel.show(opener="robot", robot_message=text)
        payload = {
            **self._turn_payload(turn),
            "robot_message": text,
            "suggestion": [suggestion.human_action, suggestion.robot_action],
        }
        return self.channel.ask("respond", payload, turn.time_limit, parse)

    def choose(self, turn: Turn, robot_action: int) -> int | None:
        n = len(turn.action_names)
        text = Message("robot", "update", None, robot_action).text(turn.action_names)

        def parse(v: dict) -> int | None:
            return _action(v.get("human"), n) if v.get("type") == "choose" else None

        self.channel.show(opener="robot", robot_message=text)
        payload = {**self._turn_payload(turn), "robot_message": text, "robot_action": robot_action}
        return self.channel.ask("choose", payload, turn.time_limit, parse)


class BrowserIO(Participant):
    """The session's participant on a web page (see module docstring)."""

    def __init__(self, channel: Channel, clock: Callable[[], float] = time.monotonic) -> None:
        self.channel = channel
        self.partner = BrowserPartner(channel)
        self._clock = clock
        self._total = 0.0

    def introduce(self, text: str) -> None:
        self.channel.show(phase="intro", intro=text)
        self.channel.ask(
            "continue",
            {"text": text},
            None,
            lambda v: True if v.get("type") == "continue" else None,
        )

    def round_started(self, rnd, task: FireTask, state: int) -> None:
        self._total = 0.0
        self.channel.show(
            phase="round",
            round={
                "session": rnd.session,
                "round": rnd.round,
                "task": list(rnd.task),
                "label": task.task_label(),
                "test": bool(rnd.test),
            },
            fires=_fires(state),
            actions=list(task.action_names),
            step=0,
            team_reward=0.0,
            last=None,
            opener=None,
            robot_message=None,
        )

    def round_resumed(self, steps: int, team_reward: float) -> None:
        self._total = float(team_reward)
        self.channel.show(step=steps, team_reward=self._total)

    def step_done(self, task, result, texts) -> None:
        ex = result.exchange
        self._total += float(result.reward)
        names = task.action_names
        self.channel.show(
            fires=_fires(result.next_state),
            step=int(result.step) + 1,
            team_reward=self._total,
            robot_message=None,
            last={
                "messages": [
                    {"from": "robot" if m.sender == "robot" else "you", "text": m.text(names)}
                    for m in ex.messages
                ],
                "you": names[ex.human_action],
                "robot": names[ex.robot_action],
                "timed_out": bool(ex.timed_out),
                "reward": float(result.reward),
                "before": _fires(result.state),
            },
        )

    def round_finished(self, rnd, team_reward: float, steps: int) -> None:
        self.channel.show(
            phase="round-over",
            team_reward=float(team_reward),
            finished={"session": rnd.session, "round": rnd.round, "steps": steps},
        )

    def ask(self, statements: dict[str, str], context: dict) -> dict[str, int]:
        keys = list(statements)

        def parse(v: dict) -> dict[str, int] | None:
            answers = v.get("answers")
            if not isinstance(answers, dict) or set(answers) != set(keys):
                return None
            out = {}
            for k in keys:
                a = answers[k]
                if isinstance(a, bool) or not isinstance(a, int) or not 1 <= a <= 5:
                    return None
                out[k] = a
            return out

        self.channel.show(phase="questionnaire")
        title = (
            "The tests are over: about the test tasks, please rate each statement"
            if context.get("block") == POST_BLOCK
            else "While the robot practises, please rate each statement"
        )
        payload = {"title": title, "statements": [{"key": k, "text": statements[k]} for k in keys]}
        return self.channel.ask("likert", payload, None, parse)

    def wait_for(self, worker: threading.Thread, label: str) -> None:
        t0 = self._clock()
        self.channel.show(phase="robot-learning", learning={"label": label, "seconds": 0.0})
        while worker.is_alive():
            worker.join(0.5)
            self.channel.show(learning={"label": label, "seconds": self._clock() - t0})
        self.channel.show(learning=None)

    def while_robot_learns(self, work: Callable[[], None], label: str) -> None:
        run_in_thread(work, lambda t: self.wait_for(t, label))
