"""controllers.planner: target search over relabellings, shared plan, drive with collision filter, closed loop."""

from __future__ import annotations

import dataclasses
import itertools
import math
import time

import numpy as np
import pytest

import minik_env
from controllers import RelabelPlanner, make_controller
from controllers.planner import (
    CUT_OFF_AFTER_TURNS,
    LOST_AFTER_TURNS,
    POLISH_FRACTION,
    SCREEN_FRACTION,
    TIE,
    VIOLATION_STEP,
    DriveConfig,
    PlanConfig,
    blind_behind,
    chiral_bend,
    circumcircle,
    descend,
    drive,
    enclosing_circle,
    fitted_drive,
    kabsch_angle,
    minimax_placement,
    pair_bands,
    pass_senses,
    plan_targets,
    polish,
    violations,
)
from evaluation.episode import run_episode
from minik_env import tasks
from minik_env.geometry import body_to_world, relative_positions, rotate
from minik_env.observation import Estimates, build_observations
from minik_env.spec import TeamSpec
from minik_env.task import Task

RHO, COLLISION, MARGIN = 3.0, 0.5, 0.4
LAW_FAILS = [("cycle5", k) for k in (1, 4, 5, 6, 9, 10)] + [("path5", 7)]


def fake_env(A: np.ndarray) -> TeamSpec:
    """What Controller.reset gets: the team spec of the task."""
    return TeamSpec.from_task(Task(A, RHO, COLLISION))


def observations(poses: np.ndarray, A: np.ndarray, known: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """Oracle-like observations at the start of an episode (odometry at the origin of every F^i(0))."""
    n = len(poses)
    known = np.ones((n, n), dtype=bool) if known is None else known
    obs = build_observations(np.zeros((n, 3)), Estimates(relative_positions(poses), known, np.zeros((n, n))), A, RHO)
    return {f"robot_{i}": obs[i] for i in range(n)}


def talk(ctrl, obs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """One step of ``ctrl`` over a perfect link: its broadcasts reach every other robot before the next step."""
    actions = ctrl(obs)
    sent = ctrl.outbox()
    ctrl.inbox({a: [(s, p) for s, p in sent.items() if s != a] for a in obs})
    return actions


def planning(ctrl, agent: str = "robot_0") -> RelabelPlanner:
    return ctrl.members[agent]


@pytest.mark.parametrize("goal", tasks.REFERENCE_GOALS)
@pytest.mark.parametrize("layout", [1, 5, 7])
def test_targets_realize_the_goal_on_robot_indices_with_the_margin(goal, layout):
    A = tasks.reference_goal(goal)
    start = tasks.reference_layout(layout)[:, :2]
    plan = plan_targets(A, start, RHO, COLLISION)
    margins = Task(A, RHO, COLLISION).pair_margins(plan.targets)  # A itself, robot r at targets[r]
    d = np.linalg.norm(plan.targets[:, None] - plan.targets[None], axis=-1)[np.triu_indices(5, 1)]
    assert plan.feasible and plan.candidates == 120
    assert margins.min() >= MARGIN - 1e-9 and d.min() >= COLLISION + MARGIN - 1e-9
    assert math.isclose(plan.travel, ((plan.targets - start) ** 2).sum())
    assert sorted(plan.permutation) == list(range(5))


def test_plan_is_deterministic_and_turns_with_the_frame():
    A = tasks.reference_goal("cycle5")
    start = tasks.reference_layout(1)[:, :2]  # collinear: only the chiral bend lets it leave the line
    first, again = plan_targets(A, start, RHO, COLLISION), plan_targets(A, start, RHO, COLLISION)
    assert np.array_equal(first.permutation, again.permutation) and np.array_equal(first.targets, again.targets)
    moved = plan_targets(A, rotate(0.7, start) + [3.0, -1.0], RHO, COLLISION)
    # to float32 rounding of the descent (offsets of metres: ~1e-6 m a step)
    assert np.allclose(moved.targets, rotate(0.7, first.targets) + [3.0, -1.0], atol=1e-4)
    assert math.isclose(moved.travel, first.travel, rel_tol=1e-5)


def test_local_search_beyond_exhaustive_max():
    A = tasks.reference_goal("cycle5")
    plan = plan_targets(A, tasks.reference_layout(4)[:, :2], RHO, COLLISION, PlanConfig(exhaustive_max=4))
    assert plan.feasible and plan.candidates < 120 and plan.candidates % 11 == 0  # rounds of 10 swaps + current


def test_violations_and_kabsch():
    y = np.array([[[0.0, 0.0], [2.0, 0.0]], [[0.0, 0.0], [2.9, 0.0]]])  # (2, 2, 2)
    adjacent = np.array([[0, 1], [1, 0]])
    assert np.allclose(violations(y, adjacent, RHO, COLLISION, MARGIN), [2.0 - 2.6, 2.9 - 2.6])
    points = np.random.default_rng(0).normal(size=(6, 2))
    assert math.isclose(kabsch_angle(points, rotate(-2.0, points) + 5.0), -2.0)


def test_drive_filter_yields_to_the_right_and_stops_at_the_target():
    config = DriveConfig(0.2, math.pi / 3, "near_identity", 0.1, 0.1, 0.3, 1.0, 0.6, 0.5)
    rel = np.array([[[0.0, 0.0], [0.7, 0.0]]])  # robot 1 straight ahead, inside the safety distance
    v, omega, _ = drive(np.array([[5.0, 0.0]]), rel, np.array([0]), config)  # target straight through it
    assert v[0] <= 0.2 * (0.7 - 0.6) / 0.4 + 1e-12 and omega[0] < 0  # slows down and turns right
    v, omega, distance = drive(np.array([[0.05, 0.05]]), np.zeros((1, 2, 2)) + [[[0, 0], [5, 5]]], np.array([0]),
                               config)
    assert v[0] == omega[0] == 0.0 and distance[0] < 0.1


def test_the_drive_does_not_carry_a_centre_towards_the_neighbours_it_is_pinched_between():
    # holdout u12-g3 seed 101 at 13282ed, robot 9 at 121.4 s (its own view): robot 1 0.41 m ahead-right, robot 2
    # 0.68 m ahead-left, robot 6 0.91 m behind, its target 4.1 m to the left. The barrier capped the look-ahead
    # point's approach, but the point swung left while the centre drove on (v = +0.094 m/s without the centre's
    # bound), and robot 9's body pushed robot 1 for 7 s
    config = DriveConfig(0.2, math.pi / 3, "near_identity", 0.1, 0.1, 0.3, 1.0, 0.7, 0.5)
    pinched = np.array([[[0.0, 0.0], [0.19, -0.36], [0.15, 0.66], [-0.90, 0.11]]])
    v, omega, _ = drive(np.array([[-0.99, 4.01]]), pinched, np.array([0]), config)
    assert v[0] == 0.0 and omega[0] != 0.0  # pinched front and back: it turns in place
    # a neighbour passed 0.85 m to the right does not slow the centre: the bound binds only on an approach
    ahead, passing = np.array([[5.0, 1.0]]), np.array([[[0.0, 0.0], [0.15, -0.84]]])
    free = np.array([[[0.0, 0.0], [50.0, 50.0]]])
    assert drive(ahead, passing, np.array([0]), config)[0][0] == drive(ahead, free, np.array([0]), config)[0][0] > 0


def test_the_reversible_drive_backs_towards_a_target_behind_instead_of_turning_round():
    def time_to_reach(mapping: str, target: np.ndarray) -> float:
        """A unicycle from the origin, heading 0, driven to ``target`` (kinematic, no neighbours)."""
        config = DriveConfig(0.2, math.pi / 3, mapping, 0.1, 0.1, 0.3, 1.0, 0.7, 0.5)
        xy, heading, far = np.zeros(2), 0.0, np.array([[[0.0, 0.0], [50.0, 50.0]]])
        for step in range(1, 400):
            v, omega, distance = drive(rotate(-heading, target - xy)[None], far, np.array([0]), config)
            if distance[0] < config.tolerance:
                return step * 0.1
            xy = xy + 0.1 * v[0] * np.array([math.cos(heading), math.sin(heading)])
            heading += 0.1 * omega[0]
        return math.inf

    behind_left = np.array([-2.0, 1.0])  # 2.24 m away: 11.2 s at v_max
    reversible, near_identity = time_to_reach("reversible", behind_left), time_to_reach("near_identity", behind_left)
    assert reversible <= 12.0 and reversible <= near_identity - 1.0  # 11.5 s against 13.1 s
    assert time_to_reach("reversible", np.array([2.0, 0.0])) == time_to_reach("near_identity", np.array([2.0, 0.0]))


def test_a_robot_does_not_back_up_towards_a_robot_it_has_long_not_seen():
    """random20-g5 seed 1 at f8f2b4b: a robot backed towards one its view placed 1.3 m away on a 134 s old estimate
    (truly 0.4 m: a searcher's wall slide had spoiled a pair fit), its camera facing away, and they touched; on
    provisional estimates random20-g4 seed 3 had two robots back into each other on a chain 19 s old and 0.46 m off.
    The older the estimate, the farther off a robot behind stops it backing: 2 m * min(1, age / 20 s)."""
    rel = np.array([[[0.0, 0.0], [-1.5, 0.3]], [[0.0, 0.0], [1.5, 0.3]], [[0.0, 0.0], [-2.5, 0.0]]])  # (3, 2, 2)
    placed = np.array([[True, True]] * 3)
    old = np.array([[0.0, 134.0]] * 3)
    np.testing.assert_array_equal(blind_behind(rel, old, placed, 20.0, 2.0), [True, False, False])  # behind / ahead
    # / too far
    for age, blind in ((19.0, True), (10.0, False), (15.0, False), (16.0, True)):  # 1.53 m away: 1.9 m, 1 m ... reach
        assert blind_behind(rel[:1], np.array([[0.0, age]]), placed[:1], 20.0, 2.0)[0] == blind, age
    assert not blind_behind(rel[:1], old[:1], ~placed[:1], 20.0, 2.0)[0]  # a robot its view does not place
    assert not blind_behind(rel[:1], old[:1], placed[:1], math.inf, 2.0)[0]  # blind_after_s=None: never
    config = DriveConfig(0.2, math.pi / 3, "reversible", 0.1, 0.1, 0.3, 1.0, 0.7, 0.5)
    target = np.array([[-1.0, -1.0]])  # behind-right, clear of the robot behind
    v_free, _, _ = drive(target, rel[:1], np.array([0]), config)
    v_blind, omega_blind, _ = drive(target, rel[:1], np.array([0]), config,
                                    forward_only=blind_behind(rel[:1], old[:1], placed[:1], 20.0, 2.0))
    assert v_free[0] < 0 and v_blind[0] == 0.0 and omega_blind[0] < 0  # turns right, its camera round to the target

    assert RelabelPlanner().blind_after_s == 20.0 and RelabelPlanner(blind_after_s=None).blind_after_s == math.inf
    with pytest.raises(ValueError, match="blind_range"):
        RelabelPlanner(blind_range=0.0)
    with pytest.raises(ValueError, match="blind_after_s"):
        RelabelPlanner(blind_after_s=-1.0)


def test_a_crossing_pair_passes_round_the_way_its_plan_turns_it():
    """tree5 pos6 of the reference suite (robots 0 and 3 at 89e9511): their gap vector turns clockwise from the
    plan's start to its targets, but the pass-on-the-right rule sent them counter-clockwise round each other, the long
    way (228 deg at half speed instead of 132 deg): 6 s without progress. Kinematic unicycles, one drive each."""
    starts, targets = np.array([[-6.0, 0.0], [-4.0, 2.0]]), np.array([[-4.22, 1.38], [-4.72, -0.14]])
    senses = pass_senses(starts, targets)
    assert np.array_equal(senses, [[1, -1], [-1, 1]])  # each robot gets the same sign from its own copy

    def time_to_arrive(sense: np.ndarray | None) -> tuple[float, float]:
        config = DriveConfig(0.2, math.pi / 3, "reversible", 0.1, 0.1, 0.3, 1.0, 0.7, 0.5)
        xy, heading, closest = starts.copy(), np.zeros(2), math.inf
        for step in range(1, 400):
            arrived = []
            for i in range(2):
                rel = rotate(-heading[i], xy - xy[i])[None]  # (1, 2, 2) both robots in i's ego frame
                v, omega, distance = drive(rotate(-heading[i], targets[i] - xy[i])[None], rel, np.array([i]), config,
                                           None, None if sense is None else sense[i][None])
                arrived.append(distance[0] < config.tolerance)
                xy[i] = xy[i] + 0.1 * v[0] * np.array([math.cos(heading[i]), math.sin(heading[i])])
                heading[i] += 0.1 * omega[0]
            closest = min(closest, float(np.linalg.norm(xy[0] - xy[1])))
            if all(arrived):
                return step * 0.1, closest
        return math.inf, closest

    (with_plan, closest_with), (on_the_right, closest_right) = time_to_arrive(senses), time_to_arrive(None)
    assert with_plan < 14.0 and on_the_right > 19.0  # 13.3 s against 19.8 s
    assert min(closest_with, closest_right) > 0.7  # both keep the barrier's stop distance
    # a plan that turns a pair counter-clockwise, and a head-on swap (angle pi, cross 0), keep the rule on the right
    assert np.array_equal(pass_senses(starts[::-1], targets[::-1]), senses)
    assert pass_senses(np.array([[0.0, 0.0], [2.0, 0.0]]), np.array([[0.0, 0.5], [2.0, 1.0]]))[0, 1] == 1.0
    assert pass_senses(np.array([[0.0, 0.0], [2.0, 0.0]]), np.array([[2.0, 0.0], [0.0, 0.0]]))[0, 1] == 1.0


def test_decentralised_targets_agree_in_the_world_and_actions_are_bounded():
    A = tasks.reference_goal("cycle5")
    poses = tasks.reference_layout(5)
    poses[:, 2] = [0.3, -1.0, 2.0, 0.0, 3.0]  # every robot's ego frame differs
    ctrl = make_controller("planner")
    ctrl.reset(fake_env(A))
    unknown = np.ones((5, 5), dtype=bool)
    unknown[2, 4] = False
    for _ in range(3):  # robot 2 does not know robot 4 yet (its ready bit says so): nobody plans or moves
        waiting = talk(ctrl, observations(poses, A, unknown))
    assert planning(ctrl).plan is None and all(np.array_equal(a, np.zeros(2)) for a in waiting.values())
    talk(ctrl, observations(poses, A))  # robot 2 broadcasts that it is ready ...
    talk(ctrl, observations(poses, A))  # ... robot 0 hears it and plans ...
    actions = talk(ctrl, observations(poses, A))  # ... and the others adopt its broadcast plan
    leader = planning(ctrl)
    assert leader.plans == 1 and all(m.follow == (0, 1) and m.leader == 0 for m in ctrl.members.values())
    assert len(leader.plan_seconds) == 1 and 0.0 < leader.plan_seconds[0] < 60.0  # timed (scripts/plan_times.py)
    assert all(planning(ctrl, f"robot_{i}").plan_seconds == [] for i in range(1, 5))  # the followers made none
    planned = body_to_world(poses[0], leader.plan.targets)  # robot 0's plan, (N, 2) world
    own = np.stack([body_to_world(poses[i], planning(ctrl, f"robot_{i}").target) for i in range(5)])  # world
    assert np.allclose(own, planned, atol=1e-4)
    assert all(a.dtype == np.float32 and a.shape == (2,) and np.all(np.abs(a) <= 1.0) for a in actions.values())


def test_each_robot_runs_its_own_planner_and_shares_only_messages():
    A = tasks.reference_goal("cycle5")
    obs = observations(tasks.reference_layout(5), A)
    ctrl = make_controller("planner")
    ctrl.reset(fake_env(A))
    members = list(ctrl.members.values())
    assert len({id(m) for m in members}) == 5
    with pytest.raises(ValueError, match="drives one robot"):
        members[0](obs)
    # without messages every robot waits for the others' ready bits: nobody moves, only robot 0 would plan
    for _ in range(3):
        silent = ctrl(obs)
    assert all(not a.any() for a in silent.values()) and all(m.plans == 0 for m in members)
    # swapping two robots' controller objects before they have talked changes nothing: state comes from messages
    swapped = make_controller("planner")
    swapped.reset(fake_env(A))
    swapped.members["robot_1"], swapped.members["robot_3"] = swapped.members["robot_3"], swapped.members["robot_1"]
    first, second = [talk(ctrl, obs) for _ in range(3)][-1], [talk(swapped, obs) for _ in range(3)][-1]
    assert all(np.array_equal(first[a], second[a]) for a in first)


def test_a_holding_robot_turns_in_place_to_see_a_stale_neighbour_again():
    # a team that stands on a realization of the goal holds still; a robot whose view holds it only on an estimate
    # older than look_after_s of a robot within look_range turns in place (its centre stays), the others hold still
    A = tasks.reference_goal("cycle5")
    goal = plan_targets(A, tasks.reference_layout(5)[:, :2], RHO, COLLISION, PlanConfig()).targets  # (5, 2), margin
    spec = fake_env(A)
    near = int(np.argmin(np.linalg.norm(goal[1:] - goal[0], axis=1))) + 1  # robot 0's nearest neighbour
    distance = float(np.linalg.norm(goal[near] - goal[0]))
    assert distance <= 4.0

    def actions(ctrl, stale: int | None) -> dict[str, np.ndarray]:
        age = np.zeros((5, 5))
        if stale is not None:
            age[0, stale] = 30.0  # s: robot 0 last had news of it half a minute ago
        obs = build_observations(np.zeros((5, 3)), Estimates(relative_positions(np.c_[goal, np.zeros(5)]),
                                                             np.ones((5, 5), dtype=bool), age), A, RHO)
        return talk(ctrl, {f"robot_{i}": obs[i] for i in range(5)})

    def team(controller: str = "planner"):
        ctrl = make_controller(controller)
        ctrl.reset(spec)
        for _ in range(3):  # plan (zero travel) and adopt it
            held = actions(ctrl, None)
        assert all(not a.any() for a in held.values()) and planning(ctrl).plans == 1
        return ctrl

    ctrl = team()
    looking = actions(ctrl, near)
    omega = math.pi / 6 / spec.omega_max  # the default look_omega, normalised
    assert np.allclose(looking["robot_0"], [0.0, omega]) and not any(looking[f"robot_{i}"].any() for i in range(1, 5))
    assert [ctrl.members[f"robot_{i}"].looking for i in range(5)] == [True] + [False] * 4  # what a guided policy reads
    hints = ctrl.members["robot_1"].pass_hints  # what a safety layer over a guided policy reads: its plan's
    assert hints.still.tolist() == [True, False, True, True, True]  # everyone else holds the goal
    plan = planning(ctrl).plan
    assert np.array_equal(hints.sense, pass_senses(plan.start, plan.targets)[1])
    assert hints.shift.tolist() == [0.0] * 5  # targets that keep the margin: the full band
    # beyond the camera's range turning would show nothing
    assert not any(a.any() for a in actions(team(f"planner:look_range={0.9 * distance}"), near).values())
    assert not any(a.any() for a in actions(team("planner:look_after_s=none"), near).values())
    assert not any(a.any() for a in actions(team("planner:look_after_s=60"), near).values())


def test_over_a_poor_link_a_robot_parked_at_its_target_looks_round_where_its_view_misses_the_goal():
    # the communication table's path5 pos4 at 5 s of delay (f8f2b4b): robots parked at their targets whose views did
    # not hold the goal stood still, saw nobody new, and the leader replanned every 10 s for 560 s from views 43-115 s
    # old. Over a link it judges poor, a parked robot that places a near robot on a stale estimate now looks round,
    # held or not; over a good link it stands still as before (at N = 20 the look cost 21 s of the median)
    A = tasks.reference_goal("cycle5")
    goal = plan_targets(A, tasks.reference_layout(5)[:, :2], RHO, COLLISION, PlanConfig()).targets  # (5, 2), margin
    spec = fake_env(A)
    near = int(np.argmin(np.linalg.norm(goal[1:] - goal[0], axis=1))) + 1  # robot 0's nearest neighbour
    far = next(k for k in range(1, 5) if k != near)
    missed = goal.copy()
    missed[far] += [10.0, 0.0]  # the views place robot `far` 10 m off: its adjacent pairs miss the goal

    def actions(ctrl, where: np.ndarray, stale: int | None) -> dict[str, np.ndarray]:
        age = np.zeros((5, 5))
        if stale is not None:
            age[0, stale] = 30.0
        obs = build_observations(np.zeros((5, 3)), Estimates(relative_positions(np.c_[where, np.zeros(5)]),
                                                             np.ones((5, 5), dtype=bool), age), A, RHO)
        return talk(ctrl, {f"robot_{i}": obs[i] for i in range(5)})

    def parked_team(poor_link: bool):
        ctrl = make_controller("planner")
        ctrl.reset(spec)
        for _ in range(3):  # plan (zero travel: everyone stands on its target) and adopt it
            actions(ctrl, goal, None)
        assert planning(ctrl).plans == 1 and not any(m.poor_link for m in ctrl.members.values())
        for member in ctrl.members.values():
            member.poor_link = poor_link  # latched: as if it had heard too few statuses
        return ctrl

    poor = parked_team(poor_link=True)
    assert not any(a.any() for a in actions(poor, missed, None).values())  # every estimate fresh: all stand still
    looking = actions(poor, missed, near)  # robot 0 places its nearest neighbour on a 30 s old estimate: it looks
    assert np.allclose(looking["robot_0"], [0.0, math.pi / 6 / spec.omega_max])
    assert not any(looking[f"robot_{i}"].any() for i in range(1, 5))
    good = parked_team(poor_link=False)
    actions(good, missed, None)
    assert not any(a.any() for a in actions(good, missed, near).values())


def test_a_robot_that_looks_for_two_turns_and_sees_nobody_is_lost_until_it_sees_someone():
    # a team on a realization of the goal in its views; robot 0 has had no news of anyone for 30 s (its view holds
    # the goal on stale estimates only): it looks, and after LOST_AFTER_TURNS full look turns it is lost; the
    # others, who see each other, look for it (their estimates of robot 0 are as old) but are never lost
    A = tasks.reference_goal("cycle5")
    goal = plan_targets(A, tasks.reference_layout(5)[:, :2], RHO, COLLISION, PlanConfig()).targets  # (5, 2), margin
    spec = fake_env(A)

    def observe(age: np.ndarray) -> dict[str, np.ndarray]:
        obs = build_observations(np.zeros((5, 3)), Estimates(relative_positions(np.c_[goal, np.zeros(5)]),
                                                             np.ones((5, 5), dtype=bool), age), A, RHO)
        return {f"robot_{i}": obs[i] for i in range(5)}

    ctrl = make_controller("planner")
    ctrl.reset(spec)
    for _ in range(3):  # plan (zero travel) and adopt it
        talk(ctrl, observe(np.zeros((5, 5))))
    alone = np.zeros((5, 5))
    alone[0, 1:] = alone[1:, 0] = 30.0
    turn_steps = round(2 * math.pi / (math.pi / 6) / spec.dt)  # one full turn at the default look_omega
    members = [ctrl.members[f"robot_{i}"] for i in range(5)]
    for step in range(LOST_AFTER_TURNS * turn_steps + 1):
        assert not members[0].lost, step
        talk(ctrl, observe(alone))
    assert members[0].lost and not any(m.lost for m in members[1:])
    for _ in range(turn_steps):  # the others, a group cut off from the anchor, hear that the anchor is lost: they
        talk(ctrl, observe(alone))  # wait as its beacons, a turn after it and beyond
    assert members[0].lost and not any(m.lost for m in members[1:])
    talk(ctrl, observe(alone + 30.0))  # older still: it stays lost (latched) ...
    assert members[0].lost
    seen = alone.copy()
    seen[0, 2] = 0.5  # ... until some robot's estimate is fresh again
    talk(ctrl, observe(seen))
    assert not members[0].lost
    # a robot that sees one of its neighbours while it looks for another (and whose fresh estimates reach the anchor)
    # is never lost: robot 0 looks for robot 1, whose own view of robot 0 is fresh (its estimates chain through 2-4)
    one_stale = np.zeros((5, 5))
    one_stale[0, 1] = 30.0
    for _ in range(CUT_OFF_AFTER_TURNS * turn_steps + 10):
        talk(ctrl, observe(one_stale))
    assert not any(m.lost for m in members)
    # on a link it judges poor the ages show late and lost messages as much as the camera: never lost there
    ctrl = make_controller("planner")
    ctrl.reset(spec)
    for _ in range(3):
        talk(ctrl, observe(np.zeros((5, 5))))
    ctrl.members["robot_0"].poor_link = True
    for _ in range(LOST_AFTER_TURNS * turn_steps + 10):
        talk(ctrl, observe(alone))
    assert not ctrl.members["robot_0"].lost


def test_the_lowest_robot_of_a_group_cut_off_from_the_anchor_is_lost():
    # anywhere a5-g2 seed 530 at 9a7d59e: the team split into {0, 1, 4} and {2, 3}, 5 m apart (beyond the cameras),
    # each group holding the goal on estimates of the other that were metres off and aged for good: robot 2, the
    # lowest of the group that does not reach the anchor, is lost after CUT_OFF_AFTER_TURNS look turns (and searches);
    # robot 3, and the anchor's group, wait as beacons
    A = tasks.reference_goal("cycle5")
    goal = plan_targets(A, tasks.reference_layout(5)[:, :2], RHO, COLLISION, PlanConfig()).targets  # (5, 2), margin
    spec = fake_env(A)
    turn_steps = round(2 * math.pi / (math.pi / 6) / spec.dt)  # one full turn at the default look_omega

    def observe(age: np.ndarray) -> dict[str, np.ndarray]:
        obs = build_observations(np.zeros((5, 3)), Estimates(relative_positions(np.c_[goal, np.zeros(5)]),
                                                             np.ones((5, 5), dtype=bool), age), A, RHO)
        return {f"robot_{i}": obs[i] for i in range(5)}

    def stale_between(*groups: list[int]) -> np.ndarray:
        """Ages (5, 5): 30 s between robots of different groups, 0 within one."""
        age = np.full((5, 5), 30.0)
        for group in groups:
            age[np.ix_(group, group)] = 0.0
        return age

    def team():
        ctrl = make_controller("planner")
        ctrl.reset(spec)
        for _ in range(3):  # plan (zero travel) and adopt it
            talk(ctrl, observe(np.zeros((5, 5))))
        return ctrl, [ctrl.members[f"robot_{i}"] for i in range(5)]

    ctrl, members = team()
    split = stale_between([0, 1, 4], [2, 3])
    for step in range(CUT_OFF_AFTER_TURNS * turn_steps + 1):
        assert not any(m.lost for m in members), step
        talk(ctrl, observe(split))
    assert [m.lost for m in members] == [False, False, True, False, False]
    for _ in range(turn_steps):  # latched while its group alone is fresh ...
        talk(ctrl, observe(split))
    assert members[2].lost
    joined = split.copy()
    joined[2, 0] = 0.5  # ... until a chain to the anchor is fresh again (its search found the anchor's group)
    talk(ctrl, observe(joined))
    assert not members[2].lost
    # a robot lost alone is no longer lost once it sees someone, even a robot of a group cut off from the anchor (its
    # latch waits for its own cause only: anywhere a3-g1 seed 530 searched for 800 s more when it waited for both)
    ctrl, members = team()
    for _ in range(LOST_AFTER_TURNS * turn_steps + 1):
        talk(ctrl, observe(stale_between([0, 1, 4], [2], [3])))
    assert [m.lost for m in members] == [False, False, True, True, False]
    talk(ctrl, observe(split))
    assert not any(m.lost for m in members)
    # an anchor that is lost itself says so: the groups cut off from it wait as its beacons (it searches)
    ctrl, members = team()
    for _ in range(CUT_OFF_AFTER_TURNS * turn_steps + 10):
        talk(ctrl, observe(stale_between([0], [1, 4], [2, 3])))
    assert [m.lost for m in members] == [True, False, False, False, False]


def test_a_silent_leader_is_replaced():
    # robot 0's broadcasts never arrive: after silence_s robot 1 leads, robot 0 defers to its plan, all converge
    A = tasks.reference_goal("cycle5")
    obs = observations(tasks.reference_layout(5), A)
    ctrl = make_controller("planner:silence_s=1.0")
    ctrl.reset(fake_env(A))
    for _ in range(15):
        ctrl(obs)
        sent = {s: p for s, p in ctrl.outbox().items() if s != "robot_0"}
        ctrl.inbox({a: [(s, p) for s, p in sent.items() if s != a] for a in obs})
    assert all(m.leader == 1 and m.follow == (1, 1) for m in ctrl.members.values())
    assert planning(ctrl, "robot_1").plans == 1 and planning(ctrl).plans <= 1  # robot 0 planned alone, then deferred


@pytest.mark.parametrize("spec, message", [
    ("planner:margin=-1", "margin must be a finite number >= 0"),
    ("planner:margin=inf", "margin must be a finite number >= 0, got inf"),
    ("planner:bias=true", "bias must be a finite number >= 0, got True"),
    ("planner:step=nan", "step must be a finite number > 0"),
    ("planner:exhaustive_max=9", r"exhaustive_max must be an integer in \[1, 8\]"),
    ("planner:iterations=true", "iterations must be an integer >= 1"),
    ("planner:v_max=inf", "v_max must be a finite number > 0 or None"),
    ("planner:mapping=spiral", "mapping must be one of"),
    ("planner:iterations=0", "iterations must be an integer >= 1"),
    ("planner:safety_distance=0.5", "safety_distance must exceed stop_distance"),
    ("planner:replan_s=0", "replan_s must be a finite number > 0 or None"),
    ("planner:look_after_s=-1", "look_after_s must be a finite number > 0 or None"),
    ("planner:look_range=0", "look_range must be a finite number > 0"),
    ("planner:look_omega=inf", "look_omega must be a finite number > 0"),
    ("planner:speed=1", "unknown parameter"),
])
def test_bad_spec_parameters(spec, message):
    with pytest.raises(ValueError, match=message):
        make_controller(spec)


def test_margin_without_room_is_rejected_at_reset():
    ctrl = RelabelPlanner(margin=1.3)  # 2 x 1.3 > rho - collision_distance = 2.5
    with pytest.raises(ValueError, match="leaves no room"):
        ctrl.reset(fake_env(tasks.reference_goal("cycle5")))


def run(goal: str, layout: int, spec: str, **config):
    env = minik_env.parallel_env(tasks.reference_goal(goal), RHO, max_steps=6000, **config)
    record, _ = run_episode(env, make_controller(spec), seed=0, initial_poses=tasks.reference_layout(layout))
    return record


@pytest.mark.parametrize("goal, layout", LAW_FAILS)
def test_realizes_every_combination_the_law_fails_on(goal, layout):
    record = run(goal, layout, "planner", observation="oracle")
    assert record.realized and record.collisions == 0


@pytest.mark.parametrize("goal", tasks.REFERENCE_GOALS)
def test_realizes_the_other_reference_combinations(goal):
    for layout in range(1, 11):
        if (goal, layout) not in LAW_FAILS:
            record = run(goal, layout, "planner", observation="oracle")
            assert record.realized and record.collisions == 0, f"{goal} pos{layout}"


@pytest.mark.parametrize("layout", [1, 5])
def test_onboard_sensing_with_discovery(layout):
    record = run("cycle5", layout, "discovery+planner", observation="onboard")
    assert record.realized and record.collisions == 0


def test_unrealizable_star_stops_at_once_without_collisions():
    # a centre with 6 leaves pairwise >= rho apart, all within rho: no such configuration exists in the plane
    with pytest.warns(UserWarning, match="goal cannot be realized: robot 0 has 6 pairwise non-adjacent"):
        env = minik_env.parallel_env(tasks.star(7), RHO, observation="oracle", max_steps=300)
    ctrl = make_controller("planner")
    start = time.perf_counter()
    record, _ = run_episode(env, ctrl, seed=0)
    assert time.perf_counter() - start < 30  # it never searched for targets (no 600 s of driving and replanning)
    assert ctrl.infeasible and planning(ctrl).plans == 0
    assert ctrl.infeasible_reason.startswith("no configuration found")
    assert record.collisions == 0 and not record.realized and max(record.path_length) == 0.0
    assert record.extra["infeasible"].startswith("robot 0 has 6 pairwise non-adjacent neighbours")
    assert record.extra["gave_up"] == ctrl.infeasible_reason


def test_a_plan_whose_targets_miss_the_goal_gives_up_with_zero_actions():
    A = tasks.reference_goal("cycle5")
    ctrl = make_controller("planner:iterations=1")  # one descent step (and no polish) cannot reach it from a line
    ctrl.reset(fake_env(A))
    assert not ctrl.infeasible
    poses = tasks.reference_layout(1)
    for _ in range(4):
        actions = talk(ctrl, observations(poses, A))
        assert all(np.array_equal(a, np.zeros(2)) for a in actions.values())
    leader = planning(ctrl)
    assert ctrl.infeasible and leader.plans == 1 and leader.plan.violation >= 0.4  # planned once, then stopped
    assert all(m.infeasible for m in ctrl.members.values())  # the others heard that it gave up
    assert "misses the goal constraints" in ctrl.infeasible_reason
    ctrl.reset(fake_env(A))  # a new episode starts afresh
    assert not ctrl.infeasible and ctrl.infeasible_reason is None


def test_a_plan_short_of_the_margin_only_is_still_driven_to(monkeypatch):
    # on realizable goals the descent sometimes ends millimetres short of the margin: those targets realize the goal
    import controllers.planner as planner_module

    real = planner_module.plan_targets
    monkeypatch.setattr(planner_module, "plan_targets",
                        lambda *args, **kwargs: dataclasses.replace(real(*args, **kwargs), violation=0.01))
    A = tasks.reference_goal("cycle5")
    ctrl = make_controller("planner")
    ctrl.reset(fake_env(A))
    for _ in range(3):
        actions = talk(ctrl, observations(tasks.reference_layout(1), A))
    assert not planning(ctrl).plan.feasible and not ctrl.infeasible
    assert any(np.abs(a).max() > 0 for a in actions.values())


def reference_descend(starts, anchor, A, rho, collision_distance, config):
    """:func:`controllers.planner.descend` as first written: in float64 over all N^2 ordered pairs, the pair
    differences as one broadcast, squared distances by einsum."""
    margin = config.margin + config.slack
    off = ~np.eye(A.shape[0], dtype=bool)
    near_cap = np.where(A == 1, rho - margin, np.inf)
    far_floor = np.where(A == 1, collision_distance + margin, rho + margin)
    y = starts.copy()
    for _ in range(config.iterations):
        diff = y[:, :, None] - y[:, None]
        d = np.sqrt(np.einsum("bijk,bijk->bij", diff, diff) + 1e-12)
        dphi_dd = 2.0 * (np.maximum(d - near_cap, 0.0) - np.maximum(far_floor - d, 0.0)) * off
        grad = np.einsum("bij,bijk->bik", dphi_dd / d, diff)
        y -= config.step * (grad + 2.0 * config.travel_weight * (y - anchor))
    return y


@pytest.mark.parametrize("n, batch", [(2, 1), (5, 120), (9, 37), (20, 16), (20, 190)])
def test_descend_matches_its_float64_reference(n, batch):
    rng = np.random.default_rng(n)
    A = np.triu((rng.uniform(size=(n, n)) < 0.4).astype(int), 1)
    A = A + A.T
    starts = rng.uniform(0.0, 3.0 * np.sqrt(n), (batch, n, 2))
    one = PlanConfig(iterations=1)  # one step: float32 rounding of the float64 step only
    np.testing.assert_allclose(descend(starts, starts[0], A, 3.0, 0.5, one),
                               reference_descend(starts, starts[0], A, 3.0, 0.5, one), rtol=0, atol=1e-5)
    config = PlanConfig(iterations=150)  # many: the roundings compound, but stay far inside the drive's tolerance
    y = descend(starts, starts[0], A, 3.0, 0.5, config)
    assert y.dtype == np.float64 and y.shape == starts.shape and y.flags.c_contiguous
    assert descend(starts[:0], starts[0], A, 3.0, 0.5, config).shape == (0, n, 2)  # an empty batch: nothing to do
    np.testing.assert_allclose(y, reference_descend(starts, starts[0], A, 3.0, 0.5, config), rtol=0, atol=5e-3)


def test_descend_in_steps_equals_descend_at_once_row_by_row():
    # what the local search relies on: a kept neighbour's full descent goes on from its screening descent (bit for
    # bit for a row alone; within batches to the last bits, see test_local_search_is_its_reference)
    A, _ = tasks.random_feasible(9, RHO, 3)
    starts = np.random.default_rng(3).uniform(0.0, 9.0, (1, 9, 2))
    config = PlanConfig()
    short = dataclasses.replace(config, iterations=100)
    rest = dataclasses.replace(config, iterations=config.iterations - 100)
    at_once = descend(starts, starts[0], A, RHO, COLLISION, config)
    in_steps = descend(descend(starts, starts[0], A, RHO, COLLISION, short), starts[0], A, RHO, COLLISION, rest)
    np.testing.assert_array_equal(in_steps, at_once)


def reference_local_search(A, b, rho, collision_distance, config):
    """The local search of :func:`controllers.planner.plan_targets` as first written: every round screens the
    current permutation with its neighbours and descends the kept ones (the current one among them) in full from
    their starts (with the module's descent: this checks the search's bookkeeping, not the descent)."""
    n = len(b)
    bent = b + config.perturbation * chiral_bend(b)
    short = dataclasses.replace(config, iterations=max(1, config.iterations // SCREEN_FRACTION))
    current, swaps, count = np.arange(n), list(itertools.combinations(range(n), 2)), 0
    for _ in range(n):
        perms = np.tile(current, (len(swaps) + 1, 1))
        for row, (p, q) in enumerate(swaps, start=1):
            perms[row, [p, q]] = perms[row, [q, p]]
        y_short = descend(bent[perms], b, A, rho, collision_distance, short)
        rank = np.lexsort((((y_short - b) ** 2).sum(axis=(1, 2)),
                           np.maximum(violations(y_short, A, rho, collision_distance, config.margin), 0.0)))
        keep = np.concatenate([[0], rank[rank != 0][:config.screen_keep - 1]])
        y = descend(bent[perms[keep]], b, A, rho, collision_distance, config)
        violation = violations(y, A, rho, collision_distance, config.margin)
        travel = ((y - b) ** 2).sum(axis=(1, 2))
        count += len(perms)
        feasible = violation <= 0.0
        score = np.where(feasible, travel, np.inf)
        k = int(np.flatnonzero(score <= score.min() + TIE)[0]) if feasible.any() else int(np.argmin(violation))
        if keep[k] == 0:
            break
        current = perms[keep[k]]
    return current, y[k], float(travel[k]), float(violation[k]), count


@pytest.mark.parametrize("n, seed", [(7, 0), (8, 4), (9, 4)])
def test_local_search_is_its_reference(n, seed):
    A, _ = tasks.random_feasible(n, RHO, seed)
    start = np.random.default_rng(seed).uniform(0.0, RHO * np.sqrt(n), (n, 2))
    config = PlanConfig(iterations=90, screen_keep=5, polish=False, minimax=False)  # the search alone
    plan = plan_targets(A, start, RHO, COLLISION, config)
    permutation, targets, travel, violation, count = reference_local_search(A, start, RHO, COLLISION, config)
    np.testing.assert_array_equal(plan.permutation, permutation)
    # BLAS picks its kernels by the batch's size: a row's last bits can depend on the rows descended beside it
    np.testing.assert_allclose(plan.targets, targets, rtol=0, atol=1e-5)
    assert plan.candidates == count
    assert plan.travel == pytest.approx(travel, abs=1e-4) and plan.violation == pytest.approx(violation, abs=1e-5)
    assert count > len(list(itertools.combinations(range(n), 2))) + 1  # more than one round: the cache is used


def oracle_start(suite: str, goal: str, seed: int):
    """A goal of a shipped suite and the env's random start of ``reset(seed)``: (task, (N, 2) positions)."""
    from evaluation.suite import load_suite

    task = load_suite(suite).task(goal).task
    env = minik_env.parallel_env(task.A, task.rho, task.collision_distance, observation="oracle")
    env.reset(seed=seed)
    return task, env.unwrapped.world.poses[:, :2]


def test_polish_brings_a_plan_that_misses_the_margin_to_it_and_leaves_the_others_alone():
    task, start = oracle_start("random-10", "random10-g5", 0)  # the pull holds the winner 0.013 m short of it
    unpolished = plan_targets(task.A, start, task.rho, task.collision_distance, PlanConfig(polish=False))
    plan = plan_targets(task.A, start, task.rho, task.collision_distance)
    assert unpolished.violation > 0.0 and plan.feasible  # the margin holds after the polish
    np.testing.assert_array_equal(plan.permutation, unpolished.permutation)  # the same relabelling won
    assert unpolished.travel < plan.travel < 1.1 * unpolished.travel
    assert plan.travel == pytest.approx(((plan.targets - start) ** 2).sum())
    assert violations(plan.targets[None], task.A, task.rho, task.collision_distance, MARGIN)[0] == plan.violation
    assert polish(plan, task.A, task.rho, task.collision_distance, PlanConfig()) is plan  # feasible: as it is


def test_a_packed_goals_search_stops_where_a_move_gains_less_than_the_violation_step(monkeypatch):
    import controllers.planner as planner_module

    task, start = oracle_start("random-20", "random20-g5", 1)  # no candidate clears the margin
    plan = plan_targets(task.A, start, task.rho, task.collision_distance)
    monkeypatch.setattr(planner_module, "VIOLATION_STEP", 0.0)  # any gain is a move, as before
    longer = plan_targets(task.A, start, task.rho, task.collision_distance)
    assert plan.violation > PlanConfig().slack and longer.violation > PlanConfig().slack
    extra_rounds = (longer.candidates - plan.candidates) // 191  # 190 neighbours and the current one a round
    assert extra_rounds >= 1
    assert abs(plan.violation - longer.violation) < VIOLATION_STEP * extra_rounds  # after the polish: alike


def test_a_polish_that_does_not_lower_the_violation_is_not_kept():
    # random20-g5 (112 of 190 pairs adjacent): no configuration clears the margin, and the hinges alone end
    # 0.249 m short of it where the plan with the pull was 0.240 m short
    task, start = oracle_start("random-20", "random20-g5", 0)
    plan = plan_targets(task.A, start, task.rho, task.collision_distance, PlanConfig(polish=False))
    assert polish(plan, task.A, task.rho, task.collision_distance, PlanConfig()) is plan
    hinges = dataclasses.replace(PlanConfig(), iterations=600 // POLISH_FRACTION, travel_weight=0.0)
    further = descend(plan.targets[None], start, task.A, task.rho, task.collision_distance, hinges)
    assert violations(further, task.A, task.rho, task.collision_distance, MARGIN)[0] > plan.violation > 0.0


def test_fitted_drive_leaves_full_margin_plans_alone_and_fits_packed_ones():
    config = DriveConfig(0.2, math.pi / 3, "near_identity", 0.1, 0.1, 0.3, 1.0, 0.7, 0.5)
    A = np.array([[0, 1], [1, 0]])
    roomy = np.array([[0.0, 0.0], [2.0, 0.0]])  # adjacent at 2 m: clears 2.6 and 0.9 by 0.6 and 1.1
    assert fitted_drive(config, roomy, A, RHO, COLLISION, MARGIN) is config
    packed = np.array([[0.0, 0.0], [0.75, 0.0]])  # clears the collision floor of 0.9 by -0.15: 0.25 of margin left
    fitted = fitted_drive(config, packed, A, RHO, COLLISION, MARGIN)
    assert math.isclose(fitted.tolerance, 0.1 * 0.25 / 0.4)
    assert dataclasses.replace(fitted, tolerance=0.1) == config  # the band is fitted pair by pair (pair_bands)


def test_pair_bands_move_in_only_for_the_pairs_the_plan_puts_close():
    """random20-g5 seed 4 at 9dde4a3: one band for the team, moved in to its closest target pair (0.68 m), let two
    robots whose targets lie 4.2 m apart pass at a stop distance of 0.5 m, and estimates 0.1 m long let them touch."""
    config = DriveConfig(0.2, math.pi / 3, "near_identity", 0.1, 0.1, 0.3, 1.0, 0.7, 0.5)
    targets = np.array([[0.0, 0.0], [0.75, 0.0], [4.0, 0.0], [0.0, 0.55]])  # 0-1 at 0.75 m, 0-3 at 0.55 m
    stop, safety = pair_bands(config, targets, COLLISION, MARGIN)
    assert stop.shape == safety.shape == (4, 4) and np.array_equal(stop, stop.T)
    assert stop[0, 1] == pytest.approx(0.7 - 0.15) and safety[0, 1] == pytest.approx(1.0 - 0.15)
    assert stop[0, 1] < 0.75 < safety[0, 1]  # the barrier lets the pair reach its targets
    assert stop[0, 3] == pytest.approx(COLLISION)  # never below the collision distance
    assert stop[0, 2] == stop[1, 2] == 0.7 and safety[2, 3] == 1.0  # pairs with room keep the full band
    # a robot passing another whose target is far keeps the full cap, whatever other pairs the plan packs
    rel = np.array([[[0.0, 0.0], [5.0, 5.0], [0.6, 0.0], [5.0, -5.0]]])  # robot 2 0.6 m ahead of robot 0
    towards = np.array([[0.2, 0.0]])
    v, _, _ = drive(towards, rel, np.array([0]), config, band=(stop[[0]], safety[[0]]))
    assert v[0] <= 0.0  # inside robot 2's full stop distance (0.7 m): no approach
    v_team_band, _, _ = drive(towards, rel, np.array([0]), dataclasses.replace(config, stop_distance=0.5,
                                                                              safety_distance=0.8))
    assert v_team_band[0] > 0.0  # the team's band moved in to 0.5 m would let it close in


def test_leader_and_followers_drive_a_packed_plan_with_the_fitted_drive(monkeypatch):
    import controllers.planner as planner_module

    real = planner_module.plan_targets

    def packed(A, positions, *args, **kwargs):  # the real plan with robots 0 and 1 put 0.75 m apart
        plan = real(A, positions, *args, **kwargs)
        targets = plan.targets.copy()
        targets[1] = targets[0] + 0.75 * (targets[1] - targets[0]) / np.linalg.norm(targets[1] - targets[0])
        return dataclasses.replace(plan, targets=targets, violation=0.15)

    monkeypatch.setattr(planner_module, "plan_targets", packed)
    A = tasks.reference_goal("cycle5")
    ctrl = make_controller("planner")
    ctrl.reset(fake_env(A))
    for _ in range(3):
        talk(ctrl, observations(tasks.reference_layout(1), A))
    members = list(ctrl.members.values())
    assert all(member.follow == (0, 1) for member in members)
    assert members[0]._band[0][1] == members[1]._band[0][0] == pytest.approx(0.7 - 0.15)  # 0.15 short of 0.9
    assert members[0]._band[0][2:] == pytest.approx([0.7] * 3)
    assert np.delete(members[2]._band[0], 2) == pytest.approx([0.7] * 4)  # its own entry is never used


def test_the_fitted_drive_realizes_a_packed_goal_that_the_full_drive_does_not_without_contact():
    # random20-g5: 112 of 190 pairs adjacent, no plan clears the 0.4 m margin. With the full drive this episode
    # replans without end (not realized in 300 s); fitted, it realizes at 99.5 s with 5 contact begins, and with the
    # centre guard at 218.2 s with none (the bodies stay 0.5 m apart, contact is at 0.42 m).
    from evaluation.suite import load_suite

    task = load_suite("random-20").task("random20-g5").task
    env = minik_env.parallel_env(task.A, task.rho, task.collision_distance, observation="oracle", max_steps=2500)
    record, _ = run_episode(env, make_controller("planner"), seed=1)
    assert record.realized and record.time_to_realize < 250.0
    assert record.collisions == 0 and record.min_separation > 2 * env.unwrapped.config.radius


def test_enclosing_circle_is_the_smallest_through_two_or_three_of_the_points():
    rng = np.random.default_rng(3)
    for n in (1, 2, 3, 7, 20):
        points = rng.normal(size=(n, 2)) * 4
        centre, radius = enclosing_circle(points)
        assert np.linalg.norm(points - centre, axis=1).max() <= radius + 1e-9
        # brute force: the smallest of the circles on a pair as diameter or through a triple that holds every point
        candidates = [(points[0], 0.0)] if n == 1 else []
        for a, b in itertools.combinations(points, 2):
            candidates.append(((a + b) / 2, float(np.linalg.norm(a - b)) / 2))
        for a, b, c in itertools.combinations(points, 3):
            candidates.append(circumcircle(a, b, c))
        smallest = min(r for c, r in candidates if np.linalg.norm(points - c, axis=1).max() <= r + 1e-9)
        assert radius == pytest.approx(smallest, abs=1e-9)


def test_minimax_placement_keeps_the_shape_and_finds_a_rigid_copy_of_the_start():
    rng = np.random.default_rng(4)
    start = rng.normal(size=(6, 2)) * 3
    moved = rotate(0.7, start) + np.array([5.0, -2.0])  # the start itself, turned and shifted
    placed, farthest = minimax_placement(moved, start)
    np.testing.assert_allclose(placed, start, atol=0.02)  # the angle grid ends at 0.05 degrees
    assert farthest < 0.02
    shape = rng.normal(size=(6, 2)) * 2
    placed, farthest = minimax_placement(shape, start)
    i, j = np.triu_indices(6, 1)
    np.testing.assert_allclose(np.linalg.norm(placed[i] - placed[j], axis=1),
                               np.linalg.norm(shape[i] - shape[j], axis=1), atol=1e-12)
    assert farthest == pytest.approx(np.linalg.norm(placed - start, axis=1).max())
    assert farthest <= np.linalg.norm(shape - start, axis=1).max()


@pytest.mark.parametrize("layout", [4, 8, 9])
def test_minimax_plans_keep_the_violation_and_shorten_the_farthest_travel(layout):
    """The reference's cycle5 from pos4, pos8, pos9 (the farthest travels of the suite: 4.4 m least squared)."""
    start = tasks.reference_layout(layout)[:, :2]
    A = tasks.reference_goal("cycle5")
    plain = plan_targets(A, start, RHO, COLLISION, PlanConfig(minimax=False))
    placed = plan_targets(A, start, RHO, COLLISION, PlanConfig())
    np.testing.assert_array_equal(placed.permutation, plain.permutation)
    assert placed.violation == pytest.approx(plain.violation, abs=1e-9) and placed.feasible
    farthest = [np.linalg.norm(p.targets - start, axis=1).max() for p in (plain, placed)]
    assert farthest[1] < 0.9 * farthest[0]
    assert placed.travel >= plain.travel - TIE  # the descent's least summed squared travel, given up for it


def test_the_pass_hints_move_the_band_in_where_the_plan_packs_targets_closer_than_the_margin():
    # a complete 4-robot goal at rho 1.4 m: with the margin every pair wants 0.9-1.0 m, which four points in a plane
    # cannot have, so the plan misses the margin and puts some targets closer than collision + margin; the hints a
    # safety layer reads move the band in by what each pair lacks (pair_bands), as the planner's own drive does
    A, rho = np.ones((4, 4)) - np.eye(4), 1.4
    start = np.array([[0.0, 0.0, 0.0], [3.0, 0.0, 0.0], [3.0, 3.0, 0.0], [0.0, 3.0, 0.0]])
    obs = build_observations(np.zeros((4, 3)), Estimates(relative_positions(start), np.ones((4, 4), dtype=bool),
                                                         np.zeros((4, 4))), A, rho)
    obs = {f"robot_{i}": obs[i] for i in range(4)}
    ctrl = make_controller("planner")
    ctrl.reset(TeamSpec.from_task(Task(A, rho, COLLISION)))
    for _ in range(3):  # plan and adopt it
        talk(ctrl, obs)
    plan = planning(ctrl).plan
    assert not plan.feasible and 0.0 < plan.violation < MARGIN  # realizable, not with the margin: driven to
    gap = np.linalg.norm(plan.targets[:, None] - plan.targets[None], axis=2)  # (4, 4)
    for i, member in enumerate(ctrl.members.values()):
        stop = member._drive.stop_distance
        lack = np.clip(COLLISION + MARGIN - gap[i], 0.0, stop - COLLISION)
        lack[i] = 0.0  # towards itself: none
        assert lack.max() > 0.05  # this robot's targets put some neighbour closer than the margin
        np.testing.assert_allclose(member.pass_hints.shift, lack, atol=1e-6)
