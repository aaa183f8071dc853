"""Simulated partners (§6.2.1): rational, semi-rational, random and noisy-rational.

Each partner's choice distribution is checked with fixed seeds and a chi-square or binomial test
against the rule written out here; acceptance rules, the suggestion rate, validation, and a real
fire state (only burning fires and WAIT are feasible) are checked too.
"""

from __future__ import annotations

from collections import Counter

import numpy as np
import pytest
from scipy.stats import binomtest, chisquare

from perturb_robot.domains import FireTask
from perturb_robot.domains.fire import encode_fire
from perturb_robot.errors import InvalidParameterError
from perturb_robot.team.partners import (
    PARTNER_TYPES,
    NoisyRationalPartner,
    Partner,
    RandomPartner,
    RationalPartner,
    SemiRationalPartner,
    SimulatedPartner,
    Turn,
    make_partner,
)
from perturb_robot.team.protocol import Message, joint_values

DRAWS = 4000
P_MIN = 1e-3  # the seeds are fixed, so these tests are deterministic; this is the test's level
A, B, C, D, E, WAIT = range(6)
NAMES = ("A", "B", "C", "D", "E", "WAIT")


def turn(q, feasible_h=None, feasible_r=None, seed=0):
    q = np.asarray(q, dtype=float)
    fh = list(range(q.shape[0])) if feasible_h is None else list(feasible_h)
    fr = list(range(q.shape[1])) if feasible_r is None else list(feasible_r)
    return Turn(0, q, fh, fr, np.random.default_rng(seed), NAMES[: q.shape[0]])


def counts(draws, support):
    c = Counter(draws)
    assert set(c) <= set(support), f"drew {set(c) - set(support)} outside {support}"
    return np.array([c[x] for x in support])


def assert_uniform(draws, support):
    obs = counts(draws, support)
    assert chisquare(obs).pvalue > P_MIN, obs


def assert_matches(draws, support, probs):
    obs = counts(draws, support)
    exp = np.asarray(probs) / np.sum(probs) * len(draws)
    assert chisquare(obs, exp).pvalue > P_MIN, (obs, exp)


def softmax(v, beta):
    z = np.exp((np.asarray(v, dtype=float) - np.max(v)) / beta)
    return z / z.sum()


# Column a_r = 0 ranks the human actions 3 > 1 > 4 > 0 > 2 > 5 (values 9, 7, 5, 3, 1, 0);
# column 1 ranks them 0 > 2 > ... The joint argmax is ⟨3, 0⟩.
Q6 = np.zeros((6, 2))
Q6[:, 0] = [3.0, 7.0, 1.0, 9.0, 5.0, 0.0]
Q6[:, 1] = [8.0, 2.0, 6.0, 1.0, 0.0, 0.0]


# -- rational -----------------------------------------------------------------------------------
def test_rational_always_picks_the_argmax():
    p = RationalPartner()
    t = turn(Q6)
    assert {p.choose(t, 0) for _ in range(200)} == {3}
    assert {p.choose(t, 1) for _ in range(200)} == {0}
    assert p.candidates(t, 0) == [3]


def test_rational_ties_are_uniform_over_the_tied_best():
    q = np.array([[5.0], [9.0], [2.0], [9.0], [9.0], [1.0]])
    p = RationalPartner()
    t = turn(q, seed=1)
    assert p.candidates(t, 0) == [1, 3, 4]
    assert_uniform([p.choose(t, 0) for _ in range(DRAWS)], [1, 3, 4])


def test_rational_tie_tolerance_is_tiny():
    q = np.array([[1.0], [1.0 - 1e-13], [1.0 - 1e-6]])
    assert RationalPartner().candidates(turn(q), 0) == [0, 1]


def test_rational_only_considers_feasible_actions():
    t = turn(Q6, feasible_h=[0, 1, 2, 5])  # the best (3) is not feasible
    p = RationalPartner()
    assert {p.choose(t, 0) for _ in range(200)} == {1}


def test_rational_initiates_with_the_feasible_joint_argmax():
    p = RationalPartner(p_suggest=1.0)
    m = p.initiate(turn(Q6))
    assert (m.sender, m.type, m.human_action, m.robot_action) == ("human", "suggest", 3, 0)
    m = p.initiate(turn(Q6, feasible_h=[0, 1, 2], feasible_r=[0, 1]))
    assert (m.human_action, m.robot_action) == (0, 1)  # Q(0, 1) = 8 beats Q(1, 0) = 7
    u = RationalPartner(p_suggest=0.0).initiate(turn(Q6))
    assert (u.sender, u.type, u.human_action, u.robot_action) == ("human", "update", 3, None)


def test_rational_accepts_a_best_response_and_rejects_otherwise_naming_its_best():
    p = RationalPartner()
    t = turn(Q6)
    acc = p.respond(t, Message("robot", "suggest", 3, 0))
    assert (acc.sender, acc.type, acc.human_action, acc.robot_action) == ("human", "accept", 3, 0)
    rej = p.respond(t, Message("robot", "suggest", 1, 0))
    assert (rej.sender, rej.type, rej.human_action, rej.robot_action) == (
        "human",
        "reject",
        3,
        None,
    )
    # given a_r = 1 the best is 0: a suggestion ⟨3, 1⟩ is rejected in favour of 0
    rej1 = p.respond(t, Message("robot", "suggest", 3, 1))
    assert rej1.type == "reject" and rej1.human_action == 0
    assert p.respond(t, Message("robot", "suggest", 0, 1)).type == "accept"


def test_rational_accepts_any_tied_best():
    q = np.array([[9.0], [9.0], [2.0]])
    p = RationalPartner()
    for h in (0, 1):
        assert p.respond(turn(q), Message("robot", "suggest", h, 0)).type == "accept"
    assert p.respond(turn(q), Message("robot", "suggest", 2, 0)).type == "reject"


def test_rational_rejects_an_infeasible_suggestion():
    p = RationalPartner()
    t = turn(Q6, feasible_h=[0, 1, 2])
    rej = p.respond(t, Message("robot", "suggest", 3, 0))
    assert rej.type == "reject" and rej.human_action == 1


# -- semi-rational ------------------------------------------------------------------------------
def test_semi_rational_is_uniform_over_the_top_three_and_never_a_fourth():
    p = SemiRationalPartner()
    t = turn(Q6, seed=2)
    assert sorted(p.candidates(t, 0)) == [1, 3, 4]
    draws = [p.choose(t, 0) for _ in range(DRAWS)]
    assert set(draws) == {1, 3, 4}
    assert_uniform(draws, [1, 3, 4])
    draws1 = [p.choose(t, 1) for _ in range(DRAWS)]
    assert_uniform(draws1, [0, 2, 1])


def test_semi_rational_top_three_among_the_feasible():
    p = SemiRationalPartner()
    t = turn(Q6, feasible_h=[0, 2, 3, 5], seed=3)  # feasible values 3, 1, 9, 0 → top 3, 0, 2
    assert sorted(p.candidates(t, 0)) == [0, 2, 3]
    assert_uniform([p.choose(t, 0) for _ in range(DRAWS)], [0, 2, 3])


def test_semi_rational_with_fewer_than_three_feasible_uses_them_all():
    p = SemiRationalPartner()
    t = turn(Q6, feasible_h=[2, 5], seed=4)
    assert sorted(p.candidates(t, 0)) == [2, 5]
    assert_uniform([p.choose(t, 0) for _ in range(2000)], [2, 5])


def test_semi_rational_top_parameter():
    t = turn(Q6, seed=5)
    assert sorted(SemiRationalPartner(top=1).candidates(t, 0)) == [3]
    assert sorted(SemiRationalPartner(top=2).candidates(t, 0)) == [1, 3]
    assert_uniform([SemiRationalPartner(top=2).choose(t, 0) for _ in range(2000)], [1, 3])


def test_semi_rational_accepts_iff_in_the_top_three():
    p = SemiRationalPartner()
    t = turn(Q6, seed=6)
    for h in range(6):
        m = p.respond(t, Message("robot", "suggest", h, 0))
        if h in (1, 3, 4):
            assert m.type == "accept" and (m.human_action, m.robot_action) == (h, 0)
        else:
            assert m.type == "reject"
            assert m.human_action in (1, 3, 4)


def test_semi_rational_rejection_is_uniform_over_its_top_three():
    p = SemiRationalPartner()
    t = turn(Q6, seed=7)
    draws = [p.respond(t, Message("robot", "suggest", 5, 0)).human_action for _ in range(DRAWS)]
    assert_uniform(draws, [1, 3, 4])


def test_semi_rational_initiates_with_one_of_the_top_three_pairs():
    # pairs by value: ⟨3,0⟩ 9, ⟨0,1⟩ 8, ⟨1,0⟩ 7, then ⟨2,1⟩ 6 ...
    p = SemiRationalPartner(p_suggest=1.0)
    t = turn(Q6, seed=8)
    draws = []
    for _ in range(DRAWS):
        m = p.initiate(t)
        assert m.type == "suggest"
        draws.append((m.human_action, m.robot_action))
    assert_uniform(draws, [(3, 0), (0, 1), (1, 0)])


# -- random -------------------------------------------------------------------------------------
def test_random_is_uniform_over_all_feasible_actions():
    p = RandomPartner()
    t = turn(Q6, seed=9)
    assert_uniform([p.choose(t, 0) for _ in range(DRAWS)], list(range(6)))


def test_random_is_uniform_over_the_feasible_actions_only():
    p = RandomPartner()
    t = turn(Q6, feasible_h=[1, 2, 5], seed=10)
    draws = [p.choose(t, 0) for _ in range(DRAWS)]
    assert set(draws) == {1, 2, 5}
    assert_uniform(draws, [1, 2, 5])


def test_random_initiates_uniformly_over_feasible_pairs():
    p = RandomPartner(p_suggest=1.0)
    t = turn(Q6, feasible_h=[0, 4, 5], seed=11)
    draws = [(m.human_action, m.robot_action) for m in (p.initiate(t) for _ in range(DRAWS))]
    assert_uniform(draws, [(h, r) for h in (0, 4, 5) for r in (0, 1)])


def test_random_update_is_uniform_over_feasible_actions():
    p = RandomPartner(p_suggest=0.0)
    t = turn(Q6, feasible_h=[0, 4, 5], seed=12)
    msgs = [p.initiate(t) for _ in range(DRAWS)]
    assert all(m.type == "update" and m.robot_action is None for m in msgs)
    assert_uniform([m.human_action for m in msgs], [0, 4, 5])


@pytest.mark.parametrize("p_accept", [0.0, 0.25, 0.5, 0.9, 1.0])
def test_random_accepts_with_p_accept(p_accept):
    p = RandomPartner(p_accept=p_accept)
    t = turn(Q6, seed=13)
    # acceptance does not depend on how good the suggestion is
    for sugg in (Message("robot", "suggest", 3, 0), Message("robot", "suggest", 5, 0)):
        replies = [p.respond(t, sugg) for _ in range(DRAWS)]
        k = sum(m.type == "accept" for m in replies)
        if p_accept in (0.0, 1.0):
            assert k == p_accept * DRAWS
        else:
            assert binomtest(k, DRAWS, p_accept).pvalue > P_MIN
        for m in replies:
            if m.type == "accept":
                assert (m.human_action, m.robot_action) == (
                    sugg.human_action,
                    sugg.robot_action,
                )
            else:
                assert m.type == "reject" and m.robot_action is None


def test_random_rejection_names_a_different_action():
    p = RandomPartner(p_accept=0.0)
    t = turn(Q6, feasible_h=[0, 1, 2], seed=14)
    for _ in range(500):
        m = p.respond(t, Message("robot", "suggest", 1, 0))
        assert m.type == "reject"
        assert m.human_action != 1


@pytest.mark.parametrize("feasible", [[0, 1, 2], [0, 4, 5], [0, 1, 2, 3, 4, 5], [2, 5]])
def test_random_accepts_with_the_uniform_feasible_probability(feasible):
    """Issue 9, §6.2.1 "chooses one of the feasible actions with uniform probability": by default
    the random partner accepts exactly when its uniform pick is the suggested a*_h (1/|F|), and a
    rejection names its pick — so its executed a_h is uniform over F either way."""
    p = RandomPartner()
    assert p.p_accept is None and p.describe()["p_accept"] is None
    t = turn(Q6, feasible_h=feasible, seed=31)
    sugg = Message("robot", "suggest", feasible[0], 0)
    replies = [p.respond(t, sugg) for _ in range(DRAWS)]
    k = sum(m.type == "accept" for m in replies)
    assert binomtest(k, DRAWS, 1 / len(feasible)).pvalue > P_MIN
    own = [m.human_action for m in replies]
    assert all(m.human_action != feasible[0] for m in replies if m.type == "reject")
    assert_uniform(own, feasible)


# -- noisy-rational ------------------------------------------------------------------------------
@pytest.mark.parametrize("beta", [1.0, 2.0, 5.0])
def test_noisy_rational_matches_softmax(beta):
    p = NoisyRationalPartner(beta=beta)
    t = turn(Q6, seed=15)
    draws = [p.choose(t, 0) for _ in range(DRAWS)]
    assert_matches(draws, list(range(6)), softmax(Q6[:, 0], beta))


def test_noisy_rational_softmax_over_the_feasible_only():
    p = NoisyRationalPartner(beta=2.0)
    feas = [0, 2, 5]
    t = turn(Q6, feasible_h=feas, seed=16)
    draws = [p.choose(t, 0) for _ in range(DRAWS)]
    assert_matches(draws, feas, softmax(Q6[feas, 0], 2.0))


def test_noisy_rational_limits():
    t = turn(Q6, seed=17)
    cold = NoisyRationalPartner(beta=1e-3)
    assert {cold.choose(t, 0) for _ in range(300)} == {3}
    hot = NoisyRationalPartner(beta=1e6)
    assert_uniform([hot.choose(t, 0) for _ in range(DRAWS)], list(range(6)))


def test_noisy_rational_is_stable_for_large_values():
    q = np.array([[1e6], [1e6 - 1.0], [-1e6]])
    p = NoisyRationalPartner(beta=1.0)
    t = turn(q, seed=18)
    draws = [p.choose(t, 0) for _ in range(DRAWS)]
    assert 2 not in draws  # exp(-2e6) underflows to probability 0
    assert_matches(draws, [0, 1], softmax(q[:2, 0], 1.0))


def test_noisy_rational_initiates_with_softmax_over_pairs():
    p = NoisyRationalPartner(p_suggest=1.0, beta=3.0)
    t = turn(Q6, seed=19)
    pairs = [(h, r) for h in range(6) for r in range(2)]
    draws = [(m.human_action, m.robot_action) for m in (p.initiate(t) for _ in range(DRAWS))]
    assert_matches(draws, pairs, softmax([Q6[h, r] for h, r in pairs], 3.0))


def test_noisy_rational_accepts_with_the_softmax_probability_of_the_suggestion():
    beta = 2.0
    p = NoisyRationalPartner(beta=beta)
    t = turn(Q6, seed=20)
    probs = softmax(Q6[:, 0], beta)
    for h in (3, 4):
        k = sum(
            p.respond(t, Message("robot", "suggest", h, 0)).type == "accept" for _ in range(DRAWS)
        )
        assert binomtest(k, DRAWS, probs[h]).pvalue > P_MIN


def test_noisy_rational_rejection_names_the_differing_draw():
    beta = 2.0
    p = NoisyRationalPartner(beta=beta)
    t = turn(Q6, seed=21)
    final = []
    for _ in range(DRAWS):
        m = p.respond(t, Message("robot", "suggest", 3, 0))
        if m.type == "reject":
            assert m.human_action != 3
        final.append(m.human_action)
    # one draw: the partner ends up with a_h ~ softmax whether it accepts or rejects
    assert_matches(final, list(range(6)), softmax(Q6[:, 0], beta))


# -- the suggestion rate ------------------------------------------------------------------------
@pytest.mark.parametrize("kind", PARTNER_TYPES)
@pytest.mark.parametrize("p_suggest", [0.0, 0.2, 0.5, 0.8, 1.0])
def test_p_suggest_is_the_fraction_of_suggestions(kind, p_suggest):
    p = make_partner(kind, p_suggest=p_suggest)
    t = turn(Q6, seed=22)
    n = 2000
    msgs = [p.initiate(t) for _ in range(n)]
    k = sum(m.type == "suggest" for m in msgs)
    if p_suggest in (0.0, 1.0):
        assert k == p_suggest * n
    else:
        assert binomtest(k, n, p_suggest).pvalue > P_MIN
    for m in msgs:
        assert m.sender == "human"
        if m.type == "suggest":
            assert m.human_action is not None and m.robot_action is not None
        else:
            assert m.type == "update" and m.human_action is not None and m.robot_action is None


# -- construction -------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("kind", "cls"),
    [
        ("rational", RationalPartner),
        ("semi-rational", SemiRationalPartner),
        ("random", RandomPartner),
        ("noisy-rational", NoisyRationalPartner),
    ],
)
def test_make_partner_by_name(kind, cls):
    p = make_partner(kind)
    assert type(p) is cls
    assert isinstance(p, SimulatedPartner) and isinstance(p, Partner)
    assert p.kind == kind
    assert p.describe()["type"] == kind
    assert p.describe()["p_suggest"] == 0.5


def test_make_partner_passes_parameters():
    assert make_partner("semi-rational", top=2, p_suggest=0.1).describe() == {
        "type": "semi-rational",
        "p_suggest": 0.1,
        "top": 2,
    }
    assert make_partner("random", p_accept=0.3).describe()["p_accept"] == 0.3
    assert make_partner("noisy-rational", beta=0.5).describe()["beta"] == 0.5


def test_make_partner_unknown_name():
    with pytest.raises(InvalidParameterError) as exc:
        make_partner("clairvoyant")
    msg = str(exc.value)
    assert "'clairvoyant'" in msg
    for kind in PARTNER_TYPES:
        assert kind in msg


@pytest.mark.parametrize(
    ("factory", "fragment"),
    [
        (lambda: RationalPartner(p_suggest=1.5), "p_suggest=1.5"),
        (lambda: SemiRationalPartner(p_suggest=-0.1), "p_suggest=-0.1"),
        (lambda: RandomPartner(p_suggest=float("nan")), "p_suggest=nan"),
        (lambda: make_partner("rational", p_suggest=1.5), "p_suggest=1.5"),
        (lambda: NoisyRationalPartner(beta=0), "beta=0"),
        (lambda: NoisyRationalPartner(beta=-1.0), "beta=-1.0"),
        (lambda: NoisyRationalPartner(beta=float("nan")), "beta=nan"),
        (lambda: SemiRationalPartner(top=0), "top=0"),
        (lambda: SemiRationalPartner(top=-3), "top=-3"),
        (lambda: RandomPartner(p_accept=1.5), "p_accept=1.5"),
        (lambda: RandomPartner(p_accept=-0.5), "p_accept=-0.5"),
    ],
)
def test_invalid_parameters_are_rejected_naming_the_value(factory, fragment):
    with pytest.raises(InvalidParameterError) as exc:
        factory()
    assert fragment in str(exc.value)


def test_partner_is_abstract():
    with pytest.raises(TypeError):
        Partner()  # type: ignore[abstract]
    with pytest.raises(TypeError):
        SimulatedPartner()  # type: ignore[abstract]


# -- a real fire state ---------------------------------------------------------------------------
FIRE = FireTask(5, 5)
# A at 1, B at 3, C out (0), D at 2, E burned down (4): feasible A, B, D, WAIT
FIRE_STATE = encode_fire((1, 3, 0, 2, 4))


def fire_turn(seed, q=None):
    feas = FIRE.feasible_actions(FIRE_STATE)
    if q is None:
        Q = np.zeros((FIRE.n_states, FIRE.n_joint))
        # the infeasible human actions (C, E) have the best values: a partner must still skip them
        Q[FIRE_STATE] = np.random.default_rng(seed).normal(size=FIRE.n_joint)
        q = joint_values(Q, FIRE_STATE, FIRE.n_actions)
        q[[C, E], :] += 100.0
    return Turn(FIRE_STATE, q, feas, feas, np.random.default_rng(seed), FIRE.action_names)


def test_fire_state_feasible_actions_are_the_burning_fires_and_wait():
    assert FIRE.feasible_actions(FIRE_STATE) == [A, B, D, WAIT]


def test_random_partner_never_picks_a_fire_that_is_out_or_burned():
    p = RandomPartner(p_suggest=0.5, p_accept=0.0)
    t = fire_turn(23)
    chosen = [p.choose(t, a_r) for a_r in (A, B, D, WAIT) for _ in range(DRAWS // 4)]
    assert_uniform(chosen, [A, B, D, WAIT])
    opened = [p.initiate(t) for _ in range(DRAWS)]
    assert_uniform([m.human_action for m in opened], [A, B, D, WAIT])
    robot_named = [m.robot_action for m in opened if m.type == "suggest"]
    assert set(robot_named) <= {A, B, D, WAIT}
    rejected = [p.respond(t, Message("robot", "suggest", C, A)) for _ in range(DRAWS)]
    assert_uniform([m.human_action for m in rejected], [A, B, D, WAIT])
    for m in opened + rejected:
        text = m.text(FIRE.action_names)
        assert "fire C" not in text and "fire E" not in text


@pytest.mark.parametrize("kind", PARTNER_TYPES)
def test_no_partner_picks_an_infeasible_fire(kind):
    p = make_partner(kind)
    t = fire_turn(24)
    feas = {A, B, D, WAIT}
    for _ in range(500):
        assert p.choose(t, int(t.rng.integers(6))) in feas
        m = p.initiate(t)
        assert m.human_action in feas
        assert m.robot_action is None or m.robot_action in feas


def test_rational_partner_in_a_fire_state_takes_the_best_burning_fire():
    q = np.zeros((6, 6))
    q[:, D] = [5.0, 2.0, 50.0, 1.0, 40.0, 0.0]  # C and E (out, burned) look best but are infeasible
    t = fire_turn(25, q=q)
    assert {RationalPartner().choose(t, D) for _ in range(50)} == {A}
    assert sorted(SemiRationalPartner().candidates(t, D)) == [A, B, D]
