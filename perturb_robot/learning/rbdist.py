"""PRQL-RBDist: PRQL seeded with the source task that RBDist finds most similar (Ammar et al. 2014;
paper §5).

RBDist measures how alike two MDPs are by training a Bernoulli–Bernoulli restricted Boltzmann
machine on ⟨s, a, s'⟩ samples of the source task and scoring the target task's samples by their
mean reconstruction error: the lower the error, the better the source's dynamics explain the
target's. PRQL-RBDist trains one RBM per source task on N samples, scores the target's first N
samples, and seeds PRQL with the Q of the lowest-error source.

Samples are binary codes (one-hot state digits, per-agent actions, next-state digits: see each
domain's ``transition_features``). A source's samples (``source_samples``) are drawn under
uniformly random joint actions from random starts (``"random"``, the default), or taken from the
source's own learning trajectories (``"trajectories"``: ε-greedy Q-learning episodes from random
starts continuing from the source's learned Q, as its training would go on — the paper's "N
samples from each training task"; docs/readings.md).

Two implementations of the same CD-k training (``method``): ``"reference"``, the plain float64
one-RBM-at-a-time numpy loop kept as the specification (:meth:`RBM.fit`), and ``"batched"``
(default), all source RBMs at once in float32 — the dense hidden-to-visible product on one BLAS
thread, the sigmoids as numpy's vectorised tanh, the products with the binary visible units (the
data, the reconstructions, the gradient's) as compiled row sums. Both read each RBM's generator
the same way: a permutation per epoch, and per minibatch one block of 24-bit uniforms taken two
per 64-bit draw of the bit generator (:func:`uniforms`). They differ only by float32 rounding (a
sampled unit flips where a uniform falls within rounding of its probability);
tests/test_rbdist.py checks that both choose the same source and agree on reconstruction errors.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from threadpoolctl import threadpool_limits

from perturb_robot._jit import njit
from perturb_robot.domains.base import TeamMDP
from perturb_robot.errors import InvalidParameterError, check_positive_int
from perturb_robot.learning.evaluation import sample_transitions
from perturb_robot.learning.kernels import WORK_SIZE, env_reset, env_step, epsilon_greedy, q_update
from perturb_robot.learning.params import SOURCE_SAMPLES as SOURCE_SAMPLES
from perturb_robot.learning.params import QParams, RBMParams, TransferParams
from perturb_robot.learning.prql import PRQLResult, prql
from perturb_robot.learning.q_learning import check_q

METHODS = ("batched", "reference")
#: BLAS threads for RBDist: its products are small (a 50-row minibatch), so a second thread only
#: adds contention — measured 5–10× slower than one thread on the shared 2-core machine.
BLAS_THREADS = 1


def _sigmoid(x: np.ndarray) -> np.ndarray:
    return 0.5 * (1.0 + np.tanh(0.5 * x))  # overflow-free logistic


def check_method(method: str) -> str:
    if method not in METHODS:
        raise InvalidParameterError(
            f"unknown RBDist method {method!r}: expected one of {', '.join(METHODS)}"
        )
    return method


class RBM:
    """A Bernoulli–Bernoulli RBM: binary visible v, binary hidden h, energy
    E(v, h) = −bᵀv − cᵀh − vᵀWh, trained by CD-k."""

    def __init__(self, n_visible: int, n_hidden: int, rng: np.random.Generator, scale: float):
        self.W = rng.normal(0.0, scale, size=(n_visible, n_hidden))
        self.b = np.zeros(n_visible)  # visible bias
        self.c = np.zeros(n_hidden)  # hidden bias

    @classmethod
    def from_arrays(cls, W: np.ndarray, b: np.ndarray, c: np.ndarray) -> RBM:
        rbm = cls.__new__(cls)
        rbm.W, rbm.b, rbm.c = W, b, c
        return rbm

    def hidden_probs(self, v: np.ndarray) -> np.ndarray:
        return _sigmoid(v @ self.W + self.c)

    def visible_probs(self, h: np.ndarray) -> np.ndarray:
        return _sigmoid(h @ self.W.T + self.b)

    def fit(self, data: np.ndarray, params: RBMParams, rng: np.random.Generator) -> RBM:
        """CD-k on ``data`` (the specification ``fit_batched`` follows): per epoch a random order,
        per minibatch one block of uniforms (:func:`minibatch_draws`) for its samples, in order:
        h₀, then per step v and (but for the last step) h."""
        data = np.asarray(data, dtype=np.float64)
        vel_w, vel_b, vel_c = np.zeros_like(self.W), np.zeros_like(self.b), np.zeros_like(self.c)
        n, nv = data.shape
        nh, k = self.W.shape[1], params.cd_steps
        self.b = _visible_bias(data)
        for _ in range(params.epochs):
            order = rng.permutation(n)
            for start in range(0, n, params.batch_size):
                v0 = data[order[start : start + params.batch_size]]
                m = v0.shape[0]
                u = uniforms(rng, minibatch_draws(m, nv, nh, k))
                pos = m * nh
                ph0 = self.hidden_probs(v0)
                h = (u[:pos].reshape(m, nh) < ph0).astype(np.float64)
                for step in range(k):
                    pv = self.visible_probs(h)
                    v = (u[pos : pos + m * nv].reshape(m, nv) < pv).astype(np.float64)
                    pos += m * nv
                    ph = self.hidden_probs(v)
                    if step < k - 1:
                        h = (u[pos : pos + m * nh].reshape(m, nh) < ph).astype(np.float64)
                        pos += m * nh
                grad_w = (v0.T @ ph0 - v.T @ ph) / m - params.weight_decay * self.W
                vel_w = params.momentum * vel_w + params.learning_rate * grad_w
                vel_b = params.momentum * vel_b + params.learning_rate * (v0 - v).mean(axis=0)
                vel_c = params.momentum * vel_c + params.learning_rate * (ph0 - ph).mean(axis=0)
                self.W += vel_w
                self.b += vel_b
                self.c += vel_c
        return self

    def reconstruction_error(self, data: np.ndarray) -> float:
        """Mean squared error between v and its mean-field reconstruction p(v | p(h | v)),
        computed in the RBM's dtype and summed in float64."""
        data = np.asarray(data, dtype=self.W.dtype)
        recon = self.visible_probs(self.hidden_probs(data))
        recon -= data
        recon *= recon
        return float(np.mean(np.sum(recon, axis=1, dtype=np.float64)))


def _visible_bias(data: np.ndarray) -> np.ndarray:
    """The reference's initial visible bias: the log-odds of each unit's mean (clipped)."""
    p = np.clip(data.mean(axis=-2, dtype=np.float64), 1e-3, 1 - 1e-3)
    return np.log(p) - np.log1p(-p)


def minibatch_draws(m: int, nv: int, nh: int, k: int) -> int:
    """Uniforms one CD-k minibatch of ``m`` samples reads: h₀, then per step v and (but for the
    last step, whose hidden sample no update reads) h."""
    return m * nh + k * m * nv + (k - 1) * m * nh


def _raw(rng: np.random.Generator, n: int) -> np.ndarray:
    """``n`` 32-bit words from ``rng``'s bit generator, two per 64-bit draw (⌈n/2⌉ draws)."""
    return rng.bit_generator.random_raw((n + 1) // 2).view(np.uint32)[:n]


def uniforms(rng: np.random.Generator, n: int) -> np.ndarray:
    """``n`` uniforms on [0, 1) with 24 bits each (exact in float32 and float64), from 32-bit
    words of the bit generator: a unit is on when its uniform is below its probability."""
    return (_raw(rng, n) >> 8) * 2.0**-24


@njit
def _add_rows(A, s, idx, n, out, o, sign):
    """out[s, o] += sign · Σ_{t < n} A[s, idx[t]], four rows per pass over the output row."""
    nh = out.shape[2]
    g = 0
    while g + 4 <= n:
        a, b, c, d = idx[g], idx[g + 1], idx[g + 2], idx[g + 3]
        for q in range(nh):
            out[s, o, q] += sign * ((A[s, a, q] + A[s, b, q]) + (A[s, c, q] + A[s, d, q]))
        g += 4
    while g < n:
        a = idx[g]
        for q in range(nh):
            out[s, o, q] += sign * A[s, a, q]
        g += 1


@njit
def _actives(V, act, cnt):
    """act[s, i, :cnt[s, i]]: the units on in the binary (0/1) row V[s, i], in order (``act``
    has a spare last column: the lists are written without a branch to mispredict)."""
    S, N, nv = V.shape
    for s in range(S):
        for i in range(N):
            n = 0
            for j in range(nv):
                act[s, i, n] = j
                n += V[s, i, j] != 0.0
            cnt[s, i] = n


@njit
def _sample_actives(t, raw, pos, act, cnt):
    """The visible sample (a unit is on where 2u − 1 < t, as :func:`_sample`), kept only as its
    active-unit lists."""
    S, m, nv = t.shape
    for s in range(S):
        for r in range(m):
            base, n = pos + r * nv, 0
            for j in range(nv):
                u = np.float32(raw[s, base + j] >> np.uint32(8))
                act[s, r, n] = j
                n += u * np.float32(2.0**-23) - np.float32(1.0) < t[s, r, j]
            cnt[s, r] = n


@njit
def _hidden_half(act, cnt, rows, W, c, out):
    """out[s, r] = (c[s] + v @ W[s]) / 2 for the binary v whose active units are
    act[s, i, :cnt[s, i]], i = rows[s, r]: the sum of the rows of W they select (one-hot data:
    ~1/8 of a dense product)."""
    S, m = rows.shape
    nh = W.shape[2]
    one = out.dtype.type(1.0)
    for s in range(S):
        for r in range(m):
            i = rows[s, r]
            for q in range(nh):
                out[s, r, q] = c[s, q]
            _add_rows(W, s, act[s, i], cnt[s, i], out, r, one)
            for q in range(nh):
                out[s, r, q] *= 0.5
    return out


@njit
def _sample(t, raw, pos, value, out):
    """out = value where u < p else 0, for p = (1 + t) / 2 given as t = tanh(x / 2) and the
    24-bit uniforms u of raw[s, pos:]: u < p ⇔ 2u − 1 < t (exact in float32)."""
    S, m, n = t.shape
    for s in range(S):
        for r in range(m):
            base = pos + r * n
            for q in range(n):
                u = np.float32(raw[s, base + q] >> np.uint32(8))  # 24 bits: exact
                w = u * np.float32(2.0**-23) - np.float32(1.0)
                out[s, r, q] = value if w < t[s, r, q] else 0.0
    return out


@njit
def _update(act0, cnt0, rows, act, cnt, p0, p, W, vW, b, vb, c, vc, mom, scale, decay):
    """Momentum CD step: vW ← mom·vW − decay·W + scale·(v₀ᵀp₀ − vᵀp), vb, vc alike (no decay);
    then W, b, c += their velocities. v₀ (the data rows ``rows``) and v (the minibatch's own
    rows) come as active-unit lists; ``p0``, ``p`` arrive as tanh(x / 2) and are turned into
    probabilities (times ``scale``) in place; each row of the gradient sums the rows of p₀ and
    p where its unit is on."""
    S, m = rows.shape
    nv, nh = W.shape[1], W.shape[2]
    pos, neg = np.empty((nv, m), dtype=np.int64), np.empty((nv, m), dtype=np.int64)
    n_pos, n_neg = np.empty(nv, dtype=np.int64), np.empty(nv, dtype=np.int64)
    one = W.dtype.type(1.0)
    half = W.dtype.type(0.5) * scale
    for s in range(S):
        for q in range(nh):
            vc[s, q] *= mom
        for r in range(m):
            for q in range(nh):
                p0[s, r, q] = half + half * p0[s, r, q]
                p[s, r, q] = half + half * p[s, r, q]
                vc[s, q] += p0[s, r, q] - p[s, r, q]
        n_pos[:] = 0
        n_neg[:] = 0
        for r in range(m):  # per unit, the rows where it is on
            i = rows[s, r]
            for t in range(cnt0[s, i]):
                j = act0[s, i, t]
                pos[j, n_pos[j]] = r
                n_pos[j] += 1
            for t in range(cnt[s, r]):
                j = act[s, r, t]
                neg[j, n_neg[j]] = r
                n_neg[j] += 1
        for j in range(nv):
            for q in range(nh):
                vW[s, j, q] = mom * vW[s, j, q] - decay * W[s, j, q]
            _add_rows(p0, s, pos[j], n_pos[j], vW, j, one)
            _add_rows(p, s, neg[j], n_neg[j], vW, j, -one)
            for q in range(nh):
                W[s, j, q] += vW[s, j, q]
            vb[s, j] = mom * vb[s, j] + scale * (n_pos[j] - n_neg[j])
            b[s, j] += vb[s, j]
        for q in range(nh):
            c[s, q] += vc[s, q]


def fit_batched(
    data: np.ndarray,
    n_hidden: int,
    params: RBMParams,
    rngs: list[np.random.Generator],
    dtype: type[np.floating] = np.float32,
) -> list[RBM]:
    """Train ``len(rngs)`` RBMs at once, RBM i on ``data[i]`` (shape sources × samples × visible)
    with generator ``rngs[i]``: the same initial weights, minibatch orders, uniforms, CD-k chains
    and momentum updates as ``RBM(...).fit(data[i], params, rngs[i])``, in float32. Sigmoids as
    tanh(x/2) (numpy's vectorised tanh); the binary visible vectors (the data, the
    reconstructions) are kept as lists of their active units, and their products add up the rows
    those select; the product with the dense hidden sample is BLAS."""
    S, n, nv = data.shape
    nh, bs, k = n_hidden, params.batch_size, params.cd_steps
    dt = np.dtype(dtype).type
    W = np.stack([r.normal(0.0, params.init_scale, size=(nv, nh)) for r in rngs]).astype(dt)
    b = _visible_bias(data).astype(dt)  # (S, nv)
    c = np.zeros((S, nh), dtype=dt)
    vW, vb, vc = np.zeros_like(W), np.zeros_like(b), np.zeros_like(c)
    X = np.ascontiguousarray(data, dtype=dt)
    if not np.all((X == 0) | (X == 1)):
        raise InvalidParameterError("RBDist samples must be binary (0/1) codes")
    kmax = int((X != 0).sum(axis=2).max(initial=0))
    act0 = np.empty((S, n, kmax + 1), dtype=np.int32)  # the data rows' active units
    cnt0 = np.empty((S, n), dtype=np.int64)
    _actives(X, act0, cnt0)
    act, cnt = np.empty((S, bs, nv + 1), dtype=np.int32), np.empty((S, bs), dtype=np.int64)
    raw = np.empty((S, minibatch_draws(bs, nv, nh, k)), dtype=np.uint32)
    T0, T, H = (np.empty((S, bs, nh), dt) for _ in range(3))
    PV = np.empty((S, bs, nv), dt)
    own_rows = np.tile(np.arange(bs), (S, 1))  # a minibatch's own rows, for v
    Wt = W.transpose(0, 2, 1)  # a transposed view: BLAS reads it as is
    mom, decay = dt(params.momentum), dt(params.learning_rate * params.weight_decay)
    half = dt(0.5)
    for _ in range(params.epochs):
        orders = np.stack([r.permutation(n) for r in rngs])
        for start in range(0, n, bs):
            m = min(bs, n - start)
            t0, t, h, pv = T0[:, :m], T[:, :m], H[:, :m], PV[:, :m]
            draws = minibatch_draws(m, nv, nh, k)
            for i, r in enumerate(rngs):
                raw[i, :draws] = _raw(r, draws)
            rows = orders[:, start : start + m]
            np.tanh(_hidden_half(act0, cnt0, rows, W, c, t0), out=t0)  # t = tanh(x/2)
            _sample(t0, raw, 0, half, h)  # h/2, so that h/2 @ Wᵀ is x/2
            pos = m * nh
            for step in range(k):
                np.matmul(h, Wt, out=pv)
                pv += half * b[:, None, :]
                np.tanh(pv, out=pv)
                _sample_actives(pv, raw, pos, act, cnt)  # v, as its active units
                pos += m * nv
                np.tanh(_hidden_half(act, cnt, own_rows[:, :m], W, c, t), out=t)
                if step < k - 1:
                    _sample(t, raw, pos, half, h)
                    pos += m * nh
            _update(act0, cnt0, rows, act, cnt, t0, t, W, vW, b, vb, c, vc, mom,
                    dt(params.learning_rate / m), decay)  # fmt: skip
    return [RBM.from_arrays(W[i], b[i], c[i]) for i in range(S)]


def transition_data(mdp: TeamMDP, n: int, *, start: str, horizon: int, seed: int) -> np.ndarray:
    """``n`` binary-coded ⟨s, a, s'⟩ samples of ``mdp``."""
    s, a, s2 = sample_transitions(mdp, n, start=start, horizon=horizon, seed=seed)
    return mdp.transition_features(s, a, s2)


@njit
def _trajectory_kernel(kind, p, cells, Q, starts, H, alpha, gamma, eps, seed, s_out, a_out, s2_out):
    """Fill ⟨s, a, s'⟩ from ε-greedy Q-learning episodes of at most H steps, updating ``Q``."""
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
            a = epsilon_greedy(Q, s, eps)
            s2, r, done = env_step(kind, p, cells, work, s, a)
            q_update(Q, s, a, r, s2, done, alpha, gamma)
            s_out[i], a_out[i], s2_out[i] = s, a, s2
            i += 1
            s = s2
            if done:
                break


def trajectory_data(
    mdp: TeamMDP, Q: np.ndarray, n: int, *, params: QParams = QParams(), seed: int = 0
) -> np.ndarray:
    """``n`` binary-coded ⟨s, a, s'⟩ samples of ``mdp`` from its own learning trajectories:
    ε-greedy Q-learning (``params``) from random starts, continuing from ``Q`` (a copy)."""
    n = check_positive_int("n", n)
    Q = check_q(mdp, Q).copy()
    s, a, s2 = (np.zeros(n, dtype=np.int64) for _ in range(3))
    kind, (p, cells) = mdp.kernel_kind, mdp.kernel_params()
    _trajectory_kernel(
        kind, p, cells, Q, mdp.start_states("random"), params.horizon, params.alpha,
        params.gamma, params.epsilon, seed, s, a, s2,
    )  # fmt: skip
    return mdp.transition_features(s, a, s2)


def check_source_samples(source_samples: str) -> str:
    if source_samples not in SOURCE_SAMPLES:
        raise InvalidParameterError(
            f"source_samples={source_samples!r}: expected one of {', '.join(SOURCE_SAMPLES)}"
        )
    return source_samples


def train_source_rbms(
    sources: list[TeamMDP],
    n_samples: int,
    n_hidden: int,
    *,
    rbm: RBMParams = RBMParams(),
    horizon: int = 30,
    seed: int = 0,
    method: str = "batched",
    source_samples: str = "random",
    library: np.ndarray | None = None,
    params: QParams | None = None,
) -> list[RBM]:
    """One RBM per source task, each on ``n_samples`` samples of that source (``method``: see
    the module docstring; both consume the same seeds the same way).

    ``source_samples``: ``"random"`` — random joint actions from random starts, episodes of at
    most ``horizon``; ``"trajectories"`` — the source's own learning trajectories, continuing
    Q-learning (``params``, default :class:`QParams` with ``horizon``) from ``library[i]``, the
    source's learned Q (required)."""
    n_hidden = check_positive_int("n_hidden", n_hidden)
    check_method(method)
    check_source_samples(source_samples)
    seeds = np.random.SeedSequence(seed).generate_state(2 * len(sources))
    if source_samples == "trajectories":
        if library is None or len(library) != len(sources):
            raise InvalidParameterError(
                "source_samples='trajectories' needs library: one learned Q per source task "
                f"({len(sources)}), got {'none' if library is None else len(library)}"
            )
        qp = params if params is not None else QParams(horizon=horizon)
        datas = [trajectory_data(mdp, library[i], n_samples, params=qp, seed=int(seeds[2 * i]))
                 for i, mdp in enumerate(sources)]  # fmt: skip
    else:
        datas = [
            transition_data(mdp, n_samples, start="random", horizon=horizon, seed=int(seeds[2 * i]))
            for i, mdp in enumerate(sources)
        ]
    # SFC64: numpy's fastest bit generator (measured ~8 % off the grid's 500-unit training)
    rngs = [np.random.Generator(np.random.SFC64(int(x))) for x in seeds[1::2]]
    with threadpool_limits(BLAS_THREADS, user_api="blas"):
        if method == "batched":
            X = np.empty((len(datas), *datas[0].shape), dtype=np.float32)
            for i, d in enumerate(datas):
                X[i] = d  # binary: exact in float32
            return fit_batched(X, n_hidden, rbm, rngs)
        return [
            RBM(d.shape[1], n_hidden, r, rbm.init_scale).fit(d, rbm, r)
            for d, r in zip(datas, rngs, strict=True)
        ]


@dataclass
class RBDistResult:
    """errors: mean reconstruction error of the target's samples under each source's RBM;
    chosen: the lowest-error source; prql: the PRQL run seeded with it."""

    errors: np.ndarray
    chosen: int
    prql: PRQLResult

    @property
    def Q(self) -> np.ndarray:
        return self.prql.Q


def rbdist_errors(
    target: TeamMDP,
    rbms: list[RBM],
    n_samples: int,
    *,
    start: str = "task",
    horizon: int = 30,
    seed: int = 0,
) -> np.ndarray:
    """Mean reconstruction error of the target's first ``n_samples`` samples per source RBM."""
    data = transition_data(target, n_samples, start=start, horizon=horizon, seed=seed)
    with threadpool_limits(BLAS_THREADS, user_api="blas"):
        return np.array([r.reconstruction_error(data) for r in rbms])


def prql_rbdist(
    target: TeamMDP,
    sources: list[TeamMDP],
    library: np.ndarray,
    episodes: int = 2000,
    *,
    n_hidden: int = 100,
    n_samples: int = 5000,
    rbms: list[RBM] | None = None,
    rbm: RBMParams = RBMParams(),
    start: str = "task",
    params: QParams = QParams(),
    transfer: TransferParams = TransferParams(),
    seed: int = 0,
    method: str = "batched",
    source_samples: str = "random",
) -> RBDistResult:
    """The whole PRQL-RBDist pipeline: RBMs on the sources (unless ``rbms`` are given, trained
    with ``n_hidden`` units by ``method`` on ``source_samples``: random-action samples, or the
    sources' own learning trajectories continuing from ``library``), the target's samples
    scored, PRQL seeded with the winner."""
    check_source_samples(source_samples)
    if len(sources) != len(library):
        raise InvalidParameterError(
            f"{len(sources)} source tasks but {len(library)} library Q's: one Q per source"
        )
    s_rbm, s_target, s_prql = (int(x) for x in np.random.SeedSequence(seed).generate_state(3))
    if rbms is None:
        rbms = train_source_rbms(
            sources, n_samples, n_hidden, rbm=rbm, horizon=params.horizon, seed=s_rbm,
            method=method, source_samples=source_samples, library=library, params=params,
        )  # fmt: skip
    errors = rbdist_errors(
        target, rbms, n_samples, start=start, horizon=params.horizon, seed=s_target
    )
    chosen = int(np.argmin(errors))
    result = prql(
        target, library, episodes, prior=library[chosen], start=start, params=params,
        transfer=transfer, seed=s_prql,
    )  # fmt: skip
    return RBDistResult(errors, chosen, result)
