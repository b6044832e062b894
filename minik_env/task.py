"""The goal topology: an adjacency matrix A and an adjacency threshold rho (seed eq. 1).

The topology is *realized* at positions b when, for every pair i < j with d_ij = |b_i - b_j|,
``d_ij < rho`` where ``a_ij = 1`` and ``d_ij >= rho`` where ``a_ij = 0``.

Not every A is realizable in the plane; :func:`infeasibility` is a cheap necessary-condition check (a robot with more
than 5 pairwise non-adjacent neighbours, e.g. the centre of a star with 6 or more leaves), and :class:`Task` warns
when it fails.
"""

from __future__ import annotations

import functools
import math
import warnings

import numpy as np

#: At most this many points pairwise >= rho apart fit within distance < rho of one point in the plane.
MAX_INDEPENDENT_NEIGHBOURS = 5
_SEARCH_BUDGET = 20_000  # search nodes per robot: the check stays cheap on large dense goals (it may then miss one)


def satisfied_pairs(d, A, rho: float, margin: float = 0.0, *, squared: bool = False) -> np.ndarray:
    """The goal test, per pair: ``d < rho - margin`` where ``a_ij = 1``, ``d >= rho + margin`` where ``a_ij = 0``.

    d: pair distances ``(..., P)``, pairs i < j in ``np.triu_indices(N, 1)`` order, any leading batch shape; with
    ``squared`` they are squared distances, compared with ``rho * rho`` (margin 0 only). A: one goal ``(N, N)`` or one
    per leading row ``(..., N, N)`` (:func:`pair_adjacency`). Returns ``(..., P)`` bool;
    ``.all(axis=-1)`` is whether the configuration realizes A. A NaN distance satisfies no constraint. Every goal
    test (:meth:`Task.satisfied`, ``controllers.navigation``, ``controllers.planner``) is this function.
    """
    near, far = rho - margin, rho + margin
    if squared:
        if margin != 0.0:
            raise ValueError(f"squared distances take margin 0 only, got {margin!r}")
        near = far = rho * rho
    return np.where(pair_adjacency(A) == 1, np.asarray(d) < near, np.asarray(d) >= far)


def pair_adjacency(A) -> np.ndarray:
    """``a_ij`` of the pairs i < j: A ``(..., N, N)`` -> ``(..., P)`` in ``np.triu_indices(N, 1)`` order (a leading
    axis holds one goal per row, e.g. the K copies of a batched env)."""
    A = np.asarray(A)
    i, j = upper_pairs(A.shape[-1])
    return A[..., i, j]


def goal_margins(d: np.ndarray, A, rho: float) -> np.ndarray:
    """Signed margin of every pair, positive when satisfied: ``rho - d`` if adjacent, ``d - rho`` if not.

    d: pair distances ``(..., P)``; A: one goal ``(N, N)`` (broadcast over the leading axes) or one per leading row
    ``(..., N, N)``. Returns ``(..., P)``. :meth:`Task.margins_from_distances` is this function with its own A."""
    return np.where(pair_adjacency(A) == 1, rho - d, d - rho)


def satisfied_from_margins(margins: np.ndarray, A) -> np.ndarray:
    """Per pair whether its constraint holds, from :func:`goal_margins` ``(..., P)`` and the same A (``(N, N)`` or
    ``(..., N, N)``): adjacent pairs need a margin > 0 (``rho - d > 0`` is exactly ``d < rho`` in floating point),
    non-adjacent ones >= 0 (``d >= rho``); :func:`satisfied_pairs`' test, exactly. ``(..., P)`` bool."""
    return np.where(pair_adjacency(A) == 1, margins > 0, margins >= 0)


@functools.lru_cache(maxsize=64)
def upper_pairs(n: int) -> tuple[np.ndarray, np.ndarray]:
    """``np.triu_indices(n, 1)``, cached and read-only: the pairs i < j in the order every pair array uses."""
    i, j = np.triu_indices(n, k=1)
    i.setflags(write=False)
    j.setflags(write=False)
    return i, j


class Task:
    """A validated goal: ``Task(A, rho, collision_distance=0.5)``.

    Args:
        A: symmetric 0/1 adjacency matrix (list of lists or array) with a zero diagonal, at least 2 x 2.
        rho: adjacency threshold in metres, > collision_distance.
        collision_distance: rho_ij of the law's barrier (sum of two robot radii in the reference: 0.5 m).

    Raises:
        ValueError: naming the problem (shape, symmetry, entries, diagonal, complex or non-numeric entries,
            non-finite values, rho or collision_distance that is not a real number: bools and strings are refused).

    Warns (UserWarning) when :meth:`infeasibility` proves the goal unrealizable; the task can still be run.
    """

    def __init__(self, A, rho: float, collision_distance: float = 0.5) -> None:
        self.A = _validate_adjacency(A)
        self.rho, self.collision_distance = check_thresholds(rho, collision_distance)
        self.A.setflags(write=False)
        self._upper = np.triu_indices(self.n, k=1)
        self._infeasibility = infeasibility(self.A)
        if self._infeasibility is not None:
            warnings.warn(f"goal cannot be realized: {self._infeasibility}", stacklevel=2)

    def infeasibility(self) -> str | None:
        """Why the goal cannot be realized in the plane (see :func:`infeasibility`), or None when the check passes
        (which does not prove it realizable: deciding that is NP-hard)."""
        return self._infeasibility

    @property
    def n(self) -> int:
        """Number of robots."""
        return self.A.shape[0]

    def pair_margins(self, positions) -> np.ndarray:
        """Signed margin of every pair i < j, positive when satisfied: ``rho - d`` if adjacent, ``d - rho`` if not.

        positions ``(N, 2)`` -> ``(N (N - 1) / 2,)`` in ``np.triu_indices(N, 1)`` order. A non-adjacent pair at
        exactly rho has margin 0 and counts as satisfied (see :meth:`is_realized`).
        """
        return self.margins_from_distances(self.pair_distances(positions))

    def pair_distances(self, positions) -> np.ndarray:
        """Centre distance of every pair i < j, ``(N, 2)`` -> ``(N (N - 1) / 2,)`` in ``np.triu_indices`` order."""
        positions = self._check_positions(positions)
        i, j = self._upper
        return np.hypot(*(positions[i] - positions[j]).T)

    def margins_from_distances(self, d: np.ndarray) -> np.ndarray:
        """:meth:`pair_margins` from the pair distances ``(P,)`` of :meth:`pair_distances` (or ``(..., P)``):
        :func:`goal_margins` with this task's A and rho."""
        return goal_margins(d, self.A, self.rho)

    def satisfied(self, positions) -> np.ndarray:
        """Per pair i < j whether its constraint holds, ``(N (N - 1) / 2,)`` bool (:func:`satisfied_pairs`)."""
        positions = self._check_positions(positions)
        i, j = self._upper
        return satisfied_pairs(np.hypot(*(positions[i] - positions[j]).T), self.A, self.rho)

    def satisfied_margins(self, margins: np.ndarray) -> np.ndarray:
        """Per pair whether its constraint holds, from :meth:`pair_margins`: adjacent pairs need a margin > 0
        (``rho - d > 0`` is exactly ``d < rho`` in floating point), non-adjacent ones >= 0 (``d >= rho``)."""
        # on signed margins, not distances (the env keeps them for its reward): satisfied_pairs' test, exactly
        return satisfied_from_margins(margins, self.A)

    def is_realized(self, positions) -> bool:
        """True when every pair satisfies its constraint."""
        return bool(np.all(self.satisfied(positions)))

    def _check_positions(self, positions) -> np.ndarray:
        positions = np.asarray(positions, dtype=float)
        if positions.ndim != 2 or positions.shape[0] != self.n or positions.shape[1] < 2:
            raise ValueError(f"positions must have shape ({self.n}, 2), got {positions.shape}")
        return positions[:, :2]

    def __repr__(self) -> str:
        return f"Task(A={self.A.tolist()}, rho={self.rho}, collision_distance={self.collision_distance})"

    def __eq__(self, other) -> bool:
        return (isinstance(other, Task) and np.array_equal(self.A, other.A) and self.rho == other.rho
                and self.collision_distance == other.collision_distance)

    def __hash__(self) -> int:
        return hash((self.A.tobytes(), self.n, self.rho, self.collision_distance))


def check_thresholds(rho, collision_distance) -> tuple[float, float]:
    """``(rho, collision_distance)`` as floats, checked as :class:`Task` checks them: finite real numbers > 0 (not
    bools, not strings), rho > collision_distance. ValueError messages start with the name at fault."""
    rho = _validate_positive("rho", rho)
    collision_distance = _validate_positive("collision_distance", collision_distance)
    if rho <= collision_distance:
        raise ValueError(f"rho ({rho}) must be larger than collision_distance ({collision_distance}): "
                         "robots could not be adjacent without colliding")
    return rho, collision_distance


def infeasibility(A: np.ndarray) -> str | None:
    """A reason why the 0/1 adjacency matrix ``A`` (N, N) cannot be realized in the plane, or None.

    Necessary condition: no robot has more than 5 pairwise non-adjacent neighbours. Two neighbours j, k of robot i
    lie at distances < rho from it; if the angle between them seen from i is <= 60 degrees, then
    ``d_jk^2 <= d_ij^2 + d_ik^2 - d_ij d_ik <= max(d_ij, d_ik)^2 < rho^2``, so they would be adjacent. Pairwise
    non-adjacent neighbours are therefore more than 60 degrees apart around i, and 6 of them do not fit in 360.
    So a star with 6 or more leaves (``tasks.star(n)`` for n >= 7) is not realizable. The search for 6 such
    neighbours is exact up to a node budget per robot (then it may miss one): cheap for any N.
    """
    A = np.asarray(A) != 0
    size = MAX_INDEPENDENT_NEIGHBOURS + 1
    degree = A.sum(axis=1)  # (N,)
    common = A.astype(float) @ A.astype(float)  # (N, N) common neighbours, exact in float for any N here
    for i in np.flatnonzero(degree >= size):
        # a neighbour j can be one of the 6 only if it is non-adjacent to >= 5 other neighbours of i
        apart = degree[i] - 1 - common[i]  # (N,) neighbours of i that are not adjacent to j (for j in N(i))
        neighbours = np.flatnonzero(A[i] & (apart >= size - 1))
        if neighbours.size < size:
            continue
        found = _independent_set(A[np.ix_(neighbours, neighbours)], size)
        if found is not None:
            leaves = [int(neighbours[k]) for k in found]
            return (f"robot {i} has {len(leaves)} pairwise non-adjacent neighbours {leaves}: at most "
                    f"{MAX_INDEPENDENT_NEIGHBOURS} points pairwise >= rho apart fit within distance < rho of a point "
                    f"in the plane")
    return None


def _independent_set(adjacent: np.ndarray, size: int) -> list[int] | None:
    """``size`` pairwise non-adjacent vertices of the graph ``adjacent`` (M, M) bool, or None.

    Vertices with fewer than ``size - 1`` non-neighbours are peeled off first (repeatedly: a dense neighbourhood
    empties at once), then a depth-first search of at most ``_SEARCH_BUDGET`` nodes looks through the rest.
    """
    apart = ~adjacent & ~np.eye(len(adjacent), dtype=bool)  # (M, M) pairwise non-adjacent
    keep = np.ones(len(adjacent), dtype=bool)
    while True:
        weak = keep & ((apart & keep).sum(axis=1) < size - 1)
        if not weak.any():
            break
        keep &= ~weak
    budget = [_SEARCH_BUDGET]

    def extend(chosen: list[int], candidates: np.ndarray) -> list[int] | None:
        if len(chosen) == size:
            return chosen
        for position, v in enumerate(candidates):
            if len(chosen) + len(candidates) - position < size or budget[0] <= 0:
                return None
            budget[0] -= 1
            rest = candidates[position + 1:]
            found = extend(chosen + [int(v)], rest[apart[v, rest]])
            if found is not None:
                return found
        return None

    return extend([], np.flatnonzero(keep))


def _validate_positive(name: str, value) -> float:
    # bools and strings are refused: True would be rho = 1 m and "3" would hide a malformed file
    if not isinstance(value, (int, float, np.integer, np.floating)) or isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{name} must be a number, got {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"{name} must be finite, got {value}")
    if value <= 0:
        raise ValueError(f"{name} must be > 0, got {value}")
    return value


def _validate_adjacency(A) -> np.ndarray:
    try:
        raw = np.asarray(A)
    except ValueError as exc:  # ragged lists
        raise ValueError(f"adjacency matrix is not a rectangular array: {exc}") from None
    if raw.ndim != 2 or raw.shape[0] != raw.shape[1]:
        raise ValueError(f"adjacency matrix must be square, got shape {raw.shape}")
    if raw.shape[0] < 2:
        raise ValueError(f"a task needs at least 2 robots, got {raw.shape[0]}")
    if np.iscomplexobj(raw):  # numpy would drop the imaginary parts, with only a warning
        raise ValueError(f"adjacency matrix entries must be 0 or 1, got complex dtype {raw.dtype}")
    if raw.dtype == bool:
        raw = raw.astype(np.int64)
    if not (np.issubdtype(raw.dtype, np.integer) or np.issubdtype(raw.dtype, np.floating)):
        try:
            raw = raw.astype(float)
        except (TypeError, ValueError):
            raise ValueError(
                f"adjacency matrix entries must be 0 or 1, got dtype {raw.dtype} that cannot be read as 0/1"
            ) from None
    if np.issubdtype(raw.dtype, np.floating) and not np.all(np.isfinite(raw)):
        raise ValueError("adjacency matrix contains NaN or infinite entries")
    if not np.all((raw == 0) | (raw == 1)):
        bad = sorted({float(v) for v in raw[(raw != 0) & (raw != 1)].ravel()})[:5]
        raise ValueError(f"adjacency matrix entries must be 0 or 1, found {bad}")
    A = raw.astype(np.int64)
    if np.any(np.diag(A) != 0):
        raise ValueError(f"adjacency matrix must have a zero diagonal, got diagonal {np.diag(A).tolist()}")
    if not np.array_equal(A, A.T):
        i, j = np.argwhere(A != A.T)[0]
        raise ValueError(f"adjacency matrix must be symmetric: a[{i}][{j}] = {A[i, j]} but a[{j}][{i}] = {A[j, i]}")
    return A
