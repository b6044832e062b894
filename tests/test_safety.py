"""The collision barrier (controllers.safety.barrier_filter) and the safety layer ``safe+SPEC``."""

import numpy as np
import pytest

import minik_env
from controllers import make_controller
from controllers.base import Team
from controllers.safety import PassHints, SafetyFilter, barrier_filter, centre_speed_limits
from evaluation.episode import run_episode

V_MAX, SAFETY, STOP, BIAS = 0.2, 1.0, 0.7, 0.5


def one_other(position):
    """The ego robot 0 at the origin and robot 1 at ``position``: rel ``(1, 2, 2)``."""
    return np.array([[[0.0, 0.0], position]])


def test_the_barrier_caps_the_approach_and_pushes_right():
    towards = np.array([[V_MAX, 0.0]])
    for distance in (0.8, 0.6):  # inside the safety distance: capped; inside the stop distance: backs away
        u, blocked = barrier_filter(towards, one_other([distance, 0.0]), np.array([0]), V_MAX, SAFETY, STOP, BIAS)
        cap = V_MAX * (distance - STOP) / (SAFETY - STOP)
        assert blocked[0] and u[0, 0] == pytest.approx(cap)
        assert u[0, 1] == pytest.approx(-BIAS * V_MAX)  # to the right of the robot ahead (x ahead, y left)
    for position, velocity in (([1.2, 0.0], towards), ([0.8, 0.0], -towards), ([0.0, 0.8], towards)):
        u, blocked = barrier_filter(velocity, one_other(position), np.array([0]), V_MAX, SAFETY, STOP, BIAS)
        assert not blocked[0] and np.array_equal(u, velocity)  # far, moving away, or passing: unchanged
    u, blocked = barrier_filter(towards, one_other([0.8, 0.0]), np.array([0]), V_MAX, SAFETY, STOP, BIAS,
                                known=np.array([[True, False]]))
    assert not blocked[0] and np.array_equal(u, towards)  # a robot it does not know is not a barrier


def test_the_barrier_passes_a_still_robot_on_the_nearer_side_at_the_wish_speed():
    """Round a robot that stands still the push follows the side the wish leans to (here its left) at the wish's
    speed; round a moving one it keeps right at bias v_max (the roundabout)."""
    wish = np.array([[V_MAX * np.cos(0.3), V_MAX * np.sin(0.3)]])  # ahead and a little to the left
    ahead, own = one_other([0.8, 0.0]), np.array([0])
    cap = V_MAX * (0.8 - STOP) / (SAFETY - STOP)
    moving, _ = barrier_filter(wish, ahead, own, V_MAX, SAFETY, STOP, BIAS, still=np.array([[False, False]]))
    assert moving[0] == pytest.approx([cap, -BIAS * V_MAX])
    parked, blocked = barrier_filter(wish, ahead, own, V_MAX, SAFETY, STOP, BIAS, still=np.array([[False, True]]))
    assert blocked[0] and parked[0] == pytest.approx([cap, V_MAX])
    behind_right = np.array([[V_MAX * np.cos(0.3), -V_MAX * np.sin(0.3)]])
    parked, _ = barrier_filter(behind_right, ahead, own, V_MAX, SAFETY, STOP, BIAS, still=np.array([[False, True]]))
    assert parked[0] == pytest.approx([cap, -V_MAX])


def test_the_barrier_passes_a_moving_robot_the_way_the_sense_says():
    """sense +1 (or None) keeps right of a moving robot ahead, -1 keeps left, each at bias v_max."""
    towards, ahead, own = np.array([[V_MAX, 0.0]]), one_other([0.8, 0.0]), np.array([0])
    cap = V_MAX * (0.8 - STOP) / (SAFETY - STOP)
    for sense, sideways in ((None, -1.0), (np.array([[1.0, 1.0]]), -1.0), (np.array([[1.0, -1.0]]), 1.0)):
        u, blocked = barrier_filter(towards, ahead, own, V_MAX, SAFETY, STOP, BIAS, sense=sense)
        assert blocked[0] and u[0] == pytest.approx([cap, sideways * BIAS * V_MAX])


class Forward:
    """Every robot drives straight ahead at full speed."""

    def reset(self, spec):
        pass

    def __call__(self, observations):
        return {name: np.array([1.0, 0.0], dtype=np.float32) for name in observations}


def test_the_safety_layer_stops_a_head_on_collision_and_passes_free_actions():
    def episode(team):
        env = minik_env.parallel_env([[0, 0], [0, 0]], 3.0, observation="oracle", arena=None, max_steps=150)
        record, trace = run_episode(env, team, seed=0, initial_poses=[[0.0, 0.0, 0.0], [3.0, 0.0, np.pi]])
        return record, trace

    bare, _ = episode(Team(Forward))
    assert bare.collisions >= 1
    safe, trace = episode(Team(lambda: SafetyFilter(Forward())))
    assert safe.collisions == 0
    gaps = np.linalg.norm(trace.trajectory[:, 0, :2] - trace.trajectory[:, 1, :2], axis=1)
    assert gaps.min() > 0.6  # held near the stop distance (0.7 m, centre to centre), bodies touch at 0.42
    assert gaps[10] == pytest.approx(3.0 - 2 * 10 * 0.1 * 0.2, abs=1e-6)  # far apart: full speed, unchanged


class Drive:
    """Robot i drives straight at full speed, forwards where ``ahead[i]``, else backwards."""

    def __init__(self, ahead):
        self.ahead = ahead

    def reset(self, spec):
        self.index = spec.index

    def __call__(self, observations):
        return {name: np.array([1.0 if self.ahead[self.index[name]] else -1.0, 0.0], dtype=np.float32)
                for name in observations}


@pytest.mark.parametrize("ahead", [(True, False), (False, False)])
def test_the_safety_layer_filters_a_reversing_robot_as_the_same_robot_facing_the_other_way(ahead):
    """Robots that back into each other drive the centre paths of robots driving head-on into each other: the layer
    shapes the velocity of the end that leads. Before, it shaped the front's: a reversing robot's push went to the
    other side of its travel, so a reversing robot and one driving forwards sidestepped together, and two robots
    backing into each other behind ppo8-guided stayed 0.7 m apart for 100 s (random8-g4 seed 3)."""
    def centres(ahead):
        env = minik_env.parallel_env([[0, 0], [0, 0]], 3.0, observation="oracle", arena=None, max_steps=200)
        headings = [0.0 if ahead[0] else np.pi, np.pi if ahead[1] else 0.0]  # the leading ends face each other
        poses = [[0.0, 0.0, headings[0]], [3.0, 0.4, headings[1]]]  # slightly offset: they pass round each other
        record, trace = run_episode(env, Team(lambda: SafetyFilter(Drive(ahead))), seed=0, initial_poses=poses)
        assert record.collisions == 0
        return trace.trajectory[:, :, :2]

    forward, reversing = centres((True, True)), centres(ahead)
    np.testing.assert_allclose(reversing, forward, atol=1e-6)
    gaps = np.linalg.norm(reversing[:, 0] - reversing[:, 1], axis=1)
    assert gaps.min() > 0.6 and reversing[-1, 0, 0] > 3.0 and reversing[-1, 1, 0] < 0.0  # they passed each other


class PlannedDrive(Drive):
    """Both robots drive forwards, and say what their plan tells a barrier (``pass_hints``, as a guided policy's
    planner does): the way round each other, and how far the band towards the other moves in."""

    def __init__(self, sense, shift=0.0):
        super().__init__((True, True))
        self.pass_hints = PassHints(np.zeros(2, dtype=bool), np.full(2, float(sense)), np.full(2, float(shift)))


def gap_turn(trajectory):
    """The angle (rad, counter-clockwise > 0) that the gap from robot 0 to robot 1 sweeps over a trajectory."""
    gap = trajectory[:, 1, :2] - trajectory[:, 0, :2]
    return float(np.unwrap(np.arctan2(gap[:, 1], gap[:, 0]))[[0, -1]] @ [-1.0, 1.0])


def test_the_safety_layer_passes_the_way_the_wrapped_controllers_plan_turns_the_pair():
    """A controller with a plan (``pass_hints``) has its robots passed round each other the way the plan turns them
    and its band moved in where the plan needs; without hints, the right-hand rule. The right-hand rule against a
    guided policy whose plan turned a pair clockwise held the two 0.65 m apart until the 600 s time-out (tree5 pos6, the
    image-matched sensor)."""
    def episode(controller):
        env = minik_env.parallel_env([[0, 0], [0, 0]], 3.0, observation="oracle", arena=None, max_steps=250)
        poses = [[0.0, 0.0, 0.0], [3.0, 0.05, np.pi]]  # head-on, nearly on one line
        record, trace = run_episode(env, Team(lambda: SafetyFilter(controller())), seed=0, initial_poses=poses)
        assert record.collisions == 0
        gaps = np.linalg.norm(trace.trajectory[:, 0, :2] - trace.trajectory[:, 1, :2], axis=1)
        return gap_turn(trace.trajectory), gaps.min()

    right, right_gap = episode(lambda: Drive((True, True)))
    counter, counter_gap = episode(lambda: PlannedDrive(+1))
    clockwise, clockwise_gap = episode(lambda: PlannedDrive(-1))
    # turned aside they pass each other, each pair its way round (the goal, apart, ends the episode)
    assert right > 1.5 and counter == pytest.approx(right) and clockwise < -1.5
    assert clockwise_gap == pytest.approx(right_gap, abs=0.01) and right_gap > 0.6
    _, moved_in_gap = episode(lambda: PlannedDrive(+1, shift=0.2))  # the band moved in by 0.2 m
    assert right_gap - 0.25 < moved_in_gap < right_gap - 0.1


def test_safe_specs_compose_and_refuse_bad_parameters():
    controller = make_controller("discovery+safe:safety_distance=1.2+law")
    assert controller.spec == "discovery+safe:safety_distance=1.2+law"
    with pytest.raises(ValueError, match="safety_distance must exceed stop_distance"):
        make_controller("safe:safety_distance=0.5+law")


def reference_barrier(u, rel, own, v_max, safety_distance, stop_distance, bias, known=None):
    """:func:`barrier_filter` as first written: a round for every robot, nearest first, none skipped."""
    m = np.arange(len(own))
    others = np.array(rel, dtype=float)
    others[m, own] = np.inf
    if known is not None:
        others[~known] = np.inf
    d = np.linalg.norm(others, axis=2)
    finite = np.isfinite(d)
    normal = np.where(finite[..., None], others / np.where(finite, d, 1.0)[..., None], 0.0)
    allowed = v_max * (d - stop_distance) / (safety_distance - stop_distance)
    u = np.array(u, dtype=float)
    blocked = np.zeros(len(own), dtype=bool)
    for j in np.argsort(d, axis=1).T:
        n_j, d_j, cap = normal[m, j], d[m, j], allowed[m, j]
        excess = (u * n_j).sum(axis=1) - cap
        blocking = (d_j < safety_distance) & (excess > 0.0)
        right = np.stack([n_j[:, 1], -n_j[:, 0]], axis=1)
        push = np.maximum(bias * v_max - (u * right).sum(axis=1), 0.0)
        u = u - np.where(blocking, excess, 0.0)[:, None] * n_j + np.where(blocking, push, 0.0)[:, None] * right
        blocked |= blocking
    return u, blocked


@pytest.mark.parametrize("n", [2, 5, 9])
def test_the_barrier_equals_its_every_round_reference_on_random_scenes(n):
    rng = np.random.default_rng(n)
    for _ in range(200):
        m = rng.integers(1, n + 1)
        own = rng.choice(n, size=m, replace=False)
        rel = rng.uniform(-1.5, 1.5, (m, n, 2))  # many robots inside the safety distance, some beyond
        rel[np.arange(m), own] = 0.0
        known = rng.uniform(size=(m, n)) < 0.8
        u = rng.uniform(-V_MAX, V_MAX, (m, 2))
        got, got_blocked = barrier_filter(u, rel, own, V_MAX, SAFETY, STOP, BIAS, known)
        want, want_blocked = reference_barrier(u, rel, own, V_MAX, SAFETY, STOP, BIAS, known)
        np.testing.assert_array_equal(got, want)
        np.testing.assert_array_equal(got_blocked, want_blocked)


def test_the_barrier_takes_an_empty_batch():
    u, blocked = barrier_filter(np.zeros((0, 2)), np.zeros((0, 3, 2)), np.zeros(0, dtype=int), V_MAX, SAFETY, STOP,
                                BIAS)
    assert u.shape == (0, 2) and blocked.shape == (0,)


def test_centre_speed_limits_bound_the_centres_approach_ahead_and_behind():
    # robot 0 at the origin heading +x; safety 1.0, stop 0.5, v_max 0.2 (cap 0.2 (d - 0.5) / 0.5)
    def limits(*others):
        rel = np.array([[[0.0, 0.0], *others]])
        return tuple(float(x[0]) for x in centre_speed_limits(rel, np.array([0]), 0.2, 1.0, 0.5))

    assert limits([2.0, 0.0]) == (-0.2, 0.2)  # beyond the safety distance: only the speed limit
    lo, hi = limits([0.75, 0.0])  # dead ahead at 0.75 m: cap 0.1
    assert lo == -0.2 and hi == pytest.approx(0.1)
    lo, hi = limits([0.6 * 0.75, 0.8 * 0.75])  # the same distance at 53 deg: the centre closes at 0.6 v
    assert hi == pytest.approx(0.1 / 0.6)
    assert limits([0.0, 0.75]) == (-0.2, 0.2)  # abeam: driving along the heading neither closes nor opens
    lo, hi = limits([-0.75, 0.0])  # behind: reversing is bounded instead
    assert lo == pytest.approx(-0.1) and hi == 0.2
    lo, hi = limits([0.4, 0.0])  # inside the stop distance ahead: it must back away
    assert hi == pytest.approx(-0.04) and lo == -0.2
    assert limits([0.4, 0.0], [-0.4, 0.0]) == (0.0, 0.0)  # pinched front and back: stand still
    assert limits([np.nan, np.nan]) == (-0.2, 0.2)  # an unknown robot bounds nothing
    rel = np.random.default_rng(0).uniform(-1.5, 1.5, (50, 6, 2))  # the bounds keep every approach within the cap
    lo, hi = centre_speed_limits(rel, np.zeros(50, dtype=int), 0.2, 1.0, 0.5)
    d = np.linalg.norm(rel[:, 1:], axis=2)
    cos = rel[:, 1:, 0] / d
    for v in (lo, hi):
        ok = (d >= 1.0) | (v[:, None] * cos <= 0.2 * (d - 0.5) / 0.5 + 1e-12) | (lo == hi)[:, None]
        assert ok.all()


class TurnAway:
    """Robot 0 drives ahead at full speed turning right as fast as it can; the others stand still."""

    def reset(self, spec):
        pass

    def __call__(self, observations):
        return {name: np.array([1.0, -1.0] if name == "robot_0" else [0.0, 0.0], dtype=np.float32)
                for name in observations}


def test_the_safety_layer_bounds_the_centres_approach_not_only_the_look_ahead_points():
    # a neighbour 0.85 m away at 45 deg to the left, the robot turning right at full speed: the look-ahead point
    # (0.1 m ahead) closes at cos45 (0.2 - 0.1 omega_max) = 0.067 m/s, under the barrier's cap 0.2 (0.85 - 0.7) / 0.3
    # = 0.1, but the centre at cos45 0.2 = 0.141: its forward speed is bounded to 0.1 / cos45
    env = minik_env.parallel_env([[0, 1], [1, 0]], 3.0, observation="oracle", arena=None)
    gap = 0.85 / np.sqrt(2)
    obs, _ = env.reset(seed=0, options={"initial_poses": [[0.0, 0.0, 0.0], [gap, gap, 0.0]]})
    spec = env.team_spec()
    safe = SafetyFilter(TurnAway())
    safe.reset(spec)
    action = safe(obs)
    assert action["robot_0"][0] == pytest.approx(0.1 / np.cos(np.pi / 4) / spec.v_max, rel=1e-5)
    assert action["robot_0"][1] == pytest.approx(-1.0) and safe.blocked_steps == 1
    u = np.array([[spec.v_max, -0.1 * spec.omega_max]])  # what the barrier alone sees: not blocked
    assert not barrier_filter(u, one_other([gap, gap]), np.array([0]), spec.v_max, SAFETY, STOP, BIAS)[1][0]
    np.testing.assert_array_equal(action["robot_1"], [0.0, 0.0])


def test_the_safety_layer_passes_on_what_the_discovery_asks_its_controller():
    # discovery+safe+planner: the discovery reads the planner's link judgement and whether it is lost through the
    # safety layer (one robot's layer wraps one robot's planner)
    from controllers.planner import RelabelPlanner
    from controllers.safety import SafetyFilter

    planner = RelabelPlanner()
    layer = SafetyFilter(planner)
    assert (layer.poor_link, layer.lost) == (False, False)
    planner.poor_link, planner.lost = True, True
    assert (layer.poor_link, layer.lost) == (True, True)
    assert layer.discovery_poor_link_omega == planner.discovery_poor_link_omega
