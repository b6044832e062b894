"""A collision barrier on velocities, and the safety layer that puts it on any controller's action: ``safe+SPEC``.

Card
----
:func:`barrier_filter` (a pure function, the planner's drive uses it too): caps the velocity component of a robot
towards every other robot nearer than ``safety_distance`` at ``v_max (d - stop_distance) / (safety_distance -
stop_distance)`` (negative inside ``stop_distance``: it backs away) and, while it blocks, keeps the component to the
right of that robot at ``>= bias v_max`` (head-on pairs pass each other instead of blocking), or to its left where the
caller's ``sense`` says the pair turns clockwise round each other (the planner's: the way its plan turns the pair);
round a robot the caller says stands still (``still``, the planner's parked neighbours), on the side the velocity
leans to, at no less than its speed. Nearest robot first.

:func:`centre_speed_limits` (pure): bounds on a robot's forward speed that keep its centre's own approach to every
robot in the band within the same cap (the barrier caps a point's velocity; a unicycle's centre moves along its
heading). The planner's drive (:func:`controllers.planner.drive`) and ``SafetyFilter`` use both.

``SafetyFilter(controller, safety_distance=1.0, stop_distance=0.7, bias=0.5, look_ahead=0.1)``, registered as
``"safe"``: ``safe+ppo:models/NAME``, ``safe+law``; with on-board sensing ``discovery+safe+ppo:models/NAME``. Per
robot and from its own observation only, the wrapped controller's action ``(v, omega)`` is read as the velocity of
the point ``look_ahead`` ahead of the end that leads (the front where ``v >= 0``, the rear where it backs up: a
reversing robot is filtered as the same robot facing the other way, ``u = (|v|, look_ahead omega)`` in that frame;
the inverse of :func:`controllers.mapping.near_identity_mapping`), filtered by :func:`barrier_filter` against the
robot's own estimates of the others (only those it knows), and mapped back, its forward speed then bounded by
:func:`centre_speed_limits` (the same robots); an action that neither changes is sent unchanged. Where the wrapped
controller drives its robot to a plan and says so (``pass_hints``, a :class:`PassHints`: a guided policy's planner,
or the planner itself under ``safe+planner``),
the barrier passes each robot the way that plan turns the pair, round parked robots on the nearer side, and with the
band moved in where the plan's targets lie closer, as the planner's own drive does; otherwise on the right. Messages
pass through (a guided policy's planner keeps talking). A safety layer of this kind is how learned policies are
usually deployed beside a certified filter; the benchmark names it in the controller spec, so a filtered policy is
never reported as the bare one.

Version history: ``SafetyFilter`` takes the wrapped controller's ``pass_hints`` (December 2026; before, the
right-hand rule and the fixed band for every controller: behind ``ppo5-guided`` on tree5 pos6 under the
image-matched sensor two robots whose plan turns them clockwise stood 0.65 m apart until the time-out,
``tests/test_shipped_models.py``); ``SafetyFilter`` shapes the leading end's point (December 2026; before, the
front's for every action: the push of a robot that backed up went to the other side of its travel, so a reversing
robot and one driving at it sidestepped together instead of passing, ``tests/test_safety.py``); ``barrier_filter``
takes a ``sense`` for moving pairs (December 2026: the planner's, from its plan; ``SafetyFilter`` passed none and
kept right until ``pass_hints``); ``barrier_filter`` takes a ``still`` mask (December 2026: the planner's parked
neighbours, passed on the nearer side at the velocity's speed; ``SafetyFilter`` passed none until ``pass_hints``);
``SafetyFilter`` bounds the centre's approach too (December 2026; before, the look-ahead point's only, as the
planner's drive did before ``f681aba``); ``barrier_filter`` and ``centre_speed_limits`` take a band per pair
(December 2026: the planner's ``pair_bands``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from controllers.base import Controller, build_controller, check_number, register, to_action
from controllers.mapping import near_identity_mapping
from minik_env.observation import unpack
from minik_env.spec import TeamSpec


@dataclass(frozen=True, eq=False)  # array fields: no elementwise ==
class PassHints:
    """What a controller with a plan tells a barrier about the others, for the one robot it drives (the planner's
    ``pass_hints``, which a guided policy passes on): still ``(N,)`` which robots stand still (parked at their targets
    or holding the goal); sense ``(N,)`` +1 or -1, the way the plan turns this robot and each other round each other
    (:func:`controllers.planner.pass_senses`); shift ``(N,)`` m, how far the plan moves the band towards each robot in
    (:func:`controllers.planner.pair_bands`: targets closer than the band allows; 0 elsewhere)."""

    still: np.ndarray
    sense: np.ndarray
    shift: np.ndarray


def barrier_filter(u: np.ndarray, rel: np.ndarray, own: np.ndarray, v_max: float, safety_distance: float,
                   stop_distance: float, bias: float, known: np.ndarray | None = None,
                   still: np.ndarray | None = None, sense: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Velocities ``(M, 2)`` after the barrier (see the module card) and whether it blocked anything ``(M,)``.

    u: ``(M, 2)`` desired velocities in each robot's ego frame; rel: ``(M, N, 2)`` every robot's position in that
    frame; own: ``(M,)`` own index; safety_distance, stop_distance: floats, or ``(M, N)`` a band towards each robot
    (the planner's :func:`controllers.planner.pair_bands`); known: ``(M, N)`` which robots the barrier may use (None:
    all); still: ``(M, N)``
    robots known to stand still (None: none); sense: ``(M, N)`` +1 or -1, the way each pair of moving robots turns
    round each other (+1 counter-clockwise: each passes the other on its right, the rule when None; -1 clockwise, on
    its left). Both robots of a pair must be given the same sense, or they sidestep together instead of passing.
    Round a still robot the push goes to the side the velocity already leans to, at no less than the desired speed:
    the pass-on-the-right rule is for robots that both move, and round a parked one it sent a robot the long way at
    half speed (14 s round a neighbour 0.72 m away on tree5 pos1).
    """
    m = np.arange(len(own))
    others = np.array(rel, dtype=float)
    others[m, own] = np.inf  # no barrier against itself
    if known is not None:
        others[~known] = np.inf
    d = np.linalg.norm(others, axis=2)  # (M, N)
    finite = np.isfinite(d)
    normal = np.where(finite[..., None], others / np.where(finite, d, 1.0)[..., None], 0.0)
    stop, safety = np.broadcast_to(stop_distance, d.shape), np.broadcast_to(safety_distance, d.shape)  # (M, N)
    allowed = v_max * (d - stop) / (safety - stop)
    u = np.array(u, dtype=float)
    blocked = np.zeros(len(own), dtype=bool)
    order = np.argsort(d, axis=1)  # (M, N) nearest robot first
    # a robot at or beyond safety_distance never blocks, so only the rounds up to the most robots near any one count
    rounds = int((d < safety).sum(axis=1).max(initial=0))
    for j in order[:, :rounds].T:  # (M,) per round
        n_j, d_j, cap = normal[m, j], d[m, j], allowed[m, j]  # (M, 2), (M,), (M,)
        excess = (u * n_j).sum(axis=1) - cap  # (M,) approach speed beyond the barrier's cap
        blocking = (d_j < safety[m, j]) & (excess > 0.0)
        side = np.stack([n_j[:, 1], -n_j[:, 0]], axis=1)  # (M, 2) n_j turned by -90 deg: its right
        if sense is not None:  # passing on the right turns the pair counter-clockwise; -1 passes on the left
            side = side * sense[m, j][:, None]
        floor = np.full(len(own), bias * v_max)
        if still is not None:  # round a still robot: the side the wish leans to, at the wish's speed
            parked = still[m, j]
            side = np.where((parked & ((u * side).sum(axis=1) < 0.0))[:, None], -side, side)
            floor = np.where(parked, np.maximum(floor, np.linalg.norm(u, axis=1)), floor)
        # keep to that side of a blocking robot at >= floor: a wish to pass on the other cannot cancel the push
        push = np.maximum(floor - (u * side).sum(axis=1), 0.0)  # (M,)
        u = u - np.where(blocking, excess, 0.0)[:, None] * n_j + np.where(blocking, push, 0.0)[:, None] * side
        blocked |= blocking
    return u, blocked


def centre_speed_limits(rel: np.ndarray, own: np.ndarray, v_max: float, safety_distance: float,
                        stop_distance: float, known: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Bounds ``(lo, hi)`` ``(M,)`` on the forward speed v of each robot that keep its *centre's* approach to every
    robot nearer than ``safety_distance`` within the barrier's cap, ``v cos(bearing) <= v_max (d - stop_distance) /
    (safety_distance - stop_distance)``, clipped to ``[-v_max, v_max]``.

    Why: a unicycle's centre moves along its heading only, so a velocity the barrier allows for a point ahead of the
    robot (the near-identity mapping) can still carry the centre towards a neighbour while the point swings aside.
    rel: ``(M, N, 2)`` every robot's position in each robot's body frame (x ahead); own: ``(M,)`` own index;
    safety_distance, stop_distance: floats or ``(M, N)`` (as in :func:`barrier_filter`); known: ``(M, N)`` which
    robots the bounds may use (None: all). Where the bounds cross (a robot pinched front and back),
    both are 0.
    """
    m = np.arange(len(own))
    others = np.array(rel, dtype=float)
    others[m, own] = np.inf
    if known is not None:
        others[~known] = np.inf
    d = np.linalg.norm(others, axis=2)  # (M, N)
    near = d < safety_distance  # False where d is inf or NaN (unknown robots)
    if not near.any():  # the usual step of the planner's drive: nobody in the band, the bounds are +-v_max
        return np.full(len(own), -float(v_max)), np.full(len(own), float(v_max))
    ahead = np.where(near, others[..., 0] / np.where(near, d, 1.0), 0.0)  # (M, N) cos(bearing)
    cap = v_max * (d - stop_distance) / np.subtract(safety_distance, stop_distance)
    with np.errstate(divide="ignore", invalid="ignore"):
        bound = cap / ahead  # (M, N) v at which the approach meets the cap
    hi = np.where(near & (ahead > 0.0), bound, np.inf).min(axis=1, initial=np.inf)
    lo = np.where(near & (ahead < 0.0), bound, -np.inf).max(axis=1, initial=-np.inf)
    crossed = lo > hi
    return (np.where(crossed, 0.0, np.clip(lo, -v_max, v_max)), np.where(crossed, 0.0, np.clip(hi, -v_max, v_max)))


@register("safe")
class SafetyFilter:
    """The collision barrier on the wrapped controller's actions (see the module card).

    controller: the wrapped controller or its spec; safety_distance, stop_distance: the barrier acts on robots
    nearer than ``safety_distance`` (centre to centre, m, as estimated) and allows no approach at ``stop_distance``
    (``0 < stop_distance < safety_distance``); bias: the sideways push, a fraction of v_max; look_ahead (m): the
    point whose velocity the action is read as. Defaults: the planner's. Reads at ``reset(spec)``: the agents, the
    observation layout, v_max and omega_max; at each call, each robot's own observation.
    """

    def __init__(self, controller: Controller | str = "law", safety_distance: float = 1.0, stop_distance: float = 0.7,
                 bias: float = 0.5, look_ahead: float = 0.1) -> None:
        check_number("stop_distance", stop_distance, low=0.0, strict=True)
        if check_number("safety_distance", safety_distance) <= stop_distance:
            raise ValueError(f"safety_distance must exceed stop_distance ({stop_distance}), got {safety_distance!r}")
        check_number("bias", bias, low=0.0)
        check_number("look_ahead", look_ahead, low=0.0, strict=True)
        self.controller = build_controller(controller) if isinstance(controller, str) else controller
        self.safety_distance, self.stop_distance = float(safety_distance), float(stop_distance)
        self.bias, self.look_ahead = float(bias), float(look_ahead)
        self.blocked_steps = 0  # robot-steps the barrier changed an action (since reset)

    def reset(self, spec: TeamSpec) -> None:
        self.controller.reset(spec)
        self._index, self._layout = spec.index, spec.layout
        self._v_max, self._omega_max = spec.v_max, spec.omega_max
        self._collision = spec.collision_distance
        self.blocked_steps = 0

    @property
    def discovery_min_time(self) -> float | None:
        """The wrapped controller's (the barrier changes no plan): what ``discovery+safe+SPEC`` waits at least."""
        return getattr(self.controller, "discovery_min_time", None)

    @property
    def discovery_omega(self) -> float | None:
        """The wrapped controller's turning rate for ``discovery+safe+SPEC`` (rad/s), likewise."""
        return getattr(self.controller, "discovery_omega", None)

    @property
    def discovery_poor_link_omega(self) -> float | None:
        """The wrapped controller's turning rate on a poor link (rad/s), likewise."""
        return getattr(self.controller, "discovery_poor_link_omega", None)

    @property
    def reads_provisional(self) -> bool:
        """Whether the wrapped controller plans on provisional estimates (the planner), likewise."""
        return getattr(self.controller, "reads_provisional", False)

    @property
    def poor_link(self) -> bool:
        """Whether the wrapped controller judges its link poor (the planner's ``poor_link``)."""
        return getattr(self.controller, "poor_link", False)

    @property
    def lost(self) -> bool:
        """Whether the wrapped controller is lost (the planner's ``lost``: it looked and saw nobody, or only a group cut
        off from the anchor)."""
        return getattr(self.controller, "lost", False)

    def outbox(self) -> dict[str, np.ndarray]:
        return getattr(self.controller, "outbox", dict)()

    def inbox(self, messages: dict[str, list]) -> None:
        if hasattr(self.controller, "inbox"):
            self.controller.inbox(messages)

    def __call__(self, observations: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        actions = self.controller(observations)
        if not actions:
            return actions
        names = list(actions)
        own = np.array([self._index[name] for name in names])
        views = [unpack(observations[name], self._layout, i) for name, i in zip(names, own)]
        action = np.stack([np.asarray(actions[name], dtype=float) for name in names])  # (M, 2) normalised
        v, omega = action[:, 0] * self._v_max, action[:, 1] * self._omega_max
        rel, known = np.stack([view.rel for view in views]), np.stack([view.known for view in views])  # (M, N, ...)
        # a robot that backs up is filtered as if it faced the other way: its leading end is its rear, so the point
        # whose velocity the barrier shapes lies behind it. With the point ahead, the sideways push of a reversing
        # robot only turned it in place, and two robots backing into each other stayed 0.7 m apart for 100 s
        # (random8-g4 seed 3 behind ppo8-guided: 336 s against the bare policy's 65 s)
        ends = np.where(v < 0.0, -1.0, 1.0)  # (M,) +1: the front leads, -1: the rear
        u = np.stack([ends * v, self.look_ahead * omega], axis=1)  # (M, 2) velocity of the leading look-ahead point
        stop, safety, still, sense = self._band_and_passes(len(names))
        filtered, blocked = barrier_filter(u, ends[:, None, None] * rel, own, self._v_max, safety, stop, self.bias,
                                           known, still, sense)
        v_safe, omega_safe = v, omega
        if blocked.any():  # map back only what the barrier changed (most steps nothing is near)
            speed = np.linalg.norm(filtered, axis=1)
            filtered = filtered * np.minimum(1.0, self._v_max / np.maximum(speed, 1e-12))[:, None]
            mapped_v, mapped_omega = near_identity_mapping(filtered, self.look_ahead, self._v_max, self._omega_max)
            v_safe, omega_safe = np.where(blocked, ends * mapped_v, v), np.where(blocked, mapped_omega, omega)
        # the barrier caps the look-ahead point's approach; bound the centre's too, as the planner's drive does
        lo, hi = centre_speed_limits(rel, own, self._v_max, safety, stop, known)
        bounded = (v_safe < lo) | (v_safe > hi)
        blocked |= bounded
        if blocked.any():
            self.blocked_steps += int(blocked.sum())
            safe = to_action(np.clip(v_safe, lo, hi), omega_safe, self._v_max, self._omega_max)
            action = np.where(blocked[:, None], safe, action)
        return {name: action[k].astype(np.float32) for k, name in enumerate(names)}

    def _band_and_passes(self, m: int) -> tuple:
        """``(stop, safety, still, sense)`` for the barrier this step: the filter's band and the pass-on-the-right
        rule, or, where the wrapped controller drives one robot to a plan (``pass_hints``, a guided policy's
        planner), that plan's passes, parked robots and band moved in (never below the collision distance), as the
        planner's own drive has them. Why: a guided policy crosses robots the way its plan turns them, and the
        right-hand rule held two robots whose plan turns them clockwise 0.65 m apart until the 600 s time-out (tree5
        pos6, the image-matched sensor)."""
        hints = getattr(self.controller, "pass_hints", None)
        if hints is None or m != 1:
            return self.stop_distance, self.safety_distance, None, None
        floor = min(self.stop_distance, self._collision)
        stop = np.maximum(self.stop_distance - hints.shift, floor)  # (N,)
        safety = self.safety_distance - (self.stop_distance - stop)  # the band keeps its width
        return stop[None], safety[None], hints.still[None], hints.sense[None]
