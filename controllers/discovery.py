"""Discovery movement before the task (seed section 3.3.5), as a modifier around any controller.

Card
----
``Discovery(controller="law", omega=pi/6, min_time=None, max_time=None, explore=True, leg_length=1.0)``,
registered as ``"discovery"``; compose it with a spec: ``discovery+law``, ``discovery:omega=0.4+law:k=3``.

Phases, per robot and from its own observation only:

- ``"turn"``: zero linear velocity, constant angular velocity ``omega`` (rad/s; the action is ``omega / omega_max``,
  clipped to [-1, 1]). Turning in place lets every robot see its neighbours and be seen by them, so Method 2 (or
  the least-squares fit) finds the transforms and chains complete the rest (the seed's discovery).
- ``"explore"`` (beyond the seed, ``explore=True``): the seed assumes that every robot sees at least one other
  and that these sightings connect the team. With a camera of 4 m range that fails at the reference layouts pos9
  and pos10, whose robots form two groups more than 4 m apart. So a robot that has turned a full circle and still
  does not know everyone drives a leg, then turns a full circle again, and so on. Leg k of robot i ends at the k-th
  point of a sunflower (Fermat) spiral around its start: radius ``leg_length * sqrt(k)``, angle ``(i + k) * 137.5
  deg`` (the golden angle) in its initial frame. The points cover a growing disc evenly, and the directions differ
  between robots, because identical motions of all robots would change no distance between them. A leg ends early
  when a known robot is within 1 m ahead (no driving into others) or after three times its nominal duration
  plus one full turn.
- ``"task"``: the wrapped controller's action. A robot enters it at the first call at which its observation marks
  every other robot as known (``minik_env.observation.unpack(obs, n, i).known``) and at least ``min_time`` seconds
  have passed (None: one full turn, ``2 pi / |omega|``, so that the first estimates are refined from every
  direction before anyone moves), or once ``max_time`` seconds have passed (None: never by time, as in the seed).
  The switch is latched for the episode (the estimators never un-know a robot).

The wrapped controller is called at every step with all observations, so its own state (slacks, hold counters) runs
on as usual; its actions are replaced for robots still in discovery. ``reset(spec)`` resets both and reads the
spec's agents, observation layout, ``omega_max``, ``v_max`` and ``dt``.
"""

from __future__ import annotations

import math

import numpy as np

from controllers.base import Controller, build_controller, check_bool, check_number, register
from minik_env.geometry import rotate, wrap_angle
from minik_env.observation import unpack
from minik_env.spec import TeamSpec

PHASES = ("turn", "explore", "task")
GOLDEN_ANGLE = math.pi * (3.0 - math.sqrt(5.0))  # 137.5 deg: successive legs never repeat a direction
CLEARANCE = 1.0  # m: a leg stops when a known robot is this close ahead


@register("discovery")
class Discovery:
    """Turn in place (and explore) until every other robot is known, then hand over to ``controller``."""

    def __init__(self, controller: Controller | str = "law", omega: float = math.pi / 6, min_time: float | None = None,
                 max_time: float | None = None, explore: bool = True, leg_length: float = 1.0) -> None:
        """controller: the task controller, or a spec for :func:`controllers.base.make_controller`;
        omega: turning rate in rad/s (sign = direction, not 0); min_time: stay in discovery at least this long
        (None: one full turn); max_time: hand over after this many seconds regardless; explore: drive legs when a
        full turn did not find everyone; leg_length: metres per leg (> 0). Numbers must be finite, not bools."""
        if check_number("omega", omega) == 0:
            raise ValueError(f"omega must be a finite non-zero turning rate, got {omega!r}")
        full_turn = 2 * math.pi / abs(omega)
        min_time = full_turn if min_time is None else check_number("min_time", min_time, low=0.0, none=True)
        if max_time is not None and check_number("max_time", max_time, none=True) < min_time:
            raise ValueError(f"max_time must be None or >= min_time ({min_time}), got {max_time!r}")
        check_number("leg_length", leg_length, low=0.0, strict=True)
        explore = check_bool("explore", explore)
        self.controller = build_controller(controller) if isinstance(controller, str) else controller
        self.omega, self.min_time, self.max_time = float(omega), float(min_time), max_time
        self.explore, self.leg_length, self.full_turn = explore, float(leg_length), full_turn
        self.phases: dict[str, str] = {}

    def reset(self, spec: TeamSpec) -> None:
        self.controller.reset(spec)
        self._index = spec.index
        self._n = spec.n
        self._layout = spec.layout
        self._dt = spec.dt
        self._v_max = spec.v_max
        self._leg_budget: dict[str, float] = {}  # s allowed for the current leg (then it is abandoned)
        self._turn = np.array([0.0, np.clip(self.omega / spec.omega_max, -1.0, 1.0)], dtype=np.float32)
        self.phases = {agent: PHASES[0] for agent in spec.agents}
        self._since = {agent: 0.0 for agent in spec.agents}  # s, start of the current phase
        self._legs = {agent: 0 for agent in spec.agents}
        self._leg_goal: dict[str, np.ndarray] = {}  # end of the current leg in the robot's F^i(0)
        self._calls = 0

    def __call__(self, observations: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        actions = self.controller(observations)
        elapsed = self._calls * self._dt + 1e-9  # s since the episode started (rounding of the sum)
        timed_out = self.max_time is not None and elapsed >= self.max_time
        self._calls += 1
        for agent, obs in observations.items():
            if self.phases[agent] == "task":
                continue
            i = self._index[agent]
            view = unpack(obs, self._layout, i)
            if timed_out or (elapsed >= self.min_time and view.known.all()):
                self.phases[agent] = "task"
                continue
            if self.phases[agent] == "turn" and self.explore and elapsed - self._since[agent] >= self.full_turn:
                self._start_leg(agent, i, view.odometry, elapsed)
            if self.phases[agent] == "explore":
                action = self._drive_leg(agent, view, elapsed)
                if action is not None:
                    actions[agent] = action
                    continue
                self.phases[agent], self._since[agent] = "turn", elapsed
            actions[agent] = self._turn.copy()
        return actions

    def outbox(self) -> dict[str, np.ndarray]:
        """The task controller's messages (it talks during the discovery too)."""
        return getattr(self.controller, "outbox", dict)()

    def inbox(self, messages: dict[str, list]) -> None:
        if hasattr(self.controller, "inbox"):
            self.controller.inbox(messages)

    def _start_leg(self, agent: str, i: int, odometry: np.ndarray, now: float) -> None:
        # Leg k ends at the k-th point of a sunflower (Fermat) spiral around the robot's start, the origin of its
        # F^i(0): radius leg_length sqrt(k), angle (i + k) golden angles. The points cover a growing disc evenly, so
        # a team split in groups searches ever wider until the groups see each other.
        k = self._legs[agent] = self._legs[agent] + 1
        angle = (i + k) * GOLDEN_ANGLE
        self._leg_goal[agent] = self.leg_length * math.sqrt(k) * np.array([math.cos(angle), math.sin(angle)])
        self._leg_budget[agent] = 3 * np.hypot(*(self._leg_goal[agent] - odometry[:2])) / self._v_max + self.full_turn
        self.phases[agent], self._since[agent] = "explore", now

    def _drive_leg(self, agent: str, view, now: float) -> np.ndarray | None:
        """The action towards the end of the leg, or None when the leg is over."""
        x, y, theta = view.odometry
        to_goal = rotate(-theta, self._leg_goal[agent] - np.array([x, y]))  # ego frame
        if np.hypot(*to_goal) < 0.05 or now - self._since[agent] > self._leg_budget[agent]:
            return None
        others = np.delete(np.arange(self._n), self._index[agent])
        ahead = view.rel[others][view.known[others]]
        if np.any((np.hypot(ahead[:, 0], ahead[:, 1]) < CLEARANCE) & (ahead[:, 0] > 0)):
            return None
        delta = float(wrap_angle(math.atan2(to_goal[1], to_goal[0])))
        forward = max(math.cos(delta), 0.0) if abs(delta) < math.pi / 4 else 0.0  # turn first, then drive
        return np.array([forward, float(np.clip(2.0 * math.sin(delta), -1.0, 1.0))], dtype=np.float32)
