"""The experiments' configurations — a comparison (Figs. 6/8) and a communication sweep
(§6.2.1, Fig. 10) — in one light module (no numpy): the command line's options are generated from
these dataclasses (:mod:`perturb_robot.options`); validation imports the domains when it runs."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING

from perturb_robot.errors import InvalidParameterError, check_positive_int
from perturb_robot.learning.params import (
    RBDIST_HIDDEN,
    RBDIST_SAMPLES,
    SOURCE_SAMPLES,
    TEST_EPISODES,
    TRAIN_EPISODES,
    QParams,
    RBMParams,
    TransferParams,
)
from perturb_robot.options import option, parse_pair, parse_seed
from perturb_robot.team.config import ProtocolOptions
from perturb_robot.vocabulary import (
    DOMAINS,
    EVAL_MODES,
    INITIAL_MODES,
    START_MODES,
)

if TYPE_CHECKING:
    from perturb_robot.domains.base import TeamMDP

ALGORITHMS = ("adapt", "prql", "prql_rbdist", "q_learning")
#: §6.2.1's threshold values: ε_sugg, ε_acc ∈ {0, 2, 5, 10}.
THRESHOLDS = (0.0, 2.0, 5.0, 10.0)
LEARNING_MODES = ("with_partner", "alone")
#: The fire test tasks' initial states unless told (see docs/readings.md, "Initial states").
DEFAULT_FIRE_INITIAL = "per_task"

_PARAMS = "Q-learning (§5.1)"
_TRANSFER = "the softmax over the library: AdaPT (Fig. 3) and PRQL (Fig. 4)"


def _no_twice(tasks: list[tuple]) -> None:
    seen = set()
    for t in tasks:
        if t in seen:
            raise InvalidParameterError(f"task {list(t)} is listed twice: give each test task once")
        seen.add(t)


def _one_of(name: str, value, options: tuple[str, ...]) -> None:
    if value not in options:
        raise InvalidParameterError(f"{name}={value!r}: expected one of {', '.join(options)}")


@dataclass
class CompareConfig:
    """Everything that decides a comparison's numbers.

    episodes: K test episodes (paper: 2,000 fire, 5,000 grid). train_episodes: K per source
    (400,000 / 1,000,000). runs: independent runs (50). eval_episodes: greedy executions scoring
    each learned Q. start: where test-phase episodes start — "random" (default; Fig. 5 line 1:
    "initialized at a randomly selected state") or "task" (the task's own initial state).
    eval_mode: "frozen" (default; greedy executions of the learned Q) or "online" (each execution
    keeps learning; see :func:`~perturb_robot.learning.evaluation.greedy_returns`).
    initial: the fire test tasks' initial states, one of
    :data:`~perturb_robot.vocabulary.INITIAL_MODES` — "per_task" (default for fire; each task's
    own state, §5.1 "each of the fires was initialized at differing levels") or "single" (one
    state for all); None for the grid (its start cells are the layout's).
    """

    domain: str = option("fire", choices=DOMAINS, help="the fire task or the GridWorld")
    tasks: list[tuple] = option(
        default_factory=list, many=True, parse=parse_pair, metavar="W,D|ROW,COL",
        default_text="the shipped set",
        help="test tasks, fire W,D or grid goal ROW,COL",
    )  # fmt: skip
    runs: int = option(50, help="independent runs (the paper's 50)")
    episodes: int | None = option(
        None, parse=int, default_text="the paper's 2000 fire, 5000 grid", help="test episodes K"
    )
    train_episodes: int | None = option(
        None, parse=int, default_text="the paper's 400000 fire, 1000000 grid",
        help="episodes per source task",
    )  # fmt: skip
    eval_episodes: int = option(100, help="greedy executions scoring each learned Q")
    start: str = option(
        "random", choices=START_MODES, help="where test-phase episodes start (docs/readings.md)"
    )
    eval_mode: str = option(
        "frozen", choices=EVAL_MODES, help="score while still learning (online) or with Q frozen"
    )
    initial: str | None = option(
        None, parse=str, choices=INITIAL_MODES, default_text=f"{DEFAULT_FIRE_INITIAL} for fire",
        help="the fire test tasks' initial states: each task its own (§5.1), or one for all",
    )  # fmt: skip
    hidden: tuple[int, ...] = option(
        RBDIST_HIDDEN, many=True, help="PRQL-RBDist hidden-unit counts"
    )
    rbdist_samples: int | None = option(
        None, parse=int, default_text="5000 fire, 10000 grid",
        help="PRQL-RBDist: ⟨s, a, s'⟩ samples per task",
    )  # fmt: skip
    rbdist_source: str = option(
        "random", choices=SOURCE_SAMPLES,
        help="PRQL-RBDist: each source's samples from random starts, or from its own learning "
        "trajectories (§5: \"N samples from each training task\"; docs/readings.md)",
    )  # fmt: skip
    algorithms: tuple[str, ...] = option(ALGORITHMS, many=True, choices=ALGORITHMS,
                                         help="the algorithms compared")  # fmt: skip
    seed: int = option(0, parse=parse_seed, help="random seed, an integer >= 0")
    params: QParams = option(default_factory=QParams, help=_PARAMS)
    transfer: TransferParams = option(default_factory=TransferParams, help=_TRANSFER)
    rbm: RBMParams = option(
        default_factory=RBMParams, prefix="rbm-", help="PRQL-RBDist's RBMs (docs/readings.md)"
    )

    def __post_init__(self) -> None:
        from perturb_robot.domains import check_domain
        from perturb_robot.domains.fire import check_initial_mode

        check_domain(self.domain)
        if self.domain == "fire":
            self.initial = check_initial_mode(
                DEFAULT_FIRE_INITIAL if self.initial is None else self.initial
            )
        elif self.initial is not None:
            raise InvalidParameterError(
                f"initial={self.initial!r} applies to the fire domain only; the grid's start "
                "cells are its layout's"
            )
        if not self.tasks:
            from perturb_robot.experiments.compare import default_tests

            self.tasks = default_tests(self.domain)
        self.tasks = [tuple(t) for t in self.tasks]
        for t in self.tasks:
            self.make(t)  # validates
        _no_twice(self.tasks)
        self.runs = check_positive_int("runs", self.runs)
        self.episodes = check_positive_int(
            "episodes", TEST_EPISODES[self.domain] if self.episodes is None else self.episodes
        )
        self.train_episodes = check_positive_int(
            "train_episodes",
            TRAIN_EPISODES[self.domain] if self.train_episodes is None else self.train_episodes,
        )
        self.eval_episodes = check_positive_int("eval_episodes", self.eval_episodes)
        self.rbdist_samples = check_positive_int(
            "rbdist_samples",
            RBDIST_SAMPLES[self.domain] if self.rbdist_samples is None else self.rbdist_samples,
        )
        _one_of("start", self.start, START_MODES)
        _one_of("eval_mode", self.eval_mode, EVAL_MODES)
        _one_of("rbdist_source", self.rbdist_source, SOURCE_SAMPLES)
        for a in self.algorithms:
            if a not in ALGORITHMS:
                raise InvalidParameterError(
                    f"unknown algorithm {a!r}: expected some of {', '.join(ALGORITHMS)}"
                )
        self.hidden = tuple(check_positive_int("hidden units", h) for h in self.hidden)

    def make(self, key) -> TeamMDP:
        """The test task ``key`` as this comparison runs it (fire: with its initial state)."""
        from perturb_robot.domains import make_task

        if self.domain == "fire":
            return make_task("fire", key, initial=self.initial)
        return make_task(self.domain, key)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["tasks"] = [list(t) for t in self.tasks]
        return d


@dataclass
class SweepConfig:
    """A §6.2.1 sweep: for each test task and run, AdaPT learns with the partner, then the task
    is executed once under every threshold condition (ε_sugg, ε_acc) ∈ ``thresholds``², and
    under the adaptive thresholds when ``adaptive``."""

    partner: str = option("random", help="the simulated partner: a type or fitted:P.json")
    tasks: list[tuple] = option(
        default_factory=list, many=True, parse=parse_pair, metavar="W,D",
        default_text="the ten test tasks", help="test tasks",
    )  # fmt: skip
    runs: int = option(50, help="runs per condition (the paper's 50)")
    episodes: int = option(2000, help="AdaPT episodes before each run")
    thresholds: tuple[float, ...] = option(THRESHOLDS, many=True,
                                           help="values of ε_sugg and of ε_acc")  # fmt: skip
    adaptive: bool = option(True, help="also the adaptive thresholds")
    learning: str = option(
        "with_partner", choices=LEARNING_MODES,
        help="AdaPT's episodes communicate with the partner, or the robot learns alone",
    )  # fmt: skip
    start: str = option("random", choices=START_MODES, help="where AdaPT's episodes start")
    initial: str = option(
        DEFAULT_FIRE_INITIAL, choices=INITIAL_MODES,
        help="the test tasks' initial states: each task its own (§5.1), or one for all",
    )  # fmt: skip
    seed: int = option(0, parse=parse_seed, help="random seed, an integer >= 0")
    protocol: ProtocolOptions = option(
        default_factory=ProtocolOptions, help="communication protocol (Fig. 9, §4)"
    )
    params: QParams = option(default_factory=QParams, help=_PARAMS)
    transfer: TransferParams = option(default_factory=TransferParams, help=_TRANSFER)

    def __post_init__(self) -> None:
        from perturb_robot.domains import FireTask
        from perturb_robot.domains.fire import TEST_TASKS
        from perturb_robot.team.partners import make_partner
        from perturb_robot.team.protocol import check_threshold

        make_partner(self.partner)  # validates
        if not isinstance(self.protocol, ProtocolOptions):
            raise InvalidParameterError(f"protocol={self.protocol!r}: expected ProtocolOptions")
        self.tasks = [tuple(t) for t in (self.tasks or TEST_TASKS)]
        _no_twice(self.tasks)
        for t in self.tasks:
            FireTask(*t)
        self.runs = check_positive_int("runs", self.runs)
        self.episodes = check_positive_int("episodes", self.episodes)
        self.thresholds = tuple(check_threshold("threshold", x) for x in self.thresholds)
        _one_of("learning", self.learning, LEARNING_MODES)
        _one_of("initial", self.initial, INITIAL_MODES)

    def conditions(self) -> list[tuple[float, float]]:
        return [(a, b) for a in self.thresholds for b in self.thresholds]


@dataclass(frozen=True)
class FitConfig:
    """``fit-partner``: the smoothing of a fitted partner's counts (perturb_robot.team.fitted)."""

    prior: float = option(
        1.0, help="pseudo-counts κ: each row's counts toward the pooled ranks, those toward uniform"
    )

    def __post_init__(self) -> None:
        p = self.prior
        if isinstance(p, bool) or not isinstance(p, int | float) or not p > 0 or p == float("inf"):
            raise InvalidParameterError(f"prior={p!r}: expected a finite number > 0")
