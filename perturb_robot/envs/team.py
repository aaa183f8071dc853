"""The team MDPs as PettingZoo environments: :class:`TeamParallelEnv` (``parallel_env``) and its AEC
form (``env``, PettingZoo's own ``parallel_to_aec``).

Agents are the MDP's ``"human"`` and ``"robot"`` (with more agents, ``agent0`` …). The team shares
one reward: every agent receives the MDP's reward of each transition (the fire task's −10 per
step, −intensity, −100 per house burned; the GridWorld's −1, tokens, pits and +20 at the goal).
An episode ends at a goal (termination) or after ``horizon`` MDP steps (truncation; H = 30).

Without communication an agent's action is its task action (``Discrete``: fire A–E, WAIT; grid
UP, DOWN, LEFT, RIGHT, WAIT), all agents act at once and each environment step is one MDP step.
With ``communication=True`` the exchange of Fig. 9 runs first (:mod:`.dialogue`): every
environment step one teammate speaks — the initiator opens, the other replies, a rejected robot
may revise — and the MDP steps when the exchange has fixed the joint action. An action is then
``(own, hint)`` (``MultiDiscrete``), and the observation a ``Dict`` of the state
(``"observation"``) with the exchange so far (``"phase"``, ``"initiator"``, ``"speaking"``,
``"messages"``). The agent who does not speak listens: its action is not used. Rewards arrive on
the step the MDP moves (0 on the others).

``infos[agent]`` carries the MDP state index, the step count and, after an MDP step, the joint
action taken and the exchange's messages as plain English.
"""

from __future__ import annotations

import copy
import functools
from collections.abc import Sequence
from typing import ClassVar

import gymnasium
import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from pettingzoo import AECEnv, ParallelEnv
from pettingzoo.utils.conversions import parallel_to_aec

from perturb_robot.domains import TeamMDP
from perturb_robot.envs.dialogue import Dialogue, dialogue_spaces, speaker_action_space
from perturb_robot.envs.episode import (
    HORIZON,
    Episode,
    as_action,
    check_mdp,
    draw_seed,
    make_mdp,
    render_state,
    state_observation,
    state_space,
)
from perturb_robot.errors import InvalidParameterError, InvalidStateError

RENDER_MODES = ("ansi",)


class TeamParallelEnv(ParallelEnv):
    """A team MDP as a PettingZoo ``ParallelEnv``.

    Args:
        mdp: the task (:class:`~perturb_robot.domains.FireTask`, :class:`GridTask`).
        communication: run Fig. 9's exchange before each MDP step (two agents only).
        horizon: most MDP steps per episode.
        start_mode: where episodes start (``"task"``, ``"random"`` or a list of state indices).
        on_reject: after the robot's suggestion is rejected, ``"best_response"`` (the robot names
            its action again) or ``"keep"`` (it keeps its suggested action).
        render_mode: None or ``"ansi"``.

    ``reset(options={"state": s})`` starts the episode at the state index ``s``; other option
    keys are ignored, as Gymnasium's environments do.
    """

    metadata: ClassVar[dict] = {
        "name": "perturb_robot_team_v0",
        "render_modes": list(RENDER_MODES),
        "is_parallelizable": True,
        "render_fps": 4,
    }

    def __init__(
        self,
        mdp: TeamMDP,
        *,
        communication: bool = False,
        horizon: int = HORIZON,
        start_mode="task",
        on_reject: str = "best_response",
        render_mode: str | None = None,
    ) -> None:
        self.mdp = check_mdp(mdp)
        if communication and mdp.n_agents != 2:
            raise InvalidParameterError(
                f"communication needs two agents (human and robot), the task has {mdp.n_agents}"
            )
        if render_mode is not None and render_mode not in RENDER_MODES:
            raise InvalidParameterError(
                f"render_mode={render_mode!r}: expected None or one of {', '.join(RENDER_MODES)}"
            )
        self.render_mode = render_mode
        self.communication = bool(communication)
        self.episode = Episode(mdp, horizon=horizon, start_mode=start_mode)
        self.dialogue = Dialogue(mdp.n_actions, on_reject=on_reject)
        self.possible_agents = list(mdp.agent_names)
        self.agents: list[str] = []
        self.np_random, self.np_random_seed = seeding.np_random()
        n = mdp.n_actions
        obs: spaces.Space
        act: spaces.Space
        if self.communication:
            obs = spaces.Dict({"observation": state_space(mdp), **dialogue_spaces(n)})
            act = speaker_action_space(n)
        else:
            obs, act = state_space(mdp), spaces.Discrete(n)
        # One space object per agent, built once (PettingZoo's seeding relies on it).
        self._obs_spaces = {a: obs if i == 0 else _copy(obs) for i, a in
                            enumerate(self.possible_agents)}  # fmt: skip
        self._act_spaces = {a: act if i == 0 else _copy(act) for i, a in
                            enumerate(self.possible_agents)}  # fmt: skip
        self.last_exchange: list[dict] = []

    def observation_space(self, agent: str) -> spaces.Space:
        return self._obs_spaces[self._agent(agent)]

    def action_space(self, agent: str) -> spaces.Space:
        return self._act_spaces[self._agent(agent)]

    @functools.cached_property
    def state_space(self) -> spaces.Space:
        """The global state (the MDP's) as PettingZoo's ``state()`` returns it."""
        return state_space(self.mdp)

    def state(self) -> np.ndarray:
        return state_observation(self.mdp, self.episode.state)

    def _agent(self, agent: str) -> str:
        if agent not in self.possible_agents:
            raise InvalidParameterError(
                f"unknown agent {agent!r}: expected one of {', '.join(self.possible_agents)}"
            )
        return agent

    # -- episode --------------------------------------------------------------------------------
    def reset(self, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            self.np_random, self.np_random_seed = seeding.np_random(seed)
        state = (options or {}).get("state")
        self.episode.reset(self.np_random, state)
        self.dialogue.begin("robot")
        self.agents = list(self.possible_agents)
        self.last_exchange = []
        return self._observations(), self._infos(None)

    def step(self, actions: dict):
        if not self.agents:
            raise InvalidStateError("the episode is over: call reset() before step()")
        if not isinstance(actions, dict):
            raise InvalidStateError(f"actions {actions!r} must be a dict agent -> action")
        unknown = sorted(set(actions) - set(self.possible_agents))
        if unknown:
            raise InvalidStateError(
                f"actions for unknown agents {unknown}: expected {', '.join(self.agents)}"
            )
        joint = self._joint(actions)
        zero = dict.fromkeys(self.agents, 0.0)
        if joint is None:  # the exchange goes on
            no = dict.fromkeys(self.agents, False)
            return self._observations(), zero, no, dict(no), self._infos(None)
        ep = self.episode
        _, r, done = ep.step(self.mdp.joint_action(*joint), draw_seed(self.np_random))
        rewards = dict.fromkeys(self.agents, r)
        terms = dict.fromkeys(self.agents, done)
        truncs = dict.fromkeys(self.agents, ep.truncated)
        if self.communication:
            self.dialogue.next_step()
        obs, infos = self._observations(), self._infos(joint)
        if ep.over:
            self.agents = []
        return obs, rewards, terms, truncs, infos

    def _joint(self, actions: dict) -> tuple[int, ...] | None:
        """The joint action once fixed (now, or when the exchange completes)."""
        for agent, a in actions.items():
            if not self.action_space(agent).contains(as_action(a)):
                raise InvalidStateError(
                    f"action {a!r} of {agent} is not in its action space {self.action_space(agent)}"
                )
        if not self.communication:
            missing = [a for a in self.agents if a not in actions]
            if missing:
                raise InvalidStateError(f"no action for {', '.join(missing)}: every agent acts")
            return tuple(int(actions[a]) for a in self.possible_agents)
        speaker = self.dialogue.speaker
        if speaker not in actions:
            raise InvalidStateError(f"no action for {speaker}, whose turn it is to speak")
        own, hint = (int(x) for x in np.asarray(actions[speaker]).ravel())
        msg = self.dialogue.utter(own, hint)
        joint = self.dialogue.receive(msg)
        if joint is not None:
            self.last_exchange = [m.to_dict(self.mdp.action_names) for m in self.dialogue.messages]
        return joint

    def _observations(self) -> dict:
        s = state_observation(self.mdp, self.episode.state)
        if not self.communication:
            return {a: s.copy() for a in self.possible_agents}
        return {a: {"observation": s.copy(), **self.dialogue.observation(a)}
                for a in self.possible_agents}  # fmt: skip

    def _infos(self, joint) -> dict:
        info: dict = {"state": self.episode.state, "t": self.episode.t}
        if joint is not None:
            info["joint_action"] = [int(x) for x in joint]
            if self.communication:
                info["messages"] = self.last_exchange
        return {a: dict(info) for a in self.possible_agents}

    def render(self) -> str | None:
        if self.render_mode is None:
            gymnasium.logger.warn("render() without a render_mode: pass render_mode='ansi'")
            return None
        return f"t={self.episode.t}\n{render_state(self.mdp, self.episode.state)}"

    def close(self) -> None:
        """Nothing to release: the environment holds no files or windows."""

    def __str__(self) -> str:
        return f"TeamParallelEnv({self.mdp!r}, communication={self.communication})"


def _copy(space: spaces.Space) -> spaces.Space:
    return copy.deepcopy(space)


def parallel_env(
    domain: str = "fire",
    *,
    wind: float | None = None,
    dryness: float | None = None,
    goal: Sequence[int] | None = None,
    communication: bool = False,
    horizon: int = HORIZON,
    start_mode="task",
    on_reject: str = "best_response",
    render_mode: str | None = None,
    **task_options,
) -> TeamParallelEnv:
    """The fire task (``wind``, ``dryness``) or the GridWorld (``goal``) as a ``ParallelEnv``;
    ``task_options`` (``initial``, ``start`` cells, costs, …) go to the task."""
    mdp = make_mdp(domain, wind=wind, dryness=dryness, goal=goal, **task_options)
    return TeamParallelEnv(mdp, communication=communication, horizon=horizon, start_mode=start_mode,
                           on_reject=on_reject, render_mode=render_mode)  # fmt: skip


def env(**kwargs) -> AECEnv:
    """The same environment in PettingZoo's AEC form (``parallel_to_aec``)."""
    return parallel_to_aec(parallel_env(**kwargs))
