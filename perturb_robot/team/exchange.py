"""One step's communication between the robot and its partner: who opens, what is said, and the
joint action the team takes (Fig. 9 run against a :class:`~perturb_robot.team.partners.Partner`).

:func:`communicate` returns an :class:`Exchange`: the initiator, the typed messages in order, the
final joint action, who decided it (``partner``; ``robot`` when Fig. 9 line 4 returns the robot's
suggestion; ``robot-timeout`` when the partner gave no answer in time) and the Q-values the robot
compared — everything a log record needs, with the robot's joint values ``Q(s, ·, ·)`` the
partner was shown (``q_values["joint"]``, row-major a_h · n + a_r: what a fitted partner is fitted
on, :mod:`~perturb_robot.team.fitted`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from perturb_robot.errors import InvalidParameterError
from perturb_robot.team.partners import Partner, SimulatedPartner, Turn
from perturb_robot.team.protocol import (
    FixedThresholds,
    Message,
    ProtocolOptions,
    best_response,
    joint_argmax,
    robot_opening,
    robot_reply,
)

INITIATORS = ("robot", "human")


@dataclass
class Exchange:
    initiator: str
    messages: list[Message]
    human_action: int
    robot_action: int
    decided_by: str
    timed_out: bool
    q_values: dict = field(default_factory=dict)
    thresholds: dict = field(default_factory=dict)

    def message_dicts(self, action_names: Sequence[str]) -> list[dict]:
        return [m.to_dict(action_names) for m in self.messages]

    @property
    def suggestion_outcome(self) -> str | None:
        """For a robot suggestion: 'accepted' or 'rejected' by the partner; else None."""
        if self.initiator != "robot" or not self.messages or self.messages[0].type != "suggest":
            return None
        if len(self.messages) < 2:
            return None
        return "accepted" if self.messages[1].type == "accept" else "rejected"


def communicate(
    initiator: str,
    q: np.ndarray,
    qr: np.ndarray,
    partner: Partner,
    turn: Turn,
    thresholds=None,
    *,
    on_reject: str | None = None,
    options: ProtocolOptions | None = None,
    belief: np.ndarray | None = None,
) -> Exchange:
    """Run one step's exchange. ``q``: the robot's Q(s, ·, ·) as (n_h, n_r); ``qr``: its
    Q(s, a_r) (:func:`~perturb_robot.team.protocol.local_values`); ``turn``: what the partner sees
    (its own value matrix may differ from ``q``); ``belief``: P(a_h | s, a_r) as (n_r, n_h) when
    the local value is an expectation (line 3's E_{a_h} then uses it); ``options``: Fig. 9 line 4
    and the action after a rejection (``on_reject`` overrides the latter)."""
    if initiator not in INITIATORS:
        raise InvalidParameterError(f"initiator {initiator!r}: expected one of {INITIATORS}")
    opts = options if options is not None else ProtocolOptions()
    if on_reject is not None:
        opts = replace(opts, on_reject=on_reject)
    th = thresholds if thresholds is not None else FixedThresholds()
    th_used = th.to_dict()
    msgs: list[Message] = []
    fh, fr = list(turn.feasible_h), list(turn.feasible_r)
    if initiator == "robot":
        a_local = fr[int(np.argmax(np.asarray(qr)[fr]))]
        bh = None if belief is None else belief[a_local]
        op = robot_opening(q, qr, th.eps_sugg, feasible_h=fh, feasible_r=fr, belief_h=bh)
        qv: dict[str, object] = {
            "case": 1, "a_local": op.best_local, "suggest": op.suggest,
            "value_best": op.value_best, "value_expected": op.value_expected, "gap": op.gap,
        }  # fmt: skip
        if op.suggest:
            sugg = Message("robot", "suggest", op.human_action, op.robot_action)
            msgs.append(sugg)
            if opts.suggestion_returned(isinstance(partner, SimulatedPartner)):  # line 4
                ex = Exchange("robot", msgs, op.human_action, op.robot_action, "robot", False,
                              qv, th_used)  # fmt: skip
                return _with_joint(ex, q)
            reply = partner.respond(turn, sugg)
            if reply is None:
                ex = Exchange("robot", msgs, op.human_action, op.robot_action, "robot-timeout",
                              True, qv, th_used)  # fmt: skip
            elif reply.type == "accept":
                msgs.append(reply)
                ex = Exchange("robot", msgs, op.human_action, op.robot_action, "partner", False,
                              qv, th_used)  # fmt: skip
            else:
                msgs.append(reply)
                assert reply.human_action is not None  # a rejection names the partner's action
                a_h = int(reply.human_action)
                a_r = best_response(q, a_h, fr) if opts.on_reject == "best_response" else (
                    op.robot_action)  # fmt: skip
                if a_r != op.robot_action:
                    msgs.append(Message("robot", "update", None, a_r))
                ex = Exchange("robot", msgs, a_h, a_r, "partner", False, qv, th_used)
        else:
            msgs.append(Message("robot", "update", None, op.best_local))
            chosen = partner.choose(turn, op.best_local)
            if chosen is None:
                a_h = fh[int(np.argmax(q[fh, op.best_local]))]
                ex = Exchange("robot", msgs, a_h, op.best_local, "robot-timeout", True, qv, th_used)
            else:
                ex = Exchange("robot", msgs, int(chosen), op.best_local, "partner", False, qv,
                              th_used)  # fmt: skip
    else:
        opening = partner.initiate(turn)
        if opening is None:
            a_h, a_r = joint_argmax(q, fh, fr)
            qv = {"case": 2, "timeout": True, "best_joint": [a_h, a_r]}
            ex = Exchange("human", msgs, a_h, a_r, "robot-timeout", True, qv, th_used)
        else:
            msgs.append(opening)
            assert opening.human_action is not None  # an opening names the partner's action
            a_h = int(opening.human_action)
            sugg_r: int | None = None
            if opening.type != "update":
                assert opening.robot_action is not None  # a suggestion names both actions
                sugg_r = int(opening.robot_action)
            rep = robot_reply(q, a_h, sugg_r, th.eps_acc, feasible_r=fr)
            qv = {"case": 2, "a_best_response": rep.best_response, "value_best": rep.value_best,
                  "value_suggested": rep.value_suggested}  # fmt: skip
            if rep.accepted is None:
                msgs.append(Message("robot", "update", None, rep.robot_action))
            elif rep.accepted:
                msgs.append(Message("robot", "accept", a_h, rep.robot_action))
            else:
                msgs.append(Message("robot", "reject", None, rep.robot_action))
            ex = Exchange("human", msgs, a_h, rep.robot_action, "partner", False, qv, th_used)
    if not ex.timed_out:  # grade the partner's own choices, by the robot's values
        th.observe(q, ex.human_action, ex.robot_action)
    return _with_joint(ex, q)


def _with_joint(ex: Exchange, q: np.ndarray) -> Exchange:
    """The joint values the partner saw, for the log (finite: Q-tables hold no infinities)."""
    ex.q_values["joint"] = [float(x) for x in np.ravel(q)]
    return ex


def next_initiator(initiator: str) -> str:
    """Initiation alternates every step."""
    if initiator not in INITIATORS:
        raise InvalidParameterError(f"initiator {initiator!r}: expected one of {INITIATORS}")
    return "human" if initiator == "robot" else "robot"
