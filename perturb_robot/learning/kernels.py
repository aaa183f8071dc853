"""Compiled building blocks shared by every learner: the MDP step, greedy and ε-greedy choice,
the Q-learning value update, softmax selection and greedy evaluation.

Conventions for every kernel: a Q-table is ``float64[n_states, n_joint]``; a library is
``float64[N, n_states, n_joint]``; ``kind, p, cells`` come from
:meth:`~perturb_robot.domains.base.TeamMDP.kernel_params`; ``starts`` lists the start states
(drawn uniformly per episode); a kernel that takes ``seed`` reseeds numba's generator first, so a
seed fixes every number it draws.
"""

from __future__ import annotations

import numpy as np

from perturb_robot._jit import njit
from perturb_robot.domains.base import KIND_FIRE
from perturb_robot.domains.fire import fire_step
from perturb_robot.domains.gridworld import grid_reset, grid_step

WORK_SIZE = 64


@njit
def env_reset(kind, work):
    """Start an episode: clear the domain's episode memory (GridWorld's collected tokens)."""
    if kind != KIND_FIRE:
        grid_reset(work)


@njit
def env_step(kind, p, cells, work, s, joint):
    """One sampled transition ``(s', r, done)`` of the domain ``kind``."""
    if kind == KIND_FIRE:
        return fire_step(p, work, s, joint)
    return grid_step(p, cells, work, s, joint)


@njit
def greedy(Q, s):
    """argmax_a Q[s, a], ties broken uniformly at random."""
    n = Q.shape[1]
    best = Q[s, 0]
    idx = 0
    ties = 1
    for a in range(1, n):
        v = Q[s, a]
        if v > best:
            best = v
            idx = a
            ties = 1
        elif v == best:
            ties += 1
            if np.random.random() * ties < 1.0:
                idx = a
    return idx


@njit
def row_max(Q, s):
    """max_a Q[s, a]."""
    best = Q[s, 0]
    for a in range(1, Q.shape[1]):
        if Q[s, a] > best:
            best = Q[s, a]
    return best


@njit
def epsilon_greedy(Q, s, eps):
    """A uniformly random joint action with probability ε, else the greedy one."""
    if np.random.random() < eps:
        return np.random.randint(Q.shape[1])
    return greedy(Q, s)


@njit
def q_update(Q, s, a, r, s2, done, alpha, gamma):
    """Q(s,a) ← (1−α) Q(s,a) + α [r + γ max_a' Q(s',a')]; no bootstrap past a goal."""
    target = r if done else r + gamma * row_max(Q, s2)
    Q[s, a] = (1.0 - alpha) * Q[s, a] + alpha * target


@njit
def local_update(Qr, s, a_r, r, s2, done, alpha, gamma):
    """The robot's local value Q(s, a_r), updated with the same rule on the action it took."""
    target = r if done else r + gamma * row_max(Qr, s2)
    Qr[s, a_r] = (1.0 - alpha) * Qr[s, a_r] + alpha * target


@njit
def softmax_choice(W, tau):
    """Sample c with P(c) = exp(τ W_c) / Σ_p exp(τ W_p), computed stably (shifted by the max)."""
    n = W.shape[0]
    if n == 1:
        return 0
    m = tau * W[0]
    for i in range(1, n):
        if tau * W[i] > m:
            m = tau * W[i]
    total = 0.0
    for i in range(n):
        total += np.exp(tau * W[i] - m)
    u = np.random.random() * total
    acc = 0.0
    for i in range(n):
        acc += np.exp(tau * W[i] - m)
        if u < acc:
            return i
    return n - 1


@njit
def seed_kernel(seed):
    np.random.seed(seed)


@njit
def evaluate_kernel(kind, p, cells, Q, starts, n_episodes, H, alpha, gamma, seed, returns):
    """Execute the greedy policy of Q for ``n_episodes``; write each discounted return.

    With ``alpha > 0`` each execution keeps learning as it goes (the Q-learning update on every
    executed step, as Update-QValues does when a partner is in the loop); every execution starts
    from the same Q, so the caller passes a copy it may lose.
    """
    np.random.seed(seed)
    work = np.zeros(WORK_SIZE, dtype=np.int64)
    learn = alpha > 0.0
    base = Q.copy() if learn else Q
    for k in range(n_episodes):
        if learn:
            Q[:, :] = base
        s = starts[np.random.randint(starts.shape[0])]
        env_reset(kind, work)
        total = 0.0
        disc = 1.0
        for _ in range(H):
            a = greedy(Q, s)
            s2, r, done = env_step(kind, p, cells, work, s, a)
            if learn:
                q_update(Q, s, a, r, s2, done, alpha, gamma)
            total += disc * r
            disc *= gamma
            s = s2
            if done:
                break
        returns[k] = total


@njit
def sample_kernel(kind, p, cells, starts, n_joint, H, seed, s_out, a_out, s2_out):
    """Fill ⟨s, a, s'⟩ samples under uniformly random joint actions, episodes of at most H."""
    np.random.seed(seed)
    work = np.zeros(WORK_SIZE, dtype=np.int64)
    n = s_out.shape[0]
    i = 0
    while i < n:
        s = starts[np.random.randint(starts.shape[0])]
        env_reset(kind, work)
        for _ in range(H):
            if i >= n:
                break
            a = np.random.randint(n_joint)
            s2, _r, done = env_step(kind, p, cells, work, s, a)
            s_out[i] = s
            a_out[i] = a
            s2_out[i] = s2
            i += 1
            s = s2
            if done:
                break
