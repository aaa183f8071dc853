"""What every environment shares: building a team MDP from its options, its state as an
observation, and one episode stepped by the MDP's own compiled sampler.

The MDP is the authority on state: :class:`Episode` only draws the start state, hands each joint
action to :func:`~perturb_robot.learning.kernels.env_step` (the domain's ``fire_step`` or
``grid_step``, the same sampler every learner uses) and counts steps. Each step reseeds the sampler
from a seed the caller draws from its own generator, so a seeded environment replays exactly,
whatever else used numba's random state in between (as ``play_round`` does).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from gymnasium import spaces

from perturb_robot.domains import DOMAINS, FireTask, GridTask, TeamMDP, check_domain
from perturb_robot.domains.fire import HOUSES, N_HOUSES, N_LEVELS, decode_fire
from perturb_robot.errors import InvalidParameterError, InvalidStateError, check_positive_int
from perturb_robot.learning.kernels import WORK_SIZE, env_reset, env_step, seed_kernel
from perturb_robot.learning.params import QParams

#: Steps per episode unless told: the paper's H = 30.
HORIZON = QParams().horizon


def make_mdp(
    domain: str = "fire",
    *,
    wind: float | None = None,
    dryness: float | None = None,
    goal: Sequence[int] | None = None,
    **task_options,
) -> TeamMDP:
    """A fire task (``wind``, ``dryness``, default 0) or a GridWorld task (``goal``, default the
    bottom-right corner); ``task_options`` go to :class:`FireTask` / :class:`GridTask`."""
    check_domain(domain)
    if domain == "fire":
        if goal is not None:
            raise InvalidParameterError(f"goal={goal!r} is a grid option: the fire task takes "
                                        "wind and dryness")  # fmt: skip
        return FireTask(0 if wind is None else wind, 0 if dryness is None else dryness,
                        **task_options)  # fmt: skip
    if wind is not None or dryness is not None:
        raise InvalidParameterError(
            f"wind={wind!r}, dryness={dryness!r} are fire options: the grid task takes goal"
        )
    return GridTask((9, 9) if goal is None else goal, **task_options)


def check_mdp(mdp) -> TeamMDP:
    if not isinstance(mdp, TeamMDP):
        raise InvalidParameterError(
            f"mdp={mdp!r} is not a team MDP: expected a FireTask or GridTask ({', '.join(DOMAINS)})"
        )
    return mdp


def state_space(mdp: TeamMDP) -> spaces.MultiDiscrete:
    """Fire: each house's intensity 0–4 (A–E). Grid: each agent's (row, col), agent 0 first."""
    if isinstance(mdp, FireTask):
        return spaces.MultiDiscrete(np.full(N_HOUSES, N_LEVELS, dtype=np.int64))
    if isinstance(mdp, GridTask):
        return spaces.MultiDiscrete(np.array([mdp.rows, mdp.cols] * mdp.n_agents, dtype=np.int64))
    raise InvalidParameterError(f"no observation of the state of {mdp!r}")


def state_observation(mdp: TeamMDP, s: int) -> np.ndarray:
    """The state index ``s`` as the vector :func:`state_space` describes."""
    if isinstance(mdp, FireTask):
        return np.array(decode_fire(s), dtype=np.int64)
    if isinstance(mdp, GridTask):
        return np.array([x for cell in mdp.decode(s) for x in cell], dtype=np.int64)
    raise InvalidParameterError(f"no observation of the state of {mdp!r}")


def render_state(mdp: TeamMDP, s: int) -> str:
    """A short text picture of the state (the environments' ``ansi`` render)."""
    if isinstance(mdp, FireTask):
        names = ("none", "low", "medium", "high", "burned")
        return "  ".join(f"{h}:{names[x]}" for h, x in zip(HOUSES, decode_fire(s), strict=True))
    if not isinstance(mdp, GridTask):
        raise InvalidParameterError(f"no picture of the state of {mdp!r}")
    # . empty, t token, x pit, G goal; agents by initial (H human, R robot), * when they share
    grid = [["." for _ in range(mdp.cols)] for _ in range(mdp.rows)]
    for r, c in mdp.tokens:
        grid[r][c] = "t"
    for r, c in mdp.pits:
        grid[r][c] = "x"
    grid[mdp.goal[0]][mdp.goal[1]] = "G"
    agents: dict = {}
    for name, cell in zip(mdp.agent_names, mdp.decode(s), strict=True):
        agents[cell] = "*" if cell in agents else name[0].upper()
    for (r, c), glyph in agents.items():
        grid[r][c] = glyph
    return "\n".join("".join(row) for row in grid)


class Episode:
    """One episode of ``mdp``: state, step count, and the MDP's own step.

    ``start_mode`` is a start mode of :meth:`TeamMDP.start_states` (``"task"``, ``"random"`` or a
    list of state indices); ``horizon`` is the most steps before the episode is truncated.
    """

    def __init__(self, mdp: TeamMDP, *, horizon: int = HORIZON, start_mode="task") -> None:
        self.mdp = check_mdp(mdp)
        self.horizon = check_positive_int("horizon", horizon)
        self.starts = mdp.start_states(start_mode)
        self.kind, (self.p, self.cells) = mdp.kernel_kind, mdp.kernel_params()
        self.work = np.zeros(WORK_SIZE, dtype=np.int64)
        self.state = int(self.starts[0])
        self.t = 0
        self.done = False
        self.reward = 0.0

    @property
    def truncated(self) -> bool:
        return self.t >= self.horizon and not self.done

    @property
    def over(self) -> bool:
        return self.done or self.t >= self.horizon

    def reset(self, rng: np.random.Generator | np.random.RandomState, state=None) -> int:
        """Start an episode at ``state`` or at a start state drawn uniformly with ``rng``."""
        if state is None:
            s = int(self.starts[draw_index(rng, len(self.starts))])
        else:
            s = self.mdp.check_state(_integer("state", state))
            if self.mdp.is_goal(s):
                raise InvalidStateError(f"state {s} is a goal: an episode cannot start there")
        env_reset(self.kind, self.work)
        self.state, self.t, self.done, self.reward = s, 0, False, 0.0
        return s

    def step(self, joint: int, seed: int) -> tuple[int, float, bool]:
        """The MDP's transition for ``joint``, its sampler seeded with ``seed``."""
        if self.over:
            raise InvalidStateError("the episode is over (goal or horizon): reset it first")
        joint = self.mdp.check_joint(_integer("joint action", joint))
        seed_kernel(int(seed))
        s2, r, done = env_step(self.kind, self.p, self.cells, self.work, self.state, joint)
        self.state, self.reward, self.done = int(s2), float(r), bool(done)
        self.t += 1
        return self.state, self.reward, self.done


def draw_index(rng: np.random.Generator | np.random.RandomState, n: int) -> int:
    """A uniform integer in 0..n-1 from a Generator (Gymnasium, PettingZoo) or a RandomState
    (dm_control)."""
    if isinstance(rng, np.random.RandomState):
        return int(rng.randint(n))
    return int(rng.integers(n))


def draw_seed(rng: np.random.Generator | np.random.RandomState) -> int:
    """A seed for the MDP's sampler, drawn from an environment's generator."""
    return draw_index(rng, 2**31)


def _integer(name: str, value) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer):
        if isinstance(value, np.ndarray) and value.shape == () and value.dtype.kind in "iu":
            return int(value)
        raise InvalidStateError(f"{name} {value!r} must be an integer")
    return int(value)


def as_action(a):
    """An action as the spaces check it: a sequence becomes an int64 array (``(own, hint)``)."""
    if isinstance(a, Sequence) and not isinstance(a, str):
        return np.asarray(a, dtype=np.int64)
    return a
