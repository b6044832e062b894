"""A planning controller beside the law: pick a target configuration that realizes the goal near the current one
(searching over relabellings of the start), then drive every robot to its target with collision avoidance.

Card
----
``RelabelPlanner(...)``, registered as ``"planner"`` (spec: ``planner:margin=0.4,replan_s=30``,
``planner:minimax=false``; with on-board sensing wrap it in the discovery motion: ``discovery+planner``). Every
argument is listed in the class docstring.

1. **Plan** (:func:`plan_targets`, a pure function). From the current configuration ``b`` (N, 2), seen by the
   planning robot in its ego frame, find a target configuration ``y`` (N, 2) that realizes the goal A *on robot
   indices* (the environment checks ``task.A`` on the true positions of robots 0..N-1) with a margin: adjacent pairs
   at ``<= rho - margin``, non-adjacent pairs at ``>= rho + margin``, every pair at ``>= collision_distance +
   margin``; among those, the one with the least travel ``sum_r |y_r - b_r|^2``, then moved rigidly (rotation
   and translation, every pair distance kept) to where its farthest robot travels least (:func:`place`, unless
   ``PlanConfig.minimax`` is False).
   The descent that finds ``y`` (a squared-hinge penalty on those constraints plus a weak pull of each robot towards
   its own start) is local: started at ``b`` it stalls where the law does (cycle5 from a line, robots that would
   have to swap places). So it is started from every *relabelling* of the start: candidate pi starts robot r at the
   current place of robot pi(r), ``y0 = b[pi]`` -- equivalently the descent of the relabelled goal P A P^T from the
   current configuration, whose slots are then handed back to the robots A names, so that the final configuration
   satisfies A itself. Every permutation is tried for ``N <= exhaustive_max`` (120 for 5 robots, one batched
   descent), a swap-neighbourhood local search beyond (each round screens every transposition of the current
   relabelling with a descent of a sixth of the iterations and descends the 8 most promising in full, on from
   their screening descents). A winner that misses the margin is descended further without the pull
   (:func:`polish`): the pull holds pairs short of it where robots travel several metres. A small chiral bend of
   the start, ``perturbation * R(90 deg)(b_r - c) |b_r - c| / s`` (c the centroid, s the RMS radius), breaks the
   symmetry of collinear starts (gradients cannot leave a line, and no cycle of 5 is realizable on one) while
   keeping the plan rotation/translation-equivariant (up to the float32 rounding of the descent, ~1e-5 m).
   Deterministic: fixed iterations, ties on travel broken by the lowest permutation index.
2. **Share** (every robot runs its own planner; they talk only through the env's radio, ``env.comm``, on the link model
   of ``comm_delay_steps`` and ``comm_drop_rate``). Every robot broadcasts, every step, a status of ``STATUS`` numbers:
   ready (its own view knows every other robot), satisfied (its view realizes the goal with ``hold_margin``), the plan
   it follows (leader, number), the step it last made ``progress`` towards its target, the step it arrived, whether it
   gave up, and whether it is ``lost`` (below). **Leader**: the lowest-index robot heard within ``silence_s`` (every
   robot counts as heard during the first ``silence_s``), itself included; a robot that would lead but hears another
   robot's plan defers to the lowest such planner (that one cannot hear it). So a leader whose messages are lost or who
   stops talking is replaced after ``silence_s``, and no robot is a leader that cannot fail. The leader plans from its
   own view once every robot it hears is ready, and broadcasts its view ``b^l`` and the targets ``y^l`` (both in its ego
   frame, 4 N numbers) with every status until it replans; lost copies are made up by the next ones. Robot i adopts each
   new plan of its leader once: it fits the rotation R_i that best maps ``b^l`` onto its own view ``b^i`` (2-D Kabsch on
   the centred points, no reflection: every ego frame is right-handed) and takes as its target its own position plus
   ``R_i (y^l_i - b^l_i)``: it travels the displacement the leader planned for it. Broadcasting the targets rather than
   only the permutation keeps the robots in agreement up to their estimate errors even where the descent's outcome is
   sensitive to the start (near ties between permutations). The target is stored in the robot's initial frame F^i(0)
   (through its odometry pose), so that it stays put while the robot moves. A robot that hears nobody at all leads
   itself and plans from its own view (the plan is rotation/translation-equivariant to float32 rounding, so on agreeing
   views the plans agree).
3. **Drive** (per robot, from its own observation only). A single-integrator velocity towards the target, at
   ``v_max`` beyond ``slow_radius`` and proportional inside; a barrier-style filter
   (:func:`controllers.safety.barrier_filter`) caps the velocity component
   towards every robot nearer than ``safety_distance`` at ``v_max (d - stop_distance) / (safety_distance -
   stop_distance)`` (negative inside ``stop_distance``: it backs away) and, while it blocks, keeps the velocity
   component to one side of that robot at ``>= bias v_max``, so that head-on pairs pass each other (a roundabout)
   instead of blocking, and a wish to pass on the other side cannot cancel the push. The side is the one that turns
   the pair round each other the way the plan turns it, from the start to the targets (:func:`pass_senses`: on the
   right where that is counter-clockwise or a straight swap, on the left where it is clockwise); both robots read it
   from the same broadcast plan, so they agree. With the right-hand rule for every pair, crossing robots whose plan
   turns them clockwise went round each other the long way at half speed (tree5 pos6: 228 deg instead of 132 deg, 6 s
   without progress); the sense took 8 of the reference suite's 40 on-board episodes 0.3-6.3 s faster and none
   slower (median 28.7 -> 28.5 s). Round
   a robot whose status says it stands still (arrived at its target, or holding the goal) it passes on the side its
   velocity leans to, at that velocity's speed: sent round a parked robot on the right at half speed, a robot took
   13-14 s to pass (path5 and tree5 from pos1 of the reference suite, whose median time to realize fell from 29.5
   to 28.7 s). Each step's passes, parked robots and band shifts are its ``pass_hints``
   (:class:`controllers.safety.PassHints`), which a guided policy hands to ``safe+ppo``'s barrier. The
   result is mapped to (v, omega) by the reversible mapping (the default: forwards or backwards, whichever end
   of the robot faces that velocity, turning at omega_max while it moves;
   :func:`controllers.mapping.reversible_mapping`), the near-identity (look-ahead point) or the heading mapping.
   A robot whose view places a robot behind it nearer than ``blind_range * min(1, age / blind_after_s)`` (2 m and
   20 s: 1 m on an estimate 10 s old, 2 m from 20 s on) does not back up (:func:`blind_behind`): it turns to face
   its way, so that its camera sees what it approaches; an estimate nobody refreshed is the more wrong the older it
   is. At ``f8f2b4b`` two robots of random20-g5 seed 1 met at 0.42 m, one backing towards the other, each placing the
   other 1.3 m away on an estimate 134 s old (a searcher's wall slide had spoiled a pair fit): the rule was then 2 m
   beyond 60 s. On provisional estimates (``minik_v7``) random20-g4 seed 3 had robots 14 and 15 back into each other,
   each placing the other 0.46 m off through a 9-link chain 19 s old; with the reach growing with the age that
   episode passes at 0.66 m and every random-20 episode is contact-free (docs/benchmark.md).
   A robot stops when its centre is within ``tolerance`` of its target, and holds still while its own view realizes the
   goal with ``hold_margin`` -- or, where that view places some robot within ``look_range`` on an estimate older than
   ``look_after_s``, turns in place (``look_omega``) until it is seen again: a view can hold the goal on a stale
   estimate that is metres off (a searcher pushed at a wall, whose odometry then counted turns that did not move
   it), and then every view agrees, nobody replans, and only a new sighting can show it. Over a link it judges poor
   (``poor_link``), a robot parked at its target whose view does not hold the goal looks the same way (before
   December 2026 it stood still: at 5 s of link delay the leader of path5 pos4 replanned every 10 s for 560 s from
   views 43-115 s old, the parked robots seeing nobody new; it now realizes at 56.2 s). Over a good link it stands
   still: there the look cost random-20 21 s of its median time to realize (141.4 -> 162.6 s; random20-g2 seed 2
   161.0 -> 250.3 s, 194.3 s where the parked look did not count towards ``lost``). A robot that has looked for
   LOST_AFTER_TURNS full turns and seen nobody at all, or for CUT_OFF_AFTER_TURNS and seen only its own group (none of
   its fresh estimates reaches the anchor, robot 0, which does not say it is lost itself) as that group's lowest-indexed
   robot, is ``lost`` (latched while that lasts): ``discovery+planner`` then searches with it again
   (:mod:`controllers.discovery`). A plan that
   clears its constraints by less than the margin (a packed goal: the search found none with the full margin) is
   driven to with a smaller ``tolerance`` (:func:`fitted_drive`) and, for each pair whose targets the plan put closer
   than ``collision_distance + margin``, the barrier band moved in by what they lack (:func:`pair_bands`; every robot
   fits both from the broadcast targets; before ``pair_bands`` the whole team's band moved in to the plan's closest
   pair, and two robots with targets 4.2 m apart touched in passing on random20-g5): with the full drive the barrier
   held such robots off their targets, and the team replanned every ``replan_s`` without end. In every drive the
   forward speed is bounded too, so that the robot's centre, not only its look-ahead point, keeps the barrier's cap
   towards every neighbour ahead or behind (:func:`controllers.safety.centre_speed_limits`): the barrier caps the
   point's approach, and a robot whose point swings aside can still drive its body into the neighbour ahead
   (random20-g5 with the fitted band; holdout u12-g3 seed 101 with the full one, where a robot pinched between two
   neighbours pushed one for 7 s).
4. **Replan**: while some robot's status says its view does not realize the goal, the leader plans again from its
   current view when no robot that follows its plan reported progress for ``replan_s`` seconds (a deadlock), or
   ``settle_s`` seconds after every one arrived (the first plan of an on-board episode rests on the first, rough
   estimates of the discovery). Statuses of robots not heard within ``silence_s`` do not count.
5. **Give up** ("no configuration found"): at reset when :func:`minik_env.task.infeasibility` proves the goal
   unrealizable (a star with 6 or more leaves), or when the best plan's targets do not realize the goal at all
   (``Plan.violation >= margin``: a constraint is violated even without the margin). Every robot then outputs zero
   for the rest of the episode (driving to targets that violate the goal would push robots into each other) and
   nothing is planned again; ``infeasible`` is True and ``infeasible_reason`` says why; the others give up when
   they hear that their leader did. A plan that is not
   ``feasible`` only by missing the margin (the descent sometimes ends millimetres short of it on realizable goals)
   still realizes the goal and is driven to, as before.
"""

from __future__ import annotations

import dataclasses
import functools
import itertools
import math
import time
from dataclasses import dataclass

import numpy as np

from controllers.base import check_bool, check_int, check_number, register, to_action
from controllers.discovery import ANCHOR
from controllers.mapping import MAPPINGS, to_unicycle
from controllers.safety import PassHints, barrier_filter, centre_speed_limits
from minik_env.geometry import rotate
from minik_env.observation import ObservationView, unpack
from minik_env.spec import TeamSpec
from minik_env.task import infeasibility, satisfied_pairs, upper_pairs

# m^2, travels this close count as equal (the lowest permutation index wins); the float32 descents round a travel
# of several hundred m^2 by far more, so a near tie goes to whichever the rounding favours (deterministically)
TIE = 1e-6
# m: where even the best candidate misses the margin by more than the slack (a packed goal, such as random20-g5),
# a local-search move must lower the largest violation by this much; otherwise such a search went on for up to N
# rounds of sub-millimetre gains, far below the estimates' centimetres (replans of 1.7-2.3 s at N = 20 on board)
VIOLATION_STEP = 1e-3
MAX_EXHAUSTIVE = 8  # largest exhaustive_max: 8! = 40320 descents per plan
MAX_ITERATIONS = 100_000
SCREEN_FRACTION = 6  # local search: the screening descent runs iterations / SCREEN_FRACTION steps
POLISH_FRACTION = 2  # a winner that misses the margin: iterations / POLISH_FRACTION more steps without the pull
#: ``intent`` per robot: its target (x, y) in its ego frame, whether it has one, whether its view holds the goal
INTENT_SIZE = 4
# the status every robot broadcasts each step (then, from the leader, its plan: start (N, 2) and targets (N, 2))
READY, SATISFIED, FOLLOW_LEADER, FOLLOW_NUMBER, PROGRESS_STEP, ARRIVED_STEP, GAVE_UP, PLAN_NUMBER, LOST = range(9)
STATUS = 9
# the link as a robot hears it during the discovery (every robot broadcasts a status every step): no status at all
# in the first POOR_LINK_DELAY_S (a link that delays by more), or fewer than POOR_LINK_HEARD of the statuses sent
# since the first one arrived, counted over at least POOR_LINK_SAMPLE_S, is a poor link (see ``poor_link``)
POOR_LINK_DELAY_S = 3.0
POOR_LINK_HEARD = 0.25
POOR_LINK_SAMPLE_S = 2.0
LOST_AFTER_TURNS = 2  # full look turns that see nobody at all before a robot is ``lost``
# ... and that see only a group cut off from the anchor: a turn longer, so that an anchor that is lost itself (it
# sees nobody, and its group is the others) says so first, and that group waits as its beacons
CUT_OFF_AFTER_TURNS = LOST_AFTER_TURNS + 1


@dataclass(frozen=True)
class PlanConfig:
    """Target search: margin (m), descent ``iterations`` and ``step``, ``travel_weight`` of the pull towards the
    start, ``exhaustive_max`` (largest N for which every permutation is tried), ``perturbation`` of the chiral bend,
    and ``slack`` (m) added to the margin during the descent, so that the weak pull does not leave a pair short of it
    (over travels of several metres it still can: :func:`polish` descends such a winner further without the pull,
    and :func:`fitted_drive` drives what still misses it);
    ``screen_keep``: neighbours per local-search round that get the full descent after the screening one (None:
    every neighbour, no screening); ``polish``: a winner that misses the margin gets ``iterations /
    POLISH_FRACTION`` more steps of the descent without the pull (:func:`polish`); ``minimax``: the winner is moved
    rigidly (rotated and translated as a whole, which keeps every pair distance) to where its farthest robot travels
    least (:func:`minimax_placement`)."""

    margin: float = 0.4
    iterations: int = 600
    step: float = 0.05
    travel_weight: float = 0.02
    exhaustive_max: int = 6
    perturbation: float = 0.05
    slack: float = 0.1
    screen_keep: int | None = 8
    polish: bool = True
    minimax: bool = True


@dataclass(frozen=True)
class Plan:
    """A planned target configuration, in the frame of the positions it was planned from.

    permutation: ``(N,)`` the relabelling whose start won (robot r started at the place of robot permutation[r]);
    start, targets: ``(N, 2)``; travel: ``sum_r |targets_r - start_r|^2`` (m^2); violation: largest constraint
    violation at the margin (m, <= 0 when feasible); candidates: how many starts were descended.
    """

    permutation: np.ndarray
    start: np.ndarray
    targets: np.ndarray
    travel: float
    violation: float
    candidates: int

    @property
    def feasible(self) -> bool:
        return self.violation <= 0.0


@dataclass(frozen=True)
class DriveConfig:
    """Motion to the targets (see the class card of :class:`RelabelPlanner` for each field)."""

    v_max: float
    omega_max: float
    mapping: str
    look_ahead: float
    tolerance: float
    slow_radius: float
    safety_distance: float
    stop_distance: float
    bias: float


def violations(y: np.ndarray, A: np.ndarray, rho: float, collision_distance: float, margin: float) -> np.ndarray:
    """Largest violation of each configuration (m, <= 0 when all constraints hold with ``margin``).

    y: ``(B, N, 2)`` -> ``(B,)``. Constraints: ``d <= rho - margin`` (a_ij = 1), ``d >= rho + margin`` (a_ij = 0),
    ``d >= collision_distance + margin`` (all pairs).
    """
    i, j = upper_pairs(A.shape[0])
    d = np.linalg.norm(y[:, i] - y[:, j], axis=-1)  # (B, P)
    adjacent = A[i, j] == 1  # (P,)
    topology = np.where(adjacent, d - (rho - margin), (rho + margin) - d)
    return np.maximum(topology, collision_distance + margin - d).max(axis=1)


# the descents run in float32 over the N (N - 1) / 2 pairs: on the screening batch of N = 20 (190 neighbours) about
# 4x faster here than float64 over all N^2 ordered pairs; a plan's targets come out within 6e-5 m of the float64
# descent's (21 plans of the reference and random-7/10/20 suites, the same relabelling won in each), far inside the
# drive's tolerance (0.1 m)
DESCENT_DTYPE = np.float32


@functools.cache
def pair_incidence(n: int) -> tuple[np.ndarray, np.ndarray]:
    """``M`` ``(N, P)`` and ``M.T`` ``(P, N)``, both C-contiguous, read-only, ``DESCENT_DTYPE``: +1 at (i, p) and
    -1 at (j, p) for pair p = (i, j) of :func:`minik_env.task.upper_pairs`. ``x @ M`` gives every pair's difference
    ``x_i - x_j`` exactly (one nonzero product per side); ``f @ M.T`` sums the pair terms ``f_p`` into each robot,
    +f_p at i and -f_p at j."""
    i, j = upper_pairs(n)
    incidence = np.zeros((n, len(i)), dtype=DESCENT_DTYPE)
    incidence[i, np.arange(len(i))] = 1.0
    incidence[j, np.arange(len(i))] = -1.0
    spread = np.ascontiguousarray(incidence.T)
    incidence.setflags(write=False)
    spread.setflags(write=False)
    return incidence, spread


def descend(starts: np.ndarray, anchor: np.ndarray, A: np.ndarray, rho: float, collision_distance: float,
            config: PlanConfig) -> np.ndarray:
    """Gradient descent of ``sum_pairs hinge^2 + travel_weight sum_r |y_r - anchor_r|^2`` from each start.

    starts: ``(B, N, 2)``; anchor: ``(N, 2)``. Returns ``(B, N, 2)`` float64, computed in ``DESCENT_DTYPE`` about
    the anchor's centroid. The hinges use ``margin + slack``. The pair differences and the per-robot sums of the
    pair forces are BLAS products with :func:`pair_incidence`. A row descended alone gives the same bits in
    ``config.iterations`` steps as in k steps and then the rest from where they ended (its float32 offsets survive
    the float64 round trip); within a batch BLAS picks its kernels by the batch's size, so a row's last bits can
    depend on the rows beside it.
    """
    dtype = DESCENT_DTYPE
    margin = config.margin + config.slack
    n, batch = A.shape[0], len(starts)
    i, j = upper_pairs(n)
    pairs = len(i)  # P
    incidence, spread = pair_incidence(n)  # (N, P), (P, N)
    adjacent = A[i, j] == 1  # (P,)
    near_cap = np.where(adjacent, rho - margin, np.inf).astype(dtype)  # (P,) upper bound on d
    far_floor = np.where(adjacent, collision_distance + margin, rho + margin).astype(dtype)  # (P,) lower bound
    centre = np.asarray(anchor, dtype=float).mean(axis=0)  # (2,) float32 rounds offsets from it, not from 0
    y = np.ascontiguousarray((starts - centre).transpose(0, 2, 1), dtype=dtype)  # (B, 2, N): x row, then y row
    # y - step (grad + 2 travel_weight (y - anchor)) = keep y + pull - step grad
    keep = dtype(1.0 - 2.0 * config.step * config.travel_weight)
    pull = (2.0 * config.step * config.travel_weight * (anchor - centre).T).astype(dtype)  # (2, N)
    step = dtype(2.0 * config.step)  # d(hinge^2)/dd = 2 hinge
    diff = np.empty((batch, 2, pairs), dtype=dtype)  # (B, 2, P) y_i - y_j, then the pair forces
    dx, dy = diff[:, 0], diff[:, 1]
    d, weight, floor_gap = (np.empty((batch, pairs), dtype=dtype) for _ in range(3))  # (B, P) each
    grad = np.empty_like(y)  # (B, 2, N) step times the hinges' gradient
    rows, diff_rows, grad_rows = y.reshape(2 * batch, n), diff.reshape(2 * batch, pairs), grad.reshape(2 * batch, n)
    for _ in range(config.iterations):
        np.matmul(rows, incidence, out=diff_rows)
        np.multiply(dx, dx, out=d)  # d = sqrt(dx^2 + dy^2 + 1e-12), in place
        np.multiply(dy, dy, out=weight)
        d += weight
        d += dtype(1e-12)
        np.sqrt(d, out=d)
        # weight = (max(d - near_cap, 0) - max(far_floor - d, 0)) / d * 2 step, in that order
        np.subtract(d, near_cap, out=weight)
        np.maximum(weight, 0.0, out=weight)
        np.subtract(far_floor, d, out=floor_gap)
        np.maximum(floor_gap, 0.0, out=floor_gap)
        weight -= floor_gap
        weight /= d
        weight *= step
        diff *= weight[:, None, :]  # each pair's force, pulling on both ends
        np.matmul(diff_rows, spread, out=grad_rows)
        y *= keep
        y += pull
        y -= grad
    return np.ascontiguousarray(y.transpose(0, 2, 1)) + centre


def chiral_bend(b: np.ndarray) -> np.ndarray:
    """``R(90 deg)(b_r - c) |b_r - c| / s`` (c: centroid, s: RMS radius), ``(N, 2)`` -> ``(N, 2)``.

    Quadratic in the offset, so it bends a line into a curve; built from rotations only, so it turns with the frame.
    """
    offset = b - b.mean(axis=0)  # (N, 2)
    radius = np.linalg.norm(offset, axis=1, keepdims=True)  # (N, 1)
    scale = np.sqrt(np.mean(radius ** 2)) + 1e-9
    return np.stack([-offset[:, 1], offset[:, 0]], axis=1) * radius / scale


def plan_targets(A: np.ndarray, positions: np.ndarray, rho: float, collision_distance: float,
                 config: PlanConfig = PlanConfig()) -> Plan:
    """The least-travel target configuration realizing A (robot indices) with the margin, from ``positions`` (N, 2),
    placed by :func:`place` (the minimax rigid motion) where ``config.minimax``.

    Every permutation is a start for ``N <= config.exhaustive_max``; beyond, a local search moves from the identity
    to the best of its transposition neighbours until none improves (at most N rounds); each round ranks all
    neighbours after a short descent (``iterations / SCREEN_FRACTION`` steps: lexicographically by violation, then
    travel) and descends the ``config.screen_keep`` best (the current one among them) in full. Without a feasible
    candidate, the least-violating one is polished (:func:`polish`) and returned (``Plan.feasible`` False if it
    still misses the margin).
    """
    A = np.asarray(A, dtype=int)
    b = np.asarray(positions, dtype=float)
    n = len(b)
    bent = b + config.perturbation * chiral_bend(b)  # (N, 2)

    def scored(y: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Descended configurations (B, N, 2) with their violations and travels (B,)."""
        return y, violations(y, A, rho, collision_distance, config.margin), ((y - b) ** 2).sum(axis=(1, 2))

    def evaluate(perms: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return scored(descend(bent[perms], b, A, rho, collision_distance, config))

    def best(violation: np.ndarray, travel: np.ndarray) -> int:
        feasible = violation <= 0.0
        if not feasible.any():
            return int(np.argmin(violation))
        score = np.where(feasible, travel, np.inf)
        return int(np.flatnonzero(score <= score.min() + TIE)[0])

    def finished(plan: Plan) -> Plan:
        """The winner, polished and placed."""
        return place(polish(plan, A, rho, collision_distance, config), A, rho, collision_distance, config)

    if n <= config.exhaustive_max:
        perms = np.array(list(itertools.permutations(range(n))))  # (N!, N), identity first
        y, violation, travel = evaluate(perms)
        k = best(violation, travel)
        return finished(Plan(perms[k], b, y[k], float(travel[k]), float(violation[k]), len(perms)))

    # local search: every round screens all transposition neighbours with a short descent and descends the most
    # promising screen_keep in full (the current permutation always among them)
    short = dataclasses.replace(config, iterations=max(1, config.iterations // SCREEN_FRACTION))
    rest = dataclasses.replace(config, iterations=config.iterations - short.iterations)
    current = np.arange(n)
    swaps = list(itertools.combinations(range(n), 2))
    count = 0
    descended = None  # the current permutation's full descent (y, violation, travel), kept from the round it won
    for _ in range(n):
        perms = np.tile(current, (len(swaps) + 1, 1))  # (S + 1, N), the current permutation first
        for row, (p, q) in enumerate(swaps, start=1):
            perms[row, [p, q]] = perms[row, [q, p]]
        if config.screen_keep is not None and config.screen_keep < len(perms):
            y_short = descend(bent[perms[1:]], b, A, rho, collision_distance, short)  # (S, N, 2), the neighbours
            rank = np.lexsort((((y_short - b) ** 2).sum(axis=(1, 2)),
                               np.maximum(violations(y_short, A, rho, collision_distance, config.margin), 0.0)))
            keep = rank[:config.screen_keep - 1] + 1  # (K,) rows of perms that get the full descent
            # the full descent of a kept neighbour goes on from its screening descent (the same result to float32
            # rounding: see descend)
            kept = scored(descend(y_short[keep - 1], b, A, rho, collision_distance, rest))
        else:
            keep = np.arange(1, len(perms))
            kept = evaluate(perms[keep])
        # the current one's full descent is kept from the round it won (descended again in another batch, it would
        # differ in the last bits only)
        y, violation, travel = (np.concatenate(parts) for parts in zip(descended or evaluate(perms[:1]), kept))
        keep = np.concatenate([[0], keep])  # the current one always first
        count += len(perms)
        k = best(violation, travel)
        if violation[k] > config.slack and violation[0] - violation[k] < VIOLATION_STEP:
            k = 0  # a packed goal, and the best neighbour's gain is below what the estimates resolve: stay
        if keep[k] == 0:
            break
        current = perms[keep[k]]
        descended = y[k:k + 1], violation[k:k + 1], travel[k:k + 1]
    return finished(Plan(current, b, y[k], float(travel[k]), float(violation[k]), count))


def polish(plan: Plan, A: np.ndarray, rho: float, collision_distance: float, config: PlanConfig) -> Plan:
    """A plan that misses the margin, descended ``config.iterations // POLISH_FRACTION`` steps further without the
    pull towards the start (the hinges alone, which stop moving a robot once its constraints hold with ``margin +
    slack``).

    Over travels of several metres the weak pull holds pairs short of the margin at the descent's equilibrium (on
    the goals of random-10, random-15 and random-20 from the env's starts of their seeds, 47 of the 75 plans missed
    it, and 9 after the polish, for 4 % more travel). Kept only where it lowers the largest violation; a plan that
    clears the margin is returned as it is (the same bits)."""
    steps = config.iterations // POLISH_FRACTION
    if plan.feasible or not config.polish or steps == 0:
        return plan
    hinges = dataclasses.replace(config, iterations=steps, travel_weight=0.0)
    y = descend(plan.targets[None], plan.start, A, rho, collision_distance, hinges)  # (1, N, 2)
    violation = float(violations(y, A, rho, collision_distance, config.margin)[0])
    if not violation < plan.violation:
        return plan
    return dataclasses.replace(plan, targets=y[0], violation=violation,
                               travel=float(((y[0] - plan.start) ** 2).sum()))


def enclosing_circle(points: np.ndarray) -> tuple[np.ndarray, float]:
    """Centre ``(2,)`` and radius of the smallest circle that contains ``points`` ``(N, 2)`` (Welzl's incremental
    algorithm, points taken farthest from their centroid first, so that later ones rarely fall outside)."""
    p = np.asarray(points, dtype=float)
    p = p[np.argsort(-np.linalg.norm(p - p.mean(axis=0), axis=1), kind="stable")]
    eps = 1e-12

    def outside(q: np.ndarray, centre: np.ndarray, radius: float) -> bool:
        return float(np.hypot(*(q - centre))) > radius + eps

    centre, radius = p[0], 0.0
    for i in range(1, len(p)):
        if not outside(p[i], centre, radius):
            continue
        centre, radius = p[i], 0.0
        for j in range(i):
            if not outside(p[j], centre, radius):
                continue
            centre = (p[i] + p[j]) / 2
            radius = float(np.hypot(*(p[i] - centre)))
            for k in range(j):
                if outside(p[k], centre, radius):
                    centre, radius = circumcircle(p[i], p[j], p[k])
    return centre, radius


def circumcircle(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> tuple[np.ndarray, float]:
    """Centre and radius of the circle through three points ``(2,)``; of the farthest two as a diameter where they
    are collinear."""
    ab, ac = b - a, c - a
    det = 2.0 * (ab[0] * ac[1] - ab[1] * ac[0])
    if abs(det) < 1e-12:
        u, v = max(((a, b), (a, c), (b, c)), key=lambda uv: float(np.hypot(*(uv[0] - uv[1]))))
        return (u + v) / 2, float(np.hypot(*(u - v))) / 2
    offset = np.array([ac[1] * (ab @ ab) - ab[1] * (ac @ ac), ab[0] * (ac @ ac) - ac[0] * (ab @ ab)]) / det
    return a + offset, float(np.hypot(*offset))


MINIMAX_TURNS = (np.radians(np.arange(-180.0, 180.0, 5.0)), np.radians(np.arange(-5.0, 5.5, 0.5)),
                 np.radians(np.arange(-0.5, 0.55, 0.05)))  # rad: a coarse search of the angle, then two finer ones


def minimax_placement(targets: np.ndarray, start: np.ndarray) -> tuple[np.ndarray, float]:
    """The rigid motion of ``targets`` ``(N, 2)`` (a rotation about their centroid and a translation) after which the
    largest distance of a robot from its ``start`` ``(N, 2)`` to its target is least, and that distance (m).

    For a rotation R the best translation puts the targets' centroid at the centre of the smallest circle around
    the points ``start_r - R (targets_r - centroid)`` (:func:`enclosing_circle`), whose radius is the largest
    travel; the angle is searched on a 5 degree grid and refined twice (to 0.05 degrees). Pair distances do not
    change, so a plan's constraints hold as before; its travel is the farthest robot's, the time the team needs at
    full speed, where the least summed squared travel of the descent lets one robot go far so that many go less."""
    q = targets - targets.mean(axis=0)  # (N, 2)
    best_angle, best_centre, best_radius = 0.0, *enclosing_circle(start - q)
    for turns in MINIMAX_TURNS:
        for angle in best_angle + turns:
            centre, radius = enclosing_circle(start - rotate(angle, q))
            if radius < best_radius - 1e-12:
                best_angle, best_centre, best_radius = float(angle), centre, radius
    return best_centre + rotate(best_angle, q), best_radius


def place(plan: Plan, A: np.ndarray, rho: float, collision_distance: float, config: PlanConfig) -> Plan:
    """``plan`` moved by :func:`minimax_placement` where ``config.minimax`` and it shortens the farthest travel (its
    violation recomputed: the same to rounding); as it is otherwise."""
    if not config.minimax:
        return plan
    targets, farthest = minimax_placement(plan.targets, plan.start)
    if not farthest < np.linalg.norm(plan.targets - plan.start, axis=1).max():
        return plan
    return dataclasses.replace(plan, targets=targets, travel=float(((targets - plan.start) ** 2).sum()),
                               violation=float(violations(targets[None], A, rho, collision_distance,
                                                          config.margin)[0]))


def kabsch_angle(source: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Rotation angle that best maps centred ``source`` onto centred ``target`` (2-D Kabsch, no reflection).

    source, target: ``(..., N, 2)`` -> ``(...,)``.
    """
    s = source - source.mean(axis=-2, keepdims=True)
    t = target - target.mean(axis=-2, keepdims=True)
    cross = (s[..., 0] * t[..., 1] - s[..., 1] * t[..., 0]).sum(axis=-1)
    dot = (s * t).sum(axis=(-2, -1))
    return np.arctan2(cross, dot)


def realized_with(rel: np.ndarray, A: np.ndarray, rho: float, margin: float) -> np.ndarray:
    """Whether each view realizes the goal with ``margin`` (strict thresholds minus margin).

    rel: ``(M, N, 2)`` -> ``(M,)``.
    """
    i, j = upper_pairs(A.shape[0])
    d = np.linalg.norm(rel[:, i] - rel[:, j], axis=-1)  # (M, P)
    return satisfied_pairs(d, A, rho, margin).all(axis=1)


def fitted_drive(config: DriveConfig, targets: np.ndarray, A: np.ndarray, rho: float, collision_distance: float,
                 margin: float) -> DriveConfig:
    """The drive to ``targets`` (N, 2): ``config`` itself when they clear every constraint by ``margin``; for a plan
    that clears them by less (a packed goal, for which the search found none with the full margin), the stop
    ``tolerance`` shrinks in proportion to the clearance, so that a robot stopping short cannot undo it. The barrier's
    band is fitted pair by pair (:func:`pair_bands`)."""
    shortfall = float(violations(targets[None], A, rho, collision_distance, margin)[0])  # m, <= 0 when feasible
    if shortfall <= 0.0:
        return config
    return dataclasses.replace(config, tolerance=config.tolerance * max(margin - shortfall, 0.0) / margin)


def pair_bands(config: DriveConfig, targets: np.ndarray, collision_distance: float,
               margin: float) -> tuple[np.ndarray, np.ndarray]:
    """``(stop, safety)``, each ``(N, N)``: the barrier's band ``[stop_distance, safety_distance]`` for every pair of
    a plan's ``targets`` (N, 2), moved in by what that pair's targets lack of ``collision_distance + margin`` (never
    below ``collision_distance``), so that the barrier does not hold robots off targets the plan put closer (they
    would stall there and replan for ever); every other pair keeps the full band.

    Why pair by pair: with one band for the whole team, moved in to the plan's closest pair, two robots whose targets
    lie 4.2 m apart passed each other at a stop distance of 0.5 m on random20-g5 (seed 4), and estimates 0.1 m long
    let their bodies touch (0.42 m)."""
    gap = np.linalg.norm(targets[:, None] - targets[None], axis=2)  # (N, N), 0 on the diagonal
    shift = np.clip(collision_distance + margin - gap, 0.0, max(config.stop_distance - collision_distance, 0.0))
    return config.stop_distance - shift, config.safety_distance - shift


def pass_senses(start: np.ndarray, targets: np.ndarray) -> np.ndarray:
    """``(N, N)`` +1 or -1: the way each pair turns round each other between a plan's ``start`` and ``targets``
    (N, 2), the sign of the angle from ``b_j - b_i`` to ``y_j - y_i`` (+1 counter-clockwise, and where it is 0), for
    :func:`controllers.safety.barrier_filter`'s ``sense``.

    Why: on straight paths at one speed the gap vector of two robots sweeps that angle, so passing that way round
    follows the plan, while the pass-on-the-right rule turns every pair counter-clockwise and sends a pair whose plan
    turns it clockwise the long way (tree5 pos6: 228 deg round at half speed instead of 132 deg, 6 s without
    progress). Computed from the plan as broadcast (float32, as on the
    air), so that the two robots of a pair, each from its own copy, get the same sign: a sign read from their own
    estimates could differ near 0, and then they sidestep together.
    """
    b = np.asarray(start, dtype=np.float32).astype(np.float64)  # (N, 2)
    y = np.asarray(targets, dtype=np.float32).astype(np.float64)
    gap_start, gap_end = b[None] - b[:, None], y[None] - y[:, None]  # (N, N, 2): j's position minus i's
    # (N, N), symmetric bit for bit: (-a) x (-b) = a x b in floating point too
    cross = gap_start[..., 0] * gap_end[..., 1] - gap_start[..., 1] * gap_end[..., 0]
    return np.where(cross < 0.0, -1.0, 1.0)


def drive(target: np.ndarray, rel: np.ndarray, own: np.ndarray, config: DriveConfig,
          still: np.ndarray | None = None, sense: np.ndarray | None = None,
          band: tuple[np.ndarray, np.ndarray] | None = None,
          forward_only: np.ndarray | None = None) -> tuple[np.ndarray, ...]:
    """(v, omega, distance to target) of each robot from its target and its view, all in its ego frame: the
    barrier-filtered velocity towards the target, mapped to (v, omega), with v bounded so that the centre too
    approaches no neighbour faster than the barrier allows (:func:`controllers.safety.centre_speed_limits`).

    target: ``(M, 2)``; rel: ``(M, N, 2)`` every robot's position; own: ``(M,)`` own index; still: ``(M, N)`` the
    robots that stand still (parked at their targets), which the barrier passes on the nearer side; sense: ``(M, N)``
    the way round each other robot that moves (:func:`pass_senses`; None: on the right); band: ``(stop, safety)``,
    each ``(M, N)``, the barrier's band towards each robot (:func:`pair_bands`; None: the config's); forward_only:
    ``(M,)`` the robots that may not back up (:func:`blind_behind`; the reversible mapping only).
    """
    distance = np.linalg.norm(target, axis=1)  # (M,) of the centre: the margin of the plan is spent on centres
    u = target * (config.v_max / np.maximum(distance, config.slow_radius))[:, None]  # (M, 2) saturated at v_max

    stop, safety = (config.stop_distance, config.safety_distance) if band is None else band
    u, _ = barrier_filter(u, rel, own, config.v_max, safety, stop, config.bias, still=still, sense=sense)
    speed = np.linalg.norm(u, axis=1)
    u = u * np.minimum(1.0, config.v_max / np.maximum(speed, 1e-12))[:, None]

    v, omega = to_unicycle(config.mapping, u, config.v_max, config.omega_max, config.look_ahead, forward_only)
    # the barrier caps the look-ahead point's approach; a unicycle's centre moves along its heading only, so bound
    # its forward speed too, or a point that swings aside lets the body run into the neighbour ahead
    lo, hi = centre_speed_limits(rel, own, config.v_max, safety, stop)
    v = np.clip(v, lo, hi)
    arrived = distance < config.tolerance
    return np.where(arrived, 0.0, v), np.where(arrived, 0.0, omega), distance


def blind_behind(rel: np.ndarray, age: np.ndarray, placed: np.ndarray, after_s: float, reach: float) -> np.ndarray:
    """``(M,)`` whether each robot's view places a robot behind it (ego x < 0) nearer than that estimate's age allows:
    within ``reach * min(1, age / after_s)`` (m). Backing up, its camera faces away from what it may run into, and an
    estimate nobody refreshed is the more wrong the older it is (its chain's odometry drifts), so the older, the
    farther off a robot behind stops it backing. rel: ``(M, N, 2)`` everyone in each robot's ego frame; age:
    ``(M, N)`` s; placed: ``(M, N)`` bool, the robots its view places (a robot's own slot, at the origin, is never
    behind it); after_s: the age at which the full ``reach`` applies (inf: never)."""
    allowed = reach * np.minimum(1.0, age / after_s)  # (M, N) m
    behind = (rel[..., 0] < 0.0) & (np.hypot(rel[..., 0], rel[..., 1]) <= allowed)
    return (behind & placed).any(axis=-1)


@register("planner")
class RelabelPlanner:
    """Plan a least-travel target configuration over relabellings of the start, share it, drive to it.

    Arguments (lengths in m, times in s)
        margin: every target pair clears its threshold by this much: adjacent ``<= rho - margin``, non-adjacent
            ``>= rho + margin``, all ``>= collision_distance + margin``. Must leave room: ``2 margin < rho -
            collision_distance`` (checked at reset).
        iterations, step, travel_weight: the target descent (fixed iteration count, so planning is deterministic):
            steps, step size, weight of the pull of each robot's target towards its start.
        exhaustive_max: every permutation is a start up to this many robots (720 for 6), a local search beyond.
        perturbation: size of the chiral bend that breaks collinear starts (dimensionless, 0 turns it off).
        mapping: ``"reversible"`` (the default: forwards or backwards, whichever end of the robot faces the
            velocity towards the target, which it turns to at up to omega_max while it moves; a robot whose target
            lies behind it turns by at most pi/2 instead of pi: the reference suite's median time to realize fell
            from 30.1 s to 29.5 s), ``"near_identity"`` (the velocity towards the target drives the point
            ``look_ahead`` ahead of the robot; the centre still converges to the target: the default before
            December 2026) or ``"heading"`` (v = v_max cos(delta), omega = omega_max sin(delta), delta the
            direction of that velocity).
        look_ahead: look-ahead distance of the near-identity mapping.
        tolerance: a robot stops when its centre is this close to its target.
        slow_radius: full speed beyond this distance to the target, proportional inside.
        safety_distance, stop_distance: the collision filter acts on robots nearer than ``safety_distance``
            (centre to centre) and allows no approach at ``stop_distance``; ``0 < stop_distance < safety_distance``.
        bias: sideways push (fraction of v_max, to the right of a blocking robot) that breaks head-on deadlocks.
        hold_margin: a robot holds still while its own view realizes the goal with this margin.
        look_after_s, look_range, look_omega: a holding robot (or, over a poor link, one parked at its target) that
            places some robot within ``look_range`` (the camera's range) on an estimate older than ``look_after_s``
            turns in place at ``look_omega`` instead of standing still, until that robot is seen again (None: never
            look). Its centre stays put, so the goal's
            geometry is untouched; what it sees refreshes, or corrects, a view that may hold the goal only on a
            stale estimate (a searcher pushed at a wall whose odometry then drifted unseen).
        replan_s: replan when no robot got ``progress`` nearer its target for this long while some view does not
            realize the goal; None: never replan (neither for this nor for ``settle_s``).
        settle_s: replan when every robot has been at its target for this long while some view does not realize
            the goal.
        progress: the progress that counts (m).
        silence_s: a robot not heard for this long no longer leads (the next lowest index takes over); it should
            exceed the link's delay.
        blind_after_s, blind_range: a robot whose view places a robot behind it within ``blind_range * min(1, age /
            blind_after_s)`` of it (``age``: that estimate's) does not back up (the reversible mapping turns it to face
            its way, so that its camera sees what it approaches; None: it always may).
        minimax: move each plan's targets rigidly to where the farthest robot travels least
            (:func:`minimax_placement`; False: the descent's least summed squared travel, as before December 2026).
        v_max, omega_max: speed limits (m/s, rad/s); None takes the spec's. Actions are normalised by
            the spec's limits.

    Numbers must be finite (no bools); ``iterations`` at most 100_000, ``exhaustive_max`` at most 8 (8! starts).

    One instance drives one robot (the first agent it is called for; ``make_controller("planner")`` builds a
    :class:`~controllers.base.Team` of them). Reads at ``reset(spec)`` (a :class:`minik_env.spec.TeamSpec`): A, rho,
    collision_distance, the agents (robot index = position), v_max, omega_max, dt and the observation layout. At
    each call: its robot's own observation only (``minik_env.observation.unpack``: odometry pose in F^i(0),
    everyone's position in its ego frame, known flags, ages); between calls, ``inbox`` gets what its robot received
    on ``env.comm`` and ``outbox`` gives what it broadcasts (see the module card).

    State: ``agent``, ``step`` (calls so far), ``leader`` (the robot it follows or is), ``follow`` ((leader, plan
    number) of the plan it drives to), ``plan`` and ``plans`` (its latest :class:`Plan`, in its ego frame at
    planning time, and how many it made as leader), ``plan_seconds`` (the wall-clock seconds of each of them this
    episode), ``target`` ((2,) in its F^i(0), NaN before a plan), ``best_distance``, ``infeasible`` and
    ``infeasible_reason`` (it gave up: see step 5 of the module card), ``intent`` (after each call, float32
    ``(INTENT_SIZE,)``: its target (x, y) in its ego frame, 1 when it has a target, 1 when its view holds the goal;
    zeros while it has none: what a policy guided by the planner reads, see :mod:`controllers.ppo`), ``poor_link``
    (its judgement of the link, below). Until its first
    plan a robot outputs zero (with ``discovery+`` the wrapper turns the ones that still miss someone).

    ``reads_provisional`` (True while its link has lost no status and it does not judge it poor, below; ``lossy_link``
    latches once more statuses are missing than one step brings): with the env's ``provisional_lever`` (on by
    default since ``minik_v7``) it treats a robot that its observation places provisionally (known flag 0.5,
    ``ObservationView.provisional``) as placed: its robot is ready, plans and drives on such first guesses (tenths
    of a metre off; its targets keep the margin, and it replans after settling where a refined view does not realize
    the goal), and ``discovery+planner`` hands it over on them. A provisional slot keeps the age of a forming
    estimate, so one that no fresh fit of the pair backs is stale to the blind and look rules (it turns to face such
    a robot behind it, and looks round for a near one while it holds), and counts as fresh to the lost rule (it
    places the robot now). On the reference suite at noise 0.05 everyone is placed after 3.4 s instead of known
    after 6.0 s, and the median time to realize is 26.6 s instead of 28.7 s (docs/benchmark.md, "Provisional
    estimates"). Over a link that loses messages it waits for knowledge, as without them: there only trusted pair
    estimates are passed on, so the robots' provisional chains differ, and on path5 from pos8 at a drop of 0.1 the
    robots that placed everyone stood still while the others never placed them; with 90 % of the messages lost a
    team that drove on first guesses never came to know itself (docs/controllers.md). A link that only delays keeps
    them.

    ``discovery_min_time`` (0 s): what ``discovery+planner`` waits at least before a robot that knows every other
    hands over (:class:`controllers.discovery.Discovery`; the law's one full turn refines the first estimates, which
    the planner does not need: its targets clear every threshold by ``margin``, and it replans after settling where
    a refined view does not realize the goal). ``discovery_omega`` (pi/3 rad/s, the reference robots' omega_max):
    the rate it turns at, a full turn in 6 s; the law's pi/6 gives its first estimates 12 s of sightings from every
    direction before it moves on them, while the planner moves only once its robot knows every other and plans
    with a margin, so the faster turn shortens the discovery (on the reference suite everyone knows everyone after
    5.4 s instead of 6.5 s, and the anchored search's turns, which set the time at N >= 7, take half as long). Over
    the harshest links it costs: half the sightings per pass, and with 90 % of the messages lost or all of them 5 s
    late, 3 of the communication table's 520 episodes missed at that rate that realize at pi/6. So each robot
    judges the link by what it hears of the others' statuses (one per robot per step): ``poor_link`` turns True,
    for the episode, when no status arrived in the first ``POOR_LINK_DELAY_S`` (3 s: the link delays by more) or,
    over at least ``POOR_LINK_SAMPLE_S`` (2 s) since the first one, it heard fewer than ``POOR_LINK_HEARD`` (a
    quarter) of those sent; ``discovery+planner`` then turns that robot at ``discovery_poor_link_omega`` (pi/6)
    instead. On a link that loses at most half the messages or delays them at most 2 s nothing changes.
    """

    discovery_min_time = 0.0
    discovery_omega = math.pi / 3
    discovery_poor_link_omega = math.pi / 6
    intent_size = INTENT_SIZE

    def __init__(self, margin: float = 0.4, iterations: int = 600, step: float = 0.05, travel_weight: float = 0.02,
                 exhaustive_max: int = 6, perturbation: float = 0.05, mapping: str = "reversible",
                 look_ahead: float = 0.1, tolerance: float = 0.1, slow_radius: float = 0.3,
                 safety_distance: float = 1.0, stop_distance: float = 0.7, bias: float = 0.5,
                 hold_margin: float = 0.1, look_after_s: float | None = 10.0, look_range: float = 4.0,
                 look_omega: float = math.pi / 6, replan_s: float | None = 10.0, settle_s: float = 1.0,
                 progress: float = 0.05, silence_s: float = 10.0, minimax: bool = True,
                 blind_after_s: float | None = 20.0, blind_range: float = 2.0,
                 v_max: float | None = None, omega_max: float | None = None) -> None:
        if mapping not in MAPPINGS:
            raise ValueError(f"mapping must be one of {list(MAPPINGS)}, got {mapping!r}")
        # finite numbers only (margin=inf would plan nothing), no bools
        for name, value in (("margin", margin), ("perturbation", perturbation), ("bias", bias),
                            ("hold_margin", hold_margin), ("travel_weight", travel_weight)):
            check_number(name, value, low=0.0)
        for name, value in (("step", step), ("look_ahead", look_ahead), ("tolerance", tolerance),
                            ("slow_radius", slow_radius), ("stop_distance", stop_distance), ("progress", progress),
                            ("settle_s", settle_s), ("silence_s", silence_s), ("look_range", look_range),
                            ("look_omega", look_omega), ("blind_range", blind_range)):
            check_number(name, value, low=0.0, strict=True)
        for name, value, high in (("iterations", iterations, MAX_ITERATIONS), ("exhaustive_max", exhaustive_max,
                                                                              MAX_EXHAUSTIVE)):
            if check_int(name, value, low=1) > high:  # N! descents: 9! would take hours
                raise ValueError(f"{name} must be an integer in [1, {high}], got {value!r}")
        if check_number("safety_distance", safety_distance) <= stop_distance:
            raise ValueError(f"safety_distance must exceed stop_distance ({stop_distance}), got {safety_distance!r}")
        check_number("replan_s", replan_s, low=0.0, strict=True, none=True)
        check_number("look_after_s", look_after_s, low=0.0, strict=True, none=True)
        check_number("blind_after_s", blind_after_s, low=0.0, strict=True, none=True)
        for name, value in (("v_max", v_max), ("omega_max", omega_max)):
            check_number(name, value, low=0.0, strict=True, none=True)
        self.plan_config = PlanConfig(float(margin), iterations, float(step), float(travel_weight), exhaustive_max,
                                      float(perturbation), minimax=check_bool("minimax", minimax))
        self.mapping, self.look_ahead, self.tolerance = mapping, float(look_ahead), float(tolerance)
        self.slow_radius, self.bias = float(slow_radius), float(bias)
        self.safety_distance, self.stop_distance = float(safety_distance), float(stop_distance)
        self.hold_margin, self.progress = float(hold_margin), float(progress)
        self.look_after_s = None if look_after_s is None else float(look_after_s)
        self.look_range, self.look_omega = float(look_range), float(look_omega)
        self.blind_after_s = math.inf if blind_after_s is None else float(blind_after_s)
        self.blind_range = float(blind_range)
        self.replan_s = None if replan_s is None else float(replan_s)
        self.settle_s = float(settle_s)
        self.silence_s = float(silence_s)
        self.v_max, self.omega_max = v_max, omega_max

    def reset(self, spec: TeamSpec) -> None:
        self.plan_seconds: list[float] = []  # wall-clock seconds of each plan this episode (scripts/plan_times.py)
        self._A = spec.adjacency
        self._n = spec.n
        self._rho, self._collision = spec.rho, spec.collision_distance
        if not 2.0 * self.plan_config.margin < self._rho - self._collision:
            raise ValueError(f"margin {self.plan_config.margin} leaves no room between collision_distance "
                             f"{self._collision} and rho {self._rho}: need 2 margin < rho - collision_distance")
        self._index = spec.index
        self._layout = spec.layout
        self._dt = spec.dt
        self._env_v_max, self._env_omega_max = spec.v_max, spec.omega_max
        self._drive = DriveConfig(self._env_v_max if self.v_max is None else float(self.v_max),
                                  self._env_omega_max if self.omega_max is None else float(self.omega_max),
                                  self.mapping, self.look_ahead, self.tolerance, self.slow_radius,
                                  self.safety_distance, self.stop_distance, self.bias)
        self._replan_steps = None if self.replan_s is None else max(1, round(self.replan_s / spec.dt))
        self._settle_steps = max(1, round(self.settle_s / spec.dt))
        self._silence_steps = max(1, round(self.silence_s / spec.dt))
        self.agent: str | None = None  # the robot this instance drives: the first (and only) one it is called for
        self._me = -1
        self.step = 0  # calls so far: the robots' common clock (they start together)
        self.plan: Plan | None = None  # this robot's latest plan, when it led
        self.plans = 0  # plans it made (as leader)
        self.leader: int | None = None
        self.follow: tuple[int, int] | None = None  # (leader, plan number) of the plan it drives to
        self.target = np.full(2, np.nan)  # its target in its own F^i(0)
        self._plan_drive = self._drive  # the drive to the current target (fitted_drive)
        self._sense = np.ones(self._n)  # (N,) the way round each other robot on the current plan (pass_senses)
        self._band = (np.full(self._n, self._drive.stop_distance), np.full(self._n, self._drive.safety_distance))
        self.best_distance = math.inf
        self._status = np.zeros((self._n, STATUS))  # the latest status heard from each robot (its own: current)
        self._status[:, FOLLOW_LEADER] = -1.0
        self._status[:, ARRIVED_STEP] = -1.0
        self._heard = np.zeros(self._n, dtype=int)  # step each robot was last heard (0: the grace of the start)
        self._plans_heard: dict[int, tuple[int, np.ndarray, np.ndarray, int]] = {}  # j -> (number, b, y, step)
        self._statuses_heard = 0
        self._first_heard_step: int | None = None  # the step at which the first status arrived
        self.poor_link = False  # latched: see the class card
        self.lossy_link = False  # latched: it missed statuses (reads_provisional)
        self.lost = False  # latched while it sees nobody, or only a group cut off from the anchor: the class card
        self.looking = False  # this step: it turns in place to see again a robot its view places on a stale estimate
        self.pass_hints: PassHints | None = None  # this step's, while it has a target (a safety layer reads them)
        self._astray_since: int | None = None  # step since which it has looked, alone or cut off
        self._lost_cut_off = False  # why it is lost: cut off from the anchor (True) or alone
        self._outgoing: np.ndarray | None = None
        reason = infeasibility(self._A)  # cheap proof first: no plan is searched for a goal that has none
        self.infeasible = reason is not None
        self.infeasible_reason = None if reason is None else f"no configuration found: {reason}"
        self.intent: dict[str, np.ndarray] = {}

    # --- messages --------------------------------------------------------------------------------------------------
    @property
    def reads_provisional(self) -> bool:
        """Whether it plans and drives on provisional estimates now: while its link has lost no status and it does
        not judge it poor (see the class card)."""
        return not (getattr(self, "poor_link", False) or getattr(self, "lossy_link", False))

    def outbox(self) -> dict[str, np.ndarray]:
        return {} if self._outgoing is None else {self.agent: self._outgoing}

    def inbox(self, messages: dict[str, list]) -> None:
        for _, received in messages.items():
            if received and self._first_heard_step is None:
                self._first_heard_step = self.step
            self._statuses_heard += len(received)
            for sender, payload in received:
                j = self._index[sender]
                self._heard[j] = self.step
                self._status[j] = payload[:STATUS]
                if payload[PLAN_NUMBER] >= 0:
                    n = self._n
                    self._plans_heard[j] = (int(payload[PLAN_NUMBER]), payload[STATUS:STATUS + 2 * n].reshape(n, 2),
                                            payload[STATUS + 2 * n:STATUS + 4 * n].reshape(n, 2), self.step)

    # --- one step --------------------------------------------------------------------------------------------------
    def __call__(self, observations: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        if not observations:
            return {}
        if len(observations) > 1 or (self.agent is not None and self.agent not in observations):
            raise ValueError(f"a RelabelPlanner drives one robot ({self.agent or 'the first it is called for'}), "
                             f"got {sorted(observations)}; make_controller('planner') runs one per robot")
        (name, obs), = observations.items()
        if self.agent is None:
            self.agent, self._me = name, self._index[name]
            self._others = np.arange(self._n) != self._me  # (N,) every robot but this one
        self.step += 1
        me = self._me
        view = unpack(obs, self._layout, me)
        rel, odometry = view.rel, view.odometry  # (N, 2) everyone in its ego frame, (3,) own pose in F^i(0)
        if not self.poor_link:
            self.poor_link = self._judge_link()
        if not self.lossy_link:
            self.lossy_link = self._statuses_lost()
        placed = self._placed(view)
        ready = bool(placed.all())
        satisfied = bool(realized_with(rel[None], self._A, self._rho, self.hold_margin)[0]) and ready
        status = self._status[me]
        status[READY], status[SATISFIED] = ready, satisfied
        if not self.infeasible:
            self._lead_or_follow(rel, odometry, ready)
        action = np.zeros(2, dtype=np.float32)
        intent = np.zeros(INTENT_SIZE, dtype=np.float32)
        self.looking = False
        self.pass_hints = None
        if not self.infeasible and np.isfinite(self.target).all():
            target = rotate(-odometry[2], self.target - odometry[:2])  # own target, F^i(0) -> ego frame
            # robots whose statuses say they stand still: arrived at their targets, or holding the goal
            still = (self._status[:, ARRIVED_STEP] >= 0) | (self._status[:, SATISFIED] > 0)
            still[me] = False
            shift = np.where(self._others, self._drive.stop_distance - self._band[0], 0.0)  # (N,) its own: none
            self.pass_hints = PassHints(still, self._sense, shift)
            # never where blind_after_s is None (inf). A provisional placement carries the age of a forming
            # estimate: one no robot of the pair sees now is as unsure as a stale one
            forward_only = blind_behind(rel[None], view.age[None], placed[None], self.blind_after_s, self.blind_range)
            v, omega, distance = drive(target[None], rel[None], np.array([me]), self._plan_drive, still[None],
                                       self._sense[None], (self._band[0][None], self._band[1][None]), forward_only)
            if distance[0] < self.best_distance - self.progress:  # the broadcast progress
                self.best_distance = float(distance[0])
                status[PROGRESS_STEP] = self.step
            arrived = distance[0] < self._plan_drive.tolerance
            status[ARRIVED_STEP] = (status[ARRIVED_STEP] if status[ARRIVED_STEP] >= 0 else self.step) if arrived \
                else -1.0
            # held, or parked at its target over a poor link, where its view places a near robot on a stale
            # estimate: look round
            looking = self.looking = (satisfied or (arrived and self.poor_link)) and self._stale_nearby(view)
            if looking:  # turn in place to see again whom it holds the goal with, or whom the next plan moves
                action = to_action(np.zeros(1), np.full(1, self.look_omega), self._env_v_max,
                                   self._env_omega_max)[0]
            elif not satisfied:  # hold still while its own view realizes the goal
                action = to_action(v, omega, self._env_v_max, self._env_omega_max)[0]
            self._judge_lost(view, looking)
            intent = np.array([*target, 1.0, satisfied], dtype=np.float32)
        status[GAVE_UP], status[LOST] = self.infeasible, self.lost
        self.intent = {name: intent}
        self._compose(status)
        return {name: action}

    def _judge_link(self) -> bool:
        """Whether the statuses heard so far show a poor link (see the class card): none in the first
        ``POOR_LINK_DELAY_S``, or too few of those sent since the first arrived."""
        if self._n < 2:
            return False
        if self._first_heard_step is None:
            return self.step * self._dt >= POOR_LINK_DELAY_S
        # on a perfect link every inbox since the first that brought any (after call _first_heard_step) brings n - 1
        inboxes = self.step - self._first_heard_step
        if inboxes * self._dt < POOR_LINK_SAMPLE_S:
            return False
        return self._statuses_heard < POOR_LINK_HEARD * (self._n - 1) * inboxes

    def _statuses_lost(self) -> bool:
        """Whether more statuses than one step brings are missing since the first arrived (a link that loses
        messages; on a perfect or merely delayed one every inbox since then brings n - 1)."""
        if self._first_heard_step is None:
            return False
        return self._statuses_heard < (self._n - 1) * (self.step - self._first_heard_step)

    def _judge_lost(self, view: ObservationView, looking: bool) -> None:
        """``lost``: it has looked (turned in place where its view places a robot within ``look_range`` on a stale
        estimate) for LOST_AFTER_TURNS full turns and seen nobody at all (every other robot's estimate older than
        ``look_after_s``), or for CUT_OFF_AFTER_TURNS as the lowest-indexed robot of a group cut off from the anchor
        (the robots its view places on fresh estimates do not include robot ANCHOR, and the anchor, heard within
        ``silence_s``, does not say that it is lost itself): its view is wrong, not old. Latched while its cause
        lasts: a robot lost alone until it sees someone (as before the cut-off case: anywhere a3-g1 seed 530 found a
        robot of its own group, and kept searching for the anchor's for 800 s more when the latch waited for that), one
        cut off until a fresh chain reaches the anchor (or it sees nobody). Never on a link it judges poor
        (``poor_link``): there the ages show late and lost messages as much as what the camera saw (at a 5 s delay a
        robot of cycle5 layout 2 was lost, searched, and the goal was missed)."""
        if self.look_after_s is None or self.poor_link:
            self.lost, self._astray_since = False, None
            return
        if not (looking or self.lost):  # the usual step: nothing to judge
            self._astray_since = None
            return
        # (N,) the robots its view places on fresh estimates, itself included; a provisional placement is made of
        # the forming window's sightings (its slot's age is that of a forming estimate, or none)
        fresh = (view.age <= self.look_after_s) | view.provisional
        alone = not fresh[self._others].any()
        # a group whose fresh estimates do not reach the anchor (a team split for good, each group holding the goal
        # on stale estimates of the other): its lowest-indexed robot searches, the anchor's group waits as beacons
        anchor_lost = self._status[ANCHOR, LOST] and self.step - self._heard[ANCHOR] <= self._silence_steps
        cut_off = not fresh[ANCHOR] and self._me == int(np.flatnonzero(fresh)[0]) and not anchor_lost
        if self.lost:
            self.lost = alone or (self._lost_cut_off and cut_off)
            if not self.lost:
                self._astray_since = None
            return
        if not (alone or cut_off):
            self._astray_since = None
            return
        if self._astray_since is None:
            self._astray_since = self.step
        turns = (self.step - self._astray_since) * self._dt * self.look_omega / (2 * math.pi)
        if turns >= (LOST_AFTER_TURNS if alone else CUT_OFF_AFTER_TURNS):
            self.lost, self._lost_cut_off = True, not alone

    def _stale_nearby(self, view: ObservationView) -> bool:
        """Whether its view places a robot within ``look_range`` on an estimate older than ``look_after_s``."""
        if self.look_after_s is None:
            return False
        near = np.hypot(view.rel[:, 0], view.rel[:, 1]) <= self.look_range  # (N,), itself included (age 0)
        return bool((near & self._placed(view) & (view.age > self.look_after_s)).any())

    def _placed(self, view: ObservationView) -> np.ndarray:
        """``(N,)`` the robots its view places: known, or provisionally where it reads provisional estimates now."""
        return view.known | view.provisional if self.reads_provisional else view.known

    def _lead_or_follow(self, rel: np.ndarray, odometry: np.ndarray, ready: bool) -> None:
        """Elect the leader; the leader plans (and replans on a deadlock), the others adopt its latest plan."""
        me = self._me
        # robots heard within silence_s (all of them during the first silence_s): the ones whose statuses count
        fresh = self._fresh = (self.step - self._heard <= self._silence_steps) | (np.arange(self._n) == me)  # (N,)
        leader = int(np.flatnonzero(fresh)[0])
        if leader == me:  # another robot that plans does not hear this one: follow it rather than split the team
            planning = [j for j, (_, _, _, heard) in self._plans_heard.items()
                        if j != me and self.step - heard <= self._silence_steps]
            leader = min(planning) if planning else me
        self.leader = leader
        if self._status[leader, GAVE_UP] and leader != me:
            self.infeasible = True
            self.infeasible_reason = f"no configuration found: the planning robot ({leader}) gave up"
            return
        if leader == me:
            team_ready = ready and bool(self._status[fresh, READY].all())
            if team_ready and (self.plan is None or self.follow != (me, self.plans) or self._stalled()):
                self._replan(rel, odometry)
            return
        heard = self._plans_heard.get(leader)
        if heard is not None and ready and self.follow != (leader, heard[0]):
            number, start, targets, _ = heard
            angle = kabsch_angle(start, rel)  # the leader's ego frame at planning -> this robot's ego frame
            self._adopt(rotate(angle, targets[me] - start[me]), odometry, (leader, number), start, targets)

    def _stalled(self) -> bool:
        """A deadlock or a settled team that misses the goal, from the robots' latest statuses."""
        status = self._status[self._fresh]  # a silent robot's last status says nothing about now
        following = (status[:, FOLLOW_LEADER] == self._me) & (status[:, FOLLOW_NUMBER] == self.plans)
        if self._replan_steps is None or status[:, SATISFIED].all() or not following.all():
            return False
        if (status[:, ARRIVED_STEP] >= 0).all() and self.step - status[:, ARRIVED_STEP].max() >= self._settle_steps:
            return True
        return self.step - status[:, PROGRESS_STEP].max() >= self._replan_steps

    def _replan(self, rel: np.ndarray, odometry: np.ndarray) -> None:
        """Plan from this robot's view; its own target is its planned displacement."""
        began = time.perf_counter()
        self.plan = plan_targets(self._A, rel, self._rho, self._collision, self.plan_config)
        self.plan_seconds.append(time.perf_counter() - began)
        self.plans += 1
        # targets that miss only the margin still realize the goal: they are driven to, as ever (on realizable goals
        # the descent sometimes ends a few mm short of the margin); targets that miss the goal itself are not
        if self.plan.violation >= self.plan_config.margin:
            self.infeasible = True
            self.infeasible_reason = (
                f"no configuration found: the best of {self.plan.candidates} candidate targets misses the goal "
                f"constraints by {self.plan.violation - self.plan_config.margin:.3f} m (and the margin "
                f"{self.plan_config.margin:g} m by {self.plan.violation:.3f} m)")
            return
        me = self._me
        self._adopt(self.plan.targets[me] - self.plan.start[me], odometry, (me, self.plans), self.plan.start,
                    self.plan.targets)

    def _adopt(self, displacement: np.ndarray, odometry: np.ndarray, key: tuple[int, int], start: np.ndarray,
               targets: np.ndarray) -> None:
        """Drive to ``displacement`` (ego frame) from here, stored in F^i(0) so that it stays put as the robot moves,
        with the drive fitted to the plan's ``targets`` (N, 2) (:func:`fitted_drive`, :func:`pair_bands`) and its
        passes to the plan's ``start`` and ``targets`` (:func:`pass_senses`)."""
        self.target = rotate(odometry[2], displacement) + odometry[:2]
        self._plan_drive = fitted_drive(self._drive, targets, self._A, self._rho, self._collision,
                                        self.plan_config.margin)
        self._sense = pass_senses(start, targets)[self._me]
        stop, safety = pair_bands(self._drive, targets, self._collision, self.plan_config.margin)
        self._band = (stop[self._me], safety[self._me])  # (N,) each: towards every robot
        self.follow = key
        self.best_distance = math.inf
        status = self._status[self._me]
        status[FOLLOW_LEADER], status[FOLLOW_NUMBER] = key
        status[PROGRESS_STEP], status[ARRIVED_STEP] = self.step, -1.0

    def _compose(self, status: np.ndarray) -> None:
        """The broadcast of this step: the status, and the plan while this robot leads with one."""
        if self.leader == self._me and self.plan is not None and self.follow == (self._me, self.plans):
            status[PLAN_NUMBER] = self.plans
            self._outgoing = np.concatenate([status, self.plan.start.ravel(), self.plan.targets.ravel()])
        else:
            status[PLAN_NUMBER] = -1.0
            self._outgoing = status.copy()
