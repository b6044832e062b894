"""Tests of dead reckoning: exact arcs, agreement with the world in free space, reproducible drift, validation."""

from __future__ import annotations

import numpy as np
import pytest

from minik_env.config import EnvConfig
from minik_env.geometry import world_to_body, wrap_angle
from minik_env.odometry import Odometry
from minik_env.world import World


def test_starts_at_origin_and_integrates_exact_arcs():
    odometry = Odometry(3)
    np.testing.assert_array_equal(odometry.poses, np.zeros((3, 3)))
    for _ in range(10):  # straight, quarter circle of radius 1 in 10 updates, turn on the spot
        odometry.update(np.array([0.2, np.pi / 2, 0.0]), np.array([0.0, np.pi / 2, -1.0]), 0.1)
    np.testing.assert_allclose(odometry.poses[0], [0.2, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(odometry.poses[1], [1.0, 1.0, np.pi / 2], atol=1e-12)
    np.testing.assert_allclose(odometry.poses[2], [0.0, 0.0, -1.0], atol=1e-12)
    odometry.reset()
    np.testing.assert_array_equal(odometry.poses, np.zeros((3, 3)))


def _free_drive(world: World, odometry: Odometry, seed: int, steps: int = 200):
    rng = np.random.default_rng(seed)
    n = world.n
    start = np.c_[np.arange(n) * 6.0, rng.uniform(-1, 1, n), rng.uniform(-np.pi, np.pi, n)]
    world.reset(start)
    odometry.reset()
    for _ in range(steps):
        contacts = world.step(rng.uniform(-0.1, 0.2, n), rng.uniform(-1.0, 1.0, n))
        assert not contacts.any()
        odometry.update(*world.body_velocities.T, world.config.dt)
    return start


def test_noiseless_odometry_matches_the_world_in_free_space():
    config = EnvConfig(arena=None)
    n = 5
    world, odometry = World(n, config), Odometry(n)
    start = _free_drive(world, odometry, seed=3)
    truth = world.poses
    expected_xy = world_to_body(start, truth[:, :2])  # true pose in each robot's F^i(0)
    expected_theta = wrap_angle(truth[:, 2] - start[:, 2])
    assert np.abs(odometry.poses[:, :2] - expected_xy).max() < 1e-3
    assert np.abs(wrap_angle(odometry.poses[:, 2] - expected_theta)).max() < 1e-3
    # in fact to rounding error
    np.testing.assert_allclose(odometry.poses[:, :2], expected_xy, atol=1e-9)
    assert np.linalg.norm(expected_xy, axis=1).min() > 0.5  # every robot did go somewhere


def test_noisy_odometry_drifts_reproducibly():
    config = EnvConfig(arena=None)
    n = 5

    def run(noise: float, seed: int) -> np.ndarray:
        world = World(n, config)
        odometry = Odometry(n, noise=noise, rng=np.random.default_rng(seed))
        _free_drive(world, odometry, seed=7)
        return odometry.poses

    exact = run(0.0, 0)
    drifted = run(0.05, 11)
    drift = np.linalg.norm(drifted[:, :2] - exact[:, :2], axis=1)
    assert drift.max() > 1e-3
    np.testing.assert_array_equal(drifted, run(0.05, 11))
    assert not np.array_equal(drifted, run(0.05, 12))
    assert np.linalg.norm(run(0.2, 11)[:, :2] - exact[:, :2], axis=1).mean() > drift.mean()


def test_bad_inputs_raise():
    odometry = Odometry(2)
    with pytest.raises(ValueError, match="v_body must have shape"):
        odometry.update(np.zeros(3), np.zeros(2), 0.1)
    with pytest.raises(ValueError, match="omega must be finite"):
        odometry.update(np.zeros(2), np.array([0.0, np.nan]), 0.1)
    with pytest.raises(ValueError, match="dt"):
        odometry.update(np.zeros(2), np.zeros(2), 0.0)
    np.testing.assert_array_equal(odometry.poses, np.zeros((2, 3)))
    with pytest.raises(ValueError, match="noise"):
        Odometry(2, noise=-0.1)
    with pytest.raises(ValueError, match="n must be"):
        Odometry(0)


@pytest.mark.parametrize("source", ["encoder", "exact"])
def test_encoder_odometry_drifts_when_a_wall_blocks_the_robot(source):
    import minik_env

    # robot 0 faces the wall at x = 6 from 1 m away and drives on for 20 s (4 m of commanded travel)
    env = minik_env.parallel_env(np.ones((2, 2)) - np.eye(2), 3.0, observation="oracle", odometry=source)
    env.reset(seed=0, options={"initial_poses": [[5.0, 0.0, 0.0], [0.0, 5.0, 0.0]]})
    for _ in range(200):
        env.step({"robot_0": np.array([1.0, 0.0], dtype=np.float32), "robot_1": np.zeros(2, dtype=np.float32)})
    travelled = env.true_poses()[0, 0] - 5.0
    odometry_x = env.odometry.poses[0, 0]
    assert 0.6 < travelled < 0.8  # stopped by the wall (its radius from it)
    if source == "encoder":
        assert odometry_x == pytest.approx(200 * 0.1 * env.config.v_max)  # counts every commanded wheel turn
    else:
        assert odometry_x == pytest.approx(travelled, abs=1e-6)
    assert env.odometry_errors() == pytest.approx([abs(odometry_x - travelled), 0.0], abs=1e-6)


def test_odometry_errors_are_taken_in_each_robots_initial_frame():
    import minik_env

    # robot 0 faces the wall at y = 10 from 1 m away (heading pi/2) and drives on for 10 s: its odometry counts 2 m
    # along its own x axis, the world lets it move about 0.7 m along the world's y axis
    env = minik_env.parallel_env(np.ones((2, 2)) - np.eye(2), 3.0, observation="oracle")
    with pytest.raises(RuntimeError, match="reset"):
        env.odometry_errors()
    env.reset(seed=0, options={"initial_poses": [[0.0, 9.0, np.pi / 2], [-5.0, 0.0, 1.0]]})
    assert env.odometry_errors() == pytest.approx([0.0, 0.0])
    for _ in range(100):
        env.step({"robot_0": np.array([1.0, 0.0], dtype=np.float32), "robot_1": np.zeros(2, dtype=np.float32)})
    moved = env.true_poses()[0, 1] - 9.0
    assert 0.6 < moved < 0.8
    assert env.odometry_errors() == pytest.approx([2.0 - moved, 0.0], abs=1e-6)


def test_encoder_and_exact_odometry_agree_in_free_space():
    import minik_env

    runs = []
    for source in ("encoder", "exact"):
        env = minik_env.parallel_env(np.ones((3, 3)) - np.eye(3), 3.0, odometry=source)
        obs, _ = env.reset(seed=4)
        rng = np.random.default_rng(0)
        for _ in range(30):
            obs, *_ = env.step({a: rng.uniform(-0.3, 0.3, 2).astype(np.float32) for a in env.agents})
        assert not env.contacts().any()
        runs.append((env.odometry.poses, obs))
    np.testing.assert_allclose(runs[0][0], runs[1][0], atol=1e-9)


def test_placement_errors_count_a_jump_of_a_robots_own_odometry_only_where_it_misplaces_the_others():
    """Robot 0's odometry missed a 1 m push. Placed through its odometry, its correct initial-frame estimate of robot 1
    is 1 m off relative to itself, while an estimate refitted in its jumped odometry frame is right; with exact
    odometry the placement error is the error of the position in the initial frame. Unknown pairs and the diagonal
    are NaN."""
    from minik_env.geometry import body_to_world, placement_errors

    def placed(estimated, odometry):  # (N, N, 2) in each robot's body frame, as Estimates.rel holds them
        return world_to_body(odometry[:, None, :], estimated)

    rng = np.random.default_rng(0)
    poses = np.column_stack([rng.uniform(-5, 5, (3, 2)), rng.uniform(-np.pi, np.pi, 3)])  # (N, 3) true, now
    starts = np.column_stack([rng.uniform(-5, 5, (3, 2)), rng.uniform(-np.pi, np.pi, 3)])  # true initial frames
    truth = world_to_body(starts[:, None, :], poses[None, :, :2])  # (N, N, 2) j in F^i(0)
    exact = np.column_stack([world_to_body(starts, poses[:, :2]), wrap_angle(poses[:, 2] - starts[:, 2])])
    off = np.array([[0.0, 0.05], [0.0, 0.0], [0.02, 0.0]])  # estimate errors in the initial frames
    known = ~np.eye(3, dtype=bool)
    expected = np.repeat(np.linalg.norm(off, axis=1)[:, None], 3, axis=1)
    np.fill_diagonal(expected, np.nan)
    np.testing.assert_allclose(placement_errors(placed(truth + off[:, None, :], exact), known, poses), expected,
                               atol=1e-12)
    jumped = exact.copy()
    jumped[0, :2] += [0.6, 0.8]  # robot 0 thinks it is 1 m from where it is in F^0(0)
    errors = placement_errors(placed(truth, jumped), known, poses)
    assert errors[0, 1] == pytest.approx(1.0) and errors[1, 0] == pytest.approx(0.0, abs=1e-12)
    frame = starts[0].copy()  # robot 0's odometry frame after the push: F^0(0) moved by the push
    frame[:2] = body_to_world(starts[0], np.array([-0.6, -0.8]))
    refit = world_to_body(frame, poses[:, :2])  # (N, 2) its estimates refitted in that frame
    assert placement_errors(placed(refit[None].repeat(3, 0), jumped), known, poses)[0, 1] == pytest.approx(
        0.0, abs=1e-12)
    known[0, 1] = False
    assert np.isnan(placement_errors(placed(truth, exact), known, poses)[0, 1])
