"""One step's exchange (``communicate``): Fig. 9 run against a partner, the messages said, the
joint action decided and by whom, including a partner that gives no answer in time.

The partners here are tiny scripted implementations of the :class:`Partner` ABC that answer one
fixed way, so each path of the protocol is reached on purpose; the last tests use the simulated
partners and a real fire state.
"""

from __future__ import annotations

import numpy as np
import pytest

from perturb_robot.domains import FireTask
from perturb_robot.domains.fire import encode_fire
from perturb_robot.errors import InvalidParameterError
from perturb_robot.team.exchange import INITIATORS, Exchange, communicate, next_initiator
from perturb_robot.team.partners import (
    Partner,
    RandomPartner,
    RationalPartner,
    SemiRationalPartner,
    Turn,
)
from perturb_robot.team.protocol import (
    AdaptiveThresholds,
    FixedThresholds,
    Message,
    ProtocolOptions,
    joint_values,
)

NAMES = ("A", "B", "C", "D", "E", "WAIT")
A, B, C, D, E, WAIT = range(6)
N = len(NAMES)


class Scripted(Partner):
    """Answers exactly as told and records what it was asked."""

    kind = "scripted"

    def __init__(self, *, opening=None, reply=None, choice=None):
        self.opening, self.reply, self.choice = opening, reply, choice
        self.calls: list[tuple] = []

    def initiate(self, turn):
        self.calls.append(("initiate",))
        return self.opening

    def respond(self, turn, suggestion):
        self.calls.append(("respond", suggestion))
        return self.reply

    def choose(self, turn, robot_action):
        self.calls.append(("choose", robot_action))
        return self.choice


def turn_for(q, feasible=None, seed=0, names=NAMES):
    n = q.shape[0]
    feas = list(range(n)) if feasible is None else list(feasible)
    return Turn(0, q, feas, list(range(q.shape[1])), np.random.default_rng(seed), names)


def fire_table():
    """A 6×6 table over the fire actions.

    Joint argmax: ⟨B, D⟩ = 20. Local values favour A (a'_r = A ≠ D). Column A averages 0, so the
    opening gap is 20: the robot suggests for eps_sugg < 20 and updates for eps_sugg ≥ 20.
    Row C's best response is E (8), row WAIT's best response is D (20 - 1, so ⟨WAIT, D⟩ is the
    best robot action given WAIT, but not the joint argmax).
    """
    q = np.zeros((N, N))
    q[B, D] = 20.0
    q[C, E] = 8.0
    q[C, D] = 3.0
    q[WAIT, D] = 19.0
    q[B, A] = 1.0
    q[E, A] = -1.0
    qr = np.array([5.0, 0.0, 0.0, 1.0, 0.0, 0.0])
    return q, qr


FIRE_Q, FIRE_QR = fire_table()
SUGGEST = FixedThresholds(eps_sugg=5.0, eps_acc=5.0)  # gap 20 > 5: the robot suggests
UPDATE = FixedThresholds(eps_sugg=20.0, eps_acc=5.0)  # gap 20, not > 20: the robot updates


# -- Case 1: the robot suggests ------------------------------------------------------------------
def test_robot_suggestion_accepted():
    p = Scripted(reply=Message("human", "accept", B, D))
    ex = communicate("robot", FIRE_Q, FIRE_QR, p, turn_for(FIRE_Q), SUGGEST)
    assert isinstance(ex, Exchange)
    assert ex.initiator == "robot"
    assert (ex.human_action, ex.robot_action) == (B, D)
    assert ex.decided_by == "partner"
    assert ex.timed_out is False
    assert [(m.sender, m.type) for m in ex.messages] == [("robot", "suggest"), ("human", "accept")]
    sugg = ex.messages[0]
    assert (sugg.human_action, sugg.robot_action) == (B, D)
    assert p.calls == [("respond", sugg)]
    assert ex.suggestion_outcome == "accepted"
    assert ex.messages[0].text(NAMES) == "I suggest: you take fire B, I take fire D."
    assert ex.messages[1].text(NAMES) == "OK, I accept."


def test_robot_suggestion_q_values_record_case1():
    p = Scripted(reply=Message("human", "accept", B, D))
    ex = communicate("robot", FIRE_Q, FIRE_QR, p, turn_for(FIRE_Q), SUGGEST)
    qv = ex.q_values
    assert qv["case"] == 1
    assert qv["a_local"] == A
    assert qv["suggest"] is True
    assert qv["value_best"] == 20.0
    assert qv["value_expected"] == pytest.approx(0.0)
    assert qv["gap"] == pytest.approx(20.0)


def test_robot_suggestion_rejected_best_response():
    # the partner takes C instead; the robot best-responds in row C: E (8)
    p = Scripted(reply=Message("human", "reject", C, None))
    ex = communicate("robot", FIRE_Q, FIRE_QR, p, turn_for(FIRE_Q), SUGGEST)
    assert (ex.human_action, ex.robot_action) == (C, E)
    assert ex.decided_by == "partner"
    assert ex.timed_out is False
    assert [(m.sender, m.type) for m in ex.messages] == [
        ("robot", "suggest"),
        ("human", "reject"),
        ("robot", "update"),
    ]
    assert ex.messages[2].robot_action == E
    assert ex.suggestion_outcome == "rejected"
    texts = [m["text"] for m in ex.message_dicts(NAMES)]
    assert texts == [
        "I suggest: you take fire B, I take fire D.",
        "No, I will take fire C instead.",
        "I will take fire E.",
    ]


def test_robot_suggestion_rejected_default_is_best_response():
    p = Scripted(reply=Message("human", "reject", C, None))
    ex = communicate("robot", FIRE_Q, FIRE_QR, p, turn_for(FIRE_Q), SUGGEST)
    ex2 = communicate(
        "robot", FIRE_Q, FIRE_QR, p, turn_for(FIRE_Q), SUGGEST, on_reject="best_response"
    )
    assert (ex.human_action, ex.robot_action) == (ex2.human_action, ex2.robot_action) == (C, E)


def test_robot_suggestion_rejected_keep():
    p = Scripted(reply=Message("human", "reject", C, None))
    ex = communicate("robot", FIRE_Q, FIRE_QR, p, turn_for(FIRE_Q), SUGGEST, on_reject="keep")
    assert (ex.human_action, ex.robot_action) == (C, D)  # the robot keeps its suggested D
    assert [(m.sender, m.type) for m in ex.messages] == [("robot", "suggest"), ("human", "reject")]
    assert ex.suggestion_outcome == "rejected"
    assert ex.decided_by == "partner"


def test_robot_suggestion_rejected_best_response_equal_to_the_suggestion_adds_no_update():
    # the partner takes WAIT: the best response in row WAIT is D, which the robot already named.
    p = Scripted(reply=Message("human", "reject", WAIT, None))
    ex = communicate("robot", FIRE_Q, FIRE_QR, p, turn_for(FIRE_Q), SUGGEST)
    assert (ex.human_action, ex.robot_action) == (WAIT, D)
    assert [m.type for m in ex.messages] == ["suggest", "reject"]
    assert ex.messages[1].text(NAMES) == "No, I will wait instead."


def test_robot_suggestion_timeout():
    p = Scripted(reply=None)
    ex = communicate("robot", FIRE_Q, FIRE_QR, p, turn_for(FIRE_Q), SUGGEST)
    assert ex.decided_by == "robot-timeout"
    assert ex.timed_out is True
    assert (ex.human_action, ex.robot_action) == (B, D)  # the robot's suggestion stands
    assert [(m.sender, m.type) for m in ex.messages] == [("robot", "suggest")]
    assert ex.suggestion_outcome is None


# -- Case 1: the robot updates -------------------------------------------------------------------
def test_robot_update_then_partner_choice():
    p = Scripted(choice=C)
    ex = communicate("robot", FIRE_Q, FIRE_QR, p, turn_for(FIRE_Q), UPDATE)
    # the robot updates with a'_r = argmax Q(s, a_r) = A (the local table), not the joint D
    assert p.calls == [("choose", A)]
    assert (ex.human_action, ex.robot_action) == (C, A)
    assert ex.decided_by == "partner"
    assert ex.timed_out is False
    assert [(m.sender, m.type) for m in ex.messages] == [("robot", "update")]
    assert ex.messages[0].robot_action == A
    assert ex.messages[0].human_action is None
    assert ex.messages[0].text(NAMES) == "I will take fire A."
    assert ex.suggestion_outcome is None
    assert ex.q_values["suggest"] is False
    assert ex.q_values["a_local"] == A


def test_robot_update_partner_choice_is_returned_as_int():
    p = Scripted(choice=np.int64(E))
    ex = communicate("robot", FIRE_Q, FIRE_QR, p, turn_for(FIRE_Q), UPDATE)
    assert ex.human_action == E and type(ex.human_action) is int


def test_robot_update_then_partner_timeout():
    p = Scripted(choice=None)
    ex = communicate("robot", FIRE_Q, FIRE_QR, p, turn_for(FIRE_Q), UPDATE)
    # the robot decides the human action: argmax_{a_h} Q(s, a_h, a'_r = A) = B (1)
    assert (ex.human_action, ex.robot_action) == (B, A)
    assert ex.decided_by == "robot-timeout"
    assert ex.timed_out is True
    assert [m.type for m in ex.messages] == ["update"]


def test_update_uses_local_argmax_in_case1_when_it_differs_from_the_joint_argmax():
    q = np.array([[0.0, 10.0], [0.0, 0.0]])  # joint argmax ⟨0, 1⟩
    qr = np.array([1.0, 0.0])  # local argmax 0
    th = FixedThresholds(eps_sugg=100.0)
    ex = communicate("robot", q, qr, Scripted(choice=1), turn_for(q, names=("A", "B")), th)
    assert ex.robot_action == 0
    assert ex.messages[0].robot_action == 0


def test_opening_threshold_comes_from_the_thresholds():
    # gap 20: eps_sugg 19.5 suggests, 20 updates (strict >)
    for eps, kind in ((19.5, "suggest"), (20.0, "update"), (0.0, "suggest")):
        th = FixedThresholds(eps_sugg=eps)
        p = Scripted(reply=Message("human", "accept", B, D), choice=B)
        ex = communicate("robot", FIRE_Q, FIRE_QR, p, turn_for(FIRE_Q), th)
        assert ex.messages[0].type == kind


def test_opening_expectation_uses_the_turns_feasible_human_actions():
    # column A over all six: (0 + 1 + 0 + 0 - 1 + 0) / 6 = 0; over {B}: 1 → gap 19
    th = FixedThresholds(eps_sugg=19.5)
    p = Scripted(reply=Message("human", "accept", B, D), choice=B)
    all_ = communicate("robot", FIRE_Q, FIRE_QR, p, turn_for(FIRE_Q), th)
    assert all_.messages[0].type == "suggest"
    only_b = communicate("robot", FIRE_Q, FIRE_QR, p, turn_for(FIRE_Q, feasible=[B]), th)
    assert only_b.q_values["value_expected"] == pytest.approx(1.0)
    assert only_b.messages[0].type == "update"


# -- Case 2: the partner opens -------------------------------------------------------------------
def test_human_update_gets_the_robots_best_response():
    p = Scripted(opening=Message("human", "update", C, None))
    ex = communicate("human", FIRE_Q, FIRE_QR, p, turn_for(FIRE_Q), SUGGEST)
    assert p.calls == [("initiate",)]
    assert ex.initiator == "human"
    assert (ex.human_action, ex.robot_action) == (C, E)
    assert ex.decided_by == "partner"
    assert ex.timed_out is False
    assert [(m.sender, m.type) for m in ex.messages] == [("human", "update"), ("robot", "update")]
    assert ex.messages[1].robot_action == E
    assert [m["text"] for m in ex.message_dicts(NAMES)] == [
        "I will take fire C.",
        "I will take fire E.",
    ]
    assert ex.suggestion_outcome is None
    assert ex.q_values == {
        "case": 2,
        "a_best_response": E,
        "value_best": 8.0,
        "value_suggested": None,
        "joint": np.ravel(FIRE_Q).tolist(),  # the values the partner saw, for the log
    }


def test_human_suggestion_accepted_within_eps_acc():
    # ⟨C, D⟩: 8 - 3 = 5, not > eps_acc 5 → accept
    p = Scripted(opening=Message("human", "suggest", C, D))
    ex = communicate("human", FIRE_Q, FIRE_QR, p, turn_for(FIRE_Q), SUGGEST)
    assert (ex.human_action, ex.robot_action) == (C, D)
    assert [(m.sender, m.type) for m in ex.messages] == [("human", "suggest"), ("robot", "accept")]
    assert ex.messages[0].text(NAMES) == "I suggest: you take fire D, I take fire C."
    assert ex.messages[1].text(NAMES) == "OK, I accept."
    assert ex.decided_by == "partner"
    assert ex.q_values["value_suggested"] == 3.0
    assert ex.suggestion_outcome is None  # only robot suggestions have an outcome


def test_human_suggestion_rejected_beyond_eps_acc():
    # ⟨C, D⟩: 8 - 3 = 5 > eps_acc 4.9 → reject, the robot takes E
    th = FixedThresholds(eps_sugg=5.0, eps_acc=4.9)
    p = Scripted(opening=Message("human", "suggest", C, D))
    ex = communicate("human", FIRE_Q, FIRE_QR, p, turn_for(FIRE_Q), th)
    assert (ex.human_action, ex.robot_action) == (C, E)
    assert [(m.sender, m.type) for m in ex.messages] == [("human", "suggest"), ("robot", "reject")]
    assert ex.messages[1].robot_action == E
    assert ex.messages[1].text(NAMES) == "No, I will take fire E instead."
    assert ex.decided_by == "partner"
    assert ex.timed_out is False


def test_human_opening_timeout_robot_takes_the_joint_argmax():
    p = Scripted(opening=None)
    ex = communicate("human", FIRE_Q, FIRE_QR, p, turn_for(FIRE_Q), SUGGEST)
    assert ex.initiator == "human"
    assert ex.messages == []
    assert (ex.human_action, ex.robot_action) == (B, D)
    assert ex.decided_by == "robot-timeout"
    assert ex.timed_out is True
    joint = np.ravel(FIRE_Q).tolist()
    assert ex.q_values == {"case": 2, "timeout": True, "best_joint": [B, D], "joint": joint}
    assert ex.suggestion_outcome is None


def test_partner_is_asked_only_what_the_path_needs():
    p = Scripted(opening=Message("human", "update", A, None))
    communicate("human", FIRE_Q, FIRE_QR, p, turn_for(FIRE_Q), SUGGEST)
    assert [c[0] for c in p.calls] == ["initiate"]
    p = Scripted(reply=None)
    communicate("robot", FIRE_Q, FIRE_QR, p, turn_for(FIRE_Q), SUGGEST)
    assert [c[0] for c in p.calls] == ["respond"]
    p = Scripted(choice=None)
    communicate("robot", FIRE_Q, FIRE_QR, p, turn_for(FIRE_Q), UPDATE)
    assert [c[0] for c in p.calls] == ["choose"]


# -- thresholds in the exchange ------------------------------------------------------------------
def test_default_thresholds_are_the_fixed_five_and_five():
    p = Scripted(opening=Message("human", "update", C, None))
    ex = communicate("human", FIRE_Q, FIRE_QR, p, turn_for(FIRE_Q))
    assert ex.thresholds == {"rule": "fixed", "eps_sugg": 5.0, "eps_acc": 5.0}


def test_thresholds_snapshot_in_the_exchange():
    th = FixedThresholds(eps_sugg=2.0, eps_acc=3.0)
    p = Scripted(reply=Message("human", "accept", B, D))
    ex = communicate("robot", FIRE_Q, FIRE_QR, p, turn_for(FIRE_Q), th)
    assert ex.thresholds == {"rule": "fixed", "eps_sugg": 2.0, "eps_acc": 3.0}
    th.eps_sugg = 9.0
    assert ex.thresholds["eps_sugg"] == 2.0  # a copy, not a view


def test_adaptive_thresholds_snapshot_is_taken_before_the_observation():
    th = AdaptiveThresholds(eps_max=25.0, scale=5.0, rate=0.5)  # gap 20 ≤ 25: the robot updates
    # the robot updates with A; the partner picks E, the worst in column A (regret 1 - (-1) = 2)
    p = Scripted(choice=E)
    ex1 = communicate("robot", FIRE_Q, FIRE_QR, p, turn_for(FIRE_Q), th)
    assert ex1.messages[0].type == "update"
    assert ex1.thresholds["eps_sugg"] == 25.0
    assert ex1.thresholds["regret"] == 0.0
    assert th.n_observed == 1
    assert th.regret == pytest.approx(1.0)  # 0.5 · 2
    assert th.eps_sugg == pytest.approx(25.0 * np.exp(-1.0 / 5.0))
    ex2 = communicate("robot", FIRE_Q, FIRE_QR, p, turn_for(FIRE_Q), th)
    assert ex2.messages[0].type == "update"  # 25 · e^-0.2 ≈ 20.5 > 20 still
    assert ex2.thresholds["eps_sugg"] == pytest.approx(25.0 * np.exp(-0.2))
    assert ex2.thresholds["regret"] == pytest.approx(1.0)
    assert th.regret == pytest.approx(1.5)  # 1 + 0.5 · (2 − 1)
    assert ex1.thresholds["eps_sugg"] == 25.0  # the first snapshot is unchanged


def test_adaptive_thresholds_observe_the_final_joint_action():
    # human suggestion ⟨C, D⟩ rejected at eps_acc → 0: final ⟨C, E⟩; column E: max 8 = Q(C, E)
    th = AdaptiveThresholds(eps_max=1e-9, scale=1.0, rate=1.0)
    p = Scripted(opening=Message("human", "suggest", C, D))
    ex = communicate("human", FIRE_Q, FIRE_QR, p, turn_for(FIRE_Q), th)
    assert (ex.human_action, ex.robot_action) == (C, E)
    assert th.n_observed == 1
    assert th.regret == 0.0  # C is the best human action in column E


def test_adaptive_thresholds_drive_the_robot_to_suggest_to_a_poor_partner():
    # gap 20 against eps_max 30: the robot first updates; a partner who keeps taking E (regret 2
    # in column A) pulls ε below 20 and the robot starts suggesting.
    th = AdaptiveThresholds(eps_max=30.0, scale=1.0, rate=1.0)
    p = Scripted(choice=E, reply=Message("human", "accept", B, D))
    first = communicate("robot", FIRE_Q, FIRE_QR, p, turn_for(FIRE_Q), th)
    assert first.messages[0].type == "update"
    assert th.eps_sugg == pytest.approx(30.0 * np.exp(-2.0))
    second = communicate("robot", FIRE_Q, FIRE_QR, p, turn_for(FIRE_Q), th)
    assert second.messages[0].type == "suggest"


def test_adaptive_thresholds_grade_the_partner_by_the_robots_values():
    q_robot = np.array([[10.0, 0.0], [0.0, 0.0]])  # given a_r = 0, human 0 is best
    q_partner = np.array([[0.0, 0.0], [10.0, 0.0]])  # the partner believes human 1 is best
    qr = np.array([1.0, 0.0])
    th = AdaptiveThresholds(eps_max=100.0, scale=1.0, rate=1.0)  # the robot updates
    turn = Turn(0, q_partner, [0, 1], [0, 1], np.random.default_rng(0), ("A", "B"))
    ex = communicate("robot", q_robot, qr, Scripted(choice=1), turn, th)
    assert (ex.human_action, ex.robot_action) == (1, 0)
    # by the robot's values the partner's choice cost 10
    assert th.regret == pytest.approx(10.0)


# -- validation and alternation ------------------------------------------------------------------
def test_invalid_initiator_is_rejected_naming_it():
    p = Scripted()
    with pytest.raises(InvalidParameterError) as exc:
        communicate("bob", FIRE_Q, FIRE_QR, p, turn_for(FIRE_Q))
    assert "'bob'" in str(exc.value)
    assert "robot" in str(exc.value) and "human" in str(exc.value)
    assert p.calls == []


def test_invalid_on_reject_is_rejected_naming_it():
    p = Scripted()
    with pytest.raises(InvalidParameterError) as exc:
        communicate("robot", FIRE_Q, FIRE_QR, p, turn_for(FIRE_Q), on_reject="ignore")
    assert "'ignore'" in str(exc.value)
    assert "best_response" in str(exc.value) and "keep" in str(exc.value)
    assert p.calls == []


def test_next_initiator_alternates():
    assert INITIATORS == ("robot", "human")
    assert next_initiator("robot") == "human"
    assert next_initiator("human") == "robot"
    seq = ["robot"]
    for _ in range(5):
        seq.append(next_initiator(seq[-1]))
    assert seq == ["robot", "human"] * 3


def test_suggestion_outcome_on_hand_built_exchanges():
    sugg = Message("robot", "suggest", 0, 0)
    acc = Message("human", "accept", 0, 0)
    rej = Message("human", "reject", 1, None)

    def ex(initiator, msgs):
        return Exchange(initiator, msgs, 0, 0, "partner", False)

    assert ex("robot", [sugg, acc]).suggestion_outcome == "accepted"
    assert ex("robot", [sugg, rej]).suggestion_outcome == "rejected"
    assert ex("robot", [sugg]).suggestion_outcome is None
    assert ex("robot", []).suggestion_outcome is None
    assert ex("robot", [Message("robot", "update", None, 0)]).suggestion_outcome is None
    assert ex("human", [Message("human", "suggest", 0, 0), acc]).suggestion_outcome is None


# -- simulated partners and a real fire state ------------------------------------------------
def test_rational_partner_accepts_every_robot_suggestion_when_values_are_shared():
    # (issue 9: a simulated partner answers a suggestion only with line4="answered")
    rng = np.random.default_rng(7)
    answered = ProtocolOptions(line4="answered")
    for i in range(200):
        q = rng.normal(size=(4, 4)) * 10
        qr = rng.normal(size=4)
        turn = Turn(0, q, [0, 1, 2, 3], [0, 1, 2, 3], np.random.default_rng(i))
        ex = communicate("robot", q, qr, RationalPartner(), turn, FixedThresholds(0.0, 0.0),
                         options=answered)  # fmt: skip
        assert ex.messages[0].type == "suggest"
        assert ex.suggestion_outcome == "accepted"
        assert (ex.human_action, ex.robot_action) == np.unravel_index(np.argmax(q), q.shape)


def test_rational_partner_update_reaches_the_best_response_pair():
    rng = np.random.default_rng(8)
    for i in range(200):
        q = rng.normal(size=(4, 4)) * 10
        qr = rng.normal(size=4)
        turn = Turn(0, q, [0, 1, 2, 3], [0, 1, 2, 3], np.random.default_rng(i))
        ex = communicate("robot", q, qr, RationalPartner(), turn, FixedThresholds(1e9, 0.0))
        a_local = int(np.argmax(qr))
        assert ex.robot_action == a_local
        assert ex.human_action == int(np.argmax(q[:, a_local]))


def test_human_initiated_steps_with_a_rational_partner_and_zero_acceptance_threshold():
    rng = np.random.default_rng(9)
    for i in range(200):
        q = rng.normal(size=(4, 4)) * 10
        turn = Turn(0, q, [0, 1, 2, 3], [0, 1, 2, 3], np.random.default_rng(i))
        partner = RationalPartner(p_suggest=0.5)
        th = FixedThresholds(0.0, 0.0)
        ex = communicate("human", q, rng.normal(size=4), partner, turn, th)
        # the rational partner opens with the joint argmax; the robot accepts or best-responds to it
        assert (ex.human_action, ex.robot_action) == np.unravel_index(np.argmax(q), q.shape)
        assert ex.messages[1].type in ("accept", "update")


FIRE = FireTask(5, 5)
FIRE_STATE = encode_fire((1, 3, 0, 2, 4))  # A, B, D burn; C is out; E burned down


def test_fire_state_feasible_actions():
    assert FIRE.feasible_actions(FIRE_STATE) == [A, B, D, WAIT]


@pytest.mark.parametrize("initiator", ["robot", "human"])
@pytest.mark.parametrize(
    "partner", [RandomPartner(), SemiRationalPartner(), RationalPartner()], ids=lambda p: p.kind
)
def test_partner_decided_human_actions_are_feasible_in_a_fire_state(initiator, partner):
    rng = np.random.default_rng(11)
    feas = FIRE.feasible_actions(FIRE_STATE)
    Q = np.zeros((FIRE.n_states, FIRE.n_joint))
    for i in range(300):
        Q[FIRE_STATE] = rng.normal(size=FIRE.n_joint)
        q = joint_values(Q, FIRE_STATE, FIRE.n_actions)
        qr = rng.normal(size=FIRE.n_actions)
        turn = Turn(FIRE_STATE, q, feas, feas, np.random.default_rng(i), FIRE.action_names)
        th = FixedThresholds(float(rng.integers(0, 4)), float(rng.integers(0, 4)))
        ex = communicate(initiator, q, qr, partner, turn, th)
        # whenever the partner named the human action, it is a burning fire or WAIT
        human_named = initiator == "human" or ex.messages[0].type == "update"
        human_named |= any(m.sender == "human" and m.type == "reject" for m in ex.messages)
        if human_named:
            assert ex.human_action in feas
        for m in ex.messages:
            if m.sender == "human":
                text = m.text(FIRE.action_names)
                assert "fire C" not in text and "fire E" not in text


# -- issue 9: Fig. 9 line 4 as printed, feasible robot actions, the belief -------------------------
class Answering(RandomPartner):
    """A simulated partner that records whether it was asked to answer."""

    def __init__(self):
        super().__init__(p_accept=0.0)
        self.asked = 0

    def respond(self, turn, suggestion):
        self.asked += 1
        return super().respond(turn, suggestion)


def test_line4_returns_the_suggestion_with_a_simulated_partner():
    q = np.zeros((3, 3))
    q[1, 2] = 10.0
    partner = Answering()
    turn = turn_for(q, seed=3)
    ex = communicate("robot", q, np.zeros(3), partner, turn, FixedThresholds(0.0, 0.0))
    assert partner.asked == 0
    assert (ex.human_action, ex.robot_action, ex.decided_by) == (1, 2, "robot")
    assert [m.type for m in ex.messages] == ["suggest"] and not ex.timed_out
    returned = ProtocolOptions(line4="returned")
    ex2 = communicate("robot", q, np.zeros(3), partner, turn, FixedThresholds(0, 0),
                      options=returned)  # fmt: skip
    assert partner.asked == 0 and (ex2.human_action, ex2.robot_action) == (1, 2)


def test_line4_answered_lets_the_partner_reject_and_auto_answers_for_people():
    q = np.zeros((3, 3))
    q[1, 2] = 10.0
    partner = Answering()
    ex = communicate("robot", q, np.zeros(3), partner, turn_for(q), FixedThresholds(0, 0),
                     options=ProtocolOptions(line4="answered"))  # fmt: skip
    assert partner.asked == 1 and ex.messages[1].type == "reject" and ex.human_action != 1
    person = Scripted(reply=Message("human", "accept", 1, 2))  # not a SimulatedPartner
    ex = communicate("robot", q, np.zeros(3), person, turn_for(q), FixedThresholds(0, 0))
    assert person.calls[0][0] == "respond" and ex.decided_by == "partner"


def test_a_returned_suggestion_is_not_graded_as_the_partners_choice():
    q = np.zeros((3, 3))
    q[1, 2] = 30.0  # gap 30 > ε = 10: the robot suggests
    th = AdaptiveThresholds()
    ex = communicate("robot", q, np.zeros(3), RationalPartner(), turn_for(q), th)
    assert ex.decided_by == "robot" and th.n_observed == 0


@pytest.mark.parametrize("opens", ["robot", "human"])
def test_the_robot_never_picks_an_infeasible_action(opens):
    """Burned-out / extinguished fires have tempting values; the robot must not take them."""
    rng = np.random.default_rng(21)
    for i in range(300):
        q = rng.normal(size=(N, N)) * 10
        infeasible = sorted(rng.choice(5, size=rng.integers(1, 5), replace=False).tolist())
        feas = [a for a in range(N) if a not in infeasible]
        q[:, infeasible] += 100.0  # the robot's infeasible columns look best
        turn = Turn(0, q, feas, feas, np.random.default_rng(i), NAMES)
        for partner in (RationalPartner(p_suggest=0.5), RandomPartner()):
            for eps in (0.0, 5.0, 1e9):
                for line4 in ("returned", "answered"):
                    ex = communicate(opens, q, q.max(axis=0), partner, turn,
                                     FixedThresholds(eps, eps),
                                     options=ProtocolOptions(line4=line4))  # fmt: skip
                    assert ex.robot_action in feas and ex.human_action in feas


def test_the_expectation_of_line3_uses_the_belief_when_given():
    q = np.array([[0.0, 4.0], [8.0, 0.0]])
    belief = np.array([[0.25, 0.75], [1.0, 0.0]])  # P(a_h | a_r): row a_r
    qr = np.array([6.0, 4.0])  # Q(s, a_r) = Σ_h P(h | r) q[h, r]
    ex = communicate("robot", q, qr, RationalPartner(), turn_for(q), FixedThresholds(1.9, 0),
                     belief=belief)  # fmt: skip
    assert ex.q_values["a_local"] == 0
    assert ex.q_values["value_expected"] == pytest.approx(6.0)  # 0.25·0 + 0.75·8
    assert ex.q_values["gap"] == pytest.approx(2.0) and ex.q_values["suggest"]
