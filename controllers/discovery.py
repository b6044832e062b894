"""Discovery movement before the task (seed section 3.3.5), as a modifier around any controller.

Card
----
``Discovery(controller, omega=pi/6, min_time=0, max_time=None)``, registered as ``"discovery"``
(spec: ``discovery:controller=law,omega=0.5``; an inner spec may carry one parameter, ``controller=law:k=3``).

Phases, per robot and from its own observation only:

- ``"discovery"``: zero linear velocity, constant angular velocity ``omega`` (rad/s; the action is
  ``omega / omega_max``, clipped to [-1, 1]). Turning in place lets every robot see its neighbours and be seen by
  them, so Method 2 (or the least-squares fit) finds the transforms and chains complete the rest.
- ``"task"``: the wrapped controller's action. A robot enters it at the first call at which its observation marks
  every other robot as known (``minik_env.observation.unpack(obs, n, i).known``) and at least ``min_time`` seconds
  of the episode have passed, or once ``max_time`` seconds have passed (None: never by time, as in the seed). The
  switch is latched for the episode: a robot does not go back to turning (the estimators never un-know a robot).
  ``min_time`` (0 in the seed) matters for the least-squares estimator with headings, which knows a pair after a
  single sighting: e.g. ``min_time = 2 pi / omega`` (one full turn) refines those first estimates before moving.

The wrapped controller is called at every step with all observations, so its own state (slacks, hold counters) runs
on as usual; its actions are replaced for robots still in discovery. ``reset(env)`` resets both and reads
``env.possible_agents`` and ``env.config`` (``omega_max``, ``dt``).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from controllers.base import Controller, make_controller, register
from minik_env.observation import unpack

PHASES = ("discovery", "task")


@register("discovery")
class Discovery:
    """Turn in place until every other robot is known, then hand over to ``controller`` (per robot)."""

    def __init__(self, controller: Controller | str = "law", omega: float = math.pi / 6, min_time: float = 0.0,
                 max_time: float | None = None) -> None:
        """controller: the task controller, or a spec for :func:`controllers.base.make_controller`;
        omega: turning rate in rad/s (sign = direction); min_time: turn at least this many seconds;
        max_time: hand over after this many seconds regardless."""
        if not min_time >= 0:
            raise ValueError(f"min_time must be >= 0, got {min_time!r}")
        if max_time is not None and not max_time >= min_time:
            raise ValueError(f"max_time must be None or >= min_time, got {max_time!r}")
        self.controller = make_controller(controller) if isinstance(controller, str) else controller
        self.omega, self.min_time, self.max_time = float(omega), float(min_time), max_time
        self.phases: dict[str, str] = {}

    def reset(self, env: Any) -> None:
        self.controller.reset(env)
        self._index = {agent: i for i, agent in enumerate(env.possible_agents)}
        self._n = len(env.possible_agents)
        self._dt = env.config.dt
        self._turn = np.array([0.0, np.clip(self.omega / env.config.omega_max, -1.0, 1.0)], dtype=np.float32)
        self.phases = {agent: PHASES[0] for agent in env.possible_agents}
        self._calls = 0

    def __call__(self, observations: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        actions = self.controller(observations)
        elapsed = self._calls * self._dt + 1e-9  # s since the episode started (rounding of the sum)
        timed_out = self.max_time is not None and elapsed >= self.max_time
        self._calls += 1
        for agent, obs in observations.items():
            if self.phases[agent] == "discovery":
                if timed_out or (elapsed >= self.min_time and unpack(obs, self._n, self._index[agent]).known.all()):
                    self.phases[agent] = "task"
                else:
                    actions[agent] = self._turn.copy()
        return actions
