import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from minik_env import Task
from minik_env import tasks as T
from minik_env.task import infeasibility


@pytest.mark.parametrize(
    "A, rho, match",
    [
        ([[0, 1, 0], [1, 0, 1]], 3.0, "square"),
        ([[0]], 3.0, "at least 2 robots"),
        ([[0, 1], [0, 0]], 3.0, "symmetric"),
        ([[0, 2], [2, 0]], 3.0, "0 or 1"),
        ([[1, 1], [1, 0]], 3.0, "zero diagonal"),
        ([[0, np.nan], [np.nan, 0]], 3.0, "NaN or infinite"),
        ([[0, np.inf], [np.inf, 0]], 3.0, "NaN or infinite"),
        ([[0, 1], [1, 0]], 0.0, "rho must be > 0"),
        ([[0, 1], [1, 0]], -1.0, "rho must be > 0"),
        ([[0, 1], [1, 0]], float("nan"), "rho must be finite"),
        ([[0, 1], [1, 0]], 0.4, "larger than collision_distance"),
        ([["a", "b"], ["b", "a"]], 3.0, "cannot be read as 0/1"),
        ([[0, 1, 0], [1, 0]], 3.0, "rectangular"),
        ([[0, 1j], [1j, 0]], 3.0, "complex"),  # numpy would make it an all-zero goal, with only a warning
        (np.array([[0, 1], [1, 0]], dtype=complex), 3.0, "complex"),
        ([[0, None], [None, 0]], 3.0, "NaN or infinite"),
        ([[0, 1], [1, 0]], True, "rho must be a number, got True"),
        ([[0, 1], [1, 0]], "3", "rho must be a number, got '3'"),
        ([[0, 1], [1, 0]], None, "rho must be a number"),
        ([[0, 1], [1, 0]], float("inf"), "rho must be finite"),
    ],
)
def test_bad_input_gets_a_clear_error(A, rho, match):
    with pytest.raises(ValueError, match=match):
        Task(A, rho)


@pytest.mark.parametrize("value", [True, "0.5", np.bool_(True), [0.5]])
def test_collision_distance_must_be_a_real_number(value):
    with pytest.raises(ValueError, match="collision_distance must be a number"):
        Task([[0, 1], [1, 0]], 3.0, value)
    assert Task([[0, 1], [1, 0]], np.float32(3.0), np.int64(1)).collision_distance == 1.0  # numpy numbers are fine


def test_stars_with_six_or_more_leaves_are_refused_as_unrealizable_with_a_warning():
    for n in range(2, 7):
        assert Task(T.star(n), 3.0).infeasibility() is None
    for n, centre in ((7, 0), (9, 4)):
        with pytest.warns(UserWarning, match=f"goal cannot be realized: robot {centre} has 6 pairwise non-adjacent"):
            task = Task(T.star(n, centre), 3.0)
        assert "at most 5 points pairwise >= rho apart" in task.infeasibility()
        assert task.is_realized(np.zeros((n, 2))) is False  # the task can still be built and used
    A = T.star(7)
    A[1, 2] = A[2, 1] = 1  # two leaves adjacent: 5 pairwise non-adjacent leaves remain, which fit
    assert Task(A, 3.0).infeasibility() is None
    assert infeasibility(T.complete(300)) is None  # dense goals stay cheap: every neighbour is adjacent to the rest


@settings(max_examples=60, deadline=None)
@given(n=st.integers(2, 30), rho=st.floats(1.0, 5.0), seed=st.integers(0, 2**31 - 1))
def test_realizable_goals_pass_the_infeasibility_check(n, rho, seed):
    A, _ = T.random_feasible(n, rho, seed, min_separation=0.1)  # realized by construction
    assert infeasibility(A) is None


@settings(max_examples=80, deadline=None)
@given(n=st.integers(6, 10), density=st.floats(0.0, 1.0), seed=st.integers(0, 2**31 - 1))
def test_infeasibility_finds_every_six_pairwise_non_adjacent_neighbours(n, density, seed):
    rng = np.random.default_rng(seed)
    A = np.triu(rng.random((n, n)) < density, 1)
    A = (A | A.T).astype(int)
    brute = any(not A[np.ix_(c, c)].any() for i in range(n)
                for c in itertools.combinations(np.flatnonzero(A[i]), 6))
    assert (infeasibility(A) is not None) == brute


def test_accepts_lists_arrays_bools_and_float_zero_one():
    A = [[0, 1], [1, 0]]
    for form in (A, np.array(A), np.array(A, dtype=bool), np.array(A, dtype=float), [["0", "1"], ["1", "0"]]):
        task = Task(form, 3.0)
        assert task.A.dtype == np.int64 and task.A.tolist() == A
    with pytest.raises(ValueError, match="read-only|not writeable|assignment destination"):
        task.A[0, 1] = 0


def test_is_realized_and_margins_by_hand():
    task = Task(T.path(3), rho=2.0)
    positions = np.array([[0.0, 0.0], [1.5, 0.0], [3.0, 0.0]])
    assert task.is_realized(positions)
    np.testing.assert_allclose(task.pair_margins(positions), [0.5, 1.0, 0.5])
    positions[2] = [1.8, 0.0]  # robots 0 and 2 now too close (not adjacent)
    assert not task.is_realized(positions)
    assert task.pair_margins(positions)[1] < 0
    with pytest.raises(ValueError, match="shape"):
        task.is_realized(np.zeros((2, 2)))


def test_boundary_convention():
    task = Task([[0, 1], [1, 0]], 2.0)
    assert not task.is_realized([[0, 0], [2.0, 0]])  # adjacent needs d < rho
    task0 = Task([[0, 0], [0, 0]], 2.0)
    assert task0.is_realized([[0, 0], [2.0, 0]])  # non-adjacent needs d >= rho


def test_named_goals():
    assert T.complete(4).sum() == 12
    assert T.cycle(5).sum(axis=0).tolist() == [2] * 5
    assert T.path(4).sum() == 6
    assert T.star(4).sum(axis=0).tolist() == [3, 1, 1, 1]
    for name in T.REFERENCE_GOALS:
        task = T.reference_task(name)
        assert task.n == 5 and task.rho == 3.0 and task.collision_distance == 0.5
    assert T.reference_layout(1).shape == (5, 3)
    np.testing.assert_array_equal(T.reference_layout("pos3")[:2, :2], [[-6, 0], [-8, 0]])
    with pytest.raises(ValueError, match="pos1..pos10"):
        T.reference_layout(11)
    np.testing.assert_array_equal(T.goal_by_name("cycle6"), T.cycle(6))
    with pytest.raises(ValueError, match="unknown goal"):
        T.goal_by_name("hexagon")
    with pytest.raises(ValueError, match="a goal name must be a string"):
        T.goal_by_name(5)
    with pytest.raises(ValueError, match="at most 1000 robots, got 100000"):
        T.goal_by_name("cycle100000")  # not an 80 GB matrix


@settings(max_examples=60, deadline=None)
@given(n=st.integers(2, 9), rho=st.floats(1.0, 5.0), seed=st.integers(0, 2**31 - 1), connected=st.booleans())
def test_random_feasible_is_realized_by_its_configuration(n, rho, seed, connected):
    A, positions = T.random_feasible(n, rho, seed, connected=connected)
    task = Task(A, rho)
    assert task.is_realized(positions)
    assert np.all(task.pair_margins(positions) > 0)
    if connected:
        assert T._is_connected(A)


@settings(max_examples=100, deadline=None)
@given(n=st.integers(2, 7), seed=st.integers(0, 2**31 - 1), rho=st.floats(0.6, 4.0))
def test_is_realized_matches_pairwise_definition(n, seed, rho):
    rng = np.random.default_rng(seed)
    A = np.triu(rng.integers(0, 2, (n, n)), 1)
    A = A + A.T
    positions = rng.uniform(-4, 4, (n, 2))
    task = Task(A, rho)
    expected = all(
        (np.linalg.norm(positions[i] - positions[j]) < rho) == bool(A[i, j])
        for i in range(n) for j in range(i + 1, n)
    )
    assert task.is_realized(positions) == expected
    assert task.is_realized(positions) == bool(np.all(task.satisfied(positions)))
    # margins are positive exactly where satisfied (up to the boundary of non-adjacent pairs)
    assert np.all((task.pair_margins(positions) > 0) <= task.satisfied(positions))


def test_goal_names_prefer_builders_over_reference_names():
    np.testing.assert_array_equal(T.goal_by_name("path5"), T.path(5))  # 0-1-2-3-4
    assert not np.array_equal(T.reference_goal("path5"), T.path(5))  # the reference's path is 1-0-4-3-2
    np.testing.assert_array_equal(T.goal_by_name("tree5"), T.reference_goal("tree5"))


def test_one_goal_test_behind_every_call_site():
    from controllers.navigation import is_realized, realized_from_pair_d2
    from controllers.planner import realized_with
    from minik_env.task import satisfied_pairs

    A = np.array([[0, 1, 0], [1, 0, 1], [0, 1, 0]])
    task = Task(A, 1.0)
    exact = np.array([[0.0, 0.0], [0.5, 0.0], [1.0, 0.0]])  # the non-adjacent pair exactly at rho: satisfied
    np.testing.assert_array_equal(task.satisfied(exact), [True, True, True])
    assert task.is_realized(exact) and is_realized(exact, A, 1.0) and realized_with(exact[None], A, 1.0, 0.0)[0]
    assert not task.is_realized(exact * 2) and not realized_with(exact[None], A, 1.0, 0.01)[0]
    rng = np.random.default_rng(0)
    views = rng.uniform(-1.0, 1.0, size=(4, 200, 3, 2))  # a batch of batches
    i, j = np.triu_indices(3, 1)
    d = np.linalg.norm(views[..., i, :] - views[..., j, :], axis=-1)
    d2 = ((views[..., i, :] - views[..., j, :]) ** 2).sum(axis=-1)
    ok = satisfied_pairs(d, A, 1.0)
    assert ok.shape == (4, 200, 3) and 0 < ok.all(axis=-1).sum() < 800
    np.testing.assert_array_equal(ok, np.where(A[i, j] == 1, d < 1.0, d >= 1.0))
    np.testing.assert_array_equal(realized_from_pair_d2(d2, A, 1.0), satisfied_pairs(d2, A, 1.0, squared=True).all(-1))
    np.testing.assert_array_equal([task.satisfied(v) for v in views[0]], satisfied_pairs(d[0], A, 1.0))
    np.testing.assert_array_equal(realized_with(views[0], A, 1.0, 0.1), satisfied_pairs(d[0], A, 1.0, 0.1).all(-1))
    assert satisfied_pairs(d[0], A, 1.0, 0.1).sum() < ok[0].sum()  # a margin tightens both sides
    with pytest.raises(ValueError, match="margin 0 only"):
        satisfied_pairs(d2, A, 1.0, 0.1, squared=True)


def test_random_feasible_serves_large_teams_and_keeps_the_small_draws():
    import hashlib

    from minik_env.geometry import pairwise_distances
    from minik_env.tasks import _is_connected, random_feasible

    # draws the whole-configuration sampling serves are unchanged (the random-N suites and training rest on them)
    for (n, connected), digest in {(5, True): "83a45f1f69acf3e7", (7, False): "51d7c84499c7d602",
                                   (10, True): "6fbdc1f3084d63ff"}.items():
        _, positions = random_feasible(n, 3.0, 0, connected=connected)
        assert hashlib.sha1(positions.tobytes()).hexdigest()[:16] == digest
    for connected in (True, False):  # 100 robots: placed one at a time once whole configurations keep failing
        A, positions = random_feasible(100, 3.0, 1, connected=connected)
        d = pairwise_distances(positions)[np.triu_indices(100, 1)]
        assert d.min() >= 0.5 and np.abs(d - 3.0).min() >= 1e-6 and (positions >= 0).all()
        assert (positions <= 3.0 * np.sqrt(100)).all()
        np.testing.assert_array_equal(A, (pairwise_distances(positions) < 3.0) & ~np.eye(100, dtype=bool))
        assert _is_connected(A) or not connected
