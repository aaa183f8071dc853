"""ε-greedy Q-learning on small MDPs whose optimal Q is known (paper §3)."""

from __future__ import annotations

import numpy as np
import pytest
from _learning_helpers import RIGHT, chain, grid3, optimal_q, two_agent_chain

from perturb_robot.learning import q_learning
from perturb_robot.learning.params import QParams

FAST = QParams(alpha=0.5, epsilon=0.2)  # a deterministic MDP converges for any α; 0.5 is quick


@pytest.fixture(scope="module")
def chain5():
    return chain(5)


@pytest.fixture(scope="module")
def learned(chain5):
    return q_learning(chain5, 2000, params=FAST, seed=0)


def test_true_chain_values(chain5):
    """The reference: from cell k, RIGHT reaches the goal in 4 − k steps, worth 20 − (4 − k)."""
    Q = optimal_q(chain5)
    for s in range(4):
        assert Q[s, RIGHT] == 20 - (4 - s)
        assert Q[s].max() == Q[s, RIGHT] and np.sum(Q[s] == Q[s].max()) == 1


def test_greedy_policy_is_optimal_on_the_chain(chain5, learned):
    for s in range(4):
        assert int(np.argmax(learned.Q[s])) == RIGHT, learned.Q[s]


def test_values_match_the_true_values(chain5, learned):
    steps = 4 - np.arange(4)
    np.testing.assert_allclose(learned.Q[:4, RIGHT], -1.0 * steps + 20, atol=1e-6)
    np.testing.assert_allclose(learned.Q, optimal_q(chain5), atol=1e-3)
    assert np.all(learned.Q[4] == 0.0)  # the goal is never a start and is never updated


def test_default_parameters_also_converge_on_the_chain(chain5):
    result = q_learning(chain5, 5000, seed=1)  # α = 0.05, ε = 0.1
    assert all(int(np.argmax(result.Q[s])) == RIGHT for s in range(4))
    np.testing.assert_allclose(result.Q[:4, RIGHT], [16, 17, 18, 19], atol=0.05)


def test_discounting_matches_value_iteration(chain5):
    params = QParams(alpha=0.5, gamma=0.9, epsilon=0.2)
    result = q_learning(chain5, 2000, params=params, seed=2)
    expected = optimal_q(chain5, gamma=0.9)
    # by hand: V(3) = 19, V(2) = −1 + 0.9·19, ...
    assert expected[2, RIGHT] == pytest.approx(-1 + 0.9 * 19)
    np.testing.assert_allclose(result.Q, expected, atol=1e-3)


def test_stochastic_grid_learns_an_optimal_policy():
    task = grid3((2, 2), p_intended=0.8)
    result = q_learning(task, 20000, params=QParams(alpha=0.1), seed=0)
    Q_star = optimal_q(task)
    goal = task.goal_mask()
    for s in np.flatnonzero(~goal):
        assert Q_star[s, np.argmax(result.Q[s])] == pytest.approx(Q_star[s].max()), s
    # a constant step size leaves noise in the values but no bias of more than a step
    np.testing.assert_allclose(result.Q.max(axis=1), Q_star.max(axis=1), atol=1.0)


def test_two_agent_chain_learns_optimal_joint_actions():
    task = two_agent_chain()
    assert (task.n_states, task.n_joint) == (25, 25)
    result = q_learning(task, 5000, params=QParams(alpha=0.5, epsilon=1.0), seed=0)
    Q_star = optimal_q(task)
    # V*(h, r) = 20 − max(steps of either agent to the goal)
    for s in range(25):
        h, r = (cell[1] for cell in task.decode(s))
        if task.is_goal(s):
            continue
        assert Q_star[s].max() == 20 - max(4 - h, 4 - r)
    np.testing.assert_allclose(result.Q, Q_star, atol=1e-6)


# -- the local value Q(s, a_r) ------------------------------------------------------------------
def test_local_q_has_the_robot_shape():
    task = two_agent_chain()
    result = q_learning(task, 200, local=True, seed=0)
    assert result.Q.shape == (25, 25)
    assert result.Q_local.shape == (task.n_states, task.n_actions) == (25, 5)
    assert np.any(result.Q_local != 0.0)
    goal = np.flatnonzero(task.goal_mask())
    assert np.all(result.Q_local[goal] == 0.0)


def test_without_local_no_local_q_is_kept(chain5):
    assert q_learning(chain5, 10).Q_local is None


def test_local_q_equals_joint_q_for_a_single_agent(chain5):
    # one agent: the joint action is the robot's action and both tables see the same updates
    result = q_learning(chain5, 300, local=True, seed=3)
    assert result.Q_local.shape == (5, 5)
    np.testing.assert_array_equal(result.Q_local, result.Q)


def test_local_learning_does_not_change_the_joint_q():
    task = two_agent_chain()
    a = q_learning(task, 300, local=True, seed=4)
    b = q_learning(task, 300, local=False, seed=4)
    np.testing.assert_array_equal(a.Q, b.Q)
    np.testing.assert_array_equal(a.returns, b.returns)


def test_given_local_q_is_copied_and_continued():
    task = two_agent_chain()
    Qr0 = np.full((25, 5), 3.0)
    keep = Qr0.copy()
    result = q_learning(task, 50, Q_local=Qr0, seed=0)
    np.testing.assert_array_equal(Qr0, keep)
    assert result.Q_local is not Qr0
    assert not np.array_equal(result.Q_local, Qr0)


# -- seeds, copies, bookkeeping -----------------------------------------------------------------
def test_same_seed_same_result(chain5):
    a = q_learning(chain5, 300, seed=11, local=True)
    b = q_learning(chain5, 300, seed=11, local=True)
    np.testing.assert_array_equal(a.Q, b.Q)
    np.testing.assert_array_equal(a.Q_local, b.Q_local)
    np.testing.assert_array_equal(a.returns, b.returns)


def test_different_seeds_differ(chain5):
    a = q_learning(chain5, 300, seed=11)
    b = q_learning(chain5, 300, seed=12)
    assert not np.array_equal(a.Q, b.Q)
    assert not np.array_equal(a.returns, b.returns)


def test_input_q_is_copied_not_modified(chain5):
    Q0 = np.arange(25, dtype=float).reshape(5, 5)
    keep = Q0.copy()
    result = q_learning(chain5, 100, Q=Q0, seed=0)
    np.testing.assert_array_equal(Q0, keep)
    assert result.Q is not Q0
    assert not np.array_equal(result.Q, Q0)


def test_zero_episodes_returns_the_initial_q(chain5):
    Q0 = np.full((5, 5), -2.0)
    result = q_learning(chain5, 0, Q=Q0)
    np.testing.assert_array_equal(result.Q, Q0)
    assert result.returns.shape == (0,)
    np.testing.assert_array_equal(q_learning(chain5, 0).Q, np.zeros((5, 5)))


def test_integer_initial_q_is_accepted(chain5):
    result = q_learning(chain5, 5, Q=np.zeros((5, 5), dtype=np.int64))
    assert result.Q.dtype == np.float64


def test_returns_are_episode_returns(chain5):
    result = q_learning(chain5, 400, start="task", seed=5)
    assert result.returns.shape == (400,)
    # from the left end: at best 16 (4 steps); at worst 30 steps at −1 (horizon)
    assert result.returns.max() <= 16.0
    assert result.returns.min() >= -30.0
    # every return is −(steps) or −(steps) + 20: an integer
    np.testing.assert_array_equal(result.returns, np.round(result.returns))
    # learning: late episodes are near-optimal, early ones are not
    assert result.returns[-100:].mean() > result.returns[:20].mean()
    assert result.returns[-100:].mean() > 14.0


def test_horizon_bounds_an_episode(chain5):
    # ε = 1 is a random walk: with H = 2 the goal (4 steps away) cannot be reached
    result = q_learning(chain5, 50, start="task", params=QParams(epsilon=1.0, horizon=2))
    np.testing.assert_array_equal(result.returns, np.full(50, -2.0))
