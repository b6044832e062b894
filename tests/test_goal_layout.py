"""The goal observation layout (goal_in_observation, max_robots), the team spec, and the ppo controller's view."""

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test

import minik_env
from controllers.ppo import to_goal_layout
from minik_env import tasks
from minik_env.observation import ObservationLayout, goal_block, goal_block_size, obs_size, unpack
from minik_env.spec import TeamSpec

TREE5 = tasks.reference_goal("tree5")


def make(**kwargs):
    kwargs.setdefault("max_steps", 200)
    return minik_env.parallel_env(TREE5, 3.0, 0.5, **kwargs)


@pytest.mark.filterwarnings("ignore:ignoring unknown reset options")
@pytest.mark.parametrize("observation", ["oracle", "onboard"])
def test_goal_layout_passes_the_parallel_api(observation):
    parallel_api_test(make(observation=observation, goal_in_observation=True, max_robots=7), num_cycles=100)


def test_goal_block_is_the_goal_relabelled_to_each_robot_and_padded():
    env = make(observation="oracle", goal_in_observation=True, max_robots=7)
    obs, _ = env.reset(seed=0)
    m, base = 7, obs_size(7)
    assert env.observation_space("robot_0").shape == (base + goal_block_size(m),) == (71,)
    rows, cols = np.triu_indices(m, 1)
    for i in range(5):
        vec = obs[f"robot_{i}"]
        order = [i] + [j for j in range(5) if j != i]
        relabelled = np.zeros((m, m))
        relabelled[:5, :5] = TREE5[np.ix_(order, order)]
        block = vec[base:]
        np.testing.assert_array_equal(block[:m * (m - 1) // 2], relabelled[rows, cols])
        np.testing.assert_array_equal(block[m * (m - 1) // 2:-2], np.eye(m)[i])
        assert block[-2] == pytest.approx(5 / 7) and block[-1] == pytest.approx(0.5)
        np.testing.assert_array_equal(vec[4 + 6 * 4:base - 1], 0.0)  # the two absent robots' slots
        assert vec[base - 1] == pytest.approx(3.0)  # rho after the slots


@pytest.mark.parametrize("observation", ["oracle", "onboard"])
def test_goal_layout_carries_the_default_observation_and_unpacks_alike(observation):
    plain, goal = make(observation=observation), make(observation=observation, goal_in_observation=True, max_robots=6)
    rng = np.random.default_rng(3)
    obs_p, _ = plain.reset(seed=5)
    obs_g, _ = goal.reset(seed=5)
    for _ in range(30):
        actions = {a: rng.uniform(-1, 1, 2).astype(np.float32) for a in plain.agents}
        obs_p, *_ = plain.step(actions)
        obs_g, *_ = goal.step(actions)
    for i, agent in enumerate(plain.agents):
        a, b = unpack(obs_p[agent], 5, i), unpack(obs_g[agent], goal.layout, i)
        np.testing.assert_array_equal(a.rel, b.rel)
        np.testing.assert_array_equal(a.known, b.known)
        np.testing.assert_array_equal(a.adjacency_row, b.adjacency_row)
        assert a.rho == b.rho
    # the ppo controller rebuilds the goal layout from the default one and the team spec, exactly
    spec = plain.team_spec()
    rows = goal_block(spec.adjacency, 6, spec.collision_distance)
    stacked = np.stack([obs_p[a] for a in plain.agents])
    rebuilt = to_goal_layout(stacked, spec.layout, np.arange(5), rows, 6)
    np.testing.assert_array_equal(rebuilt, np.stack([obs_g[a] for a in goal.agents]))


def test_team_spec_says_what_the_robots_are_told():
    env = make(observation="oracle", v_max=0.3, goal_in_observation=True)
    spec = env.team_spec()
    assert isinstance(spec, TeamSpec) and spec.n == 5 and spec.agents == tuple(env.possible_agents)
    np.testing.assert_array_equal(spec.adjacency, TREE5)
    assert (spec.rho, spec.collision_distance, spec.v_max, spec.dt) == (3.0, 0.5, 0.3, 0.1)
    assert spec.layout == env.layout and spec.layout.goal
    assert spec.robot(2).agent == "robot_2" and spec.index["robot_4"] == 4
    assert spec.to_dict()["layout"]["size"] == env.observation_space("robot_0").shape[0]
    with pytest.raises(ValueError, match="out of range"):
        spec.robot(5)


@pytest.mark.parametrize("kwargs, message", [
    ({"max_robots": 4, "goal_in_observation": True}, "max_robots must be an integer >= the number of robots"),
    ({"max_robots": 7}, "needs goal_in_observation=True"),
    ({"max_robots": 1}, "max_robots must be None or an integer in"),
    ({"goal_in_observation": 1}, "goal_in_observation must be True or False"),
])
def test_bad_layouts_are_refused(kwargs, message):
    with pytest.raises(ValueError, match=message):
        make(**kwargs)


def test_layout_sizes():
    assert ObservationLayout(5).size == obs_size(5) == 29
    assert ObservationLayout(3, goal=True).size == obs_size(3) + 3 + 3 + 2
    assert ObservationLayout(3, goal=True, max_robots=5).size == obs_size(5) + goal_block_size(5)
