"""End-to-end: the law realizes reference goals in the pymunk environment (oracle and on-board sensing)."""

import pytest

import minik_env
from controllers import make_controller
from evaluation.episode import run_episode
from minik_env import tasks

CASES = [(goal, layout) for goal in ("tree5", "edge_plus_path3") for layout in (1, 2, 3)]


@pytest.mark.parametrize("goal, layout", CASES)
def test_law_realizes_with_oracle_observations_without_collision(goal, layout):
    task = tasks.reference_task(goal)
    env = minik_env.parallel_env(task.A, task.rho, observation="oracle", max_steps=6000)  # 600 s
    record, _ = run_episode(env, make_controller("law"), seed=0, initial_poses=tasks.reference_layout(layout))
    assert record.realized, record
    assert record.time_to_realize <= 600.0
    assert record.collisions == 0 and record.wall_contacts == 0
    assert record.min_separation > 2 * env.config.radius


@pytest.mark.parametrize("goal, layout", CASES)
def test_discovery_then_law_realizes_with_onboard_sensing(goal, layout):
    task = tasks.reference_task(goal)
    env = minik_env.parallel_env(task.A, task.rho, observation="onboard", noise_model="gaussian_relative",
                                 noise_level=0.01, max_steps=6000)
    record, trace = run_episode(env, make_controller("discovery+law"), seed=0,
                                initial_poses=tasks.reference_layout(layout))
    assert record.realized, record
    assert record.collisions == 0
    assert record.estimate_error < 0.1  # completed positions stay accurate while the robots move
    assert not record.realized_on_estimates_not_truth


def test_exploring_discovery_connects_teams_the_camera_cannot_see_across():
    # pos9 starts as two groups more than 4 m (the camera's range) apart: turning in place alone never completes
    # the transforms; the exploration legs of Discovery bring the groups into view.
    task = tasks.reference_task("tree5")
    env = minik_env.parallel_env(task.A, task.rho, max_steps=6000)
    record, _ = run_episode(env, make_controller("discovery+law"), seed=0, initial_poses=tasks.reference_layout(9))
    assert record.realized and record.collisions == 0
    short = minik_env.parallel_env(task.A, task.rho, max_steps=600)
    stuck, _ = run_episode(short, make_controller("discovery:explore=false+law"), seed=0,
                           initial_poses=tasks.reference_layout(9))
    assert not stuck.realized and stuck.known_fraction < 1.0
