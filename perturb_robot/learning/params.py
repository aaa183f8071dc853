"""Learning parameters, with the paper's defaults (§5.1, §5.2) and validation."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

from perturb_robot.errors import InvalidParameterError, check_positive_int, check_range


@dataclass(frozen=True)
class QParams:
    """ε-greedy Q-learning parameters shared by every learner.

    alpha: learning rate α (0.05). gamma: discount γ (1: a finite-horizon task).
    epsilon: exploration ε (0.1). horizon: H, the most steps per episode (30).
    """

    alpha: float = 0.05
    gamma: float = 1.0
    epsilon: float = 0.1
    horizon: int = 30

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

    tau: float = 0.0
    delta_tau: float = 0.01
    psi: float = 1.0
    upsilon: float = 0.95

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
