"""The compiled building blocks (greedy / ε-greedy choice, the Q-learning update, the MDP step)
and the input validation of the learners built on them."""

from __future__ import annotations

import math

import numpy as np
import pytest
from _learning_helpers import RIGHT, WAIT, assert_uniform, chain, chi_square_p, grid3
from hypothesis import given, settings
from hypothesis import strategies as st

from perturb_robot.errors import InvalidParameterError
from perturb_robot.learning import adapt, prql, q_learning
from perturb_robot.learning.kernels import (
    WORK_SIZE,
    env_step,
    epsilon_greedy,
    greedy,
    local_update,
    q_update,
    row_max,
    seed_kernel,
)
from perturb_robot.learning.params import QParams, TransferParams

N_DRAWS = 6000


def draw(fn, *args, n=N_DRAWS, seed=0):
    seed_kernel(seed)
    return np.array([fn(*args) for _ in range(n)])


# -- greedy -------------------------------------------------------------------------------------
def test_greedy_unique_max_is_deterministic():
    Q = np.array([[0.0, -1.0, 2.5, 2.4, -3.0]])
    assert set(draw(greedy, Q, 0, n=200).tolist()) == {2}


@pytest.mark.parametrize(
    ("row", "tied"),
    [
        ([1.0, 3.0, 3.0, 0.0, 3.0], [1, 2, 4]),  # ties after a smaller first entry
        ([2.0, 2.0, 1.0, 2.0, -5.0], [0, 1, 3]),  # the first entry is one of the ties
        ([0.0, 0.0, 0.0, 0.0, 0.0], [0, 1, 2, 3, 4]),  # an untouched (all-zero) row
    ],
)
def test_greedy_breaks_ties_uniformly(row, tied):
    Q = np.array([[9.0] * 5, row])  # row 0 is a distractor: the state index must matter
    picks = draw(greedy, Q, 1)
    assert set(picks.tolist()) == set(tied)
    # relabel the tied actions 0..k-1 and test uniformity
    assert_uniform(np.searchsorted(tied, picks), len(tied))


def test_row_max():
    Q = np.array([[-4.0, -2.0, -3.0], [1.0, 7.0, 7.0]])
    assert row_max(Q, 0) == -2.0
    assert row_max(Q, 1) == 7.0


# -- ε-greedy -----------------------------------------------------------------------------------
def test_epsilon_one_is_uniform_even_with_a_unique_max():
    Q = np.array([[0.0, 0.0, 0.0, 100.0, 0.0]])
    assert_uniform(draw(epsilon_greedy, Q, 0, 1.0), 5)


def test_epsilon_zero_is_greedy():
    Q = np.array([[0.0, 0.0, 0.0, 100.0, 0.0]])
    assert set(draw(epsilon_greedy, Q, 0, 0.0, n=500).tolist()) == {3}


def test_epsilon_half_mixes_greedy_and_uniform():
    Q = np.array([[0.0, 0.0, 0.0, 100.0, 0.0]])
    picks = draw(epsilon_greedy, Q, 0, 0.5)
    probs = np.full(5, 0.5 / 5)
    probs[3] += 0.5
    assert chi_square_p(np.bincount(picks, minlength=5), probs) > 1e-4


def test_seed_kernel_fixes_the_stream():
    Q = np.zeros((1, 25))
    a = draw(epsilon_greedy, Q, 0, 1.0, n=50, seed=7)
    b = draw(epsilon_greedy, Q, 0, 1.0, n=50, seed=7)
    c = draw(epsilon_greedy, Q, 0, 1.0, n=50, seed=8)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)


# -- the value update ---------------------------------------------------------------------------
finite = st.floats(-100.0, 100.0, allow_nan=False)


@settings(max_examples=60, deadline=None)
@given(
    q=st.lists(finite, min_size=6, max_size=6),
    r=finite,
    alpha=st.floats(0.0, 1.0),
    gamma=st.floats(0.0, 1.0),
    done=st.booleans(),
)
def test_q_update_matches_the_formula(q, r, alpha, gamma, done):
    Q = np.array(q).reshape(2, 3)
    before = Q.copy()
    s, a, s2 = 0, 1, 1
    q_update(Q, s, a, r, s2, done, alpha, gamma)
    target = r if done else r + gamma * before[s2].max()
    expected = before.copy()
    expected[s, a] = (1 - alpha) * before[s, a] + alpha * target
    np.testing.assert_allclose(Q, expected, rtol=1e-12, atol=1e-12)


def test_q_update_by_hand():
    Q = np.array([[2.0, 4.0], [1.0, 10.0]])
    q_update(Q, 0, 1, -1.0, 1, False, 0.25, 0.5)
    # (1 - 0.25) * 4 + 0.25 * (-1 + 0.5 * 10) = 3 + 1 = 4
    assert Q[0, 1] == pytest.approx(4.0)
    q_update(Q, 0, 0, -1.0, 1, False, 0.5, 1.0)  # 0.5 * 2 + 0.5 * (-1 + 10) = 5.5
    assert Q[0, 0] == pytest.approx(5.5)
    q_update(Q, 0, 0, 19.0, 1, True, 0.5, 1.0)  # goal: no bootstrap, 0.5 * 5.5 + 0.5 * 19
    assert Q[0, 0] == pytest.approx(12.25)
    assert Q[1].tolist() == [1.0, 10.0]  # only Q[s, a] changes


def test_local_update_uses_its_own_table():
    Qr = np.array([[0.0, 0.0], [3.0, -2.0]])
    local_update(Qr, 0, 1, -1.0, 1, False, 0.5, 1.0)
    assert Qr[0, 1] == pytest.approx(0.5 * (-1.0 + 3.0))
    assert Qr[0, 0] == 0.0


# -- the MDP step -------------------------------------------------------------------------------
def test_env_step_walks_the_chain():
    task = chain()
    kind, (p, cells) = task.kernel_kind, task.kernel_params()
    work = np.zeros(WORK_SIZE, dtype=np.int64)
    seed_kernel(0)
    s, total = 0, 0.0
    for expected in (1, 2, 3, 4):
        s, r, done = env_step(kind, p, cells, work, s, RIGHT)
        total += r
        assert s == expected
        assert done == (expected == 4)
    assert total == 16.0  # three steps at −1 and the goal step at −1 + 20
    s2, r, done = env_step(kind, p, cells, work, 2, WAIT)
    assert (s2, r, done) == (2, -1.0, False)


# -- input validation ---------------------------------------------------------------------------
@pytest.mark.parametrize("episodes", [-1, -100, 2.5])
def test_bad_episode_counts_are_refused(episodes):
    task = grid3((0, 0))
    lib = np.zeros((2, task.n_states, task.n_joint))
    for run in (
        lambda: q_learning(task, episodes),
        lambda: adapt(task, lib, episodes),
        lambda: prql(task, lib, episodes),
    ):
        with pytest.raises(InvalidParameterError, match="episodes"):
            run()


@pytest.mark.parametrize("episodes", [None, "ten", math.nan, math.inf])
def test_non_numeric_episode_counts_are_refused_cleanly(episodes):
    with pytest.raises(InvalidParameterError):
        q_learning(chain(), episodes)


@pytest.mark.parametrize(
    "shape",
    [
        (9, 5),  # a single Q, not a library
        (2, 8, 5),  # wrong number of states
        (2, 9, 25),  # joint actions of a two-agent task
        (1, 2, 9, 5),
    ],
)
def test_library_of_wrong_shape_is_refused(shape):
    task = grid3((0, 0))
    for learner in (adapt, prql):
        with pytest.raises(InvalidParameterError, match="library has shape"):
            learner(task, np.zeros(shape), 5)


def test_empty_library_is_refused_by_adapt():
    task = grid3((0, 0))
    with pytest.raises(InvalidParameterError, match="library"):
        adapt(task, np.zeros((0, task.n_states, task.n_joint)), 5)


def test_q_of_wrong_shape_is_refused():
    task = chain()
    with pytest.raises(InvalidParameterError, match="shape"):
        q_learning(task, 1, Q=np.zeros((task.n_states, task.n_joint + 1)))
    with pytest.raises(InvalidParameterError, match="Q_local"):
        q_learning(task, 1, Q_local=np.zeros((task.n_states + 1, task.n_actions)))


def test_unknown_start_mode_is_refused():
    with pytest.raises(InvalidParameterError, match="start mode"):
        q_learning(chain(), 1, start="anywhere")


@pytest.mark.parametrize(
    "kwargs",
    [
        {"alpha": 2.0},
        {"alpha": -0.1},
        {"alpha": math.nan},
        {"gamma": 1.5},
        {"epsilon": -0.01},
        {"epsilon": 1.01},
        {"horizon": 0},
        {"horizon": 2.5},
    ],
)
def test_bad_q_params_are_refused(kwargs):
    with pytest.raises(InvalidParameterError, match=next(iter(kwargs))):
        QParams(**kwargs)


@pytest.mark.parametrize(
    "kwargs",
    [{"tau": -1.0}, {"delta_tau": -0.01}, {"psi": 1.5}, {"psi": -0.5}, {"upsilon": 2.0}],
)
def test_bad_transfer_params_are_refused(kwargs):
    with pytest.raises(InvalidParameterError, match=next(iter(kwargs))):
        TransferParams(**kwargs)


@pytest.mark.parametrize("kwargs", [{"tau": math.nan}, {"delta_tau": math.nan}])
def test_nan_temperature_is_refused(kwargs):
    with pytest.raises(InvalidParameterError):
        TransferParams(**kwargs)


def test_default_params_are_the_papers():
    q = QParams()
    assert (q.alpha, q.gamma, q.epsilon, q.horizon) == (0.05, 1.0, 0.1, 30)
    t = TransferParams()
    assert (t.tau, t.delta_tau, t.psi, t.upsilon) == (0.0, 0.01, 1.0, 0.95)
    assert QParams(alpha=0.5).to_dict()["alpha"] == 0.5
