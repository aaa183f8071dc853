"""The team MDP ⟨S, A_H, A_R, T, R⟩ of §3, generalised to any number of agents.

States are integers ``0 .. n_states-1``. A joint action ⟨a_1, ..., a_n⟩ is one integer in mixed
radix with agent 0 (the human) most significant and the last agent (the robot) least significant,
so with two agents ``joint = a_h * n_actions + a_r`` and a Q-table of shape
``(n_states, n_joint)`` reshapes to ``Q[s, a_h, a_r]``.

Every domain has two implementations of its dynamics that are kept apart on purpose:

- a compiled sampler (``kernel_kind`` plus ``kernel_params``) that the learning kernels call;
- an exact transition distribution written as plain Python enumeration, for tests.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence
from typing import ClassVar, TypeAlias

import numpy as np

from perturb_robot._jit import njit
from perturb_robot.errors import InvalidParameterError, InvalidStateError
from perturb_robot.vocabulary import START_MODES as START_MODES

#: ``kernel_kind`` codes understood by :func:`perturb_robot.learning.kernels.env_step`.
KIND_FIRE = 0
KIND_GRID = 1

#: Where episodes start: one of :data:`START_MODES`, or the state indices to draw from.
StartMode: TypeAlias = str | Sequence[int]
#: Most agents a domain accepts: the compiled samplers' scratch space and int64 codes bound it.
MAX_AGENTS = 8


def check_n_agents(n_agents) -> int:
    if isinstance(n_agents, bool) or not isinstance(n_agents, int | np.integer):
        raise InvalidParameterError(f"n_agents={n_agents!r} must be an integer 1..{MAX_AGENTS}")
    if not 1 <= n_agents <= MAX_AGENTS:
        raise InvalidParameterError(f"n_agents={n_agents!r} is out of range: 1..{MAX_AGENTS}")
    return int(n_agents)


class TeamMDP(ABC):
    """A fully observable multi-agent MDP with a shared reward.

    Subclasses set :attr:`domain`, :attr:`action_names`, :attr:`n_agents` and :attr:`n_states`
    and implement the abstract methods.
    """

    domain: ClassVar[str]
    action_names: ClassVar[tuple[str, ...]]
    n_agents: int
    n_states: int

    # -- sizes and codes ---------------------------------------------------------------------
    @property
    def n_actions(self) -> int:
        """Actions per agent (the same set for every agent)."""
        return len(self.action_names)

    @property
    def n_joint(self) -> int:
        """Number of joint actions, ``n_actions ** n_agents``."""
        return self.n_actions**self.n_agents

    @property
    def agent_names(self) -> tuple[str, ...]:
        if self.n_agents == 2:
            return ("human", "robot")
        return tuple(f"agent{i}" for i in range(self.n_agents))

    def joint_action(self, *actions: int | str) -> int:
        """Encode per-agent actions (indices or names), agent 0 first, as one joint index."""
        if len(actions) != self.n_agents:
            raise InvalidStateError(
                f"expected {self.n_agents} actions (one per agent), got {len(actions)}: {actions!r}"
            )
        joint = 0
        for a in actions:
            joint = joint * self.n_actions + self.action_index(a)
        return joint

    def split_joint(self, joint: int) -> tuple[int, ...]:
        """Decode a joint index into per-agent action indices, agent 0 first."""
        self.check_joint(joint)
        out = []
        for _ in range(self.n_agents):
            out.append(joint % self.n_actions)
            joint //= self.n_actions
        return tuple(reversed(out))

    def action_index(self, action: int | str) -> int:
        if isinstance(action, str):
            name = action.strip().upper()
            if name not in self.action_names:
                raise InvalidStateError(
                    f"unknown action {action!r}: expected one of {', '.join(self.action_names)}"
                )
            return self.action_names.index(name)
        if isinstance(action, bool) or not isinstance(action, int | np.integer):
            raise InvalidStateError(
                f"action {action!r} must be an index 0..{self.n_actions - 1} or one of "
                f"{', '.join(self.action_names)}"
            )
        if not 0 <= int(action) < self.n_actions:
            raise InvalidStateError(
                f"action index {action!r} out of range: expected 0..{self.n_actions - 1}"
            )
        return int(action)

    def feasible_actions(self, s: int) -> list[int]:
        """Actions an agent can sensibly take in ``s`` (all of them unless a domain says)."""
        self.check_state(s)
        return list(range(self.n_actions))

    def check_state(self, s: int) -> int:
        if not 0 <= int(s) < self.n_states:
            raise InvalidStateError(f"state {s!r} out of range: expected 0..{self.n_states - 1}")
        return int(s)

    def check_joint(self, joint: int) -> int:
        if not 0 <= int(joint) < self.n_joint:
            raise InvalidStateError(
                f"joint action {joint!r} out of range: expected 0..{self.n_joint - 1}"
            )
        return int(joint)

    # -- start distributions -----------------------------------------------------------------
    def start_states(self, mode: StartMode = "task") -> np.ndarray:
        """States an episode starts from, drawn uniformly.

        ``"task"``: the task's own initial state(s). ``"random"``: the domain's random initial
        states (:meth:`random_start_states`). A sequence of state indices: exactly those (e.g.
        the state a team is in, for the robot's test-time decision).
        """
        if not isinstance(mode, str):
            states = np.asarray(mode)
            if states.ndim != 1 or states.size == 0 or not np.issubdtype(states.dtype, np.integer):
                raise InvalidParameterError(
                    f"start states {mode!r}: expected 'task', 'random' or a non-empty list of "
                    "state indices"
                )
            for x in states:
                self.check_state(int(x))
            return states.astype(np.int64)
        if mode == "task":
            return np.asarray(self.initial_states(), dtype=np.int64)
        if mode == "random":
            return self.random_start_states()
        raise InvalidParameterError(
            f"unknown start mode {mode!r}: expected one of {', '.join(START_MODES)}"
        )

    def random_start_states(self) -> np.ndarray:
        """States a "random" episode starts from: every non-goal state unless a domain says."""
        return np.flatnonzero(~self.goal_mask()).astype(np.int64)

    def goal_mask(self) -> np.ndarray:
        """Boolean array over states: True where the state is a goal (terminal)."""
        return np.array([self.is_goal(s) for s in range(self.n_states)], dtype=bool)

    # -- what subclasses provide -------------------------------------------------------------
    @property
    @abstractmethod
    def kernel_kind(self) -> int:
        """Which compiled sampler implements this domain."""

    @abstractmethod
    def kernel_params(self) -> tuple[np.ndarray, np.ndarray]:
        """``(float64 params, int64 table)`` handed to the compiled sampler."""

    @abstractmethod
    def initial_states(self) -> list[int]:
        """The task's initial state(s)."""

    @abstractmethod
    def is_goal(self, s: int) -> bool:
        """True if ``s`` is a goal state (the episode ends on reaching it)."""

    @abstractmethod
    def transition_distribution(self, s: int, joint: int) -> dict[int, tuple[float, float]]:
        """Exact ``{s': (probability, reward)}`` for one state and joint action.

        The reward is a function of ``(s, joint, s')``; the probabilities sum to one.
        """

    @property
    @abstractmethod
    def state_radices(self) -> tuple[int, ...]:
        """The mixed radices of a state's code, most significant digit first (RBDist's
        encoding: each digit one-hot)."""

    def _feature_radices(self) -> np.ndarray:
        """The radices of a ⟨s, a, s'⟩ code's digits: s's, one per agent's action, s''s."""
        sr = np.asarray(self.state_radices, dtype=np.int64)
        return np.concatenate([sr, np.full(self.n_agents, self.n_actions, np.int64), sr])

    @property
    def n_transition_features(self) -> int:
        """Units of :meth:`transition_features`' rows."""
        return int(self._feature_radices().sum())

    def transition_actives(self, s: np.ndarray, joint: np.ndarray, s2: np.ndarray) -> np.ndarray:
        """The units on in each row of :meth:`transition_features`, ascending: one per digit
        (an int32 array, samples × digits)."""
        codes = [np.asarray(x, dtype=np.int64).reshape(-1) for x in (s, joint, s2)]
        if not codes[0].shape == codes[1].shape == codes[2].shape:
            raise InvalidParameterError(
                f"s, joint and s2 must have one value per sample: got shapes "
                f"{', '.join(str(c.shape) for c in codes)}"
            )
        radices = self._feature_radices()
        k = len(self.state_radices)
        out = np.empty((codes[0].shape[0], radices.size), dtype=np.int32)
        _digit_units(np.stack(codes, axis=1), radices, np.array([k, self.n_agents, k]), out)
        return out

    def transition_features(self, s: np.ndarray, joint: np.ndarray, s2: np.ndarray) -> np.ndarray:
        """Binary (0/1 float) encodings of ⟨s, a, s'⟩ samples, one row per sample (RBDist): the
        digits of s (:attr:`state_radices`), of the joint action (one per agent) and of s',
        each one-hot, concatenated."""
        act = self.transition_actives(s, joint, s2)
        out = np.zeros((act.shape[0], self.n_transition_features))
        np.put_along_axis(out, act, 1.0, axis=1)
        return out

    @abstractmethod
    def describe(self) -> dict:
        """JSON-ready description of the task (domain and every parameter)."""

    @abstractmethod
    def task_label(self) -> str:
        """Short label such as ``[7,3]`` or ``goal (4,6)``."""

    def step(self, s: int, joint: int, rng: np.random.Generator) -> tuple[int, float, bool]:
        """Sample one transition in plain Python from the exact distribution (slow; for tests)."""
        dist = self.transition_distribution(self.check_state(s), self.check_joint(joint))
        nexts = list(dist)
        probs = np.array([dist[n][0] for n in nexts])
        s2 = nexts[int(rng.choice(len(nexts), p=probs / probs.sum()))]
        return s2, dist[s2][1], self.is_goal(s2)


@njit
def _digit_units(codes, radices, n_digits, out):
    """out[i, d] ← the unit of digit d's one-hot: the radices before d plus the digit, for the
    mixed-radix digits (most significant first) of codes[i, 0], codes[i, 1], … (value k's
    ``n_digits[k]`` digits take the next radices)."""
    n_d = radices.shape[0]
    offset = np.zeros(n_d, dtype=np.int64)
    for d in range(1, n_d):
        offset[d] = offset[d - 1] + radices[d - 1]
    for i in range(codes.shape[0]):
        end = 0
        for k in range(codes.shape[1]):
            x = codes[i, k]
            end += n_digits[k]
            for d in range(end - 1, end - 1 - n_digits[k], -1):
                out[i, d] = offset[d] + x % radices[d]
                x //= radices[d]
