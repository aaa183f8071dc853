"""Small MDPs with known answers and exact solvers shared by the learning tests.

Every task here is built from the shipped GridWorld with no tokens and no pits, so the only
rewards are −1 per step and +20 on reaching the goal (the step into the goal pays 19).
"""

from __future__ import annotations

import numpy as np
from scipy import stats

from perturb_robot.domains import GridTask
from perturb_robot.domains.gridworld import DOWN, LEFT, RIGHT, UP, WAIT

__all__ = [
    "CORNERS3",
    "DOWN",
    "LEFT",
    "RIGHT",
    "UP",
    "WAIT",
    "assert_uniform",
    "chain",
    "chi_square_p",
    "grid3",
    "optimal_q",
    "two_agent_chain",
]

CORNERS3 = [(0, 0), (0, 2), (2, 0), (2, 2)]


def chain(length: int = 5, *, p_intended: float = 1.0) -> GridTask:
    """A 1 × ``length`` corridor, start at the left end, goal at the right end."""
    task = GridTask(
        goal=(0, length - 1),
        rows=1,
        cols=length,
        n_agents=1,
        start=[(0, 0)],
        tokens=[],
        pits=[],
        p_intended=p_intended,
    )
    # tokens=[] / pits=[] must mean "none", not "the shipped layout's" (whose cells are off
    # this 1-row grid and would have been rejected anyway).
    assert task.tokens == () and task.pits == ()
    return task


def two_agent_chain() -> GridTask:
    """Two agents in a deterministic 1 × 5 corridor (25 states, 25 joint actions)."""
    task = GridTask(
        goal=(0, 4),
        rows=1,
        cols=5,
        n_agents=2,
        start=[(0, 0), (0, 1)],
        tokens=[],
        pits=[],
        p_intended=1.0,
    )
    assert task.tokens == () and task.pits == ()
    return task


def grid3(goal, *, p_intended: float = 1.0) -> GridTask:
    """A single agent on an empty 3 × 3 grid starting in the centre; every corner is 2 steps."""
    return GridTask(
        goal=goal,
        rows=3,
        cols=3,
        n_agents=1,
        start=[(1, 1)],
        tokens=[],
        pits=[],
        p_intended=p_intended,
    )


def optimal_q(task, gamma: float = 1.0, iters: int = 300) -> np.ndarray:
    """Q* by value iteration on the exact model (goal rows stay 0: nothing is learned there)."""
    n_s, n_a = task.n_states, task.n_joint
    goal = task.goal_mask()
    model = [[task.transition_distribution(s, a) for a in range(n_a)] for s in range(n_s)]
    Q = np.zeros((n_s, n_a))
    for _ in range(iters):
        V = Q.max(axis=1)
        V[goal] = 0.0
        new = np.zeros_like(Q)
        for s in range(n_s):
            if goal[s]:
                continue
            for a in range(n_a):
                new[s, a] = sum(
                    p * (r + (0.0 if goal[s2] else gamma * V[s2]))
                    for s2, (p, r) in model[s][a].items()
                )
        if np.array_equal(new, Q):
            break
        Q = new
    return Q


def chi_square_p(counts, probs) -> float:
    """p-value of a chi-square goodness-of-fit test of ``counts`` against ``probs``."""
    counts = np.asarray(counts, dtype=float)
    expected = np.asarray(probs, dtype=float) * counts.sum()
    return float(stats.chisquare(counts, expected).pvalue)


def assert_uniform(samples, n: int, *, alpha: float = 1e-4) -> None:
    """Samples take only values 0..n-1 and are not rejected as uniform at level ``alpha``.

    The samples come from seeded generators, so the test is deterministic; the level only says
    how unlucky a correct implementation would have to be to fail (1 in 10,000 seeds).
    """
    samples = np.asarray(samples)
    assert samples.min() >= 0 and samples.max() < n
    counts = np.bincount(samples, minlength=n)
    p = chi_square_p(counts, np.full(n, 1.0 / n))
    assert p > alpha, f"counts {counts.tolist()} are not uniform (chi-square p = {p:.2e})"
