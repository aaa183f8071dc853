"""The fire-extinguishing task of §5.1: five houses A–E in a row, wind w and dryness d.

A state is the intensity of each fire, ``I_i ∈ {0, ..., 4}`` (0 no fire, 1–3 burning, 4 burned
out), coded ``s = Σ_i I_i · 5^(4-i)`` with house A most significant. Each agent chooses a fire
A–E or WAIT. One step, in this order (every choice is recorded in ``docs/readings.md``):

1. **Extinguishing.** A burning fire (1–3) worked on by two or more agents drops by 3 (p = 0.9) or
   2 (0.1); by one agent, by 1 (0.9) or 2 (0.1); never below 0.
2. **Snapshot.** Wind and dryness act on the intensities left after step 1, simultaneously.
3. **Dryness.** If d > 0, a fire at 3 burns down (→ 4) with probability (10d + 10) %.
4. **Wind.** If w > 0, a fire at intensity i ∈ {1, 2, 3} spreads to *each* neighbour
   independently with probability (10w + 10 − 10(3 − i)) %. A spread raises the neighbour by one
   level (an extinguished house re-ignites, a fire at 3 burns out); at most ``max_spread`` (5)
   increases per step, taken in order A→left, A→right, B→left, ...
5. **Reward.** −10 per step, minus ``intensity_cost`` × the sum of burning intensities after the
   step, minus 100 for each house that burned down (charged when it burns, which sums to the
   paper's "at task completion" total; ``burn_penalty_mode="at_goal"`` charges it on reaching the
   goal instead).

The goal is reached when no fire burns (every house at 0 or 4). Wind and dryness outside 0–9 would
give probabilities above 100 % and are rejected.
"""

from __future__ import annotations

import itertools
import json
from collections.abc import Sequence
from functools import cache
from importlib import resources

import numpy as np

from perturb_robot._jit import njit
from perturb_robot.domains.base import KIND_FIRE, TeamMDP, check_n_agents
from perturb_robot.errors import InvalidParameterError, InvalidStateError, check_range
from perturb_robot.vocabulary import BURNED, N_LEVELS, WAIT
from perturb_robot.vocabulary import FIRES as HOUSES
from perturb_robot.vocabulary import INITIAL_MODES as INITIAL_MODES
from perturb_robot.vocabulary import N_FIRES as N_HOUSES

N_FIRE_STATES = N_LEVELS**N_HOUSES

#: Initial fire state of every task unless told otherwise (the paper does not give one).
DEFAULT_INITIAL = (1, 3, 0, 2, 3)
#: ``initial=`` by name: ``"single"`` is :data:`DEFAULT_INITIAL` for every task; ``"per_task"``
#: is the task's own state, drawn once per (wind, dryness) (:func:`task_initial`).
#: Seed of the per-task draws (with the task's wind and dryness; see :func:`draw_initial`).
INITIAL_SEED = 2016
#: The computational study's source tasks, ``(wind, dryness)`` (§5.1).
TRAINING_TASKS = ((0, 0), (5, 0), (0, 5))
#: Ten test tasks ``(wind, dryness)``: the paper names only [7,3] and [1,9]; the rest are ours.
TEST_TASKS = ((1, 9), (2, 9), (3, 7), (4, 4), (5, 5), (6, 6), (7, 3), (8, 1), (9, 2), (9, 9))
BURN_PENALTY_MODES = ("on_burn", "at_goal")

# Indices into the float parameter vector of the compiled sampler.
P_AGENTS, P_WIND, P_DRY, P_STEP, P_INTENSITY, P_BURN, P_AT_GOAL = range(7)
P_MAX_SPREAD, P_IGNITES, P_BURNS_OUT, P_TOGETHER, P_ALONE = range(7, 12)
N_PARAMS = 12


def encode_fire(intensities: Sequence[int]) -> int:
    """Intensities of A–E → state index."""
    s = 0
    for i in intensities:
        s = s * N_LEVELS + int(i)
    return s


def decode_fire(s: int) -> tuple[int, ...]:
    """State index → intensities of A–E."""
    out = []
    for _ in range(N_HOUSES):
        out.append(s % N_LEVELS)
        s //= N_LEVELS
    return tuple(reversed(out))


def spread_probability(wind: float, intensity: int) -> float:
    """P(a fire at ``intensity`` spreads to one given neighbour) under ``wind``."""
    if wind <= 0 or not 1 <= intensity <= 3:
        return 0.0
    return max(0.0, (10.0 * wind + 10.0 - 10.0 * (3 - intensity)) / 100.0)


def burnout_probability(dryness: float) -> float:
    """P(a fire at 3 burns down this step) under ``dryness``."""
    return 0.0 if dryness <= 0 else (10.0 * dryness + 10.0) / 100.0


@njit
def fire_step(p, work, s, joint):
    """Sample one step of the fire MDP. ``work`` is int64 scratch of length >= 25."""
    n_agents = int(p[P_AGENTS])
    wind = p[P_WIND]
    dry = p[P_DRY]
    x = s
    for i in range(N_HOUSES - 1, -1, -1):
        work[i] = x % N_LEVELS  # I
        x //= N_LEVELS
        work[5 + i] = 0  # agents on fire i
        work[15 + i] = 0  # spread increases
        work[20 + i] = 0  # burned by dryness
    x = joint
    for _ in range(n_agents):
        a = x % 6
        x //= 6
        if a < N_HOUSES:
            work[5 + a] += 1
    # 1. extinguishing
    for i in range(N_HOUSES):
        level = work[i]
        if work[5 + i] > 0 and 1 <= level <= 3:
            u = np.random.random()
            if work[5 + i] >= 2:
                dec = 3 if u < p[P_TOGETHER] else 2
            else:
                dec = 1 if u < p[P_ALONE] else 2
            work[i] = max(0, level - dec)
    # 2.-4. dryness and wind on the post-extinguishing snapshot work[0:5]
    p_burn = 0.0 if dry <= 0 else (10.0 * dry + 10.0) / 100.0
    for i in range(N_HOUSES):
        if work[i] == 3 and p_burn > 0.0:
            if np.random.random() < p_burn:
                work[20 + i] = 1
    spreads = 0
    max_spread = int(p[P_MAX_SPREAD])
    if wind > 0:
        for i in range(N_HOUSES):
            level = work[i]
            if 1 <= level <= 3:
                q = (10.0 * wind + 10.0 - 10.0 * (3 - level)) / 100.0
                if q <= 0.0:
                    continue
                for nb in (i - 1, i + 1):
                    if 0 <= nb < N_HOUSES:
                        if np.random.random() < q and spreads < max_spread:
                            work[15 + nb] += 1
                            spreads += 1
    ignites = p[P_IGNITES] > 0.5
    top = 4 if p[P_BURNS_OUT] > 0.5 else 3
    s2 = 0
    burning = 0
    newly_burned = 0
    burned = 0
    for i in range(N_HOUSES):
        level = work[i]
        if work[20 + i] == 1:
            new = BURNED
        elif level == BURNED or (level == 0 and not ignites):
            new = level
        else:
            new = min(top, level + work[15 + i])
        if new == BURNED:
            burned += 1
            x = s
            for _ in range(N_HOUSES - 1 - i):
                x //= N_LEVELS
            if x % N_LEVELS != BURNED:
                newly_burned += 1
        elif new > 0:
            burning += new
        s2 = s2 * N_LEVELS + new
    done = burning == 0
    r = -p[P_STEP] - p[P_INTENSITY] * burning
    if p[P_AT_GOAL] > 0.5:
        if done:
            r -= p[P_BURN] * burned
    else:
        r -= p[P_BURN] * newly_burned
    return s2, r, done


class FireTask(TeamMDP):
    """One variant of the fire task.

    Args:
        wind: w in 0–9 (real values allowed, e.g. a noisy estimate).
        dryness: d in 0–9.
        initial: initial intensities of A–E, each 0–3; several states may be given as a list of
            tuples (each episode then starts from one of them, uniformly); or by name, one of
            :data:`INITIAL_MODES` (``"per_task"``: this task's own state, :func:`task_initial`).
        n_agents: team size; two (human, robot) is the paper's.
        step_cost, intensity_cost, burn_penalty: the reward's −10, proportion and −100.
        burn_penalty_mode: ``"on_burn"`` or ``"at_goal"`` (see module docstring).
        max_spread: most spread increases per step (paper: 5).
        spread_ignites: a spread to an extinguished house (0) starts a fire at 1.
        spread_burns_out: a spread to a fire at 3 burns the house out.
    """

    domain = "fire"
    action_names = (*HOUSES, "WAIT")

    def __init__(
        self,
        wind: float = 0,
        dryness: float = 0,
        initial: str | Sequence[int] | Sequence[Sequence[int]] = DEFAULT_INITIAL,
        *,
        n_agents: int = 2,
        step_cost: float = 10.0,
        intensity_cost: float = 1.0,
        burn_penalty: float = 100.0,
        burn_penalty_mode: str = "on_burn",
        max_spread: int = 5,
        spread_ignites: bool = True,
        spread_burns_out: bool = True,
        p_together: float = 0.9,
        p_alone: float = 0.9,
    ) -> None:
        for name, value in (("wind", wind), ("dryness", dryness)):
            if isinstance(value, bool) or not isinstance(value, int | float | np.number):
                raise InvalidParameterError(f"{name}={value!r} must be a number in 0..9")
            check_range(name, value, 0, 9)
        n_agents = check_n_agents(n_agents)
        if burn_penalty_mode not in BURN_PENALTY_MODES:
            raise InvalidParameterError(
                f"burn_penalty_mode={burn_penalty_mode!r}: expected one of "
                f"{', '.join(BURN_PENALTY_MODES)}"
            )
        if int(max_spread) != max_spread or max_spread < 0:
            raise InvalidParameterError(f"max_spread={max_spread!r} must be an integer >= 0")
        check_range("p_together", p_together, 0.0, 1.0)
        check_range("p_alone", p_alone, 0.0, 1.0)
        self.wind = float(wind)
        self.dryness = float(dryness)
        self.n_agents = n_agents
        self.n_states = N_FIRE_STATES
        self.step_cost = float(step_cost)
        self.intensity_cost = float(intensity_cost)
        self.burn_penalty = float(burn_penalty)
        self.burn_penalty_mode = burn_penalty_mode
        self.max_spread = int(max_spread)
        self.spread_ignites = bool(spread_ignites)
        self.spread_burns_out = bool(spread_burns_out)
        self.p_together = float(p_together)
        self.p_alone = float(p_alone)
        if isinstance(initial, str):
            initial = named_initial(initial, self.wind, self.dryness)
        self.initial = self._check_initial(initial)

    @staticmethod
    def _check_initial(initial) -> tuple[tuple[int, ...], ...]:
        try:
            items = list(initial)
        except TypeError:
            raise InvalidStateError(
                f"initial={initial!r}: expected intensities of A to E, a list of such states, "
                f"or one of {', '.join(INITIAL_MODES)}"
            ) from None
        many = bool(items) and isinstance(items[0], Sequence | np.ndarray)
        states = [tuple(x) for x in items] if many else [tuple(items)]
        for st in states:
            integral = all(isinstance(v, int | np.integer) and not isinstance(v, bool) for v in st)
            if len(st) != N_HOUSES or not integral or any(not 0 <= v <= 3 for v in st):
                raise InvalidStateError(
                    f"initial fire state {st!r} is invalid: expected {N_HOUSES} intensities "
                    "in 0..3 (A to E)"
                )
            st = tuple(int(v) for v in st)
            if all(v == 0 for v in st):
                raise InvalidStateError(f"initial fire state {st!r} has no fire: it is a goal")
        return tuple(tuple(int(v) for v in st) for st in states)

    # -- TeamMDP -----------------------------------------------------------------------------
    @property
    def kernel_kind(self) -> int:
        return KIND_FIRE

    def kernel_params(self) -> tuple[np.ndarray, np.ndarray]:
        p = np.zeros(N_PARAMS)
        p[P_AGENTS] = self.n_agents
        p[P_WIND] = self.wind
        p[P_DRY] = self.dryness
        p[P_STEP] = self.step_cost
        p[P_INTENSITY] = self.intensity_cost
        p[P_BURN] = self.burn_penalty
        p[P_AT_GOAL] = self.burn_penalty_mode == "at_goal"
        p[P_MAX_SPREAD] = self.max_spread
        p[P_IGNITES] = self.spread_ignites
        p[P_BURNS_OUT] = self.spread_burns_out
        p[P_TOGETHER] = self.p_together
        p[P_ALONE] = self.p_alone
        return p, np.zeros(1, dtype=np.int64)

    def initial_states(self) -> list[int]:
        return [encode_fire(st) for st in self.initial]

    def is_goal(self, s: int) -> bool:
        return all(v in (0, BURNED) for v in decode_fire(s))

    def goal_mask(self) -> np.ndarray:
        levels = _all_levels()
        return np.all((levels == 0) | (levels == BURNED), axis=1)

    def feasible_actions(self, s: int) -> list[int]:
        """The burning fires (1–3) and WAIT: what a partner can act on (§6.2.1 "feasible")."""
        levels = decode_fire(self.check_state(s))
        return [i for i, x in enumerate(levels) if 1 <= x <= 3] + [WAIT]

    def random_start_states(self) -> np.ndarray:
        """Every state with each fire at 0–3 and at least one burning (§5.1: "each of the fires
        was initialized at differing levels of intensity, from level 0 (no fire) to level 3")."""
        levels = _all_levels()
        return np.flatnonzero((levels.max(axis=1) <= 3) & (levels.max(axis=1) >= 1)).astype(
            np.int64
        )

    def reward(self, s: int, s2: int) -> float:
        """R(s, a, s') — it depends on the action only through s'."""
        before, after = decode_fire(s), decode_fire(s2)
        burning = sum(v for v in after if 1 <= v <= 3)
        r = -self.step_cost - self.intensity_cost * burning
        if self.burn_penalty_mode == "on_burn":
            r -= self.burn_penalty * sum(
                1 for b, a in zip(before, after, strict=True) if a == BURNED and b != BURNED
            )
        elif burning == 0:
            r -= self.burn_penalty * sum(1 for a in after if a == BURNED)
        return r

    def transition_distribution(self, s: int, joint: int) -> dict[int, tuple[float, float]]:
        levels = list(decode_fire(self.check_state(s)))
        actions = self.split_joint(joint)
        workers = [sum(1 for a in actions if a == i) for i in range(N_HOUSES)]
        # 1. extinguishing: independent outcome per worked fire
        ext_choices = []
        for i, level in enumerate(levels):
            if workers[i] and 1 <= level <= 3:
                big, small = (3, 2) if workers[i] >= 2 else (1, 2)
                p_big = self.p_together if workers[i] >= 2 else self.p_alone
                ext_choices.append(
                    [(max(0, level - big), p_big), (max(0, level - small), 1 - p_big)]
                )
            else:
                ext_choices.append([(level, 1.0)])
        out: dict[int, float] = {}
        for ext in itertools.product(*ext_choices):
            p_ext = np.prod([pr for _, pr in ext])
            snap = [lv for lv, _ in ext]
            for s2, p_rest in self._wind_and_dryness(snap):
                out[s2] = out.get(s2, 0.0) + p_ext * p_rest
        return {s2: (pr, self.reward(s, s2)) for s2, pr in out.items() if pr > 0}

    def _wind_and_dryness(self, snap: list[int]):
        p_burn = burnout_probability(self.dryness)
        burn_choices = [
            [(True, p_burn), (False, 1 - p_burn)] if lv == 3 and p_burn > 0 else [(False, 1.0)]
            for lv in snap
        ]
        edges = []  # (target, probability) in the kernel's order
        for i, lv in enumerate(snap):
            q = spread_probability(self.wind, lv)
            if q > 0:
                edges += [(nb, q) for nb in (i - 1, i + 1) if 0 <= nb < N_HOUSES]
        top = BURNED if self.spread_burns_out else 3
        for burns in itertools.product(*burn_choices):
            p_b = np.prod([pr for _, pr in burns])
            for hits in itertools.product((True, False), repeat=len(edges)):
                p_h = np.prod([q if h else 1 - q for (_, q), h in zip(edges, hits, strict=True)])
                inc = [0] * N_HOUSES
                n = 0
                for (nb, _), h in zip(edges, hits, strict=True):
                    if h and n < self.max_spread:
                        inc[nb] += 1
                        n += 1
                new = []
                for i, lv in enumerate(snap):
                    if burns[i][0]:
                        new.append(BURNED)
                    elif lv == BURNED or (lv == 0 and not self.spread_ignites):
                        new.append(lv)
                    else:
                        new.append(min(top, lv + inc[i]))
                yield encode_fire(new), p_b * p_h

    @property
    def state_radices(self) -> tuple[int, ...]:
        return (N_LEVELS,) * N_HOUSES

    def describe(self) -> dict:
        return {
            "domain": self.domain,
            "wind": self.wind,
            "dryness": self.dryness,
            "initial": [list(st) for st in self.initial],
            "n_agents": self.n_agents,
            "step_cost": self.step_cost,
            "intensity_cost": self.intensity_cost,
            "burn_penalty": self.burn_penalty,
            "burn_penalty_mode": self.burn_penalty_mode,
            "max_spread": self.max_spread,
            "spread_ignites": self.spread_ignites,
            "spread_burns_out": self.spread_burns_out,
            "p_together": self.p_together,
            "p_alone": self.p_alone,
        }

    def task_label(self) -> str:
        return f"[{_num(self.wind)},{_num(self.dryness)}]"

    def task_key(self) -> list[float]:
        return [self.wind, self.dryness]

    def __repr__(self) -> str:
        return f"FireTask(wind={self.wind:g}, dryness={self.dryness:g}, initial={self.initial})"


def check_initial_mode(mode: object) -> str:
    if not isinstance(mode, str) or mode not in INITIAL_MODES:
        raise InvalidParameterError(f"initial={mode!r}: expected one of {', '.join(INITIAL_MODES)}")
    return mode


def named_initial(mode: str, wind: float, dryness: float) -> tuple[int, ...]:
    """The initial state called ``mode`` (one of :data:`INITIAL_MODES`) of task [wind, dryness]."""
    if check_initial_mode(mode) == "single":
        return DEFAULT_INITIAL
    return task_initial(wind, dryness)


def draw_initial(wind: float, dryness: float, seed: int = INITIAL_SEED) -> tuple[int, ...]:
    """One initial state for task [wind, dryness], drawn uniformly from the 1,023 states with
    every fire at 0–3 and at least one burning (§5.1: "each of the fires was initialized at
    differing levels of intensity, from level 0 (no fire) to level 3 (large fire)"), by a
    generator seeded with ``seed`` and the task (wind and dryness in thousandths)."""
    key = [int(seed), round(1000 * float(wind)), round(1000 * float(dryness))]
    rng = np.random.default_rng(np.random.SeedSequence(key))
    while True:
        st = tuple(int(x) for x in rng.integers(0, 4, size=N_HOUSES))
        if any(st):
            return st


@cache
def shipped_initials() -> dict[tuple[float, float], tuple[int, ...]]:
    """``data/fire_initial_states.json``: the per-task states of the named tasks, as drawn."""
    text = resources.files("perturb_robot.domains").joinpath("data/fire_initial_states.json")
    doc = json.loads(text.read_text(encoding="utf-8"))
    return {
        (float(t["task"][0]), float(t["task"][1])): tuple(int(v) for v in t["initial"])
        for t in doc["tasks"]
    }


def task_initial(wind: float, dryness: float) -> tuple[int, ...]:
    """Task [wind, dryness]'s own initial state: the shipped one, else :func:`draw_initial`."""
    found = shipped_initials().get((float(wind), float(dryness)))
    return found if found is not None else draw_initial(wind, dryness)


@cache
def _all_levels() -> np.ndarray:
    levels = np.array([decode_fire(s) for s in range(N_FIRE_STATES)])
    levels.setflags(write=False)
    return levels


def _num(x: float) -> str:
    return f"{x:g}"
