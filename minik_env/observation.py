"""Per-agent observation vectors and the providers that fill them.

Layout for agent i of N robots (``obs_size(N) = 4 + 6 (N - 1) + 1``):

====================  ==========================================================================
slice                 content
====================  ==========================================================================
``[0:4]``             own odometry pose in F^i(0): x, y, cos(theta), sin(theta)
``[4+6k : 10+6k]``    k-th other robot j (index order, skipping i): x_j, y_j in i's current body
                      frame, distance / rho, known flag (0/1; 0.5: provisional, below), age of the estimate
                      (s), a_ij
``[-1]``              rho
====================  ==========================================================================

Unknown slots hold zeros for position and distance, known = 0, and the age since the last estimate
(``MAX_AGE`` if there never was one). A provider turns world truth into :class:`Estimates`; only the
oracle provider reads true poses for the estimates themselves.

**Provisional estimates** (the env's ``provisional_lever``, 2 m by default since ``minik_v7``): a robot that i does
not know but reaches through pair fits that pass the trust gate at that shorter lever has its position and distance
filled in as a known one's, with the flag 0.5; its age stays that of a forming estimate, as without them. It is a
plan's first guess, not knowledge (its error can be tenths of a metre, docs/estimation.md): :func:`unpack` reads it
as unknown (``known`` False) and says so in ``provisional``, so that a controller that does not ask for provisional
estimates acts as without them; :func:`hide_provisional` gives the vectors as without them (for a network trained
before them).

**Goal layout** (``ObservationLayout(n, goal=True, max_robots=M)``, the env's ``goal_in_observation=True``): what a
robot is told before the start, in its own frame of reference, so that one network can read the whole task and
serve every N <= M. The base part above is laid out for M robots (the slots of the M - N absent robots hold zeros),
then follow

====================  ==========================================================================
``[b : b+M(M-1)/2]``  upper triangle (row-major, ``np.triu_indices(M, 1)``) of the goal A relabelled to the
                      robot's own order (itself first, then the others in index order, as the slots), padded
``[.. : ..+M]``       one-hot own index
``[-2]``              N / M (how many of the slots are robots)
``[-1]``              collision distance (m)
====================  ==========================================================================

with ``b = obs_size(M)``.
"""

from __future__ import annotations

import functools
from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np
from gymnasium import spaces

from minik_env.geometry import world_to_body
from minik_env.streams import StackedGenerators

OWN = 4
PER_OTHER = 6
MAX_AGE = 1000.0  # s, age of a slot that was never estimated; ages are capped here
BOUND = 1.0e4  # m, finite bound of positions and distances (a robot at 0.2 m/s cannot get near it)


def obs_size(n: int) -> int:
    """Length of one agent's observation vector in the default layout."""
    return OWN + PER_OTHER * (n - 1) + 1


@dataclass(frozen=True)
class ObservationLayout:
    """Which observation vector a robot of an ``n``-robot task gets (see the module docstring).

    goal: append the goal block (relabelled upper triangle of A, one-hot index, N / M, collision distance);
    max_robots: M, the number of robot slots (None: n). Padding (M > n) needs the goal block, which says how many
    slots are robots.
    """

    n: int
    goal: bool = False
    max_robots: int | None = None

    def __post_init__(self) -> None:
        if not (type(self.n) is int and self.n >= 2):
            raise ValueError(f"an observation layout needs n >= 2 robots, got {self.n!r}")
        if self.max_robots is not None:
            if not (type(self.max_robots) is int and self.max_robots >= self.n):
                raise ValueError(f"max_robots must be an integer >= the number of robots ({self.n}), "
                                 f"got {self.max_robots!r}")
            if self.max_robots > self.n and not self.goal:
                raise ValueError("max_robots > n pads the observation, which needs goal_in_observation=True "
                                 "(the goal block says how many slots are robots)")

    @property
    def slots(self) -> int:
        """M: robot slots (own one included)."""
        return self.n if self.max_robots is None else self.max_robots

    @property
    def size(self) -> int:
        """Length of one agent's observation vector."""
        m = self.slots
        return obs_size(m) + (goal_block_size(m) if self.goal else 0)

    def describe(self) -> dict:
        """The fields that identify the layout (what a trained policy records and checks)."""
        return {"n": self.n, "goal": self.goal, "max_robots": self.slots, "size": self.size}

    def space(self) -> spaces.Box:
        """The ``Box`` every agent's observation lies in."""
        m = self.slots
        low = np.full(self.size, -BOUND, dtype=np.float32)
        high = np.full(self.size, BOUND, dtype=np.float32)
        low[2:4], high[2:4] = -1.0, 1.0
        others = slice(OWN, OWN + PER_OTHER * (m - 1))
        low_o, high_o = low[others].reshape(m - 1, PER_OTHER), high[others].reshape(m - 1, PER_OTHER)
        low_o[:, 2] = 0.0  # distance / rho
        low_o[:, 3:6], high_o[:, 3:6] = 0.0, 1.0  # known, age (rescaled below), a_ij
        high_o[:, 4] = MAX_AGE
        low[others], high[others] = low_o.ravel(), high_o.ravel()
        low[obs_size(m) - 1] = 0.0  # rho
        if self.goal:
            low[obs_size(m):], high[obs_size(m):-1] = 0.0, 1.0  # adjacency bits, one-hot, N / M, collision distance
        return spaces.Box(low, high, dtype=np.float32)


def observation_space(n: int) -> spaces.Box:
    """The ``Box`` of the default layout for ``n`` robots."""
    return ObservationLayout(n).space()


@dataclass(frozen=True)
class Estimates:
    """What every robot currently believes about every other robot.

    rel: ``(N, N, 2)`` position of j in i's current body frame; known: ``(N, N)`` bool; age: ``(N, N)`` seconds;
    provisional: ``(N, N)`` bool, j placed by a provisional estimate (never where known), or None (off). Diagonal
    entries are ignored.
    """

    rel: np.ndarray
    known: np.ndarray
    age: np.ndarray
    provisional: np.ndarray | None = None


@dataclass(frozen=True)
class ObservationView:
    """One agent's observation, unpacked. Arrays are indexed by robot (own row: zeros, known True)."""

    odometry: np.ndarray  # (3,) x, y, theta in F^i(0)
    rel: np.ndarray  # (N, 2) positions in the ego body frame
    known: np.ndarray  # (N,) bool
    age: np.ndarray  # (N,)
    adjacency_row: np.ndarray  # (N,) a_ij
    rho: float
    provisional: np.ndarray  # (N,) bool: placed by a provisional estimate (flag 0.5), not known


def goal_block_size(max_robots: int) -> int:
    """Length of the goal block for M robot slots."""
    return max_robots * (max_robots - 1) // 2 + max_robots + 2


def build_observations(odometry: np.ndarray, estimates: Estimates, adjacency: np.ndarray, rho: float,
                       layout: ObservationLayout | None = None, collision_distance: float = 0.0) -> np.ndarray:
    """Stack every agent's observation: odometry ``(N, 3)`` -> ``(N, layout.size)`` float32 (default layout: None;
    ``collision_distance`` is read by the goal layout only). Leading axes (the K teams of a batched env) broadcast:
    odometry ``(K, N, 3)`` and estimates ``(K, N, N, ...)`` -> ``(K, N, layout.size)``, with one goal ``(N, N)`` for
    every team or one per team ``(K, N, N)``."""
    lead, n = odometry.shape[:-2], odometry.shape[-2]
    others = ~np.eye(n, dtype=bool)
    known = estimates.known & others
    flag = known.astype(float)
    if estimates.provisional is not None:
        flag += 0.5 * (estimates.provisional & ~known & others)
    rel = np.where((flag > 0)[..., None], estimates.rel, 0.0)
    dist = np.hypot(rel[..., 0], rel[..., 1]) / rho
    age = np.clip(estimates.age, 0.0, MAX_AGE)
    per_other = np.stack([rel[..., 0], rel[..., 1], dist, flag, age,
                          np.broadcast_to(adjacency.astype(float), known.shape)], axis=-1)  # (..., N, N, 6)
    per_other = per_other[..., others, :].reshape(lead + (n, n - 1, PER_OTHER))
    own = np.stack([odometry[..., 0], odometry[..., 1], np.cos(odometry[..., 2]), np.sin(odometry[..., 2])],
                   axis=-1)  # (..., N, 4)
    rho_col = np.full(lead + (n, 1), rho)
    parts = [own, per_other.reshape(lead + (n, -1))]
    if layout is not None and layout.goal:
        m = layout.slots
        parts.append(np.zeros(lead + (n, PER_OTHER * (m - n))))  # absent robots' slots
        goal = goal_block(adjacency, m, collision_distance)  # (N, G) for every team, or (K, N, G) one per team
        parts += [rho_col, np.broadcast_to(goal, lead + goal.shape[-2:])]
    else:
        parts.append(rho_col)
    obs = np.concatenate(parts, axis=-1)
    return np.clip(obs, -BOUND, BOUND).astype(np.float32)


def goal_block(adjacency: np.ndarray, max_robots: int, collision_distance: float) -> np.ndarray:
    """``(N, goal_block_size(M))``: per robot i, the upper triangle of A relabelled to i's own order (i first, then
    the others in index order), padded to M robots; the one-hot of i; N / M; the collision distance (m). Leading axes
    of A (one goal per team of a batched env) lead the result: ``(..., N, N)`` -> ``(..., N, goal_block_size(M))``."""
    adjacency = np.asarray(adjacency)
    lead, n = adjacency.shape[:-2], adjacency.shape[-1]
    order = np.array([[i] + [j for j in range(n) if j != i] for i in range(n)])  # (N, N) own order of robot i
    relabelled = np.zeros(lead + (n, max_robots, max_robots))
    relabelled[..., :n, :n] = adjacency[..., order[:, :, None], order[:, None, :]]  # (..., N, N, N)
    rows, cols = np.triu_indices(max_robots, 1)
    one_hot = np.broadcast_to(np.eye(n, max_robots), lead + (n, max_robots))
    return np.concatenate([relabelled[..., rows, cols], one_hot, np.full(lead + (n, 1), n / max_robots),
                           np.full(lead + (n, 1), collision_distance)], axis=-1)


def hide_provisional(obs: np.ndarray, layout: ObservationLayout) -> np.ndarray:
    """Observations ``(K, layout.size)`` as without provisional estimates: each slot flagged 0.5 gets zeros for its
    position, distance and flag (its age and a_ij are those of an unknown slot already). For a reader trained before
    them (the PPO policies of ``models/``); a copy, float32."""
    obs = np.array(obs, dtype=np.float32)
    per_other = obs[:, OWN:OWN + PER_OTHER * (layout.slots - 1)].reshape(len(obs), layout.slots - 1, PER_OTHER)
    flag = per_other[..., 3]  # (K, slots - 1) a view: the writes below land in obs
    provisional = (flag > 0.25) & (flag <= 0.75)  # as unpack reads it
    per_other[..., 0:4][provisional] = 0.0
    return obs


@functools.lru_cache(maxsize=64)
def _others(n: int) -> np.ndarray:
    """``(N, N - 1)``: row i lists the robots other than i in index order (the order of i's per-other slots)."""
    others = ~np.eye(n, dtype=bool)
    table = np.nonzero(others)[1].reshape(n, n - 1)
    table.setflags(write=False)
    return table


def unpack(obs: np.ndarray, layout: ObservationLayout | int, i: int) -> ObservationView:
    """Read agent i's observation vector back into arrays indexed by robot (``layout``: an int n is the default
    layout for n robots)."""
    layout = ObservationLayout(layout) if isinstance(layout, int) else layout
    n = layout.n
    obs = np.asarray(obs, dtype=np.float64)
    if obs.shape != (layout.size,):
        raise ValueError(f"observation of shape {obs.shape} does not match the layout {layout.describe()} "
                         f"({layout.size},)")
    if not (isinstance(i, (int, np.integer)) and 0 <= i < n):
        raise ValueError(f"robot index must be an integer in [0, {n}), got {i!r}")
    per_other = obs[OWN:OWN + PER_OTHER * (n - 1)].reshape(n - 1, PER_OTHER)
    idx = _others(n)[i]  # (N - 1,)
    rel = np.zeros((n, 2))
    known = np.ones(n, dtype=bool)
    provisional = np.zeros(n, dtype=bool)
    age = np.zeros(n)
    a_row = np.zeros(n)
    rel[idx] = per_other[:, 0:2]
    known[idx] = per_other[:, 3] > 0.75
    provisional[idx] = (per_other[:, 3] > 0.25) & ~known[idx]
    age[idx] = per_other[:, 4]
    a_row[idx] = per_other[:, 5]
    theta = float(np.arctan2(obs[3], obs[2]))
    return ObservationView(np.array([obs[0], obs[1], theta]), rel, known, age, a_row,
                           float(obs[obs_size(layout.slots) - 1]), provisional)


@dataclass(frozen=True)
class ObservationBatch:
    """The observations of the agents present, unpacked and stacked (M agents of N robots)."""

    names: list[str]  # (M,) agent names, in the order of the observation dict
    index: np.ndarray  # (M,) robot index of each agent
    rel: np.ndarray  # (M, N, 2) everyone in each agent's ego body frame
    known: np.ndarray  # (M, N) bool
    odometry: np.ndarray  # (M, 3) own pose in F^i(0)


def unpack_all(observations: dict[str, np.ndarray], index: dict[str, int],
               layout: ObservationLayout | int) -> ObservationBatch:
    """Unpack every agent's observation (``index`` maps agent names to robot indices) into stacked arrays, the
    same values as :func:`unpack` of each."""
    layout = ObservationLayout(layout) if isinstance(layout, int) else layout
    n = layout.n
    names = list(observations)
    idx = np.array([index[name] for name in names], dtype=int)  # (M,)
    if np.any((idx < 0) | (idx >= n)):
        raise ValueError(f"robot indices must lie in [0, {n}), got {idx.tolist()}")
    if not names:
        return ObservationBatch(names, idx, np.zeros((0, n, 2)), np.zeros((0, n), dtype=bool), np.zeros((0, 3)))
    for name in names:
        if np.shape(observations[name]) != (layout.size,):
            raise ValueError(f"observation of {name} of shape {np.shape(observations[name])} does not match the "
                             f"layout {layout.describe()} ({layout.size},)")
    obs = np.array([observations[name] for name in names], dtype=np.float64)  # (M, size)
    per_other = obs[:, OWN:OWN + PER_OTHER * (n - 1)].reshape(-1, n - 1, PER_OTHER)  # (M, N - 1, 6)
    rows, slots = np.arange(len(names))[:, None], _others(n)[idx]  # (M, 1), (M, N - 1)
    rel = np.zeros((len(names), n, 2))
    known = np.ones((len(names), n), dtype=bool)
    rel[rows, slots] = per_other[..., 0:2]
    known[rows, slots] = per_other[..., 3] > 0.75  # 0.5: provisional, not known
    odometry = np.stack([obs[:, 0], obs[:, 1], np.arctan2(obs[:, 3], obs[:, 2])], axis=-1)  # (M, 3)
    return ObservationBatch(names, idx, rel, known, odometry)


class ObservationProvider(ABC):
    """Turns the world into per-robot :class:`Estimates` (world -> sensors -> estimator)."""

    name: str

    @abstractmethod
    def reset(self, poses: np.ndarray, rng: np.random.Generator) -> None:
        """Start an episode. poses: true world poses ``(N, 3)`` at t = 0."""

    @abstractmethod
    def update(self, poses: np.ndarray, odometry: np.ndarray, t: float) -> None:
        """Sense and estimate after a step. poses: true ``(N, 3)``; odometry: ``(N, 3)`` each in F^i(0)."""

    @abstractmethod
    def estimates(self) -> Estimates:
        """The current estimates."""

    def initial_frame_positions(self) -> np.ndarray | None:
        """``(N, N, 2)`` estimated position of j in F^i(0) (NaN where unknown), or None if not applicable."""
        return None


class OracleProvider(ObservationProvider):
    """Complete information from the true poses (the reference's overhead-camera "complete" mode).

    ``noise`` (m): every step, each robot's position is measured once with gaussian noise of this std (shared by all
    robots, as one overhead camera would), as the reference's complete mode with NOISE_RATIO did. Headings are exact.

    ``teams=K`` (the copies of :class:`minik_env.batch.BatchedEnv`): K teams of ``n / K`` robots, each seen only by its
    own; ``reset`` takes one generator per team, ``update_team`` measures one team alone, and ``estimates()`` has a
    leading team axis ``(K, N, N, ...)``; team k's numbers are those of a provider of its robots alone.
    """

    name = "oracle"

    def __init__(self, noise: float = 0.0, teams: int | None = None) -> None:
        if not noise >= 0:
            raise ValueError(f"oracle noise must be >= 0, got {noise!r}")
        if teams is not None and not (type(teams) is int and teams >= 1):
            raise ValueError(f"teams must be None or an integer >= 1, got {teams!r}")
        self.noise, self.teams = float(noise), teams

    def reset(self, poses: np.ndarray, rng: np.random.Generator | list[np.random.Generator]) -> None:
        """rng: the env's generator (its noise comes from the env's own stream), or with teams one per team."""
        if self.teams is not None:
            if not (isinstance(rng, (list, tuple)) and len(rng) == self.teams):
                raise ValueError(f"{self.teams} teams need a list of {self.teams} generators, got {rng!r}")
            self._team_rngs, rng = list(rng), StackedGenerators(list(rng), axis=0)
        self._rng = rng
        self._poses = np.array(poses, dtype=float)  # the env calls update() at t = 0, which measures

    def restart_team(self, team: int, rng: np.random.Generator) -> None:
        """Team ``team``'s next episode measures with ``rng``."""
        self._team_rngs[team] = rng
        self._rng = StackedGenerators(self._team_rngs, axis=0)

    def update_team(self, team: int, poses: np.ndarray, odometry: np.ndarray, t) -> None:
        """Measure team ``team`` alone (its start after an autoreset), poses ``(N, 3)``, from its own generator."""
        size = self._poses.shape[0] // self.teams
        measured = np.array(poses, dtype=float)
        if self.noise > 0:
            measured[:, :2] += self.noise * self._team_rngs[team].standard_normal((len(measured), 2))
        self._poses[team * size:(team + 1) * size] = measured

    def update(self, poses: np.ndarray, odometry: np.ndarray, t: float) -> None:
        measured = np.array(poses, dtype=float)
        if self.noise > 0:
            measured[:, :2] += self.noise * self._rng.standard_normal((len(measured), 2))
        self._poses = measured

    def estimates(self) -> Estimates:
        poses = self._poses if self.teams is None else self._poses.reshape(self.teams, -1, 3)  # (..., N, 3)
        rel = world_to_body(poses[..., :, None, :], poses[..., None, :, :2])  # (..., N, N, 2)
        return Estimates(rel, np.ones(rel.shape[:-1], dtype=bool), np.zeros(rel.shape[:-1]))
