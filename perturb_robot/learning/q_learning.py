"""ε-greedy Q-learning on the joint value Q(s, a_h, a_r) (Watkins 1989; paper §3).

The robot learns one joint Q per source task this way; Q-learning from zeros is also the
no-transfer baseline of §5. Alongside the joint Q it can keep the robot's local value
Q(s, a_r) (§4, see :func:`perturb_robot.learning.kernels.local_update`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from perturb_robot._jit import njit
from perturb_robot.domains.base import StartMode, TeamMDP
from perturb_robot.errors import InvalidParameterError, check_positive_int
from perturb_robot.learning.kernels import (
    WORK_SIZE,
    env_reset,
    env_step,
    epsilon_greedy,
    local_update,
    q_update,
)
from perturb_robot.learning.params import QParams
from perturb_robot.resources import episode_buffer


@njit
def q_learning_kernel(
    kind, p, cells, Q, Qr, starts, K, H, alpha, gamma, eps, n_actions, seed, returns
):
    """K episodes of ε-greedy Q-learning, updating Q (and Qr if it has rows) in place."""
    np.random.seed(seed)
    work = np.zeros(WORK_SIZE, dtype=np.int64)
    local = Qr.shape[0] > 0
    for k in range(K):
        s = starts[np.random.randint(starts.shape[0])]
        env_reset(kind, work)
        total = 0.0
        disc = 1.0
        for _ in range(H):
            a = epsilon_greedy(Q, s, eps)
            s2, r, done = env_step(kind, p, cells, work, s, a)
            q_update(Q, s, a, r, s2, done, alpha, gamma)
            if local:
                local_update(Qr, s, a % n_actions, r, s2, done, alpha, gamma)
            total += disc * r
            disc *= gamma
            s = s2
            if done:
                break
        returns[k] = total


@dataclass
class QLearningResult:
    """Q: the learned joint Q. Q_local: the robot's Q(s, a_r) (or None). returns: per episode."""

    Q: np.ndarray
    Q_local: np.ndarray | None
    returns: np.ndarray


def new_q(mdp: TeamMDP) -> np.ndarray:
    """An uninformative (all-zero) joint Q-table."""
    return np.zeros((mdp.n_states, mdp.n_joint))


def new_local_q(mdp: TeamMDP) -> np.ndarray:
    """An all-zero local Q(s, a_r) table."""
    return np.zeros((mdp.n_states, mdp.n_actions))


def check_q(mdp: TeamMDP, Q: np.ndarray, what: str = "Q") -> np.ndarray:
    """Q as a contiguous float64 array of the MDP's shape, or a clear error."""
    Q = np.asarray(Q)
    if Q.shape != (mdp.n_states, mdp.n_joint):
        raise InvalidParameterError(
            f"{what} has shape {Q.shape}: the {mdp.domain} task needs "
            f"({mdp.n_states}, {mdp.n_joint})"
        )
    return np.ascontiguousarray(Q, dtype=np.float64)


def check_library(mdp: TeamMDP, library: np.ndarray, *, least: int = 0) -> np.ndarray:
    """A library of joint Q's, (N, n_states, n_joint) with N >= ``least``, as an array, or a
    clear error (a ``QLibrary`` is named as such: its ``.Q`` is that array)."""
    if hasattr(library, "Q") and hasattr(library, "tasks"):
        raise InvalidParameterError(
            f"library is a {type(library).__name__}: pass its .Q, the source tasks' joint Q's"
        )
    out = np.asarray(library)
    if out.ndim != 3 or out.shape[1:] != (mdp.n_states, mdp.n_joint) or out.shape[0] < least:
        n = f"N >= {least}" if least else "N"
        raise InvalidParameterError(
            f"library has shape {out.shape}: expected ({n}, {mdp.n_states}, {mdp.n_joint})"
        )
    return out


def q_learning(
    mdp: TeamMDP,
    episodes: int,
    *,
    Q: np.ndarray | None = None,
    Q_local: np.ndarray | None = None,
    local: bool = False,
    start: StartMode = "random",
    params: QParams = QParams(),
    seed: int = 0,
) -> QLearningResult:
    """Run ``episodes`` of Q-learning on ``mdp``.

    Args:
        Q: initial joint Q (copied); zeros when omitted.
        Q_local, local: initial local Q(s, a_r) (copied), or ``local=True`` to start one at
            zeros; neither: no local Q is kept.
        start: where episodes start, ``"random"`` (every non-goal state) or ``"task"``.
    """
    episodes = check_positive_int("episodes", episodes, allow_zero=True)
    Q = new_q(mdp) if Q is None else check_q(mdp, Q).copy()
    if Q_local is not None:
        Qr = np.ascontiguousarray(Q_local, dtype=np.float64).copy()
        if Qr.shape != (mdp.n_states, mdp.n_actions):
            raise InvalidParameterError(
                f"Q_local has shape {Qr.shape}: expected ({mdp.n_states}, {mdp.n_actions})"
            )
    elif local:
        Qr = new_local_q(mdp)
    else:
        Qr = np.zeros((0, 0))
    kind, (p, cells) = mdp.kernel_kind, mdp.kernel_params()
    returns = episode_buffer(episodes)
    q_learning_kernel(
        kind, p, cells, Q, Qr, mdp.start_states(start), episodes, params.horizon,
        params.alpha, params.gamma, params.epsilon, mdp.n_actions, seed, returns,
    )  # fmt: skip
    return QLearningResult(Q, Qr if Qr.shape[0] else None, returns)
