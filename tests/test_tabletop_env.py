"""The dm_env environment: specs, an episode of physics-backed steps, bad actions."""

from __future__ import annotations

import dm_env
import numpy as np
import pytest

import perturb_robot.tabletop  # noqa: F401  (headless GL)
from perturb_robot.domains import FireTask
from perturb_robot.tabletop.env import FireTableEnv


@pytest.fixture(scope="module")
def env():
    return FireTableEnv(FireTask(0, 0), horizon=4, seed=1)


def test_specs(env):
    assert env.action_spec().num_values == 36
    obs = env.reset().observation
    for k, spec in env.observation_spec().items():
        spec.validate(obs[k])


def test_an_episode_presses_and_follows_the_mdp(env):
    ts = env.reset()
    assert ts.first() and list(ts.observation["fires"]) == [1, 3, 0, 2, 3]
    steps = 0
    while not ts.last():
        fires = ts.observation["fires"]
        target = int(np.argmax(fires))  # both on the largest fire
        ts = env.step(target * 6 + target)
        steps += 1
        assert env.last_report["robot_press_registered"] is True
        assert env.last_report["human_press_registered"] is True
        lit = env.table.scene.lights.read()
        assert lit == tuple(x if 1 <= x <= 3 else 0 for x in ts.observation["fires"])
        assert ts.reward <= -10
    assert steps <= 4 and ts.discount in (0.0, 1.0)


def test_bad_action_is_refused(env):
    env.reset()
    with pytest.raises(ValueError, match="joint action 36"):
        env.step(36)


def test_is_a_dm_env(env):
    assert isinstance(env, dm_env.Environment)
