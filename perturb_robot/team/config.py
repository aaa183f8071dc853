"""The team layer's configuration: the protocol's readings and the co-learning protocol's
numbers, in one light module (no numpy): the command line's options are generated from these
dataclasses (:mod:`perturb_robot.options`); validation imports the domain only when it runs."""

from __future__ import annotations

import math
from dataclasses import dataclass

from perturb_robot.errors import InvalidParameterError, check_positive_int
from perturb_robot.learning.params import QParams, TransferParams
from perturb_robot.options import option, parse_pair
from perturb_robot.vocabulary import CONDITIONS

ON_REJECT = ("best_response", "keep")
#: Q(s, a_r): max over a_h of the joint Q, expectation under P(a_h | s, a_r), or a stored table.
LOCAL_VALUES = ("max", "expected", "stored")
#: Fig. 9 line 4: the suggestion is the returned joint action, or the partner answers it;
#: "auto" is "returned" for a simulated partner and "answered" for a person.
LINE4 = ("auto", "returned", "answered")
#: When the robot simulates at test time: before every step, or once before each test task.
DECISIONS = ("every_step", "once_per_task")
#: The three test tasks of §7.2.2.
STUDY_TEST_TASKS = ((0, 0), (2, 9), (9, 2))


def _choice(name: str, value, options: tuple[str, ...]) -> str:
    if value not in options:
        raise InvalidParameterError(f"{name}={value!r}: expected one of {', '.join(options)}")
    return value


def check_condition(condition: str) -> str:
    if condition not in CONDITIONS:
        raise InvalidParameterError(
            f"unknown condition {condition!r}: expected one of {', '.join(CONDITIONS)}"
        )
    return condition


@dataclass(frozen=True)
class ProtocolOptions:
    """The readings of Fig. 9 and §4 a run uses (docs/readings.md).

    local_value: how Q(s, a_r) is formed (:data:`LOCAL_VALUES`). prior: pseudo-counts κ spread
    uniformly over the feasible a_h in P(a_h | s, a_r) ("expected"). line4: who decides after the
    robot's suggestion (:data:`LINE4`). on_reject: the robot's action after a rejection.
    """

    local_value: str = option(
        "expected", choices=LOCAL_VALUES, help="the robot's Q(s, a_r) (§4; docs/readings.md)"
    )
    prior: float = option(1.0, help="pseudo-counts κ of P(a_h | s, a_r) (local value expected)")
    line4: str = option(
        "auto", choices=LINE4,
        help="Fig. 9 line 4: the suggestion returned, or answered (auto: returned for a simulated "
        "partner, answered by a person)",
    )  # fmt: skip
    on_reject: str = option(
        "best_response", choices=ON_REJECT, help="the robot's action after a rejection"
    )

    def __post_init__(self) -> None:
        _choice("local_value", self.local_value, LOCAL_VALUES)
        _choice("line4", self.line4, LINE4)
        _choice("on_reject", self.on_reject, ON_REJECT)
        if isinstance(self.prior, bool) or not (
            isinstance(self.prior, int | float) and math.isfinite(self.prior) and self.prior > 0
        ):
            raise InvalidParameterError(f"prior={self.prior!r}: expected a number > 0")
        object.__setattr__(self, "prior", float(self.prior))

    def suggestion_returned(self, simulated: bool) -> bool:
        """Fig. 9 line 4 as printed (True), or the partner answers the suggestion (False)."""
        return self.line4 == "returned" or (self.line4 == "auto" and simulated)

    def to_dict(self) -> dict:
        return {"local_value": self.local_value, "prior": self.prior, "line4": self.line4,
                "on_reject": self.on_reject}  # fmt: skip


@dataclass
class CoLearningConfig:
    """Numbers of the co-learning protocol (paper defaults, §7.2)."""

    condition: str = "perturbation-adapt"
    offline_episodes: int = option(500_000, help="offline base Q-learning episodes (§7.2.1)")
    round_episodes: int = option(200_000, help="simulated episodes before each training round")
    decision_episodes: int = option(1500, help="test: episodes simulated for each decision")
    model_noise: int = option(1, help="levels the robot's model of a variant may be off by")
    horizon_rounds: int = option(30, help="most steps per round")
    test_tasks: tuple = option(
        STUDY_TEST_TASKS, many=True, parse=parse_pair, metavar="W,D", help="the test tasks"
    )
    decision: str = option(
        "every_step", choices=DECISIONS,
        help="test: 1,500 episodes before every step, or once per task",
    )  # fmt: skip
    protocol: ProtocolOptions = option(
        default_factory=ProtocolOptions, help="communication protocol (Fig. 9, §4)"
    )
    params: QParams = option(default_factory=QParams, help="Q-learning (§5.1)")
    transfer: TransferParams = option(
        default_factory=TransferParams, help="AdaPT's softmax over the library (Fig. 3)"
    )

    def __post_init__(self) -> None:
        from perturb_robot.domains.fire import FireTask

        check_condition(self.condition)
        if self.decision not in DECISIONS:
            raise InvalidParameterError(
                f"decision={self.decision!r}: expected one of {', '.join(DECISIONS)}"
            )
        if isinstance(self.protocol, dict):  # from a log header's to_dict()
            self.protocol = ProtocolOptions(**self.protocol)
        self.offline_episodes = check_positive_int("offline_episodes", self.offline_episodes)
        self.round_episodes = check_positive_int(
            "round_episodes", self.round_episodes, allow_zero=True
        )
        self.decision_episodes = check_positive_int("decision_episodes", self.decision_episodes)
        self.model_noise = check_positive_int("model_noise", self.model_noise, allow_zero=True)
        self.horizon_rounds = check_positive_int("horizon_rounds", self.horizon_rounds)
        self.test_tasks = tuple(tuple(t) for t in self.test_tasks)
        for t in self.test_tasks:
            FireTask(*t)

    def to_dict(self) -> dict:
        return {
            "condition": self.condition,
            "offline_episodes": self.offline_episodes,
            "round_episodes": self.round_episodes,
            "decision_episodes": self.decision_episodes,
            "model_noise": self.model_noise,
            "horizon_rounds": self.horizon_rounds,
            "test_tasks": [list(t) for t in self.test_tasks],
            "decision": self.decision,
            "protocol": self.protocol.to_dict(),
            "params": self.params.to_dict(),
        }

    def decides_at(self, step: int) -> bool:
        """Whether the robot simulates before test step ``step`` (0-based)."""
        return self.decision == "every_step" or step == 0
