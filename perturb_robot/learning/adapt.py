"""Adaptive Perturbation Training, AdaPT (paper §4, Figs. 3 and 5).

AdaPT adapts a library of joint Q-value functions {Q_1, ..., Q_N}, learned on the source tasks,
to a new task Ω. For each of K episodes it

1. picks Q_c with probability P(Q_c) = e^{τ W_c} / Σ_p e^{τ W_p} (softmax over the weights W),
2. runs one ε-greedy episode with Q_c choosing the joint action and **every** Q_i receiving the
   Q-learning update on every step (Update-QValues, Fig. 5),
3. sets W_c ← (W_c U_c + R) / (U_c + 1) with R the episode's discounted return, U_c ← U_c + 1,
   and raises the temperature τ ← τ + Δτ;

and returns the value function with maximum weight. W_i is the running mean return of episodes led
by Q_i; U_i counts them. Each library entry may also carry the robot's local value Q(s, a_r)
(§4: "store and update a local value function Q(s, a_r) during the learning process"), updated on
the same steps.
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
    softmax_choice,
)
from perturb_robot.learning.params import QParams, TransferParams
from perturb_robot.learning.q_learning import check_library
from perturb_robot.resources import episode_buffer


@njit
def update_qvalues(kind, p, cells, work, Qs, Qrs, c, s, H, alpha, gamma, eps, n_actions):
    """Fig. 5: one episode from ``s`` led by Q_c (ε-greedy), every Q_i updated; returns R."""
    n = Qs.shape[0]
    local = Qrs.shape[0] > 0
    total = 0.0
    disc = 1.0
    for _ in range(H):
        a = epsilon_greedy(Qs[c], s, eps)  # lines 3-6
        s2, r, done = env_step(kind, p, cells, work, s, a)  # line 7
        for i in range(n):  # line 8
            q_update(Qs[i], s, a, r, s2, done, alpha, gamma)
            if local:
                local_update(Qrs[i], s, a % n_actions, r, s2, done, alpha, gamma)
        total += disc * r  # line 11
        disc *= gamma
        s = s2  # line 9
        if done:
            break
    return total


@njit
def adapt_kernel(
    kind, p, cells, Qs, Qrs, starts, K, H, alpha, gamma, eps, tau, delta_tau, n_actions, seed,
    W, U, returns, chosen,
):  # fmt: skip
    """Fig. 3 lines 1-9, in place on Qs/Qrs; fills W, U and the per-episode returns/choices."""
    np.random.seed(seed)
    work = np.zeros(WORK_SIZE, dtype=np.int64)
    W[:] = 0.0  # line 1
    U[:] = 0  # line 2
    for k in range(K):  # line 3
        c = softmax_choice(W, tau)  # line 4
        s = starts[np.random.randint(starts.shape[0])]
        env_reset(kind, work)
        R = update_qvalues(kind, p, cells, work, Qs, Qrs, c, s, H, alpha, gamma, eps, n_actions)
        W[c] = (W[c] * U[c] + R) / (U[c] + 1)  # line 6
        U[c] += 1  # line 7
        tau += delta_tau  # line 8
        returns[k] = R
        chosen[k] = c


@dataclass
class AdaPTResult:
    """What AdaPT returns and what it learned on the way.

    Q: the returned value function (max weight). index: its position in the library.
    Q_local: its local Q(s, a_r), if the library had them. W, U: final weights and counts.
    library, library_local: every adapted Q (and local Q). returns, chosen: per episode.
    """

    Q: np.ndarray
    index: int
    Q_local: np.ndarray | None
    W: np.ndarray
    U: np.ndarray
    library: np.ndarray
    library_local: np.ndarray | None
    returns: np.ndarray
    chosen: np.ndarray


def max_weight_index(W: np.ndarray, U: np.ndarray) -> int:
    """Fig. 3 line 10: the maximum-weight Q, among those chosen at least once.

    An unchosen Q keeps its initial W = 0, which is no evidence (returns here are negative), so
    it is passed over unless nothing was chosen at all.
    """
    tried = U > 0
    if not tried.any():
        return 0
    return int(np.flatnonzero(tried)[np.argmax(W[tried])])


def adapt(
    mdp: TeamMDP,
    library: np.ndarray,
    episodes: int = 2000,
    *,
    library_local: np.ndarray | None = None,
    start: StartMode = "task",
    params: QParams = QParams(),
    transfer: TransferParams = TransferParams(),
    seed: int = 0,
) -> AdaPTResult:
    """Run AdaPT for ``episodes`` on ``mdp`` from a library of shape (N, n_states, n_joint).

    The library is copied: the caller's Q-values are left as they were. ``start`` says where
    the test-phase episodes start (``"task"``: the task's initial state; ``"random"``).
    """
    episodes = check_positive_int("episodes", episodes, allow_zero=True)
    Qs = np.array(check_library(mdp, library, least=1), dtype=np.float64, order="C", copy=True)
    if library_local is not None:
        Qrs = np.array(library_local, dtype=np.float64, order="C", copy=True)
        if Qrs.shape != (Qs.shape[0], mdp.n_states, mdp.n_actions):
            raise InvalidParameterError(
                f"library_local has shape {Qrs.shape}: expected "
                f"({Qs.shape[0]}, {mdp.n_states}, {mdp.n_actions})"
            )
    else:
        Qrs = np.zeros((0, 0, 0))
    n = Qs.shape[0]
    W, U = np.zeros(n), np.zeros(n, dtype=np.int64)
    returns, chosen = episode_buffer(episodes), episode_buffer(episodes, "int64")
    kind, (p, cells) = mdp.kernel_kind, mdp.kernel_params()
    adapt_kernel(
        kind, p, cells, Qs, Qrs, mdp.start_states(start), episodes, params.horizon,
        params.alpha, params.gamma, params.epsilon, transfer.tau, transfer.delta_tau,
        mdp.n_actions, seed, W, U, returns, chosen,
    )  # fmt: skip
    best = max_weight_index(W, U)
    local = Qrs if Qrs.shape[0] else None
    return AdaPTResult(
        Q=Qs[best],
        index=best,
        Q_local=None if local is None else local[best],
        W=W,
        U=U,
        library=Qs,
        library_local=local,
        returns=returns,
        chosen=chosen,
    )
