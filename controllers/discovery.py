"""Discovery movement before the task (seed section 3.3.5), as a modifier around any controller.

Card
----
``Discovery(controller="law", omega=None, min_time=None, max_time=None, explore=True, spacing=5.0,
seen_turns=6)``,
registered as ``"discovery"``; compose it with a spec: ``discovery+law``, ``discovery:omega=0.4+law:k=3``.
``omega=None`` takes the task controller's ``discovery_omega`` where it has one (the planner's: pi/3 rad/s, the
reference robots' omega_max, a turn in 6 s), else :data:`DEFAULT_OMEGA` (pi/6, a turn in 12 s: the law and the
policies); with it, the controller's ``discovery_poor_link_omega`` (the planner's: pi/6), at which a robot turns
from the first call at which its controller says its link is poor (``poor_link``: the planner judges the statuses
it hears; :class:`controllers.planner.RelabelPlanner`): over a link that loses most messages, or delivers them late,
the estimator needs more sightings per pass.

Phases, per robot and from its own observation only:

- ``"turn"``: zero linear velocity, constant angular velocity ``omega`` (rad/s, or the poor-link rate above; the
  action is ``omega / omega_max``, clipped to [-1, 1]; a rate beyond ``omega_max`` turns at ``omega_max``, and
  every full turn below, ``2 pi / |omega|``, is timed at the rate turned). Turning in place lets every robot see
  its neighbours and be seen by them, so Method 2 (or the least-squares fit) finds the transforms and chains
  complete the rest (the seed's discovery).
- ``"explore"`` (beyond the seed, ``explore=True``): the seed assumes that every robot sees at least one other
  and that these sightings connect the team. With a camera of 4 m range that fails at the reference layouts pos9
  and pos10, whose robots form two groups more than 4 m apart. The search is anchored on the first agent (index
  0, the *anchor*), and runs in the robots' own frames:

  - the anchor, and every robot that knows it, keeps turning in place: a beacon that looks all around every
    ``2 pi / omega`` seconds;
  - after two full turns, a robot that knows no robot of lower index (so not the anchor) *searches*: one
    searcher per group of robots that know each other, its lowest-indexed member; the rest of the group keeps
    turning and is joined to the anchor through it (searchers of one group would cross each other's spirals and
    collide). Two turns, because a robot 4 m away is seen during the first one but its pair is trusted only once
    the estimator has averaged enough sightings (``minik_env.estimation.Weighting.trust_sightings``);
  - a searcher drives an Archimedean spiral around its start, ``r = spacing * phi / (2 pi)`` at angle ``phi``
    from its initial heading, so every point of a growing disc comes within ``spacing / 2`` of its path; it goes
    round the robots it knows: its carrot skips the stretches of the spiral within 1 m of one, and while one is
    within 1 m it turns in place until every such robot is behind it, then drives straight on (its carrot moves on
    at ``v_max`` while it turns, so it gives up a stretch of spiral beyond a gap too narrow to pass);
  - a searcher that is being seen (the slot of a robot it does not know shows the age of an estimate forming: a
    fit of the pair, fresh, not yet trusted) stops and turns for two turns (PAUSE_TURNS), since driving on would
    lose the sightings before they are trusted, and on while that fit still gets data within a turn, up to
    ``seen_turns`` turns in all (SEEN_TURNS, 6, by default: under the estimator's far-pair defaults,
    ``trust_range_factor`` and ``still_window_s``, a pair 4 m apart needs 30-60 s of sightings; 2 is the stop of
    ``minik_v5``, two turns whatever happens); once it knows the anchor it is a beacon;
  - a spiral SPIRAL_RADIUS (15 m) wide has run along the arena's walls, and there the odometry fails: the wheel
    encoders count on while a wall holds the robot (``odometry="encoder"``), so that a searcher in a corner of the
    arena, sliding round the walls, drifted by metres and never came within the camera range of an anchor at the
    centre. Beyond that radius the searcher drives straight legs of LEG_LENGTH (10 m) of odometry, each in a
    random direction (its own generator, seeded by its index): a walk that needs no odometry beyond one leg and
    spreads over any bounded arena.

  Searchers close in on still beacons, so the time to connect is bounded by the search of a disc
  (:func:`connect_time_bound`; of a disc in free space: where walls bend the spiral and the legs take over, the
  time is measured, ``scripts/discovery_table.py --corners``). The earlier search, spirals around every robot's
  own start, had moving robots look for moving robots and left some teams split for good.
- ``"task"``: the wrapped controller's action. A robot enters it at the first call at which its observation marks
  every other robot as known (``minik_env.observation.unpack(obs, n, i).known``; or as placed provisionally, with the
  env's ``provisional_lever`` (on by default since ``minik_v7``), where the task controller's ``reads_provisional``
  is True at that call, as the planner's is over a link that has lost no message: the law waits for knowledge)
  and at least ``min_time`` seconds have passed, or once ``max_time`` seconds have passed (None: never by time, as
  in the seed). ``min_time=None``
  takes the task controller's ``discovery_min_time`` where it has one, else one full turn, ``2 pi / |omega|``, so
  that the first estimates are refined from every direction before anyone moves: the law acts on them at once. The
  planner's is 0 (:class:`controllers.planner.RelabelPlanner`): it plans as soon as its robot knows every other and
  plans again once its robots have settled where a view (refined on the way) does not realize the goal; its
  targets clear every threshold by its margin, so a full turn would only delay it (on the reference suite its
  median time to realize fell from 36.5 s to 32.0 s, and every on-board episode of the planner table planned once;
  30.1 s since it turns at pi/3 and bounds its centre's approach, 79 of those 80 episodes planning once).
  The switch is latched for the episode (the estimators never un-know a robot), with one exception: a robot whose
  task controller says it is ``lost`` (the planner's: it looked and saw nobody, or only a group cut off from the anchor,
  so its view is wrong) is in ``"explore"`` again, on a new spiral centred where it stands, until the controller no
  longer says so. A robot the search finds hands over at once: the task's own motion brings it closer, where its
  estimates are refined faster than by turning 4 m away.

The wrapped controller is called at every step with all observations, so its own state (slacks, hold counters) runs
on as usual; its actions are replaced for robots still in discovery. ``reset(spec)`` resets both and reads the
spec's agents, observation layout, ``omega_max``, ``v_max`` and ``dt``.

Version history: ``seen_turns=6`` by default with the env's far-pair defaults (``minik_v6``, December 2026).
``seen_turns``, a searcher that stays stopped while it is seen (December 2026; 2, the
default, is the stop of before: under the far-pair settings the searcher of random-3 from seed 23, found 4.2 m
from the anchor, drove on after its two turns, before the pair was sure enough, and the team never connected).
Straight legs in random directions beyond a spiral of SPIRAL_RADIUS (December 2026: a searcher started in a corner
with the anchor at the centre never connected, its spiral slid round the walls); a lost task controller's robot
searches again (December 2026, the ``anywhere`` suite). A robot whose
task controller judges its link poor turns at the controller's
``discovery_poor_link_omega`` (December 2026: the planner's pi/3 turn had missed 3 of the communication table's 520
episodes, at drop 0.9 and 5 s of delay, that realize at pi/6). ``omega=None`` takes the task controller's
``discovery_omega`` (December 2026; before, pi/6 for
every controller, and a rate beyond omega_max was clipped while the full turn was timed at the rate asked for).
``min_time=None`` takes the task controller's ``discovery_min_time`` (December 2026; before, one
full turn for every controller). The anchored spiral search (``spacing``, December 2026) replaced legs to the points
of a sunflower spiral around each robot's start, with a full turn after each (``leg_length``), which connected 28 of
the 30 teams of ``scripts/discovery_table.py`` within 300 s; then one searcher per group, the stop when seen and the
way round known robots (searchers had bumped into their own group, and a carrot behind a neighbour could hold one in
place for good).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from controllers.base import Controller, build_controller, check_bool, check_number, declared, register
from minik_env.geometry import rotate, wrap_angle
from minik_env.observation import unpack
from minik_env.spec import TeamSpec

PHASES = ("turn", "explore", "task")
DEFAULT_OMEGA = math.pi / 6  # rad/s: a full turn in 12 s, the law's turn before it moves
ANCHOR = 0  # index of the robot the search is anchored on
SEARCH_AFTER_TURNS = 2  # full turns before a robot that does not know the anchor searches
FORMING_S = 1.0  # s: an unknown robot's estimate this fresh is forming (the searcher is being seen)
PAUSE_TURNS = 2  # full turns a searcher stops for a forming estimate
SEEN_TURNS = 6  # full turns a searcher stays at most while it is still being seen (Discovery's seen_turns)
CLEARANCE = 1.0  # m: a searcher keeps this far from the robots it knows, and so does its carrot
LOOKAHEAD = 0.5  # m: a searcher steers to the first point of its spiral at least this far from it
SPIRAL_RADIUS = 15.0  # m: a spiral this wide has run along walls, where encoder odometry fails; legs follow
LEG_LENGTH = 10.0  # m of odometry per straight leg beyond the spiral, each in a random direction


def connect_time_bound(distance: float, spacing: float, v_max: float, full_turn: float,
                       pause_turns: float = PAUSE_TURNS) -> float:
    """Seconds within which a searcher whose start lies ``distance`` metres from a still beacon passes within
    ``spacing / 2`` of it: the turns before the search, the spiral's path to radius ``r = distance + spacing / 2``
    (about ``pi r^2 / spacing`` metres; a point at ``distance`` lies between two turns of the spiral, and the outer
    one may be the nearer) at ``v_max``, and one stop of ``pause_turns`` full turns once it is seen (PAUSE_TURNS;
    a Discovery's ``seen_turns``, the longest it stops). ``distance`` is
    at most the diagonal of the starts' bounding box, ``sqrt(2)`` times their spread. A bound of the search's
    geometry, not a proof: contacts, walls and odometry drift bend the spiral, and a beacon at the edge of the
    camera's range may see a searcher too rarely to trust it (``scripts/discovery_table.py`` measures it)."""
    radius = distance + spacing / 2
    return (SEARCH_AFTER_TURNS + pause_turns) * full_turn + math.pi * radius**2 / (spacing * v_max)


def from_task_controller(declaration: Callable[[str], Any], omega: float | None,
                         min_time: float | None) -> dict[str, Any]:
    """``omega`` and ``min_time`` as the discovery takes them, the None ones from its task controller's declarations
    (``declaration(name)``: the attribute it declares, or None): omega=None takes ``discovery_omega`` (else
    :data:`DEFAULT_OMEGA`) and with it ``discovery_poor_link_omega`` (the key ``"poor_link_omega"``, only where
    declared, so that the benchmark keys of the controllers without one stand); min_time=None takes
    ``discovery_min_time`` (None: one full turn, which omega and the robots' omega_max fix). The one rule for
    :class:`Discovery` (from the controller) and the benchmark key (from its resolved spec)."""
    taken: dict[str, Any] = {"omega": omega, "min_time": min_time}
    if omega is None:  # the task controller's own (the planner's: pi/3, and pi/6 on a poor link), else pi/6
        declared_omega = declaration("discovery_omega")
        taken["omega"] = DEFAULT_OMEGA if declared_omega is None else declared_omega
        poor_link_omega = declaration("discovery_poor_link_omega")
        if poor_link_omega is not None:
            taken["poor_link_omega"] = poor_link_omega
    if min_time is None:  # the task controller's own (the planner's: 0), else one full turn (set at reset)
        taken["min_time"] = declaration("discovery_min_time")
    return taken


@register("discovery")
class Discovery:
    """Turn in place (and search) until every other robot is known, then hand over to ``controller``."""

    def __init__(self, controller: Controller | str = "law", omega: float | None = None,
                 min_time: float | None = None, max_time: float | None = None, explore: bool = True,
                 spacing: float = 5.0, seen_turns: float = SEEN_TURNS) -> None:
        """controller: the task controller, or a spec for :func:`controllers.base.make_controller`; omega: turning
        rate in rad/s (sign = direction, not 0; None: the controller's ``discovery_omega``, else
        :data:`DEFAULT_OMEGA`; a rate beyond the robots' ``omega_max`` turns at ``omega_max``, and the full turn is
        timed at that rate); min_time: stay in discovery at least this long (None: the controller's
        ``discovery_min_time``, else one full turn); max_time: hand over after this many seconds regardless;
        explore: search when a full turns did not find the anchor; spacing: metres between the turns of a
        searcher's spiral (> 0); seen_turns: the most full turns a searcher stays stopped while it is being seen
        (>= PAUSE_TURNS, the least; :meth:`_pause`). Numbers must be finite, not bools."""
        controller = build_controller(controller) if isinstance(controller, str) else controller
        taken = from_task_controller(lambda name: getattr(controller, name, None), omega, min_time)
        omega, min_time = taken["omega"], taken["min_time"]
        self._poor_link_omega = taken.get("poor_link_omega")
        if check_number("omega", omega) == 0:
            raise ValueError(f"omega must be a finite non-zero turning rate, got {omega!r}")
        check_number("min_time", min_time, low=0.0, none=True)
        bound = 2 * math.pi / abs(omega) if min_time is None else min_time  # the full turn is never shorter
        if max_time is not None and check_number("max_time", max_time, none=True) < bound:
            raise ValueError(f"max_time must be None or >= min_time ({bound}), got {max_time!r}")
        check_number("spacing", spacing, low=0.0, strict=True)
        check_number("seen_turns", seen_turns, low=PAUSE_TURNS)
        explore = check_bool("explore", explore)
        self.controller = controller
        self.omega, self.max_time = float(omega), max_time
        self._min_time = None if min_time is None else float(min_time)
        self.explore, self.spacing, self.seen_turns = explore, float(spacing), float(seen_turns)
        self.full_turn, self.min_time = self._timing(abs(self.omega))
        self.phases: dict[str, str] = {}

    @staticmethod
    def resolve_deferred(params: dict) -> dict:
        """The benchmark key's parameters (:func:`controllers.base.resolved_spec`) with omega and min_time resolved
        as ``__init__`` resolves them, by :func:`from_task_controller` from the task controller's declarations."""
        inner = params["controller"]
        return {**params, **from_task_controller(lambda name: declared(inner, name), params["omega"],
                                                 params["min_time"])}

    def _timing(self, rate: float) -> tuple[float, float]:
        """(full turn, min_time) in seconds at the turning rate ``rate`` (rad/s)."""
        full_turn = 2 * math.pi / rate
        return full_turn, full_turn if self._min_time is None else self._min_time

    def reset(self, spec: TeamSpec) -> None:
        self.controller.reset(spec)
        self._index = spec.index
        self._n = spec.n
        self._layout = spec.layout
        self._dt = spec.dt
        self._v_max = spec.v_max
        rate = min(abs(self.omega), spec.omega_max)  # rad/s the robots can turn at
        self._omega_max = spec.omega_max
        self.full_turn, self.min_time = self._timing(rate)
        self.phases = {agent: PHASES[0] for agent in spec.agents}
        self._rate = {agent: rate for agent in spec.agents}  # rad/s each robot turns at (slower on a poor link)
        self._spiral_angle = {agent: 0.0 for agent in spec.agents}  # rad, how far along its spiral a searcher is
        self._leg: dict[str, tuple[np.ndarray, float]] = {}  # a searcher's leg beyond the spiral: start, heading
        self._handed_over: set[str] = set()  # robots handed over to the task (they search again only when lost)
        self._centre: dict[str, np.ndarray | None] = {agent: np.zeros(2) for agent in spec.agents}  # spiral's, F^i(0)
        self._leg_rng = {agent: np.random.default_rng(i) for agent, i in spec.index.items()}  # its legs' directions
        self._paused_at: dict[str, float] = {}  # s, when a searcher stopped for an estimate forming
        self._drive_until = {agent: 0.0 for agent in spec.agents}  # s, a searcher ignores forming estimates until
        self._calls = 0

    def __call__(self, observations: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        actions = self.controller(observations)
        elapsed = self._calls * self._dt + 1e-9  # s since the episode started (rounding of the sum)
        timed_out = self.max_time is not None and elapsed >= self.max_time
        self._calls += 1
        for agent, obs in observations.items():
            lost = getattr(self.controller, "lost", False)
            if self.phases[agent] == "task" and not lost:
                continue
            i = self._index[agent]
            view = unpack(obs, self._layout, i)
            if agent in self._handed_over:  # its task controller is lost: search until it is not
                self.phases[agent] = "explore" if lost else "task"
                if lost:
                    if self._centre[agent] is None:  # a new spiral, around where it is now
                        self._centre[agent], self._spiral_angle[agent] = view.odometry[:2].copy(), 0.0
                        self._leg.pop(agent, None)
                    actions[agent] = self._search(agent, view)
                else:
                    self._centre[agent] = None
                continue
            full_turn, min_time = self._timing(self._agent_rate(agent))
            # a robot placed by a provisional estimate (the env's provisional_lever) counts as found where the task
            # controller plans on such estimates now (the planner, unless it judges its link poor); the others, the
            # law among them, wait until it is known
            reads_provisional = getattr(self.controller, "reads_provisional", False)
            found = view.known | view.provisional if reads_provisional else view.known  # (N,)
            if timed_out or (elapsed >= min_time and found.all()):
                self.phases[agent] = "task"
                self._handed_over.add(agent)
                self._centre[agent] = None
                continue
            # the lowest-indexed robot of each group that has not found the anchor searches; the rest wait turning
            searching = (self.explore and elapsed >= SEARCH_AFTER_TURNS * full_turn and i != ANCHOR
                         and not view.known[:i].any())
            self.phases[agent] = "explore" if searching else "turn"
            moving = searching and not self._pause(agent, view, elapsed, full_turn)
            actions[agent] = self._search(agent, view) if moving else self._turn(agent)
        return actions

    def _agent_rate(self, agent: str) -> float:
        """The rate (rad/s) ``agent`` turns at: from the first call at which its task controller says its link is
        poor (``poor_link``, the planner's judgement of the statuses it hears) on, the controller's
        ``discovery_poor_link_omega`` where that is slower (only where the rate itself was taken from the
        controller: an ``omega`` given is kept)."""
        if (self._poor_link_omega is not None and getattr(self.controller, "poor_link", False)
                and abs(self._poor_link_omega) < self._rate[agent]):
            self._rate[agent] = min(abs(self._poor_link_omega), self._omega_max)
        return self._rate[agent]

    def _turn(self, agent: str) -> np.ndarray:
        """The action that turns ``agent`` in place at its rate, in the direction of ``omega``."""
        return np.array([0.0, math.copysign(self._rate[agent] / self._omega_max, self.omega)], dtype=np.float32)

    def outbox(self) -> dict[str, np.ndarray]:
        """The task controller's messages (it talks during the discovery too)."""
        return getattr(self.controller, "outbox", dict)()

    def inbox(self, messages: dict[str, list]) -> None:
        if hasattr(self.controller, "inbox"):
            self.controller.inbox(messages)

    def _pause(self, agent: str, view, elapsed: float, full_turn: float) -> bool:
        """Whether a searcher stops and turns. It stops when it is being seen by some robot it does not know (a fit
        of the pair is forming: fresh, not yet trusted, :meth:`_seen` within FORMING_S), since passing on would lose
        the sightings before they are trusted; it stays for PAUSE_TURNS full turns (the cameras sweep past each other
        once a turn), and on while it is still being seen (a forming fit with data from the last full turn), up to
        ``seen_turns`` full turns in all, unless it comes to know the anchor; then it drives on for at least a full
        turn before it stops again."""
        if agent in self._paused_at:
            held = elapsed - self._paused_at[agent]
            if held < PAUSE_TURNS * full_turn or (held < self.seen_turns * full_turn and self._seen(view, full_turn)):
                return True
            del self._paused_at[agent]
            self._drive_until[agent] = elapsed + full_turn
            return False
        if elapsed >= self._drive_until[agent] and self._seen(view, FORMING_S):
            self._paused_at[agent] = elapsed
            return True
        return False

    @staticmethod
    def _seen(view, within: float) -> bool:
        """Whether a fit of the pair with some robot the searcher does not know has data at most ``within`` seconds
        old (the unknown slot's age: a robot being seen but not yet known)."""
        return bool(np.any(~view.known & (view.age <= within)))

    def _spiral_point(self, agent: str, angle: float) -> np.ndarray:
        """The point of ``agent``'s spiral at ``angle`` (rad from the initial heading), in the robot's F^i(0)."""
        return self._centre[agent] + self.spacing * angle / (2 * math.pi) * np.array([math.cos(angle), math.sin(angle)])

    def _arc_step(self, angle: float, length: float = 0.1) -> float:
        """The angle step that moves a point of the spiral at ``angle`` about ``length`` metres along it."""
        return length / max(self.spacing * angle / (2 * math.pi), 0.1)

    def _leg_end(self, agent: str, here: np.ndarray) -> np.ndarray:
        """The end (in F^i(0)) of the straight leg ``agent`` drives beyond its spiral: LEG_LENGTH metres of odometry
        from where the leg began, in a direction drawn at random (the robot's own generator, seeded by its index:
        a walk of random legs spreads over any bounded arena, where fixed turns would circle one spot). Wheel
        encoders count on while a wall holds the robot, so a leg into a wall ends after its time and the next may
        lead away; the legs need no odometry but along one leg, which wall contacts have spoiled by then."""
        if agent in self._leg:
            start, heading = self._leg[agent]
            end = start + LEG_LENGTH * np.array([math.cos(heading), math.sin(heading)])
            if np.hypot(*(end - here)) >= LOOKAHEAD:
                return end
        heading = float(self._leg_rng[agent].uniform(-math.pi, math.pi))
        self._leg[agent] = (here, heading)
        return here + LEG_LENGTH * np.array([math.cos(heading), math.sin(heading)])

    def _search(self, agent: str, view) -> np.ndarray:
        """The action that drives ``agent`` along its spiral, around the robots it knows, and beyond the spiral's
        SPIRAL_RADIUS in straight legs."""
        x, y, theta = view.odometry
        here = np.array([x, y])
        others = np.delete(np.arange(self._n), self._index[agent])
        near = view.rel[others][view.known[others]]  # (K, 2) known robots in the ego frame
        close = np.hypot(near[:, 0], near[:, 1]) < CLEARANCE  # (K,)
        angle = self._spiral_angle[agent]
        if close.any():
            # get clear first: turn (always the same way, so two close robots on either side cannot make it swing
            # back and forth) until every close robot is behind, then drive straight on. The carrot moves on at each
            # turning call by the arc it would have driven, so that a carrot beyond a gap too narrow to pass is given up
            if np.any(close & (near[:, 0] > 0)):
                self._spiral_angle[agent] = angle + self._arc_step(angle, self._v_max * self._dt)
                return self._turn(agent)
            return np.array([1.0, 0.0], dtype=np.float32)
        if self.spacing * angle / (2 * math.pi) >= SPIRAL_RADIUS:
            carrot = self._leg_end(agent, here)
        else:
            known_xy = here + rotate(theta, near)  # (K, 2) in F^i(0)
            # pure pursuit on a carrot that moves on in steps of about 0.1 m of arc, past the stretches of the
            # spiral that come within CLEARANCE of a known robot (so the searcher goes round its own group)
            while True:
                carrot = self._spiral_point(agent, angle)
                if (np.hypot(*(carrot - here)) >= LOOKAHEAD
                        and not np.any(np.hypot(*(known_xy - carrot).T) < CLEARANCE)):
                    break
                angle += self._arc_step(angle)
            self._spiral_angle[agent] = angle
        to_carrot = rotate(-theta, carrot - here)  # ego frame
        delta = float(wrap_angle(math.atan2(to_carrot[1], to_carrot[0])))
        forward = max(math.cos(delta), 0.0) if abs(delta) < math.pi / 4 else 0.0  # turn first, then drive
        return np.array([forward, float(np.clip(2.0 * math.sin(delta), -1.0, 1.0))], dtype=np.float32)
