import numpy as np
import pytest
from pettingzoo.test import api_test, parallel_api_test, parallel_seed_test, render_test, seed_test
from pettingzoo.utils import parallel_to_aec
from pettingzoo.utils.wrappers import FrameSkipParallelV1

import minik_env
from minik_env import tasks
from minik_env.env import check_initial_poses
from minik_env.geometry import pairwise_distances, world_to_body
from minik_env.observation import obs_size, unpack

TREE5 = tasks.reference_goal("tree5")


def make(**kwargs):
    kwargs.setdefault("max_steps", 300)
    return minik_env.parallel_env(TREE5, 3.0, **kwargs)


# PettingZoo's API tests pass options={"options": 1} to check that reset takes options; the env warns about it.
API_WARNING = "ignore:ignoring unknown reset options"


@pytest.mark.filterwarnings(API_WARNING)
@pytest.mark.parametrize("observation", ["oracle", "onboard"])
def test_parallel_api(observation):
    parallel_api_test(make(observation=observation), num_cycles=200)


@pytest.mark.filterwarnings(API_WARNING)
@pytest.mark.parametrize("observation", ["oracle", "onboard"])
def test_aec_api_checks_observations_against_spaces(observation):
    api_test(parallel_to_aec(make(observation=observation)), num_cycles=100)


@pytest.mark.parametrize("observation", ["oracle", "onboard"])
def test_seed_tests(observation):
    # identically seeded envs must give equal infos too: a NaN estimate_error (a robot that knows nobody) never does
    seed_test(lambda: minik_env.env(TREE5, 3.0, observation=observation, max_steps=100), num_cycles=50)
    parallel_seed_test(lambda: make(observation=observation, max_steps=100), num_cycles=50)


def test_estimate_error_info_is_none_for_a_robot_that_knows_nobody():
    # two robots 10 m apart, beyond the 4 m camera range: neither knows the other
    env = minik_env.parallel_env([[0, 1], [1, 0]], 3.0, observation="onboard", arena=None)
    _, infos = env.reset(seed=0, options={"initial_poses": [[0.0, 0.0, 0.0], [10.0, 0.0, np.pi]]})
    assert [(info["known"], info["estimate_error"]) for info in infos.values()] == [(0, None), (0, None)]
    # face to face 2 m apart: the first sighting is not yet trusted (Weighting.trust_sightings); within a second
    # of sightings at 10 Hz (1.5 s here) both know each other and get a finite error
    _, infos = env.reset(seed=0, options={"initial_poses": [[0.0, 0.0, 0.0], [2.0, 0.0, np.pi]]})
    assert [info["known"] for info in infos.values()] == [0, 0]
    for _ in range(20):
        _, _, _, _, infos = env.step({agent: np.zeros(2, dtype=np.float32) for agent in env.agents})
    for info in infos.values():
        assert info["known"] == 1 and isinstance(info["estimate_error"], float)
        assert 0 <= info["estimate_error"] < 0.5
    oracle = make(observation="oracle")
    _, infos = oracle.reset(seed=0)
    assert all("estimate_error" not in info for info in infos.values())


def test_np_random_is_the_generator_reset_seeds():
    env, other = make(observation="oracle"), make(observation="oracle")
    before = env.np_random
    assert isinstance(before, np.random.Generator)
    env.reset(seed=5)
    other.reset(seed=5)
    assert env.np_random is not before and env.np_random is env.unwrapped.np_random
    np.testing.assert_array_equal(env.np_random.integers(0, 2**31, 8), other.np_random.integers(0, 2**31, 8))
    # PettingZoo's FrameSkipParallelV1 draws the frame count from env.unwrapped.np_random
    parallel_seed_test(lambda: FrameSkipParallelV1(make(observation="oracle", max_steps=60), (1, 3)), num_cycles=20)


def test_render_modes():
    def aec_env(render_mode=None):
        return parallel_to_aec(make(observation="oracle", render_mode=render_mode, max_steps=50))

    render_test(aec_env)
    env = make(observation="oracle", render_mode="rgb_array", render_size=320)
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (320, 320, 3) and frame.dtype == np.uint8
    assert len(np.unique(frame.reshape(-1, 3), axis=0)) > 5  # robots, edges and grid were drawn


def test_metadata_and_cached_spaces():
    env = make()
    assert env.metadata["name"] and env.metadata["is_parallelizable"]
    assert set(env.metadata["render_modes"]) == {"rgb_array", "human"}
    assert env.possible_agents == [f"robot_{i}" for i in range(5)]
    assert env.observation_space("robot_0") is env.observation_space("robot_0")
    assert env.action_space("robot_3") is env.action_space("robot_3")
    assert env.observation_space("robot_0").shape == (obs_size(5),) == (4 + 6 * 4 + 1,)
    assert env.action_space("robot_0").shape == (2,)


@pytest.mark.parametrize("observation", ["oracle", "onboard"])
def test_multi_step_determinism(observation):
    action_rng = np.random.default_rng(7)
    actions = [action_rng.uniform(-1, 1, (5, 2)).astype(np.float32) for _ in range(200)]
    runs = []
    for _ in range(2):
        env = make(observation=observation, noise_model="gaussian_relative", noise_level=0.05)
        obs, _ = env.reset(seed=123)
        trace = [np.stack([obs[a] for a in env.possible_agents])]
        for step_actions in actions:
            obs, *_ = env.step({a: step_actions[i] for i, a in enumerate(env.agents)})
            trace.append(np.stack([obs[a] for a in env.possible_agents]))
        runs.append((np.stack(trace), env.state()))
    np.testing.assert_array_equal(runs[0][0], runs[1][0])
    np.testing.assert_array_equal(runs[0][1], runs[1][1])


def test_reference_layout_is_reproduced_exactly():
    env = make(observation="oracle")
    layout = tasks.reference_layout(2)
    env.reset(seed=0, options={"initial_poses": layout[:, :2]})
    np.testing.assert_array_equal(env.state().reshape(5, 3), layout.astype(np.float32))
    obs, _ = env.reset(options={"initial_poses": layout})
    view = unpack(obs["robot_2"], 5, 2)  # robot 2 at (-4, 0) heading 0 sees robot 0 at (-8, 4) as (-4, 4)
    np.testing.assert_allclose(view.rel[0], [-4.0, 4.0], atol=1e-6)
    assert view.known.all() and view.rho == 3.0
    np.testing.assert_array_equal(view.adjacency_row, TREE5[2])


def test_bad_actions_raise_and_leave_state_unchanged():
    env = make(observation="oracle")
    env.reset(seed=1)
    state = env.state().copy()
    good = {a: np.zeros(2, np.float32) for a in env.agents}
    partial = {a: action for a, action in good.items() if a not in ("robot_1", "robot_3")}
    for bad, match in [({**good, "robot_0": np.array([np.nan, 0.0])}, "not finite"),
                       ({**good, "robot_9": np.zeros(2)}, "unknown"),
                       ({**good, "robot_1": np.zeros(3)}, "shape"),
                       (partial, r"missing for live agents \['robot_1', 'robot_3'\]"),
                       ({}, "missing for live agents")]:
        with pytest.raises(ValueError, match=match):
            env.step(bad)
        np.testing.assert_array_equal(env.state(), state)
        assert env.step_count == 0
    env.step({a: np.array([5.0, -5.0]) for a in env.agents})  # clipped, not rejected
    moved = np.linalg.norm(env.state().reshape(5, 3)[:, :2] - state.reshape(5, 3)[:, :2], axis=1)
    assert np.all(moved <= env.config.v_max * env.config.dt + 1e-6)


def test_bad_config_and_reset_options():
    with pytest.raises(TypeError, match="unknown EnvConfig field"):
        make(speed=3)
    with pytest.raises(ValueError, match="observation must be one of"):
        make(observation="overhead")
    env = make()
    with pytest.raises(ValueError, match="shape"):
        env.reset(options={"initial_poses": np.zeros((4, 2))})
    with pytest.raises(ValueError, match="overlap"):
        env.reset(options={"initial_poses": np.zeros((5, 2))})
    with pytest.raises(ValueError, match="outside the arena"):
        env.reset(options={"initial_poses": tasks.reference_layout(1) + [100, 0, 0]})


def test_termination_after_hold_and_truncation():
    # A goal realized at the start terminates after exactly hold_steps steps of standing still.
    A, positions = tasks.random_feasible(4, 3.0, 0, connected=True)
    env = minik_env.parallel_env(A, 3.0, observation="oracle", hold_steps=5, max_steps=50, arena=None)
    env.reset(options={"initial_poses": positions})
    for _ in range(5):
        _, rewards, terms, truncs, infos = env.step({a: np.zeros(2) for a in env.agents})
        assert infos["robot_0"]["realized"]
    assert all(terms.values()) and not any(truncs.values()) and env.agents == []
    assert rewards["robot_0"] == pytest.approx(env.config.success_bonus)
    # An unrealized goal standing still truncates at max_steps.
    env = make(observation="oracle", max_steps=7)
    env.reset(options={"initial_poses": tasks.reference_layout(1)})
    for _ in range(7):
        _, _, terms, truncs, _ = env.step({a: np.zeros(2) for a in env.agents})
    assert all(truncs.values()) and not any(terms.values())
    with pytest.raises(RuntimeError, match="finished episode"):
        env.step({})


def test_collisions_are_counted_and_penalised():
    env = minik_env.parallel_env([[0, 1], [1, 0]], 3.0, observation="oracle", arena=None)
    env.reset(options={"initial_poses": [[0.0, 0.0, 0.0], [1.0, 0.0, np.pi]]})
    penalties = []
    for _ in range(60):
        _, rewards, _, _, infos = env.step({"robot_0": np.array([1.0, 0.0]), "robot_1": np.array([1.0, 0.0])})
        penalties.append(rewards["robot_0"])
    assert infos["robot_0"]["collisions"] >= 1 and infos["robot_1"]["collisions"] >= 1
    assert min(penalties) < -0.5  # the contact step is penalised
    assert env.min_separation >= 2 * env.config.radius - 0.02


def test_proximity_penalty_charges_closeness_every_step():
    # a pair 0.45 m apart (bodies touch at 0.42): closeness (0.42 + 0.1 - 0.45) / 0.1 = 0.7 per step, standing still
    poses = [[0.0, 0.0, 0.0], [0.45, 0.0, 0.0]]
    rewards = {}
    for weight in (0.0, 2.0):
        env = minik_env.parallel_env([[0, 0], [0, 0]], 3.0, observation="oracle", arena=None, proximity_penalty=weight)
        env.reset(options={"initial_poses": poses})
        rewards[weight] = [env.step({a: np.zeros(2) for a in env.agents})[1]["robot_0"] for _ in range(3)]
    np.testing.assert_allclose(np.subtract(rewards[2.0], rewards[0.0]), -2.0 * 0.7, atol=1e-9)
    with pytest.raises(ValueError, match="proximity_margin must be a finite number > 0"):
        minik_env.parallel_env([[0, 0], [0, 0]], 3.0, proximity_margin=0.0)


def test_image_pipeline_sensor_in_the_environment():
    env = make(observation="onboard", sensor="aruco_image", max_steps=100)
    obs, _ = env.reset(seed=0, options={"initial_poses": tasks.reference_layout(2)})
    for _ in range(100):  # pairs are known once their fits are trusted, within a turn
        obs, _, _, _, infos = env.step({a: np.array([0.0, 0.5], np.float32) for a in env.agents})
    assert all(env.observation_space(a).contains(o) for a, o in obs.items())
    known = sum(info["known"] for info in infos.values())
    assert known > 0  # rendered markers were detected and turned into frame estimates
    errors = env.estimate_errors()
    assert np.nanmedian(errors) < 0.3


def test_image_matched_sensor_in_the_environment():
    import minik_env.onboard as onboard_module

    """sensor="marker_matched" runs the fast model with the image-matched terms, and the estimator's weights of the
    nominal sensor (the same as under sensor="marker" and "aruco_image")."""
    runs = {}
    for sensor in ("marker", "marker_matched"):
        env = make(observation="onboard", sensor=sensor, max_steps=100)
        env.reset(seed=0, options={"initial_poses": tasks.reference_layout(2)})
        for _ in range(100):
            env.step({a: np.array([0.0, 0.5], np.float32) for a in env.agents})
        runs[sensor] = env
    plain, matched = runs["marker"].unwrapped.provider, runs["marker_matched"].unwrapped.provider
    assert plain.weighting == matched.weighting
    assert matched.sensor_config.range_bias_px == 0.0  # the env's config stays nominal; the detector matches it
    assert matched._detector is onboard_module._detect_matched_all and plain._detector is onboard_module.detect_all
    assert np.nanmedian(runs["marker_matched"].estimate_errors()) < 0.3
    assert not np.allclose(runs["marker"].estimate_errors(), runs["marker_matched"].estimate_errors(),
                           equal_nan=True)
    for bad, match in (({"noise_level": 0.05}, "not to sensor='marker_matched'"),
                       ({"min_pixel_size": 12.0}, "min_pixel_size apply to sensor='marker' only")):
        with pytest.raises(ValueError, match=match):
            make(sensor="marker_matched", **bad)


def test_oracle_noise_perturbs_positions_reproducibly():
    layout = tasks.reference_layout(1)
    views = []
    for seed in (0, 0, 1):
        env = make(observation="oracle", oracle_noise=0.05)
        obs, _ = env.reset(seed=seed, options={"initial_poses": layout})
        views.append(unpack(obs["robot_0"], 5, 0).rel)
    truth = layout[:, :2] - layout[0, :2]
    error = np.linalg.norm(views[0] - truth, axis=1)[1:]
    assert 0 < error.max() < 0.5
    np.testing.assert_array_equal(views[0], views[1])
    assert not np.array_equal(views[0], views[2])
    with pytest.raises(ValueError, match="oracle_noise"):
        make(observation="oracle", oracle_noise=-1.0)


def test_physics_head_on_overlap_and_straight_line_distance():
    # two robots driven head-on at full speed for 20 s never overlap by more than 1 cm
    env = minik_env.parallel_env([[0, 1], [1, 0]], 3.0, observation="oracle", arena=None, max_steps=1000,
                                 hold_steps=1000)
    env.reset(options={"initial_poses": [[0.0, 0.0, 0.0], [2.0, 0.0, np.pi]]})
    deepest = 0.0
    for _ in range(200):
        env.step({"robot_0": np.array([1.0, 0.0]), "robot_1": np.array([1.0, 0.0])})
        gap = np.linalg.norm(np.diff(env.world.poses[:, :2], axis=0)) - 2 * env.config.radius
        deepest = max(deepest, -gap)
    assert deepest < 0.01
    # a robot at v_max for 10 s travels 2 m +- 1 %
    env.reset(options={"initial_poses": [[0.0, 0.0, 0.3], [0.0, 5.0, 0.3]]})
    for _ in range(100):
        env.step({"robot_0": np.array([1.0, 0.0]), "robot_1": np.zeros(2)})
    travelled = np.linalg.norm(env.world.poses[0, :2])
    assert travelled == pytest.approx(2.0, rel=0.01)


@pytest.mark.parametrize("k", range(1, 11))
def test_reference_layouts_load_within_1e9(k):
    env = make(observation="oracle")
    env.reset(options={"initial_poses": tasks.reference_layout(k)})
    np.testing.assert_allclose(env.world.poses, tasks.reference_layout(k), atol=1e-9, rtol=0)


def test_reset_and_step_inputs_are_not_half_applied():
    env = make(observation="oracle")
    env.reset(seed=3)
    start = env.state().copy()
    poses = tasks.reference_layout(1)
    poses[:, 2] = 4.0  # outside [-pi, pi): wrapped inside the env, never in the caller's array
    env.reset(options={"initial_poses": poses})
    assert np.all(poses[:, 2] == 4.0)
    # a failed reset changes nothing, not even the random stream
    env.reset(seed=3)
    with pytest.raises(ValueError, match="overlap"):
        env.reset(seed=99, options={"initial_poses": np.zeros((5, 2))})
    env.reset()
    other = make(observation="oracle")
    other.reset(seed=3)
    other.reset()
    np.testing.assert_array_equal(env.state(), other.state())
    assert not np.array_equal(env.state(), start)
    with pytest.raises(ValueError, match=r"shape \(2,\)"):
        env.step({a: np.zeros((1, 2)) for a in env.agents})
    with pytest.raises(ValueError, match="integer"):
        make(max_steps=True)
    with pytest.raises(ValueError, match="fast marker sensor only"):
        make(sensor="aruco_image", noise_level=0.05)


def test_read_only_state_accessors_are_copies_of_the_truth():
    env = minik_env.parallel_env([[0, 1], [1, 0]], 3.0, observation="oracle", arena=None)
    with pytest.raises(RuntimeError, match="reset"):
        env.known_matrix()
    env.reset(options={"initial_poses": [[0.0, 0.0, 0.0], [1.0, 0.0, np.pi]]})
    for _ in range(30):  # head-on: the two bodies touch
        env.step({"robot_0": np.array([1.0, 0.0]), "robot_1": np.array([1.0, 0.0])})
    poses = env.true_poses()
    assert poses.dtype == np.float64 and poses.shape == (2, 3)
    np.testing.assert_array_equal(poses.astype(np.float32).ravel(), env.state())
    contacts = env.contacts()
    assert contacts.shape == (2, 2) and contacts[0, 1] == contacts[1, 0] >= 1 and np.trace(contacts) == 0
    np.testing.assert_array_equal(env.wall_contacts(), [0, 0])
    np.testing.assert_array_equal(env.known_matrix(), np.ones((2, 2), dtype=bool))
    views = env.estimated_views()  # oracle: the truth in each robot's body frame
    np.testing.assert_allclose(views[0, 1], world_to_body(poses[0], poses[1, :2]), atol=1e-12)
    np.testing.assert_array_equal(views[[0, 1], [0, 1]], 0.0)
    for get in (env.true_poses, env.contacts, env.wall_contacts, env.known_matrix, env.estimated_views):
        assert not np.shares_memory(get(), get())  # a fresh copy every call, never the env's own array
    poses[...] = 0.0
    assert not np.array_equal(env.true_poses(), poses)
    # on board: robot 0 of two robots 10 m apart knows only itself, and its view of robot 1 is zeros
    env = minik_env.parallel_env([[0, 1], [1, 0]], 3.0, observation="onboard", arena=None)
    env.reset(seed=0, options={"initial_poses": [[0.0, 0.0, 0.0], [10.0, 0.0, np.pi]]})
    np.testing.assert_array_equal(env.known_matrix(), np.eye(2, dtype=bool))
    np.testing.assert_array_equal(env.estimated_views(), 0.0)


@pytest.mark.parametrize("observation", ["oracle", "onboard"])
def test_infos_share_one_read_only_margin_array_per_step(observation):
    # one copy per step for all agents: N copies of the N (N - 1) / 2 margins would be O(N^3) memory per step
    env = make(observation=observation)
    _, infos = env.reset(seed=0)
    for _ in range(2):
        arrays = [info["margins"] for info in infos.values()]
        assert len(arrays) == 5 and all(a is arrays[0] for a in arrays)
        assert arrays[0].shape == (10,) and not arrays[0].flags.writeable
        np.testing.assert_array_equal(arrays[0], env.task.pair_margins(env.true_poses()[:, :2]))
        with pytest.raises(ValueError, match="read-only"):
            arrays[0][0] = 1.0
        kept = arrays[0].copy()
        _, _, _, _, infos = env.step({a: np.array([1.0, 0.5]) for a in env.agents})
        assert infos["robot_0"]["margins"] is not arrays[0]  # a new array every step: the old one stays as it was
        np.testing.assert_array_equal(arrays[0], kept)


@pytest.mark.parametrize("kwargs, message", [
    ({"substeps": 1001}, r"substeps must be an integer in \[1, 1000\], got 1001"),
    ({"comm_delay_steps": 10**9}, r"comm_delay_steps must be an integer in \[0, 10000\]"),
    ({"comm_delay_steps": True}, "comm_delay_steps must be an integer"),
    ({"max_steps": 10_000_001}, r"max_steps must be an integer in \[1, 10000000\]"),
    ({"render_size": 4097}, r"render_size must be an integer in \[1, 4096\]"),
    ({"dt": 20.0}, r"dt \* v_max / substeps = 0.4 m exceeds the robot radius 0.21 m: a robot would pass through walls"),
    ({"v_max": 30.0, "substeps": 10}, "exceeds the robot radius"),
    ({"arena": (True, 6.0, -10.0, 10.0)}, "arena must be"),
])
def test_config_bounds(kwargs, message):
    with pytest.raises(ValueError, match=message):
        minik_env.EnvConfig(**kwargs)


def test_hold_longer_than_the_episode_is_refused_by_the_harness_check():
    config = minik_env.EnvConfig(max_steps=50, hold_steps=51)  # the env accepts it: training truncates episodes
    with pytest.raises(ValueError, match=r"hold_steps \(51\) exceeds max_steps \(50\): no episode could succeed"):
        config.check_success_possible()
    minik_env.EnvConfig(max_steps=50, hold_steps=50).check_success_possible()
    # physics: a robot never moves further than its radius per substep, so the largest valid step still works
    env = make(observation="oracle", dt=10.0, max_steps=5)  # 0.2 m per substep, radius 0.21 m
    env.reset(seed=0)
    env.step({a: np.array([1.0, 0.0]) for a in env.agents})


def test_reset_option_typo_is_an_error_and_other_unknown_options_warn():
    env = make(observation="oracle")
    with pytest.raises(ValueError, match="unknown reset option 'initial_pose'; did you mean 'initial_poses'"):
        env.reset(options={"initial_pose": tasks.reference_layout(1)})
    with pytest.warns(UserWarning, match="ignoring unknown reset options"):  # what PettingZoo's API tests pass
        env.reset(options={"options": 1})


def test_a_start_square_too_small_for_the_team_names_start_extent():
    env = make(observation="oracle", start_extent=1e-9)
    with pytest.raises(ValueError, match="start_extent 1e-09 m is too small for 5 robots of radius 0.21 m"):
        env.reset(seed=0)
    env.reset(options={"initial_poses": tasks.reference_layout(1)})  # given poses need no start square
    crowded = minik_env.parallel_env(tasks.complete(200), 3.0, observation="oracle", arena=(0.0, 3.0, 0.0, 3.0))
    with pytest.raises(ValueError, match=r"the arena \(0.0, 3.0, 0.0, 3.0\) is too small for random starts of 200"):
        crowded.reset(seed=0)


def test_check_initial_poses_is_the_rule_of_reset():
    config = minik_env.EnvConfig()
    poses = check_initial_poses([[0.0, 0.0], [1.0, 0.0]], 2, config)
    np.testing.assert_array_equal(poses, [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    with pytest.raises(ValueError, match=r"layout 3: robots 0 and 1 overlap \(0.100 m apart"):
        check_initial_poses([[0.0, 0.0], [0.1, 0.0]], 2, config, name="layout 3")
    with pytest.raises(ValueError, match=r"initial_poses: robots \[1\] are outside the arena"):
        check_initial_poses([[0.0, 0.0], [5.9, 0.0]], 2, config)


def test_random_starts_of_a_large_team_are_placed_one_robot_at_a_time():
    # 100 robots in the default start square: whole random draws never clear every pair, sequential placement does
    env = minik_env.parallel_env(tasks.path(100), 3.0, observation="oracle")
    env.reset(seed=0)
    poses = env.world.poses
    gap = pairwise_distances(poses[:, :2])[np.triu_indices(100, 1)].min()
    assert gap >= 0.6 and np.all(np.abs(poses[:, :2] - poses[:, :2].mean(axis=0)) < 10.0)


@pytest.mark.parametrize("goal_in_observation", [False, True])
def test_unpack_all_equals_unpack_of_each_agent(goal_in_observation):
    from minik_env.observation import unpack_all

    env = minik_env.parallel_env(tasks.path(6), 3.0, goal_in_observation=goal_in_observation,
                                 max_robots=8 if goal_in_observation else None)
    obs, _ = env.reset(seed=3)
    for _ in range(40):  # some robots known, some not
        obs, *_ = env.step({a: np.array([0.0, 1.0], dtype=np.float32) for a in env.agents})
    index = {a: i for i, a in enumerate(env.possible_agents)}
    subset = {a: obs[a] for a in ["robot_4", "robot_1", "robot_5"]}  # any order, any subset
    batch = unpack_all(subset, index, env.layout)
    assert batch.names == list(subset)
    for m, agent in enumerate(subset):
        view = unpack(obs[agent], env.layout, index[agent])
        np.testing.assert_array_equal(batch.rel[m], view.rel)
        np.testing.assert_array_equal(batch.known[m], view.known)
        np.testing.assert_array_equal(batch.odometry[m], view.odometry)
    assert batch.known.any() and not batch.known.all()
    with pytest.raises(ValueError, match="robot_1 of shape"):
        unpack_all({"robot_1": obs["robot_1"][:-1]}, index, env.layout)


def test_unpack_refuses_a_robot_index_outside_the_team():
    env = minik_env.parallel_env(tasks.path(4), 3.0)
    obs, _ = env.reset(seed=0)
    for bad in (-1, 4):
        with pytest.raises(ValueError, match=r"robot index must be an integer in \[0, 4\)"):
            unpack(obs["robot_0"], env.layout, bad)
