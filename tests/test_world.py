"""Tests of the pymunk world: free-space kinematics, saturation, collisions, walls, determinism, validation."""

from __future__ import annotations

import numpy as np
import pytest

from minik_env.config import EnvConfig
from minik_env.geometry import pairwise_distances, wrap_angle
from minik_env.world import COLLISION_SLOP, World

OPEN = EnvConfig(arena=None)


def unicycle(poses: np.ndarray, v: np.ndarray, omega: np.ndarray, dt: float) -> np.ndarray:
    """Exact unicycle integration with (v, omega) constant over dt."""
    theta = poses[:, 2]
    chord = v * dt * np.sinc(omega * dt / 2 / np.pi)
    return np.stack([poses[:, 0] + chord * np.cos(theta + omega * dt / 2),
                     poses[:, 1] + chord * np.sin(theta + omega * dt / 2),
                     wrap_angle(theta + omega * dt)], axis=1)


def spread_poses(n: int, rng: np.random.Generator, spacing: float = 5.0) -> np.ndarray:
    return np.c_[np.arange(n) * spacing, np.zeros(n), rng.uniform(-np.pi, np.pi, n)]


def pose_error(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    return np.abs(a[:, :2] - b[:, :2]).max(), np.abs(wrap_angle(a[:, 2] - b[:, 2])).max()


def test_free_space_motion_is_the_exact_unicycle():
    rng = np.random.default_rng(0)
    n = 5
    world = World(n, OPEN)
    start = spread_poses(n, rng)
    world.reset(start)
    np.testing.assert_array_equal(world.poses, start)
    reference = start.copy()
    for _ in range(200):
        v = rng.uniform(-OPEN.v_max, OPEN.v_max, n)
        omega = rng.uniform(-OPEN.omega_max, OPEN.omega_max, n)
        before = world.poses
        contacts = world.step(v, omega)
        assert not contacts.any()
        # each step from where the robot was, and the whole trajectory
        assert max(pose_error(world.poses, unicycle(before, v, omega, OPEN.dt))) < 1e-9
        reference = unicycle(reference, v, omega, OPEN.dt)
        np.testing.assert_allclose(world.body_velocities, np.c_[v, omega], atol=1e-9)
    pos_err, ang_err = pose_error(world.poses, reference)
    assert pos_err < 1e-6 and ang_err < 1e-6
    assert np.all(world.poses[:, 2] >= -np.pi) and np.all(world.poses[:, 2] < np.pi)
    assert world.total_contacts.sum() == 0


def test_first_step_from_rest_has_no_lag():
    world = World(1, OPEN)
    world.reset(np.zeros((1, 3)))
    world.step(np.array([OPEN.v_max]), np.zeros(1))
    np.testing.assert_allclose(world.poses[0], [OPEN.v_max * OPEN.dt, 0.0, 0.0], atol=1e-12)


def test_commands_are_saturated():
    world = World(2, OPEN)
    start = np.array([[0.0, 0.0, 0.0], [5.0, 0.0, 1.0]])
    world.reset(start)
    world.step(np.array([3.0, -3.0]), np.array([-10.0, 10.0]))
    v = np.array([OPEN.v_max, -OPEN.v_max])
    omega = np.array([-OPEN.omega_max, OPEN.omega_max])
    assert max(pose_error(world.poses, unicycle(start, v, omega, OPEN.dt))) < 1e-9
    np.testing.assert_allclose(world.body_velocities, np.c_[v, omega], atol=1e-9)


@pytest.mark.parametrize("offset", [0.0, 0.05, 0.1])
def test_head_on_robots_never_pass_through_each_other(offset):
    world = World(2, OPEN)
    world.reset(np.array([[-1.0, 0.0, 0.0], [1.0, offset, np.pi]]))
    radius = OPEN.radius
    min_distance = np.inf
    for _ in range(300):  # 30 s, both driving forward at full speed
        new = world.step(np.full(2, OPEN.v_max), np.zeros(2))
        np.testing.assert_array_equal(new, new.T)
        assert np.all(np.diag(new) == 0)
        poses = world.poses
        min_distance = min(min_distance, np.hypot(*(poses[0, :2] - poses[1, :2])))
        assert poses[0, 0] < poses[1, 0]
    assert min_distance >= 2 * radius - 1e-2
    # Discrete contact detection: the first overlap is at most one substep of closing speed (plus the slop).
    assert 2 * radius - min_distance <= 2 * OPEN.v_max * OPEN.dt / OPEN.substeps + COLLISION_SLOP + 1e-6
    np.testing.assert_array_equal(world.total_contacts, [[0, 1], [1, 0]])
    # they pushed each other to a standstill near the middle
    assert abs(world.poses[0, 0] + world.poses[1, 0]) < 1e-6
    np.testing.assert_allclose(world.body_velocities, 0.0, atol=1e-9)


def test_glancing_robots_slide_past_without_overlap():
    world = World(2, OPEN)
    world.reset(np.array([[-1.0, 0.0, 0.0], [1.0, 0.3, np.pi]]))  # centre lines 0.3 m < 2 radius apart
    for _ in range(200):
        world.step(np.full(2, OPEN.v_max), np.zeros(2))
        poses = world.poses
        assert np.hypot(*(poses[0, :2] - poses[1, :2])) >= 2 * OPEN.radius - 1e-2
    poses = world.poses
    assert poses[0, 0] > poses[1, 0] + 1.0  # deflected sideways and got by
    assert poses[1, 1] - poses[0, 1] >= 2 * OPEN.radius - 1e-2
    assert world.total_contacts[0, 1] == 1


def test_pusher_moves_a_robot_at_rest():
    world = World(2, OPEN)
    world.reset(np.array([[-1.0, 0.0, 0.0], [0.0, 0.0, 0.0]]))
    for _ in range(100):
        world.step(np.array([OPEN.v_max, 0.0]), np.zeros(2))
        poses = world.poses
        assert np.hypot(*(poses[0, :2] - poses[1, :2])) >= 2 * OPEN.radius - 1e-2
    assert world.poses[1, 0] > 0.1  # pushed forward
    assert world.poses[0, 0] < world.poses[1, 0]
    assert world.total_contacts[0, 1] == 1


def test_crowd_does_not_interpenetrate_and_counts_symmetric_contacts():
    n = 8
    config = EnvConfig()
    world = World(n, config)
    world.reset(np.c_[np.arange(n) % 4 * 1.0, np.arange(n) // 4 * 1.0, np.zeros(n)])
    total = np.zeros((n, n), dtype=int)
    for _ in range(400):  # everyone steers towards the centroid
        poses = world.poses
        to_centre = poses[:, :2].mean(axis=0) - poses[:, :2]
        bearing = wrap_angle(np.arctan2(to_centre[:, 1], to_centre[:, 0]) - poses[:, 2])
        total += world.step(np.full(n, config.v_max), 3.0 * bearing)
        distances = pairwise_distances(world.poses[:, :2]) + 10 * np.eye(n)
        assert distances.min() >= 2 * config.radius - 1e-2
    np.testing.assert_array_equal(world.total_contacts, total)
    np.testing.assert_array_equal(total, total.T)
    assert total.sum() > 0 and np.all(np.diag(total) == 0)


WALL_STARTS = {  # (x, y, theta) 1 m from a wall of the default arena (-14, 6, -10, 10), driving into it
    "east": (5.0, 0.0, 0.0),
    "east oblique": (5.0, 0.0, 0.3),
    "north": (0.0, 9.0, np.pi / 2),
    "west": (-13.0, 0.0, np.pi),
    "south oblique": (0.0, -9.0, -np.pi / 2 + 0.2),
}


@pytest.mark.parametrize("start", WALL_STARTS.values(), ids=WALL_STARTS.keys())
def test_robot_driving_into_a_wall_stays_inside(start):
    config = EnvConfig()
    assert config.arena == (-14.0, 6.0, -10.0, 10.0)
    xmin, xmax, ymin, ymax = config.arena
    world = World(1, config)
    start = np.array([start])
    world.reset(start)
    for _ in range(300):
        world.step(np.array([config.v_max]), np.zeros(1))
        x, y, _theta = world.poses[0]
        tolerance = 2 * COLLISION_SLOP
        assert xmin + config.radius - tolerance <= x <= xmax - config.radius + tolerance
        assert ymin + config.radius - tolerance <= y <= ymax - config.radius + tolerance
    assert world.wall_contacts[0] == 1
    assert world.total_contacts.sum() == 0


def test_open_plane_has_no_walls():
    world = World(1, OPEN)
    world.reset(np.array([[5.0, 0.0, 0.0]]))
    for _ in range(300):
        world.step(np.array([OPEN.v_max]), np.zeros(1))
    assert world.poses[0, 0] == pytest.approx(5.0 + 300 * OPEN.v_max * OPEN.dt)
    assert world.wall_contacts[0] == 0


def _drive(world: World, start: np.ndarray, seed: int, steps: int = 300) -> np.ndarray:
    rng = np.random.default_rng(seed)
    world.reset(start)
    n = len(start)
    for _ in range(steps):
        world.step(rng.uniform(-0.1, 0.3, n), rng.uniform(-1.5, 1.5, n))
    return world.poses


def test_deterministic_with_contacts_and_across_resets():
    n = 6
    start = np.c_[np.arange(n) % 3 * 0.6, np.arange(n) // 3 * 0.6, np.linspace(-3, 3, n)]
    a, b = World(n, EnvConfig()), World(n, EnvConfig())
    first = _drive(a, start, seed=1)
    np.testing.assert_array_equal(first, _drive(b, start, seed=1))
    contacts = a.total_contacts
    assert contacts.sum() > 0  # the check covers collisions
    np.testing.assert_array_equal(contacts, b.total_contacts)
    np.testing.assert_array_equal(first, _drive(a, start, seed=1))  # same world after reset
    np.testing.assert_array_equal(contacts, a.total_contacts)


def test_reset_clears_contacts_and_velocities():
    world = World(2, OPEN)
    world.reset(np.array([[-0.5, 0.0, 0.0], [0.5, 0.0, np.pi]]))
    for _ in range(20):
        world.step(np.full(2, OPEN.v_max), np.zeros(2))
    assert world.total_contacts[0, 1] == 1
    start = np.array([[0.0, 0.0, 1.0], [3.0, 0.0, -1.0]])
    world.reset(start)
    np.testing.assert_array_equal(world.poses, start)
    assert world.total_contacts.sum() == 0 and world.wall_contacts.sum() == 0
    np.testing.assert_array_equal(world.body_velocities, 0.0)


def test_bad_inputs_raise_and_leave_state_unchanged():
    world = World(3, OPEN)
    with pytest.raises(RuntimeError, match="reset"):
        world.step(np.zeros(3), np.zeros(3))
    with pytest.raises(ValueError, match=r"shape \(3, 3\)"):
        world.reset(np.zeros((2, 3)))
    bad = np.zeros((3, 3))
    bad[1, 2] = np.nan
    with pytest.raises(ValueError, match="finite"):
        world.reset(bad)
    start = np.array([[0.0, 0.0, 0.0], [2.0, 0.0, 0.0], [4.0, 0.0, 0.0]])
    world.reset(start)
    world.step(np.full(3, 0.1), np.full(3, 0.2))
    poses = world.poses
    for v, omega, message in [(np.zeros(2), np.zeros(3), "v must have shape"),
                              (np.zeros(3), np.zeros((3, 1)), "omega must have shape"),
                              (np.array([0.0, np.inf, 0.0]), np.zeros(3), "v must be finite")]:
        with pytest.raises(ValueError, match=message):
            world.step(v, omega)
        np.testing.assert_array_equal(world.poses, poses)
    with pytest.raises(ValueError, match="n must be"):
        World(0, OPEN)


class PerBodyWorld(World):
    """The straightforward reference of :meth:`World.step`: every body read and written one Python attribute at
    a time (the code before the batched read/write of pymunk.batch)."""

    def _read_poses(self) -> np.ndarray:
        h = self._h
        return np.array([(b.position.x + h * b.velocity.x, b.position.y + h * b.velocity.y,
                          b.angle + h * b.angular_velocity) for b in self._bodies])

    def step(self, v: np.ndarray, omega: np.ndarray) -> np.ndarray:
        import math

        v = np.clip(np.asarray(v, dtype=float), -self.config.v_max, self.config.v_max)
        omega = np.clip(np.asarray(omega, dtype=float), -self.config.omega_max, self.config.omega_max)
        h = self._h
        half = (0.5 * h) * omega
        chord_speed = (v * np.sinc(half / np.pi)).tolist()
        for control, w in zip(self._controls, omega.tolist()):
            control.angular_velocity = w
        log = self._contacts
        log.new[:] = 0
        start = self._poses
        for _ in range(self.config.substeps):
            for body, control, s, a in zip(self._bodies, self._controls, chord_speed, half.tolist()):
                chord = body.angle + h * body.angular_velocity + a
                control.velocity = (s * math.cos(chord), s * math.sin(chord))
            log.substep += 1
            self._space.step(h)
        log.total += log.new
        self._poses = self._read_poses()
        dtheta = self._poses[:, 2] - start[:, 2]
        mid = start[:, 2] + 0.5 * dtheta
        d = self._poses[:, :2] - start[:, :2]
        along = d[:, 0] * np.cos(mid) + d[:, 1] * np.sin(mid)
        self._velocities = np.stack([along / (self.config.dt * np.sinc(0.5 * dtheta / np.pi)),
                                     dtheta / self.config.dt], axis=1)
        return log.new.copy()


@pytest.mark.parametrize("n", [2, 5, 12])
def test_batched_step_is_bit_for_bit_the_per_body_reference(n):
    # crowded random scenes in a small arena: contacts between robots and with the walls on most steps
    config = EnvConfig(arena=(0.0, 4.0, 0.0, 4.0))
    rng = np.random.default_rng(n)
    starts = np.c_[np.arange(n) % 4 * 0.9 + 0.5, np.arange(n) // 4 * 0.9 + 0.5, rng.uniform(-np.pi, np.pi, n)]
    batched, reference = World(n, config), PerBodyWorld(n, config)
    for world in (batched, reference):
        world.reset(starts)
    contacts = 0
    for step in range(200):
        v, omega = rng.uniform(0.1, 0.3, n), rng.uniform(-1.5, 1.5, n)  # beyond the limits too: saturation
        # everyone steers to the centroid (robot contacts), then away from it (walls)
        to_centre = (batched.poses[:, :2].mean(axis=0) + 0.1) - batched.poses[:, :2]
        bearing = np.arctan2(to_centre[:, 1], to_centre[:, 0]) + (0.0 if step < 100 else np.pi)
        omega += 3.0 * wrap_angle(bearing - batched.poses[:, 2])
        new = batched.step(v, omega)
        np.testing.assert_array_equal(new, reference.step(v, omega))
        np.testing.assert_array_equal(batched.poses, reference.poses)
        np.testing.assert_array_equal(batched.body_velocities, reference.body_velocities)
        contacts += new.sum()
    np.testing.assert_array_equal(batched.wall_contacts, reference.wall_contacts)
    assert contacts > 0  # the scene did test contacts
    assert batched.wall_contacts.sum() > 0


def test_a_world_copied_or_pickled_mid_episode_goes_on_alike():
    import copy
    import pickle

    config = EnvConfig()
    world = World(4, config)
    world.reset(np.c_[np.arange(4) * 0.6, np.zeros(4), np.zeros(4)])  # touching neighbours: contacts ahead
    for _ in range(5):
        world.step(np.full(4, 0.2), np.array([0.5, -0.5, 0.5, -0.5]))
    copies = [copy.deepcopy(world), pickle.loads(pickle.dumps(world))]
    for _ in range(30):
        v, omega = np.full(4, 0.2), np.array([1.0, -1.0, 0.3, 0.0])
        new = world.step(v, omega)
        for other in copies:
            np.testing.assert_array_equal(other.step(v, omega), new)
            np.testing.assert_array_equal(other.poses, world.poses)
