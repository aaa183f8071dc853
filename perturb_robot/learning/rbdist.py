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
(default), in float32, one compiled call per RBM and epoch — the dense hidden-to-visible product
on one BLAS thread, the sigmoids as tanh(x/2) by a vectorised rational approximation, the
products with the binary visible units (the data, the reconstructions, the gradient's) as row
sums, an SFC64 generator's stream advanced inside the compiled loop; its samples (sources' and
target's) come as their active units straight from the ⟨s, a, s'⟩ codes
(:meth:`TeamMDP.transition_actives`), the dense rows never built. Both read each RBM's generator
the same way: a permutation per epoch, and per minibatch one block of 24-bit uniforms taken two
per 64-bit draw of the bit generator (:func:`uniforms`). They differ only by float32 rounding (a
sampled unit flips where a uniform falls within rounding of its probability);
tests/test_rbdist.py checks that both choose the same source and agree on reconstruction errors.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np
from threadpoolctl import threadpool_limits

from perturb_robot._jit import njit, njit_fma, njit_vector
from perturb_robot.domains.base import TeamMDP
from perturb_robot.errors import InvalidParameterError, check_positive_int
from perturb_robot.learning.evaluation import sample_transitions
from perturb_robot.learning.kernels import WORK_SIZE, env_reset, env_step, epsilon_greedy, q_update
from perturb_robot.learning.params import SOURCE_SAMPLES as SOURCE_SAMPLES
from perturb_robot.learning.params import QParams, RBMParams, TransferParams
from perturb_robot.learning.prql import PRQLResult, prql
from perturb_robot.learning.q_learning import check_library, check_q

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
        computed in the RBM's dtype and summed in float64 (:func:`reconstruction_errors`)."""
        return float(reconstruction_errors([self], data)[0])


def reconstruction_errors(rbms: list[RBM], data: np.ndarray) -> np.ndarray:
    """:meth:`RBM.reconstruction_error` of ``data`` under each RBM. Binary data's hidden inputs
    are sums of the rows of W its active units select, the active units found once for all
    RBMs; float32 RBMs (the batched training's) score in compiled passes with its tanh
    (:func:`_tanh1`), the others in numpy."""
    _check_width(rbms, np.shape(data)[-1])
    out = np.empty(len(rbms))
    cache: dict = {}  # per dtype: the data, and its active units if binary
    for i, rbm in enumerate(rbms):
        dt = rbm.W.dtype
        if dt not in cache:
            x = np.asarray(data, dtype=dt)
            n, lists = x.shape[0], None
            if np.all((x == 0) | (x == 1)):
                act = np.empty((n, x.shape[1] + 1), dtype=np.int32)
                cnt = np.empty(n, dtype=np.int64)
                _actives(x, act, cnt)
                lists = (act, cnt)
            cache[dt] = x, lists
        x, lists = cache[dt]
        if lists is not None and dt == np.float32:
            out[i] = _unit_error32(rbm, lists[0], lists[1])
            continue
        if lists is None:
            ph = rbm.hidden_probs(x)
        else:
            ph = np.empty((x.shape[0], rbm.W.shape[1]), dtype=dt)
            _half_sigmoid(_hidden_half(lists[0], lists[1], rbm.W, rbm.c, ph))
        recon = ph @ rbm.W.T
        recon += rbm.b
        recon *= 0.5
        _half_sigmoid(recon)
        recon -= x
        recon *= recon
        out[i] = np.mean(np.sum(recon, axis=1, dtype=np.float64))
    return out


def _one_encoding(tasks: str, widths: list[int]) -> int:
    """The one width of ``tasks``' ⟨s, a, s'⟩ codes (``widths``, one per task or each once)."""
    if len(set(widths)) > 1:
        raise InvalidParameterError(
            f"{tasks} code ⟨s, a, s'⟩ in {widths} units: expected one encoding (tasks of one "
            "domain, grid size and team)"
        )
    return widths[0]


def _check_width(rbms: list[RBM], nv: int) -> None:
    widths = sorted({rbm.W.shape[0] for rbm in rbms})
    if widths and widths != [nv]:
        raise InvalidParameterError(
            f"samples of {nv} units scored by RBMs of {', '.join(map(str, widths))} visible "
            "units: expected RBMs trained on the target's encoding"
        )


#: Bytes of hidden probabilities a float32 score holds at a time: the rows scored in blocks that
#: stay in a core's L2 (measured: 2 threads scoring 4 grid RBMs 35.6 → 32.8 ms; the same errors).
SCORE_BLOCK_BYTES = 1 << 20


def _unit_error32(
    rbm: RBM, act: np.ndarray, cnt: np.ndarray, block_bytes: int = SCORE_BLOCK_BYTES
) -> float:
    """A float32 RBM's mean reconstruction error of the binary rows whose active units are
    act[i, :cnt[i]] (the dense rows never built), in blocks of rows of as near one size as can
    be (never a last block of one row: BLAS takes another path, rounded otherwise, for one)."""
    n, (nv, nh) = act.shape[0], rbm.W.shape
    blocks = -(-n // max(1, min(n, block_bytes // (4 * nh))))
    rows = -(-n // blocks)
    ph, x = np.empty((rows, nh), np.float32), np.empty((rows, nv), np.float32)
    total = 0.0
    for s in range(0, n, rows):
        e = min(s + rows, n)
        h, v = ph[: e - s], x[: e - s]
        _hidden_probs32(act[s:e], cnt[s:e], rbm.W, rbm.c, h)
        np.matmul(h, rbm.W.T, out=v)
        total = _squared_error32(v, rbm.b, act[s:e], cnt[s:e], total)
    return total / n


def _half_sigmoid(t: np.ndarray) -> np.ndarray:
    """t ← σ(2t) = (1 + tanh t) / 2, in place."""
    np.tanh(t, out=t)
    t *= 0.5
    t += 0.5
    return t


def _visible_bias(data: np.ndarray) -> np.ndarray:
    """The reference's initial visible bias: the log-odds of each unit's mean (clipped)."""
    return _log_odds(data.mean(axis=-2, dtype=np.float64))


def _log_odds(mean: np.ndarray) -> np.ndarray:
    p = np.clip(mean, 1e-3, 1 - 1e-3)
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


@njit_vector
def _sum_rows(A, idx, n, out):
    """out += Σ_{t < n} A[idx[t]], four rows per pass over ``out``."""
    g = 0
    while g + 4 <= n:
        a, b, c, d = idx[g], idx[g + 1], idx[g + 2], idx[g + 3]
        for q in range(out.shape[0]):
            out[q] += (A[a, q] + A[b, q]) + (A[c, q] + A[d, q])
        g += 4
    while g < n:
        a = idx[g]
        for q in range(out.shape[0]):
            out[q] += A[a, q]
        g += 1


@njit
def _actives(V, act, cnt):
    """act[i, :cnt[i]]: the units on in the binary (0/1) row V[i], in order (``act`` has a
    spare last column: the lists are written without a branch to mispredict)."""
    N, nv = V.shape
    for i in range(N):
        n = 0
        for j in range(nv):
            act[i, n] = j
            n += V[i, j] != 0.0
        cnt[i] = n


@njit_vector
def _hidden_half(act, cnt, W, c, out):
    """out[i] = (c + v_i @ W) / 2 for the binary rows v_i whose active units are
    act[i, :cnt[i]]: the sum of the rows of W they select (one-hot data: ~1/8 of a dense
    product)."""
    for i in range(out.shape[0]):
        out[i] = c
        _sum_rows(W, act[i], cnt[i], out[i])
        out[i] *= 0.5
    return out


@njit
def _update(act0, cnt0, rows, r0, m, act, cnt, t0, t, dsum, W, vW, b, vb, c, vc, mom, scale,
            decay, pos, neg, n_pos, n_neg, acc):  # fmt: skip
    """Momentum CD step: vW ← mom·vW − decay·W + scale·(v₀ᵀp₀ − vᵀp), vb, vc alike (no decay);
    then W, b, c += their velocities. v₀ (the data rows rows[r0 : r0 + m]) and v (the
    minibatch's own rows) come as active-unit lists; p₀, p as t = tanh(x / 2) (``t0``, ``t``,
    each with a last row of zeros), so p = (1 + t) / 2 and a unit's gradient row is
    (n₊ − n₋ + Σ₊ t₀ − Σ₋ t) / 2 over the rows where it is on in v₀ (n₊ of them) and in v (n₋);
    ``dsum`` = Σ_r (t₀ − t) gives vc's. A unit's rows are summed four of v₀ and four of v at a
    time, short groups filled with the zero row, the last group fused with the momentum step:
    one pass over W's row for most units. ``pos``, ``neg``, ``n_pos``, ``n_neg``, ``acc``: work
    space."""
    nv, nh = W.shape
    z = t0.shape[0] - 1
    hs = W.dtype.type(0.5) * scale
    for q in range(nh):
        vc[q] = mom * vc[q] + hs * dsum[q]
    n_pos[:] = 0
    n_neg[:] = 0
    for r in range(m):  # per unit, the rows where it is on
        i = rows[r0 + r]
        for k in range(cnt0[i]):
            j = act0[i, k]
            pos[j, n_pos[j]] = r
            n_pos[j] += 1
        for k in range(cnt[r]):
            j = act[r, k]
            neg[j, n_neg[j]] = r
            n_neg[j] += 1
    for j in range(nv):
        a, e = n_pos[j], n_neg[j]
        for k in range(4):
            pos[j, a + k] = z
            neg[j, e + k] = z
        groups = max((a + 3) // 4, (e + 3) // 4, 1)
        dn = W.dtype.type(a - e)
        for g in range(groups):
            g4 = 4 * g
            i0, i1, i2, i3 = (
                (z, z, z, z)
                if g4 >= a
                else (pos[j, g4], pos[j, g4 + 1], pos[j, g4 + 2], pos[j, g4 + 3])
            )
            k0, k1, k2, k3 = (
                (z, z, z, z)
                if g4 >= e
                else (neg[j, g4], neg[j, g4 + 1], neg[j, g4 + 2], neg[j, g4 + 3])
            )
            first, last = g == 0, g == groups - 1
            for q in range(nh):
                d = (t0[i0, q] + t0[i1, q]) + (t0[i2, q] + t0[i3, q])
                d -= (t[k0, q] + t[k1, q]) + (t[k2, q] + t[k3, q])
                if not first:
                    d = acc[q] + d
                if last:
                    v = mom * vW[j, q] - decay * W[j, q] + hs * (d + dn)
                    vW[j, q] = v
                    W[j, q] += v
                else:
                    acc[q] = d
        vb[j] = mom * vb[j] + scale * (a - e)
        b[j] += vb[j]
    for q in range(nh):
        c[q] += vc[q]


#: tanh(x) ≈ x·P(x²)/Q(x²) on |x| ≤ TANH_CLAMP (beyond it tanh is 1 in float32): a rational
#: approximation (the one Eigen uses for float32): within 2.6e-8 of tanh in exact arithmetic,
#: 3.3e-7 in float32 (a few float32 steps near ±1), and, unlike tanhf, vectorised.
TANH_P = (4.89352455891786e-03, 6.37261928875436e-04, 1.48572235717979e-05, 5.12229709037114e-08,
          -8.60467152213735e-11, 2.00018790482477e-13, -2.76076847742355e-16)  # fmt: skip
TANH_Q = (4.89352518554385e-03, 2.26843463243900e-03, 1.18534705686654e-04, 1.19825839466702e-06)
TANH_CLAMP = 7.90531110763549805


@njit_fma
def _tanh1(x):
    """tanh of a float32 by the rational approximation :data:`TANH_P` / :data:`TANH_Q`."""
    f = np.float32
    hi = f(TANH_CLAMP)
    x = min(max(x, -hi), hi)
    x2 = x * x
    p = x2 * (x2 * (x2 * f(TANH_P[6]) + f(TANH_P[5])) + f(TANH_P[4])) + f(TANH_P[3])
    p = x2 * (x2 * (x2 * p + f(TANH_P[2])) + f(TANH_P[1])) + f(TANH_P[0])
    q = x2 * (x2 * (x2 * f(TANH_Q[3]) + f(TANH_Q[2])) + f(TANH_Q[1])) + f(TANH_Q[0])
    return x * p / q


@njit_vector
def _hidden_row(act, n, W, c, out):
    """out = tanh((c + v @ W) / 2) for the binary v whose active units are act[:n] (the sum of
    the rows of W they select, as :func:`_sum_rows` adds them: four at a time, then one at a
    time), in float32. Up to 15 units in one pass over ``out``: the sums a shorter list lacks
    are made from any row and not added, the same arithmetic as pass after pass (measured: one
    RBM of the grid's 500-unit training 366 → 323 ms)."""
    half = np.float32(0.5)
    if n > 15:
        for q in range(W.shape[1]):
            out[q] = c[q]
        _sum_rows(W, act, n, out)
        for q in range(W.shape[1]):
            out[q] = _tanh1(out[q] * half)
        return
    G, S = n // 4, n % 4
    z = act[0] if n > 0 else 0  # any row of W: read, not added
    a0, a1, a2, a3 = (act[0], act[1], act[2], act[3]) if G >= 1 else (z, z, z, z)
    a4, a5, a6, a7 = (act[4], act[5], act[6], act[7]) if G >= 2 else (z, z, z, z)
    a8, a9, a10, a11 = (act[8], act[9], act[10], act[11]) if G >= 3 else (z, z, z, z)
    s0 = act[4 * G] if S >= 1 else z
    s1 = act[4 * G + 1] if S >= 2 else z
    s2 = act[4 * G + 2] if S >= 3 else z
    g1, g2, g3, u1, u2, u3 = G >= 1, G >= 2, G >= 3, S >= 1, S >= 2, S >= 3
    for q in range(W.shape[1]):
        x = c[q]
        y = (W[a0, q] + W[a1, q]) + (W[a2, q] + W[a3, q])
        x = x + y if g1 else x
        y = (W[a4, q] + W[a5, q]) + (W[a6, q] + W[a7, q])
        x = x + y if g2 else x
        y = (W[a8, q] + W[a9, q]) + (W[a10, q] + W[a11, q])
        x = x + y if g3 else x
        x = x + W[s0, q] if u1 else x
        x = x + W[s1, q] if u2 else x
        x = x + W[s2, q] if u3 else x
        out[q] = _tanh1(x * half)


@njit_vector
def _sample_row(t, raw, base, value, out):
    """out = value where u < p else 0, for p = (1 + t) / 2 given as t and the 24-bit uniforms
    u of raw[base:]: u < p ⇔ 2u − 1 < t (exact in float32). Unsigned indices: numba then adds
    no negative-index check, and the loop vectorises (measured 9.3 → 4.5 µs for a minibatch of
    50 rows of 500)."""
    b0 = np.uint64(base)
    for q in range(np.uint64(t.shape[0])):
        u = np.float32(raw[b0 + q] >> np.uint32(8))
        out[q] = value if u * np.float32(2.0**-23) - np.float32(1.0) < t[q] else np.float32(0.0)


@njit_vector
def _visible_rows(X, m, b, raw, base, act, cnt, on):
    """The visible samples of one chain step from X[:m] = (h / 2) @ Wᵀ: t = tanh(x + b / 2)
    (in place), a unit on where 2u − 1 < t for the uniforms u of raw[base:] (row after row);
    each row's active units into ``act``, their counts into ``cnt``. The minibatch's rows are
    one contiguous block, taken as one flat loop with unsigned indices (numba then adds no
    negative-index check, and the loops vectorise without a remainder per row); ``on``: work
    space."""
    nv = X.shape[1]
    half = np.float32(0.5)
    for r in range(m):
        row = X[r]
        for j in range(nv):
            row[j] += half * b[j]
    x, n_all, u0 = X.ravel(), np.uint64(m * nv), np.uint64(base)
    for i in range(n_all):
        x[i] = _tanh1(x[i])
    for i in range(n_all):
        u = np.float32(raw[u0 + i] >> np.uint32(8))
        on[i] = u * np.float32(2.0**-23) - np.float32(1.0) < x[i]
    for r in range(m):
        a, r0, n = act[r], np.uint64(r * nv), 0
        for j in range(nv):
            a[n] = j
            n += on[r0 + np.uint64(j)]
        cnt[r] = n


@njit_vector
def _hidden_probs32(act, cnt, W, c, out):
    """out[i] = p(h | v_i) for the binary rows v_i given as active-unit lists, in float32."""
    half = np.float32(0.5)
    for i in range(out.shape[0]):
        _hidden_row(act[i], cnt[i], W, c, out[i])
        for q in range(out.shape[1]):
            out[i, q] = half + half * out[i, q]
    return out


@njit_vector
def _squared_error32(x, b, act, cnt, total):
    """``total`` + Σ_i Σ_j (σ(x_ij + b_j) − v_ij)² for the binary rows v_i given as active-unit
    lists, the squares summed in float64, row by row (``x`` overwritten)."""
    half = np.float32(0.5)
    one = np.float32(1.0)
    for i in range(x.shape[0]):
        for j in range(x.shape[1]):
            x[i, j] = half + half * _tanh1(half * (x[i, j] + b[j]))
        for t in range(cnt[i]):
            x[i, act[i, t]] -= one
        for j in range(x.shape[1]):
            x[i, j] *= x[i, j]
        row = 0.0
        for j in range(x.shape[1]):
            row += np.float64(x[i, j])
        total += row
    return total


@njit
def _sfc64_fill(st, out, n):
    """out[:n] ← the next ⌈n/2⌉ 64-bit outputs of the SFC64 state ``st`` (numpy's algorithm,
    advancing ``st``), as 32-bit words low half first — what ``random_raw`` gives, viewed as
    uint32 (``out``: an even count of contiguous words, each output stored whole through a
    64-bit view, as ``random_raw``'s own array is viewed)."""
    a, b, c, d = st[0], st[1], st[2], st[3]
    out64 = out.view(np.uint64)
    for w in range((n + 1) // 2):
        tmp = a + b + d
        d += np.uint64(1)
        a = b ^ (b >> np.uint64(11))
        b = c + (c << np.uint64(3))
        c = ((c << np.uint64(24)) | (c >> np.uint64(40))) + tmp
        out64[w] = tmp
    st[0], st[1], st[2], st[3] = a, b, c, d


#: Up to this many hidden units the hidden-to-visible product is a compiled loop, not BLAS: a
#: product that small is mostly call overhead, and OpenBLAS serialises small calls from threads
#: (measured: 1 hidden unit, 2 RBMs on 2 threads no faster than on 1; with the loop 1.4–1.6×).
FEW_HIDDEN = 4


@njit
def _few_hidden_product(H, W, m, PV):
    """PV[:m] = H[:m] @ Wᵀ for a few hidden units, each row the sum of W's columns its hidden
    units select, times their value."""
    nv, nh = W.shape
    for r in range(m):
        for j in range(nv):
            PV[r, j] = 0.0
        for q in range(nh):
            h = H[r, q]
            if h != 0.0:
                for j in range(nv):
                    PV[r, j] += h * W[j, q]


@njit
def _fit_epoch(order, st, pre, act0, cnt0, W, b, c, vW, vb, vc, k, bs, mom, lr, decay, work):
    """One epoch of CD-k for one RBM (rows ``order``): per minibatch its uniforms (from the
    SFC64 state ``st``, or else the words ``pre`` drawn for the epoch), h₀, the chain, the
    momentum update. Hidden units as t = tanh(x / 2) and h / 2, so that (h / 2) @ Wᵀ is x / 2
    of the visible units (:func:`_sample_row`); that product on BLAS."""
    raw, T0, T, H, PV, act, cnt, pos, neg, n_pos, n_neg, dsum, acc, on = work
    n = order.shape[0]
    nv, nh = W.shape
    half = np.float32(0.5)
    off = 0
    for start in range(0, n, bs):
        m = min(bs, n - start)
        draws = m * nh + k * m * nv + (k - 1) * m * nh  # minibatch_draws
        if pre.shape[0] > 0:
            raw[:draws] = pre[off : off + draws]
        else:
            _sfc64_fill(st, raw, draws)
        off += 2 * ((draws + 1) // 2)
        dsum[:] = 0.0  # Σ_r (t₀ − t), the hidden bias's gradient, while the rows are hot
        for r in range(m):
            i = order[start + r]
            _hidden_row(act0[i], cnt0[i], W, c, T0[r])
            _sample_row(T0[r], raw, r * nh, half, H[r])
            for q in range(nh):
                dsum[q] += T0[r, q]
        p = m * nh
        for step in range(k):
            if nh <= FEW_HIDDEN:
                _few_hidden_product(H, W, m, PV)
            else:
                np.dot(H[:m], W.T, PV[:m])
            _visible_rows(PV, m, b, raw, p, act, cnt, on)  # v, as active units
            p += m * nv
            for r in range(m):
                _hidden_row(act[r], cnt[r], W, c, T[r])
                if step < k - 1:
                    _sample_row(T[r], raw, p + r * nh, half, H[r])
                else:
                    for q in range(nh):
                        dsum[q] -= T[r, q]
            if step < k - 1:
                p += m * nh
        _update(act0, cnt0, order, start, m, act, cnt, T0, T, dsum, W, vW, b, vb, c, vc, mom,
                np.float32(lr / m), decay, pos, neg, n_pos, n_neg, acc)  # fmt: skip


def fit_batched(
    data: np.ndarray,
    n_hidden: int,
    params: RBMParams,
    rngs: list[np.random.Generator],
    *,
    threads: int = 1,
) -> list[RBM]:
    """Train ``len(rngs)`` RBMs at once, RBM i on ``data[i]`` (shape sources × samples × visible)
    with generator ``rngs[i]``: the same initial weights, minibatch orders, uniforms, CD-k chains
    and momentum updates as ``RBM(...).fit(data[i], params, rngs[i])``, in float32, one compiled
    call per epoch (:func:`_fit_epoch`). Sigmoids as tanh(x/2) (:func:`_tanh1`); the binary
    visible vectors (the data, the reconstructions) are kept as lists of their active units, and
    their products add up the rows those select; the product with the dense hidden sample is
    BLAS. SFC64 generators are advanced inside the compiled loop; others give each epoch's
    words up front (the same stream). ``threads`` > 1 trains that many RBMs at a time (each
    reads only its own generator: the same RBMs for any count)."""
    S, n, nv = data.shape
    X = np.ascontiguousarray(data, dtype=np.float32)
    if not np.all((X == 0) | (X == 1)):
        raise InvalidParameterError("RBDist samples must be binary (0/1) codes")
    kmax = int((X != 0).sum(axis=2).max(initial=0))
    act0 = np.empty((S, n, kmax + 1), dtype=np.int32)  # the data rows' active units
    cnt0 = np.empty((S, n), dtype=np.int64)
    for i in range(S):
        _actives(X[i], act0[i], cnt0[i])
    means = data.mean(axis=-2, dtype=np.float64)
    return _fit_units(
        lambda i: (act0[i], cnt0[i], means[i]), S, nv, n_hidden, params, rngs, threads=threads
    )


def _unit_lists(units: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Samples × units on (as from :meth:`TeamMDP.transition_actives`) in :func:`_actives`'
    layout: a spare last column, and the counts."""
    n, d = units.shape
    act = np.empty((n, d + 1), dtype=np.int32)
    act[:, :d] = units
    return act, np.full(n, d, dtype=np.int64)


#: One RBM's samples as :func:`_fit_units` reads them: their active units in :func:`_actives`'
#: layout (act0[r, :cnt0[r]]: the units on in sample r), the counts, each unit's mean over them.
UnitData = tuple[np.ndarray, np.ndarray, np.ndarray]


def _unit_data(units: np.ndarray, nv: int) -> UnitData:
    """:data:`UnitData` of samples × units on (as from :meth:`TeamMDP.transition_actives`)."""
    return *_unit_lists(units), np.bincount(units.ravel(), minlength=nv) / len(units)


def _fit_units(
    data: Callable[[int], UnitData],
    S: int,
    nv: int,
    n_hidden: int,
    params: RBMParams,
    rngs: list[np.random.Generator],
    *,
    threads: int = 1,
    on_trained: Callable[[int, RBM], None] | None = None,
) -> list[RBM]:
    """:func:`fit_batched` on ``S`` RBMs of ``nv`` visible units, RBM i on the samples
    ``data(i)`` (:data:`UnitData`). Its data are prepared and its initial weights drawn in the
    thread that trains it, so RBMs trained at a time are also prepared at a time;
    ``on_trained(i, rbm)`` as each is done, in that thread."""
    threads = min(check_positive_int("threads", threads), S)
    nh, k = n_hidden, params.cd_steps
    f32 = np.float32
    mom, decay = f32(params.momentum), f32(params.learning_rate * params.weight_decay)
    out: list[RBM | None] = [None] * S

    def train(i: int) -> None:
        """RBM i's epochs (its generator read only here: the same whichever thread runs it)."""
        r = rngs[i]
        act0, cnt0, means = data(i)
        n = cnt0.shape[0]
        bs = max(1, min(params.batch_size, n))  # the same minibatches; space for no more rows
        W = r.normal(0.0, params.init_scale, size=(nv, nh)).astype(f32)
        b, c = _log_odds(means).astype(f32), np.zeros(nh, dtype=f32)
        vW, vb, vc = np.zeros_like(W), np.zeros_like(b), np.zeros_like(c)
        words = sum((minibatch_draws(min(bs, n - s), nv, nh, k) + 1) // 2 for s in range(0, n, bs))
        work = (
            np.empty(2 * ((minibatch_draws(bs, nv, nh, k) + 1) // 2), np.uint32),  # words in pairs
            *(np.zeros((bs + 1, nh), f32) for _ in range(2)),  # t₀, t: a last row of zeros
            np.empty((bs, nh), f32), np.empty((bs, nv), f32),
            np.empty((bs, nv + 1), dtype=np.int32), np.empty(bs, dtype=np.int64),
            *(np.empty((nv, bs + 4), dtype=np.int64) for _ in range(2)),
            *(np.empty(nv, dtype=np.int64) for _ in range(2)),
            np.empty(nh, f32), np.empty(nh, f32), np.empty(bs * nv, dtype=np.uint8),
        )  # fmt: skip
        sfc = isinstance(r.bit_generator, np.random.SFC64)
        state, pre = np.empty(4, dtype=np.uint64), np.empty(0, dtype=np.uint32)
        for _ in range(params.epochs):
            order = r.permutation(n)
            if sfc:
                full = r.bit_generator.state
                state[:] = full["state"]["state"]
            else:
                pre = r.bit_generator.random_raw(words).view(np.uint32)
            _fit_epoch(order, state, pre, act0, cnt0, W, b, c, vW, vb, vc, k, bs, mom,
                       params.learning_rate, decay, work)  # fmt: skip
            if sfc:
                full["state"]["state"] = state.copy()
                r.bit_generator.state = full
        out[i] = rbm = RBM.from_arrays(W, b, c)
        if on_trained is not None:
            on_trained(i, rbm)

    if threads == 1:
        for i in range(S):
            train(i)
    else:
        with ThreadPoolExecutor(threads) as pool:  # the kernels release the GIL
            list(pool.map(train, range(S)))
    return [rbm for rbm in out if rbm is not None]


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
    return mdp.transition_features(*_trajectory_samples(mdp, Q, n, params, seed))


def _trajectory_samples(
    mdp: TeamMDP, Q: np.ndarray, n: int, params: QParams, seed: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    n = check_positive_int("n", n)
    Q = check_q(mdp, Q).copy()
    s, a, s2 = (np.zeros(n, dtype=np.int64) for _ in range(3))
    kind, (p, cells) = mdp.kernel_kind, mdp.kernel_params()
    _trajectory_kernel(
        kind, p, cells, Q, mdp.start_states("random"), params.horizon, params.alpha,
        params.gamma, params.epsilon, seed, s, a, s2,
    )  # fmt: skip
    return s, a, s2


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
    threads: int = 1,
    on_trained: Callable[[int, RBM], None] | None = None,
) -> list[RBM]:
    """One RBM per source task, each on ``n_samples`` samples of that source (``method``: see
    the module docstring; both consume the same seeds the same way; ``threads``: RBMs trained
    at a time by ``"batched"``, the same RBMs for any count; ``on_trained(i, rbm)`` as each is
    done, in the thread that trained it).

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
        for i, mdp in enumerate(sources):  # refused before any RBM trains, not in its thread
            check_q(mdp, library[i], f"library[{i}]")

        def draw(i: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
            return _trajectory_samples(sources[i], library[i], n_samples, qp, int(seeds[2 * i]))
    else:

        def draw(i: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
            return sample_transitions(
                sources[i], n_samples, start="random", horizon=horizon, seed=int(seeds[2 * i])
            )

    # SFC64: numpy's fastest bit generator (measured ~8 % off the grid's 500-unit training)
    rngs = [np.random.Generator(np.random.SFC64(int(x))) for x in seeds[1::2]]
    with threadpool_limits(BLAS_THREADS, user_api="blas"):
        if method == "batched":  # the samples as their active units, never as dense rows
            nv = _one_encoding("RBDist's source tasks", [m.n_transition_features for m in sources])
            return _fit_units(
                lambda i: _unit_data(sources[i].transition_actives(*draw(i)), nv),
                len(sources), nv, n_hidden, rbm, rngs, threads=threads, on_trained=on_trained,
            )  # fmt: skip
        out = []
        for i, (mdp, r) in enumerate(zip(sources, rngs, strict=True)):
            data = mdp.transition_features(*draw(i))
            out.append(
                RBM(mdp.n_transition_features, n_hidden, r, rbm.init_scale).fit(data, rbm, r)
            )
            if on_trained is not None:
                on_trained(i, out[-1])
        return out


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


class _EarlyPRQL:
    """PRQL started on a core the RBMs no longer need: once all but one source RBM are scored,
    PRQL seeded with the best of them runs in a thread of its own while the last one trains. It
    is kept when the last one does not win — the same call as after it, so the same result — and
    otherwise run again with the winner."""

    def __init__(self, errors: np.ndarray, seeded: Callable[[int], PRQLResult]) -> None:
        self._errors, self._seeded = errors, seeded
        self._lock, self._scored, self._guess = threading.Lock(), list[int](), -1
        self._thread: threading.Thread | None = None  # the early run, once started
        self._out: PRQLResult | BaseException | None = None

    def scored(self, i: int) -> None:
        """RBM i's error is in: on the last but one, start PRQL with the lowest error so far."""
        with self._lock:
            self._scored.append(i)
            if len(self._scored) != len(self._errors) - 1:
                return
            self._guess = min(self._scored, key=lambda j: (self._errors[j], j))  # np.argmin's
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        try:
            self._out = self._seeded(self._guess)
        except BaseException as exc:  # re-raised by result() if this run is the one kept
            self._out = exc

    def result(self, chosen: int) -> PRQLResult:
        """PRQL seeded with source ``chosen``: the early run if it guessed right."""
        if self._thread is None:
            return self._seeded(chosen)
        if self._guess != chosen:
            out = self._seeded(chosen)
            self._thread.join()
            return out
        self._thread.join()
        if isinstance(self._out, BaseException):
            raise self._out
        assert self._out is not None  # the thread ran to its end
        return self._out


def _unit_scorer(target: TeamMDP, sample: tuple) -> Callable[[RBM], float]:
    """A float32 RBM's mean reconstruction error of the target's samples ``sample`` (⟨s, a,
    s'⟩ arrays), from their active units."""
    act, cnt = _unit_lists(target.transition_actives(*sample))
    return lambda rbm: _unit_error32(rbm, act, cnt)


def rbdist_errors(
    target: TeamMDP,
    rbms: list[RBM],
    n_samples: int,
    *,
    start: str = "task",
    horizon: int = 30,
    seed: int = 0,
    threads: int = 1,
) -> np.ndarray:
    """Mean reconstruction error of the target's first ``n_samples`` samples per source RBM
    (float32 RBMs score the samples' active units, never building the dense rows, ``threads``
    RBMs at a time: the same errors for any count)."""
    threads = min(check_positive_int("threads", threads), max(len(rbms), 1))
    _check_width(rbms, target.n_transition_features)
    sample = sample_transitions(target, n_samples, start=start, horizon=horizon, seed=seed)
    with threadpool_limits(BLAS_THREADS, user_api="blas"):
        if not all(r.W.dtype == np.float32 for r in rbms):
            return reconstruction_errors(rbms, target.transition_features(*sample))
        score = _unit_scorer(target, sample)

        if threads == 1:
            return np.array([score(r) for r in rbms])
        with ThreadPoolExecutor(threads) as pool:  # the kernels and BLAS release the GIL
            return np.array(list(pool.map(score, rbms)))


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
    threads: int = 1,
    policies: np.ndarray | None = None,
) -> RBDistResult:
    """The whole PRQL-RBDist pipeline: RBMs on the sources (unless ``rbms`` are given, trained
    with ``n_hidden`` units by ``method`` on ``source_samples``: random-action samples, or the
    sources' own learning trajectories continuing from ``library``), the target's samples
    scored, PRQL seeded with the winner (``threads``: RBMs trained and scored at a time;
    ``policies``: see :func:`prql`)."""
    check_source_samples(source_samples)
    if rbms is None:  # RBMs of the sources' samples score the target's: one encoding
        widths = {mdp.n_transition_features for mdp in [target, *sources]}
        _one_encoding("the target and source tasks", sorted(widths))
    library = check_library(target, library)
    if len(sources) != len(library):
        raise InvalidParameterError(
            f"{len(sources)} source tasks but {len(library)} library Q's: one Q per source"
        )
    s_rbm, s_target, s_prql = (int(x) for x in np.random.SeedSequence(seed).generate_state(3))

    def seeded(chosen: int) -> PRQLResult:
        return prql(
            target, library, episodes, prior=library[chosen], start=start, params=params,
            transfer=transfer, seed=s_prql, policies=policies,
        )  # fmt: skip

    early = None
    if rbms is None and check_method(method) == "batched":
        # each RBM scored as soon as it is trained, in its thread (no core waits for the last)
        sample = sample_transitions(
            target, n_samples, start=start, horizon=params.horizon, seed=s_target
        )
        score, errors = _unit_scorer(target, sample), np.empty(len(sources))
        if threads > 1 and len(sources) > 1:
            early = _EarlyPRQL(errors, seeded)

        def scored(i: int, trained: RBM) -> None:
            errors[i] = score(trained)
            if early is not None:
                early.scored(i)

        train_source_rbms(
            sources, n_samples, n_hidden, rbm=rbm, horizon=params.horizon, seed=s_rbm,
            method=method, source_samples=source_samples, library=library, params=params,
            threads=threads, on_trained=scored,
        )  # fmt: skip
    else:
        if rbms is None:
            rbms = train_source_rbms(
                sources, n_samples, n_hidden, rbm=rbm, horizon=params.horizon, seed=s_rbm,
                method=method, source_samples=source_samples, library=library, params=params,
                threads=threads,
            )  # fmt: skip
        errors = rbdist_errors(
            target, rbms, n_samples, start=start, horizon=params.horizon, seed=s_target,
            threads=threads,
        )  # fmt: skip
    chosen = int(np.argmin(errors))
    result = seeded(chosen) if early is None else early.result(chosen)
    return RBDistResult(errors, chosen, result)
