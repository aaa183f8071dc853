"""Human-Robot-Communicate (paper §6.1, Fig. 9): how the robot suggests, updates, accepts, rejects.

Every step one teammate *initiates*: it either **suggests** a joint action ⟨a_h, a_r⟩ or
**updates** the other with its own action. Initiation alternates; the robot opens every test
session. With ``q[a_h, a_r] = Q(s, a_h, a_r)`` the robot's joint values at the current state and
``qr[a_r] = Q(s, a_r)`` its local values:

Case 1, the robot initiates (lines 1–6). a'_r = argmax_{a_r} Q(s, a_r) (line 2);
⟨a*_h, a*_r⟩ = argmax Q(s, ·, ·). If Q(s, a*_h, a*_r) − E_{a_h}[Q(s, a_h, a'_r)] > ε_sugg the robot
suggests ⟨a*_h, a*_r⟩ (line 4); else it updates the partner with a'_r and the partner chooses a_h
(line 6). E_{a_h} is uniform over the partner's feasible actions unless a belief P(a_h | s) is
given.

Case 2, the partner initiates (lines 7–15). a'_r = argmax_{a_r} Q(s, a*_h, a_r) (line 8). After an
update the robot takes a'_r (line 10). After a suggestion ⟨a*_h, a*_r⟩ it **rejects** and takes
a'_r when Q(s, a*_h, a'_r) − Q(s, a*_h, a*_r) > ε_acc (line 13), else **accepts** (line 15).

Fig. 9 returns the robot's suggestion as the joint action (line 4, ``line4="returned"``: the
simulation study's default). A person may still reject it (§6.2: "the other teammate has the option
to accept or reject it"; ``line4="answered"``, the default for people): the partner names its own
action a_h and the robot best-responds with argmax_{a_r} Q(s, a_h, a_r)
(``on_reject="best_response"``) or keeps its suggested a*_r (``"keep"``).

The robot's local value Q(s, a_r) (§4) is one of :data:`LOCAL_VALUES` (:func:`local_values`):
``"max"`` max_{a_h} Q(s, a_h, a_r); ``"expected"`` Σ_{a_h} P(a_h | s, a_r) Q(s, a_h, a_r) with P
counted from the partner's observed actions (:func:`belief_matrix`); ``"stored"`` a table learned
on the executed robot action, bootstrapped from the joint Q. Every argmax over a_r ranges over the
robot's feasible actions (burning fires and WAIT). The options live in :class:`ProtocolOptions`.

Thresholds are fixed (:class:`FixedThresholds`) or adapted to the partner's observed quality
(:class:`AdaptiveThresholds`). Messages are typed (:class:`Message`) and render as plain English,
reused by the console and by speech.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from perturb_robot.errors import InvalidParameterError
from perturb_robot.team.config import LINE4 as LINE4
from perturb_robot.team.config import LOCAL_VALUES as LOCAL_VALUES
from perturb_robot.team.config import ON_REJECT as ON_REJECT
from perturb_robot.team.config import ProtocolOptions as ProtocolOptions

SENDERS = ("robot", "human")
MESSAGE_TYPES = ("suggest", "update", "accept", "reject")


def check_threshold(name: str, value) -> float:
    """A communication threshold: a finite number ≥ 0."""
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        raise InvalidParameterError(f"{name}={value!r} is not a number: expected a number >= 0")
    v = float(value)
    if not math.isfinite(v) or v < 0:
        raise InvalidParameterError(f"{name}={value!r} is out of range: expected a number >= 0")
    return v


# -- messages ---------------------------------------------------------------------------------
def action_phrase(name: str) -> str:
    """'A' → 'fire A'; 'WAIT' → 'wait'; grid moves lower-cased ('UP' → 'move up')."""
    if name == "WAIT":
        return "wait"
    if len(name) == 1:
        return f"fire {name}"
    return f"move {name.lower()}"


def action_verb(name: str) -> str:
    """What an agent does: 'take fire A', 'wait', 'move up'."""
    phrase = action_phrase(name)
    return f"take {phrase}" if phrase.startswith("fire ") else phrase


@dataclass(frozen=True)
class Message:
    """One utterance of the exchange. ``human_action``/``robot_action`` are action indices (or
    None when the message does not name one)."""

    sender: str
    type: str
    human_action: int | None = None
    robot_action: int | None = None

    def __post_init__(self) -> None:
        if self.sender not in SENDERS:
            raise InvalidParameterError(f"sender {self.sender!r}: expected one of {SENDERS}")
        if self.type not in MESSAGE_TYPES:
            raise InvalidParameterError(f"message type {self.type!r}: expected {MESSAGE_TYPES}")

    def text(self, action_names: Sequence[str]) -> str:
        """Plain English from the sender's point of view."""

        def a(i: int | None) -> str:
            return action_verb(action_names[i]) if i is not None else "do something"

        you, me = (
            (self.human_action, self.robot_action)
            if self.sender == "robot"
            else (self.robot_action, self.human_action)
        )
        own = self.robot_action if self.sender == "robot" else self.human_action
        if self.type == "suggest":
            return f"I suggest: you {a(you)}, I {a(me)}."
        if self.type == "update":
            return f"I will {a(own)}."
        if self.type == "accept":
            return "OK, I accept."
        return f"No, I will {a(own)} instead." if own is not None else "No."

    def to_dict(self, action_names: Sequence[str]) -> dict:
        d: dict[str, str | int] = {
            "sender": self.sender,
            "type": self.type,
            "text": self.text(action_names),
        }
        if self.human_action is not None:
            d["human_action"] = int(self.human_action)
        if self.robot_action is not None:
            d["robot_action"] = int(self.robot_action)
        return d


# -- the decisions of Fig. 9 ------------------------------------------------------------------
def joint_values(Q: np.ndarray, s: int, n_actions: int) -> np.ndarray:
    """Q(s, ·, ·) as an (n_h, n_r) matrix (joint = a_h · n + a_r)."""
    return np.asarray(Q[s], dtype=float).reshape(n_actions, n_actions)


def argmax2(q: np.ndarray) -> tuple[int, int]:
    """⟨a*_h, a*_r⟩ = argmax over the joint matrix (first maximum)."""
    i = int(np.argmax(q))
    return i // q.shape[1], i % q.shape[1]


def _all(n: int, feasible: Sequence[int] | None) -> list[int]:
    return list(range(n)) if feasible is None else [int(a) for a in feasible]


def joint_argmax(
    q: np.ndarray, feasible_h: Sequence[int] | None = None, feasible_r: Sequence[int] | None = None
) -> tuple[int, int]:
    """⟨a*_h, a*_r⟩ over the feasible pairs (first maximum in joint order)."""
    rows, cols = _all(q.shape[0], feasible_h), _all(q.shape[1], feasible_r)
    h, r = argmax2(q[np.ix_(rows, cols)])
    return rows[h], cols[r]


def best_response(q: np.ndarray, a_h: int, feasible_r: Sequence[int] | None = None) -> int:
    """argmax_{a_r} Q(s, a_h, a_r) over the robot's feasible actions (first maximum)."""
    cols = _all(q.shape[1], feasible_r)
    return cols[int(np.argmax(q[a_h, cols]))]


def max_local(Q: np.ndarray, n_actions: int) -> np.ndarray:
    """max_{a_h} Q(s, a_h, a_r) for every state (a table of all states, every a_h)."""
    return np.asarray(Q, dtype=np.float64).reshape(-1, n_actions, n_actions).max(axis=1)


def belief_matrix(counts: np.ndarray, feasible_h: Sequence[int], prior: float) -> np.ndarray:
    """P(a_h | s, a_r) as an (n_r, n_h) matrix from the counts N(s, a_r, a_h) of the partner's
    observed actions: (N + κ/|F|) / (Σ N + κ) over the feasible a_h (F), 0 elsewhere."""
    cols = _all(counts.shape[1], feasible_h)
    P = np.zeros(counts.shape, dtype=float)
    P[:, cols] = np.asarray(counts, dtype=float)[:, cols] + prior / len(cols)
    return P / P.sum(axis=1, keepdims=True)


def local_values(
    q: np.ndarray,
    mode: str,
    feasible_h: Sequence[int] | None = None,
    *,
    belief: np.ndarray | None = None,
    stored: np.ndarray | None = None,
) -> np.ndarray:
    """Q(s, a_r) for every a_r: ``max`` over the feasible a_h, ``expected`` under ``belief``
    (an (n_r, n_h) P(a_h | s, a_r)), or the ``stored`` row."""
    if mode == "max":
        return q[_all(q.shape[0], feasible_h)].max(axis=0)
    if mode == "expected":
        if belief is None:
            raise InvalidParameterError("local_value='expected' needs the belief P(a_h | s, a_r)")
        return np.einsum("rh,hr->r", belief, q)
    if mode == "stored":
        if stored is None:
            raise InvalidParameterError("local_value='stored' needs the stored Q(s, a_r) row")
        return np.asarray(stored, dtype=float)
    raise InvalidParameterError(f"local_value={mode!r}: expected one of {', '.join(LOCAL_VALUES)}")


@dataclass(frozen=True)
class RobotOpening:
    """Case 1's decision: ``suggest`` or not, the values compared, and the actions involved."""

    suggest: bool
    human_action: int  # a*_h
    robot_action: int  # a*_r when suggesting, else a'_r
    best_local: int  # a'_r
    value_best: float  # Q(s, a*_h, a*_r)
    value_expected: float  # E_{a_h}[Q(s, a_h, a'_r)]

    @property
    def gap(self) -> float:
        return self.value_best - self.value_expected


def robot_opening(
    q: np.ndarray,
    qr: np.ndarray,
    eps_sugg: float,
    *,
    feasible_h: Sequence[int] | None = None,
    feasible_r: Sequence[int] | None = None,
    belief_h: np.ndarray | None = None,
) -> RobotOpening:
    """Fig. 9 lines 1–6 (Case 1): suggest ⟨a*_h, a*_r⟩ or update with a'_r.

    a'_r and ⟨a*_h, a*_r⟩ range over the feasible actions; E_{a_h} is uniform over the feasible
    a_h unless ``belief_h`` (P(a_h | s, a'_r)) is given."""
    cols = _all(q.shape[1], feasible_r)
    a_local = cols[int(np.argmax(np.asarray(qr)[cols]))]  # line 2
    rows = _all(q.shape[0], feasible_h)
    a_h, a_r = joint_argmax(q, rows, cols)  # ⟨a*_h, a*_r⟩ among the feasible pairs
    if belief_h is not None:
        w = np.asarray(belief_h, dtype=float)
        expected = float(w @ q[:, a_local] / w.sum())
    else:
        expected = float(np.mean(q[rows, a_local]))
    best = float(q[a_h, a_r])
    suggest = best - expected > eps_sugg  # line 3
    return RobotOpening(suggest, a_h, a_r if suggest else a_local, a_local, best, expected)


@dataclass(frozen=True)
class RobotReply:
    """Case 2's decision. ``accepted`` is None after an update."""

    robot_action: int
    best_response: int  # a'_r
    accepted: bool | None
    value_best: float  # Q(s, a*_h, a'_r)
    value_suggested: float | None  # Q(s, a*_h, a*_r)


def robot_reply(
    q: np.ndarray,
    a_h: int,
    a_r: int | None,
    eps_acc: float,
    *,
    feasible_r: Sequence[int] | None = None,
) -> RobotReply:
    """Fig. 9 lines 7–15 (Case 2): best-respond to an update; accept or reject a suggestion."""
    row = q[a_h]
    a_best = best_response(q, a_h, feasible_r)  # line 8
    if a_r is None:  # line 9
        return RobotReply(a_best, a_best, None, float(row[a_best]), None)  # line 10
    if row[a_best] - row[a_r] > eps_acc:  # line 12
        return RobotReply(a_best, a_best, False, float(row[a_best]), float(row[a_r]))  # line 13
    return RobotReply(int(a_r), a_best, True, float(row[a_best]), float(row[a_r]))  # line 15


# -- thresholds -------------------------------------------------------------------------------
@dataclass
class FixedThresholds:
    """ε_sugg and ε_acc held constant (the paper's protocol)."""

    eps_sugg: float = 5.0
    eps_acc: float = 5.0

    def __post_init__(self) -> None:
        self.eps_sugg = check_threshold("eps_sugg", self.eps_sugg)
        self.eps_acc = check_threshold("eps_acc", self.eps_acc)

    def observe(self, q: np.ndarray, a_h: int, a_r: int) -> None:
        """Fixed thresholds ignore what the partner does."""

    def to_dict(self) -> dict:
        return {"rule": "fixed", "eps_sugg": self.eps_sugg, "eps_acc": self.eps_acc}


@dataclass
class AdaptiveThresholds:
    """Thresholds calibrated to the partner's observed quality (the paper's future work, §6.1:
    "These thresholds may be set statically or tuned dynamically").

    Each time the partner picks an action a_h while the robot's action is a_r, its regret
    ρ = max_{a_h'} Q(s, a_h', a_r) − Q(s, a_h, a_r) ≥ 0 is folded into a running mean ρ̄ (rate
    ``rate``). Both thresholds are ``eps_max · exp(−ρ̄ / scale)``: a partner who chooses as the
    value function would keeps control (ε near ``eps_max``); one who errs hands control to the
    robot (ε → 0: the robot suggests more and accepts less).
    """

    eps_max: float = 10.0
    scale: float = 5.0
    rate: float = 0.2
    regret: float = 0.0
    n_observed: int = 0
    eps_sugg: float = field(init=False)
    eps_acc: float = field(init=False)

    def __post_init__(self) -> None:
        self.eps_max = check_threshold("eps_max", self.eps_max)
        if not self.scale > 0:
            raise InvalidParameterError(f"scale={self.scale!r}: expected > 0")
        if not 0 < self.rate <= 1:
            raise InvalidParameterError(f"rate={self.rate!r}: expected 0 < rate <= 1")
        self._update()

    def _update(self) -> None:
        self.eps_sugg = self.eps_acc = self.eps_max * math.exp(-self.regret / self.scale)

    def observe(self, q: np.ndarray, a_h: int, a_r: int) -> None:
        rho = float(np.max(q[:, a_r]) - q[a_h, a_r])
        self.n_observed += 1
        self.regret += self.rate * (rho - self.regret)
        self._update()

    def to_dict(self) -> dict:
        return {"rule": "adaptive", "eps_sugg": self.eps_sugg, "eps_acc": self.eps_acc,
                "eps_max": self.eps_max, "regret": self.regret}  # fmt: skip


THRESHOLD_RULES = ("fixed", "adaptive")


def make_thresholds(rule: str = "fixed", **kw) -> FixedThresholds | AdaptiveThresholds:
    if rule == "fixed":
        return FixedThresholds(**kw)
    if rule == "adaptive":
        return AdaptiveThresholds(**kw)
    raise InvalidParameterError(f"threshold rule {rule!r}: expected one of {THRESHOLD_RULES}")
