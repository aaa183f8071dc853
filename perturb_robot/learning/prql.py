"""Policy Reuse in Q-learning, PRQL (Fernández, García & Veloso 2010; paper §4, Fig. 4).

PRQL learns a new value function Q_Ω for the task Ω, guided by the greedy policies Π_1..Π_N of
the source Q's. Each episode it chooses a policy by the same softmax over weights as AdaPT; the
choice set is the past policies plus Π_Ω itself (as in Fernández et al.). If a past policy Π_c is
chosen, the episode is π-reuse (Fig. 4): at step h it follows Π_c(s) with probability ψ_h, else
acts ε-greedily on Q_Ω, with ψ_1 = ψ and ψ_{h+1} = ψ_h υ; if Π_Ω is chosen, the episode is plain
ε-greedy Q-learning. Only Q_Ω is updated, and Q_Ω is returned. The prior is Q_Ω's initial value:
zeros (uninformative, the original PRQL) or any source task's Q (the paper's seeded PRQL).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from perturb_robot._jit import njit
from perturb_robot.domains.base import TeamMDP
from perturb_robot.errors import InvalidParameterError, check_positive_int
from perturb_robot.learning.kernels import (
    WORK_SIZE,
    env_reset,
    env_step,
    epsilon_greedy,
    q_update,
    softmax_choice,
)
from perturb_robot.learning.params import QParams, TransferParams
from perturb_robot.learning.q_learning import check_library, check_q, new_q
from perturb_robot.resources import episode_buffer


@njit
def pi_reuse(kind, p, cells, work, Q, past, s, psi, upsilon, H, alpha, gamma, eps):
    """Fig. 4: one episode from ``s`` reusing the policy ``past`` (an action per state)."""
    total = 0.0
    disc = 1.0
    psi_h = psi  # line 2
    for _ in range(H):  # line 3
        if psi_h > 0.0 and np.random.random() < psi_h:
            a = past[s]  # line 4
        else:
            a = epsilon_greedy(Q, s, eps)  # line 5
        s2, r, done = env_step(kind, p, cells, work, s, a)  # line 6
        q_update(Q, s, a, r, s2, done, alpha, gamma)  # line 7
        psi_h *= upsilon  # line 8
        total += disc * r  # line 11
        disc *= gamma
        s = s2  # line 9
        if done:
            break
    return total


@njit
def prql_kernel(
    kind, p, cells, Q, policies, n_past, include_omega, starts, K, H, alpha, gamma, eps, tau,
    delta_tau, psi, upsilon, seed, W, U, returns, chosen,
):  # fmt: skip
    """PRQL's main loop in place on Q. Choice index N (the last) is Π_Ω when included."""
    np.random.seed(seed)
    work = np.zeros(WORK_SIZE, dtype=np.int64)
    W[:] = 0.0
    U[:] = 0
    for k in range(K):
        c = softmax_choice(W, tau)
        s = starts[np.random.randint(starts.shape[0])]
        env_reset(kind, work)
        if include_omega and c == n_past:
            R = pi_reuse(kind, p, cells, work, Q, policies[0], s, 0.0, 0.0, H, alpha, gamma, eps)
        else:
            R = pi_reuse(
                kind, p, cells, work, Q, policies[c], s, psi, upsilon, H, alpha, gamma, eps
            )
        W[c] = (W[c] * U[c] + R) / (U[c] + 1)
        U[c] += 1
        tau += delta_tau
        returns[k] = R
        chosen[k] = c


@dataclass
class PRQLResult:
    """Q: the learned Q_Ω. W, U: weights/counts (last entry Π_Ω). returns, chosen: per episode."""

    Q: np.ndarray
    W: np.ndarray
    U: np.ndarray
    returns: np.ndarray
    chosen: np.ndarray


def greedy_policies(library: np.ndarray) -> np.ndarray:
    """Π_i(s) = argmax_a Q_i(s, a) for each library entry, shape (N, n_states)."""
    return np.ascontiguousarray(np.argmax(library, axis=2).astype(np.int64))


def prql(
    mdp: TeamMDP,
    library: np.ndarray,
    episodes: int = 2000,
    *,
    prior: np.ndarray | None = None,
    include_omega: bool = True,
    start: str = "task",
    params: QParams = QParams(),
    transfer: TransferParams = TransferParams(),
    seed: int = 0,
    policies: np.ndarray | None = None,
) -> PRQLResult:
    """Run PRQL for ``episodes`` with the past policies of ``library`` (N, n_states, n_joint).

    ``prior`` initialises Q_Ω (copied); ``None`` is the uninformative all-zero prior.
    ``policies``: ``greedy_policies(library)`` when a caller running many PRQLs on one library
    has it already.
    """
    episodes = check_positive_int("episodes", episodes, allow_zero=True)
    library = check_library(mdp, library)
    if library.shape[0] == 0 and not include_omega:
        raise InvalidParameterError("PRQL needs at least one policy: an empty library and no Π_Ω")
    Q = new_q(mdp) if prior is None else check_q(mdp, prior, "prior").copy()
    if not library.shape[0]:
        policies = np.zeros((1, mdp.n_states), np.int64)
    elif policies is None:
        policies = greedy_policies(library)
    elif (
        not isinstance(policies, np.ndarray)
        or policies.shape != library.shape[:2]
        or policies.dtype != np.int64
        or policies.min(initial=0) < 0
        or policies.max(initial=0) >= mdp.n_joint
    ):
        got = (f"shape {policies.shape} ({policies.dtype})" if isinstance(policies, np.ndarray)
               else type(policies).__name__)  # fmt: skip
        raise InvalidParameterError(
            f"policies have {got}: expected {library.shape[:2]} int64 joint actions in "
            f"[0, {mdp.n_joint}), greedy_policies(library)"
        )
    n_choices = library.shape[0] + (1 if include_omega else 0)
    W, U = np.zeros(n_choices), np.zeros(n_choices, dtype=np.int64)
    returns, chosen = episode_buffer(episodes), episode_buffer(episodes, "int64")
    kind, (p, cells) = mdp.kernel_kind, mdp.kernel_params()
    prql_kernel(
        kind, p, cells, Q, policies, library.shape[0], include_omega, mdp.start_states(start),
        episodes, params.horizon, params.alpha, params.gamma, params.epsilon, transfer.tau,
        transfer.delta_tau, transfer.psi, transfer.upsilon, seed, W, U, returns, chosen,
    )  # fmt: skip
    return PRQLResult(Q, W, U, returns, chosen)
