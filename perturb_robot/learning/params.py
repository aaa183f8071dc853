"""Learning parameters, with the paper's defaults (§5.1, §5.2) and validation. A light module
(no numpy): the command line's options are generated from these dataclasses."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

from perturb_robot.errors import InvalidParameterError, check_positive_int, check_range
from perturb_robot.options import option


@dataclass(frozen=True)
class QParams:
    """ε-greedy Q-learning parameters shared by every learner.

    alpha: learning rate α (0.05). gamma: discount γ (1: a finite-horizon task).
    epsilon: exploration ε (0.1). horizon: H, the most steps per episode (30).
    """

    alpha: float = option(0.05, help="Q-learning rate α, in [0, 1] (0: Q stays as it starts)")
    gamma: float = option(1.0, help="discount γ, in [0, 1]")
    epsilon: float = option(0.1, help="exploration ε of ε-greedy, in [0, 1]")
    horizon: int = option(30, help="H, the most steps per episode")

    def __post_init__(self) -> None:
        check_range("alpha", self.alpha, 0.0, 1.0)
        check_range("gamma", self.gamma, 0.0, 1.0)
        check_range("epsilon", self.epsilon, 0.0, 1.0)
        check_positive_int("horizon", self.horizon)

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class TransferParams:
    """Parameters of the softmax over the library shared by AdaPT and PRQL (Fig. 3).

    tau: initial temperature τ (0: uniform at first). delta_tau: Δτ added after each episode
    (0.01). psi, upsilon: PRQL's π-reuse ψ (1) and its per-step decay υ (0.95), Fig. 4.
    """

    tau: float = option(0.0, help="initial softmax temperature τ over the library, >= 0")
    delta_tau: float = option(0.01, help="Δτ added after each episode, >= 0")
    psi: float = option(1.0, help="PRQL's π-reuse probability ψ, in [0, 1]")
    upsilon: float = option(0.95, help="PRQL's per-step decay υ of ψ, in [0, 1]")

    def __post_init__(self) -> None:
        if not (self.tau >= 0 and self.delta_tau >= 0) or not math.isfinite(
            self.tau + self.delta_tau
        ):
            raise InvalidParameterError(
                f"tau={self.tau!r}, delta_tau={self.delta_tau!r}: both must be finite and >= 0"
            )
        check_range("psi", self.psi, 0.0, 1.0)
        check_range("upsilon", self.upsilon, 0.0, 1.0)

    def to_dict(self) -> dict:
        return asdict(self)


#: Paper's episode counts: source training K and test-phase K per domain.
TRAIN_EPISODES = {"fire": 400_000, "grid": 1_000_000}
TEST_EPISODES = {"fire": 2_000, "grid": 5_000}
#: PRQL-RBDist: ⟨s, a, s'⟩ samples per task, and the hidden-unit counts compared.
RBDIST_SAMPLES = {"fire": 5_000, "grid": 10_000}
RBDIST_HIDDEN = (1, 5, 100, 500)
#: Where a source RBM's samples come from: random starts under random joint actions, or the
#: source's own ε-greedy learning trajectories (learning/rbdist.py).
SOURCE_SAMPLES = ("random", "trajectories")


@dataclass(frozen=True)
class RBMParams:
    """Contrastive-divergence settings of PRQL-RBDist's RBMs: CD-k steps, epochs, minibatch,
    learning rate, momentum, L2 weight decay, and the initial weight scale."""

    cd_steps: int = option(1, help="k of CD-k: Gibbs steps per update")
    epochs: int = option(10, help="passes over the samples")
    batch_size: int = option(50, help="samples per minibatch")
    learning_rate: float = option(0.1, help="learning rate, > 0")
    momentum: float = option(0.5, help="momentum, in [0, 0.99]")
    weight_decay: float = option(1e-4, help="L2 weight decay, >= 0")
    init_scale: float = option(0.01, help="standard deviation of the initial weights, > 0")

    def __post_init__(self) -> None:
        check_positive_int("cd_steps", self.cd_steps)
        check_positive_int("epochs", self.epochs)
        check_positive_int("batch_size", self.batch_size)
        if self.learning_rate <= 0:
            raise InvalidParameterError(f"learning_rate={self.learning_rate!r} must be > 0")
        check_range("momentum", self.momentum, 0.0, 0.99)
        if not (math.isfinite(self.weight_decay) and self.weight_decay >= 0):
            raise InvalidParameterError(f"weight_decay={self.weight_decay!r}: expected >= 0")
        if not (math.isfinite(self.init_scale) and self.init_scale > 0):
            raise InvalidParameterError(f"init_scale={self.init_scale!r}: expected > 0")

    def to_dict(self) -> dict:
        return asdict(self)
