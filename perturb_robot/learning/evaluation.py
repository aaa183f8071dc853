"""Scoring a learned policy: the accumulated reward of its greedy execution (§5's y-axis)."""

from __future__ import annotations

import numpy as np

from perturb_robot.domains.base import TeamMDP
from perturb_robot.errors import InvalidParameterError, check_positive_int
from perturb_robot.learning.kernels import evaluate_kernel, sample_kernel
from perturb_robot.learning.params import QParams
from perturb_robot.learning.q_learning import check_q
from perturb_robot.resources import episode_buffer
from perturb_robot.vocabulary import EVAL_MODES as EVAL_MODES


def greedy_returns(
    mdp: TeamMDP,
    Q: np.ndarray,
    episodes: int = 100,
    *,
    start: str = "task",
    mode: str = "online",
    params: QParams = QParams(),
    seed: int = 0,
) -> np.ndarray:
    """Discounted returns of ``episodes`` greedy (ε = 0) executions of Q, ties broken at random.

    ``mode="online"``: the executing agent keeps applying the Q-learning update with α on the
    steps it executes (each execution starts again from the given Q); ``"frozen"``: Q is fixed.
    A frozen greedy policy of a not-yet-converged Q can stand still for the whole horizon (an
    action that changes nothing, whose value was never pushed down); an online one cannot.
    """
    episodes = check_positive_int("episodes", episodes)
    if mode not in EVAL_MODES:
        raise InvalidParameterError(
            f"unknown evaluation mode {mode!r}: expected one of {', '.join(EVAL_MODES)}"
        )
    Q = check_q(mdp, Q).copy()
    out = episode_buffer(episodes)
    alpha = params.alpha if mode == "online" else 0.0
    kind, (p, cells) = mdp.kernel_kind, mdp.kernel_params()
    evaluate_kernel(
        kind, p, cells, Q, mdp.start_states(start), episodes, params.horizon, alpha,
        params.gamma, seed, out,
    )  # fmt: skip
    return out


def evaluate(mdp: TeamMDP, Q: np.ndarray, episodes: int = 100, **kw) -> float:
    """Mean greedy return of Q on ``mdp`` (see :func:`greedy_returns`)."""
    return float(greedy_returns(mdp, Q, episodes, **kw).mean())


def sample_transitions(
    mdp: TeamMDP, n: int, *, start: str = "random", horizon: int = 30, seed: int = 0
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``n`` ⟨s, a, s'⟩ samples under uniformly random joint actions (RBDist's data)."""
    n = check_positive_int("n", n)
    s, a, s2 = (np.zeros(n, dtype=np.int64) for _ in range(3))
    kind, (p, cells) = mdp.kernel_kind, mdp.kernel_params()
    sample_kernel(kind, p, cells, mdp.start_states(start), mdp.n_joint, horizon, seed, s, a, s2)
    return s, a, s2
