"""Frame estimators and the message bus (minik_env.estimation), on messages built from true poses."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from minik_env.config import EstimatorConfig
from minik_env.estimation import FrameEstimator, Message, MessageBus, Weighting
from minik_env.geometry import apply, relative_positions, world_to_body, wrap_angle

DT = 0.1
METHODS = ("seed", "lsq")
POSITIONS_ONLY = Weighting(heading_sigma=None)


def odometry(poses0: np.ndarray, poses: np.ndarray) -> np.ndarray:
    """Exact odometry ``(N, 3)``: each robot's pose in its own initial frame."""
    return np.column_stack([world_to_body(poses0, poses[:, :2]), wrap_angle(poses[:, 2] - poses0[:, 2])])


def messages(t: float, poses0: np.ndarray, poses: np.ndarray, seen: np.ndarray, noise: float = 0.0,
             rng: np.random.Generator | None = None, headings: bool = True) -> list[Message]:
    """Every robot's message at t: true body-frame detections where ``seen`` (plus uniform noise +-noise)."""
    rel = relative_positions(poses)  # (N, N, 2)
    if noise:
        rel = rel + rng.uniform(-noise, noise, rel.shape)
    heading = wrap_angle(poses[None, :, 2] - poses[:, None, 2])  # (N, N)
    odo = odometry(poses0, poses)
    return [Message.from_detections(s, t, odo[s], seen[s], rel[s], heading[s] if headings else None)
            for s in range(len(poses))]


def truth_in_initial_frames(poses0: np.ndarray, poses: np.ndarray) -> np.ndarray:
    """``(N, N, 2)`` true position of j in F^i(0)."""
    return world_to_body(poses0[:, None, :], poses[None, :, :2])


def run(trajectory: np.ndarray, seen: np.ndarray, config: EstimatorConfig, weighting: Weighting | None = None,
        bus: MessageBus | None = None, noise: float = 0.0, seed: int = 0, headings: bool = True):
    """Feed N estimators through a bus. trajectory ``(T, N, 3)`` world poses; seen ``(T, N, N)`` or ``(N, N)``."""
    n = trajectory.shape[1]
    bus = bus or MessageBus(n)
    rng = np.random.default_rng(seed)
    estimators = [FrameEstimator(i, n, config, weighting) for i in range(n)]
    seen = np.broadcast_to(seen, (len(trajectory), n, n))
    for k, poses in enumerate(trajectory):
        for msg in messages(k * DT, trajectory[0], poses, seen[k], noise, rng, headings):
            bus.post(msg)
        for est, inbox in zip(estimators, bus.deliver()):
            est.update(k * DT, inbox)
    return estimators


def max_error(estimators: list[FrameEstimator], trajectory: np.ndarray, odometry_now: bool = True) -> float:
    truth = truth_in_initial_frames(trajectory[0], trajectory[-1])
    odo = odometry(trajectory[0], trajectory[-1]) if odometry_now else None
    errors = [np.linalg.norm(est.positions(odo)[0] - truth[est.index], axis=-1) for est in estimators]
    return float(np.max(errors))


def turning(poses0: np.ndarray, steps: int, rate: float = math.pi / 6) -> np.ndarray:
    """``(steps, N, 3)``: every robot turns in place."""
    traj = np.repeat(poses0[None], steps, axis=0)
    traj[:, :, 2] = wrap_angle(poses0[:, 2] + rate * DT * np.arange(steps)[:, None])
    return traj


def driving(poses0: np.ndarray, steps: int, speed: float = 0.3, seed: int = 0) -> np.ndarray:
    """``(steps, N, 3)``: every robot drives a smooth random curve."""
    rng = np.random.default_rng(seed)
    rates = rng.uniform(-0.6, 0.6, len(poses0))
    traj = [poses0.copy()]
    for _ in range(steps - 1):
        p = traj[-1].copy()
        p[:, 2] = wrap_angle(p[:, 2] + rates * DT)
        p[:, :2] += speed * DT * np.column_stack([np.cos(p[:, 2]), np.sin(p[:, 2])])
        traj.append(p)
    return np.stack(traj)


ALL_SEEN = ~np.eye(3, dtype=bool)
THREE = np.array([[0.0, 0.0, 0.3], [2.0, 0.5, -1.0], [1.0, 2.5, 2.0]])


# --- messages and bus ------------------------------------------------------------------------------------------

def test_message_places_detections_in_the_senders_initial_frame():
    msg = Message.from_detections(0, 1.5, np.array([1.0, 2.0, np.pi / 2]), np.array([False, True, True]),
                                  np.array([[0, 0], [1.0, 0.0], [0.0, 2.0]]), np.array([0.0, 0.5, np.pi]))
    assert msg.observed.tolist() == [1, 2]
    np.testing.assert_allclose(msg.positions, [[1.0, 3.0], [-1.0, 2.0]], atol=1e-12)
    np.testing.assert_allclose(msg.headings, wrap_angle(np.array([np.pi / 2 + 0.5, 3 * np.pi / 2])))
    bare = Message.from_detections(0, 0.0, np.zeros(3), np.array([False, True]), np.zeros((2, 2)))
    assert np.isnan(bare.headings).all()


def _numbered(n: int, k: int) -> list[Message]:
    return [Message(s, k * DT, np.zeros(3), np.zeros(0, int), np.zeros((0, 2)), np.zeros(0)) for s in range(n)]


def test_bus_delays_others_but_not_own_messages():
    bus = MessageBus(3, delay_steps=2)
    got = []
    for k in range(6):
        for msg in _numbered(3, k):
            bus.post(msg)
        got.append([[(m.sender, round(m.time / DT)) for m in inbox] for inbox in bus.deliver()])
    for k, inboxes in enumerate(got):
        for r, inbox in enumerate(inboxes):
            expected = [(r, k)] + ([(s, k - 2) for s in range(3) if s != r] if k >= 2 else [])
            assert inbox == expected


def test_bus_drops_independently_per_receiver_and_deterministically():
    def deliveries(seed):
        bus = MessageBus(3, drop_rate=0.3, rng=np.random.default_rng(seed))
        out = []
        for k in range(1000):
            for msg in _numbered(3, k):
                bus.post(msg)
            out.append([sorted(m.sender for m in inbox) for inbox in bus.deliver()])
        return out

    a, b, c = deliveries(1), deliveries(1), deliveries(2)
    assert a == b and a != c
    own = all(r in inboxes[r] for inboxes in a for r in range(3))
    received = np.mean([len(inbox) - 1 for inboxes in a for inbox in inboxes]) / 2
    assert own and abs(received - 0.7) < 0.03
    assert any(inboxes[0] != inboxes[1] or inboxes[1] != inboxes[2] for inboxes in a)  # receivers differ
    assert MessageBus(3).perfect and not MessageBus(3, 1).perfect


def test_bus_rejects_bad_settings():
    with pytest.raises(ValueError):
        MessageBus(3, drop_rate=0.1)  # lossy without rng
    with pytest.raises(ValueError):
        MessageBus(3, delay_steps=-1)
    with pytest.raises(ValueError):
        FrameEstimator(0, 3, EstimatorConfig(method="kalman"))


# --- exactness without noise -----------------------------------------------------------------------------------

@settings(max_examples=25, deadline=None)
@given(x=st.floats(-5, 5), y=st.floats(-5, 5), theta=st.floats(-math.pi, math.pi), seed=st.integers(0, 1000),
       method=st.sampled_from(METHODS), heads=st.booleans())
def test_moving_pair_is_recovered_exactly(x, y, theta, seed, method, heads):
    poses0 = np.array([[0.0, 0.0, 0.0], [x, y, theta]])
    traj = driving(poses0, 30, seed=seed)
    est = run(traj, ~np.eye(2, dtype=bool), EstimatorConfig(method=method), None if heads else POSITIONS_ONLY)
    th, d, known, _ = est[0].transforms()
    assert known.all()
    np.testing.assert_allclose(d[1], [x, y], atol=1e-9)
    assert abs(wrap_angle(th[1] - theta)) < 1e-9
    assert max_error(est, traj) < 1e-9


@pytest.mark.parametrize("method", METHODS)
def test_method1_one_observer_of_a_moving_robot(method):
    # robot 0 drives past robot 1, which sees it; robot 0 never sees robot 1
    poses0 = np.array([[0.0, 0.0, 0.0], [1.0, -2.0, 1.2]])
    traj = np.repeat(poses0[None], 20, axis=0)
    traj[:, 0, 0] = 0.1 * np.arange(20)
    seen = np.zeros((2, 2), dtype=bool)
    seen[1, 0] = True
    weighting = POSITIONS_ONLY if method == "lsq" else None
    est = run(traj[:3], seen, EstimatorConfig(method=method), weighting)
    assert not est[1].transforms()[2][0]  # 0.2 m travelled < min_displacement: not yet
    est = run(traj, seen, EstimatorConfig(method=method), weighting)
    assert est[1].transforms()[2][0] and max_error(est, traj) < 1e-9


@pytest.mark.parametrize("method", METHODS)
def test_a_standing_robot_seen_with_noise_stays_unknown_without_headings(method):
    # sightings jump by the noise, the robot seen stands still: no rotation information (seed: atan2 of a zero
    # displacement; lsq: no spread in the seen robot's own frame)
    traj = np.repeat(THREE[None, :2], 50, axis=0)
    seen = np.zeros((2, 2), dtype=bool)
    seen[1, 0] = True
    est = run(traj, seen, EstimatorConfig(method=method), POSITIONS_ONLY, noise=0.5, headings=False)
    assert not est[1].transforms()[2][0]


@pytest.mark.parametrize("method", METHODS)
def test_method2_turning_in_place_and_chain_through_the_middle(method):
    # 0 - 1 - 2 see each other pairwise; 0 and 2 never: completed through 1 (eq. 22-24)
    poses0 = np.array([[0.0, 0.0, 0.4], [2.0, 0.3, -2.0], [4.0, -0.2, 1.0]])
    seen = np.array([[0, 1, 0], [1, 0, 1], [0, 1, 0]], dtype=bool)
    traj = turning(poses0, 20)
    est = run(traj, seen, EstimatorConfig(method=method), None if method == "seed" else POSITIONS_ONLY,
              headings=False)
    for e in est:
        assert e.transforms()[2].all()
    assert max_error(est, traj) < 1e-9


def test_seed_completion_keeps_its_first_chain_and_ages_follow_the_stalest_link():
    poses0 = np.array([[0.0, 0.0, 0.0], [2.0, 0.0, 1.0], [4.0, 0.0, -1.0]])
    seen = np.zeros((40, 3, 3), dtype=bool)
    seen[:10, 0, 1] = seen[:10, 1, 0] = True  # pair (0, 1) until t = 0.9
    seen[:30, 1, 2] = seen[:30, 2, 1] = True  # pair (1, 2) until t = 2.9
    est = run(turning(poses0, 40), seen, EstimatorConfig(method="seed"), headings=False)[0]
    _, _, known, age = est.transforms()
    assert known.all()
    # stored sightings of a robot turning in place never move, so the first ones (t = 0) are all there is
    np.testing.assert_allclose(age, [0.0, 3.9, 3.9])


# --- noise, outliers, chains -----------------------------------------------------------------------------------

def test_lsq_prefers_the_more_certain_chain():
    # pairs (0,1) and (1,2) exact, pair (0,2) noisy: the chain through 1 wins over the direct fit
    traj = driving(THREE, 60, seed=3)
    config = EstimatorConfig(method="lsq")
    bus = MessageBus(3)
    estimators = [FrameEstimator(i, 3, config, POSITIONS_ONLY) for i in range(3)]
    rng = np.random.default_rng(0)
    exact = np.array([[0, 1, 0], [1, 0, 1], [0, 1, 0]], dtype=bool)
    for k, poses in enumerate(traj):
        clean = messages(k * DT, traj[0], poses, exact, headings=False)
        noisy = messages(k * DT, traj[0], poses, ALL_SEEN & ~exact, 0.3, rng, headings=False)
        for c, m in zip(clean, noisy):  # one message per robot: exact sightings and noisy ones
            bus.post(Message(c.sender, c.time, c.odometry, np.concatenate([c.observed, m.observed]),
                             np.concatenate([c.positions, m.positions]), np.concatenate([c.headings, m.headings])))
        for est, inbox in zip(estimators, bus.deliver()):
            est.update(k * DT, inbox)
    assert max_error(estimators, traj) < 1e-6


def test_lsq_rejects_gross_outliers():
    traj = driving(THREE, 80, seed=1)
    n = 3
    rng = np.random.default_rng(5)
    bus = MessageBus(n)
    estimators = [FrameEstimator(i, n, EstimatorConfig(method="lsq"), Weighting(0.02, 0.0)) for i in range(n)]
    for k, poses in enumerate(traj):
        for msg in messages(k * DT, traj[0], poses, ALL_SEEN, 0.02, rng):
            bad = rng.random(msg.observed.size) < 0.15
            shifted = msg.positions + bad[:, None] * rng.uniform(-2, 2, msg.positions.shape)
            bus.post(Message(msg.sender, msg.time, msg.odometry, msg.observed, shifted,
                             np.where(bad, rng.uniform(-np.pi, np.pi, bad.size), msg.headings)))
        for est, inbox in zip(estimators, bus.deliver()):
            est.update(k * DT, inbox)
    assert max_error(estimators, traj) < 0.05


@pytest.mark.parametrize("method", METHODS)
def test_delays_and_drops_match_sightings_with_odometry_by_time(method):
    traj = driving(THREE, 80, speed=0.4, seed=2)
    bus = MessageBus(3, delay_steps=3, drop_rate=0.3, rng=np.random.default_rng(0))
    est = run(traj, ALL_SEEN, EstimatorConfig(method=method), bus=bus)
    assert max_error(est, traj) < 1e-9  # with the true odometry now
    # with the latest received odometry: the others as they were 3 (or, after drops, more) steps ago
    pos, known, age = est[0].positions()
    steps = np.round(est[0].latest_odometry()[1] / DT).astype(int)
    assert known.all() and steps[0] == len(traj) - 1 and (steps[1:] <= len(traj) - 4).all()
    assert age[0] == 0 and (age[1:] >= (len(traj) - 1 - steps[1:]) * DT - 1e-9).all()  # at least the odometry's
    truth_then = [truth_in_initial_frames(traj[0], traj[s])[0, j] for j, s in enumerate(steps)]
    np.testing.assert_allclose(pos, truth_then, atol=1e-9)


@pytest.mark.parametrize("method", METHODS)
def test_knowledge_outlives_the_window_and_ages_grow(method):
    poses0 = THREE
    seen = np.zeros((200, 3, 3), dtype=bool)
    seen[:30] = ALL_SEEN
    traj = driving(poses0, 200, seed=4)
    est = run(traj, seen, EstimatorConfig(method=method, window_s=5.0))
    _, _, known, age = est[0].transforms()
    assert known.all()
    assert age[1] > 19.9 - 2.9 - 1e-9 and age[1] < 19.9 - 0.5  # last data at most t = 2.9 s, now 19.9 s
    assert max_error(est, traj) < 1e-9


@pytest.mark.parametrize("method", METHODS)
def test_one_estimator_serves_all_roots_on_a_perfect_bus(method):
    traj = driving(THREE, 60, seed=6)
    config = EstimatorConfig(method=method)
    separate = run(traj, ALL_SEEN, config, noise=0.3, seed=9)
    bus, shared = MessageBus(3), FrameEstimator(0, 3, config)
    rng = np.random.default_rng(9)
    for k, poses in enumerate(traj):
        for msg in messages(k * DT, traj[0], poses, ALL_SEEN, 0.3, rng):
            bus.post(msg)
        shared.update(k * DT, bus.deliver()[0])
    for est in separate:
        for a, b in zip(est.transforms(), shared.transforms(root=est.index)):
            np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("headings", [True, False], ids=["headings", "positions_only"])
def test_update_perfect_equals_messages_through_a_perfect_bus(method, headings):
    """The array path (every robot's message of the step at once) gives the estimates of the message path, bit for
    bit, with sightings that come and go and noise on them."""
    n, steps = 4, 120
    poses0 = np.array([[0.0, 0.0, 0.3], [2.0, 0.5, -1.0], [1.0, 2.5, 2.0], [-1.5, 1.0, 0.7]])
    traj = driving(poses0, steps, seed=3)
    rng = np.random.default_rng(5)
    seen = (rng.random((steps, n, n)) < 0.6) & ~np.eye(n, dtype=bool)  # (T, N, N) sightings that come and go
    config = EstimatorConfig(method=method)
    bus, by_messages, by_arrays = MessageBus(n), FrameEstimator(0, n, config), FrameEstimator(0, n, config)
    noise_rng = np.random.default_rng(7)
    for k, poses in enumerate(traj):
        rel = relative_positions(poses) + noise_rng.uniform(-0.05, 0.05, (n, n, 2))  # (N, N, 2)
        heading = wrap_angle(poses[None, :, 2] - poses[:, None, 2]) if headings else None  # (N, N)
        odo = odometry(poses0, poses)
        for msg in Message.from_batch(k * DT, odo, seen[k], rel, heading):
            bus.post(msg)
        by_messages.update(k * DT, bus.deliver()[0])
        by_arrays.update_perfect(k * DT, odo, seen[k], rel, heading)
        for root in range(n):
            for a, b in zip(by_messages.transforms(root), by_arrays.transforms(root)):
                np.testing.assert_array_equal(a, b)
        for a, b in zip(by_messages.latest_odometry(), by_arrays.latest_odometry()):
            np.testing.assert_array_equal(a, b)
    assert by_arrays.transforms(0)[2].all()  # the trajectory connects the team: the comparison saw real fits


def test_positions_apply_eq25():
    traj = driving(THREE, 40, seed=8)
    est = run(traj, ALL_SEEN, EstimatorConfig(method="lsq"))[2]
    theta, d, _, _ = est.transforms()
    odo = odometry(traj[0], traj[-1])
    np.testing.assert_allclose(est.positions(odo)[0], apply((theta, d), odo[:, :2]))
    np.testing.assert_allclose(est.positions(odo)[0][2], odo[2, :2])


@pytest.mark.parametrize("method", METHODS)
def test_positions_of_roots_equal_positions_root_by_root(method):
    traj = driving(THREE, 60, seed=6)
    est = run(traj, ALL_SEEN, EstimatorConfig(method=method), noise=0.3, seed=9)[0]
    together = est.positions_of_roots(np.arange(3))
    for root in range(3):
        for a, b in zip(together, est.positions(root=root)):
            np.testing.assert_array_equal(a[root], b)


def reference_chains(graph: list[list[tuple]], root: int) -> tuple[np.ndarray, ...]:
    """The straightforward Dijkstra that ``_chains`` vectorises (one root, Python lists, lowest index on ties):
    graph[u] lists ``(v, cost, theta_uv, d_uv x, d_uv y, updated)``."""
    n = len(graph)
    cost, done = [math.inf] * n, [False] * n
    theta, dx, dy, updated = [0.0] * n, [0.0] * n, [0.0] * n, [-math.inf] * n
    cost[root], updated[root] = 0.0, math.inf
    via: list[tuple | None] = [None] * n
    while True:
        frontier = [(cost[v], v) for v in range(n) if not done[v]]
        if not frontier or math.isinf(min(frontier)[0]):
            break
        u = min(frontier)[1]
        done[u] = True
        if via[u] is not None:
            p, (_, _, th, ex, ey, upd) = via[u]
            c, s = math.cos(theta[p]), math.sin(theta[p])
            theta[u] = float(wrap_angle(theta[p] + th))
            dx[u], dy[u] = dx[p] + c * ex - s * ey, dy[p] + s * ex + c * ey
            updated[u] = min(updated[p], upd)
        for edge in graph[u]:
            v, c = edge[0], cost[u] + edge[1]
            if not done[v] and c < cost[v]:
                cost[v], via[v] = c, (u, edge)
    return np.array(theta), np.column_stack([dx, dy]), np.array(done), np.array(updated)


def test_chains_for_every_root_equal_the_reference_dijkstra():
    """Teams of one to three random graphs (the blocks of a batched env's estimator), roots from any of them."""
    from minik_env.estimation import _chains

    rng = np.random.default_rng(0)
    for _ in range(300):
        n, teams = int(rng.integers(2, 12)), int(rng.integers(1, 4))
        cost, theta = np.full((teams, n, n), np.inf), np.zeros((teams, n, n))
        d, updated = np.zeros((teams, n, n, 2)), np.full((teams, n, n), -np.inf)
        graphs: list[list[list[tuple]]] = [[[] for _ in range(n)] for _ in range(teams)]
        for t, graph in enumerate(graphs):
            for a in range(n):
                for b in range(a + 1, n):
                    if rng.random() < 0.35:  # sparse graphs: some robots unreachable; equal costs: ties
                        c, th = float(rng.choice([0.5, 1.0, rng.random()])), float(rng.uniform(-3, 3))
                        d_ab, when = rng.normal(size=2), float(rng.uniform(0, 10))
                        th_ba = float(wrap_angle(-th))
                        d_ba = -np.array([math.cos(th_ba) * d_ab[0] - math.sin(th_ba) * d_ab[1],
                                          math.sin(th_ba) * d_ab[0] + math.cos(th_ba) * d_ab[1]])
                        cost[t, a, b] = cost[t, b, a] = c
                        theta[t, a, b], theta[t, b, a], d[t, a, b], d[t, b, a] = th, th_ba, d_ab, d_ba
                        updated[t, a, b] = updated[t, b, a] = when
                        graph[a].append((b, c, th, *d_ab, when))
                        graph[b].append((a, c, th_ba, *d_ba, when))
        roots = rng.permutation(teams * n)[: int(rng.integers(1, teams * n + 1))]  # robot indices over the teams
        got = _chains(cost, theta, d, updated, roots)
        for k, root in enumerate(roots):
            expect = reference_chains(graphs[root // n], int(root % n))
            for expected, actual in zip(expect, (x[k] for x in got), strict=True):
                np.testing.assert_array_equal(actual, expected)  # bit for bit: the same sums in the same order


def test_a_far_first_sighting_is_not_trusted_until_the_fit_is_certain():
    # robot 1 sees robot 0 4 m away, with heading noise: the first fits are tenths of a metre off and are not
    # reported (trust_sightings); after enough sightings the pair is known and right. Without the gate the first
    # sighting is reported at once.
    poses0 = np.array([[0.0, 0.0, 0.0], [4.0, 0.0, np.pi]])
    traj = turning(poses0, 80, rate=0.3)
    seen = np.zeros((2, 2), dtype=bool)
    seen[1, 0] = True
    weighting = Weighting(0.02, 0.05, heading_sigma=0.19)
    assert weighting.trusted_variance() == pytest.approx(max(0.07**2 / 2, 0.07**2))
    assert Weighting(0.3, 0.0).trusted_variance() == pytest.approx(0.09 / 2)  # scales with the noise model
    assert Weighting(trust_sightings=None).trusted_variance() == math.inf
    assert Weighting(heading_sigma=None).trusted_variance() == math.inf
    config = EstimatorConfig(method="lsq", trust_range_factor=0.0)  # the gate at its own lever (3 m)
    gated = run(traj[:1], seen, config, weighting, noise=0.2, seed=3)
    assert not gated[1].transforms()[2][0]
    ungated = run(traj[:1], seen, config, Weighting(0.02, 0.05, heading_sigma=0.19, trust_sightings=None), noise=0.2,
                  seed=3)
    assert ungated[1].transforms()[2][0]
    gated = run(traj, seen, config, weighting, noise=0.2, seed=3)
    assert gated[1].transforms()[2][0] and max_error(gated[1:], traj) < 0.15
    for bad in (0, -1.0, math.inf, True, "2"):
        with pytest.raises(ValueError, match="trust_sightings"):
            Weighting(trust_sightings=bad)


# --- pair fits passed on over a lossy link ----------------------------------------------------------------------

def test_a_pair_not_yet_trusted_keeps_its_correspondences_longer_on_a_lossy_link():
    from minik_env.estimation import forming_window

    assert forming_window(10.0, 0.0) == 10.0  # a perfect link: the window itself
    assert forming_window(10.0, 0.5) == pytest.approx(20.0) and forming_window(10.0, 0.9) == pytest.approx(100.0)
    assert forming_window(10.0, 0.99) == pytest.approx(120.0)  # capped
    # a standing pair seen once at t = 0, then nothing: its rows outlive window_s only while it is untrusted
    traj = driving(THREE, 5, seed=1)
    seen = np.zeros((5, 3, 3), dtype=bool)
    seen[0, 0, 1] = True
    config = EstimatorConfig(comm_drop_rate=0.5, window_s=2.0)
    (est,) = [e for e in run(traj, seen, config) if e.index == 0]
    solver = est._solver
    solver.update(3.0, None)
    assert len(solver.rows_time) == 1 and not solver.trusted.any()  # 3 s old, kept for 4 s
    solver.update(4.5, None)
    assert len(solver.rows_time) == 0


def test_a_robot_adopts_a_more_certain_shared_pair_fit_and_trusts_it():
    traj = driving(THREE, 60, seed=3)
    seen = np.zeros((3, 3), dtype=bool)
    seen[0, 1] = seen[1, 0] = True  # only robots 0 and 1 see each other
    member = run(traj, seen, EstimatorConfig())[0]
    fits = member.shared_fits()  # robot 0's trusted estimates of its own pairs: (0, 1)
    assert (fits.a.tolist(), fits.b.tolist()) == ([0], [1])
    outsider = FrameEstimator(2, 3, EstimatorConfig())
    t = 6.0
    outsider.update(t, [Message(0, t, np.zeros(3), np.zeros(0, dtype=int), np.zeros((0, 2)), np.zeros(0), fits)])
    theta, d, known, age = outsider.transforms(root=0)  # robot 2 now knows where 1 is relative to 0, no sighting
    want = member.transforms(root=0)
    assert known[1] and not known[2]
    np.testing.assert_array_equal(theta[1], want[0][1])
    np.testing.assert_array_equal(d[1], want[1][1])
    assert age[1] == pytest.approx(want[3][1] + t - member.time)  # the sender's data, aged to now: no fresher
    # a less certain fit of the same pair does not replace it
    worse = dataclasses.replace(fits, theta=fits.theta + 1.0, var_centroid=fits.var_centroid * 10,
                                var_rotation=fits.var_rotation * 10)
    outsider.update(t + 0.1, [Message(1, t, np.zeros(3), np.zeros(0, dtype=int), np.zeros((0, 2)), np.zeros(0),
                                      worse)])
    np.testing.assert_array_equal(outsider.transforms(root=0)[0][1], want[0][1])


def test_an_own_estimate_that_is_not_trusted_does_not_keep_out_a_trusted_shared_one():
    # under the range-scaled gate a robot's own fit of a far pair can rank surer than the pair's own trusted fit and
    # still miss the gate: random5-delay-20-g1 from seed 1 (2 s of delay) stood for 600 s, three robots never
    # knowing a fourth, until an untrusted own estimate stopped blocking the adoption
    traj = driving(THREE, 60, seed=3)
    seen = np.zeros((3, 3), dtype=bool)
    seen[0, 1] = seen[1, 0] = True
    fits = run(traj, seen, EstimatorConfig())[0].shared_fits()  # robot 0's trusted fit of (0, 1)
    outsider = FrameEstimator(2, 3, EstimatorConfig())
    solver, t = outsider._solver, 6.0
    p = solver.pair_id[0, 1]  # the outsider's own estimate of the pair: ten times surer, not trusted
    solver.estimated[p], solver.trusted[p], solver.updated[p] = True, False, t
    solver.var_centroid[p], solver.var_rotation[p] = fits.var_centroid[0] / 10, fits.var_rotation[0] / 10
    outsider.update(t, [Message(0, t, np.zeros(3), np.zeros(0, dtype=int), np.zeros((0, 2)), np.zeros(0), fits)])
    assert solver.trusted[p] and outsider.transforms(root=0)[2][1]
    np.testing.assert_array_equal(solver.theta[p], fits.theta[0])
    # a trusted own estimate that ranks surer is kept, as before
    kept = solver.theta[p].copy()
    solver.var_centroid[p], solver.var_rotation[p] = fits.var_centroid[0] / 10, fits.var_rotation[0] / 10
    worse = dataclasses.replace(fits, theta=fits.theta + 1.0)
    outsider.update(t + 0.1, [Message(1, t, np.zeros(3), np.zeros(0, dtype=int), np.zeros((0, 2)), np.zeros(0),
                                      worse)])
    np.testing.assert_array_equal(solver.theta[p], kept)


@pytest.mark.parametrize("noise_level", [None, 0.05])  # calibrated; the comm suites' noisier sensor
def test_a_team_connects_when_nine_in_ten_messages_are_lost(noise_level):
    import minik_env
    from controllers import make_controller
    from controllers.base import receive_messages, send_messages
    from minik_env import tasks

    task = tasks.reference_task("tree5")
    env = minik_env.parallel_env(task.A, task.rho, comm_drop_rate=0.9, max_steps=900, noise_level=noise_level)
    obs, infos = env.reset(seed=0, options={"initial_poses": tasks.reference_layout(1)})
    controller = make_controller("discovery+planner")
    controller.reset(env.team_spec())
    while env.agents and not env.known_matrix().all():
        actions = controller(obs)
        send_messages(controller, env.comm)
        obs, _, _, _, infos = env.step(actions)
        receive_messages(controller, infos)
    # with sightings and odometry alone a robot outside a pair matched about 1 % of them (52 % known after 600 s);
    # with the pairs' fits passed on but a 10 s window, at noise 0.05 no pair was ever trusted, even by its robots.
    # Everyone knows everyone after 19.5 s (calibrated) and 58.5 s (noise 0.05; 64.3 s before a trusted estimate
    # replaced an untrusted own one), median errors 0.025 and 0.047 m, since the planner's robots turn at pi/6 on a
    # poor link (at pi/3, measured in minik_v5: 16.8 and 47.5 s, with larger errors, 0.038 and 0.065 m)
    assert env.known_matrix().all() and env.time < 90.0
    errors = env.estimate_errors()
    assert np.nanmedian(errors) < 0.1


def test_pair_fits_are_checked_read_only_and_the_most_certain_of_several_counts():
    from minik_env.estimation import PairFits

    with pytest.raises(ValueError, match="pairs a < b"):
        PairFits(np.array([1]), np.array([1]), np.zeros(1), np.zeros((1, 2)), np.ones(1), np.ones(1), np.zeros(1))

    def fits(theta, var_centroid, var_rotation):
        return PairFits(np.array([0]), np.array([1]), np.array([theta]), np.zeros((1, 2)), np.array([var_centroid]),
                        np.array([var_rotation]), np.array([1.0]))

    # ranked at the rank lever (10 m): the surer rotation wins though its centroid is ten times rougher
    good, better = fits(0.1, 1e-4, 2e-5), fits(0.2, 1e-3, 1e-6)  # at 3 m the first would win
    with pytest.raises(ValueError, match="read-only"):
        good.theta[0] = 1.0
    empty = np.zeros(0, dtype=int)
    for order in ((good, better), (better, good)):  # the more certain of the two, whatever the order
        receiver = FrameEstimator(2, 3, EstimatorConfig())
        receiver.update(2.0, [Message(s, 2.0, np.zeros(3), empty, np.zeros((0, 2)), np.zeros(0), f)
                              for s, f in enumerate(order)])
        assert receiver.transforms(root=0)[0][1] == pytest.approx(0.2)
    with pytest.raises(ValueError, match="team has 3"):
        receiver.update(2.1, [Message(0, 2.1, np.zeros(3), empty, np.zeros((0, 2)), np.zeros(0), PairFits(
            np.array([0]), np.array([5]), np.zeros(1), np.zeros((1, 2)), np.ones(1), np.ones(1), np.zeros(1)))])


def test_chains_follow_the_surer_rotation_at_the_rank_lever():
    """The direct fit (0, 2) has the surer centroid, the chain 0-1-2 the surer rotations: ranked at the gate's 3 m the
    direct fit wins (0.0010 against 2 x 0.0009 m^2), at the default 10 m the chain (0.0101 against 2 x 0.0010)."""
    from minik_env.estimation import PairFits

    def fit(a, b, theta, var_centroid, var_rotation):
        return PairFits(np.array([a]), np.array([b]), np.array([theta]), np.zeros((1, 2)), np.array([var_centroid]),
                        np.array([var_rotation]), np.array([1.0]))

    shared = PairFits.concatenate([fit(0, 2, 0.3, 1e-4, 1e-4), fit(0, 1, 0.1, 9e-4, 1e-6), fit(1, 2, 0.1, 9e-4, 1e-6)])
    empty = np.zeros(0, dtype=int)
    for weighting, through in ((Weighting(rank_lever=3.0), 0.3), (Weighting(), 0.2)):
        estimator = FrameEstimator(0, 3, EstimatorConfig(), weighting)
        estimator.update(2.0, [Message(1, 2.0, np.zeros(3), empty, np.zeros((0, 2)), np.zeros(0), shared)])
        theta, _, known, _ = estimator.transforms(root=0)
        assert known.all() and theta[2] == pytest.approx(through)
    assert Weighting().rank_lever == 10.0
    for bad in (0.0, -1.0, math.nan, math.inf, True, "10"):
        with pytest.raises(ValueError, match="rank_lever must be a finite number of metres > 0"):
            Weighting(rank_lever=bad)
        with pytest.raises(ValueError, match="lever_arm must be a finite number of metres > 0"):
            Weighting(lever_arm=bad)


def test_fits_age_with_the_odometry_heading_drift_at_the_rank_lever():
    """Noisy odometry turns the robots' frames apart, so an old fit's rotation is worth less: with the heading drift
    of odometry noise 0.05 a fresh, rougher fit of a pair replaces a sure one 29 s old; without it, it does not."""
    import minik_env
    from minik_env import tasks
    from minik_env.estimation import PairFits, heading_drift_rate

    assert heading_drift_rate(0.0, 1.0, 0.1) == 0.0
    assert heading_drift_rate(0.05, 2.0, 0.1) == pytest.approx(2 * 0.05**2 * 2.0**2 * 0.1)
    assert Weighting().aging_rate() == Weighting().drift_rate  # exact odometry: the ageing of before
    for name in ("drift_rate", "heading_drift_rate"):
        for bad in (-1e-5, math.nan, math.inf, True, "0"):
            with pytest.raises(ValueError, match=f"{name} must be a finite number >= 0"):
                Weighting(**{name: bad})
    drift = heading_drift_rate(0.05, math.pi / 3, 0.1)
    assert Weighting(heading_drift_rate=drift).aging_rate() == pytest.approx(1e-5 + 100 * drift)

    def fit(theta, var_rotation, updated):
        return PairFits(np.array([0]), np.array([1]), np.array([theta]), np.zeros((1, 2)), np.array([1e-4]),
                        np.array([var_rotation]), np.array([updated]))

    empty = np.zeros(0, dtype=int)
    for weighting, kept in ((Weighting(), 0.1), (Weighting(heading_drift_rate=drift), 0.2)):
        estimator = FrameEstimator(2, 3, EstimatorConfig(), weighting)
        for t, shared in ((1.0, fit(0.1, 1e-6, 1.0)), (30.0, fit(0.2, 1e-4, 29.9))):
            estimator.update(t, [Message(0, t, np.zeros(3), empty, np.zeros((0, 2)), np.zeros(0), shared)])
        assert estimator.transforms(root=0)[0][1] == pytest.approx(kept)
    task = tasks.reference_task("tree5")
    for noise, expected in ((0.0, 0.0), (0.05, drift)):
        env = minik_env.parallel_env(task.A, task.rho, odometry_noise=noise)
        env.reset(seed=0)
        assert env.provider.weighting.heading_drift_rate == pytest.approx(expected)


def test_group_median_is_the_lower_median_of_each_group():
    """The padded-table median equals a straightforward per-group sort (NaN last, lower median, empty groups NaN),
    on random groups with ties and NaNs."""
    from minik_env.estimation import _group_median

    rng = np.random.default_rng(3)
    for _ in range(200):
        groups, rows = int(rng.integers(1, 30)), int(rng.integers(0, 400))
        g = rng.integers(0, groups, rows)
        x = np.round(rng.exponential(size=rows), int(rng.integers(0, 3)))  # rounded: ties
        x[rng.random(rows) < 0.05] = np.nan
        expected = np.full(groups, np.nan)
        for k in range(groups):
            values = sorted(x[g == k].tolist(), key=lambda v: (math.isnan(v), v))
            if values:
                expected[k] = values[(len(values) - 1) // 2]
        np.testing.assert_array_equal(_group_median(g, x, groups), expected)


@pytest.mark.parametrize("falsify", [True, False])
def test_a_robot_that_slides_unseen_is_placed_by_the_new_sightings_not_the_old_sure_fit(falsify, monkeypatch):
    """Robot 1 circles robot 0 at 1 m; at 30 s it jumps to 3 m and turns in place there, and its odometry misses 1 m
    of the jump (a wall pushing it sideways under encoder odometry). Robot 0 keeps seeing it (it no longer sees robot
    0); robots 1 and 2 no longer see each other. The new fit of pair 0-1 places its data 1 m from the old, sure one:
    it replaces it, and pair 1-2's fit, which no sighting renews, ages by the jump, so robot 2 follows 2-0-1. Without
    the test the old fit of pair 0-1 stays, for the one-way sightings at 3 m of a robot turning in place are never as
    certain, and robot 1 is placed 1 m off. Both with the far-pair settings off (minik_v5): with the still window
    the new sightings of robot 1 turning in place add up until they are surer than the old fit, which places it
    without the test too."""
    from minik_env import estimation

    if not falsify:
        monkeypatch.setattr(estimation, "_FALSIFIED_SIGMAS", math.inf)
    steps, jump_step = 600, 300
    t = DT * np.arange(steps)
    trajectory = np.zeros((steps, 3, 3))  # (T, N, 3) world poses
    trajectory[:, 0, 2] = 0.2 * t  # robot 0 turns in place at the origin, robot 2 at (-1.5, 0)
    trajectory[:, 1] = np.column_stack([np.cos(0.3 * t), np.sin(0.3 * t), 0.3 * t + math.pi / 2])
    trajectory[jump_step:, 1, :2] = [0.0, 3.0]
    trajectory[:, 2] = np.column_stack([np.full(steps, -1.5), np.zeros(steps), -0.2 * t])
    origins = np.repeat(trajectory[0][None], steps, axis=0)  # (T, N, 3) each robot's odometry origin in the world
    jump = trajectory[jump_step, 1, :2] - trajectory[jump_step - 1, 1, :2]
    origins[jump_step:, 1, :2] += jump / np.linalg.norm(jump)  # 1 m of the jump is not in robot 1's odometry
    seen = np.repeat(ALL_SEEN[None], steps, axis=0)
    seen[jump_step:, 1, 2] = seen[jump_step:, 2, 1] = seen[jump_step:, 1, 0] = False
    rng = np.random.default_rng(0)
    estimator = FrameEstimator(0, 3, EstimatorConfig(trust_range_factor=0.0, still_window_s=0.0), Weighting(),
                               all_roots=True)
    for k in range(steps):
        rel = relative_positions(trajectory[k])
        rel = rel + 0.02 * np.linalg.norm(rel, axis=-1, keepdims=True) * rng.standard_normal((3, 3, 2))
        heading = wrap_angle(trajectory[k, None, :, 2] - trajectory[k, :, None, 2] + 0.05 * rng.standard_normal((3, 3)))
        estimator.update_perfect(k * DT, odometry(origins[k], trajectory[k]), seen[k], rel, heading)
    truth = truth_in_initial_frames(origins[-1], trajectory[-1])  # in the odometry frames, slide included
    odo = odometry(origins[-1], trajectory[-1])
    errors = np.array([np.linalg.norm(estimator.positions(odo, root=i)[0] - truth[i], axis=-1) for i in range(3)])
    if not falsify:
        assert errors[0, 1] > 0.5 and errors[2, 1] > 0.5
        return
    assert np.nanmax(errors) < 0.1
    # on a lossy link the others' sure fit of pair 1-2 from before the slide is not adopted back
    from minik_env.estimation import PairFits
    from minik_env.geometry import compose, invert

    start = trajectory[0]
    theta, d = compose(invert((start[1, 2], start[1, :2])), (start[2, 2], start[2, :2]))  # T_12 before the slide
    stale = PairFits(np.array([1]), np.array([2]), np.array([theta]), np.array([d]), np.array([1e-8]),
                     np.array([1e-10]), np.array([29.0]))
    estimator.update(steps * DT, [Message(1, steps * DT, odo[1], np.zeros(0, dtype=int), np.zeros((0, 2)),
                                          np.zeros(0), stale)])
    assert np.linalg.norm(estimator.positions(odo, root=2)[0][1] - truth[2, 1]) < 0.1


# --- far pairs and robots that stay put (issue 11, section 1) ---------------------------------------------------

def _far_pair(seed: int, **settings) -> tuple[float | None, float]:
    """Two robots 4.2 m apart turning in place at pi/6 for 60 s, on board at noise 0.05: when robot 0's estimator
    first trusts the pair (None: never), and robot 0's placement error of robot 1 at the end (m; nan if unknown)."""
    import minik_env

    env = minik_env.parallel_env(np.array([[0, 1], [1, 0]]), 2.0, 0.5, max_steps=1000, noise_level=0.05, **settings)
    env.reset(seed=seed, options={"initial_poses": np.array([[0.0, 0.0, 0.0], [4.2, 0.0, 1.0]])})
    trusted_at = None
    for _ in range(600):
        env.step({agent: np.array([0.0, 0.5], dtype=np.float32) for agent in env.agents})
        if trusted_at is None and env.provider._estimators[0]._solver.trusted[0]:
            trusted_at = env.time
    return trusted_at, float(env.estimate_errors()[0, 1])


def test_a_far_pair_must_be_surer_and_robots_that_stay_put_keep_their_sightings():
    # with both settings off (minik_v5) the pair is trusted after 5.5 s; at a lever of its 4.2 m range
    # (trust_range_factor=1) it is never trusted while the 10 s window holds the same few sightings of two turning
    # robots, and with still_window_s the sightings of robots that stay put add up, so it is trusted after 13 s and
    # placed surer
    default = [_far_pair(seed, trust_range_factor=0.0, still_window_s=0.0) for seed in range(3)]
    assert all(at == pytest.approx(5.5) for at, _ in default)
    assert _far_pair(0, trust_range_factor=1.0, still_window_s=0.0)[0] is None
    both = [_far_pair(seed, trust_range_factor=1.0, still_window_s=60.0) for seed in range(3)]
    assert all(12.0 < at < 15.0 for at, _ in both)
    assert sum(error for _, error in both) < 0.8 * sum(error for _, error in default)  # 0.065 m against 0.131 m


def test_the_far_pair_settings_are_checked():
    from minik_env.config import EnvConfig

    assert EnvConfig(still_window_s=60.0).estimator_config().still_window_s == 60.0
    assert EnvConfig(trust_range_factor=1.0).estimator_config().trust_range_factor == 1.0
    for bad in ({"still_window_s": 5.0}, {"still_window_s": 10.0}, {"still_window_s": -1.0},
                {"trust_range_factor": -0.5}, {"trust_range_factor": math.nan}):
        with pytest.raises(ValueError, match=next(iter(bad))):
            EnvConfig(**bad)
