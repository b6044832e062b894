"""The batched env (minik_env.batch): every copy is the env seeded alike, copies never touch, bad input is refused."""

from __future__ import annotations

import math

import numpy as np
import pytest

import minik_env
from minik_env import tasks
from minik_env.batch import BatchedEnv, batched_env
from minik_env.config import EstimatorConfig, SensorConfig
from minik_env.estimation import FrameEstimator
from minik_env.geometry import relative_positions, wrap_angle
from minik_env.sensing import detect_all, detect_teams
from minik_env.streams import StackedGenerators
from minik_env.world import MAX_TEAMS, World

N = 5
A = tasks.path(N)


def stacked(observations: dict) -> np.ndarray:
    return np.stack([observations[f"robot_{i}"] for i in range(len(observations))])


def run_side_by_side(config: dict, copies: int, steps: int, seed: int = 10, goal: np.ndarray = A, rho: float = 3.0):
    """Step a batched env and one env per copy (seeded seed + k) with the same random actions; yield per step the
    batch's outputs and each env's, resetting an env where its episode ended (as the batch autoresets)."""
    batch = batched_env(goal, rho, num_envs=copies, **config)
    envs = [minik_env.parallel_env(goal, rho, **config) for _ in range(copies)]
    first = batch.reset(seed=seed)
    singles = [env.reset(seed=seed + k) for k, env in enumerate(envs)]
    yield first, singles
    rng = np.random.default_rng(0)
    for _ in range(steps):
        actions = rng.uniform(-1, 1, (copies, N, 2)).astype(np.float32)
        out = batch.step(actions)
        singles = []
        for k, env in enumerate(envs):
            single = env.step({f"robot_{i}": actions[k, i] for i in range(N)})
            if single[2]["robot_0"] or single[3]["robot_0"]:
                single = single + env.reset()  # (obs, rewards, terms, truncs, infos, next obs, next infos)
            singles.append(single)
        yield out, singles


CONFIGS = {
    "default": {},
    "noisy_odometry_goal_block": {"odometry_noise": 0.02, "goal_in_observation": True, "max_robots": 6,
                                  "proximity_penalty": 0.5},
    "matched_sensor": {"sensor": "marker_matched"},
    "dropouts_outliers_exact_odometry": {"dropout_rate": 0.2, "outlier_rate": 0.05, "odometry": "exact"},
    "crowded_with_contacts": {"start_extent": 2.6},
    "oracle_noisy": {"observation": "oracle", "oracle_noise": 0.05, "odometry_noise": 0.01},
    "far_pair_settings": {"trust_range_factor": 1.0, "still_window_s": 60.0},
    "provisional_estimates": {"provisional_lever": 2.0},
}


@pytest.mark.parametrize("name", list(CONFIGS))
def test_every_copy_of_the_first_episode_is_the_env_seeded_alike(name):
    """Observations, rewards, ends and infos of copy k equal parallel_env(...).reset(seed=10 + k), bit for bit."""
    contacts = 0
    for step, (out, singles) in enumerate(run_side_by_side(CONFIGS[name], copies=3, steps=150)):
        if step == 0:
            (obs, infos), rewards, terms, truncs = out, None, None, None
        else:
            obs, rewards, terms, truncs, infos = out
        for k, single in enumerate(singles):
            np.testing.assert_array_equal(obs[k], stacked(single[0]))
            agent_infos = single[-1] if step == 0 else single[4]
            info = agent_infos["robot_0"]
            assert infos["hold"][k] == info["hold"] and infos["realized"][k] == info["realized"]
            assert math.isclose(infos["time"][k], info["time"], abs_tol=1e-12)
            for i in range(N):
                robot = agent_infos[f"robot_{i}"]
                assert infos["known"][k, i] == robot["known"] and infos["collisions"][k, i] == robot["collisions"]
                if "estimate_error" not in robot:  # oracle observations: no estimates to be wrong
                    assert "estimate_error" not in infos
                    continue
                error = robot["estimate_error"]
                assert (np.isnan(infos["estimate_error"][k, i]) if error is None
                        else infos["estimate_error"][k, i] == error)
            if step:
                assert rewards[k] == single[1]["robot_0"]
                assert terms[k] == single[2]["robot_0"] and truncs[k] == single[3]["robot_0"]
            contacts = max(contacts, int(infos["collisions"][k].sum()))
    if name == "crowded_with_contacts":
        assert contacts > 0  # the comparison went through robots pushing one another


@pytest.mark.parametrize("observation", ["onboard", "oracle"])
def test_an_ended_copy_is_reset_at_once_and_its_next_episodes_are_the_envs(observation):
    """Autoreset: the final observation is the env's last, the returned one its next reset's; the next episodes
    draw from the copy's generator as the env's reset() does and run on their own clock: bit for bit the env's,
    past the estimator's 10 s window and through contacts."""
    config = {"max_steps": 130, "start_extent": 2.6, "observation": observation, "oracle_noise": 0.02}
    ends, contacts = 0, 0
    for step, (out, singles) in enumerate(run_side_by_side(config, copies=2, steps=395)):
        if step == 0:
            continue
        obs, _, terms, truncs, infos = out
        for k, single in enumerate(singles):
            if len(single) > 5:  # the env's episode ended this step
                ends += 1
                assert truncs[k] and not terms[k] and infos["end_reason"][k] == "max_steps"
                np.testing.assert_array_equal(infos["final_observation"][k], stacked(single[0]))
                np.testing.assert_array_equal(obs[k], stacked(single[5]))
                assert infos["time"][k] == pytest.approx(13.0)
            else:
                assert not (truncs[k] or terms[k])
                np.testing.assert_array_equal(obs[k], stacked(single[0]))
            contacts += int(infos["collisions"][k].sum())
    assert ends == 2 * 3  # steps 130, 260 and 390 of both copies
    assert contacts > 0 or observation == "oracle"  # on board these episodes push robots (oracle's draw others)


def test_success_and_an_unconnected_team_end_a_copy_as_they_end_the_env():
    """A goal every start realizes (rho 50 m) ends each episode by success after the hold; a team whose robots
    cannot see one another (a connect limit of 0.5 s) ends 'unconnected'; both as the env."""
    complete = np.ones((N, N)) - np.eye(N)
    for config, reason in (({"hold_steps": 3}, "realized"), ({"connect_limit_s": 0.5}, "unconnected")):
        goal, rho = (complete, 50.0) if reason == "realized" else (A, 3.0)
        ended = 0
        for step, (out, singles) in enumerate(run_side_by_side(config, copies=2, steps=12, goal=goal, rho=rho)):
            if step == 0:
                continue
            obs, rewards, terms, truncs, infos = out
            for k, single in enumerate(singles):
                assert rewards[k] == single[1]["robot_0"] and terms[k] == single[2]["robot_0"]
                assert truncs[k] == single[3]["robot_0"]
                if len(single) > 5:
                    ended += 1
                    assert infos["end_reason"][k] == single[4]["robot_0"]["end_reason"] == reason
                    np.testing.assert_array_equal(obs[k], stacked(single[5]))
        assert ended >= 2


def test_spaces_are_the_envs_per_robot_and_the_batchs_as_a_whole():
    config = {"goal_in_observation": True, "max_robots": 7}
    batch, env = batched_env(A, 3.0, num_envs=3, **config), minik_env.parallel_env(A, 3.0, **config)
    assert batch.single_observation_space == env.observation_space("robot_0")
    assert batch.single_action_space == env.action_space("robot_0")
    assert batch.possible_agents == env.possible_agents
    obs, _ = batch.reset(seed=0)
    assert batch.observation_space.shape == obs.shape == (3, N, batch.single_observation_space.shape[0])
    assert batch.observation_space.contains(obs)
    assert batch.action_space.shape == (3, N, 2)
    batch.step(batch.action_space.sample())
    batch.close()


def test_copies_never_touch_one_another_but_push_within_a_copy():
    """Every copy starts at the same poses (bodies overlap across copies): the ones standing still do not move,
    while copy 0 drives robot 0 into robot 1."""
    starts = np.array([[0.0, 0.0, 0.0], [0.6, 0.0, 0.0], [3.0, 3.0, 0.0], [-3.0, 3.0, 0.0], [0.0, -3.0, 0.0]])
    env = BatchedEnv(minik_env.Task(A, 3.0), num_envs=3)
    env.reset(seed=0, options={"initial_poses": np.repeat(starts[None], 3, axis=0)})
    actions = np.zeros((3, N, 2))
    actions[0, 0, 0] = 1.0  # forward, into robot 1
    for _ in range(40):
        _, _, _, _, infos = env.step(actions)
    poses = env.true_poses()
    assert infos["collisions"][0, 0] >= 1 and infos["collisions"][1:].sum() == 0
    assert poses[0, 1, 0] > starts[1, 0] + 0.1  # pushed
    np.testing.assert_allclose(poses[1:], np.repeat(starts[None], 2, axis=0), atol=1e-12)


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"num_envs": 0}, "num_envs"), ({"num_envs": MAX_TEAMS + 1}, "num_envs"),
    ({"comm_drop_rate": 0.1}, "comm_drop_rate"),
    ({"comm_delay_steps": 1}, "comm_delay_steps"), ({"estimator": "seed"}, "estimator"),
    ({"sensor": "aruco_image"}, "sensor"), ({"render_mode": "rgb_array"}, "render_mode"),
])
def test_what_the_batch_cannot_run_is_refused_by_name(kwargs, message):
    with pytest.raises(ValueError, match=message):
        batched_env(A, 3.0, **kwargs)


def test_bad_actions_and_starts_are_refused_before_anything_moves():
    env = batched_env(A, 3.0, num_envs=2)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros((2, N, 2)))
    with pytest.raises(ValueError, match="initial_poses"):
        env.reset(options={"initial_poses": np.zeros((3, N, 2))})
    starts = np.stack([np.column_stack([np.arange(N) * 1.0, np.zeros(N)]), np.zeros((N, 2))])  # copy 1 overlaps
    with pytest.raises(ValueError, match=r"initial_poses\[1\]: robots 0 and 1 overlap"):
        env.reset(options={"initial_poses": starts})
    env.reset(seed=0)
    before = env.true_poses()
    with pytest.raises(ValueError, match=r"shape \(2, 5, 2\)"):
        env.step(np.zeros((2, N)))
    bad = np.zeros((2, N, 2))
    bad[1, 3, 0] = np.nan
    with pytest.raises(ValueError, match=r"\[\[1, 3\]\]"):
        env.step(bad)
    np.testing.assert_array_equal(env.true_poses(), before)


def test_world_teams_never_collide_and_replace_starts_one_team_afresh():
    config = minik_env.EnvConfig()
    world = World(4, config, teams=np.array([0, 0, 1, 1]))
    same = np.array([[0.0, 0.0, 0.0], [0.6, 0.0, 0.0]])
    world.reset(np.concatenate([same, same]))
    for _ in range(30):
        world.step(np.array([0.2, 0.0, 0.0, 0.0]), np.zeros(4))
    assert world.total_contacts[0, 1] == 1 and world.total_contacts[2:].sum() == 0
    np.testing.assert_allclose(world.poses[2:], same, atol=1e-12)
    fresh = np.array([[1.0, 1.0, 0.5], [2.0, 2.0, -0.5]])
    world.replace(0, fresh)
    np.testing.assert_allclose(world.poses[:2], fresh)
    assert world.total_contacts.sum() == 0
    alone = World(2, config)
    alone.reset(fresh)
    for _ in range(20):  # team 0 now moves as a world of its robots alone
        world.step(np.array([0.2, -0.1, 0.0, 0.0]), np.array([0.3, 0.0, 0.0, 0.0]))
        alone.step(np.array([0.2, -0.1]), np.array([0.3, 0.0]))
    np.testing.assert_array_equal(world.poses[:2], alone.poses)
    with pytest.raises(ValueError, match="teams"):
        World(3, config, teams=np.array([0, 1, MAX_TEAMS]))
    with pytest.raises(ValueError, match="team 1 needs"):
        world.replace(1, np.zeros((3, 3)))


def test_stacked_generators_draw_each_block_from_its_own_generator():
    stacked_rng = StackedGenerators([np.random.default_rng(s) for s in (1, 2, 3)], axis=1)
    draw = stacked_rng.normal(0.0, 2.0, (4, 6, 2))
    for k, s in enumerate((1, 2, 3)):
        np.testing.assert_array_equal(draw[:, 2 * k:2 * k + 2], np.random.default_rng(s).normal(0.0, 2.0, (4, 2, 2)))
    with pytest.raises(ValueError, match="equal blocks"):
        stacked_rng.random((4, 5))


@pytest.mark.parametrize("config", [SensorConfig(noise_level=0.05), SensorConfig(dropout_rate=0.2, outlier_rate=0.1),
                                    SensorConfig(noise_model="stereo", noise_level=0.5)], ids=["gauss", "faults",
                                                                                                "stereo"])
def test_detect_teams_is_detect_all_of_each_team_draw_for_draw(config):
    rng = np.random.default_rng(1)
    poses = np.concatenate([rng.uniform(-3, 3, (4, 6, 2)), rng.uniform(-np.pi, np.pi, (4, 6, 1))], axis=-1)
    batch = detect_teams(poses, config, StackedGenerators([np.random.default_rng(s) for s in range(4)]))
    for k in range(4):
        alone = detect_all(poses[k], config, np.random.default_rng(k))
        for got, expected in zip((batch.seen, batch.rel, batch.heading, batch.faces),
                                 (alone.seen, alone.rel, alone.heading, alone.faces)):
            np.testing.assert_array_equal(got[k], expected)
    assert batch.seen.any()


def test_an_estimator_of_teams_is_one_estimator_per_team_and_forget_team_starts_one_afresh():
    m, teams, steps = 3, 2, 80
    rng = np.random.default_rng(4)
    poses0 = rng.uniform(-2, 2, (teams * m, 3))
    together = FrameEstimator(0, teams * m, EstimatorConfig(), all_roots=True, teams=teams)
    alone = [FrameEstimator(0, m, EstimatorConfig(), all_roots=True) for _ in range(teams)]
    for k in range(steps):
        if k == 40:  # team 1 starts again: forget it, and compare it with a fresh estimator from here on
            together.forget_team(1)
            alone[1] = FrameEstimator(0, m, EstimatorConfig(), all_roots=True)
        poses = poses0.copy()
        poses[:, 2] = wrap_angle(poses0[:, 2] + 0.4 * k * 0.1)
        odometry = np.column_stack([np.zeros((teams * m, 2)), wrap_angle(poses[:, 2] - poses0[:, 2])])
        seen, rel = np.zeros((teams * m, teams * m), dtype=bool), np.zeros((teams * m, teams * m, 2))
        heading = np.zeros((teams * m, teams * m))
        for t in range(teams):
            rows = slice(t * m, (t + 1) * m)
            seen[rows, rows] = ~np.eye(m, dtype=bool)
            rel[rows, rows] = relative_positions(poses[rows]) + rng.normal(0, 0.02, (m, m, 2))
            heading[rows, rows] = wrap_angle(poses[None, rows, 2] - poses[rows, None, 2])
            alone[t].update_perfect(k * 0.1, odometry[rows], seen[rows, rows], rel[rows, rows], heading[rows, rows])
        together.update_perfect(k * 0.1, odometry, seen, rel, heading)
        for t in range(teams):
            for got, expected in zip(together.positions_of_roots(np.arange(t * m, (t + 1) * m)),
                                     alone[t].positions_of_roots(np.arange(m))):
                np.testing.assert_array_equal(got, expected)
    assert together.positions_of_roots(np.arange(m))[1].all()  # the teams connected: real fits were compared


def test_team_misuse_is_refused_by_name_before_anything_changes():
    estimator = FrameEstimator(0, 6, EstimatorConfig(), all_roots=True, teams=2)
    seen = np.zeros((6, 6), dtype=bool)
    seen[0, 4] = True  # robot 0 (team 0) sees robot 4 (team 1)
    with pytest.raises(ValueError, match="robot 0 sees robot 4 of another team"):
        estimator.update_perfect(0.0, np.zeros((6, 3)), seen, np.zeros((6, 6, 2)), np.zeros((6, 6)))
    assert np.isinf(estimator.latest_odometry()[1]).all()  # nothing was taken
    with pytest.raises(ValueError, match="team must be"):
        estimator.forget_team(2)
    with pytest.raises(ValueError, match="lsq"):
        FrameEstimator(0, 6, EstimatorConfig(method="seed"), teams=2)
    with pytest.raises(ValueError, match="lsq"):
        FrameEstimator(0, 3, EstimatorConfig(method="seed")).forget_team(0)
    world = World(4, minik_env.EnvConfig(), teams=np.array([0, 0, 2, 2]))
    world.reset(np.array([[0.0, 0, 0], [1, 0, 0], [0, 0, 0], [1, 0, 0]]))
    with pytest.raises(ValueError, match="no robot is in team 1"):
        world.replace(1, np.zeros((2, 3)))
    from minik_env.onboard import OnboardProvider

    provider = OnboardProvider(6, SensorConfig(), EstimatorConfig(), teams=2)
    with pytest.raises(ValueError, match="a list of 2 generators"):
        provider.reset(np.zeros((6, 3)), np.random.default_rng(0))
    with pytest.raises(ValueError, match="need a provider of teams"):
        OnboardProvider(3, SensorConfig(), EstimatorConfig()).restart_team(0, np.random.default_rng(0))


def test_reset_options_are_checked_as_the_env_checks_them():
    env = batched_env(A, 3.0, num_envs=2)
    with pytest.raises(ValueError, match="did you mean 'initial_poses'"):
        env.reset(options={"initial_pose": np.zeros((2, N, 2))})
    with pytest.warns(UserWarning, match="ignoring unknown reset options"):
        env.reset(seed=0, options={"options": 1})
    tiny = batched_env(A, 3.0, num_envs=2, start_extent=0.5)
    starts = np.repeat(np.column_stack([np.arange(N) * 1.0, np.zeros(N)])[None], 2, axis=0)
    with pytest.raises(ValueError, match="start_extent"):  # autoresets would need random starts there
        tiny.reset(options={"initial_poses": starts})


GOALS = [tasks.path(N), tasks.star(N), tasks.cycle(N), tasks.complete(N), np.zeros((N, N), dtype=int)]


class CyclingGoals:
    """An episode source: copy c's episode e has goal GOALS[(c + e) % 5] and the generator default_rng(100 c + e)."""

    def __init__(self) -> None:
        self.episodes: dict[int, int] = {}

    def __call__(self, copy: int) -> tuple[np.ndarray, np.random.Generator]:
        e = self.episodes[copy] = self.episodes.get(copy, -1) + 1
        return GOALS[(copy + e) % len(GOALS)], np.random.default_rng(100 * copy + e)


@pytest.mark.parametrize("observation", ["onboard", "oracle"])
def test_copies_with_their_own_goals_are_the_envs_of_those_goals_through_autoresets(observation):
    """With an episode source every episode of copy c is parallel_env(its A, ...).reset(seed=its seed): goal block,
    margins, goal test and reward read each copy's own A, and each autoreset brings the source's next goal."""
    config = {"max_steps": 25, "hold_steps": 2, "goal_in_observation": True, "max_robots": 6,
              "observation": observation, "oracle_noise": 0.02, "odometry_noise": 0.01}
    copies, rho = 3, 0.6  # the empty goal (every pair >= rho apart) is met at once, the others hardly ever
    batch = BatchedEnv(minik_env.Task(tasks.path(N), rho), minik_env.EnvConfig.from_kwargs(**config), copies,
                       episodes=CyclingGoals())
    with pytest.raises(ValueError, match="takes no reset seed"):
        batch.reset(seed=0)
    obs, infos = batch.reset()
    envs, episode = [None] * copies, [0] * copies
    singles = []
    for c in range(copies):
        envs[c] = minik_env.parallel_env(GOALS[c % len(GOALS)], rho, **config)
        singles.append(envs[c].reset(seed=100 * c))
        np.testing.assert_array_equal(batch.goals[c], GOALS[c % len(GOALS)])
        np.testing.assert_array_equal(obs[c], stacked(singles[c][0]))
        assert infos["realized"][c] == singles[c][1]["robot_0"]["realized"]
    rng = np.random.default_rng(0)
    ends, successes, realized = 0, 0, 0
    for _ in range(60):
        actions = rng.uniform(-1, 1, (copies, N, 2)).astype(np.float32)
        obs, rewards, terms, truncs, infos = batch.step(actions)
        for c, env in enumerate(envs):
            single_obs, single_rewards, single_terms, single_truncs, single_infos = env.step(
                {f"robot_{i}": actions[c, i] for i in range(N)})
            assert rewards[c] == single_rewards["robot_0"] and terms[c] == single_terms["robot_0"]
            assert truncs[c] == single_truncs["robot_0"]
            assert infos["realized"][c] == single_infos["robot_0"]["realized"]
            realized += int(infos["realized"][c])
            if not env.agents:  # the env's episode ended: the copy's next one is a new env of the source's next goal
                ends += 1
                successes += int(terms[c])
                np.testing.assert_array_equal(infos["final_observation"][c], stacked(single_obs))
                episode[c] += 1
                goal = GOALS[(c + episode[c]) % len(GOALS)]
                envs[c] = minik_env.parallel_env(goal, rho, **config)
                single_obs, _ = envs[c].reset(seed=100 * c + episode[c])
                np.testing.assert_array_equal(batch.goals[c], goal)
            np.testing.assert_array_equal(obs[c], stacked(single_obs))
    assert ends >= 2 * copies and 0 < successes < ends and realized < 60 * copies  # successes and time-outs


def test_the_goal_functions_serve_one_goal_per_leading_row():
    """goal_margins, satisfied_from_margins and goal_block over a (K, N, N) stack are the one-goal results, row by
    row (the env's Task methods are these functions with its own A); a bad source goal is refused by name."""
    from minik_env.observation import goal_block
    from minik_env.task import goal_margins, satisfied_from_margins

    goals = np.stack(GOALS)  # (5, N, N)
    d = np.random.default_rng(1).uniform(0.0, 6.0, (len(GOALS), N * (N - 1) // 2))  # (5, P)
    margins = goal_margins(d, goals, 3.0)
    blocks = goal_block(goals, 7, 0.5)  # (5, N, G)
    for k, goal in enumerate(GOALS):
        task = minik_env.Task(goal, 3.0)
        np.testing.assert_array_equal(margins[k], task.margins_from_distances(d[k]))
        np.testing.assert_array_equal(satisfied_from_margins(margins, goals)[k], task.satisfied_margins(margins[k]))
        np.testing.assert_array_equal(blocks[k], goal_block(goal, 7, 0.5))
    batch = BatchedEnv(minik_env.Task(A, 3.0), num_envs=2, episodes=lambda c: (tasks.path(4), np.random.default_rng()))
    with pytest.raises(ValueError, match=r"goal of shape \(4, 4\); every copy of this batch has 5 robots"):
        batch.reset()
    batch = BatchedEnv(minik_env.Task(A, 3.0), num_envs=2, episodes=lambda c: (A + np.eye(N), np.random.default_rng()))
    with pytest.raises(ValueError, match="zero diagonal"):
        batch.reset()
