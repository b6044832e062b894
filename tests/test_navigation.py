"""controllers.navigation: the robust gradient of the navigation function with slack variables."""

from __future__ import annotations

import json
from decimal import Decimal, localcontext
from importlib import resources

import numpy as np
import pytest

from controllers.navigation import (
    REFERENCE_K,
    initial_slacks,
    is_realized,
    least_exponent,
    navigation_gradient,
    realized_from_pair_d2,
    slack_step,
)
from minik_env import tasks

REF = json.loads(resources.files("minik_env").joinpath("data/reference_scenarios.json").read_text())
RHO, RHO_IJ, K = 3.0, 0.5, 6


def goal(name: str) -> np.ndarray:
    return np.array(REF["goals"][name])


def layout(name: str) -> np.ndarray:
    return np.array(REF["layouts"][name], dtype=float)


def naive_phi(b: np.ndarray, eta: np.ndarray, A: np.ndarray, rho: float, rho_ij: float, k: float) -> float:
    """The textbook formula in float64 (only usable where phi is well away from 1)."""
    iu, ju = np.triu_indices(len(b), 1)
    d2 = ((b[iu] - b[ju]) ** 2).sum(-1)
    sigma = np.where(A[iu, ju] == 1, 1.0, -1.0)
    gamma = ((d2 - rho**2 + sigma * eta[iu, ju] ** 2) ** 2).sum()
    beta = np.prod(d2 - rho_ij**2)
    return gamma / (gamma**k + beta) ** (1.0 / k)


def decimal_gradient(b: np.ndarray, eta: np.ndarray, A: np.ndarray, rho: float, rho_ij: float, k: int,
                     digits: int = 60) -> np.ndarray:
    """grad_b phi by central differences of the textbook formula in 60-digit decimal arithmetic (stdlib only)."""
    n = len(b)
    with localcontext() as ctx:
        ctx.prec = digits
        rho_d, rho_ij_d, step = Decimal(rho), Decimal(rho_ij), Decimal("1e-20")
        eta_d = [[Decimal(float(x)) for x in row] for row in eta]

        def phi(pos: list[list[Decimal]]) -> Decimal:
            gamma, beta = Decimal(0), Decimal(1)
            for i in range(n):
                for j in range(i + 1, n):
                    d2 = (pos[i][0] - pos[j][0]) ** 2 + (pos[i][1] - pos[j][1]) ** 2
                    sign = 1 if A[i, j] == 1 else -1
                    gamma += (d2 - rho_d**2 + sign * eta_d[i][j] ** 2) ** 2
                    beta *= d2 - rho_ij_d**2
            return gamma / (gamma**k + beta) ** (Decimal(1) / Decimal(k))

        base = [[Decimal(float(x)) for x in row] for row in b]
        grad = np.zeros((n, 2))
        for i in range(n):
            for a in range(2):
                plus = [row[:] for row in base]
                minus = [row[:] for row in base]
                plus[i][a] += step
                minus[i][a] -= step
                grad[i, a] = float((phi(plus) - phi(minus)) / (2 * step))
    return grad


SMALL_RHO, SMALL_K = 1.2, 3


def small_config(seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A 4-cycle on a perturbed unit square with rho = 1.2, slacks making every slack equation s_p small:
    phi is far from 1 there, so float64 finite differences of phi itself work."""
    rng = np.random.default_rng(seed)
    A = np.array([[0, 1, 1, 0], [1, 0, 0, 1], [1, 0, 0, 1], [0, 1, 1, 0]])
    b = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [1.0, 1.0]]) + rng.uniform(-0.1, 0.1, (4, 2))
    iu, ju = np.triu_indices(4, 1)
    d2 = ((b[iu] - b[ju]) ** 2).sum(-1)
    sigma = np.where(A[iu, ju] == 1, 1.0, -1.0)
    eta = np.zeros((4, 4))
    eta[iu, ju] = np.sqrt(sigma * (rng.uniform(-0.3, 0.3, iu.size) - d2 + SMALL_RHO**2))
    return b, eta, A


@pytest.mark.parametrize("seed", range(5))
def test_gradients_match_finite_differences_where_phi_is_far_from_one(seed: int) -> None:
    b, eta, A = small_config(seed)
    rho, rho_ij, k = SMALL_RHO, 0.5, SMALL_K
    nav = navigation_gradient(b, eta, A, rho, rho_ij, k)
    phi = naive_phi(b, eta, A, rho, rho_ij, k)
    assert phi < 0.9  # the regime where float64 FD of phi is meaningful
    assert nav.phi == pytest.approx(phi, rel=1e-12)
    h = 1e-6
    fd = np.zeros_like(b)
    for i in range(4):
        for a in range(2):
            e = np.zeros_like(b)
            e[i, a] = h
            fd[i, a] = (naive_phi(b + e, eta, A, rho, rho_ij, k) - naive_phi(b - e, eta, A, rho, rho_ij, k)) / (2 * h)
    assert np.max(np.abs(nav.grad_positions - fd)) / np.max(np.abs(fd)) < 1e-5
    iu, ju = np.triu_indices(4, 1)
    fd_eta = np.zeros(iu.size)
    for p, (i, j) in enumerate(zip(iu, ju)):
        e = np.zeros_like(eta)
        e[i, j] = h
        fd_eta[p] = (naive_phi(b, eta + e, A, rho, rho_ij, k) - naive_phi(b, eta - e, A, rho, rho_ij, k)) / (2 * h)
    grad_eta = nav.grad_eta
    assert np.max(np.abs(grad_eta[iu, ju] - fd_eta)) / np.max(np.abs(fd_eta)) < 1e-5
    assert np.array_equal(grad_eta, grad_eta.T) and np.all(np.diag(grad_eta) == 0)


@pytest.mark.parametrize("goal_name", ["cycle5", "path5", "edge_plus_path3", "tree5"])
@pytest.mark.parametrize("layout_name", ["pos2", "pos5", "pos7", "pos10"])
def test_log_one_minus_phi_finite_differences_at_reference_starts(goal_name: str, layout_name: str) -> None:
    """There phi = 1 - O(1e-12): FD of log(1 - phi) (well conditioned, computed without cancellation) checks
    the tiny gradient: grad log(1 - phi) = -grad phi / (1 - phi)."""
    A, b = goal(goal_name), layout(layout_name)
    eta = initial_slacks(A, RHO, RHO_IJ)
    nav = navigation_gradient(b, eta, A, RHO, RHO_IJ, K)
    assert 0.0 < nav.one_minus_phi < 1e-8
    analytic = -nav.grad_positions / nav.one_minus_phi  # (N, 2)
    h = 1e-5
    steps = np.eye(b.size).reshape(-1, *b.shape) * h  # (2N, N, 2) one coordinate each
    plus = navigation_gradient(b + steps, np.broadcast_to(eta, (len(steps),) + eta.shape), A, RHO, RHO_IJ, K)
    minus = navigation_gradient(b - steps, np.broadcast_to(eta, (len(steps),) + eta.shape), A, RHO, RHO_IJ, K)
    fd = ((np.log(plus.one_minus_phi) - np.log(minus.one_minus_phi)) / (2 * h)).reshape(b.shape)
    assert np.max(np.abs(analytic - fd)) / np.max(np.abs(fd)) < 1e-5


@pytest.mark.parametrize("layout_name", ["pos1", "pos3", "pos2"])
def test_direction_matches_60_digit_evaluation_for_cycle5(layout_name: str) -> None:
    A, b = goal("cycle5"), layout(layout_name)
    eta = initial_slacks(A, RHO, RHO_IJ)
    nav = navigation_gradient(b, eta, A, RHO, RHO_IJ, K)
    exact = decimal_gradient(b, eta, A, RHO, RHO_IJ, K)
    assert np.max(np.abs(nav.grad_positions - exact)) / np.max(np.abs(exact)) < 1e-12
    norms = np.linalg.norm(exact, axis=1)
    moving = norms > 1e-9 * norms.max()
    expected = -exact[moving] / norms[moving, None]
    assert np.max(np.abs(nav.direction[moving] - expected)) < 1e-12
    # a robot whose true gradient vanishes (the middle one of the symmetric pos1 line) gets no direction at all
    assert np.all(nav.direction[~moving] == 0.0)
    if layout_name == "pos1":
        assert not moving[2]


def test_batched_evaluation_equals_single_evaluations() -> None:
    A = goal("tree5")
    eta = initial_slacks(A, RHO, RHO_IJ)
    bs = np.stack([layout(f"pos{i}") for i in range(1, 11)])  # (10, 5, 2)
    bs[3, 1] = bs[3, 0] + [0.1, 0.0]  # one colliding configuration in the batch
    etas = np.broadcast_to(eta, (10, 5, 5))
    batch = navigation_gradient(bs, etas, A, RHO, RHO_IJ, K)
    for m in range(10):
        one = navigation_gradient(bs[m], eta, A, RHO, RHO_IJ, K)
        np.testing.assert_allclose(batch.direction[m], one.direction, atol=1e-15)
        np.testing.assert_allclose(batch.grad_positions[m], one.grad_positions, rtol=1e-13, atol=0)
        assert batch.collision[m] == one.collision == (m == 3)


def test_collision_separates_the_colliding_pair_without_nan() -> None:
    A = goal("cycle5")
    eta = initial_slacks(A, RHO, RHO_IJ)
    b = layout("pos2")
    b[1] = b[0] + [0.3, -0.1]  # d < rho_ij: beta changes sign
    nav = navigation_gradient(b, eta, A, RHO, RHO_IJ, K)
    fields = [nav.gamma, nav.log_phi, nav.one_minus_phi, nav.h_positions, nav.h_eta, nav.direction, nav.phi,
              nav.grad_positions, nav.grad_eta]
    assert not any(np.isnan(np.asarray(f)).any() for f in fields)
    assert nav.collision and nav.phi == 1.0 and np.all(nav.grad_positions == 0)
    away = b[0] - b[1]
    assert nav.direction[0] @ away > 0 and nav.direction[1] @ away < 0
    np.testing.assert_allclose(np.linalg.norm(nav.direction[:2], axis=1), 1.0)
    assert np.all(nav.direction[2:] == 0.0)


def test_coincident_robots_get_opposite_directions() -> None:
    A = goal("path5")
    b = layout("pos2")
    b[3] = b[2]
    nav = navigation_gradient(b, initial_slacks(A, RHO, RHO_IJ), A, RHO, RHO_IJ, K)
    assert nav.collision
    np.testing.assert_array_equal(nav.direction[2], [-1.0, 0.0])
    np.testing.assert_array_equal(nav.direction[3], [1.0, 0.0])


def test_exact_minimum_gamma_zero_is_finite() -> None:
    A = np.array([[0, 1], [1, 0]])
    b = np.array([[0.0, 0.0], [1.0, 2.0]])  # d^2 = 5 = rho^2 - eta^2 exactly
    eta = np.array([[0.0, 2.0], [2.0, 0.0]])
    nav = navigation_gradient(b, eta, A, 3.0, 0.5, K)
    assert nav.gamma == 0.0 and nav.phi == 0.0 and nav.log_phi == -np.inf and nav.one_minus_phi == 1.0
    assert np.all(np.isfinite(nav.grad_positions)) and np.all(nav.grad_positions == 0)
    assert np.all(nav.direction == 0.0) and np.all(np.isfinite(nav.grad_eta))


def test_directions_are_unit_or_zero_and_descend() -> None:
    A = goal("cycle5")
    eta = initial_slacks(A, RHO, RHO_IJ)
    for i in range(1, 11):
        b = layout(f"pos{i}")
        nav = navigation_gradient(b, eta, A, RHO, RHO_IJ, K)
        norms = np.linalg.norm(nav.direction, axis=1)
        assert np.all((np.abs(norms - 1) < 1e-12) | (norms == 0))
        # moving one robot a little along its direction lowers phi: 1 - phi grows
        r = int(np.argmax(norms))
        moved = b.copy()
        moved[r] += 1e-3 * nav.direction[r]
        assert navigation_gradient(moved, eta, A, RHO, RHO_IJ, K).one_minus_phi > nav.one_minus_phi


def test_initial_slacks_and_slack_step() -> None:
    A = goal("path5")
    eta = initial_slacks(A, RHO, RHO_IJ)
    assert np.all(np.diag(eta) == 0)
    assert np.all(eta[(A == 1)] == RHO - RHO_IJ)
    off = (A == 0) & ~np.eye(5, dtype=bool)
    assert np.all(eta[off] == RHO + RHO_IJ)
    # the reference's raw Euler step hardly moves the slacks away from the goal (gradient ~1e-13)
    nav = navigation_gradient(layout("pos2"), eta, A, RHO, RHO_IJ, K)
    stepped = slack_step(eta, nav.grad_eta, 0.1)
    assert 0 < np.max(np.abs(stepped - eta)) < 1e-10
    # in a regime where the slack gradient is large, a step along -grad lowers phi
    b, eta4, A4 = small_config(0)
    nav4 = navigation_gradient(b, eta4, A4, SMALL_RHO, 0.5, SMALL_K)
    after = navigation_gradient(b, slack_step(eta4, nav4.grad_eta, 1e-3), A4, SMALL_RHO, 0.5, SMALL_K)
    assert after.phi < nav4.phi


def test_is_realized() -> None:
    A = np.array([[0, 1, 0], [1, 0, 1], [0, 1, 0]])
    b = np.array([[0.0, 0.0], [2.9, 0.0], [5.8, 0.0]])
    assert is_realized(b, A, 3.0)
    assert not is_realized(b * 1.05, A, 3.0)  # edges too long
    assert not is_realized(np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]]), A, 3.0)  # 0-2 too close
    assert is_realized(np.array([[0.0, 0.0], [1.5, 0.0], [3.0, 0.0]]), A, 3.0)  # d = rho counts as apart
    batch = np.stack([b, b * 1.05])
    np.testing.assert_array_equal(is_realized(batch, A, 3.0), [True, False])
    nav = navigation_gradient(batch, np.zeros((2, 3, 3)), A, 3.0, 0.5, K)
    np.testing.assert_array_equal(realized_from_pair_d2(nav.pair_d2, A, 3.0), [True, False])


def test_least_exponent_is_the_smallest_integer_above_a_quarter_of_n_n_minus_1() -> None:
    assert [least_exponent(n) for n in range(2, 11)] == [1, 2, 4, 6, 8, 11, 15, 19, 23]
    assert least_exponent(5) == REFERENCE_K  # the reference's k = 6 is just enough for its five robots


@pytest.mark.parametrize("name", ["complete6", "complete7", "path7", "cycle8", "path10"])
def test_below_the_least_exponent_the_descent_spreads_a_team_and_above_it_gathers_it(name: str) -> None:
    """Along b -> s b: with k = 6 from 6 robots on, 1 - phi grows with s (phi falls away from the goal) and -grad
    phi points outwards on the whole (sum_i -grad_i . (b_i - centroid) > 0); with least_exponent(N) both turn."""
    A = tasks.goal_by_name(name)
    n = len(A)
    b = np.random.default_rng(0).uniform(-1.0, 1.0, (n, 2))  # (N, 2)
    centred = b - b.mean(axis=0)
    eta = initial_slacks(A, RHO, RHO_IJ)
    for k, spreads in ((REFERENCE_K, True), (least_exponent(n), False)):
        navs = [navigation_gradient(s * b, eta, A, RHO, RHO_IJ, k) for s in (10.0, 40.0)]
        assert [bool(-(nav.h_positions * centred).sum() > 0) for nav in navs] == [spreads, spreads], k
        assert (navs[1].one_minus_phi > navs[0].one_minus_phi) == spreads, k


@pytest.mark.parametrize("name, k, spreads", [("complete8", 14, True), ("path8", 14, False), ("complete4", 3, False),
                                              ("cycle5", 5, False)])
def test_at_the_bound_the_way_the_descent_goes_depends_on_the_goal(name: str, k: int, spreads: bool) -> None:
    """At k = N (N - 1) / 4 itself beta / gamma^k tends to a constant along b -> s b: 1 - phi neither vanishes nor
    grows to 1, and whether -grad phi points outwards depends on the goal (so the law warns at the bound too)."""
    A = tasks.goal_by_name(name)
    n = len(A)
    assert k == n * (n - 1) / 4 and least_exponent(n) == k + 1
    b = np.random.default_rng(1).uniform(-1.0, 1.0, (n, 2))  # (N, 2)
    centred = b - b.mean(axis=0)
    eta = initial_slacks(A, RHO, RHO_IJ)
    navs = [navigation_gradient(s * b, eta, A, RHO, RHO_IJ, k) for s in (10.0, 40.0, 160.0)]
    assert [bool(-(nav.h_positions * centred).sum() > 0) for nav in navs] == [spreads] * 3
    far = [float(nav.one_minus_phi) for nav in navs[1:]]
    assert 0.0 < far[1] < 1.0 and far[1] == pytest.approx(far[0], rel=0.5)  # a constant, neither 0 nor 1
