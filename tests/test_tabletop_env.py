"""The table as a dm_control task: a real ``base.Task`` on a ``mujoco.Physics`` subclass run by
``control.Environment``; presses are physics, the fire MDP decides the state."""

from __future__ import annotations

import dm_env
import numpy as np
import pytest
from absl.testing import absltest
from dm_control.mujoco import Physics
from dm_control.rl import control
from dm_control.suite import base
from dm_env import test_utils

import perturb_robot.tabletop  # noqa: F401  (headless GL)
from perturb_robot.domains import FireTask
from perturb_robot.domains.fire import decode_fire
from perturb_robot.envs.episode import Episode, draw_seed
from perturb_robot.errors import InvalidParameterError, InvalidStateError
from perturb_robot.tabletop.env import FireTableTask, TablePhysics, load
from perturb_robot.tabletop.table import SEGMENTS, FireTable


@pytest.fixture(scope="module")
def env():
    return load(FireTask(0, 0), horizon=4, seed=1)


def test_it_is_dm_control(env):
    assert isinstance(env, control.Environment) and isinstance(env, dm_env.Environment)
    assert isinstance(env.physics, TablePhysics) and isinstance(env.physics, Physics)
    assert isinstance(env.task, FireTableTask) and isinstance(env.task, base.Task)
    # the physics shares the table's MuJoCo data: the controller acts on what the task reads
    assert env.physics.data.ptr is env.physics.table.scene.data


def test_specs(env):
    assert env.action_spec().num_values == 36
    obs = env.reset().observation
    spec = env.observation_spec()
    assert list(spec) == list(obs)
    for k, s in spec.items():
        s.validate(obs[k])


def test_named_accessors_read_the_physics(env):
    env.reset()
    p = env.physics
    scene = p.table.scene
    np.testing.assert_array_equal(p.arm_qpos(), scene.q)
    np.testing.assert_array_equal(p.tool_position(), scene.tool_position())
    np.testing.assert_array_equal(p.button_travel(), scene.buttons.travel(scene.data))
    assert p.button_travel().max() < 1e-3  # every cap at rest after the reset


def test_an_episode_presses_and_follows_the_mdp():
    env = load(FireTask(0, 0), horizon=4, seed=1)
    ts = env.reset()
    assert ts.first() and list(ts.observation["fires"]) == [1, 3, 0, 2, 3]
    assert list(ts.observation["lights"]) == [1, 3, 0, 2, 3]
    # The MDP decides: replay the same actions on the MDP alone with the task's seed stream.
    replay = Episode(FireTask(0, 0), horizon=4)
    rng = np.random.RandomState(1)
    replay.reset(rng)
    t0 = env.physics.time()
    steps = 0
    while not ts.last():
        fires = ts.observation["fires"]
        target = int(np.argmax(np.where((fires >= 1) & (fires <= 3), fires, -1)))
        joint = target * 6 + target  # both on the largest fire
        ts = env.step(joint)
        steps += 1
        rep = env.task.last_report
        assert rep["robot_press_registered"] is True and rep["human_press_registered"] is True
        assert rep["lights_match"] is True
        # the action repeat: a whole press cycle, at least the plan's nominal length
        nominal = sum(d for _, d in SEGMENTS) / env.physics.timestep()
        assert rep["physics_steps"] >= round(nominal) - 1
        _, r, _ = replay.step(joint, draw_seed(rng))
        assert list(ts.observation["fires"]) == list(decode_fire(replay.state))
        assert ts.reward == r
        assert list(ts.observation["lights"]) == [
            x if 1 <= x <= 3 else 0 for x in decode_fire(replay.state)
        ]
    assert steps <= 4 and ts.discount in (0.0, 1.0)
    assert ts.discount == (0.0 if env.task.episode.done else 1.0)
    assert env.physics.time() - t0 > steps * 1.7  # every step pressed, then settled


def test_wait_for_both_presses_nothing(env):
    env.reset()
    env.step(5 * 6 + 5)
    rep = env.task.last_report
    assert rep["presses"] == [] and rep["robot_press_registered"] is None


def test_bad_actions_are_refused_and_nothing_steps(env):
    env.reset()
    state, t = env.task.state, env.task.episode.t
    for bad in (36, -1, 2.5, [1, 2]):
        with pytest.raises(InvalidStateError, match="joint action"):
            env.step(bad)
    assert (env.task.state, env.task.episode.t) == (state, t)


def test_same_seed_same_episode():
    """Two tables with one seed: the same fires, rewards and presses."""
    runs = []
    for _ in range(2):
        e = load(FireTask(5, 5), horizon=2, seed=7)
        ts = e.reset()
        out = [ts.observation["fires"].tolist()]
        while not ts.last():
            ts = e.step(0 * 6 + 1)
            out.append((ts.observation["fires"].tolist(), ts.reward))
        runs.append(out)
    assert runs[0] == runs[1]


def test_only_the_fire_task():
    from perturb_robot.domains import GridTask

    with pytest.raises(InvalidParameterError, match="fire task only"):
        FireTableTask(GridTask((9, 9)))


class TestDmEnvContract(test_utils.EnvironmentTestMixin, absltest.TestCase):
    """dm_env's own contract tests (reset, step on a fresh env, FIRST after LAST, specs)."""

    def make_object_under_test(self):
        return load(FireTask(0, 0), horizon=2, seed=3)

    def make_action_sequence(self):
        for a in (1, 4, 3, 0, 2):  # both teammates on one fire; horizon 2 ends episodes
            yield np.int64(a * 6 + a)


def test_frames_come_in_every_episode():
    times: list[float] = []
    table = FireTable(on_frame=lambda d: times.append(d.time), fps=10)
    env = load(FireTask(0, 0), horizon=1, seed=0, table=table)
    counts = []
    for _ in range(2):
        env.reset()
        before = len(times)
        env.step(1 * 6 + 1)
        counts.append(len(times) - before)
    assert counts[0] > 10 and counts[1] == counts[0]  # a press cycle at 10 fps, both episodes
