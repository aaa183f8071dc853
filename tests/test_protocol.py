"""Human-Robot-Communicate (§6.2, Fig. 9) decision by decision, on hand-built value tables.

``q[a_h, a_r] = Q(s, a_h, a_r)`` is the robot's joint value matrix at one state and ``qr[a_r] =
Q(s, a_r)`` its local values. Case 1 (lines 1–6): the robot opens and either suggests the joint
argmax or updates with a'_r = argmax Q(s, a_r). Case 2 (lines 7–15): the partner opens; the robot
best-responds to an update and accepts or rejects a suggestion by ε_acc. The expected results here
are worked out by hand (or by a loop written independently of the package).
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from perturb_robot.errors import InvalidParameterError
from perturb_robot.team.protocol import (
    AdaptiveThresholds,
    FixedThresholds,
    Message,
    action_phrase,
    argmax2,
    check_threshold,
    joint_values,
    make_thresholds,
    robot_opening,
    robot_reply,
)

NAMES = ("A", "B", "C", "D", "E", "WAIT")
A, B, C, D, E, WAIT = range(6)

# Joint argmax at (a*_h, a*_r) = (1, 2) with value 10; the LOCAL argmax is a'_r = 0, which is not
# the robot part of the joint argmax. Column 0 (a'_r) averages (4 + 1 + 1) / 3 = 2 over all three
# human actions; column 2 (a*_r) averages (0 + 10 + 5) / 3 = 5.
Q_SPLIT = np.array(
    [
        [4.0, 0.0, 0.0],
        [1.0, 0.0, 10.0],
        [1.0, 0.0, 5.0],
    ]
)
QR_SPLIT = np.array([3.0, 1.0, 2.0])  # argmax 0 ≠ 2


# -- joint actions --------------------------------------------------------------------------------
def test_joint_values_reshapes_mixed_radix_with_the_human_most_significant():
    n = 3
    Q = np.arange(2 * n * n, dtype=float).reshape(2, n * n)
    q = joint_values(Q, 1, n)
    assert q.shape == (n, n)
    for a_h in range(n):
        for a_r in range(n):
            assert q[a_h, a_r] == Q[1, a_h * n + a_r]


def test_joint_values_returns_floats_from_an_integer_table():
    Q = np.arange(9).reshape(1, 9)
    q = joint_values(Q, 0, 3)
    assert q.dtype == float
    assert q[2, 1] == 7.0


def test_argmax2_finds_the_joint_argmax():
    assert argmax2(Q_SPLIT) == (1, 2)


def test_argmax2_takes_the_first_maximum_in_joint_order():
    q = np.array([[0.0, 7.0], [7.0, 7.0]])
    assert argmax2(q) == (0, 1)


def test_argmax2_handles_a_rectangular_matrix():
    q = np.zeros((2, 3))
    q[1, 2] = 1.0
    assert argmax2(q) == (1, 2)
    q = np.zeros((3, 2))
    q[2, 0] = 1.0
    assert argmax2(q) == (2, 0)


# -- Case 1: the robot opens (lines 1–6) --------------------------------------------------------
def test_case1_suggests_the_joint_argmax_when_the_gap_exceeds_eps_sugg():
    op = robot_opening(Q_SPLIT, QR_SPLIT, eps_sugg=7.9)
    # gap = Q(s, 1, 2) - E_{a_h}[Q(s, a_h, a'_r = 0)] = 10 - 2 = 8 > 7.9
    assert op.suggest is True
    assert (op.human_action, op.robot_action) == (1, 2)
    assert op.best_local == 0
    assert op.value_best == 10.0
    assert op.value_expected == pytest.approx(2.0)
    assert op.gap == pytest.approx(8.0)


def test_case1_updates_with_the_local_argmax_when_the_gap_is_small():
    op = robot_opening(Q_SPLIT, QR_SPLIT, eps_sugg=8.5)
    assert op.suggest is False
    # Line 6 returns ⟨a_h, a'_r⟩ with a'_r from Q(s, a_r) (line 2), NOT the joint argmax's a*_r.
    assert op.robot_action == 0
    assert op.robot_action == op.best_local
    assert op.robot_action != argmax2(Q_SPLIT)[1]


def test_case1_expectation_uses_the_local_action_column_not_the_joint_argmax_column():
    op = robot_opening(Q_SPLIT, QR_SPLIT, eps_sugg=0.0)
    assert op.value_expected == pytest.approx(np.mean(Q_SPLIT[:, 0]))
    assert op.value_expected != pytest.approx(np.mean(Q_SPLIT[:, 2]))


def test_case1_gap_exactly_equal_to_eps_sugg_updates_because_the_test_is_strict():
    # integer values make the gap exact: best 10, column 0 mean (4+1+1)/3 = 2 → gap 8.
    q = Q_SPLIT
    assert robot_opening(q, QR_SPLIT, eps_sugg=8.0).suggest is False
    assert robot_opening(q, QR_SPLIT, eps_sugg=float(np.nextafter(8.0, 0.0))).suggest is True


def test_case1_zero_gap_with_zero_threshold_updates():
    # every human action equally good with the local action: the gap is 0, not > 0.
    q = np.array([[3.0, 1.0], [3.0, 1.0]])
    op = robot_opening(q, np.array([5.0, 0.0]), eps_sugg=0.0)
    assert op.gap == 0.0
    assert op.suggest is False
    assert op.robot_action == 0


def test_case1_gap_is_never_negative_so_eps_zero_suggests_unless_all_tie():
    # Q(s, a*_h, a*_r) is the maximum of the matrix, so it is >= any average of its entries.
    q = np.array([[1.0, 2.0], [1.0, 0.0]])
    op = robot_opening(q, np.array([0.0, 9.0]), eps_sugg=0.0)  # a'_r = 1: mean(2, 0) = 1
    assert op.best_local == 1
    assert op.gap == pytest.approx(1.0)
    assert op.suggest is True
    assert (op.human_action, op.robot_action) == (0, 1)
    flat = np.ones((2, 2))
    assert robot_opening(flat, np.array([0.0, 9.0]), eps_sugg=0.0).suggest is False


def test_case1_expectation_is_over_the_feasible_human_actions():
    q = np.array(
        [
            [10.0, 0.0],
            [-20.0, 0.0],
            [4.0, 0.0],
        ]
    )
    qr = np.array([1.0, 0.0])  # a'_r = 0
    # all three: mean(10, -20, 4) = -2 → gap 12; feasible {0, 2}: mean(10, 4) = 7 → gap 3
    all_ = robot_opening(q, qr, 5.0)
    assert all_.value_expected == pytest.approx(-2.0)
    assert all_.suggest is True
    feas = robot_opening(q, qr, 5.0, feasible_h=[0, 2])
    assert feas.value_expected == pytest.approx(7.0)
    assert feas.gap == pytest.approx(3.0)
    assert feas.suggest is False
    assert feas.robot_action == 0


def test_case1_feasible_none_means_every_human_action():
    q = np.array([[6.0, 0.0], [0.0, 0.0]])
    qr = np.array([1.0, 0.0])
    assert robot_opening(q, qr, 1.0).value_expected == pytest.approx(3.0)
    assert robot_opening(q, qr, 1.0, feasible_h=[0, 1]).value_expected == pytest.approx(3.0)


def test_case1_expectation_under_a_given_belief():
    q = np.array(
        [
            [10.0, 0.0],
            [-20.0, 0.0],
            [4.0, 0.0],
        ]
    )
    qr = np.array([1.0, 0.0])
    # P(a_h) = (0.5, 0.25, 0.25): 5 - 5 + 1 = 1
    op = robot_opening(q, qr, 8.5, belief_h=np.array([0.5, 0.25, 0.25]))
    assert op.value_expected == pytest.approx(1.0)
    assert op.gap == pytest.approx(9.0)
    assert op.suggest is True
    # a belief on the first human action only: expected 10, gap 0 → update
    op1 = robot_opening(q, qr, 0.0, belief_h=np.array([1.0, 0.0, 0.0]))
    assert op1.value_expected == pytest.approx(10.0)
    assert op1.suggest is False


def test_case1_belief_is_normalised():
    q = np.array([[10.0, 0.0], [-20.0, 0.0], [4.0, 0.0]])
    qr = np.array([1.0, 0.0])
    a = robot_opening(q, qr, 0.0, belief_h=np.array([2.0, 1.0, 1.0]))
    b = robot_opening(q, qr, 0.0, belief_h=np.array([0.5, 0.25, 0.25]))
    assert a.value_expected == pytest.approx(b.value_expected)


def test_case1_uniform_belief_on_the_feasible_set_equals_the_feasible_mean():
    q = np.array([[10.0, 0.0], [-20.0, 0.0], [4.0, 0.0]])
    qr = np.array([1.0, 0.0])
    a = robot_opening(q, qr, 0.0, belief_h=np.array([1.0, 0.0, 1.0]))
    b = robot_opening(q, qr, 0.0, feasible_h=[0, 2])
    assert a.value_expected == pytest.approx(b.value_expected) == pytest.approx(7.0)


def test_case1_local_argmax_ties_take_the_first():
    q = np.zeros((2, 3))
    op = robot_opening(q, np.array([1.0, 2.0, 2.0]), 0.0)
    assert op.best_local == 1


_ints = st.integers(min_value=-20, max_value=20).map(float)


@st.composite
def _case1_inputs(draw):
    n = draw(st.integers(min_value=1, max_value=4))
    q = np.array(draw(st.lists(_ints, min_size=n * n, max_size=n * n))).reshape(n, n)
    qr = np.array(draw(st.lists(_ints, min_size=n, max_size=n)))
    feasible = draw(
        st.lists(st.integers(0, n - 1), min_size=1, max_size=n, unique=True).map(sorted)
    )
    eps = draw(st.integers(0, 30).map(float))
    return q, qr, feasible, eps


@settings(max_examples=150, deadline=None)
@given(_case1_inputs())
def test_case1_matches_fig9_written_out(inputs):
    q, qr, feasible, eps = inputs
    n = q.shape[0]
    # line 2, written as loops
    a_local = max(range(n), key=lambda r: (qr[r], -r))
    best_h, best_r = max(
        ((h, r) for h in feasible for r in range(n)), key=lambda hr: (q[hr], -(hr[0] * n + hr[1]))
    )
    expected = sum(q[h, a_local] for h in feasible) / len(feasible)
    suggest = bool(q[best_h, best_r] - expected > eps)
    op = robot_opening(q, qr, eps, feasible_h=feasible)
    assert op.best_local == a_local
    assert (op.human_action, op.value_best) == (best_h, q[best_h, best_r])
    assert op.value_expected == pytest.approx(expected)
    assert bool(op.suggest) is suggest
    assert op.robot_action == (best_r if suggest else a_local)


# -- Case 2: the partner opens (lines 7–15) -----------------------------------------------------
# Row a*_h = 1: Q(s, 1, ·) = (2, 9, 6): a'_r = 1.
Q_ROW = np.array(
    [
        [50.0, 0.0, 0.0],
        [2.0, 9.0, 6.0],
        [0.0, 0.0, 50.0],
    ]
)


def test_case2_update_gets_the_best_response_given_the_human_action():
    rep = robot_reply(Q_ROW, 1, None, eps_acc=0.0)
    # argmax_{a_r} Q(s, a*_h = 1, a_r) = 1, although the joint argmax elsewhere points at 0 or 2
    assert rep.robot_action == 1
    assert rep.best_response == 1
    assert rep.accepted is None
    assert rep.value_best == 9.0
    assert rep.value_suggested is None


def test_case2_update_best_response_ignores_eps_acc():
    for eps in (0.0, 5.0, 1e9):
        assert robot_reply(Q_ROW, 2, None, eps).robot_action == 2
        assert robot_reply(Q_ROW, 0, None, eps).robot_action == 0


def test_case2_accepts_a_suggestion_within_eps_acc():
    rep = robot_reply(Q_ROW, 1, 2, eps_acc=3.5)  # 9 - 6 = 3 ≤ 3.5
    assert rep.accepted is True
    assert rep.robot_action == 2
    assert rep.best_response == 1
    assert (rep.value_best, rep.value_suggested) == (9.0, 6.0)


def test_case2_accepts_when_the_difference_equals_eps_acc():
    rep = robot_reply(Q_ROW, 1, 2, eps_acc=3.0)  # 9 - 6 = 3, not > 3
    assert rep.accepted is True
    assert rep.robot_action == 2


def test_case2_rejects_a_suggestion_beyond_eps_acc_and_takes_the_best_response():
    rep = robot_reply(Q_ROW, 1, 2, eps_acc=float(np.nextafter(3.0, 0.0)))
    assert rep.accepted is False
    assert rep.robot_action == 1  # a'_r (line 13)
    rep0 = robot_reply(Q_ROW, 1, 0, eps_acc=5.0)  # 9 - 2 = 7 > 5
    assert rep0.accepted is False
    assert rep0.robot_action == 1
    assert rep0.value_suggested == 2.0


def test_case2_accepts_the_best_response_itself_even_at_zero_threshold():
    rep = robot_reply(Q_ROW, 1, 1, eps_acc=0.0)
    assert rep.accepted is True
    assert rep.robot_action == 1


def test_case2_accepts_a_tied_best_at_zero_threshold():
    q = np.array([[4.0, 4.0, 1.0]])
    rep = robot_reply(q, 0, 1, eps_acc=0.0)
    assert rep.best_response == 0
    assert rep.accepted is True
    assert rep.robot_action == 1


def test_case2_never_looks_at_other_rows():
    # rows other than a*_h are huge; the decision is within row a*_h only.
    rep = robot_reply(Q_ROW, 1, 2, eps_acc=0.0)
    assert rep.accepted is False and rep.robot_action == 1


@st.composite
def _case2_inputs(draw):
    n = draw(st.integers(min_value=1, max_value=4))
    q = np.array(draw(st.lists(_ints, min_size=n * n, max_size=n * n))).reshape(n, n)
    a_h = draw(st.integers(0, n - 1))
    a_r = draw(st.one_of(st.none(), st.integers(0, n - 1)))
    eps = draw(st.integers(0, 30).map(float))
    return q, a_h, a_r, eps


@settings(max_examples=150, deadline=None)
@given(_case2_inputs())
def test_case2_matches_fig9_written_out(inputs):
    q, a_h, a_r, eps = inputs
    n = q.shape[1]
    best = max(range(n), key=lambda r: (q[a_h, r], -r))  # line 8
    rep = robot_reply(q, a_h, a_r, eps)
    assert rep.best_response == best
    if a_r is None:  # lines 9-10
        assert rep.accepted is None and rep.robot_action == best
    elif q[a_h, best] - q[a_h, a_r] > eps:  # lines 12-13
        assert rep.accepted is False and rep.robot_action == best
    else:  # line 15
        assert rep.accepted is True and rep.robot_action == a_r


# -- messages -----------------------------------------------------------------------------------
def test_action_phrase():
    assert action_phrase("A") == "fire A"
    assert action_phrase("E") == "fire E"
    assert action_phrase("WAIT") == "wait"
    assert action_phrase("UP") == "move up"
    assert action_phrase("LEFT") == "move left"


def test_robot_suggestion_text():
    m = Message("robot", "suggest", B, D)
    assert m.text(NAMES) == "I suggest: you take fire B, I take fire D."


def test_human_suggestion_text_is_from_the_human_point_of_view():
    m = Message("human", "suggest", B, D)  # the human takes B, the robot D
    assert m.text(NAMES) == "I suggest: you take fire D, I take fire B."


def test_update_texts():
    assert Message("robot", "update", None, D).text(NAMES) == "I will take fire D."
    assert Message("human", "update", A, None).text(NAMES) == "I will take fire A."


def test_wait_renders_as_wait():
    assert "wait" in Message("robot", "update", None, WAIT).text(NAMES)
    assert "WAIT" not in Message("robot", "update", None, WAIT).text(NAMES)
    text = Message("robot", "suggest", WAIT, C).text(NAMES)
    assert "wait" in text and "fire C" in text and "WAIT" not in text


def test_accept_and_reject_texts():
    assert Message("human", "accept", B, D).text(NAMES) == "OK, I accept."
    assert Message("robot", "accept", B, D).text(NAMES) == "OK, I accept."
    assert Message("human", "reject", C, None).text(NAMES) == "No, I will take fire C instead."
    assert Message("robot", "reject", None, E).text(NAMES) == "No, I will take fire E instead."
    assert Message("human", "reject").text(NAMES) == "No."


def test_missing_actions_render_as_do_something():
    assert Message("robot", "update").text(NAMES) == "I will do something."
    assert (
        Message("robot", "suggest", None, A).text(NAMES)
        == "I suggest: you do something, I take fire A."
    )


def test_grid_move_names():
    names = ("UP", "DOWN", "LEFT", "RIGHT", "WAIT")
    assert Message("robot", "suggest", 0, 3).text(names) == (
        "I suggest: you move up, I move right."
    )


def test_message_to_dict():
    d = Message("robot", "suggest", np.int64(B), np.int64(D)).to_dict(NAMES)
    assert d == {
        "sender": "robot",
        "type": "suggest",
        "text": "I suggest: you take fire B, I take fire D.",
        "human_action": 1,
        "robot_action": 3,
    }
    assert type(d["human_action"]) is int and type(d["robot_action"]) is int
    d2 = Message("robot", "update", None, D).to_dict(NAMES)
    assert "human_action" not in d2 and d2["robot_action"] == 3


def test_message_rejects_an_unknown_sender_naming_it():
    with pytest.raises(InvalidParameterError, match="'alien'"):
        Message("alien", "suggest", 0, 0)


def test_message_rejects_an_unknown_type_naming_it():
    with pytest.raises(InvalidParameterError, match="'shout'"):
        Message("robot", "shout", 0, 0)


def test_message_is_immutable():
    m = Message("robot", "update", None, 1)
    with pytest.raises(AttributeError):
        m.robot_action = 2  # type: ignore[misc]


# -- thresholds ---------------------------------------------------------------------------------
@pytest.mark.parametrize("value", [0, 0.0, 2, 2.5, 10, np.float64(5.0), np.int64(3), 1e6])
def test_check_threshold_accepts_finite_non_negative_numbers(value):
    assert check_threshold("eps_sugg", value) == float(value)
    assert type(check_threshold("eps_sugg", value)) is float


@pytest.mark.parametrize(
    "value",
    [-1, -0.001, -1e-300, float("nan"), float("inf"), float("-inf"), np.nan, np.float64("inf")],
)
def test_check_threshold_rejects_out_of_range_naming_the_value(value):
    with pytest.raises(InvalidParameterError) as exc:
        check_threshold("eps_acc", value)
    msg = str(exc.value)
    assert "eps_acc" in msg
    assert repr(value) in msg
    assert ">= 0" in msg


@pytest.mark.parametrize("value", [None, "abc", "", [1.0], {}, object()])
def test_check_threshold_rejects_non_numbers_naming_the_value(value):
    with pytest.raises(InvalidParameterError) as exc:
        check_threshold("eps_sugg", value)
    msg = str(exc.value)
    assert "eps_sugg" in msg
    assert repr(value) in msg
    assert "not a number" in msg or "out of range" in msg


@pytest.mark.parametrize("value", ["5", True])
def test_check_threshold_rejects_numeric_looking_non_numbers(value):
    with pytest.raises(InvalidParameterError, match=repr(value)):
        check_threshold("eps_sugg", value)


def test_fixed_thresholds_defaults_and_to_dict():
    th = FixedThresholds()
    assert (th.eps_sugg, th.eps_acc) == (5.0, 5.0)
    assert th.to_dict() == {"rule": "fixed", "eps_sugg": 5.0, "eps_acc": 5.0}
    th2 = FixedThresholds(0, 10)
    assert th2.to_dict() == {"rule": "fixed", "eps_sugg": 0.0, "eps_acc": 10.0}
    assert type(th2.eps_sugg) is float


@pytest.mark.parametrize(
    ("kw", "name"),
    [
        ({"eps_sugg": -1.0}, "eps_sugg"),
        ({"eps_acc": float("nan")}, "eps_acc"),
        ({"eps_sugg": "x"}, "eps_sugg"),
        ({"eps_acc": float("inf")}, "eps_acc"),
    ],
)
def test_fixed_thresholds_validate(kw, name):
    with pytest.raises(InvalidParameterError, match=name):
        FixedThresholds(**kw)


def test_fixed_thresholds_ignore_observations():
    th = FixedThresholds(2.0, 3.0)
    q = np.array([[0.0, 0.0], [-100.0, -100.0]])
    for _ in range(10):
        th.observe(q, 1, 0)
    assert (th.eps_sugg, th.eps_acc) == (2.0, 3.0)


def test_adaptive_thresholds_start_at_eps_max():
    th = AdaptiveThresholds(eps_max=7.0)
    assert th.eps_sugg == th.eps_acc == 7.0
    assert th.regret == 0.0 and th.n_observed == 0
    assert th.to_dict() == {
        "rule": "adaptive",
        "eps_sugg": 7.0,
        "eps_acc": 7.0,
        "eps_max": 7.0,
        "regret": 0.0,
    }


# a column-wise table: given a_r, the best human action is 0 and the worst is 2 (regret 6 with
# a_r = 0, regret 3 with a_r = 1)
Q_OBS = np.array(
    [
        [10.0, 5.0],
        [7.0, 4.0],
        [4.0, 2.0],
    ]
)


def test_adaptive_thresholds_stay_at_eps_max_for_a_zero_regret_partner():
    th = AdaptiveThresholds(eps_max=10.0)
    for i in range(50):
        a_r = i % 2
        th.observe(Q_OBS, 0, a_r)  # the best response to either robot action
        assert th.eps_sugg == th.eps_acc == 10.0
    assert th.n_observed == 50
    assert th.regret == 0.0


def test_adaptive_thresholds_regret_is_measured_in_the_robot_actions_column():
    # (1, 1): column 1 max 5 - 4 = 1, not the row/joint max
    th = AdaptiveThresholds(eps_max=10.0, scale=5.0, rate=1.0)
    th.observe(Q_OBS, 1, 1)
    assert th.regret == pytest.approx(1.0)
    assert th.eps_sugg == pytest.approx(10.0 * math.exp(-1.0 / 5.0))


def test_adaptive_thresholds_decrease_monotonically_for_a_worst_action_partner():
    th = AdaptiveThresholds(eps_max=10.0, scale=5.0, rate=0.2)
    prev = th.eps_sugg
    rho = 6.0
    limit = 10.0 * math.exp(-rho / 5.0)
    for i in range(200):
        th.observe(Q_OBS, 2, 0)
        # strictly decreasing until the running mean reaches ρ to machine precision
        assert th.eps_sugg < prev if i < 60 else th.eps_sugg <= prev
        assert th.eps_acc == th.eps_sugg
        assert th.eps_sugg > limit - 1e-9
        prev = th.eps_sugg
    # the running mean of a constant regret ρ converges to ρ: ε → eps_max · exp(−ρ / scale)
    assert th.regret == pytest.approx(rho)
    assert th.eps_sugg == pytest.approx(limit)


def test_adaptive_thresholds_go_to_zero_for_a_badly_wrong_partner():
    q = np.array([[0.0], [-500.0]])
    th = AdaptiveThresholds(eps_max=10.0, scale=5.0, rate=0.5)
    values = []
    for _ in range(30):
        th.observe(q, 1, 0)
        values.append(th.eps_sugg)
    assert all(b < a for a, b in itertools.pairwise(values))
    assert values[-1] < 1e-30


def test_adaptive_thresholds_exact_after_known_observations():
    th = AdaptiveThresholds(eps_max=10.0, scale=5.0, rate=0.2)
    th.observe(Q_OBS, 2, 0)  # ρ = 6:  ρ̄ = 0 + 0.2·(6 − 0) = 1.2
    assert th.regret == pytest.approx(1.2)
    assert th.eps_sugg == pytest.approx(10.0 * math.exp(-1.2 / 5.0))
    th.observe(Q_OBS, 1, 1)  # ρ = 1:  ρ̄ = 1.2 + 0.2·(1 − 1.2) = 1.16
    assert th.regret == pytest.approx(1.16)
    th.observe(Q_OBS, 0, 0)  # ρ = 0:  ρ̄ = 1.16 + 0.2·(0 − 1.16) = 0.928
    assert th.regret == pytest.approx(0.928)
    assert th.n_observed == 3
    assert th.eps_sugg == pytest.approx(10.0 * math.exp(-0.928 / 5.0))
    assert th.eps_acc == th.eps_sugg
    d = th.to_dict()
    assert d["regret"] == pytest.approx(0.928)
    assert d["eps_sugg"] == pytest.approx(th.eps_sugg)


def test_adaptive_thresholds_recover_after_good_choices():
    th = AdaptiveThresholds(eps_max=10.0, scale=5.0, rate=0.5)
    th.observe(Q_OBS, 2, 0)
    low = th.eps_sugg
    th.observe(Q_OBS, 0, 0)
    assert low < th.eps_sugg < 10.0


def test_adaptive_thresholds_rate_one_forgets_the_past():
    th = AdaptiveThresholds(eps_max=4.0, scale=2.0, rate=1.0)
    th.observe(Q_OBS, 2, 0)
    th.observe(Q_OBS, 1, 0)  # ρ = 3
    assert th.regret == pytest.approx(3.0)
    assert th.eps_sugg == pytest.approx(4.0 * math.exp(-1.5))


@pytest.mark.parametrize(
    ("kw", "fragment"),
    [
        ({"eps_max": -1.0}, "eps_max=-1.0"),
        ({"eps_max": float("nan")}, "eps_max=nan"),
        ({"scale": 0.0}, "scale=0.0"),
        ({"scale": -2.0}, "scale=-2.0"),
        ({"scale": float("nan")}, "scale=nan"),
        ({"rate": 0.0}, "rate=0.0"),
        ({"rate": 1.5}, "rate=1.5"),
        ({"rate": -0.1}, "rate=-0.1"),
    ],
)
def test_adaptive_thresholds_validate(kw, fragment):
    with pytest.raises(InvalidParameterError) as exc:
        AdaptiveThresholds(**kw)
    assert fragment in str(exc.value)


def test_make_thresholds():
    th = make_thresholds()
    assert isinstance(th, FixedThresholds)
    assert (th.eps_sugg, th.eps_acc) == (5.0, 5.0)
    th = make_thresholds("fixed", eps_sugg=0, eps_acc=10)
    assert (th.eps_sugg, th.eps_acc) == (0.0, 10.0)
    ad = make_thresholds("adaptive", eps_max=3.0, scale=1.0)
    assert isinstance(ad, AdaptiveThresholds)
    assert ad.eps_sugg == 3.0 and ad.scale == 1.0


def test_make_thresholds_unknown_rule_names_it_and_the_choices():
    with pytest.raises(InvalidParameterError) as exc:
        make_thresholds("bayesian")
    msg = str(exc.value)
    assert "'bayesian'" in msg
    assert "fixed" in msg and "adaptive" in msg
