"""Co-learning (§7.2, Fig. 11): the robot's knowledge, the training schedules of the three study
conditions, and one round of teamwork with a partner.

The robot starts from an **offline base Q**: Q-learning for 500,000 episodes over the whole state
space of a *deterministic* base task (w = d = 0; extinguishing always −3 together, −1 alone).
Before each training round it simulates K = 200,000 episodes on its **approximate model** of the
variant (the wind and dryness it is told, off by up to ``model_noise`` levels). Conditions:

- ``perturbation-adapt``: base, w = 6, d = 6, two rounds each; one Q per variant, each starting
  from the base Q, kept as a library; tests decide with AdaPT over the library;
- ``perturbation-q``: the same variants, one Q updated throughout; tests use Q-learning;
- ``procedural-q``: the base task six times, one Q.

During a round every executed step updates the robot's Q in use (and, in tests with AdaPT, every
library entry, as Update-QValues does). At test time the robot decides each step after
``decision_episodes`` = 1,500 episodes from the current state (the 250 ms reaction time;
``decision="every_step"``), or — the reading of the Figs. 13/14 captions, "after the robot
simulated on the test task for 1,500 iterations" — once, before the first step of each test task
(``decision="once_per_task"``).

The robot's local value Q(s, a_r) follows ``protocol.local_value`` (§4; docs/readings.md):
derived from the joint Q (``max``), an expectation under P(a_h | s, a_r) counted from the
partner's own choices (``expected``: the steps the partner decided — not a returned robot
suggestion, not a timeout), or a stored table (``stored``) that starts as max_{a_h} Q and is
updated on the executed robot action with the joint Q's next-state value as its target.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import cast

import numpy as np

from perturb_robot.domains.fire import DEFAULT_INITIAL, FireTask
from perturb_robot.errors import InvalidParameterError
from perturb_robot.learning.adapt import adapt
from perturb_robot.learning.kernels import WORK_SIZE, env_reset, env_step, q_update, seed_kernel
from perturb_robot.learning.params import QParams, TransferParams
from perturb_robot.learning.q_learning import q_learning
from perturb_robot.team.compiled import local_update_joint
from perturb_robot.team.config import DECISIONS as DECISIONS
from perturb_robot.team.config import STUDY_TEST_TASKS as STUDY_TEST_TASKS
from perturb_robot.team.config import CoLearningConfig as CoLearningConfig
from perturb_robot.team.config import check_condition as check_condition
from perturb_robot.team.exchange import Exchange, communicate, next_initiator
from perturb_robot.team.partners import Partner, Turn
from perturb_robot.team.protocol import (
    FixedThresholds,
    ProtocolOptions,
    belief_matrix,
    joint_values,
    local_values,
    max_local,
)
from perturb_robot.vocabulary import CONDITIONS as CONDITIONS

BASE_TASK = (0, 0)
#: The perturbations of §7.2.1: some wind (w = 6), then some dryness (d = 6).
PERTURBATIONS = ((6, 0), (0, 6))
#: Test 1 is the base task "initialized at different intensities than in the training tasks".
TEST_BASE_INITIAL = (3, 0, 2, 3, 1)


@dataclass(frozen=True)
class Round:
    """One round of a schedule: ``session`` name, ``round`` within it (1-based), true task key,
    which library entry the robot trains (``variant``), whether it is a test."""

    session: str
    round: int
    task: tuple[int, int]
    variant: int
    test: bool = False
    initial: tuple[int, ...] = DEFAULT_INITIAL


def training_schedule(condition: str) -> list[Round]:
    """Fig. 11: three training sessions of two rounds each."""
    check_condition(condition)
    variants = [BASE_TASK, *PERTURBATIONS] if condition != "procedural-q" else [BASE_TASK] * 3
    out = []
    for i, key in enumerate(variants):
        v = i if condition == "perturbation-adapt" else 0
        out += [Round(f"train-{i + 1}", r, key, v) for r in (1, 2)]
    return out


def test_schedule(
    tasks: Sequence[tuple[int, int]] = STUDY_TEST_TASKS,
    base_initial: Sequence[int] = TEST_BASE_INITIAL,
) -> list[Round]:
    out = []
    for i, key in enumerate(tasks):
        init = tuple(base_initial) if tuple(key) == BASE_TASK else DEFAULT_INITIAL
        task = cast(tuple[int, int], tuple(key))  # a key may come as a list
        out.append(Round(f"test-{i + 1}", 1, task, -1, True, init))
    return out


def deterministic_base_task() -> FireTask:
    """§7.2.1: "a deterministic version of the task without wind or dryness"."""
    return FireTask(0, 0, p_together=1.0, p_alone=1.0)


def offline_base(episodes: int = 500_000, *, params: QParams = QParams(), seed: int = 0):
    """The robot's initial knowledge: (Q, Q_local) from Q-learning over the whole state space."""
    res = q_learning(
        deterministic_base_task(), episodes, local=True, start="random", params=params, seed=seed
    )
    return res.Q, res.Q_local


def approximate_model(key: Sequence[int], noise: int, rng: np.random.Generator) -> tuple:
    """What the robot is told: wind and dryness each off by a uniform integer in ±noise."""
    out = []
    for v in key:
        off = int(rng.integers(-noise, noise + 1)) if noise else 0
        out.append(int(min(9, max(0, int(v) + off))))
    return tuple(out)


class Robot:
    """The robot's knowledge: a library of joint Q's, their stored local Q(s, a_r) (used with
    ``local_value="stored"``), and the counts N(s, a_r, a_h) of its partner's choices.

    ``perturbation-adapt`` keeps one entry per training variant; the Q conditions keep one.
    ``active`` is the entry in use. With ``stored`` the local tables start as max_{a_h} Q (the
    given ``Q_local`` is not used: a table learned apart from the joint Q disagrees with it).
    """

    def __init__(
        self,
        condition: str,
        Q: np.ndarray,
        Q_local: np.ndarray | None = None,
        *,
        n_variants=3,
        options: ProtocolOptions | None = None,
    ):
        self.condition = check_condition(condition)
        self.options = options if options is not None else ProtocolOptions()
        n = n_variants if condition == "perturbation-adapt" else 1
        self.n_actions = math.isqrt(np.shape(Q)[1])
        self.Qs = np.stack([Q] * n).astype(np.float64)
        self.Qrs = np.stack([max_local(Q, self.n_actions)] * n)
        self.counts = np.zeros((self.Qs.shape[1], self.n_actions, self.n_actions))
        self.active = 0

    @property
    def uses_adapt(self) -> bool:
        return self.condition == "perturbation-adapt"

    @property
    def stores_local(self) -> bool:
        return self.options.local_value == "stored"

    @property
    def Q(self) -> np.ndarray:
        return self.Qs[self.active]

    @property
    def Q_local(self) -> np.ndarray:
        """Q(s, a_r) for every state (over every a_h; :meth:`local` restricts to feasible)."""
        mode, n = self.options.local_value, self.n_actions
        if mode == "stored":
            return self.Qrs[self.active]
        if mode == "max":
            return max_local(self.Q, n)
        q = self.Q.reshape(-1, n, n)
        P = self.counts + self.options.prior / n
        P = P / P.sum(axis=2, keepdims=True)
        return np.einsum("srh,shr->sr", P, q)

    def local(self, s: int, feasible_h) -> tuple[np.ndarray, np.ndarray | None]:
        """Q(s, ·) over a_r and, with ``expected``, the belief P(a_h | s, a_r) it averages by."""
        q = joint_values(self.Q, s, self.n_actions)
        mode = self.options.local_value
        belief = None
        if mode == "expected":
            belief = belief_matrix(self.counts[s], feasible_h, self.options.prior)
        qr = local_values(q, mode, feasible_h, belief=belief, stored=self.Qrs[self.active, s])
        return qr, belief

    def observe(self, s: int, a_h: int, a_r: int) -> None:
        """Count the partner's own choice a_h next to the robot's a_r (for P(a_h | s, a_r))."""
        self.counts[s, a_r, a_h] += 1.0

    def _learn_stored(self, model: FireTask, entries: list[int], episodes: int, start,
                      params: QParams, transfer: TransferParams, seed: int):  # fmt: skip
        """Robot-only learning (it picks both actions, Fig. 5) over ``entries``, the stored local
        tables updated toward the joint Q's target (compiled ``learn_alone``)."""
        from perturb_robot.team.compiled import learn_alone

        res = learn_alone(model, self.Qs[entries], self.Qrs[entries], episodes, start=start,
                          params=params, transfer=transfer, seed=seed)  # fmt: skip
        self.Qs[entries], self.Qrs[entries] = res.library, res.library_local
        return res

    def simulate(self, model: FireTask, episodes: int, params: QParams, seed: int) -> None:
        """Between rounds: Q-learning on the approximate model for the active entry."""
        if episodes == 0:
            return
        if self.stores_local:
            self._learn_stored(model, [self.active], episodes, "random", params,
                               TransferParams(), seed)  # fmt: skip
            return
        res = q_learning(model, episodes, Q=self.Q, start="random", params=params, seed=seed)
        self.Qs[self.active] = res.Q

    def decide(self, model: FireTask, s: int, episodes: int, cfg: CoLearningConfig, seed: int):
        """Test time: learn ``episodes`` from the current state, then pick the entry to use."""
        if self.stores_local:
            entries = list(range(len(self.Qs)))
            res = self._learn_stored(model, entries, episodes, [s], cfg.params, cfg.transfer, seed)
            self.active = res.index if self.uses_adapt else 0
        elif self.uses_adapt:
            res = adapt(model, self.Qs, episodes, start=[s], params=cfg.params,
                        transfer=cfg.transfer, seed=seed)  # fmt: skip
            self.Qs, self.active = res.library, res.index
        else:
            res = q_learning(model, episodes, Q=self.Q, start=[s], params=cfg.params, seed=seed)
            self.Qs[0] = res.Q

    def learn_step(
        self,
        s: int,
        joint: int,
        r: float,
        s2: int,
        done: bool,
        params: QParams,
        n_actions: int,
        all_entries: bool,
        *,
        observed: bool = False,
    ) -> None:
        """The executed step's Q-learning update (every entry when ``all_entries``); the stored
        local value of a_r moves toward the same target (bootstrapped from the joint Q);
        ``observed``: the partner chose a_h itself (it is counted)."""
        entries = range(len(self.Qs)) if all_entries else [self.active]
        a_r = joint % n_actions
        alpha, gamma = params.alpha, params.gamma
        for i in entries:  # the kernels' own updates: one home for the rule
            if self.stores_local:
                local_update_joint(self.Qrs[i], self.Qs[i], s, a_r, r, s2, done, alpha, gamma)
            q_update(self.Qs[i], s, joint, r, s2, done, alpha, gamma)
        if observed:
            self.observe(s, joint // n_actions, a_r)

    def arrays(self) -> dict:
        return {"Qs": self.Qs, "Qrs": self.Qrs, "counts": self.counts,
                "active": np.array(self.active)}  # fmt: skip

    def load_arrays(self, d) -> None:
        self.Qs, self.Qrs, self.active = np.array(d["Qs"]), np.array(d["Qrs"]), int(d["active"])
        if "counts" in d:
            self.counts = np.array(d["counts"])


@dataclass
class StepResult:
    step: int
    state: int
    exchange: Exchange
    joint: int
    next_state: int
    reward: float
    done: bool
    seconds: float
    decision_seconds: float
    active: int = 0  # the robot's library entry in use
    embodiment: dict | None = None  # what the embodiment reported (presses), if any


def round_seed(seed: int, index: int, step: int = -1) -> int:
    """A seed for (session seed, round index, step); step −2 and −1 name per-round streams."""
    return int(np.random.SeedSequence([seed, index, step + 2]).generate_state(1)[0])


def play_round(
    task: FireTask,
    robot: Robot,
    partner: Partner,
    rnd: Round,
    cfg: CoLearningConfig,
    *,
    model: FireTask,
    seed: int,
    thresholds=None,
    start_state: int | None = None,
    start_step: int = 0,
    first_initiator: str = "robot",
    learn: bool = True,
    on_step: Callable[[StepResult], None] | None = None,
    time_limit: float | None = None,
    clock: Callable[[], float] | None = None,
    execute: Callable[[int, int, int], dict | None] | None = None,
) -> list[StepResult]:
    """Execute one round on the *true* task with communication every step; returns its steps.

    Test rounds decide each step after ``cfg.decision_episodes`` of learning on ``model`` from the
    current state. ``start_state``/``start_step`` continue a round (``--resume``).
    ``execute(s, a_h, a_r)`` (optional) performs the joint action in an embodiment before the MDP
    steps; it raises to stop the round rather than let the MDP step without the presses.
    """
    import time

    clock = clock or time.perf_counter
    th = thresholds if thresholds is not None else FixedThresholds()
    if robot.options != cfg.protocol:
        raise InvalidParameterError(
            f"the robot's protocol options {robot.options.to_dict()} differ from the "
            f"configuration's {cfg.protocol.to_dict()}: build the Robot with options=cfg.protocol"
        )
    rng = np.random.default_rng(round_seed(seed, 10_000 + rnd.round, start_step))
    s = task.initial_states()[0] if start_state is None else int(start_state)
    initiator = first_initiator if start_step % 2 == 0 else next_initiator(first_initiator)
    out = []
    n = task.n_actions
    kind, (p, cells) = task.kernel_kind, task.kernel_params()
    work = np.zeros(WORK_SIZE, dtype=np.int64)
    env_reset(kind, work)
    for step in range(start_step, cfg.horizon_rounds):
        if task.is_goal(s):
            break
        t0 = clock()
        if rnd.test and cfg.decides_at(step):
            robot.decide(model, s, cfg.decision_episodes, cfg, round_seed(seed, 20_000, step))
        t_dec = clock() - t0
        q = joint_values(robot.Q, s, n)
        feasible = task.feasible_actions(s)
        turn = Turn(s, q, feasible, feasible, rng, task.action_names, time_limit)
        qr, belief = robot.local(s, feasible)
        ex = communicate(initiator, q, qr, partner, turn, th, options=cfg.protocol, belief=belief)
        joint = task.joint_action(ex.human_action, ex.robot_action)
        emb = execute(s, ex.human_action, ex.robot_action) if execute else None
        seed_kernel(int(rng.integers(2**31)))
        s2, r, done = env_step(kind, p, cells, work, s, joint)
        s2, r, done = int(s2), float(r), bool(done)
        if learn:
            robot.learn_step(s, joint, r, s2, done, cfg.params, n, all_entries=rnd.test,
                             observed=ex.decided_by == "partner")  # fmt: skip
        res = StepResult(step, s, ex, joint, s2, r, done, clock() - t0, t_dec, robot.active, emb)
        out.append(res)
        if on_step:
            on_step(res)
        s = s2
        initiator = next_initiator(initiator)
        if done:
            break
    return out
