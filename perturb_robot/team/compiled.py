"""Communication inside the robot's learning, compiled: AdaPT whose Update-QValues asks
Human-Robot-Communicate with a simulated partner at every step (§6.1: "instead of simply calculating
the optimal joint action ⟨a*_h, a*_r⟩, as in line 6 in Update-QValues, the optimal joint action or
human input ⟨a*_h, a*_r⟩ is passed into our communication algorithm").

The kernels mirror :mod:`~perturb_robot.team.protocol` (Fig. 9) and
:mod:`~perturb_robot.team.partners` (the same choice rules, codes :data:`PARTNER_CODES`) decision
for decision; the tests check them against the Python versions. Exploration (Update-QValues line
4, a random joint action with probability ε) stays outside the exchange. Every argmax over a_r
ranges over the robot's feasible actions; the local value Q(s, a_r) and Fig. 9 line 4 follow
:class:`~perturb_robot.team.protocol.ProtocolOptions` (vector :func:`options_vector`). The counts
N(s, a_r, a_h) of the partner's own choices (for ``local_value="expected"``) grow in place, and a
stored local table moves toward the joint Q's target (:func:`local_update_joint`).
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
    epsilon_greedy,
    q_update,
    row_max,
    softmax_choice,
)
from perturb_robot.learning.params import QParams, TransferParams
from perturb_robot.resources import episode_buffer
from perturb_robot.team.fitted import FittedPartner
from perturb_robot.team.partners import (
    NoisyRationalPartner,
    RandomPartner,
    SemiRationalPartner,
    SimulatedPartner,
)
from perturb_robot.team.protocol import (
    LOCAL_VALUES,
    AdaptiveThresholds,
    FixedThresholds,
    ProtocolOptions,
    max_local,
)

PARTNER_CODES = {"rational": 0, "semi-rational": 1, "random": 2, "noisy-rational": 3, "fitted": 4}
FITTED = 4
#: Where a fitted partner's tables start in its vector (FittedPartner.tables, after the five).
F_OFF = 5
#: No partner: the robot picks the joint action itself (Update-QValues line 6).
SELF = -1
# Partner parameter vector: [code, p_suggest, top, p_accept (-1: from the choice rule), beta],
# then for a fitted partner its tables (:func:`_f_suggest` ... read them)
# Threshold vector: [adaptive?, eps_sugg, eps_acc, eps_max, scale, rate]
# Options vector: [local value (index in LOCAL_VALUES), prior κ, line 4 returned?, keep on reject?]
LOCAL_MAX, LOCAL_EXPECTED, LOCAL_STORED = range(3)


def partner_vector(partner: SimulatedPartner) -> np.ndarray:
    if partner.kind not in PARTNER_CODES:
        raise InvalidParameterError(f"no compiled rule for partner {partner.kind!r}")
    v = np.array([PARTNER_CODES[partner.kind], partner.p_suggest, 3.0, -1.0, 1.0])
    if isinstance(partner, SemiRationalPartner):
        v[2] = partner.top
    if isinstance(partner, RandomPartner) and partner.p_accept is not None:
        v[3] = partner.p_accept
    if isinstance(partner, NoisyRationalPartner):
        v[4] = partner.beta
    if isinstance(partner, FittedPartner):
        v = np.concatenate([v, partner.tables()])
    return v


def self_vector() -> np.ndarray:
    """The partner vector of no partner: the robot chooses both actions."""
    return np.array([float(SELF), 0.0, 3.0, -1.0, 1.0])


def options_vector(options: ProtocolOptions, simulated: bool = True) -> np.ndarray:
    return np.array([
        float(LOCAL_VALUES.index(options.local_value)),
        options.prior,
        1.0 if options.suggestion_returned(simulated) else 0.0,
        1.0 if options.on_reject == "keep" else 0.0,
    ])  # fmt: skip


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


# -- a fitted partner's tables (layout: FittedPartner.tables) ----------------------------------
@njit
def _f_suggest(pv, n, nf):
    return pv[F_OFF + nf - 1]


@njit
def _f_choose(pv, n, nf, k):
    return pv[F_OFF + n + (nf - 1) * n + k]


@njit
def _f_pair(pv, n, nf, k):
    return pv[F_OFF + n + n * n + (nf - 1) * n * n + k]


@njit
def _f_accept(pv, n, k):
    return pv[F_OFF + n + n * n + n * n * n + k]


@njit
def _draw_rank(p, m):
    """A rank 0..m−1 drawn with the probabilities ``p[:m]``."""
    u = np.random.random()
    acc = 0.0
    for k in range(m):
        acc += p[k]
        if u < acc:
            return k
    return m - 1


@njit
def _fitted_pick(pv, vals, n, nf, exclude):
    """Index into ``vals`` drawn by the fitted choose probabilities of its ranks (never
    ``exclude``, renormalized, when ``exclude`` >= 0)."""
    order = np.argsort(-vals, kind="mergesort")
    p = np.empty(nf)
    for k in range(nf):
        p[k] = 0.0 if order[k] == exclude else _f_choose(pv, n, nf, k)
    p /= p.sum()
    return order[_draw_rank(p, nf)]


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
    if code == FITTED:
        return feas[_fitted_pick(pv, vals, n, nf, -1)]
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
    elif code == FITTED:
        order = np.argsort(-vals, kind="mergesort")
        p = np.empty(m)
        for k in range(m):
            p[k] = _f_pair(pv, n, nf, k)
        i = order[_draw_rank(p, m)]
    else:
        i = _softmax_pick(vals, pv[4])
    return feas[i // nf], feas[i % nf]


@njit
def partner_respond(pv, Q, s, n, a_h, a_r, feas, nf):
    """The partner's answer to the robot's suggestion: −1 to accept, else its own action."""
    code = int(pv[0])
    if code == 2:
        if pv[3] < 0.0:  # its uniform pick: accept when it is a*_h
            own = feas[np.random.randint(nf)]
            return -1 if own == a_h else own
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
    if code == FITTED:  # accept by the rank of a*_h, else name a pick other than a*_h
        if pos < 0:
            return feas[_fitted_pick(pv, vals, n, nf, -1)]
        order = np.argsort(-vals, kind="mergesort")
        rank = 0
        while order[rank] != pos:
            rank += 1
        if nf <= 1 or np.random.random() < _f_accept(pv, n, rank):
            return -1
        return feas[_fitted_pick(pv, vals, n, nf, pos)]
    if pos >= 0 and _in_top(vals, int(pv[2]), pos):
        return -1
    return partner_pick(pv, Q, s, n, a_r, feas, nf)


@njit
def local_value_k(Q, Qr, C, s, n, a_r, mode, prior, feas, nf):
    """Q(s, a_r): max over the feasible a_h, the expectation under P(a_h | s, a_r) smoothed by
    κ = ``prior`` (C holds the counts N(s, a_r, a_h)), or the stored table."""
    if mode == LOCAL_STORED:
        return Qr[s, a_r]
    if mode == LOCAL_MAX:
        best = -np.inf
        for k in range(nf):
            best = max(best, Q[s, feas[k] * n + a_r])
        return best
    acc = 0.0
    total = prior
    for k in range(nf):
        h = feas[k]
        acc += (C[s, a_r, h] + prior / nf) * Q[s, h * n + a_r]
        total += C[s, a_r, h]
    return acc / total


@njit
def best_response_k(Q, s, n, a_h, feas, nf):
    """argmax over the feasible a_r of Q(s, a_h, a_r) (first maximum)."""
    br = feas[0]
    for k in range(1, nf):
        if Q[s, a_h * n + feas[k]] > Q[s, a_h * n + br]:
            br = feas[k]
    return br


@njit
def communicate_k(robot_opens, Q, Qr, C, s, n, pv, eps_sugg, eps_acc, ov, feas, nf):
    """Fig. 9 against the compiled partner; returns (joint action a_h · n + a_r, whether the
    partner chose a_h itself)."""
    mode, prior = int(ov[0]), ov[1]
    if robot_opens:
        a_local = feas[0]  # line 2, over the feasible a_r
        v_local = local_value_k(Q, Qr, C, s, n, a_local, mode, prior, feas, nf)
        for k in range(1, nf):
            v = local_value_k(Q, Qr, C, s, n, feas[k], mode, prior, feas, nf)
            if v > v_local:
                a_local, v_local = feas[k], v
        best_j = feas[0] * n + feas[0]
        for k in range(nf):  # ⟨a*_h, a*_r⟩ among the feasible pairs
            for kk in range(nf):
                j = feas[k] * n + feas[kk]
                if Q[s, j] > Q[s, best_j]:
                    best_j = j
        if mode == LOCAL_EXPECTED:  # E_{a_h} under the belief P(a_h | s, a'_r)
            expected = v_local
        else:
            expected = 0.0
            for k in range(nf):
                expected += Q[s, feas[k] * n + a_local]
            expected /= nf
        if Q[s, best_j] - expected > eps_sugg:  # line 3: suggest
            if ov[2] > 0.5:  # line 4: the suggestion is the joint action
                return best_j, False
            a_h, a_r = best_j // n, best_j % n
            h = partner_respond(pv, Q, s, n, a_h, a_r, feas, nf)
            if h < 0:
                return best_j, True
            if ov[3] > 0.5:
                return h * n + a_r, True
            return h * n + best_response_k(Q, s, n, h, feas, nf), True
        h = partner_pick(pv, Q, s, n, a_local, feas, nf)  # line 6
        return h * n + a_local, True
    a_h, a_r = partner_pair(pv, Q, s, n, feas, nf)
    br = best_response_k(Q, s, n, a_h, feas, nf)  # line 8
    p_suggest = _f_suggest(pv, n, nf) if int(pv[0]) == FITTED else pv[1]
    if np.random.random() >= p_suggest:  # an update: line 10
        return a_h * n + br, True
    if Q[s, a_h * n + br] - Q[s, a_h * n + a_r] > eps_acc:  # line 12
        return a_h * n + br, True
    return a_h * n + a_r, True


@njit
def local_update_joint(Qr, Q, s, a_r, r, s2, done, alpha, gamma):
    """The stored Q(s, a_r) toward r + γ max_{a_h, a_r} Q(s', ·): the joint Q's target, so the
    table estimates E[Q(s, a_h, a_r)] under the executed a_h and cannot run ahead of Q."""
    target = r if done else r + gamma * row_max(Q, s2)
    Qr[s, a_r] = (1.0 - alpha) * Qr[s, a_r] + alpha * target


@njit
def adapt_comm_kernel(
    kind,
    p,
    cells,
    Qs,
    Qrs,
    C,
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
    ov,
    seed,
    W,
    U,
    returns,
    chosen,
):
    """AdaPT (Fig. 3) whose Update-QValues line 6 is a Human-Robot-Communicate exchange (or, with
    the partner code ``SELF``, the robot's own ε-greedy joint choice)."""
    np.random.seed(seed)
    work = np.zeros(WORK_SIZE, dtype=np.int64)
    feas = np.zeros(n, dtype=np.int64)
    W[:] = 0.0
    U[:] = 0
    adaptive = tv[0] > 0.0
    eps_sugg, eps_acc = tv[1], tv[2]
    regret = 0.0
    N = Qs.shape[0]
    mode = int(ov[0])
    alone = int(pv[0]) == SELF
    for k in range(K):
        c = softmax_choice(W, tau)
        s = starts[np.random.randint(starts.shape[0])]
        env_reset(kind, work)
        total = 0.0
        disc = 1.0
        robot_opens = True
        for _ in range(H):
            if alone:
                a = epsilon_greedy(Qs[c], s, eps)  # lines 3-6
            elif np.random.random() < eps:  # line 4
                a = np.random.randint(n * n)
            else:
                nf = feasible_actions_k(kind, s, n, feas)
                a, chose = communicate_k(
                    robot_opens, Qs[c], Qrs[c], C, s, n, pv, eps_sugg, eps_acc, ov, feas, nf
                )
                if chose and mode == LOCAL_EXPECTED:
                    C[s, a % n, a // n] += 1.0
                if adaptive and chose:
                    a_r = a % n
                    best = -np.inf
                    for h in range(n):
                        best = max(best, Qs[c][s, h * n + a_r])
                    regret += tv[5] * (best - Qs[c][s, a] - regret)
                    eps_sugg = eps_acc = tv[3] * np.exp(-regret / tv[4])
            robot_opens = not robot_opens
            s2, r, done = env_step(kind, p, cells, work, s, a)
            for i in range(N):
                if mode == LOCAL_STORED:
                    local_update_joint(Qrs[i], Qs[i], s, a % n, r, s2, done, alpha, gamma)
                q_update(Qs[i], s, a, r, s2, done, alpha, gamma)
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


def _run(mdp, library, library_local, pv, th, ov, counts, episodes, start, params, transfer,
         seed):  # fmt: skip
    from perturb_robot.learning.adapt import AdaPTResult, max_weight_index

    episodes = check_positive_int("episodes", episodes)
    if mdp.n_agents != 2:
        raise InvalidParameterError(f"communication is between two agents, not {mdp.n_agents}")
    Qs = np.ascontiguousarray(library, dtype=np.float64).copy()
    if Qs.ndim != 3 or Qs.shape[1:] != (mdp.n_states, mdp.n_joint):
        raise InvalidParameterError(f"library shape {Qs.shape} does not fit {mdp!r}")
    if library_local is None:
        Qrs = np.stack([max_local(Q, mdp.n_actions) for Q in Qs])
    else:
        Qrs = np.ascontiguousarray(library_local, dtype=np.float64).copy()
    if Qrs.shape != (Qs.shape[0], mdp.n_states, mdp.n_actions):
        raise InvalidParameterError(f"library_local shape {Qrs.shape} does not fit the library")
    n = mdp.n_actions
    if counts is None:
        counts = np.zeros((mdp.n_states, n, n))
    elif counts.shape != (mdp.n_states, n, n) or counts.dtype != np.float64:
        raise InvalidParameterError(
            f"counts has shape {counts.shape} ({counts.dtype}): expected float64 "
            f"({mdp.n_states}, {n}, {n})"
        )
    W = np.zeros(Qs.shape[0])
    U = np.zeros(Qs.shape[0], dtype=np.int64)
    returns = episode_buffer(episodes)
    chosen = episode_buffer(episodes, "int64")
    kind, (p, cells) = mdp.kernel_kind, mdp.kernel_params()
    adapt_comm_kernel(
        kind, p, cells, Qs, Qrs, counts, mdp.start_states(start), episodes, params.horizon,
        params.alpha, params.gamma, params.epsilon, transfer.tau, transfer.delta_tau, n, pv,
        threshold_vector(th), ov, seed, W, U, returns, chosen,
    )  # fmt: skip
    idx = max_weight_index(W, U)
    return AdaPTResult(Qs[idx].copy(), idx, Qrs[idx].copy(), W, U, Qs, Qrs, returns, chosen)


def adapt_with_partner(
    mdp: TeamMDP,
    library: np.ndarray,
    library_local: np.ndarray | None,
    partner: SimulatedPartner,
    thresholds=None,
    episodes: int = 2000,
    *,
    start="random",
    params: QParams = QParams(),
    transfer: TransferParams = TransferParams(),
    seed: int = 0,
    options: ProtocolOptions | None = None,
    counts: np.ndarray | None = None,
):
    """AdaPT with a simulated partner in every learning step; returns an ``AdaPTResult``.

    ``library_local``: the stored local tables to start from (``local_value="stored"``; None:
    max_{a_h} Q). ``counts``: N(s, a_r, a_h), float64 (n_states, n, n), grown in place by the
    partner's own choices when ``local_value="expected"``.
    """
    th = thresholds if thresholds is not None else FixedThresholds()
    ov = options_vector(options if options is not None else ProtocolOptions())
    if isinstance(partner, FittedPartner) and partner.model.n_actions != mdp.n_actions:
        raise InvalidParameterError(
            f"the fitted partner was fitted on {partner.model.n_actions} actions; this task has "
            f"{mdp.n_actions}"
        )
    return _run(mdp, library, library_local, partner_vector(partner), th, ov, counts, episodes,
                start, params, transfer, seed)  # fmt: skip


def learn_alone(
    mdp: TeamMDP,
    library: np.ndarray,
    library_local: np.ndarray | None,
    episodes: int,
    *,
    start="random",
    params: QParams = QParams(),
    transfer: TransferParams = TransferParams(),
    seed: int = 0,
):
    """AdaPT (Q-learning with one entry) where the robot picks both actions, the stored local
    tables updated toward the joint Q's target (``local_value="stored"``)."""
    ov = options_vector(ProtocolOptions(local_value="stored"))
    return _run(mdp, library, library_local, self_vector(), FixedThresholds(), ov, None,
                episodes, start, params, transfer, seed)  # fmt: skip
