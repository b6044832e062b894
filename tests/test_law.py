"""controllers: mappings, registry, the realization law (per-agent, kinematic closed loop) and the random policy."""

from __future__ import annotations

import json
import math
import warnings
from importlib import resources

import numpy as np
import pytest

from controllers import Controller, RandomController, RealizationLaw, available, make_controller
from controllers.base import Team, build_controller, to_action
from controllers.mapping import heading_error_mapping, near_identity_mapping, reversible_mapping, to_unicycle
from controllers.navigation import initial_slacks
from minik_env import tasks
from minik_env.geometry import relative_positions, wrap_angle
from minik_env.observation import Estimates, build_observations, obs_size
from minik_env.spec import TeamSpec
from minik_env.task import Task

REF = json.loads(resources.files("minik_env").joinpath("data/reference_scenarios.json").read_text())
V_MAX, OMEGA_MAX, DT = 0.2, math.pi / 3, 0.1


def fake_env(A: np.ndarray, rho: float = 3.0) -> TeamSpec:
    """What Controller.reset gets: the team spec of the task."""
    return TeamSpec.from_task(Task(A, rho, 0.5))


def oracle_observations(poses: np.ndarray, A: np.ndarray, rho: float = 3.0,
                        known: np.ndarray | None = None) -> dict[str, np.ndarray]:
    n = len(poses)
    known = np.ones((n, n), dtype=bool) if known is None else known
    odometry = np.zeros((n, 3))  # the law does not read it
    obs = build_observations(odometry, Estimates(relative_positions(poses), known, np.zeros((n, n))), A, rho)
    return {f"robot_{i}": obs[i] for i in range(n)}


def run_kinematic(controller: Controller, A: np.ndarray, start: np.ndarray, steps: int = 6000,
                  hold: int = 100, end: list | None = None) -> tuple[bool, float]:
    """Unicycles at 10 Hz from ``start`` (headings 0), oracle observations, no physics. Success: the true positions
    realize the goal for ``hold`` consecutive steps. Returns (success, time at which that last hold began); ``end``
    (a list) gets the positions ``(N, 2)`` where the run stopped."""
    n = len(A)
    task = Task(A, 3.0, 0.5)
    poses = np.zeros((n, 3))
    poses[:, :2] = start
    controller.reset(fake_env(A))
    held, began = 0, math.nan
    for step in range(steps):
        actions = controller(oracle_observations(poses, A))
        a = np.stack([actions[f"robot_{i}"] for i in range(n)]).astype(float)  # (N, 2)
        v, omega = a[:, 0] * V_MAX, a[:, 1] * OMEGA_MAX
        poses[:, 0] += v * np.cos(poses[:, 2]) * DT
        poses[:, 1] += v * np.sin(poses[:, 2]) * DT
        poses[:, 2] += omega * DT  # not wrapped: wrapping would round a 1e-17 heading (symmetry breaker) to 0
        held = held + 1 if task.is_realized(poses[:, :2]) else 0
        if held >= hold:
            began = (step + 1 - hold) * DT
            break
    if end is not None:
        end.append(poses[:, :2].copy())
    return held >= hold, began


# --- mappings -------------------------------------------------------------------------------------------------

def test_heading_mapping_reference_values() -> None:
    d = np.array([[1.0, 0.0], [0.0, 2.0], [-3.0, 0.0], [1.0, -1.0], [0.0, 0.0]])
    v, omega = heading_error_mapping(d, V_MAX, OMEGA_MAX)
    np.testing.assert_allclose(v, [V_MAX, 0.0, -V_MAX, V_MAX / math.sqrt(2), 0.0], atol=1e-15)
    np.testing.assert_allclose(omega, [0.0, OMEGA_MAX, 0.0, -OMEGA_MAX / math.sqrt(2), 0.0], atol=1e-15)


def test_heading_mapping_ignores_magnitude_and_matches_cos_sin() -> None:
    rng = np.random.default_rng(0)
    angles = rng.uniform(-math.pi, math.pi, 50)
    d = np.stack([np.cos(angles), np.sin(angles)], axis=-1)
    v, omega = heading_error_mapping(d * rng.uniform(1e-12, 1e3, (50, 1)), V_MAX, OMEGA_MAX)
    np.testing.assert_allclose(v, V_MAX * np.cos(angles), atol=1e-14)
    np.testing.assert_allclose(omega, OMEGA_MAX * np.sin(angles), atol=1e-14)
    assert np.any(v < 0)  # kept as the reference: backs up when the direction is behind


def test_near_identity_mapping() -> None:
    u = np.array([[0.1, 0.0], [0.0, 0.01], [0.05, -0.02], [0.0, 0.0]])
    v, omega = near_identity_mapping(u, 0.1, V_MAX, OMEGA_MAX)
    np.testing.assert_allclose(v, [0.1, 0.0, 0.05, 0.0])
    np.testing.assert_allclose(omega, [0.0, 0.1, -0.2, 0.0])
    # saturation keeps the curvature omega / v and respects both limits
    big = np.array([[1.0, 0.5], [-0.3, 2.0], [0.0, -5.0]])
    v, omega = near_identity_mapping(big, 0.1, V_MAX, OMEGA_MAX)
    assert np.all(np.abs(v) <= V_MAX + 1e-15) and np.all(np.abs(omega) <= OMEGA_MAX + 1e-15)
    np.testing.assert_allclose(omega[:2] / v[:2], big[:2, 1] / big[:2, 0] / 0.1)
    assert np.any(np.isclose(np.abs(v), V_MAX) | np.isclose(np.abs(omega), OMEGA_MAX))
    with pytest.raises(ValueError, match="look_ahead"):
        near_identity_mapping(big, 0.0, V_MAX, OMEGA_MAX)


def test_reversible_mapping_drives_the_end_that_faces_the_velocity() -> None:
    u = np.array([[0.2, 0.0], [-0.2, 0.0], [-0.17, 0.1], [0.17, -0.1], [0.0, 0.2], [0.0, 0.0], [-0.001, 0.0]])
    v, omega = reversible_mapping(u, V_MAX, OMEGA_MAX)
    np.testing.assert_allclose(v[:2], [V_MAX, -V_MAX])  # straight ahead or behind: full speed, no turn
    np.testing.assert_allclose(omega[:2], [0.0, 0.0])
    assert v[2] < 0 and omega[2] < 0  # behind-left: backs up, its rear turning (clockwise) towards it
    assert v[3] > 0 and omega[3] < 0  # ahead-right: forwards, turning right
    assert abs(v[4]) < 1e-12 and omega[4] == OMEGA_MAX  # square to the side: turns in place, left
    assert v[5] == omega[5] == 0.0 and v[6] == pytest.approx(-0.001)
    assert np.all(np.abs(v) <= V_MAX + 1e-15) and np.all(np.abs(omega) <= OMEGA_MAX + 1e-15)
    # the turn carries the leading end towards the velocity, whichever it is: the error never grows
    rng = np.random.default_rng(0)
    u = rng.normal(size=(200, 2)) * 0.2
    v, omega = reversible_mapping(u, V_MAX, OMEGA_MAX)
    lead = np.where(v[:, None] < 0, -1.0, 1.0) * np.stack([np.ones(200), np.zeros(200)], axis=1)  # (200, 2)
    before = np.abs(np.arctan2(lead[:, 0] * u[:, 1] - lead[:, 1] * u[:, 0], (lead * u).sum(1)))
    turned = omega * DT  # the velocity seen from the body after the turn: rotated by -turned
    after = np.abs(wrap_angle(np.arctan2(u[:, 1], u[:, 0]) - turned - np.where(v < 0, np.pi, 0.0)))
    assert np.all(before <= np.pi / 2 + 1e-12) and np.all(after <= before + 1e-12)


def test_a_reversible_robot_that_may_not_back_up_turns_to_face_its_way() -> None:
    u = np.array([[-0.2, 0.0], [-0.17, 0.1], [0.17, -0.1], [-0.1, 0.17]])  # behind, behind-left, ahead-right, left
    free_v, free_omega = reversible_mapping(u, V_MAX, OMEGA_MAX)
    assert free_v[0] < 0 and free_v[1] < 0 and free_v[3] < 0  # free to, it backs up
    v, omega = reversible_mapping(u, V_MAX, OMEGA_MAX, forward_only=np.ones(4, dtype=bool))
    assert v[0] == 0.0 and omega[0] == OMEGA_MAX  # straight behind: turns in place (pi: to the left)
    assert v[1] == 0.0 and omega[1] == OMEGA_MAX  # behind-left: turns its front left, towards it, in place
    assert v[3] == 0.0 and omega[3] == OMEGA_MAX  # behind the side: turns, does not creep back
    assert v[2] == free_v[2] and omega[2] == free_omega[2]  # ahead: as ever
    # only the robots flagged are held to their front; the others' commands are the same bits
    v, omega = reversible_mapping(u, V_MAX, OMEGA_MAX, forward_only=np.array([False, True, False, False]))
    np.testing.assert_array_equal(np.delete(v, 1), np.delete(free_v, 1))
    np.testing.assert_array_equal(np.delete(omega, 1), np.delete(free_omega, 1))
    assert v[1] == 0.0
    front = np.ones(4, dtype=bool)
    np.testing.assert_array_equal(np.stack(to_unicycle("reversible", u, V_MAX, OMEGA_MAX, 0.1, front)),
                                  np.stack(reversible_mapping(u, V_MAX, OMEGA_MAX, front)))


def test_to_unicycle_applies_each_mapping_by_name() -> None:
    u = np.array([[0.1, 0.05], [-0.15, -0.1]])
    for name, mapped in (("heading", heading_error_mapping(u, V_MAX, OMEGA_MAX)),
                         ("near_identity", near_identity_mapping(u, 0.1, V_MAX, OMEGA_MAX)),
                         ("reversible", reversible_mapping(u, V_MAX, OMEGA_MAX))):
        np.testing.assert_array_equal(np.stack(to_unicycle(name, u, V_MAX, OMEGA_MAX, 0.1)), np.stack(mapped))
    with pytest.raises(ValueError, match="mapping must be one of"):
        to_unicycle("tank", u, V_MAX, OMEGA_MAX, 0.1)


# --- registry -------------------------------------------------------------------------------------------------

def test_make_controller_parses_specs() -> None:
    team = make_controller("law")
    team.reset(TeamSpec.from_task(Task(np.ones((3, 3)) - np.eye(3), 3.0)))
    assert isinstance(team, Team) and all(isinstance(m, RealizationLaw) for m in team.members.values())
    assert len({id(m) for m in team.members.values()}) == 3  # one instance per robot
    law = build_controller("law:k=3")
    assert law.k == 3.0
    law = build_controller(" law: k=3 , mapping=near_identity,stop_when_realized=false,eta_dt=0.5,v_max=none ")
    assert (law.k, law.mapping, law.stop_when_realized, law.eta_dt, law.v_max) == (3.0, "near_identity", False,
                                                                                    0.5, None)
    rnd = build_controller("random:seed=7")
    assert isinstance(rnd, RandomController) and rnd.seed == 7
    assert isinstance(law, Controller) and isinstance(rnd, Controller)
    assert {"law", "random"} <= set(available()) and "mapping" in available()["law"]


@pytest.mark.parametrize("spec, message", [
    ("nope", r"unknown controller 'nope'.*law\(.*k.*\).*random\(seed\)"),
    ("law:kk=3", r"unknown parameter\(s\) \['kk'\].*accepts: \[.*'k'.*'mapping'"),
    ("law:k", "malformed parameter 'k'"),
    ("law:k=3,k=4", "given twice"),
    ("law:mapping=spiral", "mapping must be one of"),
    # values of the wrong type, or that run but make no sense: a ValueError naming the spec and the parameter
    ("law:k=abc", r"controller spec 'law:k=abc': k must be a finite number > 0 or 'auto', got 'abc'"),
    ("law:k=inf", "k must be a finite number > 0, got inf"),
    ("law:k=true", "k must be a finite number > 0, got True"),
    ("law:hold_s=-5", "hold_s must be a finite number >= 0, got -5"),
    ("law:v_max=-1", "v_max must be a finite number > 0 or None, got -1"),
    ("law:omega_max=nan", "omega_max must be a finite number > 0 or None"),
    ("law:eta_dt=-1", "eta_dt must be a finite number > 0 or None, got -1"),
    ("law:look_ahead=0", "look_ahead must be a finite number > 0"),
    ("law:stop_when_realized=1", "stop_when_realized must be true or false, got 1"),
    ("discovery:omega=inf+law", "controller spec 'discovery:omega=inf': omega must be a finite number"),
    ("discovery:omega=0+law", "omega must be a finite non-zero turning rate"),
    ("discovery:spacing=0+law", "spacing must be a finite number > 0"),
    ("discovery:min_time=-1+law", "min_time must be a finite number >= 0"),
    ("discovery:max_time=inf+law", "max_time must be a finite number"),
    ("discovery:explore=2+law", "explore must be true or false, got 2"),
    ("discovery+law:k=abc", "controller spec 'law:k=abc': k must be"),
    ("random:seed=-1", "seed must be an integer >= 0 or None, got -1"),
    ("random:seed=1.5", "seed must be an integer >= 0 or None, got 1.5"),
    ("random:seed=true", "seed must be an integer >= 0 or None, got True"),
    ("ppo", r"controller spec 'ppo': .*missing 1 required positional argument: 'path'"),
])
def test_make_controller_errors(spec: str, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        make_controller(spec)


# --- the law, per agent -----------------------------------------------------------------------------------------

def reference_poses(layout: str, headings: np.ndarray | None = None) -> np.ndarray:
    poses = np.zeros((5, 3))
    poses[:, :2] = REF["layouts"][layout]
    if headings is not None:
        poses[:, 2] = headings
    return poses


def test_law_actions_are_float32_in_box_and_follow_the_gradient() -> None:
    A = np.array(REF["goals"]["cycle5"])
    law = RealizationLaw()
    law.reset(fake_env(A))
    poses = reference_poses("pos2")
    actions = law(oracle_observations(poses, A))
    assert set(actions) == {f"robot_{i}" for i in range(5)}
    for a in actions.values():
        assert a.dtype == np.float32 and a.shape == (2,) and np.all(np.abs(a) <= 1)
    # the same robot rotated in place: its (v, omega) must follow the same world direction
    rotated = poses.copy()
    rotated[0, 2] = 1.0
    a0, a1 = actions["robot_0"], law(oracle_observations(rotated, A))["robot_0"]
    delta0 = math.atan2(a0[1], a0[0])  # v/v_max = cos(delta), omega/omega_max = sin(delta)
    delta1 = math.atan2(a1[1], a1[0])
    assert wrap_angle(delta0 - delta1 - 1.0) == pytest.approx(0.0, abs=1e-5)


def test_each_agent_uses_only_its_own_observation() -> None:
    A = np.array(REF["goals"]["tree5"])
    law_a, law_b = RealizationLaw(), RealizationLaw()
    law_a.reset(fake_env(A))
    law_b.reset(fake_env(A))
    obs = oracle_observations(reference_poses("pos5"), A)
    other = oracle_observations(reference_poses("pos8"), A)
    mixed = dict(obs, robot_3=other["robot_3"])
    out_a, out_b = law_a(obs), law_b(mixed)
    for name in obs:
        if name != "robot_3":
            np.testing.assert_array_equal(out_a[name], out_b[name])
    assert not np.array_equal(out_a["robot_3"], out_b["robot_3"])
    # agents may be absent (dead / done): only those present get an action
    assert set(law_a({"robot_1": obs["robot_1"]})) == {"robot_1"}


def test_unknown_robot_means_no_motion_and_frozen_slacks() -> None:
    A = np.array(REF["goals"]["path5"])
    law = RealizationLaw(eta_dt=1e12)  # a large step makes slack updates visible
    law.reset(fake_env(A))
    known = np.ones((5, 5), dtype=bool)
    known[2, 4] = False
    initial = initial_slacks(A, 3.0, 0.5)
    actions = law(oracle_observations(reference_poses("pos2"), A, known=known))
    np.testing.assert_array_equal(actions["robot_2"], [0.0, 0.0])
    assert np.any(actions["robot_0"] != 0)
    np.testing.assert_array_equal(law.eta[2], initial)
    assert not np.array_equal(law.eta[0], initial)
    np.testing.assert_array_equal(law.eta[0], law.eta[0].T)


def test_stops_after_hold_and_resumes_when_unrealized() -> None:
    A = np.array(REF["goals"]["edge_plus_path3"])
    poses = np.zeros((5, 3))
    poses[:, :2] = [[-8, 0], [-6, 0], [-2, 0], [0, 0], [2, 0]]  # 0-1 and 2-3-4 adjacent, 2-4 at 4 m: realized
    assert Task(A, 3.0).is_realized(poses[:, :2])
    law = RealizationLaw(hold_s=1.0)
    law.reset(fake_env(A))
    obs = oracle_observations(poses, A)
    for _ in range(10):  # hold_s / dt = 10 realized calls: still moving
        actions = law(obs)
        assert any(np.any(a != 0) for a in actions.values())
    assert all(np.all(a == 0) for a in law(obs).values())  # 11th: stops
    poses[4, 0] = 9.0  # 3-4 no longer adjacent
    assert any(np.any(a != 0) for a in law(oracle_observations(poses, A)).values())
    keep_going = RealizationLaw(hold_s=1.0, stop_when_realized=False)
    keep_going.reset(fake_env(A))
    for _ in range(20):
        actions = keep_going(obs)
    assert any(np.any(a != 0) for a in actions.values())


def test_random_controller() -> None:
    A = np.array(REF["goals"]["cycle5"])
    obs = {f"robot_{i}": np.zeros(obs_size(5), dtype=np.float32) for i in range(5)}
    first, second = RandomController(seed=3), RandomController(seed=3)
    first.reset(fake_env(A))
    second.reset(fake_env(A))
    a, b = first(obs), second(obs)
    assert set(a) == set(obs)
    for name in obs:
        assert a[name].dtype == np.float32 and a[name].shape == (2,) and np.all(np.abs(a[name]) <= 1)
        np.testing.assert_array_equal(a[name], b[name])
    assert not np.array_equal(first(obs)["robot_0"], a["robot_0"])


# --- closed loop ----------------------------------------------------------------------------------------------

@pytest.mark.parametrize("goal", ["tree5", "edge_plus_path3"])
@pytest.mark.parametrize("layout", ["pos1", "pos2", "pos3"])
def test_law_realizes_in_a_kinematic_loop(goal: str, layout: str) -> None:
    """The reference re-simulation realizes these 10/10 (tree5 median 129 s, edge_plus_path3 median 26 s)."""
    success, t = run_kinematic(RealizationLaw(), np.array(REF["goals"][goal]), np.array(REF["layouts"][layout]))
    assert success
    assert t < (300.0 if goal == "tree5" else 100.0)


def test_to_action_normalises_clips_and_refuses_mismatched_shapes():
    action = to_action(np.array([0.1, -0.5]), np.array([2.0, 0.0]), 0.2, 1.0)
    np.testing.assert_array_equal(action, np.array([[0.5, 1.0], [-1.0, 0.0]], dtype=np.float32))
    assert action.dtype == np.float32
    with pytest.raises(ValueError, match="one shape"):
        to_action(np.zeros(3), np.zeros((3, 1)), 0.2, 1.0)


def test_law_k_auto_gathers_a_ring_of_seven_that_k_6_drives_apart_and_k_6_warns() -> None:
    """complete7 from a ring of radius 3 m: with the reference's k = 6 (below N (N - 1) / 4 = 10.5) the descent
    spreads the team (every robot 62.8 m from the centroid after 300 s) and never realizes it, and reset says so;
    k="auto" (11) gathers it within 15 s."""
    A = tasks.goal_by_name("complete7")
    angles = np.linspace(0.0, 2 * np.pi, 8)[:-1] + 0.3
    start = 3.0 * np.c_[np.cos(angles), np.sin(angles)] + np.array([0.1, -0.2])  # (7, 2)
    end: list = []
    with pytest.warns(UserWarning, match=r"k = 6 is at most N \(N - 1\) / 4 = 10.5 for 7 robots.*k = 11"):
        assert run_kinematic(RealizationLaw(), A, start, steps=3000, end=end) == (
            False, pytest.approx(math.nan, nan_ok=True))
    radius = np.linalg.norm(end[0] - end[0].mean(axis=0), axis=1)  # (7,) from the team's centroid, 3 m at the start
    assert radius.min() > 3.0 + 0.8 * V_MAX * 300.0  # every robot drove outwards at over 0.8 v_max for the 300 s
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no warning: k = 11 is above the bound
        success, t = run_kinematic(make_controller("law:k=auto"), A, start, steps=3000)
    assert success and t < 15.0
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # five robots: "auto" is the reference's 6, which is above 10 / 4
        law = RealizationLaw(k="auto")
        law.reset(fake_env(tasks.cycle(5)))
