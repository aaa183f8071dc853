"""Fig. 9's exchange (Human-Robot-Communicate, §6.1) as turns of an environment, for learners that
choose their own messages.

:func:`~perturb_robot.team.exchange.communicate` runs the exchange with the robot deciding by its
Q-values; here each teammate's choice is an environment action instead, and the rules of the
exchange stay those of ``communicate``:

- Every MDP step one teammate **initiates**; initiation alternates and the robot opens the first
  step. The initiator **suggests** a joint action ⟨a_h, a_r⟩ or **updates** the other with its own
  action (phase ``open``).
- The other **replies** (phase ``reply``): after an update it updates with its own action; after a
  suggestion it **accepts** or **rejects** naming its own action.
- After a rejection the human keeps its suggested a*_h (Fig. 9 line 13). When the robot's
  suggestion is rejected, the robot either names its action again (phase ``revise``: the learner's
  own best response, ``on_reject="best_response"``, the project's default reading) or keeps its
  suggested a*_r (``"keep"``).

A speaker's action is a pair ``(own, hint)``: its own action, and ``hint`` = 0 for "no
suggestion" or 1 + the action it suggests for the other. Every pair means something in every
phase, so no action is ever illegal: opening, ``hint`` 0 updates with ``own`` and ``hint`` k
suggests ⟨own, k − 1⟩; replying to a suggestion, ``own`` equal to the suggested action accepts and
any other ``own`` rejects naming it; replying to an update or revising, ``own`` is the action and
``hint`` is not used.

The messages are the typed :class:`~perturb_robot.team.protocol.Message` of the console and the
logs. In an observation they are rows ``(type, a_h + 1, a_r + 1)``, 0 for "none", one row each for
the opening, the reply and the revision of the current step.
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces

from perturb_robot.errors import InvalidParameterError, InvalidStateError
from perturb_robot.team.exchange import INITIATORS, next_initiator
from perturb_robot.team.protocol import MESSAGE_TYPES, ON_REJECT, SENDERS, Message

PHASES = ("open", "reply", "revise")
#: Message type codes in observations; 0 is "no message".
TYPE_CODES = {t: i + 1 for i, t in enumerate(MESSAGE_TYPES)}
N_ROWS = len(PHASES)


def check_on_reject(on_reject: str) -> str:
    if on_reject not in ON_REJECT:
        raise InvalidParameterError(f"on_reject={on_reject!r}: expected one of {ON_REJECT}")
    return on_reject


def message_space(n_actions: int) -> spaces.MultiDiscrete:
    """The current step's messages: rows (type, a_h + 1, a_r + 1) for open, reply, revise."""
    row = [len(MESSAGE_TYPES) + 1, n_actions + 1, n_actions + 1]
    return spaces.MultiDiscrete(np.array([row] * N_ROWS, dtype=np.int64))


def speaker_action_space(n_actions: int) -> spaces.MultiDiscrete:
    """A speaker's action: (own action, 0 or 1 + the action suggested for the other)."""
    return spaces.MultiDiscrete(np.array([n_actions, n_actions + 1], dtype=np.int64))


def other(sender: str) -> str:
    return "human" if sender == "robot" else "robot"


def _slot(sender: str, action: int) -> dict:
    return {"human_action": action} if sender == "human" else {"robot_action": action}


def _own(msg: Message) -> int | None:
    return msg.human_action if msg.sender == "human" else msg.robot_action


class Dialogue:
    """The state of one MDP step's exchange: initiator, phase and the messages so far."""

    def __init__(self, n_actions: int, *, on_reject: str = "best_response") -> None:
        self.n_actions = int(n_actions)
        self.on_reject = check_on_reject(on_reject)
        self.begin("robot")

    def begin(self, initiator: str) -> None:
        """Start a new MDP step's exchange, opened by ``initiator``."""
        if initiator not in INITIATORS:
            raise InvalidParameterError(f"initiator {initiator!r}: expected one of {INITIATORS}")
        self.initiator = initiator
        self.phase = "open"
        self.messages: list[Message] = []
        self.joint: tuple[int, int] | None = None

    def next_step(self) -> None:
        """The exchange of the next MDP step: the other teammate opens."""
        self.begin(next_initiator(self.initiator))

    @property
    def speaker(self) -> str:
        """Who says the next message."""
        return other(self.initiator) if self.phase == "reply" else self.initiator

    # -- actions → messages ---------------------------------------------------------------------
    def utter(self, own, hint=0) -> Message:
        """What the speaker's action ``(own, hint)`` says in the current phase."""
        own = self._action("own", own, self.n_actions)
        hint = self._action("hint", hint, self.n_actions + 1)
        x = self.speaker
        if self.joint is not None:
            raise InvalidStateError("this step's exchange is complete: begin the next one")
        if self.phase == "open":
            if hint == 0:
                return Message(x, "update", **_slot(x, own))
            return Message(x, "suggest", **_slot(x, own), **_slot(other(x), hint - 1))
        if self.phase == "reply":
            opening = self.messages[0]
            if opening.type == "suggest":
                suggested = opening.human_action if x == "human" else opening.robot_action
                if own == suggested:
                    return Message(x, "accept", opening.human_action, opening.robot_action)
                return Message(x, "reject", **_slot(x, own))
            return Message(x, "update", **_slot(x, own))
        return Message(x, "update", **_slot(x, own))

    @staticmethod
    def _action(name: str, value, n: int) -> int:
        if isinstance(value, bool) or not isinstance(value, int | np.integer):
            raise InvalidStateError(f"{name}={value!r} must be an integer 0..{n - 1}")
        if not 0 <= int(value) < n:
            raise InvalidStateError(f"{name}={value!r} is out of range: expected 0..{n - 1}")
        return int(value)

    # -- messages → the joint action ------------------------------------------------------------
    def receive(self, msg: Message) -> tuple[int, int] | None:
        """Take the speaker's message; returns ⟨a_h, a_r⟩ once the exchange is complete."""
        if self.joint is not None:
            raise InvalidStateError("this step's exchange is complete: begin the next one")
        if msg.sender != self.speaker:
            raise InvalidStateError(
                f"{msg.sender} spoke in phase {self.phase!r}, but it is the {self.speaker}'s turn"
            )
        allowed = {
            "open": ("suggest", "update"),
            "reply": ("accept", "reject") if self._suggested() else ("update",),
            "revise": ("update",),
        }[self.phase]
        if msg.type not in allowed:
            raise InvalidStateError(
                f"a {msg.type!r} message in phase {self.phase!r}: expected {' or '.join(allowed)}"
            )
        need: tuple[str, ...] = ()
        if msg.type == "suggest":
            need = ("human_action", "robot_action")
        elif msg.type in ("update", "reject"):
            need = ("human_action",) if msg.sender == "human" else ("robot_action",)
        for field in need:
            value = getattr(msg, field)
            if value is None or not 0 <= int(value) < self.n_actions:
                raise InvalidStateError(
                    f"{msg.type} message without a valid {field} ({value!r}): expected 0.."
                    f"{self.n_actions - 1}"
                )
        self.messages.append(msg)
        x = self.initiator
        if self.phase == "open":
            self.phase = "reply"
            return None
        opening = self.messages[0]
        if self.phase == "reply":
            if msg.type == "accept":
                return self._done(opening.human_action, opening.robot_action)
            if msg.type == "update":
                return self._done_with(x, _own(opening), _own(msg))
            if x == "robot" and self.on_reject == "best_response":
                self.phase = "revise"
                return None
            kept = opening.human_action if x == "human" else opening.robot_action
            return self._done_with(x, kept, _own(msg))
        return self._done_with(x, _own(msg), _own(self.messages[1]))

    def _suggested(self) -> bool:
        return bool(self.messages) and self.messages[0].type == "suggest"

    def _done_with(self, initiator: str, own_i, own_other) -> tuple[int, int]:
        if initiator == "human":
            return self._done(own_i, own_other)
        return self._done(own_other, own_i)

    def _done(self, a_h, a_r) -> tuple[int, int]:
        self.joint = (int(a_h), int(a_r))
        return self.joint

    # -- observation ----------------------------------------------------------------------------
    def encode(self) -> np.ndarray:
        """This step's messages as :func:`message_space` rows."""
        out = np.zeros((N_ROWS, 3), dtype=np.int64)
        for i, m in enumerate(self.messages):
            out[i, 0] = TYPE_CODES[m.type]
            out[i, 1] = 0 if m.human_action is None else m.human_action + 1
            out[i, 2] = 0 if m.robot_action is None else m.robot_action + 1
        return out

    def observation(self, viewer: str) -> dict:
        """What ``viewer`` sees of the exchange (everything said is heard by both)."""
        return {
            "phase": np.int64(PHASES.index(self.phase)),
            "initiator": np.int64(SENDERS.index(self.initiator)),
            "speaking": np.int64(self.speaker == viewer),
            "messages": self.encode(),
        }


def dialogue_spaces(n_actions: int) -> dict[str, spaces.Space]:
    """The spaces of :meth:`Dialogue.observation`."""
    return {
        "phase": spaces.Discrete(len(PHASES)),
        "initiator": spaces.Discrete(len(SENDERS)),
        "speaking": spaces.Discrete(2),
        "messages": message_space(n_actions),
    }
