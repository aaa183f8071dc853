"""Simulated partners (§6.2.1): rational, semi-rational, random, and noisy-rational (softmax).

A partner plays the human side of :mod:`~perturb_robot.team.protocol`. Each turn it sees a
:class:`Turn`: the state, its value matrix ``q[a_h, a_r] = Q(s, a_h, a_r)`` (by default the robot's
own value function, the paper's "optimal actions based on the value function"), the feasible
actions and a random generator. Every partner type follows one *choice rule* — which a_h it would
take given the robot's action a_r:

- rational: argmax_{a_h} Q(s, a_h, a_r);
- semi-rational: uniform over the top three a_h by Q(s, a_h, a_r);
- random: uniform over the feasible a_h;
- noisy-rational: softmax, P(a_h) ∝ exp(Q(s, a_h, a_r) / β).

and builds the rest of the protocol on it (docs/readings.md):

- **initiate**: with probability ``p_suggest`` suggest a joint action chosen by the same rule over
  the joint matrix (rational: the joint argmax; semi-rational: one of the top three; random: any
  feasible pair; noisy: softmax over pairs), otherwise update with the a_h of that pair;
- **respond** to the robot's suggestion ⟨a*_h, a*_r⟩: accept if a*_h is among the a_h the rule
  could pick given a*_r (rational: a best response; semi-rational: top three; noisy: if its one
  softmax draw is a*_h), else reject and name its own pick; random: its uniform pick among the
  feasible a_h, accepting when the pick is a*_h (probability 1/|feasible|), else rejecting with the
  pick — or, with an explicit ``p_accept``, accept with that probability;
- **choose** after the robot's update a'_r: the rule's a_h.

A method may return None for "no answer in time" (the console does); the exchange then lets the
robot decide and logs it.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from perturb_robot.errors import InvalidParameterError
from perturb_robot.team.protocol import Message
from perturb_robot.vocabulary import FITTED_PREFIX, PARTNER_TYPES


@dataclass
class Turn:
    """What a partner sees when it must act."""

    state: int
    q: np.ndarray  # (n_h, n_r) values Q(s, a_h, a_r)
    feasible_h: Sequence[int]
    feasible_r: Sequence[int]
    rng: np.random.Generator
    action_names: Sequence[str] = ()
    time_limit: float | None = None


class Partner(ABC):
    """The human side of the protocol: a person at a keyboard, a voice, or a simulated partner.

    Each method may return None: no answer within ``turn.time_limit``.
    """

    kind = "partner"

    @abstractmethod
    def initiate(self, turn: Turn) -> Message | None:
        """Open the step: a human ``suggest`` (both actions) or ``update`` (own action)."""

    @abstractmethod
    def respond(self, turn: Turn, suggestion: Message) -> Message | None:
        """Answer the robot's suggestion: ``accept``, or ``reject`` naming the own action."""

    @abstractmethod
    def choose(self, turn: Turn, robot_action: int) -> int | None:
        """The own action after the robot's update."""

    def describe(self) -> dict:
        return {"type": self.kind}


class SimulatedPartner(Partner):
    """A partner that follows a choice rule: :meth:`candidates` (the a_h it could take given
    a_r) and :meth:`_pick_index` (a choice among joint values)."""

    def __init__(self, p_suggest: float = 0.5) -> None:
        if not 0.0 <= p_suggest <= 1.0:
            raise InvalidParameterError(f"p_suggest={p_suggest!r}: expected 0..1")
        self.p_suggest = float(p_suggest)

    # the choice rule --------------------------------------------------------------------------
    @abstractmethod
    def candidates(self, turn: Turn, a_r: int) -> list[int]:
        """The a_h this partner could choose given a_r (its acceptance set)."""

    def pick(self, turn: Turn, a_r: int) -> int:
        c = self.candidates(turn, a_r)
        return int(c[turn.rng.integers(len(c))])

    def pick_pair(self, turn: Turn) -> tuple[int, int]:
        """A joint action by the same rule over the joint matrix."""
        pairs = [(h, r) for h in turn.feasible_h for r in turn.feasible_r]
        vals = np.array([turn.q[h, r] for h, r in pairs])
        return pairs[int(self._pick_index(vals, turn.rng))]

    @abstractmethod
    def _pick_index(self, vals: np.ndarray, rng: np.random.Generator) -> int:
        """Index of the joint action chosen among values ``vals``."""

    # the protocol -------------------------------------------------------------------------------
    def initiate(self, turn: Turn) -> Message | None:
        a_h, a_r = self.pick_pair(turn)
        if turn.rng.random() < self.p_suggest:
            return Message("human", "suggest", a_h, a_r)
        return Message("human", "update", a_h, None)

    def respond(self, turn: Turn, suggestion: Message) -> Message | None:
        a_h, a_r = suggestion.human_action, suggestion.robot_action
        assert a_h is not None and a_r is not None  # a suggestion names both actions
        if self.accepts(turn, a_h, a_r):
            return Message("human", "accept", a_h, a_r)
        own = self.pick(turn, a_r)
        return Message("human", "reject", own, None)

    def accepts(self, turn: Turn, a_h: int, a_r: int) -> bool:
        return a_h in self.candidates(turn, a_r)

    def choose(self, turn: Turn, robot_action: int) -> int | None:
        return self.pick(turn, robot_action)

    def describe(self) -> dict:
        return {"type": self.kind, "p_suggest": self.p_suggest}


def _top(vals: np.ndarray, k: int) -> np.ndarray:
    """Indices of the k largest values (stable: earlier index first among equals)."""
    return np.argsort(-vals, kind="stable")[:k]


class RationalPartner(SimulatedPartner):
    """Always the best action by the value function (ties: any of the best)."""

    kind = "rational"

    def candidates(self, turn: Turn, a_r: int) -> list[int]:
        hs = list(turn.feasible_h)
        v = turn.q[hs, a_r]
        return [h for h, x in zip(hs, v, strict=True) if x >= v.max() - 1e-12]

    def _pick_index(self, vals, rng):
        best = np.flatnonzero(vals >= vals.max() - 1e-12)
        return int(best[rng.integers(len(best))])


class SemiRationalPartner(SimulatedPartner):
    """Uniform over the top three actions."""

    kind = "semi-rational"

    def __init__(self, p_suggest: float = 0.5, top: int = 3) -> None:
        super().__init__(p_suggest)
        if int(top) < 1:
            raise InvalidParameterError(f"top={top!r}: expected >= 1")
        self.top = int(top)

    def candidates(self, turn: Turn, a_r: int) -> list[int]:
        hs = np.asarray(list(turn.feasible_h))
        return [int(h) for h in hs[_top(turn.q[hs, a_r], self.top)]]

    def _pick_index(self, vals, rng):
        top = _top(vals, self.top)
        return int(top[rng.integers(len(top))])

    def describe(self) -> dict:
        return {**super().describe(), "top": self.top}


class RandomPartner(SimulatedPartner):
    """Uniform over the feasible actions (§6.2.1: "chooses one of the feasible actions with
    uniform probability"). Its answer to a suggestion follows from that choice: it accepts when
    its pick is the suggested a*_h. ``p_accept`` (a number) overrides it: accept with that
    probability, else reject naming another feasible action."""

    kind = "random"

    def __init__(self, p_suggest: float = 0.5, p_accept: float | None = None) -> None:
        super().__init__(p_suggest)
        if p_accept is not None and not 0.0 <= p_accept <= 1.0:
            raise InvalidParameterError(f"p_accept={p_accept!r}: expected 0..1 or None")
        self.p_accept = None if p_accept is None else float(p_accept)

    def candidates(self, turn: Turn, a_r: int) -> list[int]:
        return [int(h) for h in turn.feasible_h]

    def respond(self, turn: Turn, suggestion: Message) -> Message | None:
        a_h, a_r = suggestion.human_action, suggestion.robot_action
        assert a_h is not None and a_r is not None  # a suggestion names both actions
        if self.p_accept is None:
            own = self.pick(turn, a_r)
            if own == a_h:
                return Message("human", "accept", a_h, a_r)
            return Message("human", "reject", own, None)
        others = [h for h in turn.feasible_h if h != a_h]
        if not others or turn.rng.random() < self.p_accept:
            return Message("human", "accept", a_h, a_r)
        return Message("human", "reject", int(others[turn.rng.integers(len(others))]), None)

    def _pick_index(self, vals, rng):
        return int(rng.integers(len(vals)))

    def describe(self) -> dict:
        return {**super().describe(), "p_accept": self.p_accept}


class NoisyRationalPartner(SimulatedPartner):
    """Softmax (Boltzmann) choice with temperature β: β → 0 is rational, β → ∞ random."""

    kind = "noisy-rational"

    def __init__(self, p_suggest: float = 0.5, beta: float = 5.0) -> None:
        super().__init__(p_suggest)
        if not beta > 0:
            raise InvalidParameterError(f"beta={beta!r}: expected > 0")
        self.beta = float(beta)

    def _probs(self, vals: np.ndarray) -> np.ndarray:
        z = (vals - vals.max()) / self.beta
        p = np.exp(z)
        return p / p.sum()

    def pick(self, turn: Turn, a_r: int) -> int:
        hs = list(turn.feasible_h)
        p = self._probs(turn.q[hs, a_r])
        return int(hs[turn.rng.choice(len(hs), p=p)])

    def candidates(self, turn: Turn, a_r: int) -> list[int]:
        return [self.pick(turn, a_r)]

    def respond(self, turn: Turn, suggestion: Message) -> Message | None:
        """One softmax draw given a*_r: accept if it is a*_h, else reject naming the draw."""
        a_h, a_r = suggestion.human_action, suggestion.robot_action
        assert a_h is not None and a_r is not None  # a suggestion names both actions
        own = self.pick(turn, a_r)
        if own == a_h:
            return Message("human", "accept", a_h, a_r)
        return Message("human", "reject", own, None)

    def _pick_index(self, vals, rng):
        return int(rng.choice(len(vals), p=self._probs(vals)))

    def describe(self) -> dict:
        return {**super().describe(), "beta": self.beta}


_CLASSES = {
    "rational": RationalPartner,
    "semi-rational": SemiRationalPartner,
    "random": RandomPartner,
    "noisy-rational": NoisyRationalPartner,
}


def make_partner(kind: str, **kw) -> SimulatedPartner:
    """A simulated partner by name (one of :data:`PARTNER_TYPES`), or ``fitted:PATH``: the
    partner fitted to logs by ``perturb-robot fit-partner`` (:mod:`perturb_robot.team.fitted`)."""
    if isinstance(kind, str) and kind.startswith(FITTED_PREFIX):
        from perturb_robot.team.fitted import load_partner

        if kw:
            raise InvalidParameterError(
                f"partner {kind!r} takes no options ({', '.join(kw)}): its file holds the model"
            )
        return load_partner(kind[len(FITTED_PREFIX) :])
    if kind not in _CLASSES:
        raise InvalidParameterError(
            f"unknown partner {kind!r}: expected one of {', '.join(PARTNER_TYPES)}, or "
            f"{FITTED_PREFIX}PATH (a model from perturb-robot fit-partner)"
        )
    return _CLASSES[kind](**kw)
