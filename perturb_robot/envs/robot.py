"""The robot's side of a team task as a Gymnasium environment, with one of the simulated partners
of §6.2.1 (rational, semi-rational, random, noisy-rational) as the fixed human teammate.

The partner is the project's own :class:`~perturb_robot.team.partners.Partner`: it sees a
:class:`~perturb_robot.team.partners.Turn` with its value matrix Q(s, a_h, a_r) and plays the
human side of Fig. 9. Its values are ``partner_values`` (a joint Q-table, e.g. a library entry),
or by default ``partner_episodes`` of the project's Q-learning on the task itself — the paper's
"optimal actions based on the value function".

Without communication the robot's action is its task action a_r (``Discrete``); the robot tells
the partner what it does and the partner chooses a_h given it (Fig. 9's update, line 6), then the
MDP steps. With ``communication=True`` the whole exchange runs (:mod:`.dialogue`): initiation
alternates, the robot opens the first step; the robot's action is ``(own, hint)`` and the
observation shows what the partner said (``"messages"``). On a step the partner opens, its opening
is already in the observation and the robot's action is its reply; a rejected robot suggestion
asks the robot to revise (``on_reject="best_response"``) before the MDP steps, and that
environment step has reward 0.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, cast

import gymnasium
import numpy as np
from gymnasium import spaces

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
from perturb_robot.errors import InvalidParameterError, InvalidStateError, check_positive_int
from perturb_robot.learning.q_learning import check_q, q_learning
from perturb_robot.team.partners import Partner, Turn, make_partner
from perturb_robot.team.protocol import Message, joint_values

#: Q-learning episodes that give the default partner its values.
PARTNER_EPISODES = 50_000


class RobotEnv(gymnasium.Env):
    """The robot's side of ``mdp`` with a fixed simulated partner.

    Args:
        mdp: a two-agent team task.
        partner: a partner type (``"rational"``, ``"semi-rational"``, ``"random"``,
            ``"noisy-rational"``) or a :class:`Partner`; ``partner_options`` go to its class.
        partner_values: the partner's joint Q (n_states × n_joint); default: Q-learning on
            ``mdp`` for ``partner_episodes`` episodes from random starts, seed ``partner_seed``.
        communication, horizon, start_mode, on_reject, render_mode: as for
            :class:`~perturb_robot.envs.team.TeamParallelEnv`.
    """

    metadata: dict[str, Any] = {"render_modes": ["ansi"], "render_fps": 4}  # noqa: RUF012 (as Env)

    def __init__(
        self,
        mdp: TeamMDP,
        *,
        partner: str | Partner = "rational",
        partner_options: dict | None = None,
        partner_values: np.ndarray | None = None,
        partner_episodes: int = PARTNER_EPISODES,
        partner_seed: int = 0,
        communication: bool = False,
        horizon: int = HORIZON,
        start_mode="task",
        on_reject: str = "best_response",
        render_mode: str | None = None,
    ) -> None:
        self.mdp = check_mdp(mdp)
        if mdp.n_agents != 2:
            raise InvalidParameterError(
                f"the robot's environment needs a two-agent task, this one has {mdp.n_agents}"
            )
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise InvalidParameterError(f"render_mode={render_mode!r}: expected None or 'ansi'")
        self.render_mode = render_mode
        if isinstance(partner, Partner):
            if partner_options:
                raise InvalidParameterError(
                    "partner_options apply to a partner type, not an instance"
                )
            self.partner = partner
        else:
            self.partner = make_partner(partner, **(partner_options or {}))
        if partner_values is None:
            episodes = check_positive_int("partner_episodes", partner_episodes)
            partner_values = q_learning(mdp, episodes, start="random", seed=partner_seed).Q
        self.partner_values = check_q(mdp, partner_values, "partner_values")
        self.communication = bool(communication)
        self.episode = Episode(mdp, horizon=horizon, start_mode=start_mode)
        self.dialogue = Dialogue(mdp.n_actions, on_reject=on_reject)
        n = mdp.n_actions
        if self.communication:
            obs = {"observation": state_space(mdp), **dialogue_spaces(n)}
            del obs["speaking"]  # the robot speaks at every step of this environment
            self.observation_space = spaces.Dict(obs)
            self.action_space = speaker_action_space(n)
        else:
            self.observation_space = state_space(mdp)
            self.action_space = spaces.Discrete(n)

    # -- the partner ----------------------------------------------------------------------------
    def _turn(self) -> Turn:
        s, n = self.episode.state, self.mdp.n_actions
        feasible = self.mdp.feasible_actions(s)
        q = joint_values(self.partner_values, s, n)
        return Turn(s, q, feasible, feasible, self.np_random, self.mdp.action_names)

    def _partner_says(self) -> Message:
        """The partner's message in the current phase (its opening or its reply)."""
        turn, d = self._turn(), self.dialogue
        if d.phase == "open":
            msg = self.partner.initiate(turn)
        elif d.messages[0].type == "suggest":
            msg = self.partner.respond(turn, d.messages[0])
        else:
            a_h = self.partner.choose(turn, cast(int, d.messages[0].robot_action))
            msg = None if a_h is None else Message("human", "update", int(a_h))
        if msg is None:
            raise InvalidStateError(f"the partner {self.partner.kind!r} gave no answer")
        return msg

    # -- episode --------------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self.episode.reset(self.np_random, (options or {}).get("state"))
        self.dialogue.begin("robot")
        return self._observation(), self._info(None)

    def step(self, action):
        ep = self.episode
        if ep.over:
            raise InvalidStateError("the episode is over: call reset() before step()")
        if not self.action_space.contains(as_action(action)):
            raise InvalidStateError(f"action {action!r} is not in {self.action_space}")
        if self.communication:
            own, hint = (int(x) for x in np.asarray(action).ravel())
            d = self.dialogue
            joint = d.receive(d.utter(own, hint))
            if joint is None and d.speaker == "human":
                joint = d.receive(self._partner_says())
            if joint is None:  # the robot revises
                return self._observation(), 0.0, False, False, self._info(None)
            a_h, a_r = joint
        else:
            a_r = int(action)
            chosen = self.partner.choose(self._turn(), a_r)
            if chosen is None:
                raise InvalidStateError(f"the partner {self.partner.kind!r} gave no answer")
            a_h = chosen
        messages = self._messages(a_h, a_r)
        _, r, done = ep.step(self.mdp.joint_action(int(a_h), a_r), draw_seed(self.np_random))
        if self.communication and not ep.over:
            self.dialogue.next_step()
            if self.dialogue.initiator == "human":
                self.dialogue.receive(self._partner_says())
        info = self._info((int(a_h), int(a_r)))
        info["messages"] = messages
        return self._observation(), r, done, ep.truncated, info

    def _messages(self, a_h: int, a_r: int) -> list[dict]:
        names = self.mdp.action_names
        if self.communication:
            return [m.to_dict(names) for m in self.dialogue.messages]
        said = [Message("robot", "update", None, a_r), Message("human", "update", int(a_h))]
        return [m.to_dict(names) for m in said]

    def _observation(self):
        s = state_observation(self.mdp, self.episode.state)
        if not self.communication:
            return s
        obs = {"observation": s, **self.dialogue.observation("robot")}
        del obs["speaking"]
        return obs

    def _info(self, joint) -> dict:
        info: dict = {"state": self.episode.state, "t": self.episode.t}
        if joint is not None:
            info["human_action"], info["robot_action"] = joint
        return info

    def render(self) -> str | None:
        if self.render_mode is None:
            gymnasium.logger.warn("render() without a render_mode: pass render_mode='ansi'")
            return None
        return f"t={self.episode.t}\n{render_state(self.mdp, self.episode.state)}"


def robot_env(
    domain: str = "fire",
    *,
    wind: float | None = None,
    dryness: float | None = None,
    goal: Sequence[int] | None = None,
    partner: str | Partner = "rational",
    partner_options: dict | None = None,
    partner_values: np.ndarray | None = None,
    partner_episodes: int = PARTNER_EPISODES,
    partner_seed: int = 0,
    communication: bool = False,
    horizon: int = HORIZON,
    start_mode="task",
    on_reject: str = "best_response",
    render_mode: str | None = None,
    **task_options,
) -> RobotEnv:
    """The fire task (``wind``, ``dryness``) or the GridWorld (``goal``) from the robot's side;
    the other options as :class:`RobotEnv`'s, ``task_options`` go to the task."""
    mdp = make_mdp(domain, wind=wind, dryness=dryness, goal=goal, **task_options)
    return RobotEnv(
        mdp,
        partner=partner,
        partner_options=partner_options,
        partner_values=partner_values,
        partner_episodes=partner_episodes,
        partner_seed=partner_seed,
        communication=communication,
        horizon=horizon,
        start_mode=start_mode,
        on_reject=on_reject,
        render_mode=render_mode,
    )
