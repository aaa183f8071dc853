"""The robot's side as a Gymnasium environment with each simulated partner: Gymnasium's own
checker, the partner's choice rule, Fig. 9's exchange, seeding and the MDP's transitions."""

from __future__ import annotations

import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from perturb_robot.domains import FireTask, GridTask
from perturb_robot.domains.fire import decode_fire, encode_fire
from perturb_robot.envs import GYM_IDS, RobotEnv, robot_env
from perturb_robot.envs.dialogue import TYPE_CODES
from perturb_robot.errors import InvalidParameterError, InvalidStateError
from perturb_robot.learning.q_learning import q_learning
from perturb_robot.team.partners import PARTNER_TYPES, RationalPartner, Turn
from perturb_robot.team.protocol import joint_values

EPISODES = 3000  # the partner's own Q-learning: enough to give it preferences, and quick


@pytest.fixture(scope="module")
def fire_values():
    return q_learning(FireTask(), EPISODES, start="random", seed=0).Q


@pytest.fixture(autouse=True)
def _quiet():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # e.g. "no spec" from check_env
        yield


@pytest.mark.parametrize("communication", [False, True])
@pytest.mark.parametrize("partner", PARTNER_TYPES)
def test_check_env_fire(partner, communication, fire_values):
    check_env(RobotEnv(FireTask(), partner=partner, partner_values=fire_values,
                       communication=communication))  # fmt: skip


@pytest.mark.parametrize("communication", [False, True])
def test_check_env_grid(communication):
    check_env(robot_env("grid", goal=(0, 9), partner="noisy-rational", partner_episodes=EPISODES,
                        communication=communication))  # fmt: skip


@pytest.mark.parametrize("domain", sorted(GYM_IDS))
def test_registered_with_gymnasium(domain):
    e = gymnasium.make(GYM_IDS[domain], partner="semi-rational", partner_episodes=EPISODES)
    check_env(e.unwrapped)  # with a spec, the checker also renders every declared mode
    assert e.unwrapped.mdp.domain == domain


def test_default_partner_values_are_q_learning_on_the_task():
    e = robot_env(wind=2, dryness=9, partner_episodes=500, partner_seed=4)
    ref = q_learning(FireTask(2, 9), 500, start="random", seed=4).Q
    np.testing.assert_array_equal(e.partner_values, ref)


def test_rational_partner_best_responds_to_the_robot(fire_values):
    """Without messages the robot's action is announced (Fig. 9's update) and the partner picks
    by its rule: the rational one, argmax over its feasible a_h of Q(s, a_h, a_r)."""
    e = RobotEnv(FireTask(5, 5), partner="rational", partner_values=fire_values)
    _, info = e.reset(seed=5)
    rng = np.random.default_rng(0)
    seen = 0
    for _ in range(40):
        s = info["state"]
        a_r = int(rng.integers(6))
        _, _, term, trunc, info = e.step(a_r)
        q = joint_values(fire_values, s, 6)
        turn = Turn(s, q, e.mdp.feasible_actions(s), e.mdp.feasible_actions(s), rng)
        assert info["human_action"] in RationalPartner().candidates(turn, a_r)
        assert info["robot_action"] == a_r
        assert [m["type"] for m in info["messages"]] == ["update", "update"]
        seen += 1
        if term or trunc:
            _obs, info = e.reset()
    assert seen == 40


def test_transitions_are_the_mdps(fire_values):
    mdp = FireTask(5, 5)
    e = RobotEnv(mdp, partner="random", partner_values=fire_values)
    s = encode_fire((1, 3, 0, 2, 3))
    e.reset(seed=1)
    for _ in range(300):
        e.reset(options={"state": s})
        obs, r, *_, info = e.step(2)
        dist = mdp.transition_distribution(s, mdp.joint_action(info["human_action"], 2))
        assert info["state"] in dist and r == pytest.approx(dist[info["state"]][1])
        assert obs.tolist() == list(decode_fire(info["state"]))


def _rollout(e, seed, n=80):
    e.reset(seed=seed)
    e.action_space.seed(seed)
    out = []
    for _ in range(n):
        _obs, r, term, trunc, info = e.step(e.action_space.sample())
        out.append((info["state"], r, term, trunc, info.get("human_action")))
        if term or trunc:
            e.reset()
    return out


@pytest.mark.parametrize("partner", PARTNER_TYPES)
@pytest.mark.parametrize("communication", [False, True])
def test_same_seed_same_trajectory(partner, communication, fire_values):
    def make():
        return RobotEnv(FireTask(7, 3), partner=partner, partner_values=fire_values,
                        communication=communication, start_mode="random")  # fmt: skip

    assert _rollout(make(), 3) == _rollout(make(), 3)
    assert _rollout(make(), 3) != _rollout(make(), 4)


def test_communication_partner_opens_every_other_step(fire_values):
    e = RobotEnv(FireTask(), partner="semi-rational", partner_values=fire_values,
                 communication=True)  # fmt: skip
    obs, _ = e.reset(seed=2)
    assert (obs["phase"], obs["initiator"]) == (0, 0) and not obs["messages"].any()
    obs, _, _, _, info = e.step(np.array([1, 0]))  # robot: update B
    assert [m["sender"] for m in info["messages"]] == ["robot", "human"]
    assert info["robot_action"] == 1
    # now the partner has opened: its message is in the observation, the robot replies
    assert (obs["phase"], obs["initiator"]) == (1, 1)
    opening = obs["messages"][0]
    assert opening[0] in (TYPE_CODES["suggest"], TYPE_CODES["update"])
    if opening[0] == TYPE_CODES["suggest"]:
        a_h, a_r = opening[1] - 1, opening[2] - 1
        *_, info = e.step(np.array([a_r, 0]))  # take the suggested action: accept
        assert [m["type"] for m in info["messages"]] == ["suggest", "accept"]
        assert (info["human_action"], info["robot_action"]) == (a_h, a_r)
    else:
        a_h = opening[1] - 1
        obs, _r, *_, info = e.step(np.array([3, 0]))
        assert (info["human_action"], info["robot_action"]) == (a_h, 3)


def test_rejected_suggestion_asks_the_robot_to_revise(fire_values):
    """A random partner accepts half the time: find a rejection and see the revise step."""
    e = RobotEnv(FireTask(), partner="random", partner_values=fire_values, communication=True)
    e.reset(seed=0)
    for _ in range(200):
        t = e.episode.t
        if e.dialogue.initiator != "robot" or e.dialogue.phase != "open":
            obs, r, term, trunc, info = e.step(np.array([0, 0]))
        else:
            obs, r, term, trunc, info = e.step(np.array([0, 1 + 1]))  # suggest human B, robot A
            if obs["phase"] == 2:  # rejected: revise
                assert r == 0.0 and e.episode.t == t
                assert obs["messages"][1][0] == TYPE_CODES["reject"]
                named = obs["messages"][1][1] - 1
                obs, r, term, trunc, info = e.step(np.array([4, 0]))
                assert (info["human_action"], info["robot_action"]) == (named, 4)
                assert [m["type"] for m in info["messages"]] == ["suggest", "reject", "update"]
                return
        if term or trunc:
            e.reset()
    pytest.fail("the random partner never rejected in 200 steps")


def test_bad_input_is_refused(fire_values):
    with pytest.raises(InvalidParameterError, match="partner_values has shape"):
        RobotEnv(FireTask(), partner_values=np.zeros((3, 3)))
    with pytest.raises(InvalidParameterError, match="unknown partner"):
        RobotEnv(FireTask(), partner="telepathic", partner_values=fire_values)
    with pytest.raises(InvalidParameterError, match="two-agent"):
        RobotEnv(FireTask(n_agents=3), partner_values=np.zeros((3125, 216)))
    e = RobotEnv(FireTask(), partner_values=fire_values)
    e.reset(seed=0)
    for bad in (6, -1, "A"):
        with pytest.raises(InvalidStateError, match="not in"):
            e.step(bad)
    assert e.episode.t == 0


def test_partner_options_reach_the_partner():
    e = robot_env("grid", partner="noisy-rational", partner_options={"beta": 0.5},
                  partner_episodes=200)  # fmt: skip
    assert e.partner.beta == 0.5 and isinstance(e.mdp, GridTask)
