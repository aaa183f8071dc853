"""PRQL-RBDist: PRQL seeded with the source task that RBDist finds most similar (Ammar et al. 2014;
paper §5).

RBDist measures how alike two MDPs are by training a Bernoulli–Bernoulli restricted Boltzmann
machine on ⟨s, a, s'⟩ samples of the source task and scoring the target task's samples by their
mean reconstruction error: the lower the error, the better the source's dynamics explain the
target's. PRQL-RBDist trains one RBM per source task on N samples, scores the target's first N
samples, and seeds PRQL with the Q of the lowest-error source.

Samples are binary codes (one-hot state digits, per-agent actions, next-state digits: see each
domain's ``transition_features``), drawn under uniformly random joint actions.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from perturb_robot.domains.base import TeamMDP
from perturb_robot.errors import InvalidParameterError, check_positive_int
from perturb_robot.learning.evaluation import sample_transitions
from perturb_robot.learning.params import QParams, TransferParams
from perturb_robot.learning.prql import PRQLResult, prql


def _sigmoid(x: np.ndarray) -> np.ndarray:
    return 0.5 * (1.0 + np.tanh(0.5 * x))  # overflow-free logistic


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
        """Mean squared error between v and its mean-field reconstruction p(v | p(h | v))."""
        data = np.asarray(data, dtype=np.float64)
        recon = self.visible_probs(self.hidden_probs(data))
        return float(np.mean(np.sum((data - recon) ** 2, axis=1)))


def transition_data(mdp: TeamMDP, n: int, *, start: str, horizon: int, seed: int) -> np.ndarray:
    """``n`` binary-coded ⟨s, a, s'⟩ samples of ``mdp``."""
    s, a, s2 = sample_transitions(mdp, n, start=start, horizon=horizon, seed=seed)
    return mdp.transition_features(s, a, s2)


def train_source_rbms(
    sources: list[TeamMDP],
    n_samples: int,
    n_hidden: int,
    *,
    rbm: RBMParams = RBMParams(),
    horizon: int = 30,
    seed: int = 0,
) -> list[RBM]:
    """One RBM per source task, each on ``n_samples`` samples from its random start states."""
    n_hidden = check_positive_int("n_hidden", n_hidden)
    seeds = np.random.SeedSequence(seed).generate_state(2 * len(sources))
    out = []
    for i, mdp in enumerate(sources):
        data = transition_data(
            mdp, n_samples, start="random", horizon=horizon, seed=int(seeds[2 * i])
        )
        rng = np.random.default_rng(int(seeds[2 * i + 1]))
        out.append(RBM(data.shape[1], n_hidden, rng, rbm.init_scale).fit(data, rbm, rng))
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
) -> RBDistResult:
    """The whole PRQL-RBDist pipeline: RBMs on the sources (unless ``rbms`` are given, trained
    with ``n_hidden`` units), the target's samples scored, PRQL seeded with the winner."""
    if len(sources) != len(library):
        raise InvalidParameterError(
            f"{len(sources)} source tasks but {len(library)} library Q's: one Q per source"
        )
    s_rbm, s_target, s_prql = (int(x) for x in np.random.SeedSequence(seed).generate_state(3))
    if rbms is None:
        rbms = train_source_rbms(
            sources, n_samples, n_hidden, rbm=rbm, horizon=params.horizon, seed=s_rbm
        )
    errors = rbdist_errors(
        target, rbms, n_samples, start=start, horizon=params.horizon, seed=s_target
    )
    chosen = int(np.argmin(errors))
    result = prql(
        target, library, episodes, prior=library[chosen], start=start, params=params,
        transfer=transfer, seed=s_prql,
    )  # fmt: skip
    return RBDistResult(errors, chosen, result)
