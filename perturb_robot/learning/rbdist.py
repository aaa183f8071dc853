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

Two implementations of the same CD-k training (``method``): ``"batched"`` (default) trains all
source RBMs at once in float32 — the dense hidden-to-visible product on one BLAS thread, the
products with the binary visible units as compiled row sums — drawing each RBM's uniforms from
the same generator stream, in the same order, as ``"reference"``: the plain float64
one-RBM-at-a-time numpy loop kept as the specification. They differ only by float32 rounding
(a sampled unit flips where a uniform falls within rounding of its probability);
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
from perturb_robot.learning.params import QParams, TransferParams
from perturb_robot.learning.prql import PRQLResult, prql
from perturb_robot.learning.q_learning import check_q

METHODS = ("batched", "reference")
#: Where a source RBM's samples come from (module docstring).
SOURCE_SAMPLES = ("random", "trajectories")
#: BLAS threads for RBDist: its products are small (a 50-row minibatch), so a second thread only
#: adds contention — measured 5–10× slower than one thread on the shared 2-core machine.
BLAS_THREADS = 1


def _sigmoid(x: np.ndarray) -> np.ndarray:
    return 0.5 * (1.0 + np.tanh(0.5 * x))  # overflow-free logistic


def _sigmoid_(x: np.ndarray) -> np.ndarray:
    """In-place :func:`_sigmoid` (keeps the dtype)."""
    x *= 0.5
    np.tanh(x, out=x)
    x += 1.0
    x *= 0.5
    return x


def check_method(method: str) -> str:
    if method not in METHODS:
        raise InvalidParameterError(
            f"unknown RBDist method {method!r}: expected one of {', '.join(METHODS)}"
        )
    return method


@dataclass(frozen=True)
class RBMParams:
    """Contrastive-divergence settings: CD-k steps, epochs, minibatch, learning rate, momentum,
    L2 weight decay, and the initial weight scale."""

    cd_steps: int = 1
    epochs: int = 10
    batch_size: int = 50
    learning_rate: float = 0.1
    momentum: float = 0.5
    weight_decay: float = 1e-4
    init_scale: float = 0.01

    def __post_init__(self) -> None:
        check_positive_int("cd_steps", self.cd_steps)
        check_positive_int("epochs", self.epochs)
        check_positive_int("batch_size", self.batch_size)
        if self.learning_rate <= 0:
            raise InvalidParameterError(f"learning_rate={self.learning_rate!r} must be > 0")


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
        data = np.asarray(data, dtype=np.float64)
        vel_w, vel_b, vel_c = np.zeros_like(self.W), np.zeros_like(self.b), np.zeros_like(self.c)
        n = data.shape[0]
        self.b = np.log(np.clip(data.mean(axis=0), 1e-3, 1 - 1e-3))
        self.b -= np.log1p(-np.clip(data.mean(axis=0), 1e-3, 1 - 1e-3))
        for _ in range(params.epochs):
            order = rng.permutation(n)
            for start in range(0, n, params.batch_size):
                v0 = data[order[start : start + params.batch_size]]
                ph0 = self.hidden_probs(v0)
                h = (rng.random(ph0.shape) < ph0).astype(np.float64)
                for _ in range(params.cd_steps):
                    pv = self.visible_probs(h)
                    v = (rng.random(pv.shape) < pv).astype(np.float64)
                    ph = self.hidden_probs(v)
                    h = (rng.random(ph.shape) < ph).astype(np.float64)
                m = v0.shape[0]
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
    p = np.clip(data.mean(axis=-2), 1e-3, 1 - 1e-3)
    return np.log(p) - np.log1p(-p)


class _Stream:
    """One RBM's generator, consumed exactly as the reference's loop consumes it. The reference
    draws a last hidden sample in each CD-k chain that no update reads; this skips it with PCG64's
    ``advance`` and keeps the buffered 32-bit half that the next permutation reads."""

    def __init__(self, rng: np.random.Generator):
        self.rng, self.bg = rng, rng.bit_generator
        self._buffer: tuple | None = None

    def permutation(self, n: int) -> np.ndarray:
        if self._buffer is not None:  # advance() dropped the buffered half: put it back
            st = dict(self.bg.state)
            st["has_uint32"], st["uinteger"] = self._buffer
            self.bg.state = st
        order = self.rng.permutation(n)
        now = self.bg.state
        self._buffer = (now["has_uint32"], now["uinteger"]) if "has_uint32" in now else None
        return order

    def skip(self, k: int) -> None:
        if self._buffer is not None and hasattr(self.bg, "advance"):
            self.bg.advance(k)
        else:
            self.bg.random_raw(k)

    def finish(self) -> None:
        self.permutation(0)  # restores the buffer; an empty permutation draws nothing


@njit
def _binary_product(V, W, c, out):
    """out[s] = V[s] @ W[s] + c[s] for a binary V (a minibatch of visible units): each row sums
    the rows of W its units select, so the one-hot data cost ~1/10 of a dense product."""
    S, m, nv = V.shape
    nh = W.shape[2]
    for s in range(S):
        for r in range(m):
            for k in range(nh):
                out[s, r, k] = c[s, 0, k]
            for j in range(nv):
                x = V[s, r, j]
                if x != 0.0:
                    for k in range(nh):
                        out[s, r, k] += x * W[s, j, k]
    return out


@njit
def _momentum_step(v0, ph0, v, ph, W, vW, mom, scale, decay):
    """vW ← mom·vW − decay·W + scale·(v0ᵀph0 − vᵀph), then W ← W + vW, reading only the
    active visible units of the binary v0 and v; one visible row of vW at a time, so the row
    stays in cache while its samples are added."""
    S, m, nv = v0.shape
    nh = W.shape[2]
    for s in range(S):
        for j in range(nv):
            for k in range(nh):
                vW[s, j, k] = mom * vW[s, j, k] - decay * W[s, j, k]
            for r in range(m):
                if v0[s, r, j] != 0.0:
                    g = scale * v0[s, r, j]
                    for k in range(nh):
                        vW[s, j, k] += g * ph0[s, r, k]
                if v[s, r, j] != 0.0:
                    g = scale * v[s, r, j]
                    for k in range(nh):
                        vW[s, j, k] -= g * ph[s, r, k]
            for k in range(nh):
                W[s, j, k] += vW[s, j, k]


def fit_batched(
    data: np.ndarray,
    n_hidden: int,
    params: RBMParams,
    rngs: list[np.random.Generator],
    dtype: type[np.floating] = np.float32,
) -> list[RBM]:
    """Train ``len(rngs)`` RBMs at once, RBM i on ``data[i]`` (shape sources × samples × visible)
    with generator ``rngs[i]``: the same initial weights, minibatch orders, CD-k chains and
    momentum updates as ``RBM(...).fit(data[i], params, rngs[i])``. The products with binary
    visible units (the data, the reconstructions) add up the rows they select; the one with the
    dense hidden sample is a BLAS product."""
    S, n, nv = data.shape
    nh, bs, k = n_hidden, params.batch_size, params.cd_steps
    lr, mom, wd = params.learning_rate, params.momentum, params.weight_decay
    W = np.stack([r.normal(0.0, params.init_scale, size=(nv, nh)) for r in rngs]).astype(dtype)
    b = _visible_bias(data).astype(dtype)[:, None, :]  # (S, 1, nv)
    c = np.zeros((S, 1, nh), dtype=dtype)
    vW, vb, vc = np.zeros_like(W), np.zeros_like(b), np.zeros_like(c)
    X = np.asarray(data, dtype=dtype)
    streams = [_Stream(r) for r in rngs]
    rows = np.arange(S)[:, None]
    n_draw = bs * nh + (k - 1) * bs * (nv + nh) + bs * nv  # all but the unread last sample
    U = np.empty((S, n_draw))
    f_mom, f_decay = dtype(mom), dtype(lr * wd)
    for _ in range(params.epochs):
        orders = np.stack([st.permutation(n) for st in streams])
        for start in range(0, n, bs):
            m = min(bs, n - start)
            draw = m * nh + (k - 1) * m * (nv + nh) + m * nv
            for i, st in enumerate(streams):
                st.rng.random(out=U[i, :draw])
                st.skip(m * nh)
            v0 = X[rows, orders[:, start : start + m]]  # (S, m, nv)
            ph0 = _sigmoid_(_binary_product(v0, W, c, np.empty((S, m, nh), dtype)))
            pos = 0
            h = (U[:, pos : pos + m * nh].reshape(S, m, nh) < ph0).astype(dtype)
            pos += m * nh
            Wt = W.transpose(0, 2, 1)  # a transposed view: BLAS reads it as is
            for step in range(k):
                pv = np.matmul(h, Wt)  # h is dense: BLAS
                pv += b
                pv = _sigmoid_(pv)
                v = (U[:, pos : pos + m * nv].reshape(S, m, nv) < pv).astype(dtype)
                pos += m * nv
                ph = _sigmoid_(_binary_product(v, W, c, np.empty((S, m, nh), dtype)))
                if step < k - 1:
                    h = (U[:, pos : pos + m * nh].reshape(S, m, nh) < ph).astype(dtype)
                    pos += m * nh
            vb *= mom
            vb += (lr / m) * (v0.sum(axis=1, keepdims=True) - v.sum(axis=1, keepdims=True))
            vc *= mom
            vc += (lr / m) * (ph0.sum(axis=1, keepdims=True) - ph.sum(axis=1, keepdims=True))
            _momentum_step(v0, ph0, v, ph, W, vW, f_mom, dtype(lr / m), f_decay)
            b += vb
            c += vc
    for st in streams:
        st.finish()
    return [RBM.from_arrays(W[i], b[i, 0], c[i, 0]) for i in range(S)]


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
    rngs = [np.random.default_rng(int(seeds[2 * i + 1])) for i in range(len(sources))]
    with threadpool_limits(BLAS_THREADS, user_api="blas"):
        if method == "batched":
            return fit_batched(np.stack(datas), n_hidden, rbm, rngs)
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
