"""Provisional estimates (the env's ``provisional_lever``): robots placed before they are known, knowledge untouched."""

from __future__ import annotations

import math

import numpy as np
import pytest

import minik_env
from controllers import make_controller
from controllers.discovery import Discovery
from evaluation.episode import start_episode, step_episode
from evaluation.runner import episode_settings
from minik_env import tasks
from minik_env.config import EnvConfig, EstimatorConfig, SensorConfig
from minik_env.geometry import world_to_body, wrap_angle
from minik_env.observation import Estimates, ObservationLayout, build_observations, hide_provisional, unpack, unpack_all
from minik_env.onboard import OnboardProvider
from minik_env.spec import TeamSpec
from minik_env.task import Task

DT = 0.1
# five robots within the cameras' range, facing different ways (the reference layouts' spacing)
LAYOUT = np.array([[-4.0, 0, 0.3], [-2.5, 1.5, 2.0], [-1, 0, -1.0], [0.5, 1.5, 1.0], [2, 0, 2.5]])


def _turn_in_place(lever: float | None, steps: int = 80, seed: int = 0) -> list[tuple[Estimates, np.ndarray]]:
    """Every robot turns in place at pi/3 rad/s; each step's estimates and the truth in every body frame."""
    provider = OnboardProvider(5, SensorConfig(noise_level=0.05), EstimatorConfig(provisional_lever=lever))
    provider.reset(LAYOUT, np.random.default_rng(seed))
    out = []
    for k in range(steps):
        poses = LAYOUT.copy()
        poses[:, 2] = wrap_angle(LAYOUT[:, 2] + math.pi / 3 * k * DT)
        odometry = np.column_stack([world_to_body(LAYOUT, poses[:, :2]), wrap_angle(poses[:, 2] - LAYOUT[:, 2])])
        provider.update(poses, odometry, k * DT)
        out.append((provider.estimates(), world_to_body(poses[:, None, :], poses[None, :, :2])))
    return out


@pytest.mark.parametrize("bad", [0.0, -1.0, math.nan, math.inf, True, "1.5"])
def test_a_bad_provisional_lever_is_refused_by_name(bad):
    with pytest.raises(ValueError, match="provisional_lever"):
        EnvConfig(provisional_lever=bad)


def test_provisional_estimates_are_on_by_default_and_an_episode_record_says_so():
    assert EnvConfig().provisional_lever == 2.0 and EnvConfig().estimator_config().provisional_lever == 2.0
    assert minik_env.MinikParallelEnv.metadata["name"] == "minik_v7"
    assert episode_settings(EnvConfig())["provisional_lever"] == 2.0
    assert episode_settings(EnvConfig(provisional_lever=None))["provisional_lever"] is None


def test_only_the_lsq_estimator_places_robots_provisionally():
    assert EnvConfig(estimator="seed").estimator_config().provisional_lever is None  # it has no such chains
    task = tasks.reference_task("tree5")
    env = minik_env.parallel_env(task.A, task.rho, task.collision_distance, estimator="seed", noise_level=0.05)
    env.reset(seed=0, options={"initial_poses": tasks.reference_layout("pos1")})
    flags = set()
    for _ in range(40):
        observations, *_ = env.step({agent: np.array([0.0, 1.0], dtype=np.float32) for agent in env.agents})
        flags |= set(np.stack(list(observations.values()))[:, 4:-1].reshape(5, 4, 6)[..., 3].ravel().tolist())
    assert flags == {0.0, 1.0}  # robots unknown, then known, none ever provisional
    EnvConfig(provisional_lever=1.5, observation="oracle")  # every robot known there: nothing is provisional


def test_provisional_estimates_place_everyone_sooner_and_leave_the_known_ones_unchanged():
    off, on = _turn_in_place(None), _turn_in_place(2.0)
    placed_at = known_at = None
    for k, ((plain, _), (est, truth)) in enumerate(zip(off, on)):
        assert plain.provisional is None
        np.testing.assert_array_equal(est.known, plain.known)  # knowledge is the trusted gate's alone
        np.testing.assert_array_equal(est.rel[est.known], plain.rel[est.known])
        np.testing.assert_array_equal(est.age, plain.age)  # a provisional slot keeps the age it had without
        assert not (est.provisional & est.known).any()
        if est.provisional.any():  # a first guess: within tenths of a metre (the gate at 2 m, not 3 m)
            assert np.linalg.norm(est.rel - truth, axis=-1)[est.provisional].max() < 0.5
        unplaced = ~(est.known | est.provisional)
        assert (est.rel[unplaced] == 0).all()
        if placed_at is None and (est.known | est.provisional).all():
            placed_at = k
        if known_at is None and est.known.all():
            known_at = k
    assert placed_at is not None and known_at is not None
    assert placed_at * DT <= known_at * DT - 1.5  # 3.1 s against 5.4 s from this start


def test_a_provisional_slot_reads_as_unknown_unless_asked_for():
    n = 3
    known = np.eye(n, dtype=bool)
    known[0, 1] = True
    provisional = np.zeros((n, n), dtype=bool)
    provisional[0, 2] = True
    rel = np.zeros((n, n, 2))
    rel[0, 1], rel[0, 2] = (1.0, 0.5), (-2.0, 1.0)
    obs = build_observations(np.zeros((n, 3)), Estimates(rel, known, np.zeros((n, n)), provisional),
                             np.ones((n, n)), 3.0)
    np.testing.assert_array_equal(obs[0, [7, 13]], [1.0, 0.5])  # the known flags of robots 1 and 2
    view = unpack(obs[0], n, 0)
    assert view.known.tolist() == [True, True, False] and view.provisional.tolist() == [False, False, True]
    np.testing.assert_allclose(view.rel[2], [-2.0, 1.0])
    assert unpack_all({"robot_0": obs[0]}, {"robot_0": 0}, n).known[0].tolist() == [True, True, False]
    plain = build_observations(np.zeros((n, 3)), Estimates(rel, known, np.zeros((n, n))), np.ones((n, n)), 3.0)
    assert not unpack(plain[0], n, 0).provisional.any() and (unpack(plain[0], n, 0).rel[2] == 0).all()


def test_hiding_the_provisional_estimates_gives_the_observation_without_them():
    n = 4
    known = np.eye(n, dtype=bool)
    known[0, 1] = known[2, 3] = True
    provisional = ~known
    rel = np.arange(n * n * 2, dtype=float).reshape(n, n, 2) / 10
    age = np.full((n, n), 7.5)
    for layout in (ObservationLayout(n), ObservationLayout(n, goal=True, max_robots=6)):
        args = (np.ones((n, 3)), np.ones((n, n)) - np.eye(n), 3.0, layout, 0.5)
        with_them = build_observations(args[0], Estimates(rel, known, age, provisional), *args[1:])
        without = build_observations(args[0], Estimates(rel, known, age), *args[1:])
        assert not np.array_equal(with_them, without)
        hidden = hide_provisional(with_them, layout)
        assert hidden.dtype == np.float32
        np.testing.assert_array_equal(hidden, without)
        np.testing.assert_array_equal(hide_provisional(without, layout), without)  # nothing to hide: unchanged
        assert not np.array_equal(with_them, hidden)  # a copy: the input is left as it was


def _provisional_obs(n: int, i: int) -> np.ndarray:
    """Robot i places every other robot provisionally and knows none."""
    est = Estimates(np.ones((n, n, 2)), np.eye(n, dtype=bool), np.zeros((n, n)), ~np.eye(n, dtype=bool))
    return build_observations(np.zeros((n, 3)), est, np.ones((n, n)), 3.0)[i]


@pytest.mark.parametrize(("spec", "hands_over"), [("planner", True), ("safe+planner", True), ("law", False)])
def test_the_discovery_hands_over_on_provisional_estimates_only_to_a_controller_that_plans_on_them(spec, hands_over):
    task = Task(np.ones((2, 2), dtype=int) - np.eye(2, dtype=int), 3.0)
    discovery = Discovery(spec, min_time=0.0)
    discovery.reset(TeamSpec.from_task(task, EnvConfig()))
    discovery({"robot_0": _provisional_obs(2, 0)})  # one robot's controller, as make_controller builds a team
    assert discovery.phases["robot_0"] == ("task" if hands_over else "turn")


def _run(env_kwargs: dict) -> tuple[bool, float | None]:
    """discovery+planner on the reference goal tree5 from layout pos1 (seed 0, noise 0.05): (realized, when the first
    robot had a plan, s)."""
    task = tasks.reference_task("tree5")
    env = minik_env.parallel_env(task.A, task.rho, task.collision_distance, max_steps=600, noise_level=0.05,
                                 **env_kwargs)
    team = make_controller("discovery+planner")
    observations = start_episode(env, team, seed=0, initial_poses=tasks.reference_layout("pos1"))
    planned_at = None
    for _ in step_episode(env, team, observations):
        if planned_at is None and any(np.isfinite(m.controller.target).all() for m in team.members.values()):
            planned_at = env.time
    return bool(env.realized and env.hold >= env.config.hold_steps), planned_at


def test_the_planner_on_provisional_estimates_plans_sooner_and_realizes_the_goal():
    realized, planned_at = _run({})  # the default: provisional_lever=2
    realized_plain, planned_plain = _run({"provisional_lever": None})
    assert realized and realized_plain
    assert planned_at <= planned_plain - 1.5


def test_the_env_measures_the_errors_of_its_provisional_placements_apart_from_the_known_ones():
    task = tasks.reference_task("tree5")
    for lever in (None, 2.0):
        env = minik_env.parallel_env(task.A, task.rho, task.collision_distance, noise_level=0.05,
                                     provisional_lever=lever)
        env.reset(seed=0, options={"initial_poses": tasks.reference_layout("pos1")})
        turn = {agent: np.array([0.0, 1.0], dtype=np.float32) for agent in env.agents}
        seen_provisional = False
        for _ in range(40):  # 4 s of turning in place: placed provisionally, not yet all known
            env.step(turn)
            provisional = env.estimate_errors(provisional=True)
            known = env.estimate_errors()
            assert not (~np.isnan(provisional) & ~np.isnan(known)).any()  # a robot is one or the other
            seen_provisional |= bool((~np.isnan(provisional)).any())
            assert np.nanmax(provisional, initial=0.0) < 0.6  # first guesses: 0.50 m at most from this start
        assert seen_provisional == (lever is not None)
        assert not env.known_matrix().all()


def test_the_law_runs_the_same_episode_with_provisional_estimates_as_without():
    """The law and its discovery read no flag of 0.5 and the same ages: their actions, and so the episode, are the
    same (layout pos9: two groups beyond the cameras' range, so the searcher's stops, which read the ages, act)."""
    task = tasks.reference_task("cycle5")
    poses = []
    for lever in (None, 2.0):
        env = minik_env.parallel_env(task.A, task.rho, task.collision_distance, noise_level=0.05, max_steps=450,
                                     provisional_lever=lever)
        team = make_controller("discovery+law")
        observations = start_episode(env, team, seed=0, initial_poses=tasks.reference_layout("pos9"))
        trace = [env.true_poses()]
        for _ in step_episode(env, team, observations):
            trace.append(env.true_poses())
        poses.append(np.array(trace))
    assert poses[0].shape == poses[1].shape and poses[0].shape[0] > 400
    np.testing.assert_array_equal(poses[0], poses[1])


def test_over_a_link_that_loses_messages_the_planner_waits_for_knowledge():
    """Over a lossy link only trusted pair estimates are passed on, so the provisional chains of different robots
    differ: on path5 from pos8 at a message drop of 0.1 the robots that placed everyone stood still while the others
    never placed them (600 s, the goal missed). A robot that misses statuses reads provisional estimates no more, and
    the team realizes the goal as without them; over a perfect link it reads them."""
    task = tasks.reference_task("path5")
    for drop, expected in ((0.0, True), (0.1, False)):
        env = minik_env.parallel_env(task.A, task.rho, task.collision_distance, max_steps=600, noise_level=0.05,
                                     comm_drop_rate=drop)
        team = make_controller("discovery+planner")
        observations = start_episode(env, team, seed=0, initial_poses=tasks.reference_layout("pos8"))
        for _ in step_episode(env, team, observations):
            pass
        assert env.realized and env.hold >= env.config.hold_steps, drop
        assert all(m.controller.reads_provisional == expected for m in team.members.values()), drop
