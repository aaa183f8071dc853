"""PRQL: policy reuse in Q-learning (paper Fig. 4, π-reuse inside the Fig. 3 loop)."""

from __future__ import annotations

import numpy as np
import pytest
from _learning_helpers import CORNERS3, RIGHT, chain, grid3, optimal_q

from perturb_robot.errors import InvalidParameterError
from perturb_robot.learning import evaluate, prql, q_learning, train_library
from perturb_robot.learning.params import QParams, TransferParams
from perturb_robot.learning.prql import greedy_policies

TARGET_GOAL = (2, 2)
N_SEEDS = 40
K = 20  # few episodes: Q-learning from zeros is still far from converged, so runs vary


@pytest.fixture(scope="module")
def target():
    return grid3(TARGET_GOAL, p_intended=0.8)


@pytest.fixture(scope="module")
def other_corners():
    """A library trained on the three corners that are *not* the target's goal."""
    tasks = [grid3(c, p_intended=0.8) for c in CORNERS3 if c != TARGET_GOAL]
    return train_library(tasks, 2000, params=QParams(alpha=0.2), local=False, seed=0).Q


def mean_and_se(x):
    x = np.asarray(x, dtype=float)
    return x.mean(), x.std(ddof=1) / np.sqrt(len(x))


def assert_same_mean(a, b, z=4.0):
    """Two independent samples have means within z standard errors of their difference.

    Each sample is N_SEEDS independent runs (different seeds), so by the CLT the difference of
    means is close to normal with the standard error below; |z| > 4 happens with probability
    ~6e-5 when the true means agree. The seeds are fixed, so the test is deterministic.
    """
    ma, sa = mean_and_se(a)
    mb, sb = mean_and_se(b)
    se = np.hypot(sa, sb)
    assert abs(ma - mb) <= z * se + 1e-9, f"means {ma:.3f} vs {mb:.3f}, se {se:.3f}"


# -- ψ = 0 is Q-learning ------------------------------------------------------------------------
@pytest.fixture(scope="module")
def psi0_runs(target, other_corners):
    q_runs, p_runs = [], []
    for seed in range(N_SEEDS):
        q_runs.append(q_learning(target, K, start="task", seed=seed))
        p_runs.append(
            prql(target, other_corners, K, transfer=TransferParams(psi=0.0), seed=10_000 + seed)
        )
    return q_runs, p_runs


def test_psi_zero_prql_has_q_learning_greedy_returns(target, psi0_runs):
    q_runs, p_runs = psi0_runs
    for mode in ("online", "frozen"):
        q_eval = [evaluate(target, r.Q, 30, mode=mode, seed=i) for i, r in enumerate(q_runs)]
        p_eval = [evaluate(target, r.Q, 30, mode=mode, seed=i) for i, r in enumerate(p_runs)]
        assert_same_mean(q_eval, p_eval)


def test_psi_zero_prql_has_q_learning_training_returns(psi0_runs):
    q_runs, p_runs = psi0_runs
    assert_same_mean([r.returns.mean() for r in q_runs], [r.returns.mean() for r in p_runs])


def test_the_comparison_can_tell_policy_reuse_apart(target, other_corners, psi0_runs):
    # the same statistic with ψ = 1 and only the wrong corners to reuse is far from Q-learning:
    # the equality tests above are not passing for want of power
    q_runs, _ = psi0_runs
    reuse = [
        prql(target, other_corners, K, include_omega=False, seed=seed).returns.mean()
        for seed in range(N_SEEDS)
    ]
    (mq, sq), (mr, sr) = mean_and_se([r.returns.mean() for r in q_runs]), mean_and_se(reuse)
    assert mq - mr > 8 * np.hypot(sq, sr)


def test_empty_library_with_omega_is_exactly_q_learning(target):
    # one choice (Π_Ω): the softmax draws nothing and every episode is ε-greedy Q-learning
    empty = np.zeros((0, target.n_states, target.n_joint))
    result = prql(target, empty, 60, seed=3)
    ref = q_learning(target, 60, start="task", seed=3)
    np.testing.assert_array_equal(result.Q, ref.Q)
    np.testing.assert_array_equal(result.returns, ref.returns)
    assert result.U.tolist() == [60]


# -- the prior ----------------------------------------------------------------------------------
def test_no_prior_starts_from_zeros(target, other_corners):
    result = prql(target, other_corners, 0)
    np.testing.assert_array_equal(result.Q, np.zeros((target.n_states, target.n_joint)))


def test_prior_is_copied(target, other_corners):
    prior = other_corners[1].copy()
    result = prql(target, other_corners, 0, prior=prior)
    np.testing.assert_array_equal(result.Q, prior)
    assert result.Q is not prior
    keep = prior.copy()
    result = prql(target, other_corners, 30, prior=prior, seed=1)
    np.testing.assert_array_equal(prior, keep)
    assert not np.array_equal(result.Q, prior)


def test_prior_of_wrong_shape_is_refused(target, other_corners):
    with pytest.raises(InvalidParameterError, match="prior"):
        prql(target, other_corners, 5, prior=np.zeros((3, 3)))


def test_library_is_never_updated(target, other_corners):
    keep = other_corners.copy()
    prql(target, other_corners, 50, seed=0)
    np.testing.assert_array_equal(other_corners, keep)


# -- π-reuse ------------------------------------------------------------------------------------
def test_always_reusing_an_optimal_policy_earns_its_return():
    task = chain(5)
    Q_star = optimal_q(task)
    transfer = TransferParams(psi=1.0, upsilon=1.0)
    params = QParams(epsilon=0.5)  # exploration is never consulted while ψ_h = 1
    result = prql(task, Q_star[None], 40, include_omega=False, transfer=transfer, params=params)
    np.testing.assert_array_equal(result.returns, np.full(40, 16.0))  # 4 steps: −3 + 19
    assert result.U.tolist() == [40]
    assert result.W[0] == 16.0
    # Q_Ω learned along the reused path only
    assert np.all(result.Q[:4, RIGHT] > 0)
    others = np.delete(result.Q[:4], RIGHT, axis=1)
    np.testing.assert_array_equal(others, 0.0)


def test_reuse_episodes_with_omega_in_the_choice():
    task = chain(5)
    Q_star = optimal_q(task)
    transfer = TransferParams(psi=1.0, upsilon=1.0)
    result = prql(task, Q_star[None], 100, transfer=transfer, seed=2)
    past = result.chosen == 0
    assert past.any() and (~past).any()
    np.testing.assert_array_equal(result.returns[past], 16.0)


def test_weights_and_counts_cover_the_past_policies_and_omega(target, other_corners):
    n = len(other_corners)
    with_omega = prql(target, other_corners, 200, seed=0)
    assert with_omega.W.shape == with_omega.U.shape == (n + 1,)
    assert with_omega.chosen.max() <= n and with_omega.chosen.min() >= 0
    without = prql(target, other_corners, 200, include_omega=False, seed=0)
    assert without.W.shape == without.U.shape == (n,)
    assert without.chosen.max() < n
    for r, m in ((with_omega, n + 1), (without, n)):
        np.testing.assert_array_equal(r.U, np.bincount(r.chosen, minlength=m))
        assert r.U.sum() == 200
        for c in range(m):
            if r.U[c]:
                assert r.W[c] == pytest.approx(r.returns[r.chosen == c].mean(), abs=1e-9)
            else:
                assert r.W[c] == 0.0


def test_omega_wins_once_it_has_learned(target, other_corners):
    # reusing the wrong corners pays less than Q_Ω once it has learned: the last choices are Π_Ω
    result = prql(target, other_corners, 600, seed=0)
    n = len(other_corners)
    assert int(np.argmax(result.W)) == n
    assert np.mean(result.chosen[-100:] == n) > 0.9


def test_empty_library_without_omega_is_refused(target):
    with pytest.raises(InvalidParameterError, match="at least one policy"):
        prql(target, np.zeros((0, target.n_states, target.n_joint)), 5, include_omega=False)


def test_greedy_policies_are_argmax():
    lib = np.array([[[0.0, 2.0, 1.0], [5.0, 0.0, 0.0]], [[3.0, 2.0, 1.0], [0.0, 0.0, 9.0]]])
    pol = greedy_policies(lib)
    assert pol.dtype == np.int64 and pol.shape == (2, 2)
    assert pol.tolist() == [[1, 0], [0, 2]]


def test_given_policies_are_the_librarys_own(target, other_corners):
    a = prql(target, other_corners, 100, seed=9)
    b = prql(target, other_corners, 100, seed=9, policies=greedy_policies(other_corners))
    np.testing.assert_array_equal(a.Q, b.Q)
    good = greedy_policies(other_corners)
    for bad in (good[:1], good - good - 1, good * 0 + target.n_joint, good.tolist()):
        with pytest.raises(InvalidParameterError, match="policies have"):
            prql(target, other_corners, 5, policies=bad)  # shape, values, type


def test_same_seed_same_run(target, other_corners):
    a = prql(target, other_corners, 100, seed=9)
    b = prql(target, other_corners, 100, seed=9)
    c = prql(target, other_corners, 100, seed=10)
    np.testing.assert_array_equal(a.Q, b.Q)
    np.testing.assert_array_equal(a.chosen, b.chosen)
    assert not np.array_equal(a.returns, c.returns)
