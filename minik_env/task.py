"""The goal topology: an adjacency matrix A and an adjacency threshold rho (seed eq. 1).

The topology is *realized* at positions b when, for every pair i < j with d_ij = |b_i - b_j|,
``d_ij < rho`` where ``a_ij = 1`` and ``d_ij >= rho`` where ``a_ij = 0``.
"""

from __future__ import annotations

import math

import numpy as np


class Task:
    """A validated goal: ``Task(A, rho, collision_distance=0.5)``.

    Args:
        A: symmetric 0/1 adjacency matrix (list of lists or array) with a zero diagonal, at least 2 x 2.
        rho: adjacency threshold in metres, > collision_distance.
        collision_distance: rho_ij of the law's barrier (sum of two robot radii in the reference: 0.5 m).

    Raises:
        ValueError: naming the problem (shape, symmetry, entries, diagonal, non-finite values, rho).
    """

    def __init__(self, A, rho: float, collision_distance: float = 0.5) -> None:
        self.A = _validate_adjacency(A)
        self.rho = _validate_positive("rho", rho)
        self.collision_distance = _validate_positive("collision_distance", collision_distance)
        if self.rho <= self.collision_distance:
            raise ValueError(
                f"rho ({self.rho}) must be larger than collision_distance ({self.collision_distance}): "
                "robots could not be adjacent without colliding")
        self.A.setflags(write=False)
        self._upper = np.triu_indices(self.n, k=1)

    @property
    def n(self) -> int:
        """Number of robots."""
        return self.A.shape[0]

    def pair_margins(self, positions) -> np.ndarray:
        """Signed margin of every pair i < j, positive when satisfied: ``rho - d`` if adjacent, ``d - rho`` if not.

        positions ``(N, 2)`` -> ``(N (N - 1) / 2,)`` in ``np.triu_indices(N, 1)`` order. A non-adjacent pair at
        exactly rho has margin 0 and counts as satisfied (see :meth:`is_realized`).
        """
        positions = self._check_positions(positions)
        i, j = self._upper
        d = np.hypot(*(positions[i] - positions[j]).T)
        return np.where(self.A[i, j] == 1, self.rho - d, d - self.rho)

    def satisfied(self, positions) -> np.ndarray:
        """Per pair i < j whether its constraint holds, ``(N (N - 1) / 2,)`` bool."""
        return self.satisfied_margins(self.pair_margins(positions))

    def satisfied_margins(self, margins: np.ndarray) -> np.ndarray:
        """Per pair whether its constraint holds, from :meth:`pair_margins`: adjacent pairs need a margin > 0
        (``rho - d > 0`` is exactly ``d < rho`` in floating point), non-adjacent ones >= 0 (``d >= rho``)."""
        i, j = self._upper
        return np.where(self.A[i, j] == 1, margins > 0, margins >= 0)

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


def _validate_positive(name: str, value) -> float:
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, got {value!r}") from None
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
