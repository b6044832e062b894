"""Named goal topologies, the reference scenarios, and random feasible goals.

The reference scenarios (4 goals x 10 start layouts for 5 robots) are data from the public implementation of the
seed project, berkaygumus/minik-simulation (commit 516103d), shipped as ``minik_env/data/reference_scenarios.json``.

Deciding whether an arbitrary graph is realizable as a rho-disk (unit-disk) graph is NP-hard, so
:func:`random_feasible` samples a configuration first and returns the graph it realizes: feasible by construction.
"""

from __future__ import annotations

import json
from functools import lru_cache
from importlib import resources

import numpy as np

from minik_env.geometry import pairwise_distances
from minik_env.task import Task

REFERENCE_GOALS = ("cycle5", "path5", "edge_plus_path3", "tree5")


@lru_cache(maxsize=1)
def reference_data() -> dict:
    """The reference scenario file as a dict (goals, layouts, parameters, camera, logged results)."""
    text = resources.files("minik_env").joinpath("data/reference_scenarios.json").read_text()
    return json.loads(text)


def _check_n(n: int, minimum: int = 2) -> int:
    if not isinstance(n, (int, np.integer)) or n < minimum:
        raise ValueError(f"number of robots must be an integer >= {minimum}, got {n!r}")
    return int(n)


def complete(n: int) -> np.ndarray:
    """Every pair adjacent."""
    n = _check_n(n)
    return np.ones((n, n), dtype=np.int64) - np.eye(n, dtype=np.int64)


def path(n: int) -> np.ndarray:
    """0 - 1 - ... - (n-1)."""
    n = _check_n(n)
    A = np.zeros((n, n), dtype=np.int64)
    idx = np.arange(n - 1)
    A[idx, idx + 1] = A[idx + 1, idx] = 1
    return A


def cycle(n: int) -> np.ndarray:
    """0 - 1 - ... - (n-1) - 0 (n >= 3)."""
    A = path(_check_n(n, 3))
    A[0, n - 1] = A[n - 1, 0] = 1
    return A


def star(n: int, centre: int = 0) -> np.ndarray:
    """Every robot adjacent to ``centre`` only.

    Realizable in the plane for n <= 6 only: the leaves must be pairwise >= rho apart and all within rho of the
    centre, and at most 5 such points fit (see :func:`minik_env.task.infeasibility`; a :class:`Task` of a larger star
    warns, and the planner gives up on it at once)."""
    n = _check_n(n)
    if not 0 <= centre < n:
        raise ValueError(f"centre must be in [0, {n}), got {centre}")
    A = np.zeros((n, n), dtype=np.int64)
    A[centre, :] = A[:, centre] = 1
    A[centre, centre] = 0
    return A


def reference_goal(name: str) -> np.ndarray:
    """One of the reference goals: cycle5, path5, edge_plus_path3, tree5."""
    goals = reference_data()["goals"]
    if name not in goals:
        raise ValueError(f"unknown reference goal {name!r}; choose from {sorted(goals)}")
    return np.array(goals[name], dtype=np.int64)


def reference_layout(k: int | str) -> np.ndarray:
    """Reference start layout ``pos1`` .. ``pos10`` as ``(5, 3)`` poses (headings 0). ``k`` counts from 1."""
    layouts = reference_data()["layouts"]
    key = k if isinstance(k, str) else f"pos{k}"
    if key not in layouts:
        raise ValueError(f"unknown reference layout {k!r}; choose from pos1..pos{len(layouts)} (or 1..{len(layouts)})")
    xy = np.array(layouts[key], dtype=float)
    return np.concatenate([xy, np.zeros((len(xy), 1))], axis=1)


def reference_task(name: str) -> Task:
    """A reference goal with the reference rho (3 m) and collision distance (0.5 m)."""
    params = reference_data()["parameters"]
    return Task(reference_goal(name), params["rho"], params["collision_distance_rho_ij"])


def random_feasible(n: int, rho: float, rng: np.random.Generator | int | None = None, *,
                    extent: float | None = None, min_separation: float = 0.5,
                    connected: bool = False, max_tries: int = 1000) -> tuple[np.ndarray, np.ndarray]:
    """Sample positions and return ``(A, positions)`` where A is their rho-disk graph.

    Positions are uniform in a square of side ``extent`` (default ``rho * sqrt(n)``, so that graphs are neither
    empty nor complete) with every pair at least ``min_separation`` apart, and no pair within 1e-6 of rho (so the
    goal is realized with a margin by the sampled configuration). ``connected=True`` resamples until A is connected.
    When ``max_tries`` whole configurations fail (large N: a uniform configuration of 50 robots almost never keeps
    every pair apart), the robots are placed one at a time instead (:func:`_place_sequentially`: each uniform in the
    square, or, with ``connected``, within rho of a random earlier robot), so goals of 100 robots take well under a
    second; the draws of every N that the whole-configuration sampling serves are unchanged.
    """
    n = _check_n(n)
    rng = np.random.default_rng(rng)
    if not rho > min_separation:
        raise ValueError(f"rho ({rho}) must exceed min_separation ({min_separation})")
    extent = rho * np.sqrt(n) if extent is None else float(extent)
    upper = np.triu_indices(n, 1)
    for _ in range(max_tries):
        positions = rng.uniform(0.0, extent, size=(n, 2))
        d = pairwise_distances(positions)[upper]
        if np.any(d < min_separation) or np.any(np.abs(d - rho) < 1e-6):
            continue
        A = (pairwise_distances(positions) < rho).astype(np.int64)
        np.fill_diagonal(A, 0)
        if connected and not _is_connected(A):
            continue
        return A, positions
    positions = _place_sequentially(n, rho, rng, extent, min_separation, connected, max_tries)
    A = (pairwise_distances(positions) < rho).astype(np.int64)
    np.fill_diagonal(A, 0)
    return A, positions


def _place_sequentially(n: int, rho: float, rng: np.random.Generator, extent: float, min_separation: float,
                        connected: bool, max_tries: int) -> np.ndarray:
    """Positions ``(n, 2)`` placed one by one, each tried up to ``max_tries`` times: uniform in the square, or, with
    ``connected``, at a distance uniform in ``[min_separation, rho)`` and a uniform angle from a random earlier robot
    (so it is adjacent to it and the graph stays connected); kept when it is ``min_separation`` from every earlier
    one and no pair is within 1e-6 of rho."""
    positions = np.empty((n, 2))
    for k in range(n):
        for _ in range(max_tries):
            if connected and k > 0:
                radius, angle = rng.uniform(min_separation, rho), rng.uniform(0.0, 2.0 * np.pi)
                candidate = positions[rng.integers(k)] + radius * np.array([np.cos(angle), np.sin(angle)])
                if np.any(candidate < 0.0) or np.any(candidate > extent):
                    continue
            else:
                candidate = rng.uniform(0.0, extent, size=2)
            d = np.linalg.norm(positions[:k] - candidate, axis=1)  # (k,)
            if np.all(d >= min_separation) and np.all(np.abs(d - rho) >= 1e-6):
                positions[k] = candidate
                break
        else:
            raise RuntimeError(f"no feasible configuration of {n} robots found: robot {k} found no place in "
                               f"{max_tries} tries (extent {extent})")
    return positions


def _is_connected(A: np.ndarray) -> bool:
    reached = np.zeros(len(A), dtype=bool)
    reached[0] = True
    for _ in range(len(A)):
        reached = reached | (A[reached].sum(axis=0) > 0)
    return bool(reached.all())


#: Named goal builders accepted by :func:`goal_by_name` (reference goals are fixed at 5 robots).
GOAL_BUILDERS = {"complete": complete, "cycle": cycle, "path": path, "star": star}


#: Largest robot count :func:`goal_by_name` builds (``"cycle100000"`` would allocate gigabytes).
MAX_NAMED_ROBOTS = 1000


def goal_by_name(name: str, n: int | None = None) -> np.ndarray:
    """A builder name with the robot count (``"cycle6"``, ``"path5"``: 0-1-2-3-4; at most ``MAX_NAMED_ROBOTS``
    robots), else a reference goal (``"tree5"``, ``"edge_plus_path3"``). The reference's own path5 (1-0-4-3-2) is
    ``reference_goal("path5")``."""
    if not isinstance(name, str):
        raise ValueError(f"a goal name must be a string such as 'cycle6', got {name!r}")
    for prefix, builder in GOAL_BUILDERS.items():
        if name.startswith(prefix):
            suffix = name[len(prefix):]
            if suffix.isdigit() and suffix.isascii():
                if int(suffix) > MAX_NAMED_ROBOTS:
                    raise ValueError(f"goal {name!r}: at most {MAX_NAMED_ROBOTS} robots, got {int(suffix)}")
                return builder(int(suffix))
            if suffix == "" and n is not None:
                return builder(n)
    if name in REFERENCE_GOALS:
        return reference_goal(name)
    raise ValueError(f"unknown goal {name!r}; use one of {list(REFERENCE_GOALS)} or "
                     f"{'/'.join(GOAL_BUILDERS)} followed by a robot count, e.g. 'cycle6'")
