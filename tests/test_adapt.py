"""AdaPT (paper Fig. 3 with Update-QValues, Fig. 5) and its softmax over the library."""

from __future__ import annotations

import numpy as np
import pytest
from _learning_helpers import CORNERS3, assert_uniform, chi_square_p, grid3

from perturb_robot.domains import FireTask
from perturb_robot.errors import InvalidParameterError
from perturb_robot.learning import adapt, q_learning, train_library
from perturb_robot.learning.adapt import max_weight_index
from perturb_robot.learning.kernels import seed_kernel, softmax_choice
from perturb_robot.learning.params import QParams, TransferParams


@pytest.fixture(scope="module")
def library():
    """Q-learned for each corner of an empty 3 × 3 grid (deterministic moves)."""
    tasks = [grid3(c) for c in CORNERS3]
    return train_library(tasks, 2000, params=QParams(alpha=0.5), local=True, seed=0)


def running_means(returns, chosen, n):
    W = np.zeros(n)
    for c in range(n):
        if np.any(chosen == c):
            W[c] = returns[chosen == c].mean()
    return W


# -- choosing the library entry that fits -------------------------------------------------------
@pytest.mark.parametrize("entry", range(len(CORNERS3)))
@pytest.mark.parametrize("seed", [0, 1])
def test_returns_the_entry_trained_on_the_target(library, entry, seed):
    target = grid3(CORNERS3[entry])
    result = adapt(target, library.Q, 200, library_local=library.Q_local, seed=seed)
    assert result.index == entry, (result.W, result.U)
    np.testing.assert_array_equal(result.Q, result.library[entry])
    np.testing.assert_array_equal(result.Q_local, result.library_local[entry])
    # the matching Q leads to the goal in 2 steps (18) but for ε-exploration
    assert result.W[entry] > 15.0
    assert result.U[entry] == result.U.max()


def test_weights_are_running_means_of_returns(library):
    n = len(library)
    result = adapt(grid3((0, 1)), library.Q, 300, seed=3, start="random")
    assert result.W.shape == result.U.shape == (n,)
    assert result.returns.shape == result.chosen.shape == (300,)
    assert result.chosen.min() >= 0 and result.chosen.max() < n
    np.testing.assert_array_equal(result.U, np.bincount(result.chosen, minlength=n))
    assert result.U.sum() == 300
    np.testing.assert_allclose(
        result.W, running_means(result.returns, result.chosen, n), rtol=0, atol=1e-9
    )
    assert result.index == max_weight_index(result.W, result.U)


def test_every_library_q_is_updated_and_the_callers_library_is_kept(library):
    lib, lib_local = library.Q.copy(), library.Q_local.copy()
    # a goal none of the entries was trained on: every entry has something to learn
    result = adapt(grid3((1, 2)), library.Q, 50, library_local=library.Q_local, seed=0)
    np.testing.assert_array_equal(library.Q, lib)
    np.testing.assert_array_equal(library.Q_local, lib_local)
    assert result.library.shape == lib.shape
    assert result.library_local.shape == lib_local.shape
    for i in range(len(lib)):
        assert not np.array_equal(result.library[i], lib[i]), i
        assert not np.array_equal(result.library_local[i], lib_local[i]), i


def test_all_entries_receive_the_same_updates_on_the_same_cells():
    # from identical Q's, every entry sees every update (Fig. 5 line 8): they stay identical
    task = grid3((2, 2), p_intended=0.8)
    base = q_learning(grid3((0, 0), p_intended=0.8), 300, seed=0).Q
    result = adapt(task, np.stack([base, base, base]), 100, seed=5)
    assert np.array_equal(result.library[0], result.library[1])
    assert np.array_equal(result.library[0], result.library[2])
    assert not np.array_equal(result.library[0], base)


def test_single_entry_adapt_is_q_learning():
    # one entry: the softmax draws nothing, the episode is ε-greedy on Q_1 with the Q-learning
    # update, so the random streams line up and AdaPT is exactly Q-learning from Q_1
    task = grid3((2, 2), p_intended=0.8)
    src = q_learning(grid3((0, 0), p_intended=0.8), 500, local=True, seed=1)
    result = adapt(task, src.Q[None], 100, library_local=src.Q_local[None], seed=7)
    ref = q_learning(task, 100, Q=src.Q, Q_local=src.Q_local, start="task", seed=7)
    np.testing.assert_array_equal(result.Q, ref.Q)
    np.testing.assert_array_equal(result.Q_local, ref.Q_local)
    np.testing.assert_array_equal(result.returns, ref.returns)
    assert result.index == 0 and result.U.tolist() == [100]
    assert result.W[0] == pytest.approx(ref.returns.mean(), abs=1e-9)


def test_same_seed_same_run_and_seeds_differ(library):
    a = adapt(grid3((1, 2), p_intended=0.8), library.Q, 100, seed=4)
    b = adapt(grid3((1, 2), p_intended=0.8), library.Q, 100, seed=4)
    c = adapt(grid3((1, 2), p_intended=0.8), library.Q, 100, seed=5)
    np.testing.assert_array_equal(a.library, b.library)
    np.testing.assert_array_equal(a.chosen, b.chosen)
    np.testing.assert_array_equal(a.W, b.W)
    assert not np.array_equal(a.returns, c.returns)


def test_zero_episodes(library):
    result = adapt(grid3((0, 0)), library.Q, 0)
    assert result.index == 0
    assert result.U.tolist() == [0, 0, 0, 0]
    assert result.W.tolist() == [0.0, 0.0, 0.0, 0.0]
    np.testing.assert_array_equal(result.library, library.Q)
    assert result.Q_local is None and result.library_local is None


def test_library_local_of_wrong_shape_is_refused(library):
    with pytest.raises(InvalidParameterError, match="library_local"):
        adapt(grid3((0, 0)), library.Q, 5, library_local=library.Q_local[:2])


def test_uniform_choice_at_zero_temperature(library):
    # τ = 0 and Δτ = 0: every episode picks an entry uniformly, whatever the weights
    transfer = TransferParams(tau=0.0, delta_tau=0.0)
    result = adapt(grid3((0, 0)), library.Q, 2000, transfer=transfer, seed=0)
    assert_uniform(result.chosen, len(library))


# -- max_weight_index ---------------------------------------------------------------------------
def test_max_weight_index_skips_never_chosen_entries():
    # entry 0 was never chosen: its W = 0 is no evidence and must not beat the tried ones
    assert max_weight_index(np.array([0.0, -5.0, -3.0]), np.array([0, 2, 1])) == 2
    assert max_weight_index(np.array([-1.0, 0.0, -3.0]), np.array([4, 0, 1])) == 0
    assert max_weight_index(np.array([-9.0, -2.0, 0.0]), np.array([1, 1, 0])) == 1


def test_max_weight_index_plain_cases():
    assert max_weight_index(np.array([1.0, 3.0, 2.0]), np.array([1, 1, 1])) == 1
    assert max_weight_index(np.array([2.0, 2.0]), np.array([1, 1])) == 0  # first of ties
    assert max_weight_index(np.zeros(3), np.zeros(3, dtype=np.int64)) == 0  # nothing tried


# -- the softmax --------------------------------------------------------------------------------
def sample_softmax(W, tau, n=6000, seed=0):
    seed_kernel(seed)
    W = np.asarray(W, dtype=float)
    return np.array([softmax_choice(W, tau) for _ in range(n)])


def test_softmax_at_zero_temperature_is_uniform():
    assert_uniform(sample_softmax([-100.0, 5.0, 0.0, 40.0], 0.0), 4)


def test_softmax_matches_the_boltzmann_probabilities():
    W = np.array([0.0, 1.0, 2.0])
    picks = sample_softmax(W, 1.0)
    probs = np.exp(W) / np.exp(W).sum()
    p = chi_square_p(np.bincount(picks, minlength=3), probs)
    assert p > 1e-4, (np.bincount(picks, minlength=3), probs)


def test_softmax_at_large_temperature_picks_the_max():
    assert set(sample_softmax([1.0, 3.0, 2.0, -4.0], 100.0, n=500).tolist()) == {1}


def test_single_entry_softmax():
    assert set(sample_softmax([-7.0], 3.0, n=20).tolist()) == {0}


@pytest.mark.parametrize("offset", [-1e4, 1e4])
def test_softmax_is_stable_for_large_weights_and_temperatures(offset):
    # τ W ~ ±1e7: exp would overflow or underflow without the shift by the max
    W = offset + np.array([0.0, 1.0, -2.0, 0.5])
    with np.errstate(all="raise"):
        picks = sample_softmax(W, 1e3, n=300)
    assert set(picks.tolist()) == {1}
    # two weights within 1e-4 of each other at τ = 1e3: probabilities e^0.1 : 1
    W2 = offset + np.array([0.0, 1e-4])
    picks = sample_softmax(W2, 1e3)
    expected = np.exp(np.array([0.0, 0.1]))
    assert chi_square_p(np.bincount(picks, minlength=2), expected / expected.sum()) > 1e-4


def test_adapt_with_large_temperature_on_large_negative_returns_stays_finite():
    # fire returns are hundreds to thousands below zero; τ = 1e3 makes τ W ~ −1e6
    task = FireTask(5, 5)
    lib = np.zeros((3, task.n_states, task.n_joint))
    lib[1] -= 1.0  # make the entries distinguishable
    result = adapt(task, lib, 30, transfer=TransferParams(tau=1e3, delta_tau=10.0), seed=0)
    assert np.all(np.isfinite(result.W))
    assert np.all(np.isfinite(result.library))
    assert result.returns.min() < -100.0
    np.testing.assert_allclose(
        result.W, running_means(result.returns, result.chosen, 3), rtol=0, atol=1e-9
    )
    # replay the weights: every return is negative, so an untried entry (W = 0) beats every tried
    # one, and once all were tried a temperature this hot only ever picks a maximal weight
    assert np.all(result.returns < 0)
    assert sorted(result.chosen[:3].tolist()) == [0, 1, 2]
    W, U = np.zeros(3), np.zeros(3)
    for k, (c, R) in enumerate(zip(result.chosen, result.returns, strict=True)):
        if k >= 3:
            assert W[c] == W.max(), (k, c, W)
        W[c] = (W[c] * U[c] + R) / (U[c] + 1)
        U[c] += 1
