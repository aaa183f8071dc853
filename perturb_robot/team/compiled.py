"""Communication inside the robot's learning, compiled: AdaPT whose Update-QValues asks
Human-Robot-Communicate with a simulated partner at every step (§6.1: "instead of simply calculating
the optimal joint action ⟨a*_h, a*_r⟩, as in line 6 in Update-QValues, the optimal joint action or
human input ⟨a*_h, a*_r⟩ is passed into our communication algorithm").

The kernels mirror :mod:`~perturb_robot.team.protocol` (Fig. 9) and
:mod:`~perturb_robot.team.partners` (the same choice rules, codes :data:`PARTNER_CODES`) decision
for decision; the tests check them against the Python versions. Exploration (Update-QValues line
4, a random joint action with probability ε) stays outside the exchange.
"""

from __future__ import annotations

import numpy as np

from perturb_robot._jit import njit
from perturb_robot.domains.base import KIND_FIRE, TeamMDP
from perturb_robot.errors import InvalidParameterError, check_positive_int
from perturb_robot.learning.kernels import (
    WORK_SIZE,
    env_reset,
    env_step,
    local_update,
    q_update,
    softmax_choice,
)
from perturb_robot.learning.params import QParams, TransferParams
from perturb_robot.team.partners import (
    NoisyRationalPartner,
    RandomPartner,
    SemiRationalPartner,
    SimulatedPartner,
)
from perturb_robot.team.protocol import AdaptiveThresholds, FixedThresholds

PARTNER_CODES = {"rational": 0, "semi-rational": 1, "random": 2, "noisy-rational": 3}
# Partner parameter vector: [code, p_suggest, top, p_accept, beta]
# Threshold vector: [adaptive?, eps_sugg, eps_acc, eps_max, scale, rate]


def partner_vector(partner: SimulatedPartner) -> np.ndarray:
    if partner.kind not in PARTNER_CODES:
        raise InvalidParameterError(f"no compiled rule for partner {partner.kind!r}")
    v = np.array([PARTNER_CODES[partner.kind], partner.p_suggest, 3.0, 0.5, 1.0])
    if isinstance(partner, SemiRationalPartner):
        v[2] = partner.top
    if isinstance(partner, RandomPartner):
        v[3] = partner.p_accept
    if isinstance(partner, NoisyRationalPartner):
        v[4] = partner.beta
    return v


def threshold_vector(th) -> np.ndarray:
    if isinstance(th, AdaptiveThresholds):
        return np.array([1.0, th.eps_max, th.eps_max, th.eps_max, th.scale, th.rate])
    if isinstance(th, FixedThresholds):
        return np.array([0.0, th.eps_sugg, th.eps_acc, 0.0, 1.0, 0.0])
    raise InvalidParameterError(f"unknown thresholds {th!r}")


@njit
def feasible_actions_k(kind, s, n_actions, out):
    """Fill ``out`` with the feasible actions (fire: burning fires and WAIT); return the count."""
    if kind != KIND_FIRE:
        for a in range(n_actions):
            out[a] = a
        return n_actions
    n = 0
    x = s
    levels = np.empty(5, dtype=np.int64)
    for i in range(4, -1, -1):
        levels[i] = x % 5
        x //= 5
    for i in range(5):
        if 1 <= levels[i] <= 3:
            out[n] = i
            n += 1
    out[n] = 5
    return n + 1


@njit
def _argmax_col(Q, s, n, a_r, feas, nf):
    """Best feasible a_h against a_r, ties at random."""
    best = -np.inf
    idx = feas[0]
    ties = 0
    for k in range(nf):
        h = feas[k]
        v = Q[s, h * n + a_r]
        if v > best + 1e-12:
            best = v
            idx = h
            ties = 1
        elif v >= best - 1e-12:
            ties += 1
            if np.random.random() * ties < 1.0:
                idx = h
    return idx


@njit
def _rank_pick(vals, k):
    """Uniform pick among the indices of the k largest ``vals`` (stable order for ties)."""
    order = np.argsort(-vals, kind="mergesort")
    m = min(k, vals.shape[0])
    return order[np.random.randint(m)]


@njit
def _in_top(vals, k, i):
    order = np.argsort(-vals, kind="mergesort")
    m = min(k, vals.shape[0])
    for j in range(m):
        if order[j] == i:
            return True
    return False


@njit
def _softmax_pick(vals, beta):
    z = (vals - vals.max()) / beta
    p = np.exp(z)
    p /= p.sum()
    u = np.random.random()
    acc = 0.0
    for i in range(p.shape[0]):
        acc += p[i]
        if u < acc:
            return i
    return p.shape[0] - 1


@njit
def partner_pick(pv, Q, s, n, a_r, feas, nf):
    """The partner's a_h given the robot's a_r (its choice rule)."""
    code = int(pv[0])
    if code == 0:
        return _argmax_col(Q, s, n, a_r, feas, nf)
    if code == 2:
        return feas[np.random.randint(nf)]
    vals = np.empty(nf)
    for k in range(nf):
        vals[k] = Q[s, feas[k] * n + a_r]
    if code == 1:
        return feas[_rank_pick(vals, int(pv[2]))]
    return feas[_softmax_pick(vals, pv[4])]


@njit
def partner_pair(pv, Q, s, n, feas, nf):
    """A joint action (a_h, a_r) by the same rule over the feasible pairs."""
    code = int(pv[0])
    m = nf * nf
    if code == 2:
        i = np.random.randint(m)
        return feas[i // nf], feas[i % nf]
    vals = np.empty(m)
    for i in range(m):
        vals[i] = Q[s, feas[i // nf] * n + feas[i % nf]]
    if code == 0:
        best = vals.max()
        cnt = 0
        for i in range(m):
            if vals[i] >= best - 1e-12:
                cnt += 1
        pick = np.random.randint(cnt)
        for i in range(m):
            if vals[i] >= best - 1e-12:
                if pick == 0:
                    return feas[i // nf], feas[i % nf]
                pick -= 1
    if code == 1:
        i = _rank_pick(vals, int(pv[2]))
    else:
        i = _softmax_pick(vals, pv[4])
    return feas[i // nf], feas[i % nf]


@njit
def partner_respond(pv, Q, s, n, a_h, a_r, feas, nf):
    """The partner's answer to the robot's suggestion: −1 to accept, else its own action."""
    code = int(pv[0])
    if code == 2:
        if nf <= 1 or np.random.random() < pv[3]:
            return -1
        k = np.random.randint(nf - 1)  # another feasible action
        for j in range(nf):
            if feas[j] != a_h:
                if k == 0:
                    return feas[j]
                k -= 1
        return -1
    if code == 3:
        own = partner_pick(pv, Q, s, n, a_r, feas, nf)
        return -1 if own == a_h else own
    if code == 0:
        best = -np.inf
        feasible = False
        for k in range(nf):
            best = max(best, Q[s, feas[k] * n + a_r])
            feasible = feasible or feas[k] == a_h
        if feasible and Q[s, a_h * n + a_r] >= best - 1e-12:
            return -1
        return partner_pick(pv, Q, s, n, a_r, feas, nf)
    vals = np.empty(nf)
    pos = -1
    for k in range(nf):
        vals[k] = Q[s, feas[k] * n + a_r]
        if feas[k] == a_h:
            pos = k
    if pos >= 0 and _in_top(vals, int(pv[2]), pos):
        return -1
    return partner_pick(pv, Q, s, n, a_r, feas, nf)


@njit
def communicate_k(robot_opens, Q, Qr, s, n, pv, eps_sugg, eps_acc, feas, nf):
    """Fig. 9 against the compiled partner; returns the joint action (a_h · n + a_r)."""
    if robot_opens:
        a_local = 0  # line 2
        for a in range(1, n):
            if Qr[s, a] > Qr[s, a_local]:
                a_local = a
        best_j = feas[0] * n
        for k in range(nf):  # ⟨a*_h, a*_r⟩ among the partner's feasible actions
            for a in range(n):
                j = feas[k] * n + a
                if Q[s, j] > Q[s, best_j]:
                    best_j = j
        expected = 0.0
        for k in range(nf):
            expected += Q[s, feas[k] * n + a_local]
        expected /= nf
        if Q[s, best_j] - expected > eps_sugg:  # line 3: suggest
            a_h, a_r = best_j // n, best_j % n
            h = partner_respond(pv, Q, s, n, a_h, a_r, feas, nf)
            if h < 0:
                return best_j
            br = 0
            for a in range(1, n):
                if Q[s, h * n + a] > Q[s, h * n + br]:
                    br = a
            return h * n + br
        h = partner_pick(pv, Q, s, n, a_local, feas, nf)  # line 6
        return h * n + a_local
    a_h, a_r = partner_pair(pv, Q, s, n, feas, nf)
    br = 0
    for a in range(1, n):
        if Q[s, a_h * n + a] > Q[s, a_h * n + br]:
            br = a
    if np.random.random() >= pv[1]:  # an update: line 10
        return a_h * n + br
    if Q[s, a_h * n + br] - Q[s, a_h * n + a_r] > eps_acc:  # line 12
        return a_h * n + br
    return a_h * n + a_r


@njit
def adapt_comm_kernel(
    kind,
    p,
    cells,
    Qs,
    Qrs,
    starts,
    K,
    H,
    alpha,
    gamma,
    eps,
    tau,
    delta_tau,
    n,
    pv,
    tv,
    seed,
    W,
    U,
    returns,
    chosen,
):
    """AdaPT (Fig. 3) whose Update-QValues line 6 is a Human-Robot-Communicate exchange."""
    np.random.seed(seed)
    work = np.zeros(WORK_SIZE, dtype=np.int64)
    feas = np.zeros(n, dtype=np.int64)
    W[:] = 0.0
    U[:] = 0
    adaptive = tv[0] > 0.0
    eps_sugg, eps_acc = tv[1], tv[2]
    regret = 0.0
    N = Qs.shape[0]
    for k in range(K):
        c = softmax_choice(W, tau)
        s = starts[np.random.randint(starts.shape[0])]
        env_reset(kind, work)
        total = 0.0
        disc = 1.0
        robot_opens = True
        for _ in range(H):
            if np.random.random() < eps:  # line 4
                a = np.random.randint(n * n)
            else:
                nf = feasible_actions_k(kind, s, n, feas)
                a = communicate_k(robot_opens, Qs[c], Qrs[c], s, n, pv, eps_sugg, eps_acc, feas, nf)
                if adaptive:
                    a_r = a % n
                    best = -np.inf
                    for h in range(n):
                        best = max(best, Qs[c][s, h * n + a_r])
                    regret += tv[5] * (best - Qs[c][s, a] - regret)
                    eps_sugg = eps_acc = tv[3] * np.exp(-regret / tv[4])
            robot_opens = not robot_opens
            s2, r, done = env_step(kind, p, cells, work, s, a)
            for i in range(N):
                q_update(Qs[i], s, a, r, s2, done, alpha, gamma)
                local_update(Qrs[i], s, a % n, r, s2, done, alpha, gamma)
            total += disc * r
            disc *= gamma
            s = s2
            if done:
                break
        W[c] = (W[c] * U[c] + total) / (U[c] + 1)
        U[c] += 1
        tau += delta_tau
        returns[k] = total
        chosen[k] = c


def adapt_with_partner(
    mdp: TeamMDP,
    library: np.ndarray,
    library_local: np.ndarray,
    partner: SimulatedPartner,
    thresholds=None,
    episodes: int = 2000,
    *,
    start="random",
    params: QParams = QParams(),
    transfer: TransferParams = TransferParams(),
    seed: int = 0,
):
    """AdaPT with a simulated partner in every learning step; returns an ``AdaPTResult``."""
    from perturb_robot.learning.adapt import AdaPTResult, max_weight_index

    episodes = check_positive_int("episodes", episodes)
    if mdp.n_agents != 2:
        raise InvalidParameterError(f"communication is between two agents, not {mdp.n_agents}")
    Qs = np.ascontiguousarray(library, dtype=np.float64).copy()
    Qrs = np.ascontiguousarray(library_local, dtype=np.float64).copy()
    if Qs.ndim != 3 or Qs.shape[1:] != (mdp.n_states, mdp.n_joint):
        raise InvalidParameterError(f"library shape {Qs.shape} does not fit {mdp!r}")
    if Qrs.shape != (Qs.shape[0], mdp.n_states, mdp.n_actions):
        raise InvalidParameterError(f"library_local shape {Qrs.shape} does not fit the library")
    th = thresholds if thresholds is not None else FixedThresholds()
    W = np.zeros(Qs.shape[0])
    U = np.zeros(Qs.shape[0], dtype=np.int64)
    returns = np.zeros(episodes)
    chosen = np.zeros(episodes, dtype=np.int64)
    kind, (p, cells) = mdp.kernel_kind, mdp.kernel_params()
    adapt_comm_kernel(
        kind,
        p,
        cells,
        Qs,
        Qrs,
        mdp.start_states(start),
        episodes,
        params.horizon,
        params.alpha,
        params.gamma,
        params.epsilon,
        transfer.tau,
        transfer.delta_tau,
        mdp.n_actions,
        partner_vector(partner),
        threshold_vector(th),
        seed,
        W,
        U,
        returns,
        chosen,
    )
    idx = max_weight_index(W, U)
    return AdaPTResult(Qs[idx].copy(), idx, Qrs[idx].copy(), W, U, Qs, Qrs, returns, chosen)
