"""Scoring a Q by its greedy execution, and the random-action samples RBDist learns from."""

from __future__ import annotations

import numpy as np
import pytest
from _learning_helpers import UP, WAIT, chain, chi_square_p, grid3, optimal_q, two_agent_chain

from perturb_robot.domains import FireTask
from perturb_robot.errors import InvalidParameterError
from perturb_robot.learning import evaluate, greedy_returns, sample_transitions
from perturb_robot.learning.params import QParams

MODES = ("online", "frozen")


@pytest.fixture(scope="module")
def chain5():
    return chain(5)


@pytest.fixture(scope="module")
def q_star(chain5):
    return optimal_q(chain5)


# -- greedy returns -----------------------------------------------------------------------------
@pytest.mark.parametrize("mode", MODES)
def test_optimal_q_scores_the_known_return(chain5, q_star, mode):
    returns = greedy_returns(chain5, q_star, 20, mode=mode)
    assert returns.shape == (20,)
    np.testing.assert_array_equal(returns, 16.0)  # −1 −1 −1 then −1 + 20
    assert evaluate(chain5, q_star, 20, mode=mode) == 16.0


@pytest.mark.parametrize("mode", MODES)
def test_discounted_return(chain5, mode):
    params = QParams(gamma=0.9)
    Q = optimal_q(chain5, gamma=0.9)
    expected = -1 - 0.9 - 0.81 + 0.9**3 * 19
    assert evaluate(chain5, Q, 5, mode=mode, params=params) == pytest.approx(expected)
    assert Q[0].max() == pytest.approx(expected)  # the return is V*(start)


@pytest.mark.parametrize("mode", MODES)
def test_two_agent_optimal_return(mode):
    task = two_agent_chain()
    # start (0,0) and (0,1): the human needs 4 steps, so 20 − 4
    assert evaluate(task, optimal_q(task), 10, mode=mode) == 16.0


def test_mean_greedy_return_estimates_the_optimal_value():
    task = grid3((2, 2), p_intended=0.8)
    Q = optimal_q(task)
    v_start = Q[task.initial_states()[0]].max()
    returns = greedy_returns(task, Q, 4000, mode="frozen", seed=1)
    se = returns.std(ddof=1) / np.sqrt(len(returns))
    # with the exact Q* the frozen greedy policy is optimal: E[return] = V*(start) (the 30-step
    # horizon cuts off a path of 2 expected steps with negligible probability)
    assert abs(returns.mean() - v_start) < 4 * se
    assert len(np.unique(returns)) > 1  # the slips are really sampled


def test_frozen_greedy_can_stand_still_but_online_cannot(chain5):
    Q = np.zeros((5, 5))
    Q[:, WAIT] = 1.0  # WAIT looks best everywhere and changes nothing
    params = QParams(alpha=0.5)
    frozen = greedy_returns(chain5, Q, 50, mode="frozen", params=params)
    np.testing.assert_array_equal(frozen, -30.0)  # the whole horizon at −1
    online = greedy_returns(chain5, Q, 50, mode="online", params=params)
    assert online.mean() > -30.0
    assert online.max() > 0  # some executions reach the goal (+20)


def test_online_executions_each_restart_from_the_given_q(chain5, q_star):
    # Q* but bumping into the wall (UP) at the start looks best: with α = 1 an online execution
    # bumps 5 times (20.5 → 19.5 → ... → 15.5 < 16) and then walks right: 16 − 5 = 11
    Q = q_star.copy()
    Q[0, UP] = 20.5
    keep = Q.copy()
    params = QParams(alpha=1.0)
    online = greedy_returns(chain5, Q, 10, mode="online", params=params, seed=3)
    # had the learning carried over, executions after the first would score 16
    np.testing.assert_array_equal(online, 11.0)
    np.testing.assert_array_equal(Q, keep)  # the caller's Q is not learned into
    frozen = greedy_returns(chain5, Q, 3, mode="frozen", params=params)
    np.testing.assert_array_equal(frozen, -30.0)


def test_frozen_mode_does_not_depend_on_alpha(chain5):
    Q = np.random.default_rng(0).normal(size=(5, 5))
    a = greedy_returns(chain5, Q, 10, mode="frozen", params=QParams(alpha=0.0), seed=1)
    b = greedy_returns(chain5, Q, 10, mode="frozen", params=QParams(alpha=1.0), seed=1)
    np.testing.assert_array_equal(a, b)


def test_evaluate_is_the_mean_of_greedy_returns():
    task = grid3((0, 2), p_intended=0.8)
    Q = optimal_q(task)
    for mode in MODES:
        r = greedy_returns(task, Q, 50, mode=mode, seed=4)
        assert evaluate(task, Q, 50, mode=mode, seed=4) == pytest.approx(r.mean())
        np.testing.assert_array_equal(r, greedy_returns(task, Q, 50, mode=mode, seed=4))


def test_unknown_mode_is_refused(chain5, q_star):
    with pytest.raises(InvalidParameterError, match="'greedy'"):
        greedy_returns(chain5, q_star, 5, mode="greedy")
    with pytest.raises(InvalidParameterError, match="online"):
        evaluate(chain5, q_star, 5, mode="")


def test_bad_evaluation_inputs_are_refused(chain5, q_star):
    with pytest.raises(InvalidParameterError, match="episodes"):
        greedy_returns(chain5, q_star, 0)
    with pytest.raises(InvalidParameterError, match="shape"):
        greedy_returns(chain5, q_star[:, :3], 5)
    with pytest.raises(InvalidParameterError, match="start mode"):
        greedy_returns(chain5, q_star, 5, start="nowhere")


# -- samples ------------------------------------------------------------------------------------
def split_episodes(task, s, s2, horizon):
    """Check the sample stream is a sequence of episodes; return the episode start indices."""
    goal = task.goal_mask()
    starts, length = [0], 1
    for i in range(len(s) - 1):
        if goal[s2[i]] or length == horizon:
            starts.append(i + 1)
            length = 1
        else:
            assert s[i + 1] == s2[i], i  # an episode continues from where it got to
            length += 1
    return starts


@pytest.mark.parametrize("start", ["random", "task"])
def test_samples_are_valid_transitions_of_the_grid(start):
    task = grid3((2, 2), p_intended=0.8)
    horizon = 6
    s, a, s2 = sample_transitions(task, 3000, start=start, horizon=horizon, seed=0)
    for x in (s, a, s2):
        assert x.shape == (3000,) and x.dtype == np.int64
    assert a.min() >= 0 and a.max() < task.n_joint
    assert not task.goal_mask()[s].any()  # nothing is sampled from a goal
    for si, ai, s2i in set(zip(s.tolist(), a.tolist(), s2.tolist(), strict=True)):
        assert s2i in task.transition_distribution(si, ai)
    begins = split_episodes(task, s, s2, horizon)
    allowed = set(task.start_states(start).tolist())
    assert {int(s[i]) for i in begins} <= allowed
    if start == "task":
        assert s[0] == task.initial_states()[0]
    assert_uniform_actions(a, task.n_joint)


def assert_uniform_actions(a, n):
    assert chi_square_p(np.bincount(a, minlength=n), np.full(n, 1.0 / n)) > 1e-4


def test_sampled_next_states_follow_the_exact_distribution():
    task = grid3((2, 2), p_intended=0.8)
    # horizon 1 from the centre: every sample is one random action from (1, 1)
    s, a, s2 = sample_transitions(task, 5000, start="task", horizon=1, seed=1)
    assert set(s.tolist()) == {task.encode((1, 1))}
    for action in range(task.n_joint):
        dist = task.transition_distribution(int(s[0]), action)
        nexts = sorted(dist)
        got = s2[a == action]
        assert set(got.tolist()) <= set(nexts)
        counts = [np.sum(got == n) for n in nexts]
        if len(nexts) > 1:
            p = chi_square_p(counts, [dist[n][0] for n in nexts])
            assert p > 1e-4, (action, counts)


def test_samples_are_valid_transitions_of_the_fire_task():
    task = FireTask(5, 5)
    s, a, s2 = sample_transitions(task, 150, start="task", horizon=30, seed=2)
    assert a.max() < task.n_joint == 36
    assert s[0] == task.initial_states()[0]
    for si, ai, s2i in zip(s.tolist(), a.tolist(), s2.tolist(), strict=True):
        assert s2i in task.transition_distribution(si, ai)
    split_episodes(task, s, s2, 30)


def test_samples_are_seed_reproducible():
    task = grid3((0, 0), p_intended=0.8)
    a = sample_transitions(task, 500, seed=5)
    b = sample_transitions(task, 500, seed=5)
    c = sample_transitions(task, 500, seed=6)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)
    assert not all(np.array_equal(x, y) for x, y in zip(a, c, strict=True))


def test_sample_count_must_be_positive():
    with pytest.raises(InvalidParameterError, match="n="):
        sample_transitions(chain(), 0)
