"""What a robot is told before the start: the task, its own index, its limits and its observation layout.

:class:`TeamSpec` is the one thing a controller reads at ``reset(spec)`` (``env.team_spec()`` builds it); a learned
policy gets the same facts in its observation with ``goal_in_observation=True``, so the law, the planner and a
network start on equal terms. Nothing here changes during an episode.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from minik_env.observation import ObservationLayout


@dataclass(frozen=True)
class RobotSpec:
    """One robot's view of the :class:`TeamSpec`: the team's facts plus its own index and agent name."""

    team: TeamSpec
    index: int

    @property
    def agent(self) -> str:
        return self.team.agents[self.index]


@dataclass(frozen=True)
class TeamSpec:
    """The goal A ``(N, N)`` (as nested tuples: frozen), rho (m), collision distance (m), the agent names (robot
    index = position), v_max (m/s), omega_max (rad/s), the control step dt (s) and the observation layout."""

    A: tuple[tuple[int, ...], ...]
    rho: float
    collision_distance: float
    agents: tuple[str, ...]
    v_max: float
    omega_max: float
    dt: float
    layout: ObservationLayout

    def __post_init__(self) -> None:
        n = len(self.agents)
        if np.shape(self.A) != (n, n):
            raise ValueError(f"TeamSpec: A has shape {np.shape(self.A)}, expected ({n}, {n}) for agents {self.agents}")
        if self.layout.n != n:
            raise ValueError(f"TeamSpec: the observation layout is for {self.layout.n} robots, the team has {n}")

    @property
    def n(self) -> int:
        return len(self.agents)

    @property
    def adjacency(self) -> np.ndarray:
        """A as an ``(N, N)`` int array (a fresh copy)."""
        return np.array(self.A, dtype=int)

    @property
    def index(self) -> dict[str, int]:
        """Agent name -> robot index."""
        return {name: i for i, name in enumerate(self.agents)}

    def robot(self, i: int) -> RobotSpec:
        if not 0 <= i < self.n:
            raise ValueError(f"robot index {i} out of range for {self.n} robots")
        return RobotSpec(self, i)

    @classmethod
    def from_task(cls, task, config=None, layout: ObservationLayout | None = None) -> TeamSpec:
        """The spec of a :class:`minik_env.task.Task` under an :class:`minik_env.config.EnvConfig` (None: the
        defaults), with agents ``robot_0..robot_{N-1}`` and the default observation layout unless given."""
        from minik_env.config import EnvConfig

        config = config or EnvConfig()
        n = task.n
        layout = layout or ObservationLayout(n, config.goal_in_observation, config.max_robots)
        return cls(A=tuple(tuple(int(v) for v in row) for row in task.A), rho=float(task.rho),
                   collision_distance=float(task.collision_distance), agents=tuple(f"robot_{i}" for i in range(n)),
                   v_max=float(config.v_max), omega_max=float(config.omega_max), dt=float(config.dt), layout=layout)

    def to_dict(self) -> dict:
        """JSON-ready form (episode records name the spec that ran)."""
        return {"A": [list(r) for r in self.A], "rho": self.rho, "collision_distance": self.collision_distance,
                "agents": list(self.agents), "v_max": self.v_max, "omega_max": self.omega_max, "dt": self.dt,
                "layout": self.layout.describe()}
