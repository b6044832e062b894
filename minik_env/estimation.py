"""Transformations between the robots' initial frames (the seed's pos_calculator) and robot-to-robot messages.

Card
----
- :class:`Message`: what robot s broadcasts at time t: its odometry pose in F^s(0) and the robots it saw, placed in
  F^s(0) (its odometry pose composed with the body-frame detection, seed eq. 2), with their headings if measured.
- :class:`MessageBus`: the channel: a robot gets its own messages at once, the others' after ``delay_steps``
  deliveries, each dropped with ``drop_rate`` independently per receiver.
- :class:`Weighting`: the detection noise model behind the least-squares weights (:meth:`Weighting.from_sensor`).
- :class:`FrameEstimator`: one robot's estimator. ``update(t, inbox)`` every step; ``transforms(root)`` gives
  T_ij = (theta_ij, d^i_j), F^j(0) into F^i(0), for every j with known flags and ages; ``positions(...)`` applies
  them to the latest received odometry (seed eq. 25).

Notation (seed section 3.3, docs/estimation.md): ``P^a = R(theta_ab) P^b + d^a_b``. A *correspondence* of the pair
(a, b) at time t is one point known in both frames: when a sees b, (P^a_b(t) seen by a, P^b_b(t) b's odometry); when b
sees a, (P^a_a(t) a's odometry, P^a_b... i.e. P^b_a(t) seen by b). Observations and odometry are matched on the
message time stamps, so delayed or dropped messages never pair a sighting with the wrong odometry.

Methods (``EstimatorConfig.method``)
- ``"seed"``: the seed's Method 1 (eq. 3-11), Method 2 (eq. 12-21) and completion through chains (eq. 22-24), with
  the reference implementation's bookkeeping: a sighting is stored only if it moved more than ``min_displacement``
  from the last stored one, the two newest stored sightings are used, stored data expire after ``window_s``,
  Method 2 overwrites Method 1, completion fills a missing transform from the first chain found and never revises it.
- ``"lsq"``: every correspondence of a pair in the window enters a weighted closed-form 2-D rigid alignment
  (weights 1/sigma(r)^2, sigma growing with the detection range r), measured headings add rotation constraints,
  outliers are rejected and the fit repeated; each pair keeps an uncertainty (centroid and rotation variances), and
  chains follow the most certain path (Dijkstra on the summed variances at ``Weighting.rank_lever``, vectorised over
  the roots) through the *trusted* pairs: those whose variance at the gate's ``Weighting.lever_arm`` has once been
  at most ``Weighting.trusted_variance()`` (a first far sighting is not yet knowledge). A new fit that places its
  data more than ``_FALSIFIED_SIGMAS`` (5) standard deviations from where the pair's estimate places them shows that
  a robot of the pair moved unseen (a wall slide under encoder odometry): it replaces the estimate however certain
  that was, and the other estimates of both robots age by the jump (their centroid variance grows by its square).

Lossy links: every message also carries the sender's trusted estimates of its own pairs (:class:`PairFits`), which a
receiver adopts where they are more certain than its own (both grown with age) or its own is not trusted; with a
drop rate p a robot outside a pair then needs one of the pair's messages (rate 1 - p), not a sighting and the
matching odometry record (rate (1 - p)^2); and until a pair is trusted it keeps ``window_s / (1 - p)`` of
correspondences (:func:`forming_window`), as many as ``window_s`` gives on a perfect link. On a perfect link
nothing changes: every robot has every message.

Cost: each update matches the new sightings (Python, a few per robot); the least-squares fit runs only for pairs
with new correspondences (untrusted pairs at once, trusted ones at most every ``resolve_interval``), all such pairs in
one vectorised pass (``np.bincount`` over pair ids); chains are recomputed only after a fit or an adoption.
Measured figures are in docs/estimation.md.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from minik_env.config import ESTIMATORS, EstimatorConfig, SensorConfig
from minik_env.geometry import apply, compose, invert, rotate, wrap_angle

_TIME_QUANTUM = 1e-6  # s; message times are matched on this grid
_RAYLEIGH_MEDIAN = math.sqrt(2.0 * math.log(2.0))  # median of |r| / sigma for a 2-D gaussian residual
_NORMAL_MAD = 0.6744897501960817  # median of |e| / sigma for a 1-D gaussian residual
_OUTLIER_SCALE = 3.0  # a residual is an outlier past 3 robust scales ...
_OUTLIER_FLOOR = 3.0  # ... and past 3 nominal sigmas
# m: the trusted variance is never below (7 cm)^2. A quiet sensor's heading noise (0.19 rad, calibrated) would
# otherwise keep its pairs untrusted for a turn or more; with 7 cm the median completed-position error of
# scripts/estimate_health.py stays under 0.1 m on every step the team sees itself
_TRUST_FLOOR = 0.07
# m: Weighting.lever_arm of the env's weightings (Weighting.from_sensor reads it at each call;
# scripts/estimator_knobs.py sets it for experiments). A smaller lever trusts pairs sooner: 1.5 m made everyone known
# at noise 0.05 as soon as at 0.01, and broke the 0.1 m median error target at N = 3 (docs/benchmark.md, trust gate)
_LEVER_ARM = 3.0
# m: Weighting.rank_lever. Fits are ranked (which of a pair's fits is kept, which of the others' is adopted, which
# chain is followed) by their error at a point this far from their data: a team spread over the arena places robots
# 10 m from a pair's data, where a fit's rotation error of 0.026 rad is 0.26 m (random-7, reset(seed=1), whose
# chains followed such a fit at the gate's 3 m and went 0.3 m wrong; docs/estimation.md)
_RANK_LEVER = 10.0
# m: a robot that stays within this of where it stood (odometry) has stayed put, for EstimatorConfig.still_window_s
_STILL_RADIUS = 0.05
# a new fit falsifies a pair's old estimate when it places its data centroid farther from the old estimate's
# placement than this many standard deviations of the two (the old at the rank lever, grown with age)
_FALSIFIED_SIGMAS = 5.0


def _time_key(t: float) -> int:
    return round(t / _TIME_QUANTUM)


@dataclass(frozen=True, eq=False)
class Message:
    """One robot's broadcast of one step (the seed's odometry and detection topics in one record)."""

    sender: int
    time: float
    odometry: np.ndarray  # (3,) x, y, theta of the sender in its own F^s(0)
    observed: np.ndarray  # (K,) int, indices of the robots seen
    positions: np.ndarray  # (K, 2) their centres in F^s(0)
    headings: np.ndarray  # (K,) their headings in F^s(0), NaN where not measured
    fits: PairFits | None = None  # on a lossy link: the sender's trusted estimates of its own pairs

    @classmethod
    def from_detections(cls, sender: int, time: float, odometry: np.ndarray, seen: np.ndarray, rel: np.ndarray,
                        heading: np.ndarray | None = None) -> Message:
        """Build a message from one observer's row of a DetectionBatch.

        odometry ``(3,)`` in F^s(0); seen ``(N,)`` bool; rel ``(N, 2)`` centres in the sender's body frame;
        heading ``(N,)`` headings relative to the sender's, or None if not measured.
        """
        (message,) = cls.from_batch(time, np.asarray(odometry)[None], np.asarray(seen)[None], np.asarray(rel)[None],
                                    None if heading is None else np.asarray(heading)[None], senders=[sender])
        return message

    @classmethod
    def from_batch(cls, time: float, odometry: np.ndarray, seen: np.ndarray, rel: np.ndarray,
                   heading: np.ndarray | None = None, senders: list[int] | None = None,
                   fits: list[PairFits | None] | None = None) -> list[Message]:
        """:meth:`from_detections` for S observers at once: odometry ``(S, 3)``, seen ``(S, N)``, rel ``(S, N, 2)``,
        heading ``(S, N)`` or None; senders: their indices (default 0..S-1); fits: each one's
        :meth:`FrameEstimator.shared_fits`, or None. One array pass for all of them."""
        odometry = np.array(odometry, dtype=float)  # (S, 3)
        positions = apply((odometry[:, 2, None], odometry[:, None, :2]), np.asarray(rel, dtype=float))  # seed eq. 2
        headings = (np.full(np.shape(seen), np.nan) if heading is None
                    else wrap_angle(odometry[:, 2, None] + np.asarray(heading, dtype=float)))  # (S, N)
        senders = range(len(odometry)) if senders is None else senders
        messages = []
        for row, sender in enumerate(senders):
            idx = np.flatnonzero(seen[row])
            messages.append(cls(int(sender), float(time), odometry[row], idx, positions[row, idx],
                                headings[row, idx], None if fits is None else fits[row]))
        return messages


@dataclass(frozen=True, eq=False)
class PairFits:
    """Trusted pair estimates T_ab (F pairs, a < b) as a robot passes them on: ``a``, ``b`` ``(F,)`` int, theta
    ``(F,)``, d ``(F, 2)``, the variances of their data centroid ``(F,)`` (m^2, per axis) and of their
    rotation ``(F,)`` (rad^2), and the times of their newest data ``(F,)`` (s)."""

    a: np.ndarray
    b: np.ndarray
    theta: np.ndarray
    d: np.ndarray
    var_centroid: np.ndarray
    var_rotation: np.ndarray
    updated: np.ndarray

    def __post_init__(self) -> None:
        a, b = np.asarray(self.a), np.asarray(self.b)
        if a.shape != b.shape or a.ndim != 1 or np.any(a >= b) or np.any(a < 0):
            raise ValueError(f"PairFits needs pairs a < b of non-negative indices, got a={a.tolist()}, "
                             f"b={b.tolist()}")
        for array in (self.a, self.b, self.theta, self.d, self.var_centroid, self.var_rotation, self.updated):
            array.setflags(write=False)  # one message reaches many receivers: none may change it

    @classmethod
    def concatenate(cls, fits: list[PairFits]) -> PairFits:
        """The fits of several messages as one, in message order."""
        return cls(*(np.concatenate([getattr(f, name) for f in fits])
                     for name in ("a", "b", "theta", "d", "var_centroid", "var_rotation", "updated")))


class MessageBus:
    """Broadcast channel between n robots.

    ``post`` messages during a step, then ``deliver()`` once per step: receiver r gets its own messages of this step
    and the others' posted ``delay_steps`` deliveries ago, each of those dropped with probability ``drop_rate``
    independently per receiver (decided at posting, from ``rng``).
    """

    def __init__(self, n: int, delay_steps: int = 0, drop_rate: float = 0.0,
                 rng: np.random.Generator | None = None) -> None:
        if not (isinstance(delay_steps, int) and delay_steps >= 0):
            raise ValueError(f"delay_steps must be an integer >= 0, got {delay_steps!r}")
        if not 0.0 <= drop_rate < 1.0:
            raise ValueError(f"drop_rate must be in [0, 1), got {drop_rate!r}")
        if drop_rate > 0.0 and rng is None:
            raise ValueError("a lossy MessageBus needs an rng")
        self.n, self.delay_steps, self.drop_rate, self._rng = n, delay_steps, drop_rate, rng
        self._own: list[list[Message]] = [[] for _ in range(n)]
        self._posted: list[Message] = []  # perfect bus: this step's messages, in posting order
        # _queue[k][r]: messages for receiver r due at the k-th next delivery
        self._queue: deque[list[list[Message]]] = deque([[] for _ in range(n)] for _ in range(delay_steps + 1))

    @property
    def perfect(self) -> bool:
        """True when every robot receives every message at once (delay 0, no drops)."""
        return self.delay_steps == 0 and self.drop_rate == 0.0

    def post(self, msg: Message) -> None:
        self._own[msg.sender].append(msg)
        if self.perfect:  # everyone gets it at the next delivery: one list, split per receiver there
            self._posted.append(msg)
            return
        latest = self._queue[-1]
        for r in range(self.n):
            if r != msg.sender and (self.drop_rate == 0.0 or self._rng.random() >= self.drop_rate):
                latest[r].append(msg)

    def deliver(self) -> list[list[Message]]:
        """Per receiver, the messages it gets now: its own first, then the others' in posting order."""
        if self.perfect:
            posted, self._posted = self._posted, []
            inboxes = [own + [m for m in posted if m.sender != r] for r, own in enumerate(self._own)]
        else:
            due = self._queue.popleft()
            self._queue.append([[] for _ in range(self.n)])
            inboxes = [own + others for own, others in zip(self._own, due)]
        self._own = [[] for _ in range(self.n)]
        return inboxes


@dataclass(frozen=True)
class Weighting:
    """Noise model of the detections, for the least-squares weights.

    A detected position at range r has per-axis std ``sigma0 + sigma1 r + sigma2 r^2`` (m); a detected heading has
    std ``heading_sigma`` (rad), or headings are ignored when it is None. A fit's uncertainty is the variance of its
    data centroid and that of its rotation; a lever turns the two into the position variance of a point that far
    from the data, ``var_centroid + lever^2 var_rotation`` (:meth:`variance`). ``lever_arm`` (m) is the trust gate's
    lever (below); ``rank_lever`` (m) ranks the fits: a pair's new fit replaces its estimate only if its ranked
    variance is at most the old one's grown with age, an adopted fit must beat the own one the same way, and chains
    minimise the sum of the grown ranked variances. ``drift_rate`` (m^2/s) and ``heading_drift_rate`` (rad^2/s) are
    how fast a fit's position and rotation variances grow with its age (odometry drift); the ranked variance grows
    by :meth:`aging_rate`. ``heading_drift_rate`` is 0 unless the odometry is noisy (:func:`heading_drift_rate`).
    The rank lever is longer than the gate's because a team spread over the arena places robots that far from a
    pair's data, so a chain should follow the fits with the surest rotation.

    ``trust_sightings``: a pair enters the chains (its robots become known to each other) only once its variance at
    ``lever_arm`` is at most that of the mean position of this many sightings at 1 m, ``sigma(1 m)^2 /
    trust_sightings``, or ``(0.07 m)^2`` if that is larger (:meth:`trusted_variance`): a first sighting at 4 m, off
    by tenths of a metre, is not reported as knowledge, and the gate scales with the noise model. None trusts every
    fit (the behaviour before December 2026), as does a weighting without headings.
    """

    sigma0: float = 0.01
    sigma1: float = 0.02
    sigma2: float = 0.0
    heading_sigma: float | None = 0.05
    lever_arm: float = _LEVER_ARM
    rank_lever: float = _RANK_LEVER
    drift_rate: float = 1e-5
    heading_drift_rate: float = 0.0
    trust_sightings: float | None = 2.0

    def __post_init__(self) -> None:
        for name, positive, bound in (("lever_arm", True, "of metres > 0"), ("rank_lever", True, "of metres > 0"),
                                      ("drift_rate", False, ">= 0"), ("heading_drift_rate", False, ">= 0")):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not (
                    math.isfinite(value) and (value > 0 if positive else value >= 0)):
                raise ValueError(f"{name} must be a finite number {bound}, got {value!r}")
        if self.trust_sightings is not None and (isinstance(self.trust_sightings, bool) or not isinstance(
                self.trust_sightings, (int, float)) or not math.isfinite(self.trust_sightings)
                or self.trust_sightings <= 0):
            raise ValueError(f"trust_sightings must be None or a finite number > 0, got {self.trust_sightings!r}")

    def trusted_variance(self) -> float:
        """Variance (m^2) at or below which a pair's fit is trusted: ``sigma(1 m)^2 / trust_sightings``, at least
        ``(0.07 m)^2``; inf (no
        gate) when ``trust_sightings`` is None, or without headings (``heading_sigma=None``: a fit from positions
        alone is only made once its points spread by ``min_displacement``, its own gate)."""
        if self.trust_sightings is None or self.heading_sigma is None:
            return math.inf
        return max(float(self.position_sigma(1.0)) ** 2 / self.trust_sightings, _TRUST_FLOOR**2)

    @classmethod
    def from_sensor(cls, config: SensorConfig, use_headings: bool = True, heading_drift: float = 0.0) -> Weighting:
        """The weighting matching a sensor config's noise model (floors keep every weight finite); heading_drift:
        its ``heading_drift_rate`` (rad^2/s, :func:`heading_drift_rate` of the odometry's noise).

        The heading noise of a marker's normal also moves the centre derived from it by about
        ``marker_offset * heading_noise``, which sets the floor of sigma0.
        """
        level = config.noise_level
        sigma0, sigma1, sigma2 = max(0.005, config.camera.marker_offset * config.heading_noise), 0.0, 0.0
        if config.noise_model == "gaussian_relative":
            sigma1 = level
        elif config.noise_model == "uniform":
            sigma0 = math.hypot(sigma0, level / math.sqrt(3.0))  # std of U(-a, a)
        elif config.noise_model == "stereo":
            sigma2 = level / (config.camera.fx * config.camera.stereo_baseline)  # depth error ~ r^2 / (f b)
        heading = max(config.heading_noise, 0.005) if use_headings else None
        return cls(sigma0, sigma1, sigma2, heading, lever_arm=_LEVER_ARM, rank_lever=_RANK_LEVER,
                   heading_drift_rate=heading_drift)

    def position_sigma(self, distance: np.ndarray) -> np.ndarray:
        return self.sigma0 + distance * (self.sigma1 + self.sigma2 * distance)

    @staticmethod
    def variance(var_centroid: np.ndarray, var_rotation: np.ndarray, lever: float) -> np.ndarray:
        """Position variance (m^2) of a point ``lever`` metres from a fit's data."""
        return var_centroid + lever**2 * var_rotation

    def ranked(self, var_centroid: np.ndarray, var_rotation: np.ndarray) -> np.ndarray:
        """The variance that ranks fits: at ``rank_lever``."""
        return self.variance(var_centroid, var_rotation, self.rank_lever)

    def aging_rate(self) -> float:
        """m^2/s: how fast a fit's ranked variance grows with its age."""
        return float(self.variance(self.drift_rate, self.heading_drift_rate, self.rank_lever))


def heading_drift_rate(odometry_noise: float, omega_max: float, dt: float) -> float:
    """rad^2/s: how fast the relative heading of two robots' odometry frames drifts under the multiplicative
    odometry noise of :mod:`minik_env.odometry` (each step scales omega by ``1 + noise N(0, 1)``, so a robot turning
    at omega gains ``(noise omega dt)^2`` of heading variance per step): ``2 noise^2 omega_max^2 dt`` for a pair,
    at the turn rate's bound."""
    return 2.0 * odometry_noise**2 * omega_max**2 * dt


@dataclass(frozen=True)
class _Correspondences:
    """Sightings matched with the odometry of the robot seen, at the sighting's time stamp (K rows)."""

    time: np.ndarray  # (K,)
    observer: np.ndarray  # (K,) int, a
    observed: np.ndarray  # (K,) int, b
    seen: np.ndarray  # (K, 2) P^a_b(t), seen by a, in F^a(0)
    odometry: np.ndarray  # (K, 2) P^b_b(t), b's odometry in F^b(0)
    rotation: np.ndarray  # (K,) theta_ab from the headings (a's measured heading of b minus b's own), NaN if none
    distance: np.ndarray  # (K,) range of the sighting, m


class FrameEstimator:
    """One robot's estimate of the transformations between all robots' initial frames.

    Every robot runs one on what it receives; it estimates every pair (a, b), then expresses all robots in a root
    frame (its own by default). With a perfect bus all robots receive the same messages, so one estimator fed one
    inbox serves every root exactly as N estimators would (``transforms(root=i)``).
    """

    def __init__(self, index: int, n: int, config: EstimatorConfig, weighting: Weighting | None = None,
                 resolve_interval: float = 0.5, all_roots: bool = False, teams: int = 1) -> None:
        """weighting: noise model of the least-squares fit (default ``Weighting()``); resolve_interval (s): a known
        pair with new data is re-fit at most this often (lsq; 0: every update); all_roots: the estimator serves every
        robot (``transforms(root)`` for each), so the lsq chains are computed for all roots at once; teams (lsq): K
        independent teams of ``M = n / K`` robots (team k: robots ``k M .. k M + M - 1``), the copies of a batched env
        that one estimator serves. No sighting may join two teams; pairs, chains and chain costs are per team, so
        that every team's estimates are those of an estimator of its robots alone, and :meth:`transforms` and
        :meth:`positions_of_roots` give a root's own team, ``M`` columns; :meth:`forget_team` starts a team afresh."""
        if config.method not in ESTIMATORS:
            raise ValueError(f"method must be one of {list(ESTIMATORS)}, got {config.method!r}")
        if not (type(teams) is int and teams >= 1 and n % teams == 0):
            raise ValueError(f"teams must be an integer >= 1 that divides n = {n}, got {teams!r}")
        if teams > 1 and config.method != "lsq":
            raise ValueError(f"teams need the lsq estimator, got method {config.method!r}")
        self.team_size = n // teams
        self.index, self.n, self.config = index, n, config
        self._solver = _SeedSolver(n, config) if config.method == "seed" else (
            _LsqSolver(n, config, weighting or Weighting(), resolve_interval, all_roots, teams))
        self._t = 0.0
        self._clock = np.zeros(teams)  # (K,) each team's time of its last update (teams may run on own clocks)
        self._odometry: list[dict[int, np.ndarray]] = [{} for _ in range(n)]  # per sender: time key -> (3,) pose
        self._latest = np.zeros((n, 3))  # latest received odometry of every robot
        self._latest_time = np.full(n, -np.inf)
        self._pending: list[tuple] = []  # sightings waiting for the odometry of the robot seen
        self._still_at = np.full((n, 2), np.nan)  # where each robot has stayed (odometry), NaN before its first
        self._still_since = np.full(n, np.inf)  # since when it has stayed within _STILL_RADIUS of it

    @property
    def time(self) -> float:
        """Time of the last update (with teams on their own clocks, the latest of them)."""
        return self._t

    def update(self, t: float, inbox: list[Message]) -> None:
        """Take one step's messages (any order, possibly delayed or incomplete) and re-estimate."""
        self._t = float(t)
        self._clock[:] = self._t
        for msg in inbox:
            key = _time_key(msg.time)
            self._odometry[msg.sender][key] = msg.odometry
            if msg.time > self._latest_time[msg.sender]:
                self._latest[msg.sender], self._latest_time[msg.sender] = msg.odometry, msg.time
            ranges = np.hypot(*(msg.positions - msg.odometry[:2]).T).tolist()  # (K,)
            for k, observed in enumerate(msg.observed.tolist()):
                if observed != msg.sender:
                    self._pending.append((key, msg.time, msg.sender, observed, msg.positions[k],
                                          float(msg.headings[k]), ranges[k]))
        shared = [msg.fits for msg in inbox if msg.fits is not None and msg.sender != self.index]
        if shared:  # the others' trusted pair estimates, all of this step's at once
            self._solver.adopt(self._t, PairFits.concatenate(shared))
        cutoff = self._t - self.config.window_s
        matched = self._match(cutoff)
        cutoff_key = _time_key(cutoff)
        for log in self._odometry:  # keys arrive in time order per sender
            while log and next(iter(log)) < cutoff_key:
                del log[next(iter(log))]
        self._track_stillness()
        self._solver.update(self._t, matched, self._still_since)

    def update_perfect(self, t: float, odometry: np.ndarray, seen: np.ndarray, rel: np.ndarray,
                       heading: np.ndarray | None = None) -> None:
        """:meth:`update` with every robot's message of this step, on a perfect bus, as arrays: odometry ``(N, 3)``
        (each robot in its own F^i(0)), seen ``(N, N)`` bool, rel ``(N, N, 2)`` body-frame centres and heading
        ``(N, N)`` relative headings of a :class:`~minik_env.sensing.DetectionBatch` (None: not measured). With
        teams, t may be each team's own time ``(K,)`` (a batched env's episode times): every team's estimates are
        then those of an estimator of its robots alone fed at those times.

        The same estimates as posting ``Message.from_batch(t, odometry, seen, rel, heading)`` on a perfect
        :class:`MessageBus` and calling :meth:`update` with the inbox, without the per-message and per-sighting
        Python: on a perfect bus every sighting meets the odometry of the robot seen in the same step, so all of
        them are matched at once. An estimator is fed by one of the two methods for its whole life (this one keeps
        no odometry log for late messages).
        """
        a, b = np.nonzero(seen & ~np.eye(self.n, dtype=bool))  # (S,) observer, observed; in (observer, observed) order
        if self.team_size < self.n and np.any(a // self.team_size != b // self.team_size):
            k = np.flatnonzero(a // self.team_size != b // self.team_size)[0]
            raise ValueError(f"robot {a[k]} sees robot {b[k]} of another team (teams of {self.team_size} robots); "
                             f"teams never see one another")
        clock = np.broadcast_to(np.asarray(t, dtype=float), self._clock.shape)  # (K,)
        self._clock[:], self._t = clock, float(clock.max())
        odometry = np.asarray(odometry, dtype=float)  # (N, 3)
        at = np.repeat(clock, self.team_size)  # (N,) each robot's time: its team's
        self._latest[:], self._latest_time[:] = odometry, at
        matched = None
        if a.size:
            positions = apply((odometry[a, 2], odometry[a, :2]), np.asarray(rel, dtype=float)[a, b])  # seed eq. 2
            measured = (np.full(a.size, np.nan) if heading is None
                        else wrap_angle(odometry[a, 2] + np.asarray(heading, dtype=float)[a, b]))  # in F^a(0)
            matched = _Correspondences(at[a], a, b, positions, odometry[b, :2], wrap_angle(measured - odometry[b, 2]),
                                       np.hypot(*(positions - odometry[a, :2]).T))
        self._track_stillness()
        self._solver.update(clock if clock.size > 1 else self._t, matched, self._still_since)

    def _track_stillness(self) -> None:
        """A robot whose latest odometry lies beyond _STILL_RADIUS of where it stayed has moved: it stays there from
        that odometry's time on. Only where ``still_window_s`` is on (the solver reads no stillness otherwise)."""
        if not self.config.still_window_s:
            return
        moved = ~(np.hypot(*(self._latest[:, :2] - self._still_at).T) <= _STILL_RADIUS)  # (N,), NaN: moved
        self._still_at[moved] = self._latest[moved, :2]
        self._still_since[moved] = self._latest_time[moved]

    def forget_team(self, team: int) -> None:
        """Drop everything known of and from team ``team``'s robots: their odometry and every estimate of its pairs
        (the team of a batched env starting a new episode; lsq with teams). The other teams are untouched."""
        if self.config.method != "lsq":
            raise ValueError("forgetting a team (the copies of a batched env) needs the lsq estimator, not 'seed'")
        if not (isinstance(team, (int, np.integer)) and 0 <= team < self._clock.size):
            raise ValueError(f"team must be an integer in [0, {self._clock.size}), got {team!r}")
        robots = np.arange(team * self.team_size, (team + 1) * self.team_size)
        self._latest[robots], self._latest_time[robots] = 0.0, -np.inf
        self._still_at[robots], self._still_since[robots] = np.nan, np.inf
        for r in robots.tolist():
            self._odometry[r].clear()
        gone = set(robots.tolist())
        self._pending = [p for p in self._pending if p[2] not in gone and p[3] not in gone]
        self._solver.forget_team(int(team))

    def _match(self, cutoff: float) -> _Correspondences | None:
        """Pair pending sightings with the seen robot's odometry at the same time; forget those past the window."""
        rows, waiting = [], []
        for sighting in self._pending:
            key, time, _, observed, _, _, _ = sighting
            odo = self._odometry[observed].get(key)
            if odo is not None:
                rows.append(sighting + (odo,))
            elif time >= cutoff:
                waiting.append(sighting)
        self._pending = waiting
        if not rows:
            return None
        rows.sort(key=lambda row: (row[1], row[2], row[3]))
        _, time, observer, observed, seen, heading, distance, odo = zip(*rows)
        odo = np.array(odo)  # (K, 3)
        return _Correspondences(np.array(time), np.array(observer), np.array(observed), np.array(seen),
                                odo[:, :2], wrap_angle(np.array(heading) - odo[:, 2]), np.array(distance))

    def shared_fits(self) -> PairFits | None:
        """This robot's trusted estimates of the pairs it is in, to pass on over a lossy link (None: the seed
        method, which shares nothing but sightings and odometry, as the reference)."""
        return self._solver.member_fits(self.index)

    def transforms(self, root: int | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """T_root,j for every j: theta ``(N,)``, d ``(N, 2)`` (F^j(0) into F^root(0)), known ``(N,)``, age ``(N,)`` s.
        With teams, every j of the root's team: ``(M,)``.

        Age: time since the newest data behind the transform (for a chain, of its stalest link). For an unknown j,
        the age of a direct pair fit that is not yet trusted (an estimate forming), else inf.
        """
        root = self.index if root is None else root
        theta, d, known, updated = self._solver.transforms(root)
        age = self._clock[root // self.team_size] - updated  # inf where updated is -inf (never estimated)
        age[root % self.team_size] = 0.0
        return theta, d, known, age

    def latest_odometry(self) -> tuple[np.ndarray, np.ndarray]:
        """Latest received odometry of every robot ``(N, 3)`` (each in its own F^j(0)) and its time ``(N,)``."""
        return self._latest.copy(), self._latest_time.copy()

    def positions(self, odometry: np.ndarray | None = None,
                  root: int | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Every robot in F^root(0) now (seed eq. 25): positions ``(N, 2)`` (NaN if unknown), known, age ``(N,)``.

        odometry ``(N, 3)``, each robot in its own initial frame; by default the latest received, and then the age is
        also at least the age of that odometry. With teams, the root's team: ``(M, ...)``.
        """
        root = self.index if root is None else root
        theta, d, known, age = self.transforms(root)
        team = slice(root - root % self.team_size, root - root % self.team_size + self.team_size)
        if odometry is None:
            odometry = self._latest
            age = np.maximum(age, self._clock[root // self.team_size] - self._latest_time[team])
        positions = apply((theta, d), np.asarray(odometry, dtype=float)[team, :2])  # (N, 2)
        positions[~known] = np.nan
        return positions, known, age

    def positions_of_roots(self, roots: np.ndarray,
                           provisional: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`positions` with the latest received odometry for several roots at once, ``(R,)`` ->
        positions ``(R, N, 2)``, known ``(R, N)``, age ``(R, N)``: the same numbers, with one transform of all
        roots' odometry instead of one per root. With teams, each root's team: ``(R, M, ...)``.

        provisional (lsq): through the provisional pairs too (``EstimatorConfig.provisional_lever``); known then
        says which robots those chains reach, and the age is that of a chain's stalest link (the env observes only
        the positions of these, :class:`minik_env.onboard.OnboardProvider`)."""
        roots = np.asarray(roots)
        if provisional and self.config.method != "lsq":
            raise ValueError(f"provisional estimates need the lsq estimator, not {self.config.method!r}")
        solver = self._solver.provisional_of_roots if provisional else self._solver.transforms_of_roots
        theta, d, known, updated = solver(roots)
        columns = roots[:, None] - roots[:, None] % self.team_size + np.arange(self.team_size)  # (R, M) robots
        now = self._clock[roots // self.team_size][:, None]  # (R, 1) each root's team's time
        age = now - updated  # inf where updated is -inf (never estimated)
        age[np.arange(len(roots)), roots % self.team_size] = 0.0
        age = np.maximum(age, now - self._latest_time[columns])
        positions = apply((theta, d), self._latest[columns, :2])  # (R, M, 2)
        positions[~known] = np.nan
        return positions, known, age


class _SeedSolver:
    """The seed's pos_calculator on one robot's data: Method 1, Method 2, completion (one table for all roots)."""

    def member_fits(self, index: int) -> None:
        return None  # the reference shares sightings and odometry only

    def adopt(self, t: float, fits: PairFits) -> None:
        """Ignored: the seed method estimates from sightings and odometry alone, as the reference."""

    def __init__(self, n: int, config: EstimatorConfig) -> None:
        self.n, self.config = n, config
        self.theta = np.zeros((n, n))  # theta_ij
        self.d = np.zeros((n, n, 2))  # d^i_j
        self.connected = np.eye(n, dtype=bool)
        self.updated = np.full((n, n), -np.inf)  # time of the newest data behind T_ij
        # stored[a][b]: the two newest stored sightings of b by a, (time, P^a_b, P^b_b), oldest first
        self.stored = [[deque(maxlen=2) for _ in range(n)] for _ in range(n)]

    def update(self, t: float, corr: _Correspondences | None, still_since: np.ndarray | None = None) -> None:
        """still_since is not used: the seed's method keeps its window."""
        changed = False
        if corr is not None:
            for k in range(corr.time.size):
                store = self.stored[corr.observer[k]][corr.observed[k]]
                if not store or np.hypot(*(corr.seen[k] - store[-1][1])) > self.config.min_displacement:
                    store.append((corr.time[k], corr.seen[k], corr.odometry[k]))
                    changed = True
        for row in self.stored:
            for store in row:
                while store and t - store[0][0] > self.config.window_s:
                    store.popleft()
                    changed = True
        if changed:
            self._methods()
        if not self.connected.all():
            self._complete()

    def _methods(self) -> None:
        """Recompute every transform a method allows, Method 1 then Method 2 (later results overwrite, as the seed)."""
        n, dmin = self.n, self.config.min_displacement
        pairs = [(i, j) for i in range(n) for j in range(n) if i != j]
        for i, j in pairs:  # Method 1: i sees j at t1 < t2 (eq. 5-10)
            store = self.stored[i][j]
            if len(store) == 2:
                (_, seen1, odo1), (t2, seen2, odo2) = store
                self._from_displacements(i, j, seen2 - seen1, odo2 - odo1, seen2, odo2, t2, dmin)
        for i, j in pairs:  # Method 2: i sees j at t1, j sees i at t2 (eq. 15-20)
            if self.stored[i][j] and self.stored[j][i]:
                t1, seen_j, odo_j = self.stored[i][j][-1]  # P^i_j(t1), P^j_j(t1)
                t2, seen_i, odo_i = self.stored[j][i][-1]  # P^j_i(t2), P^i_i(t2)
                self._from_displacements(i, j, odo_i - seen_j, seen_i - odo_j, seen_j, odo_j, max(t1, t2), dmin)

    def _from_displacements(self, i: int, j: int, delta_i: np.ndarray, delta_j: np.ndarray, p_i: np.ndarray,
                            p_j: np.ndarray, time: float, dmin: float) -> None:
        """theta_ij from one displacement seen in both frames (eq. 8-9), d from one point (eq. 10/20), reverse eq. 11.

        The seed gates only the sighting displacement; both vectors must be long enough here, so atan2 never sees a
        zero vector (a robot standing still while noise moves its sighting).
        """
        if np.hypot(*delta_i) < dmin or np.hypot(*delta_j) < dmin:
            return
        theta = wrap_angle(math.atan2(delta_i[1], delta_i[0]) - math.atan2(delta_j[1], delta_j[0]))
        self._set(i, j, (theta, p_i - rotate(theta, p_j)), time)

    def _set(self, i: int, j: int, t_ij: tuple, time: float) -> None:
        (self.theta[i, j], self.d[i, j]), (self.theta[j, i], self.d[j, i]) = t_ij, invert(t_ij)
        self.connected[i, j] = self.connected[j, i] = True
        self.updated[i, j] = self.updated[j, i] = time

    def _complete(self) -> None:
        """One pass of eq. 22-24 in the seed's loop order: T_ik = T_ij o T_jk for the first j found."""
        n = self.n
        for i in range(n):
            for j in range(n):
                if j == i or not self.connected[i, j]:
                    continue
                for k in range(n):
                    if k != i and self.connected[j, k] and not self.connected[i, k]:
                        t_ik = compose((self.theta[i, j], self.d[i, j]), (self.theta[j, k], self.d[j, k]))
                        self._set(i, k, t_ik, min(self.updated[i, j], self.updated[j, k]))

    def transforms(self, root: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        return (self.theta[root].copy(), self.d[root].copy(), self.connected[root].copy(),
                self.updated[root].copy())

    def transforms_of_roots(self, roots: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        return self.theta[roots], self.d[roots], self.connected[roots], self.updated[roots]  # fancy: copies


#: The forming window is at most this many window_s.
FORMING_WINDOW_CAP = 12.0


def forming_window(window_s: float, drop_rate: float) -> float:
    """Seconds of correspondences a pair keeps until its fit is trusted: ``window_s / (1 - drop_rate)``, at most
    ``FORMING_WINDOW_CAP * window_s`` (120 s by default).

    Why: a robot of the pair (a, b) gets a correspondence when the other's sighting or odometry record of that
    moment reaches it, a share ``1 - drop_rate`` of them; the longer window gives it as many, on average, as
    ``window_s`` gives on a perfect link, so that a lossy link delays trust rather than preventing it (robots outside
    the pair get the trusted fit itself, :class:`PairFits`). On a perfect link it is ``window_s``: nothing changes. A
    pair's transform is a constant (initial frames), so older correspondences are still right but for odometry
    drift; once trusted, a pair keeps ``window_s`` only.
    """
    return window_s / max(1.0 - drop_rate, 1.0 / FORMING_WINDOW_CAP)


_ROW_FIELDS = ("rows_pair", "rows_time", "rows_pa", "rows_pb", "rows_w", "rows_rot", "rows_wr", "rows_range")


class _LsqSolver:
    """Weighted rigid alignment per pair over the window, outlier rejection, most-certain chains."""

    def __init__(self, n: int, config: EstimatorConfig, weighting: Weighting, resolve_interval: float,
                 all_roots: bool = False, teams: int = 1) -> None:
        self.n, self.config, self.weighting, self.resolve_interval = n, config, weighting, resolve_interval
        self.all_roots = all_roots  # chains for every root at once (an estimator that serves every robot)
        self.teams, size = teams, n // teams  # K teams of M robots
        self.team_size = size
        local_a, local_b = np.triu_indices(size, 1)  # (Q,) the pairs of one team
        first = size * np.arange(teams)[:, None]  # (K, 1) each team's first robot
        a, b = (first + local_a).ravel(), (first + local_b).ravel()  # (P,) = (K Q,), team by team
        self.pair_a, self.pair_b = a, b  # (P,) pair p = (a, b), a < b, estimates T_ab (one team: triu_indices(n, 1))
        self.pair_team = a // size  # (P,)
        self.members = first + np.arange(size)  # (K, M) the robots of each team
        self.pair_id = np.full((n, n), -1)  # -1: the diagonal and across teams
        self.pair_id[a, b] = self.pair_id[b, a] = np.arange(a.size)
        npairs = a.size
        # correspondence log (M rows): pair, time, P^a, P^b, position weight, rotation theta_ab, its weight
        self.rows_pair = np.zeros(0, dtype=int)
        self.rows_time = np.zeros(0)
        self.rows_pa = np.zeros((0, 2))
        self.rows_pb = np.zeros((0, 2))
        self.rows_w = np.zeros(0)
        self.rows_range = np.zeros(0)  # m, the sighting's range
        self.rows_rot = np.zeros(0)
        self.rows_wr = np.zeros(0)
        # per-pair estimates
        self.theta = np.zeros(npairs)
        self.d = np.zeros((npairs, 2))
        self.var_centroid = np.full(npairs, np.inf)  # m^2, of the data centroid
        self.var_rotation = np.full(npairs, np.inf)  # rad^2
        self.estimated = np.zeros(npairs, dtype=bool)  # has a fit (trusted or not)
        self.trusted = np.zeros(npairs, dtype=bool)  # fitted at or below the trusted variance once: in the chains
        # fitted at or below the trusted variance at EstimatorConfig.provisional_lever once (a plan's first guess,
        # not knowledge: only the provisional chains follow such a pair that is not trusted)
        self.provisional = np.zeros(npairs, dtype=bool)
        self.trusted_variance = weighting.trusted_variance()
        self.forming_window_s = forming_window(config.window_s, config.comm_drop_rate)
        self.updated = np.full(npairs, -np.inf)
        self.newest = np.full(npairs, -np.inf)  # newest correspondence time per pair
        self.dirty = np.zeros(npairs, dtype=bool)  # new correspondences since the pair's last fit
        self.fitted = np.full(npairs, -np.inf)  # time of the pair's last fit
        self.valid_after = np.full(npairs, -np.inf)  # fits with older data are not adopted (a robot jumped since)
        # per team: time of its last solve or adoption (its chain costs age from it)
        self.solved = np.full(teams, -np.inf)
        self._edges: tuple | None = None  # dense directed edges of the known pairs, built on demand after a solve
        self._chains: dict[int, tuple] = {}  # root -> transforms, valid until the next solve
        self._all_chains: tuple | None = None  # all_roots: every root's transforms, (N, N, ...) arrays, likewise
        self._provisional_chains: tuple | None = None  # every root's chains through provisional pairs too, likewise

    def update(self, t: float | np.ndarray, corr: _Correspondences | None,
               still_since: np.ndarray | None = None) -> None:
        """t: the time now, or each team's own ``(K,)``; still_since ``(N,)``: since when each robot has stayed put
        (:meth:`FrameEstimator._track_stillness`; None: no robot has)."""
        if corr is not None:
            self._append(corr)
        t = t if np.ndim(t) == 0 else np.asarray(t)[self.pair_team]  # teams on their own clocks: each pair's (P,)
        # a pair keeps window_s of correspondences once trusted, and the longer forming window until then (the same
        # on a perfect link, so no per-row choice there)
        window = self.config.window_s
        if self.forming_window_s != window:
            window = np.where(self.trusted[self.rows_pair], window, self.forming_window_s)  # (M,)
        now = t if np.ndim(t) == 0 else t[self.rows_pair]
        keep = self.rows_time >= now - window
        # a row whose two robots have both stayed put since it was made stays up to still_window_s
        if still_since is not None and self.config.still_window_s > self.config.window_s and not keep.all():
            since = np.maximum(still_since[self.pair_a], still_since[self.pair_b])[self.rows_pair]  # (M,)
            keep |= (self.rows_time >= since) & (self.rows_time >= now - self.config.still_window_s)
        if not keep.all():
            for name in _ROW_FIELDS:
                setattr(self, name, getattr(self, name)[keep])
        # a pair with new data is re-fit at once until trusted, then at most every resolve_interval seconds
        due = self.dirty & (~self.trusted | (t - self.fitted >= self.resolve_interval - 0.5 * _TIME_QUANTUM))
        if due.any():
            self._solve(t, due)
            self._forget_chains()

    def forget_team(self, team: int) -> None:
        """Every pair of team ``team`` back to never estimated, its correspondences dropped, its clock of chain costs
        back to the start."""
        pairs = self.pair_team == team  # (P,)
        keep = ~pairs[self.rows_pair]
        for name in _ROW_FIELDS:
            setattr(self, name, getattr(self, name)[keep])
        self.theta[pairs], self.d[pairs] = 0.0, 0.0
        self.var_centroid[pairs] = self.var_rotation[pairs] = np.inf
        self.estimated[pairs] = self.trusted[pairs] = self.provisional[pairs] = self.dirty[pairs] = False
        self.updated[pairs] = self.newest[pairs] = self.fitted[pairs] = self.valid_after[pairs] = -np.inf
        self.solved[team] = -np.inf
        self._forget_chains()

    def _forget_chains(self) -> None:
        """The estimates changed: every cached edge and chain is recomputed on demand."""
        self._edges = None
        self._chains.clear()
        self._all_chains = None
        self._provisional_chains = None

    def _ranked(self, pairs: np.ndarray) -> np.ndarray:
        """The ranked variances of ``pairs`` (m^2; inf where never fitted): they rank fits and chains."""
        return self.weighting.ranked(self.var_centroid[pairs], self.var_rotation[pairs])

    def member_fits(self, index: int) -> PairFits:
        """The trusted estimates of the pairs robot ``index`` is in."""
        p = np.flatnonzero(self.trusted & ((self.pair_a == index) | (self.pair_b == index)))  # (F,)
        return PairFits(self.pair_a[p], self.pair_b[p], self.theta[p], self.d[p], self.var_centroid[p],
                        self.var_rotation[p], self.updated[p])

    def adopt(self, t: float, fits: PairFits) -> None:
        """Take the others' trusted pair estimates where they are more certain than this robot's own (ranked
        variances, both grown with their age: the rule by which a new fit replaces an old one), or where its own is
        not trusted; an adopted pair is trusted. Of several estimates of one pair the most certain counts (the first
        of equals), as if adopted one after another."""
        if not fits.a.size:
            return
        if fits.b.max() >= self.n:
            raise ValueError(f"pair fits name robots up to {int(fits.b.max())}, the team has {self.n}")
        drift = self.weighting.aging_rate()
        ranked = self.weighting.ranked(fits.var_centroid, fits.var_rotation)  # (F,)
        aged = ranked + drift * (t - fits.updated)
        p = self.pair_id[fits.a, fits.b]  # (F,)
        order = np.lexsort((aged, p))  # by pair, the most certain first (stable: the first of equals)
        first = order[np.r_[True, p[order][1:] != p[order][:-1]]]  # (G,) the best estimate of each pair
        p = p[first]
        own = self._ranked(p) + drift * (t - self.updated[p])  # inf where never estimated
        # an own estimate that is not trusted never blocks a trusted one, however certain it ranks: under the range-
        # scaled gate a fit can rank surer (at the rank lever) and still miss the gate (at its longer range), and it
        # would keep the others' trusted estimate out for good (random5-delay-20-g1 from seed 1, 2 s of delay)
        take = (aged[first] < own) | ~self.trusted[p]
        take &= fits.updated[first] >= self.valid_after[p]
        if not take.any():
            return
        p, best = p[take], first[take]
        self.theta[p], self.d[p], self.updated[p] = fits.theta[best], fits.d[best], fits.updated[best]
        self.var_centroid[p], self.var_rotation[p] = fits.var_centroid[best], fits.var_rotation[best]
        self.estimated[p] = self.trusted[p] = True
        self.solved[self.pair_team[p]] = t  # the estimates changed now: chain costs age from here, as after a fit
        self._forget_chains()

    def _append(self, corr: _Correspondences) -> None:
        """Log correspondences in the canonical orientation (a < b): when b sees a, P^a is a's odometry."""
        forward = corr.observer < corr.observed  # (K,) a saw b
        pair = self.pair_id[corr.observer, corr.observed]
        pa = np.where(forward[:, None], corr.seen, corr.odometry)
        pb = np.where(forward[:, None], corr.odometry, corr.seen)
        rot = np.where(forward, corr.rotation, -corr.rotation)  # theta_ba = -theta_ab
        w = self.weighting.position_sigma(corr.distance) ** -2.0
        has_rot = np.isfinite(rot) & (self.weighting.heading_sigma is not None)
        wr = np.where(has_rot, (self.weighting.heading_sigma or 1.0) ** -2.0, 0.0)
        self.rows_pair = np.concatenate([self.rows_pair, pair])
        self.rows_time = np.concatenate([self.rows_time, corr.time])
        self.rows_pa = np.concatenate([self.rows_pa, pa])
        self.rows_pb = np.concatenate([self.rows_pb, pb])
        self.rows_w = np.concatenate([self.rows_w, w])
        self.rows_range = np.concatenate([self.rows_range, corr.distance])
        self.rows_rot = np.concatenate([self.rows_rot, np.where(has_rot, rot, 0.0)])
        self.rows_wr = np.concatenate([self.rows_wr, wr])
        np.maximum.at(self.newest, pair, corr.time)
        self.dirty[pair] = True

    def _solve(self, t: float | np.ndarray, due: np.ndarray) -> None:
        """Fit, reject outliers, refit, for the due pairs ``(P,)`` at once; keep the fits that pin the transform down
        and are at least as certain as the aged old estimate. t: the time now, or each pair's team's ``(P,)``.

        The G due pairs are numbered 0..G-1 for the fit (G bins instead of P; the per-group sums are the same, row
        by row in the log's order)."""
        pairs = np.flatnonzero(due)  # (G,)
        local = np.full(self.theta.size, -1)
        local[pairs] = np.arange(pairs.size)
        sel = due[self.rows_pair]
        g, pa, pb = local[self.rows_pair[sel]], self.rows_pa[sel], self.rows_pb[sel]  # (K,), (K, 2), (K, 2)
        w, rot, wr = self.rows_w[sel], self.rows_rot[sel], self.rows_wr[sel]
        groups = pairs.size
        theta, d, _ = _align(g, pa, pb, w, rot, wr, groups)
        # outliers: normalised residuals beyond max(3 robust scales, 3 nominal sigmas)
        z = np.hypot(*(pa - _rotate_groups(theta, g, pb) - d[g]).T) * np.sqrt(w)  # (K,)
        scale = _group_median(g, z, groups) / _RAYLEIGH_MEDIAN
        w = np.where(z <= np.maximum(_OUTLIER_SCALE * scale[g], _OUTLIER_FLOOR), w, 0.0)
        has_rot = wr > 0
        e = np.abs(wrap_angle(rot - theta[g])) * np.sqrt(wr)  # (K,), 0 where no heading
        scale_r = _group_median(g[has_rot], e[has_rot], groups) / _NORMAL_MAD
        wr = np.where(e <= np.maximum(_OUTLIER_SCALE * np.nan_to_num(scale_r[g]), _OUTLIER_FLOOR), wr, 0.0)
        theta, d, centre_b = _align(g, pa, pb, w, rot, wr, groups)  # centre_b (G, 2): the data centroid in F^b(0)
        # uncertainty: variance inflation from the residuals, centroid and rotation variances
        r2 = np.sum((pa - _rotate_groups(theta, g, pb) - d[g]) ** 2, axis=1) * w  # (K,) chi^2 terms
        weight = np.bincount(g, w, groups)  # (G,)
        count = np.bincount(g, (w > 0).astype(float), groups)
        inflation = np.maximum(1.0, np.bincount(g, r2, groups) / np.maximum(2.0 * count - 3.0, 1.0))
        # spread: sum w |x - mean|^2 in the frame where it is smaller (points of a robot turning in place spread
        # only by noise in the frame that sees it, not at all in its own odometry)
        spread2 = np.minimum(_spread2(g, pa, w, weight), _spread2(g, pb, w, weight))  # (G,)
        heading_info = np.bincount(g, wr, groups)
        rot_info = spread2 / inflation + heading_info  # (G,) 1 / var(theta)
        with np.errstate(divide="ignore", invalid="ignore"):
            var_centroid, var_rotation = inflation / weight, 1.0 / rot_info
            var = self.weighting.ranked(var_centroid, var_rotation)
            lever = self.weighting.lever_arm
            if self.config.trust_range_factor > 0:  # (G,) at least trust_range_factor times the mean range
                mean_range = np.bincount(g, self.rows_range[sel] * (w > 0), groups) / np.maximum(count, 1.0)
                lever = np.maximum(lever, self.config.trust_range_factor * mean_range)
            gated = self.weighting.variance(var_centroid, var_rotation, lever)
            pinned = (spread2 / weight >= (0.5 * self.config.min_displacement) ** 2) | (heading_info > 0)
        now = t if np.ndim(t) == 0 else t[pairs]
        aged_var = self._ranked(pairs) + self.weighting.aging_rate() * (now - self.updated[pairs])  # inf: never fitted
        fit = (weight > 0) & pinned  # (G,)
        # a new fit that places its own data where the old estimate cannot (beyond _FALSIFIED_SIGMAS of both) shows
        # that a robot of the pair moved unseen (a wall slide of encoder odometry): it replaces the old estimate
        # however certain that was, and the pairs' other estimates of both robots age by the jump
        jump2 = np.sum((rotate(theta, centre_b) + d - rotate(self.theta[pairs], centre_b) - self.d[pairs]) ** 2,
                       axis=1)  # (G,) m^2
        with np.errstate(invalid="ignore"):
            falsified = fit & np.isfinite(aged_var) & (jump2 > _FALSIFIED_SIGMAS**2 * (aged_var + var_centroid))
        good = fit & ((var <= aged_var) | falsified)  # (G,)
        if falsified.any():
            self._age_jumped(pairs[falsified], jump2[falsified], now if np.ndim(now) == 0 else now[falsified])
        p = pairs[good]
        self.theta[p], self.d[p] = theta[good], d[good]
        self.var_centroid[p], self.var_rotation[p] = var_centroid[good], var_rotation[good]
        self.estimated[p] = True
        self.trusted[p] |= gated[good] <= self.trusted_variance
        if self.config.provisional_lever is not None:  # the looser gate: the pair's data alone, no range factor
            provisional = self.weighting.variance(var_centroid, var_rotation, self.config.provisional_lever)
            self.provisional[p] |= provisional[good] <= self.trusted_variance
        self.updated[p] = self.newest[p]
        self.dirty[pairs] = False
        self.fitted[pairs] = now
        self.solved[self.pair_team[pairs]] = now

    def _age_jumped(self, jumped: np.ndarray, jump2: np.ndarray, now: float | np.ndarray) -> None:
        """Pairs ``jumped`` ``(J,)`` were falsified by jumps of ``jump2`` ``(J,)`` m^2: either robot of each may have
        moved unseen, so every other estimated pair of those robots has its centroid variance grown by the largest
        jump of its robots, and no fit of it made before ``now`` (the detection) may be adopted from the others."""
        robot_jump2 = np.zeros(self.n)
        np.maximum.at(robot_jump2, self.pair_a[jumped], jump2)
        np.maximum.at(robot_jump2, self.pair_b[jumped], jump2)
        grow = np.maximum(robot_jump2[self.pair_a], robot_jump2[self.pair_b])  # (P,)
        grow[jumped] = 0.0  # their new fit replaces them
        hit = np.flatnonzero((grow > 0) & self.estimated)
        self.var_centroid[hit] += grow[hit]
        detected = np.full(self.n, -np.inf)  # (N,) when each robot's jump was detected
        np.maximum.at(detected, self.pair_a[jumped], now)
        np.maximum.at(detected, self.pair_b[jumped], now)
        self.valid_after = np.maximum(self.valid_after, np.maximum(detected[self.pair_a], detected[self.pair_b]))

    def transforms(self, root: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        if self.all_roots:
            return tuple(x[root].copy() for x in self._every_root())
        if root not in self._chains:
            if self._edges is None:
                self._edges = self._directed_edges()
            self._chains[root] = tuple(x[0] for x in self._forming(np.array([root]),
                                                                   *_chains(*self._edges, np.array([root]))))
        return tuple(x.copy() for x in self._chains[root])

    def transforms_of_roots(self, roots: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`transforms` of several roots, stacked: ``(R, N)``, ``(R, N, 2)``, ``(R, N)``, ``(R, N)`` (teams:
        each root's own team, ``M`` columns)."""
        if self.all_roots:
            return tuple(x[roots] for x in self._every_root())
        return tuple(np.stack(x) for x in zip(*(self.transforms(int(r)) for r in roots)))

    def _every_root(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The chains of every root at once (an estimator that serves every robot), until the next solve."""
        if self._all_chains is None:
            if self._edges is None:
                self._edges = self._directed_edges()
            self._all_chains = self._forming(np.arange(self.n), *_chains(*self._edges, np.arange(self.n)))
        return self._all_chains

    def _forming(self, roots: np.ndarray, theta: np.ndarray, d: np.ndarray, reached: np.ndarray,
                 updated: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The chains of ``roots`` ``(R,)``, with ``updated`` ``(R, M)`` of an unreached robot j set to the newest data
        of an untrusted fit of the direct pair (root, j): its age tells the observation that an estimate is forming
        (a robot being seen but not yet known)."""
        pid = self.pair_id[roots[:, None], self.members[roots // self.team_size]]  # (R, M), -1 at the root
        p = np.maximum(pid, 0)
        forming = (pid >= 0) & ~reached & self.estimated[p]  # a trusted direct pair is reached
        return theta, d, reached, np.where(forming, self.updated[p], updated)

    def provisional_of_roots(self, roots: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`transforms_of_roots` through the trusted *and* the provisional pairs (the most certain chains of
        both, ranked alike): ``(R, M)``, ``(R, M, 2)``, reached ``(R, M)``, updated ``(R, M)``. Every root's at once,
        until the next solve; the trusted chains where ``EstimatorConfig.provisional_lever`` is None."""
        if self._provisional_chains is None:
            usable = self.trusted | self.provisional
            self._provisional_chains = _chains(*self._directed_edges(usable), np.arange(self.n))
        return tuple(x[roots] for x in self._provisional_chains)

    def _directed_edges(self, pairs: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                                        np.ndarray]:
        """Dense directed edges of the trusted pairs (or of the pairs ``(P,)`` bool), both directions, one block per
        team (robots by their index in the team): cost ``(K, M, M)`` (inf where no edge), theta_uv ``(K, M, M)``,
        d_uv ``(K, M, M, 2)`` and the time of the newest data ``(K, M, M)``.

        cost: the pair's ranked variance grown with its age at its team's last solve or adoption
        (:meth:`Weighting.aging_rate`).
        """
        k, m = self.teams, self.team_size
        p = np.flatnonzero(self.trusted if pairs is None else pairs)
        team, a, b = self.pair_team[p], self.pair_a[p] % m, self.pair_b[p] % m
        inv_theta, inv_d = invert((self.theta[p], self.d[p]))
        cost = np.full((k, m, m), np.inf)
        theta, d, updated = np.zeros((k, m, m)), np.zeros((k, m, m, 2)), np.full((k, m, m), -np.inf)
        cost[team, a, b] = cost[team, b, a] = self._ranked(p) + self.weighting.aging_rate() * (self.solved[team]
                                                                                         - self.updated[p])
        theta[team, a, b], theta[team, b, a] = self.theta[p], inv_theta
        d[team, a, b], d[team, b, a] = self.d[p], inv_d
        updated[team, a, b] = updated[team, b, a] = self.updated[p]
        return cost, theta, d, updated


def _chains(cost: np.ndarray, theta: np.ndarray, d: np.ndarray, updated: np.ndarray,
            roots: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Most certain path from each root to every robot (least summed cost, Dijkstra); compose along it (eq. 22-23).

    Edges as :meth:`_LsqSolver._directed_edges` gives them, ``(K, M, M, ...)`` blocks of K teams of M robots; roots
    ``(R,)`` robot indices (root r is robot ``roots[r] % M`` of team ``roots[r] // M``). Returns T_root,v for every
    root and every v of its team: theta ``(R, M)``, d ``(R, M, 2)``, reached ``(R, M)`` and updated ``(R, M)`` (the
    stalest link; inf at the root). Vectorised over the roots: round k finishes the k-th nearest robot of every root
    (ties: the lowest index), so there are at most M rounds of ``(R, M)`` array operations instead of R Python
    Dijkstras. The per-root state is kept as flat ``(R M,)`` views and the edges as flat ``(K M M,)`` arrays, so that
    each round gathers with one index array instead of two, and every root stays in every round (a root with no
    robot left to finish changes nothing), so that no round selects rows.
    """
    k, n = cost.shape[:2]
    count = len(roots)
    rows = np.arange(count)
    team, roots = roots // n, roots % n  # (R,) each root's team and its index there
    row_start = rows * n  # (R,) flat index of each root's first robot in the (R, M) state
    team_row = team * n  # (R,) row of each root's team block in cost as (K M, M)
    cost_rows = cost.reshape(k * n, n)
    edge_theta, edge_updated = theta.reshape(-1), updated.reshape(-1)  # (K M M,)
    edge_x, edge_y = d[..., 0].reshape(-1), d[..., 1].reshape(-1)
    # least summed cost found so far of the robots not finished yet (inf once finished): the frontier itself
    frontier = np.full((count, n), np.inf)  # (R, M)
    done = np.zeros((count, n), dtype=bool)
    parent = np.full((count, n), -1)
    frontier_flat, done_flat, parent_flat = frontier.reshape(-1), done.reshape(-1), parent.reshape(-1)
    out_theta, out_x, out_y = np.zeros(count * n), np.zeros(count * n), np.zeros(count * n)  # (R M,)
    out_updated = np.full(count * n, -np.inf)
    out_updated[row_start + roots] = np.inf
    # round 1: every root finishes itself (cost 0, no parent). A root whose reachable robots are all finished stays
    # in the arrays with reached = inf: its frontier row is all inf, so nothing of it changes
    frontier_flat[row_start + roots] = 0.0
    u, reached, active = roots, np.zeros(count), np.ones(count, dtype=bool)
    for _ in range(n):
        at = row_start + u  # (R,) flat index of (root, u)
        done_flat[at] |= active
        frontier_flat[at] = np.inf
        through = reached[:, None] + cost_rows[team_row + u]  # (R, M) the cost through u; inf for a finished root
        better = through < frontier  # a finished robot's frontier is inf: through < inf only where it is not
        better &= ~done
        np.copyto(frontier, through, where=better)
        np.copyto(parent, u[:, None], where=better)
        u = np.argmin(frontier, axis=1)  # (R,) the next robot of every root: the first index among equal costs
        reached = frontier_flat[row_start + u]  # (R,)
        active = reached < np.inf
        if not active.any():
            break
    # compose along the trees, one depth at a time (a robot's parent is composed before it): T_root,p o T_p,u
    row_of = np.repeat(row_start, n)  # (R M,) flat index of each entry's root row start
    parent_at = np.where(parent_flat >= 0, row_of + parent_flat, -1)  # (R M,) flat index of (root, parent)
    level = np.zeros(count * n, dtype=bool)
    level[row_start + roots] = True
    pending = done_flat & (parent_flat >= 0)  # finished robots other than the roots
    for _ in range(n - 1):  # a tree of M robots is at most M - 1 deep
        if not pending.any():
            break
        at = np.flatnonzero(pending & level[np.maximum(parent_at, 0)])  # children of the last depth
        from_parent = parent_at[at]
        edge = (team_row[at // n] + parent_flat[at]) * n + at % n  # flat index of edge (p, u) in its team's block
        th = out_theta[from_parent]
        c, s = np.cos(th), np.sin(th)
        ex, ey = edge_x[edge], edge_y[edge]
        out_theta[at] = wrap_angle(th + edge_theta[edge])
        out_x[at] = out_x[from_parent] + c * ex - s * ey
        out_y[at] = out_y[from_parent] + s * ex + c * ey
        out_updated[at] = np.minimum(out_updated[from_parent], edge_updated[edge])
        level[:] = False
        level[at] = True
        pending[at] = False
    shape = (count, n)
    return (out_theta.reshape(shape), np.stack([out_x.reshape(shape), out_y.reshape(shape)], axis=-1), done,
            out_updated.reshape(shape))


def _weighted_mean(g: np.ndarray, x: np.ndarray, w: np.ndarray, weight: np.ndarray) -> np.ndarray:
    """Per-group weighted mean of points x ``(K, 2)``; groups g ``(K,)``; weight ``(G,)`` the group sums of w."""
    groups = weight.size
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.stack([np.bincount(g, w * x[:, 0], groups), np.bincount(g, w * x[:, 1], groups)], axis=1) / (
            weight[:, None])


def _spread2(g: np.ndarray, x: np.ndarray, w: np.ndarray, weight: np.ndarray) -> np.ndarray:
    """Per-group ``sum w |x - mean(x)|^2`` of points x ``(K, 2)``. Returns ``(G,)``."""
    centre = _weighted_mean(g, x, w, weight)
    return np.bincount(g, w * np.sum((x - centre[g]) ** 2, axis=1), weight.size)


def _align(g: np.ndarray, pa: np.ndarray, pb: np.ndarray, w: np.ndarray, rot: np.ndarray, wr: np.ndarray,
           groups: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Weighted 2-D rigid alignment per group: minimise sum w |pa - R pb - d|^2 + sum wr 2 (1 - cos(theta - rot)).

    Closed form: with centred points, theta = atan2(sum w (b x a) + sum wr sin rot, sum w (b . a) + sum wr cos rot),
    then d = mean(pa) - R(theta) mean(pb). Shapes: g, w, rot, wr ``(K,)``, g in ``[0, groups)``; pa, pb ``(K, 2)``;
    returns theta ``(G,)``, d ``(G, 2)`` and mean(pb) ``(G, 2)``.
    """
    weight = np.bincount(g, w, groups)
    ca, cb = _weighted_mean(g, pa, w, weight), _weighted_mean(g, pb, w, weight)  # (G, 2)
    a, b = pa - ca[g], pb - cb[g]
    s = np.bincount(g, w * (b[:, 0] * a[:, 1] - b[:, 1] * a[:, 0]) + wr * np.sin(rot), groups)
    c = np.bincount(g, w * (b[:, 0] * a[:, 0] + b[:, 1] * a[:, 1]) + wr * np.cos(rot), groups)
    theta = np.arctan2(s, c)
    return theta, np.nan_to_num(ca - rotate(theta, cb)), cb


def _rotate_groups(theta: np.ndarray, g: np.ndarray, points: np.ndarray) -> np.ndarray:
    """``rotate(theta[g], points)``: each row's points ``(K, 2)`` by its group's angle ``theta`` ``(G,)``, with the
    cosines and sines taken once per group."""
    c, s = np.cos(theta)[g], np.sin(theta)[g]
    x, y = points[:, 0], points[:, 1]
    return np.stack([c * x - s * y, s * x + c * y], axis=-1)


def _group_median(g: np.ndarray, x: np.ndarray, groups: int) -> np.ndarray:
    """Lower median of x ``(K,)`` per group g ``(K,)`` in ``[0, groups)``; NaN for empty groups. Returns ``(groups,)``.

    The rows are laid out one group per row of a NaN-padded ``(groups, largest count)`` table and the rows sorted
    (NaN last, as a sort of the whole column would put them): many short sorts instead of one lexsort of K."""
    counts = np.bincount(g, minlength=groups)
    order = np.argsort(g.astype(np.int16) if groups <= np.iinfo(np.int16).max else g, kind="stable")  # radix sort
    ordered = g[order]
    starts = np.cumsum(counts) - counts
    table = np.full((groups, counts.max(initial=0)), np.nan)
    table[ordered, np.arange(g.size) - starts[ordered]] = x[order]
    table.sort(axis=1)
    med = np.full(groups, np.nan)
    has = counts > 0
    med[has] = table[has, (counts[has] - 1) // 2]
    return med
