"""Navigation function with slack variables (the analytic realization law's potential), in a robust form.

For N robots at positions ``b`` (N, 2), a goal adjacency ``A`` (N, N), threshold ``rho``, collision distance
``rho_ij`` and one slack ``eta_p`` per pair p = (i < j), with sigma_p = +1 if a_ij = 1 and -1 if a_ij = 0::

    s_p   = d_p^2 - rho^2 + sigma_p eta_p^2        (zero when the pair's inequality holds with slack eta_p)
    c_p   = d_p^2 - rho_ij^2                       (> 0 when the pair does not collide)
    gamma = sum_p s_p^2,   beta = prod_p c_p,   phi = gamma / (gamma^k + beta)^(1/k)

Why a rescaled form: at ordinary configurations gamma^k ~ 1e24 while beta ~ 1e12, so phi = 1 - O(1e-12) and the
textbook gradient is the difference of two nearly equal terms (the reference's C++ keeps 4-8 digits and can
point the wrong way). Taking the log and simplifying analytically removes the cancellation::

    grad log phi = grad gamma / gamma - (k gamma^(k-1) grad gamma + grad beta) / (k (gamma^k + beta))
                 = w (grad gamma / gamma - (1/k) sum_p grad c_p / c_p),       w = beta / (gamma^k + beta)

so ``grad phi = scale * h`` with the positive scalar ``scale = w (gamma^k + beta)^(-1/k)`` (carried as its log,
``log_scale``, since it is ~1e-16 and can underflow) and the well-scaled vector::

    h_i = sum_{j != i} omega_ij (b_i - b_j),       omega_ij = 4 s_ij - 2 gamma / (k c_ij)

(``h = grad gamma - (gamma / k) grad log beta``; multiplying by gamma keeps it finite at gamma = 0). Likewise
``d phi / d eta_p = scale * 4 sigma_p eta_p s_p``. Every quantity that is near 1 or near 0 is computed through
``log1p``/``expm1``-style primitives: ``log phi = -(1/k) log(1 + beta / gamma^k)`` and ``1 - phi`` keep full
relative precision.

Rounding: a robot whose h_i is below ``NOISE`` (1e-12) times the summed size of its terms gets a zero direction
rather than the direction of rounding residue (the middle robot of the symmetric pos1 line for cycle5, whose true
gradient is exactly zero, would otherwise be sent along +-x at full speed).

Slack dynamics (``slack_step``): eta' = -d phi / d eta with an explicit Euler step, unscaled, as the reference
does (its "Runge-Kutta" reuses one gradient, so it is Euler with step 0.1 s). The raw slack gradient is about
1e-13 away from the goal, so there the slacks keep their initial values (``initial_slacks``: rho - rho_ij for
edges, rho + rho_ij for non-edges, i.e. the law first aims at d^2 = rho^2 -+ (rho -+ rho_ij)^2); only near the goal,
where phi leaves 1, do they move (by 0.1 to 1.3 in kinematic runs of the reference goals). A caller wanting them to
adapt far from the goal must scale the step itself (for instance dt / exp(log_scale)); that is not the reference law.

Collisions (some c_p <= 0): phi is not defined there (beta may be negative). The functions then return
phi = 1 (the value on the obstacle boundary), a zero true gradient (``log_scale = -inf``) and, for every robot in a
colliding pair, a direction that moves it straight away from its colliding partners (coincident robots: the
lower index goes to -x, the higher to +x); robots not in a colliding pair get a zero direction.

Every function broadcasts over leading batch axes: positions ``(..., N, 2)``, slacks ``(..., N, N)``.
Slack matrices are read from their strict upper triangle only; returned slack gradients are symmetric with a zero
diagonal, entry (i, j) being the derivative with respect to the pair's single slack variable.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from minik_env.task import satisfied_pairs

#: Relative size below which a robot's gradient is treated as rounding noise (zero direction): about 4500 ulp.
NOISE = 1e-12
#: The reference's navigation exponent (every published configuration; its robots are five).
REFERENCE_K = 6


def exponent_bound(n: int) -> float:
    """``N (N - 1) / 4``: the navigation exponent at which phi stops rising towards 1 as a team of ``n`` spreads
    (:func:`least_exponent`)."""
    return n * (n - 1) / 4


def least_exponent(n: int) -> int:
    """The smallest integer navigation exponent ``k > N (N - 1) / 4`` (:func:`exponent_bound`) for ``n`` robots.

    Above it phi rises towards 1 as a team spreads, so -grad phi draws a spread-out team together; below it
    phi falls towards 0 and the descent drives the team further apart; at ``k = N (N - 1) / 4`` itself ``1 - phi``
    tends to a constant and the way depends on the goal. Along ``b -> s b`` (s large) gamma grows as
    ``s^4`` and beta as ``s^(2P)``, P = N (N - 1) / 2 pairs, so ``beta / gamma^k`` (about k (1 - phi)) vanishes
    exactly when ``2P < 4k``. The reference's k = 6 passes up to N = 5 (P = 10); N = 6 needs 8, N = 7 11, N = 10 23.
    """
    return math.floor(exponent_bound(n)) + 1


@lru_cache(maxsize=32)
def _pairs(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Pair indices (i < j), the (N, P) incidence matrix (+1 at i, -1 at j) that scatters pair terms to robots,
    and its absolute value transposed (P, N)."""
    iu, ju = np.triu_indices(n, 1)
    incidence = np.zeros((n, iu.size))
    incidence[iu, np.arange(iu.size)] = 1.0
    incidence[ju, np.arange(iu.size)] = -1.0
    abs_t = np.abs(incidence).T.copy()
    for a in (iu, ju, incidence, abs_t):
        a.setflags(write=False)
    return iu, ju, incidence, abs_t


@lru_cache(maxsize=32)
def _pair_signs(a_bytes: bytes, shape: tuple[int, ...], dtype: str, n: int) -> np.ndarray:
    """(P,) +1 where a_ij = 1, -1 elsewhere, pairs i < j of n robots (cached: a team asks with the same A at every
    call)."""
    A = np.frombuffer(a_bytes, dtype=dtype).reshape(shape)
    iu, ju = np.triu_indices(n, 1)
    sigma = 2.0 * (A[iu, ju] == 1) - 1.0
    sigma.setflags(write=False)
    return sigma


def initial_slacks(A: np.ndarray, rho: float, rho_ij: float) -> np.ndarray:
    """Reference initial slacks: rho - rho_ij where a_ij = 1, rho + rho_ij where a_ij = 0; zero diagonal. (N, N)."""
    A = np.asarray(A)
    eta = np.where(A == 1, rho - rho_ij, rho + rho_ij).astype(float)
    np.fill_diagonal(eta, 0.0)
    return eta


def slack_step(eta: np.ndarray, grad_eta: np.ndarray, dt: float) -> np.ndarray:
    """One explicit Euler step of eta' = -d phi / d eta (the reference's update, step dt; see module card)."""
    return eta - dt * grad_eta


def is_realized(positions: np.ndarray, A: np.ndarray, rho: float) -> np.ndarray:
    """Whether every pair satisfies d < rho if a_ij = 1 and d >= rho if a_ij = 0. (..., N, 2) -> (...) bool."""
    iu, ju, _, _ = _pairs(positions.shape[-2])
    dp = positions.take(iu, axis=-2) - positions.take(ju, axis=-2)  # (..., P, 2)
    return realized_from_pair_d2(dp[..., 0] ** 2 + dp[..., 1] ** 2, A, rho)


def realized_from_pair_d2(pair_d2: np.ndarray, A: np.ndarray, rho: float) -> np.ndarray:
    """:func:`is_realized` from squared pair distances ``(..., P)`` in ``np.triu_indices(N, 1)`` order."""
    return np.all(satisfied_pairs(pair_d2, A, rho, squared=True), axis=-1)


@dataclass(frozen=True)
class NavigationGradient:
    """phi and its gradients at a (batch of) configuration(s); see the module card for the formulas.

    Shapes: ``B`` = the leading batch shape (``()`` for one configuration).
    """

    pair_d2: np.ndarray  # (B, P) squared pair distances, pairs in np.triu_indices(N, 1) order
    gamma: np.ndarray  # (B) sum of squared slack equations
    log_beta: np.ndarray  # (B) log prod_p c_p (-inf in collision)
    log_phi: np.ndarray  # (B) log phi, full relative precision (0 in collision)
    log_scale: np.ndarray  # (B) log of the positive factor with grad phi = exp(log_scale) * h (-inf in collision)
    h_positions: np.ndarray  # (B, N, 2) rescaled position gradient (collision: minus the separating motion)
    h_eta: np.ndarray  # (B, N, N) rescaled slack gradient, symmetric, zero diagonal
    direction: np.ndarray  # (B, N, 2) unit vector of -grad_{b_i} phi per robot (zero where undefined)
    collision: np.ndarray  # (B) bool, some pair has d <= rho_ij

    @property
    def one_minus_phi(self) -> np.ndarray:
        """(B) 1 - phi, full relative precision."""
        return -np.expm1(self.log_phi)

    @property
    def phi(self) -> np.ndarray:
        """(B) phi itself (rounds to 1 at most configurations; prefer ``log_phi`` / ``one_minus_phi``)."""
        return np.exp(self.log_phi)

    @property
    def grad_positions(self) -> np.ndarray:
        """(B, N, 2) the true d phi / d b (about 1e-12 at typical configurations; may underflow)."""
        return np.exp(self.log_scale)[..., None, None] * self.h_positions

    @property
    def grad_eta(self) -> np.ndarray:
        """(B, N, N) the true d phi / d eta_p (about 1e-13 at typical configurations; may underflow)."""
        return np.exp(self.log_scale)[..., None, None] * self.h_eta


def navigation_gradient(positions: np.ndarray, eta: np.ndarray, A: np.ndarray, rho: float, rho_ij: float,
                        k: float = 6.0) -> NavigationGradient:
    """Evaluate phi, its position and slack gradients and the per-robot descent directions.

    positions: ``(..., N, 2)``; eta: ``(..., N, N)`` (upper triangle used); A: ``(N, N)`` 0/1;
    rho: adjacency threshold; rho_ij: collision distance (one value for every pair); k: navigation exponent.
    """
    positions = np.asarray(positions, dtype=float)
    n = positions.shape[-2]
    iu, ju, incidence, abs_incidence_t = _pairs(n)
    A = np.asarray(A)
    sigma = _pair_signs(A.tobytes(), A.shape, A.dtype.str, n)  # (P,) +1 edge, -1 non-edge
    eta_p = np.asarray(eta, dtype=float)[..., iu, ju]  # (..., P)

    dp = positions.take(iu, axis=-2) - positions.take(ju, axis=-2)  # (..., P, 2) b_i - b_j
    d2 = dp[..., 0] ** 2 + dp[..., 1] ** 2  # (..., P)
    s = d2 - rho * rho + sigma * eta_p * eta_p  # (..., P)
    c = d2 - rho_ij * rho_ij  # (..., P)
    gamma = (s * s).sum(axis=-1)  # (...)
    colliding = c <= 0.0  # (..., P)
    collision = colliding.any(axis=-1)  # (...)
    c_safe = np.where(colliding, 1.0, c)  # keeps logs/divisions finite; collided batch entries are replaced below

    with np.errstate(divide="ignore", invalid="ignore"):
        log_beta = np.log(c_safe).sum(axis=-1)  # (...)
        k_log_gamma = k * np.log(gamma)  # (...) -inf at gamma = 0
        r = log_beta - k_log_gamma  # (...) log(beta / gamma^k), +inf at gamma = 0
        log_phi = np.logaddexp(0.0, r) / -k  # -(1/k) log(1 + beta / gamma^k), no cancellation
        log_w = -np.logaddexp(0.0, -r)  # log(beta / (gamma^k + beta))
        log_scale = log_w - np.logaddexp(k_log_gamma, log_beta) / k

    omega = 4.0 * s - 2.0 * gamma[..., None] / (k * c_safe)  # (..., P) pair weights of h
    h = incidence @ (omega[..., None] * dp)  # (N, P) @ (..., P, 2) -> (..., N, 2)
    # Total size of the terms summed into each h_i: below NOISE times it, h_i is rounding residue (for instance the
    # exact zero of a symmetric configuration) and its direction means nothing.
    term_size = np.abs(omega * np.sqrt(d2)) @ abs_incidence_t  # (..., P) @ (P, N) -> (..., N)
    h_eta_p = 4.0 * sigma * eta_p * s  # (..., P)

    if collision.any():
        # -h must push each colliding pair apart along its own line (fixed axis if the robots coincide).
        dist = np.sqrt(d2)[..., None]  # (..., P, 1)
        away = np.where(dist > 0.0, dp / np.where(dist > 0.0, dist, 1.0), np.array([-1.0, 0.0]))  # (..., P, 2)
        h_sep = incidence @ (-away * colliding[..., None])  # (..., N, 2)
        hit = collision[..., None, None]
        h = np.where(hit, h_sep, h)
        term_size = np.where(hit[..., 0], 1.0, term_size)
        h_eta_p = np.where(collision[..., None], 0.0, h_eta_p)
        log_phi = np.where(collision, 0.0, log_phi)
        log_beta = np.where(collision, -np.inf, log_beta)
        log_scale = np.where(collision, -np.inf, log_scale)

    h_eta = np.zeros(h_eta_p.shape[:-1] + (n, n))  # (..., N, N)
    h_eta[..., iu, ju] = h_eta_p
    h_eta[..., ju, iu] = h_eta_p

    norm = np.sqrt(h[..., 0] ** 2 + h[..., 1] ** 2)  # (..., N)
    ok = (norm > NOISE * term_size)[..., None]  # (..., N, 1); False for norm 0
    direction = np.where(ok, h / -np.where(ok, norm[..., None], 1.0), 0.0)  # (..., N, 2)

    return NavigationGradient(pair_d2=d2, gamma=gamma, log_beta=log_beta, log_phi=log_phi,
                              log_scale=log_scale, h_positions=h, h_eta=h_eta,
                              direction=direction, collision=collision)
