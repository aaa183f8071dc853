"""The team MDPs as PettingZoo environments: PettingZoo's own checkers, seeding, the MDP as the
authority on transitions, the options, and Fig. 9's exchange in the spaces."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from pettingzoo.test import api_test, parallel_api_test, parallel_seed_test, seed_test
from pettingzoo.utils.wrappers import OrderEnforcingWrapper

from perturb_robot.domains import FireTask, GridTask
from perturb_robot.domains.fire import encode_fire
from perturb_robot.envs import TeamParallelEnv, env, parallel_env
from perturb_robot.envs.dialogue import TYPE_CODES
from perturb_robot.errors import InvalidParameterError, InvalidStateError

CONFIGS = [
    {"domain": "fire"},
    {"domain": "fire", "wind": 7, "dryness": 3, "communication": True},
    {"domain": "grid", "goal": (4, 6)},
    {"domain": "grid", "communication": True, "on_reject": "keep"},
]


def _ids(kw):
    return ",".join(f"{k}={v}" for k, v in kw.items())


@pytest.fixture(autouse=True)
def _quiet():
    # PettingZoo's checkers warn about our agent names ("human", "robot", as the paper's) and
    # about MultiDiscrete actions; neither is an error.
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        yield


@pytest.mark.parametrize("kw", CONFIGS, ids=_ids)
def test_pettingzoo_checkers(kw):
    parallel_api_test(parallel_env(**kw), num_cycles=200)
    api_test(env(**kw), num_cycles=200)
    parallel_seed_test(lambda: parallel_env(**kw), num_cycles=100)
    seed_test(lambda: env(**kw), num_cycles=100)


def test_aec_form_is_pettingzoos_conversion():
    aec = env(domain="fire")
    assert isinstance(aec, OrderEnforcingWrapper)
    assert isinstance(aec.unwrapped, TeamParallelEnv)
    aec.reset(seed=3)
    assert aec.agents == ["human", "robot"]


def _rollout(e, seed, n=60):
    e.reset(seed=seed)
    for agent in e.possible_agents:
        e.action_space(agent).seed(seed)
    out = [e.state().tolist()]
    for _ in range(n):
        if not e.agents:
            e.reset()
        acts = {a: e.action_space(a).sample() for a in e.agents}
        _, rew, term, trunc, _ = e.step(acts)
        out.append((e.state().tolist(), rew.get("robot"), term.get("robot"), trunc.get("robot")))
    return out


@pytest.mark.parametrize("kw", CONFIGS, ids=_ids)
def test_same_seed_same_trajectory(kw):
    a = _rollout(parallel_env(**kw, start_mode="random"), 11)
    b = _rollout(parallel_env(**kw, start_mode="random"), 11)
    c = _rollout(parallel_env(**kw, start_mode="random"), 12)
    assert a == b
    assert a != c


def test_transitions_are_the_mdps():
    """Sampled next states and rewards follow the MDP's exact distribution."""
    mdp = FireTask(5, 5)
    e = TeamParallelEnv(mdp)
    s = encode_fire((1, 3, 0, 2, 3))
    dist = mdp.transition_distribution(s, mdp.joint_action("B", "E"))
    counts: dict[int, int] = {}
    e.reset(seed=0)
    n = 3000
    for _ in range(n):
        e.reset(options={"state": s})
        _, rew, *_ = e.step({"human": 1, "robot": 4})
        s2 = e.episode.state
        assert s2 in dist, f"next state {s2} has probability 0 under the MDP"
        assert rew["human"] == rew["robot"] == pytest.approx(dist[s2][1])
        counts[s2] = counts.get(s2, 0) + 1
    tv = 0.5 * sum(abs(counts.get(k, 0) / n - p) for k, (p, _) in dist.items())
    assert tv < 0.06, f"total variation {tv:.3f} from the exact distribution"


def test_grid_collects_tokens_once_per_episode():
    """The sampler's episode memory (collected tokens) is cleared with each episode."""
    mdp = GridTask((9, 9), tokens=[(1, 3)], pits=[], p_intended=1.0)
    e = TeamParallelEnv(mdp)
    e.reset(seed=0)
    above = mdp.encode((0, 3), (0, 3))
    down, up = 1, 0
    for _ in range(2):
        e.reset(options={"state": above})
        got = [e.step({"human": a, "robot": a})[1]["robot"] for a in (down, up, down)]
        assert got == [-1 + 5, -1, -1]  # together +5, once per episode


def test_options_reach_the_task():
    assert parallel_env(wind=7, dryness=3).mdp.task_key() == [7.0, 3.0]
    assert parallel_env(domain="grid", goal=(4, 6)).mdp.goal == (4, 6)
    assert parallel_env(domain="fire", initial=(3, 3, 3, 3, 3)).state().tolist() == [3] * 5
    e = parallel_env(horizon=3)
    e.reset(seed=0)
    for _ in range(3):
        _, _, term, trunc, _ = e.step({"human": 5, "robot": 5})
    assert trunc == {"human": True, "robot": True} or all(term.values())
    assert e.agents == []
    with pytest.raises(InvalidParameterError, match="goal"):
        parallel_env(domain="fire", goal=(1, 1))
    with pytest.raises(InvalidParameterError, match="wind"):
        parallel_env(domain="grid", wind=3)
    with pytest.raises(InvalidParameterError, match="domain"):
        parallel_env(domain="chess")
    with pytest.raises(InvalidParameterError, match="two agents"):
        TeamParallelEnv(FireTask(n_agents=3), communication=True)


def test_three_agents_without_communication():
    e = TeamParallelEnv(FireTask(n_agents=3))
    assert e.possible_agents == ["agent0", "agent1", "agent2"]
    parallel_api_test(e, num_cycles=50)


def test_bad_input_is_refused():
    e = parallel_env()
    with pytest.raises(InvalidStateError, match="reset"):
        e.step({"human": 0, "robot": 0})
    e.reset(seed=0)
    with pytest.raises(InvalidStateError, match="not in its action space"):
        e.step({"human": 6, "robot": 0})
    with pytest.raises(InvalidStateError, match="no action for robot"):
        e.step({"human": 0})
    with pytest.raises(InvalidStateError, match="unknown agents"):
        e.step({"human": 0, "robot": 0, "dog": 1})
    with pytest.raises(InvalidParameterError, match="unknown agent"):
        e.action_space("dog")
    with pytest.raises(InvalidStateError, match="goal"):
        e.reset(options={"state": 0})
    assert e.episode.t == 0  # nothing stepped


def test_render_ansi():
    e = parallel_env(render_mode="ansi")
    e.reset(seed=0)
    assert "A:low" in e.render() and "B:high" in e.render()
    g = parallel_env(domain="grid", render_mode="ansi")
    g.reset(seed=0)
    assert "G" in g.render() and "H" in g.render()


# -- Fig. 9 in the spaces -------------------------------------------------------------------------
def _talk(e, speaker, own, hint=0):
    listener = "human" if speaker == "robot" else "robot"
    return e.step({speaker: np.array([own, hint]), listener: np.array([0, 0])})


def test_robot_suggests_human_accepts():
    e = parallel_env(communication=True)
    obs, _ = e.reset(seed=0)
    o = obs["robot"]
    assert (o["phase"], o["initiator"], o["speaking"]) == (0, 0, 1)
    assert obs["human"]["speaking"] == 0 and not o["messages"].any()
    obs, rew, *_ = _talk(e, "robot", 0, 1 + 0)  # suggest: human A, robot A
    assert rew == {"human": 0.0, "robot": 0.0} and e.episode.t == 0
    h = obs["human"]
    assert (h["phase"], h["speaking"]) == (1, 1)
    assert h["messages"][0].tolist() == [TYPE_CODES["suggest"], 1, 1]
    obs, rew, _, _, info = _talk(e, "human", 0)  # own == suggested: accept
    assert info["robot"]["joint_action"] == [0, 0] and e.episode.t == 1
    assert [m["type"] for m in info["robot"]["messages"]] == ["suggest", "accept"]
    assert rew["robot"] < 0
    # the next step: the human opens
    o = obs["human"]
    assert (o["phase"], o["initiator"], o["speaking"]) == (0, 1, 1) and not o["messages"].any()


def test_updates_both_ways():
    e = parallel_env(communication=True)
    e.reset(seed=0)
    _talk(e, "robot", 3)  # robot: update D
    _, _, _, _, info = _talk(e, "human", 1, 4)  # human: update B (its hint is not used)
    assert info["human"]["joint_action"] == [1, 3]
    assert [m["type"] for m in info["human"]["messages"]] == ["update", "update"]


def test_rejected_robot_revises_or_keeps():
    e = parallel_env(communication=True)
    e.reset(seed=0)
    _talk(e, "robot", 3, 1 + 2)  # suggest human C, robot D
    obs, *_ = _talk(e, "human", 4)  # reject, naming E
    r = obs["robot"]
    assert (r["phase"], r["speaking"]) == (2, 1) and e.episode.t == 0
    assert r["messages"][1].tolist() == [TYPE_CODES["reject"], 5, 0]
    _, _, _, _, info = _talk(e, "robot", 4)  # the robot's best response: E with the human
    assert info["robot"]["joint_action"] == [4, 4]
    assert [m["type"] for m in info["robot"]["messages"]] == ["suggest", "reject", "update"]

    k = parallel_env(communication=True, on_reject="keep")
    k.reset(seed=0)
    _talk(k, "robot", 3, 1 + 2)
    _, _, _, _, info = _talk(k, "human", 4)
    assert info["robot"]["joint_action"] == [4, 3]  # the robot keeps D


def test_human_suggestion_rejected_human_keeps():
    e = parallel_env(communication=True)
    e.reset(seed=0)
    _talk(e, "robot", 0)
    _talk(e, "human", 0)  # first step done; the human opens the second
    _talk(e, "human", 1, 1 + 1)  # human suggests: human B, robot B
    _, _, _, _, info = _talk(e, "robot", 3)  # reject, naming D
    assert info["robot"]["joint_action"] == [1, 3]  # Fig. 9 line 13: the human keeps a*_h
    assert e.dialogue.initiator == "robot"


def test_listener_action_must_still_be_valid():
    e = parallel_env(communication=True)
    e.reset(seed=0)
    with pytest.raises(InvalidStateError, match="action space"):
        e.step({"robot": np.array([0, 0]), "human": np.array([9, 0])})
    with pytest.raises(InvalidStateError, match="robot, whose turn"):
        e.step({"human": np.array([0, 0])})
