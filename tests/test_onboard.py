"""OnboardProvider (camera + messages + estimators), the discovery controller, and the noise claim."""

from __future__ import annotations

import dataclasses
import importlib.util
import math
from pathlib import Path

import numpy as np
import pytest

import minik_env
from controllers.discovery import Discovery
from minik_env import tasks
from minik_env.config import EnvConfig, EstimatorConfig, SensorConfig
from minik_env.estimation import Weighting
from minik_env.geometry import world_to_body, wrap_angle
from minik_env.observation import MAX_AGE, build_observations, obs_size
from minik_env.onboard import OnboardProvider
from minik_env.sensing import detect_all
from minik_env.spec import TeamSpec
from minik_env.task import Task

DT = 0.1
NOISELESS = SensorConfig(noise_model="none", heading_noise=0.0)
LAYOUT = np.array([[-8.0, 0, 0], [-6, 2, 0], [-4, 0, 0], [-2, 2, 0], [0, 4, 0]])
LINE = np.array([[0.0, 0, 0], [2, 0, 0], [4, 0, 0]])
VARIANTS = [("seed", None), ("lsq", None), ("lsq", Weighting(heading_sigma=None))]
VARIANT_IDS = ["seed", "lsq", "lsq_positions"]


def odometry(poses0: np.ndarray, poses: np.ndarray) -> np.ndarray:
    return np.column_stack([world_to_body(poses0, poses[:, :2]), wrap_angle(poses[:, 2] - poses0[:, 2])])


def discover(provider: OnboardProvider, poses0: np.ndarray, max_s: float = 60.0, rate: float = math.pi / 6,
             seed: int = 0, extra_steps: int = 5) -> tuple[np.ndarray, list]:
    """Turn every robot in place until the provider says all known (plus a few steps). Returns the last poses."""
    provider.reset(poses0, np.random.default_rng(seed))
    poses, batches, done_at = poses0.copy(), [], None
    for k in range(round(max_s / DT) + 1):
        poses = poses0.copy()
        poses[:, 2] = wrap_angle(poses0[:, 2] + rate * k * DT)
        batches.append(detect_all(poses, provider.sensor_config))
        provider.update(poses, odometry(poses0, poses), k * DT)
        if done_at is None and provider.all_known():
            done_at = k
        if done_at is not None and k >= done_at + extra_steps:
            break
    return poses, batches


def completed_error(provider: OnboardProvider, poses0: np.ndarray, poses: np.ndarray) -> float:
    truth = world_to_body(poses0[:, None, :], poses[None, :, :2])
    return float(np.max(np.linalg.norm(provider.initial_frame_positions() - truth, axis=-1)))


@pytest.mark.parametrize(("method", "weighting"), VARIANTS, ids=VARIANT_IDS)
def test_noiseless_discovery_completes_exactly(method, weighting):
    provider = OnboardProvider(5, NOISELESS, EstimatorConfig(method=method), weighting=weighting)
    poses, _ = discover(provider, LAYOUT)
    assert provider.all_known()
    assert completed_error(provider, LAYOUT, poses) < 1e-6
    est = provider.estimates()
    truth_body = world_to_body(poses[:, None, :], poses[None, :, :2])  # j in i's current body frame
    assert est.known.all() and np.abs(est.rel - truth_body).max() < 1e-6
    assert (est.age >= 0).all() and (est.age < MAX_AGE).all()


@pytest.mark.parametrize(("method", "weighting"), VARIANTS, ids=VARIANT_IDS)
def test_line_ends_are_completed_through_the_middle(method, weighting):
    provider = OnboardProvider(3, NOISELESS, EstimatorConfig(method=method), weighting=weighting)
    poses, batches = discover(provider, LINE, extra_steps=130)
    seen = np.stack([b.seen for b in batches])
    assert not seen[:, 0, 2].any() and not seen[:, 2, 0].any()  # the middle body occludes
    assert seen[:, 0, 1].any() and seen[:, 2, 1].any()
    assert provider.all_known() and completed_error(provider, LINE, poses) < 1e-6


def test_nothing_is_known_before_a_sighting():
    away = np.array([[0.0, 0.0, np.pi], [3.0, 0.0, 0.0]])  # backs turned
    provider = OnboardProvider(2, NOISELESS, EstimatorConfig())
    provider.reset(away, np.random.default_rng(0))
    provider.update(away, np.zeros((2, 3)), 0.0)
    est = provider.estimates()
    assert not est.known[0, 1] and not est.known[1, 0] and est.known[0, 0]
    assert est.age[0, 1] == MAX_AGE and (est.rel[0, 1] == 0).all()
    frame = provider.initial_frame_positions()
    assert np.isnan(frame[0, 1]).all() and (frame[0, 0] == 0).all() and not provider.all_known()
    obs = build_observations(np.zeros((2, 3)), est, np.ones((2, 2)), 3.0)
    assert obs.shape == (2, obs_size(2)) and np.isfinite(obs).all()


@pytest.mark.parametrize("method", ["seed", "lsq"])
def test_delayed_lossy_bus_still_completes_exactly(method):
    config = EstimatorConfig(method=method, comm_delay_steps=2, comm_drop_rate=0.2)
    provider = OnboardProvider(5, NOISELESS, config)
    poses, _ = discover(provider, LAYOUT)
    # positions use the latest *received* odometry: turning in place, the positions do not move
    assert provider.all_known() and completed_error(provider, LAYOUT, poses) < 1e-6


def _trace(share: bool, seed: int, config: EstimatorConfig | None = None) -> list[np.ndarray]:
    provider = OnboardProvider(5, SensorConfig(noise_level=0.05), config or EstimatorConfig(), share_estimators=share)
    provider.reset(LAYOUT, np.random.default_rng(seed))
    out = []
    for k in range(120):
        poses = LAYOUT.copy()
        poses[:, 2] = math.pi / 6 * k * DT
        provider.update(poses, odometry(LAYOUT, poses), k * DT)
        est = provider.estimates()
        out += [est.rel, est.known, est.age, provider.initial_frame_positions()]
    return out


def test_shared_estimator_equals_one_per_robot_and_runs_are_deterministic():
    shared, separate = _trace(True, 3), _trace(False, 3)
    for a, b in zip(shared, separate):
        np.testing.assert_array_equal(a, b)
    for a, b in zip(shared, _trace(True, 3)):
        np.testing.assert_array_equal(a, b)
    assert any(not np.array_equal(a, b, equal_nan=True) for a, b in zip(shared, _trace(True, 4)))
    lossy = EstimatorConfig(comm_delay_steps=1, comm_drop_rate=0.3)
    for a, b in zip(_trace(True, 3, lossy), _trace(True, 3, lossy)):
        np.testing.assert_array_equal(a, b)


def _experiment():
    path = Path(__file__).resolve().parents[1] / "scripts" / "estimator_noise_experiment.py"
    spec = importlib.util.spec_from_file_location("estimator_noise_experiment", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_lsq_halves_the_seed_median_error_at_half_a_metre_of_noise():
    # a small version of scripts/estimator_noise_experiment.py: same layouts and noise for both estimators
    exp = _experiment()
    medians = {}
    for estimator in ("seed", "lsq_positions", "lsq"):
        errors = [exp.run_trial(estimator, 0.5, seed, drive_s=8.0)["errors"] for seed in range(4)]
        medians[estimator] = float(np.median(np.concatenate(errors)))
    assert medians["lsq_positions"] <= 0.5 * medians["seed"], medians
    assert medians["lsq"] <= 0.5 * medians["seed"], medians


# --- discovery controller --------------------------------------------------------------------------------------

class _Forward:
    """Inner controller: full speed ahead; counts calls."""

    def __init__(self) -> None:
        self.calls = 0

    def reset(self, spec) -> None:
        self.calls = 0

    def __call__(self, observations):
        self.calls += 1
        return {a: np.array([1.0, 0.0], dtype=np.float32) for a in observations}


def _obs(n: int, i: int, known_others: bool) -> np.ndarray:
    est_known = np.ones((n, n), dtype=bool) if known_others else np.eye(n, dtype=bool)
    from minik_env.observation import Estimates

    est = Estimates(np.zeros((n, n, 2)), est_known, np.zeros((n, n)))
    return build_observations(np.zeros((n, 3)), est, np.ones((n, n)), 3.0)[i]


def test_discovery_turns_until_known_then_hands_over_per_robot():
    spec = TeamSpec.from_task(Task(np.ones((2, 2), dtype=int) - np.eye(2, dtype=int), 3.0),
                              EnvConfig(omega_max=math.pi / 3, v_max=0.2, dt=DT))
    inner = _Forward()
    ctrl = Discovery(inner, omega=math.pi / 6, min_time=0.0)
    ctrl.reset(spec)
    act = ctrl({"robot_0": _obs(2, 0, False), "robot_1": _obs(2, 1, True)})
    np.testing.assert_allclose(act["robot_0"], [0.0, 0.5])
    np.testing.assert_allclose(act["robot_1"], [1.0, 0.0])
    assert ctrl.phases == {"robot_0": "turn", "robot_1": "task"}
    act = ctrl({"robot_0": _obs(2, 0, True), "robot_1": _obs(2, 1, False)})  # robot_1 is latched in "task"
    np.testing.assert_allclose(act["robot_0"], [1.0, 0.0])
    np.testing.assert_allclose(act["robot_1"], [1.0, 0.0])
    assert inner.calls == 2
    timed = Discovery(_Forward(), min_time=0.0, max_time=0.15)
    timed.reset(spec)
    phases = []
    for _ in range(3):
        timed({"robot_0": _obs(2, 0, False), "robot_1": _obs(2, 1, False)})
        phases.append(timed.phases["robot_0"])
    assert phases == ["turn", "turn", "task"]
    patient = Discovery(_Forward(), min_time=0.2)
    patient.reset(spec)
    phases = []
    for _ in range(4):
        patient({"robot_0": _obs(2, 0, True), "robot_1": _obs(2, 1, True)})
        phases.append(patient.phases["robot_0"])
    assert phases == ["turn", "turn", "task", "task"]
    with pytest.raises(ValueError):
        Discovery(_Forward(), min_time=2.0, max_time=1.0)



def test_discovery_waits_the_task_controllers_own_min_time():
    """min_time=None: one full turn before the law moves, none before the planner (it replans once settled); an
    explicit min_time wins, and a controller's own is checked as one would be."""
    assert Discovery("law").min_time == pytest.approx(12.0)
    assert Discovery("planner").min_time == 0.0 and Discovery("planner", omega=math.pi / 3).min_time == 0.0
    assert Discovery("planner", min_time=3.0).min_time == 3.0
    # the safety layer passes its controller's on, and has none of its own
    assert Discovery("safe+planner").min_time == 0.0 and Discovery("safe+law").min_time == pytest.approx(12.0)
    late = _Forward()
    late.discovery_min_time = -1.0
    with pytest.raises(ValueError, match="min_time"):
        Discovery(late)


def test_discovery_turns_at_the_task_controllers_own_rate_clipped_to_the_robots():
    """omega=None: the planner's pi/3 (a turn in 6 s), pi/6 for the law; an explicit omega wins; a rate beyond
    omega_max turns at omega_max, and the full turn (the law's min_time, the search's clock) is timed at that rate."""
    task = Task(np.ones((2, 2), dtype=int) - np.eye(2, dtype=int), 3.0)
    reference = TeamSpec.from_task(task, EnvConfig(omega_max=math.pi / 3, v_max=0.2, dt=DT))
    slow_robots = TeamSpec.from_task(task, EnvConfig(omega_max=math.pi / 4, v_max=0.2, dt=DT))
    unknown = {"robot_0": _obs(2, 0, False)}  # a planner drives one robot
    for spec_text, omega, spec, action, full_turn in (("planner", None, reference, 1.0, 6.0),
                                                      ("safe+planner", None, reference, 1.0, 6.0),
                                                      ("law", None, reference, 0.5, 12.0),
                                                      ("planner", -math.pi / 6, reference, -0.5, 12.0),
                                                      ("planner", None, slow_robots, 1.0, 8.0),
                                                      ("law", -2.0, slow_robots, -1.0, 8.0)):
        ctrl = Discovery(spec_text, omega=omega)
        ctrl.reset(spec)
        np.testing.assert_allclose(ctrl(unknown)["robot_0"], [0.0, action])
        assert ctrl.full_turn == pytest.approx(full_turn)
        assert ctrl.min_time == (pytest.approx(full_turn) if spec_text == "law" else 0.0)
    with pytest.raises(ValueError, match="omega"):
        Discovery("planner", omega=0.0)


def _view_obs(known: np.ndarray, odometry: np.ndarray, i: int, age: np.ndarray | None = None,
              rel: np.ndarray | None = None) -> np.ndarray:
    from minik_env.observation import Estimates

    n = known.shape[0]
    known = known | np.eye(n, dtype=bool)
    age = np.where(known, 0.0, MAX_AGE) if age is None else age  # unknown: never estimated
    est = Estimates(np.zeros((n, n, 2)) if rel is None else rel, known, age)
    return build_observations(odometry, est, np.ones((n, n)), 3.0)[i]


@pytest.mark.parametrize("partners", [[[0.3, 1.5]], [[0.3, 1.5], [-1.6, 1.0]]], ids=["one", "a-narrow-gap"])
def test_discovery_searches_with_one_robot_per_group_that_does_not_know_the_anchor_and_its_spiral_covers_a_disc(
        partners):
    from minik_env.geometry import world_to_body

    partners = np.array(partners)  # (P, 2) robot_2's group (robots 3, 4, ...), still, on its spiral, in F^2(0)
    n = 3 + len(partners)
    spec = TeamSpec.from_task(Task(np.ones((n, n), dtype=int) - np.eye(n, dtype=int), 3.0),
                              EnvConfig(omega_max=math.pi / 3, v_max=0.2, dt=DT))
    ctrl = Discovery(_Forward(), spacing=2.0)
    ctrl.reset(spec)
    known = np.zeros((n, n), dtype=bool)
    known[1, 0] = True  # robot_1 knows the anchor (robot_0)
    known[2:, 2:] = True  # robot_2 and its partners know each other only: robot_2 (the lowest index) searches
    pose = np.zeros(3)  # robot_2's true pose = its odometry (its start is the origin of F^2(0))
    path = []
    for step in range(3120):
        odo = np.zeros((n, 3))
        odo[2] = pose
        rel = np.zeros((n, n, 2))
        rel[2, 3:] = world_to_body(pose, partners)
        act = ctrl({f"robot_{i}": _view_obs(known, odo, i, rel=rel) for i in range(n)})
        if step < 240:  # the first two full turns (12 s each at pi/6 rad/s): everyone turns in place
            assert set(ctrl.phases.values()) == {"turn"}
        else:
            assert ctrl.phases == {f"robot_{i}": "explore" if i == 2 else "turn" for i in range(n)}
            for beacon in (f"robot_{i}" for i in range(n) if i != 2):  # the anchor, robot_1, robot_2's partners
                np.testing.assert_allclose(act[beacon], [0.0, 0.5])
        v, w = float(act["robot_2"][0]) * 0.2, float(act["robot_2"][1]) * math.pi / 3
        pose = pose + DT * np.array([v * math.cos(pose[2]), v * math.sin(pose[2]), w])
        path.append(pose[:2].copy())
    path = np.array(path)
    # it goes round its partners (and gives up the stretch beyond a gap too narrow to pass): a known robot within
    # 1 m ahead stops it, turning, one close behind it drives off
    assert np.min(np.hypot(*(path[:, None] - partners[None]).transpose(2, 0, 1))) > 0.95
    # 288 s of search at 0.2 m/s, 2 m between the spiral's turns: its radius after L metres is about
    # sqrt(L spacing / pi) = 6 m (connect_time_bound's model), and every point of the disc it has swept (5 m) lies
    # within spacing / 2 of the path
    assert 5.5 < np.hypot(*path[-1]) < 6.5
    grid = np.stack(np.meshgrid(np.linspace(-5, 5, 41), np.linspace(-5, 5, 41)), axis=-1).reshape(-1, 2)
    # but for the points within a partner's camera range (4 m), which the partner sees as it turns: there the
    # searcher gives up the stretches that pass near it
    grid = grid[(np.hypot(grid[:, 0], grid[:, 1]) <= 5.0)
                & (np.min(np.hypot(*(grid[:, None] - partners[None]).transpose(2, 0, 1)), axis=1) > 4.0)]
    assert len(grid) > 100
    gap = np.min(np.linalg.norm(grid[:, None, :] - path[None, ::5, :], axis=-1), axis=1)
    assert gap.max() < 1.0 + 0.15, gap.max()  # spacing / 2, and the detours round the partners bend the path a bit
    # an estimate of robot_2 and robot_0 forming (unknown, fresh age): robot_2 stops and turns for two turns
    age = np.where(known, 0.0, MAX_AGE)
    age[2, 0] = 0.5
    odo = np.zeros((n, 3))
    act = ctrl({f"robot_{i}": _view_obs(known, odo, i, age) for i in range(n)})
    np.testing.assert_allclose(act["robot_2"], [0.0, 0.5])
    for _ in range(239):  # the stop lasts two turns, also once the age is stale
        act = ctrl({f"robot_{i}": _view_obs(known, odo, i) for i in range(n)})
        np.testing.assert_allclose(act["robot_2"], [0.0, 0.5])
    act = ctrl({f"robot_{i}": _view_obs(known, odo, i) for i in range(n)})
    assert act["robot_2"][0] > 0 or abs(act["robot_2"][1]) > 0.5  # then it searches again
    known[2, 0] = True  # once robot_2 knows the anchor it stops searching and turns
    odo = np.zeros((n, 3))
    ctrl({f"robot_{i}": _view_obs(known, odo, i) for i in range(n)})
    assert ctrl.phases["robot_2"] == "turn"


@pytest.mark.parametrize("seen_turns, seen_for, stopped", [(2, 600, 240), (4, 600, 480), (4, 300, 415)],
                         ids=["default", "seen-throughout", "seen-no-more"])
def test_a_searcher_stays_stopped_while_it_is_seen_up_to_seen_turns(seen_turns, seen_for, stopped):
    # robot_2 searches (it knows nobody after two turns of 12 s); a fit of it and robot_0 forming stops it. It turns
    # for two turns, then on while the fit has data from the last turn (12 s), up to seen_turns turns: seen for
    # 600 calls it stays 2 or 4 turns; seen for 300 calls it drives on once that data is more than a turn old
    n = 3
    spec = TeamSpec.from_task(Task(np.ones((n, n), dtype=int) - np.eye(n, dtype=int), 3.0),
                              EnvConfig(omega_max=math.pi / 3, v_max=0.2, dt=DT))
    ctrl = Discovery(_Forward(), seen_turns=seen_turns)
    ctrl.reset(spec)
    known, odo = np.zeros((n, n), dtype=bool), np.zeros((n, 3))
    for _ in range(241):
        ctrl({f"robot_{i}": _view_obs(known, odo, i) for i in range(n)})
    assert ctrl.phases["robot_2"] == "explore"
    turning = []
    for call in range(700):
        age = np.where(known | np.eye(n, dtype=bool), 0.0, MAX_AGE)
        age[2, 0] = 0.5 if call < seen_for else 0.5 + (call - seen_for + 1) * DT  # its data ages once unseen
        act = ctrl({f"robot_{i}": _view_obs(known, odo, i, age) for i in range(n)})
        turning.append(bool(np.allclose(act["robot_2"], [0.0, 0.5])))
    assert abs(turning.index(False) - stopped) <= 1  # to a call: the times are sums of dt


def test_a_robot_whose_task_controller_is_lost_searches_again_around_where_it_is():
    # robot_1 has handed over to its task (it knows everyone); when its task controller says it is lost (the
    # planner's ``lost``: it looked and saw nobody) it drives a new spiral centred where it stands, and hands back
    # to the task once the controller is no longer lost
    n = 2
    spec = TeamSpec.from_task(Task(np.ones((n, n), dtype=int) - np.eye(n, dtype=int), 3.0),
                              EnvConfig(omega_max=math.pi / 3, v_max=0.2, dt=DT))
    inner = _Forward()
    inner.lost = False
    ctrl = Discovery(inner, min_time=0.0)
    ctrl.reset(spec)
    known = np.ones((n, n), dtype=bool)
    odometry = np.zeros((n, 3))
    odometry[1] = (3.0, -2.0, 0.5)  # where robot_1 stands in its F^1(0) when it is lost
    rel = np.zeros((n, n, 2))
    rel[1, 0] = rel[0, 1] = (5.0, 5.0)  # robot_0 where robot_1's view places it, out of the way
    obs = {f"robot_{i}": _view_obs(known, odometry, i, age=np.full((n, n), 40.0), rel=rel) for i in range(n)}
    assert np.allclose(ctrl(obs)["robot_1"], [1.0, 0.0]) and ctrl.phases["robot_1"] == "task"
    inner.lost = True
    searching = ctrl(obs)
    assert ctrl.phases["robot_1"] == "explore" and not np.allclose(searching["robot_1"], [1.0, 0.0])
    np.testing.assert_allclose(ctrl._centre["robot_1"], [3.0, -2.0])  # the new spiral's centre: here
    assert ctrl._spiral_angle["robot_1"] > 0.0 and np.hypot(*(ctrl._spiral_point("robot_1", 0.0) - [3.0, -2.0])) == 0
    inner.lost = False
    assert np.allclose(ctrl(obs)["robot_1"], [1.0, 0.0]) and ctrl.phases["robot_1"] == "task"
    assert ctrl._centre["robot_1"] is None  # the next time it is lost, it starts a spiral from where it is then


def test_a_searcher_whose_spiral_runs_along_the_walls_finds_the_anchor_on_straight_legs():
    """A searcher in a corner of the arena, the anchor at its centre, 13.2 m away: its spiral runs along the walls,
    where the wheel encoders count on while a wall holds the robot, and its odometry drifts by metres; before the
    straight legs beyond SPIRAL_RADIUS it slid round the walls and never came within the anchor's camera range
    (not connected after 2,500 s)."""
    from controllers import make_controller
    from controllers.base import receive_messages, send_messages
    from controllers.discovery import LEG_LENGTH, SPIRAL_RADIUS, connect_time_bound

    env = minik_env.parallel_env(np.array([[0, 1], [1, 0]]), 3.0, max_steps=20_000, hold_steps=20_001)
    obs, _ = env.reset(seed=0, options={"initial_poses": np.array([(-4.0, 0.0, 0.0), (5.3, -9.3, 3.0)])})
    team = make_controller(f"discovery:omega={math.pi / 3!r}+stop")
    team.reset(env.team_spec())
    searcher = team.members["robot_1"]
    while not env.known_matrix().all() and env.time < 2000.0:
        actions = team(obs)
        send_messages(team, env.comm)
        obs, _, _, _, infos = env.step(actions)
        receive_messages(team, infos)
    assert env.known_matrix().all(), env.world.poses
    assert "robot_1" in searcher._leg  # found on a leg, beyond the spiral
    assert searcher.spacing * searcher._spiral_angle["robot_1"] / (2 * math.pi) >= SPIRAL_RADIUS
    # the spiral to SPIRAL_RADIUS (about pi 15^2 / 5 m = 141 m, 707 s) and the turns, then at most a few legs
    spiral_s = math.pi * SPIRAL_RADIUS**2 / (searcher.spacing * 0.2) + 4 * searcher.full_turn
    assert spiral_s < env.time < spiral_s + 3 * LEG_LENGTH / 0.2
    # 3 % past connect_time_bound for its distance, which assumes a spiral in free space (docs/estimation.md)
    assert env.time < 1.1 * connect_time_bound(13.2, searcher.spacing, 0.2, searcher.full_turn)


@pytest.mark.parametrize("estimator", ["seed", "lsq"])
def test_discovery_in_the_env_completes_every_transform(estimator):
    env = minik_env.parallel_env(tasks.reference_goal("tree5"), 3.0, observation="onboard", noise_model="none",
                                 heading_noise=0.0, estimator=estimator, max_steps=700)
    ctrl = Discovery(_Forward())
    obs, _ = env.reset(seed=0, options={"initial_poses": LAYOUT})
    ctrl.reset(env.team_spec())
    for _ in range(600):
        if all(p == "task" for p in ctrl.phases.values()):
            break
        obs, *_ = env.step(ctrl(obs))
    assert all(p == "task" for p in ctrl.phases.values())
    errors = env.estimate_errors()
    assert np.nanmax(errors) < 1e-4  # float32 observations aside, the world may nudge robots turning in place


def test_image_pipeline_sensor_feeds_the_estimators():
    poses = np.array([[0.0, 0.0, 0.0], [1.5, 0.3, np.pi], [1.0, -1.2, 2.0]])
    # one frame's detections: trusted at once (trust_sightings=None; the default waits for more sightings)
    weighting = dataclasses.replace(Weighting.from_sensor(SensorConfig()), trust_sightings=None)
    provider = OnboardProvider(3, SensorConfig(), EstimatorConfig(), sensor="aruco_image", weighting=weighting)
    provider.reset(poses, np.random.default_rng(0))
    provider.update(poses, np.zeros((3, 3)), 0.0)
    est = provider.estimates()
    truth = world_to_body(poses[:, None, :], poses[None, :, :2])
    assert est.known.all() and np.abs(est.rel - truth).max() < 0.2
    default = OnboardProvider(3, SensorConfig(), EstimatorConfig(), sensor="aruco_image")
    default.reset(poses, np.random.default_rng(0))
    default.update(poses, np.zeros((3, 3)), 0.0)
    assert not default.estimates().known[~np.eye(3, dtype=bool)].any()
