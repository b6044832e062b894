"""Multi-robot realization of a goal topology with on-board sensing.

====================  =====================================================================================
Import                ``import minik_env; env = minik_env.parallel_env(A, rho)``
Actions               Continuous
Parallel API          Yes
Manual control        No
Agents                ``agents = ["robot_0", ..., "robot_{N-1}"]``
Agents count          N (from A, >= 2)
Action shape          (2,)
Action values         Box(-1, 1, (2,), float32): ``v = a[0] * v_max``, ``omega = a[1] * omega_max``
Observation shape     (4 + 6 (N - 1) + 1,); with the goal block (4 + 6 (M - 1) + 1 + M (M - 1) / 2 + M + 2,)
Observation values    Box (see ``minik_env.observation``); positions in metres, ages in seconds
State shape           (3 N,): true world poses x, y, theta of every robot
====================  =====================================================================================

N "minik" differential-drive robots start anywhere; the goal topology is an adjacency matrix A and a threshold
rho: robots i and j must end closer than rho where ``a_ij = 1`` and at least rho apart where ``a_ij = 0``.
pymunk does the physics (robots push each other, never pass through each other).

**Observation** of robot i (flat float32 vector, its own frame; layout in ``minik_env.observation``):
own odometry pose in its initial frame F^i(0) (x, y, cos, sin), then for every other robot j in index order its
position in i's current body frame, distance / rho, a "known" flag, the age of the estimate, and a_ij; then rho.
``observation="onboard"`` (default): the robots have no overhead camera; each sees the others through its own
camera and their ArUco marker cubes (fast marker model, or the rendered-image ArUco pipeline with
``sensor="aruco_image"``), knows its own motion by odometry, and estimates the transforms between the robots'
initial frames from its detections, its odometry and the messages of the others (``minik_env.estimation``); j is
"known" once a chain of trusted pair estimates joins i to j (a pair is trusted once its fit is certain enough,
``Weighting.trust_sightings``: a second or more of sightings, not the first one); with the opt-in
``provisional_lever`` a robot reached only through pair fits that pass a looser gate fills its slot with the flag 0.5
(provisional, not known).
``observation="oracle"``: complete information from the true poses (the reference's overhead-camera mode).
``goal_in_observation=True`` appends what the robot is told before the start (the goal A relabelled to its own
order, its one-hot index, N / M, the collision distance), padded to ``max_robots = M`` robot slots, so one network
can serve several N; controllers get the same facts at ``reset`` as ``env.team_spec()``
(:class:`minik_env.spec.TeamSpec`).

**Rewards** (cooperative, every agent gets the same): progress on the pairwise margins, a penalty per new
robot-robot contact, and a success bonus; see ``minik_env.reward``.

**Termination**: the goal is realized at the *true* positions and stays realized for ``hold_steps`` consecutive
steps (default 100 = 10 s, as the reference). **Truncation**: after ``max_steps`` steps (default 3000 = 300 s), or,
with ``connect_limit_s`` set, at that time if some robot still does not know some other (the team never connected
by sight: a robot walled off or out of every camera's reach). The last step's infos say why: ``end_reason`` is
``"realized"``, ``"max_steps"`` or ``"unconnected"``.

**Infos** (per agent): ``collisions`` (contact begins of this robot with other robots so far), ``wall_contacts``,
``realized`` (bool, true positions), ``hold`` (consecutive realized steps), ``margins`` (per pair i<j, positive =
satisfied; one read-only array per step, the same object in every agent's info, so that a step costs O(N^2) memory,
not O(N^3): copy it before changing it; a new array every step, so one kept from an earlier step stays as it was),
``time`` (s), ``known`` (how many robots it knows), on the last step ``end_reason`` (``"realized"``,
``"max_steps"`` or ``"unconnected"``; ``"unconnected"`` wins when both limits fall on one step), and with on-board
sensing ``estimate_error`` (mean error of where this robot places the robots it knows relative to itself, m;
``None`` while it knows nobody, so that infos compare equal across identically seeded runs, which NaN never does).

**Read-only state** (what the benchmark harness measures, so that it never reaches into ``world`` or ``provider``;
public methods, so wrappers that forward attributes pass them through; each returns a copy, as of the last
reset/step): ``true_poses()`` ``(N, 3)`` true x, y, theta (float64, unlike ``state()``); ``contacts()`` ``(N, N)``
robot-robot contact begins since reset (symmetric, zero diagonal); ``wall_contacts()`` ``(N,)`` robot-wall contact
begins since reset; ``odometry_errors()`` ``(N,)`` how far each robot's odometry position is from the truth in its
initial frame (m: what an uncounted push or wall slide has left); ``known_matrix()`` ``(N, N)`` bool, whether robot
i knows robot j (diagonal True); ``estimated_views()`` ``(N, N, 2)``, where robot i believes robot j is, in i's
current body frame (zeros where unknown and on the diagonal); ``estimate_errors()`` ``(N, N)`` error of where i
places j relative to itself (m, NaN where unknown; None with oracle observations;
:func:`minik_env.geometry.placement_errors`: i's completed position of j taken into i's body frame through i's
odometry, against the truth). Attributes: ``realized``, ``step_count``, ``time``, ``hold``, ``time_first_realized``,
``path_length`` ``(N,)``, ``min_separation``. ``np_random`` is the generator that ``reset(seed=...)`` re-seeds
(start poses, sensor and odometry noise); PettingZoo's wrappers read it.

**Arguments** of ``parallel_env(A, rho, collision_distance=0.5, **config)``, all fields of
:class:`minik_env.config.EnvConfig`:

- ``radius=0.21``: robot body radius (m). ``v_max=0.2`` (m/s), ``omega_max=pi/3`` (rad/s): action scaling.
- ``dt=0.1``: control step (s); ``substeps=10``: physics substeps per step (at most 1000); ``dt * v_max /
  substeps`` must not exceed ``radius`` (no robot may move further than its radius per substep).
- ``arena=(-14, 6, -10, 10)``: walls (xmin, xmax, ymin, ymax), room to spare around the reference layouts;
  ``None`` for an open plane.
- ``max_steps=3000`` (at most 10_000_000), ``hold_steps=100``; ``start_extent=None``: side of the square of random
  starts (m); one too small for N robots is refused at a reset with random starts; ``connect_limit_s=None`` (s):
  truncate an episode whose team is not connected by then (see Truncation; docs/benchmark.md measures how long
  discovery takes by the spread of the starts).
- ``goal_in_observation=False``, ``max_robots=None`` (N): the goal block and padding (see above).
- ``observation="onboard" | "oracle"``; ``sensor="marker" | "aruco_image" | "marker_matched"``: the fast marker
  model, the rendered-image pipeline, or the fast model matched to the images (range bias, soft detection, normal
  flips; ``minik_env.sensing.fast.IMAGE_MATCHED``, docs/sensing.md); ``oracle_noise=0``: std (m) of
  gaussian noise on every position in oracle mode (measured once per step for all robots, as the reference's
  complete mode with an overhead camera).
- ``noise_model="gaussian_relative" | "none" | "uniform" | "stereo"``; ``noise_level`` (None: the calibrated
  default), ``heading_noise=0.19`` rad, ``dropout_rate=0``, ``outlier_rate=0``, ``outlier_scale=2`` (m, spread of
  the outliers).
- ``max_range=4`` (m), ``max_view_angle=70 deg`` (rad, between a marker face's normal and the line of sight),
  ``min_pixel_size=10`` (apparent marker width in pixels): the fast marker sensor's detection gates (defaults
  calibrated against the image pipeline, docs/sensing.md; ``SensorConfig``'s). Unused by (and, changed, refused
  with) ``sensor="aruco_image"`` and ``"marker_matched"``, under which ``noise_level`` is refused too and the noise
  figures only set the estimator's weights.
- ``odometry="encoder" | "exact"``: what each robot's odometry integrates: ``encoder`` (wheel encoders) the speeds
  it commanded, so that a robot pushed by another or blocked by a wall drifts, as a real one does; ``exact`` the
  body's true velocity (a robot always knows its own motion; for tests and ablations). The two agree in free space
  (the world tracks commands exactly there). ``odometry_noise=0``: per-step multiplicative noise on the integrated
  v and omega.
- ``trust_range_factor=1.25``, ``still_window_s=60`` (lsq; 0 turns either off, as in ``minik_v5``): a pair is
  trusted only once its variance at ``max(3 m, trust_range_factor x the mean range of its sightings)`` is under the
  trust gate, so a far pair, whose rotation the chains carry farther, must be surer; and the correspondences of two
  robots that have both stayed within 5 cm (odometry) since they were made, such as robots turning in place,
  outlive ``window_s`` up to ``still_window_s`` seconds (0, or longer than ``window_s``), so that they go on adding
  up. With both, and the discovery's searcher that stays while it is seen, the median placement error while the
  team sees itself broke 0.1 m in none of the 246 connected episodes of ``scripts/estimate_health.py --seed
  0-24``; with both off (``minik_v5``) in 8 of 255; far groups join later (docs/estimation.md).
- ``provisional_lever=2`` (m; lsq only; None turns it off, as in ``minik_v6``): observe *provisional* estimates. A
  pair whose variance at this lever (no range factor) has once been under the trust gate, as at
  ``trust_range_factor=0`` and a lever of ``provisional_lever`` instead of 3 m, may place a robot before the pair is
  trusted: each robot j that robot i does not know but reaches through such pairs and trusted ones gets its position
  and distance filled in, with the known flag 0.5 (the age stays that of a forming estimate, as without the setting).
  ``minik_env.observation.unpack`` reads it as unknown and sets ``provisional``; knowledge (``known_matrix()``,
  ``estimate_errors()``, the ``known`` info) is the trusted gate's alone and does not change. 2 places everyone after
  3.4 s instead of knowing them after 6.0 s on the reference suite, with first guesses tenths of a metre off
  (docs/estimation.md); the planner plans on them (``RelabelPlanner.reads_provisional``, docs/benchmark.md); the law,
  which reads only the flags above 0.5 and the ages, acts as without them; the learned policies, trained without them,
  read the observation with them hidden (``minik_env.observation.hide_provisional``; ``minik train`` trains with the
  setting off).
- ``estimator="lsq" | "seed"``; ``window_s=10``; ``min_displacement=0.3``; ``comm_delay_steps=0`` (at most
  10_000); ``comm_drop_rate=0``: the link of the estimator's messages and of ``env.comm``, the controllers' radio
  (``env.comm.send(agent, payload)``, received in ``infos[agent]["messages"]``; ``comm_message_size=512`` numbers
  per message; see :mod:`minik_env.comm`).
- ``progress_weight=1``, ``collision_penalty=1``, ``success_bonus=10``, ``proximity_penalty=0`` (the closeness
  term, for training policies that keep clear), ``proximity_margin=0.1`` (m): reward weights.
- ``render_mode=None | "rgb_array" | "human"``; ``render_size=640`` (at most 4096); ``show_rho=False``.

``reset(seed=None, options=None)``: ``options["initial_poses"]`` (N x 2 or N x 3, headings 0 when omitted) gives
exact start poses (the reference layouts are ``minik_env.tasks.reference_layout(k)``; checked by
:func:`check_initial_poses`); otherwise robots start at random non-overlapping poses inside the arena. An unknown
option close to a known one (``initial_pose``) is a ValueError naming the known one; other unknown options are
ignored with a warning (PettingZoo's API tests pass ``options={"options": 1}``).

**Version history**

- ``minik_v7`` (December 2026): ``provisional_lever=2`` by default (None, off, in ``minik_v6``:
  ``minik_env.parallel_env(A, rho, provisional_lever=None)`` runs its episodes): the planner realizes the reference
  suite in 26.6 s instead of 28.7 s. Episodes of the law, of the random policy and of the learned policies (which
  read the observation without provisional estimates, ``minik_env.observation.hide_provisional``) are those of
  ``minik_v6``.
- ``minik_v6``, later (December 2026): the read-only ``odometry_errors()``; the opt-in ``provisional_lever``, with
  whose default (None, off) every episode is the same.
- ``minik_v6`` (December 2026): ``trust_range_factor=1.25`` and ``still_window_s=60`` by default (both 0 in
  ``minik_v5``: ``minik_env.parallel_env(A, rho, trust_range_factor=0, still_window_s=0)`` runs its
  perfect-link episodes);
  the discovery motion's searcher stays while it is seen (``controllers.discovery.Discovery(seen_turns=6)``, 2
  before). On a lossy link a trusted pair estimate passed on replaces a receiver's own one that is not trusted.
  Dynamics, rewards and the observation layout are unchanged.
- ``minik_v5``, later (December 2026): the opt-in ``trust_range_factor`` and ``still_window_s``; with their
  defaults (0, off) every episode is the same as before.
- ``minik_v5``: on-board, a new fit of a pair that places its data more than 5 standard deviations from where the
  pair's estimate places them replaces the estimate however certain that was, and the other estimates of both
  robots age by the jump (``minik_env.estimation._FALSIFIED_SIGMAS``): a robot that a wall pushed sideways unseen
  (encoder odometry) is placed by its new sightings, not by an old sure fit. Observations differ from ``minik_v4``
  only after such a jump; dynamics, rewards and the observation layout are unchanged. ``estimate_errors()``
  (and the ``estimate_error`` info) now measure where i places j relative to itself: the error of i's completed
  position of j in i's true initial frame (v4 and before) also counted i's own odometry jump, which no estimator can
  see; with exact odometry the two are the same.
- ``minik_v4``: on-board, pair fits are ranked (kept, adopted, chained) by their error 10 m from their data
  (``Weighting.rank_lever``), no longer at the trust gate's 3 m: a team spread over the arena no longer follows a
  fresh fit whose rotation is rough. Estimates, and so observations, differ from ``minik_v3`` once a pair has
  more than one fit; dynamics, rewards and the observation layout are unchanged. Later, the same observations
  with exact odometry (``odometry_noise=0``, the default): with noisy odometry a fit's rotation variance grows
  with its age by ``minik_env.estimation.heading_drift_rate`` (the frames turn apart), so fresh fits replace old
  ones sooner.
- ``minik_v3``: on-board, a robot is known only through trusted pair estimates (``Weighting.trust_sightings``):
  the known flags come on a few seconds later, and a first far sighting is no longer reported as knowledge.
  Dynamics, rewards and the observation layout are unchanged.
  Later, same observations on a perfect link (the default): on a lossy link (``comm_drop_rate`` or
  ``comm_delay_steps`` > 0) every robot's messages also carry its trusted estimates of its own pairs, which the
  others adopt where more certain than theirs (``minik_env.estimation.PairFits``), and a pair not yet trusted
  keeps ``window_s / (1 - comm_drop_rate)`` of correspondences: with 9 messages in 10 lost, teams connect again
  (they did not under the trust gate).
- ``minik_v2``: odometry integrates the commanded speeds by default (``odometry="encoder"``; ``minik_v1``
  integrated the true body velocity, now ``odometry="exact"``): observations differ from ``minik_v1`` only after
  a contact or a wall blocks a robot.
  Later, same observations, rewards and dynamics by default: the optional closeness term of the reward
  (``proximity_penalty``, ``proximity_margin``); random starts placed robot by robot where whole draws fail (large
  teams, e.g. N = 100, which raised before; every draw that succeeded before is unchanged); ``sensor=
  "marker_matched"``; ``connect_limit_s`` and the ``end_reason`` info of the last step; ``sensor="aruco_image"``
  poses nearly frontal markers that OpenCV's IPPE solver returned as
  NaN (they were lost from the estimates before).
- ``minik_v1``: ``goal_in_observation`` and ``max_robots`` (the goal block, padding); ``team_spec()``. The default
  observation layout is unchanged. Later, same observations and dynamics: the read-only state methods and
  ``np_random``; ``estimate_error`` is None (was NaN) for a robot that knows nobody; an action dict that omits a
  live agent raises ValueError (was a silent zero command).
- ``minik_v0``: first release.
"""

from __future__ import annotations

import difflib
import math
import warnings

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv
from pettingzoo.utils import parallel_to_aec

from minik_env.comm import CommChannel
from minik_env.config import EnvConfig
from minik_env.geometry import pairwise_distances, placement_errors, rotate, wrap_angle
from minik_env.observation import (
    BOUND,
    Estimates,
    ObservationLayout,
    ObservationProvider,
    OracleProvider,
    build_observations,
)
from minik_env.odometry import Odometry
from minik_env.rendering import View, render_frame
from minik_env.reward import closeness, team_reward
from minik_env.spec import TeamSpec
from minik_env.task import Task
from minik_env.world import World

RESET_OPTIONS = ("initial_poses",)


class MinikParallelEnv(ParallelEnv):
    """The minik realization environment (see the module docstring for the full card)."""

    metadata = {
        "name": "minik_v7",
        "render_modes": ["rgb_array", "human"],
        "render_fps": 10,
        "is_parallelizable": True,
    }

    def __init__(self, task: Task, config: EnvConfig | None = None) -> None:
        self.task = task
        self.config = config or EnvConfig()
        if self.task.collision_distance < 2 * self.config.radius - 1e-9:
            warnings.warn(f"collision_distance {self.task.collision_distance} is smaller than two robot radii "
                          f"({2 * self.config.radius}): the law's barrier will not keep bodies apart", stacklevel=2)
        n = task.n
        self.render_mode = self.config.render_mode
        self.possible_agents = [f"robot_{i}" for i in range(n)]
        self.agents: list[str] = []
        self._index = {a: i for i, a in enumerate(self.possible_agents)}
        self.layout = ObservationLayout(n, self.config.goal_in_observation, self.config.max_robots)
        obs_space = self.layout.space()
        act_space = spaces.Box(-1.0, 1.0, (2,), dtype=np.float32)
        self._observation_spaces = {a: obs_space for a in self.possible_agents}
        self._action_spaces = {a: act_space for a in self.possible_agents}
        self.state_space = spaces.Box(-BOUND, BOUND, (3 * n,), dtype=np.float32)
        self.world = World(n, self.config)
        self.provider = self._make_provider()
        self._rng = np.random.default_rng()
        self.odometry = Odometry(n, self.config.odometry_noise, self._rng)
        self.comm = self._make_comm()
        self._camera = self.config.sensor_config().camera
        self._view: View | None = None
        self._human_figure = None
        self._estimates: Estimates | None = None  # the provider's estimates of the last reset/step

    # --- spaces -----------------------------------------------------------------------------------------------
    def observation_space(self, agent: str) -> spaces.Box:
        return self._observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Box:
        return self._action_spaces[agent]

    def team_spec(self) -> TeamSpec:
        """What every robot is told before the start (controllers reset from it; see minik_env.spec)."""
        return TeamSpec.from_task(self.task, self.config, self.layout)

    # --- episode ----------------------------------------------------------------------------------------------
    def reset(self, seed: int | None = None, options: dict | None = None):
        options = check_reset_options(options)
        given = options.get("initial_poses")
        poses = None if given is None else self._check_initial_poses(given)  # validate before changing anything
        if poses is None:  # only random starts need room: an env always given its poses may have a tiny start square
            check_start_area(self.task.n, self.task.rho, self.task.collision_distance, self.config)
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        if poses is None:
            poses = self._random_poses()
        self.world.reset(poses)
        self.odometry = Odometry(self.task.n, self.config.odometry_noise, self._rng)
        self.odometry.reset()
        self.initial_poses = poses.copy()
        self.provider.reset(poses, self._rng)
        self.comm = self._make_comm()
        self.provider.update(poses, self.odometry.poses, 0.0)
        self.agents = self.possible_agents[:]
        self.step_count = 0
        self.time = 0.0
        self.hold = 0
        self.time_first_realized: float | None = None
        self.path_length = np.zeros(self.task.n)
        pair_d = self.task.pair_distances(poses[:, :2])  # (P,) true centre distances
        self.min_separation = float(pair_d.min())
        self._margins = self.task.margins_from_distances(pair_d)
        self._realized = bool(self.task.satisfied_margins(self._margins).all())
        estimates = self._estimates = self.provider.estimates()
        self._errors = self._compute_estimate_errors(estimates)
        self._view = None
        return self._observations(estimates), self._infos(estimates, {a: [] for a in self.agents})

    def step(self, actions: dict):
        if not self.agents:
            raise RuntimeError("step() called on a finished episode; call reset() first")
        command = self._check_actions(actions)
        v = command[:, 0] * self.config.v_max
        omega = command[:, 1] * self.config.omega_max
        before = self.world.poses
        new_contacts = self.world.step(v, omega)
        poses = self.world.poses
        # encoders count the commanded wheel turns; a contact or a wall shows up as drift, as on a real robot
        measured = (v, omega) if self.config.odometry == "encoder" else self.world.body_velocities.T
        self.odometry.update(*measured, self.config.dt)
        self.step_count += 1
        self.time = self.step_count * self.config.dt
        self.provider.update(poses, self.odometry.poses, self.time)
        self.path_length += np.hypot(*(poses[:, :2] - before[:, :2]).T)
        pair_d = self.task.pair_distances(poses[:, :2])  # (P,) true centre distances: margins, separation, reward
        self.min_separation = min(self.min_separation, float(pair_d.min()))

        prev_margins, self._margins = self._margins, self.task.margins_from_distances(pair_d)
        realized = self._realized = bool(self.task.satisfied_margins(self._margins).all())
        # once per step: observations, infos, errors and the read-only accessors share it
        estimates = self._estimates = self.provider.estimates()
        self._errors = self._compute_estimate_errors(estimates)
        self.hold = self.hold + 1 if realized else 0
        if realized and self.time_first_realized is None:
            self.time_first_realized = self.time
        success = self.hold >= self.config.hold_steps
        reward = team_reward(prev_margins, self._margins, self.task.rho, int(np.triu(new_contacts, 1).sum()),
                             success, self.config.progress_weight, self.config.collision_penalty,
                             self.config.success_bonus, self.config.proximity_penalty,
                             closeness(pair_d, 2.0 * self.config.radius, self.config.proximity_margin)
                             if self.config.proximity_penalty else 0.0)
        agents = self.agents
        limit = self.config.connect_limit_s
        unconnected = (limit is not None and self.time >= limit - 1e-9  # step_count * dt may round below it
                       and not (estimates.known | np.eye(self.task.n, dtype=bool)).all())
        truncate = (self.step_count >= self.config.max_steps or unconnected) and not success
        observations = self._observations(estimates)
        infos = self._infos(estimates, self.comm.deliver())
        rewards = {a: reward for a in agents}
        terminations = {a: success for a in agents}
        truncations = {a: truncate for a in agents}
        if success or truncate:
            reason = "realized" if success else "unconnected" if unconnected else "max_steps"
            for info in infos.values():
                info["end_reason"] = reason
            self.agents = []
        return observations, rewards, terminations, truncations, infos

    def state(self) -> np.ndarray:
        """True world poses ``(3 N,)`` float32: x, y, theta of robot 0, then robot 1, ..."""
        return self.world.poses.astype(np.float32).ravel()

    @property
    def realized(self) -> bool:
        """Whether the goal holds at the true positions now (evaluated once per reset/step)."""
        return self._realized

    @property
    def np_random(self) -> np.random.Generator:
        """The env's generator (start poses, sensor and odometry noise); ``reset(seed=...)`` replaces it.

        PettingZoo's wrappers draw from ``env.unwrapped.np_random`` (e.g. ``FrameSkipParallelV1`` with a range).
        """
        return self._rng

    # --- read-only state for the harness (copies: callers can never write into the episode) --------------------
    def true_poses(self) -> np.ndarray:
        """``(N, 3)`` float64 true world poses x, y, theta (theta in [-pi, pi))."""
        return self.world.poses

    def contacts(self) -> np.ndarray:
        """``(N, N)`` robot-robot contact begins since reset (symmetric, zero diagonal)."""
        return self.world.total_contacts

    def wall_contacts(self) -> np.ndarray:
        """``(N,)`` robot-wall contact begins since reset."""
        return self.world.wall_contacts

    def odometry_errors(self) -> np.ndarray:
        """``(N,)`` how far (m) each robot's odometry position is from its true one, both in its own initial frame
        F^i(0): what a push or a slide along a wall that the encoders did not count has left (0 with exact odometry
        and no odometry noise)."""
        self._current_estimates()  # the same error before the first reset as the other accessors
        truth = rotate(-self.initial_poses[:, 2], self.world.poses[:, :2] - self.initial_poses[:, :2])  # (N, 2)
        return np.hypot(*(self.odometry.poses[:, :2] - truth).T)

    def known_matrix(self) -> np.ndarray:
        """``(N, N)`` bool: whether robot i knows robot j now (the diagonal is True: a robot knows itself)."""
        known = self._current_estimates().known.copy()
        np.fill_diagonal(known, True)
        return known

    def estimated_views(self) -> np.ndarray:
        """``(N, N, 2)``: where robot i believes robot j is now, in i's current body frame (its ego view).

        Zeros where i does not know j and on the diagonal (a robot is at its own origin).
        """
        estimates = self._current_estimates()
        rel = np.where(estimates.known[..., None], estimates.rel, 0.0)
        rel[np.arange(self.task.n), np.arange(self.task.n)] = 0.0
        return rel

    def _current_estimates(self) -> Estimates:
        if self._estimates is None:
            raise RuntimeError("no estimates before the first reset(); call reset() first")
        return self._estimates

    def estimate_errors(self, provisional: bool = False) -> np.ndarray | None:
        """``(N, N)`` error (m) of where each robot places each other robot relative to itself, NaN where unknown
        (:func:`minik_env.geometry.placement_errors`); ``provisional=True``: of the provisional placements instead
        (``provisional_lever``; NaN elsewhere, all NaN where it is off).

        None for providers without initial-frame estimates (oracle). Evaluated once per reset/step.
        """
        if provisional and self._errors is not None:
            estimates = self._current_estimates()
            placed = np.zeros_like(estimates.known) if estimates.provisional is None else estimates.provisional
            return placement_errors(estimates.rel, placed, self.world.poses)
        return None if self._errors is None else self._errors.copy()

    def _compute_estimate_errors(self, estimates: Estimates) -> np.ndarray | None:
        if self.provider.initial_frame_positions() is None:  # oracle observations: nothing estimated
            return None
        return placement_errors(estimates.rel, estimates.known, self.world.poses)  # (N, N)

    # --- rendering --------------------------------------------------------------------------------------------
    def render(self):
        if self.render_mode is None:
            warnings.warn("render() called with render_mode=None; pass render_mode='rgb_array'", stacklevel=2)
            return None
        frame = self.render_frame()
        if self.render_mode == "rgb_array":
            return frame
        self._show(frame)
        return None

    def render_frame(self) -> np.ndarray:
        """The current frame as ``uint8 (render_size, render_size, 3)`` RGB, whatever the render mode."""
        poses = self.world.poses
        if self._view is None:
            # frame the start configuration with rho to spare: robots of a realization task stay near it
            self._view = View.around(self.initial_poses[:, :2], self.task.rho + 1.0, self.config.render_size)
        status = "realized" if self.realized else "not realized"
        caption = f"t = {self.time:6.1f} s   {status}   hold {self.hold}/{self.config.hold_steps}"
        return render_frame(poses, self.task, self._view, radius=self.config.radius,
                            fov=self._camera.horizontal_fov if self.config.observation == "onboard" else None,
                            camera_offset=self._camera.forward_offset,
                            arena=self.config.arena, show_rho=self.config.show_rho, caption=caption)

    def _show(self, frame: np.ndarray) -> None:
        # human mode through matplotlib: it works with any backend (a no-op window with Agg on headless machines)
        import matplotlib.pyplot as plt

        if self._human_figure is None:
            plt.ion()
            self._human_figure = plt.figure("minik")
            self._human_image = self._human_figure.gca().imshow(frame)
            self._human_figure.gca().axis("off")
        else:
            self._human_image.set_data(frame)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # Agg: "figure is non-interactive"
            plt.pause(1.0 / self.metadata["render_fps"])

    def close(self) -> None:
        if self._human_figure is not None:
            import matplotlib.pyplot as plt

            plt.close(self._human_figure)
            self._human_figure = None

    # --- internals --------------------------------------------------------------------------------------------
    def _make_provider(self) -> ObservationProvider:
        if self.config.observation == "oracle":
            return OracleProvider(self.config.oracle_noise)
        from minik_env.estimation import heading_drift_rate
        from minik_env.onboard import OnboardProvider

        return OnboardProvider(self.task.n, self.config.sensor_config(), self.config.estimator_config(),
                               sensor=self.config.sensor, heading_drift=heading_drift_rate(
                                   self.config.odometry_noise, self.config.omega_max, self.config.dt))

    def _observations(self, estimates: Estimates) -> dict[str, np.ndarray]:
        obs = build_observations(self.odometry.poses, estimates, self.task.A, self.task.rho, self.layout,
                                 self.task.collision_distance)
        return {a: obs[self._index[a]] for a in self.agents}

    def _make_comm(self) -> CommChannel:
        # its own child generator: the drops never shift the sensor, odometry or start draws
        return CommChannel(self.possible_agents, self.config.comm_delay_steps, self.config.comm_drop_rate,
                           self.config.comm_message_size, self._rng.spawn(1)[0])

    def _infos(self, estimates: Estimates, messages: dict[str, list]) -> dict[str, dict]:
        contacts = self.world.total_contacts.sum(axis=1)
        walls = self.world.wall_contacts
        known = estimates.known
        row_error = None
        if self._errors is not None:  # mean over the known robots of each row (the diagonal is NaN)
            finite = np.isfinite(self._errors)
            count = finite.sum(axis=1)
            total = np.where(finite, self._errors, 0.0).sum(axis=1)
            row_error = np.where(count > 0, total / np.maximum(count, 1), math.nan)  # (N,), NaN: knows nobody
        # one read-only copy shared by every agent: a copy each would take O(N^3) memory per step (4 GB at N = 1000)
        margins = self._margins.copy()
        margins.flags.writeable = False
        # Python numbers, converted once for all agents
        contacts, walls = contacts.tolist(), walls.tolist()
        known_others = (known.sum(axis=1) - np.diagonal(known)).tolist()
        errors = None if row_error is None else [v if math.isfinite(v) else None for v in row_error.tolist()]
        infos = {}
        for a in self.agents:
            i = self._index[a]
            info = {"collisions": int(contacts[i]), "wall_contacts": int(walls[i]), "realized": self._realized,
                    "hold": self.hold, "margins": margins, "time": self.time,
                    "known": int(known_others[i]), "messages": messages[a]}
            if errors is not None:  # None, not NaN, for a robot that knows nobody: NaN != NaN breaks seed tests
                info["estimate_error"] = errors[i]
            infos[a] = info
        return infos

    def _check_actions(self, actions: dict) -> np.ndarray:
        if not isinstance(actions, dict):
            raise ValueError(f"actions must be a dict keyed by agent, got {type(actions).__name__}")
        unknown = sorted(set(actions) - set(self.agents))
        if unknown:
            raise ValueError(f"actions for unknown or finished agents {unknown}; live agents: {self.agents}")
        missing = [a for a in self.agents if a not in actions]
        if missing:  # a silent zero command would hide a controller that forgot a robot
            raise ValueError(f"actions missing for live agents {missing}; every live agent needs an action")
        command = np.zeros((self.task.n, 2))
        try:  # every action at once; a ragged or odd one is found (and named) below
            values = np.asarray(list(actions.values()), dtype=np.float64)  # (A, 2)
        except (ValueError, TypeError):
            values = None
        if values is None or values.shape != (len(actions), 2) or not np.isfinite(values).all():
            for agent, action in actions.items():
                if np.shape(action) != (2,):
                    raise ValueError(f"action of {agent} must have shape (2,), got {np.shape(action)}")
                a = np.asarray(action, dtype=np.float64)
                if not np.all(np.isfinite(a)):
                    raise ValueError(f"action of {agent} is not finite: {a.tolist()}")
        if actions:
            command[[self._index[a] for a in actions]] = np.clip(values, -1.0, 1.0)
        return command

    def _check_initial_poses(self, poses) -> np.ndarray:
        return check_initial_poses(poses, self.task.n, self.config)

    def _random_poses(self) -> np.ndarray:
        return random_poses(self.task, self.config, self._rng)


def random_poses(task: Task, config: EnvConfig, rng: np.random.Generator) -> np.ndarray:
    """Random start poses ``(N, 3)`` of a reset without ``initial_poses``: positions uniform in :func:`start_box`, at
    least :func:`start_gap` apart, headings uniform."""
    n = task.n
    lo, hi = start_box(n, task.rho, config)
    min_gap = start_gap(task.collision_distance, config)
    for _ in range(10_000):
        xy = rng.uniform(lo, hi, size=(n, 2))
        if pairwise_distances(xy)[np.triu_indices(n, 1)].min() >= min_gap:
            theta = rng.uniform(-math.pi, math.pi, size=(n, 1))
            return np.concatenate([xy, theta], axis=1)
    # large teams: whole draws almost never clear every pair, so place the robots one at a time (a draw that
    # succeeded above is kept as it was: the same starts for every N that had them)
    placed = np.zeros((0, 2))
    for _ in range(n):
        for _ in range(1000):
            candidate = rng.uniform(lo, hi)
            if placed.size == 0 or np.hypot(*(placed - candidate).T).min() >= min_gap:
                placed = np.vstack([placed, candidate])
                break
        else:
            break
    if len(placed) == n:
        theta = rng.uniform(-math.pi, math.pi, size=(n, 1))
        return np.concatenate([placed, theta], axis=1)
    w, h = hi - lo
    raise RuntimeError(f"could not place {n} robots {min_gap:.2f} m apart in the {w:.2f} x {h:.2f} m start square "
                       f"(start_extent {config.start_extent}, arena {config.arena}); raise start_extent "
                       f"or enlarge the arena")


def check_reset_options(options: dict | None) -> dict:
    """The reset options as a dict: an unknown key close to a known one (``initial_pose``) is a ValueError naming the
    known one; other unknown keys are ignored with a warning (PettingZoo's API tests pass
    ``options={"options": 1}``)."""
    options = dict(options or {})
    unknown = sorted(set(options) - set(RESET_OPTIONS), key=str)
    for key in unknown:  # a typo of a known option would silently start from random poses
        close = difflib.get_close_matches(key, RESET_OPTIONS, n=1) if isinstance(key, str) else []
        if close:
            raise ValueError(f"unknown reset option {key!r}; did you mean {close[0]!r}? known: {list(RESET_OPTIONS)}")
    if unknown:  # a warning, not an error
        warnings.warn(f"ignoring unknown reset options {unknown}; known: {list(RESET_OPTIONS)}", stacklevel=3)
    return options


def check_initial_poses(poses, n: int, config: EnvConfig, name: str = "initial_poses") -> np.ndarray:
    """Validated start poses ``(N, 3)`` (a copy, headings wrapped; ``(N, 2)`` input gets headings 0).

    The rule of ``reset(options={"initial_poses": ...})``, a pure function so that suites check their layouts when
    they are parsed: shape ``(n, 2)`` or ``(n, 3)``, finite, no two bodies overlapping (centres ``>= 2 radius``
    apart), every body inside the arena. Errors start with ``name``.
    """
    poses = np.array(poses, dtype=float)  # a copy: the caller's array is never written
    if poses.ndim != 2 or poses.shape[0] != n or poses.shape[1] not in (2, 3):
        raise ValueError(f"{name} must have shape ({n}, 2) or ({n}, 3), got {poses.shape}")
    if not np.all(np.isfinite(poses)):
        raise ValueError(f"{name} contains NaN or infinite values")
    if poses.shape[1] == 2:
        poses = np.concatenate([poses, np.zeros((n, 1))], axis=1)
    poses[:, 2] = wrap_angle(poses[:, 2])
    d = pairwise_distances(poses[:, :2])[np.triu_indices(n, 1)]
    if np.any(d < 2 * config.radius):
        i, j = np.array(np.triu_indices(n, 1))[:, np.argmin(d)]
        raise ValueError(f"{name}: robots {i} and {j} overlap ({d.min():.3f} m apart, "
                         f"bodies need {2 * config.radius:.3f} m)")
    if config.arena is not None:
        xmin, xmax, ymin, ymax = config.arena
        r = config.radius
        outside = ((poses[:, 0] - r < xmin) | (poses[:, 0] + r > xmax) | (poses[:, 1] - r < ymin)
                   | (poses[:, 1] + r > ymax))
        if np.any(outside):
            raise ValueError(f"{name}: robots {np.flatnonzero(outside).tolist()} are outside the arena "
                             f"{config.arena}")
    return poses


def start_box(n: int, rho: float, config: EnvConfig) -> tuple[np.ndarray, np.ndarray]:
    """Corners ``(lo, hi)`` of the square of random starts: side ``start_extent`` (default rho * sqrt(N) + 2 m, the
    spread of the reference layouts for N = 5), centred in the arena and clipped to it two radii from the walls: a
    team spread over a whole large arena never meets."""
    r = config.radius
    side = config.start_extent or rho * math.sqrt(n) + 2.0
    centre = np.zeros(2)
    if config.arena is not None:
        xmin, xmax, ymin, ymax = config.arena
        centre = np.array([(xmin + xmax) / 2, (ymin + ymax) / 2])
    lo, hi = centre - side / 2, centre + side / 2
    if config.arena is not None:
        lo = np.maximum(lo, [xmin + 2 * r, ymin + 2 * r])
        hi = np.minimum(hi, [xmax - 2 * r, ymax - 2 * r])
    return lo, hi


def start_gap(collision_distance: float, config: EnvConfig) -> float:
    """Smallest centre distance between random starts: bodies apart, outside the barrier, and 0.1 m to spare."""
    r = config.radius
    return 2 * r + max(collision_distance - 2 * r, 0.0) + 0.1


def check_start_area(n: int, rho: float, collision_distance: float, config: EnvConfig) -> None:
    """Refuse a start square that cannot hold ``n`` random starts (a necessary condition: the disks of diameter
    :func:`start_gap` around the starts are disjoint and lie in the square grown by half a gap), naming what to
    change: ``start_extent`` when it is what limits the square, else the arena."""
    lo, hi = start_box(n, rho, config)
    gap = start_gap(collision_distance, config)
    w, h = hi - lo
    if n * math.pi * gap ** 2 / 4 <= (w + gap) * (h + gap):
        return
    need = gap * (math.sqrt(n * math.pi) / 2 - 1)  # side of the smallest square that passes this check
    if config.start_extent is not None and config.start_extent < need:
        raise ValueError(f"start_extent {config.start_extent:g} m is too small for {n} robots of radius "
                         f"{config.radius:g} m ({gap:.2f} m apart at the start): it needs at least {need:.2f} m")
    raise ValueError(f"the arena {config.arena} is too small for random starts of {n} robots of radius "
                     f"{config.radius:g} m ({gap:.2f} m apart)")


def raw_env(A, rho: float, collision_distance: float = 0.5, **config) -> MinikParallelEnv:
    """The parallel environment without wrappers (same as :func:`parallel_env`)."""
    return MinikParallelEnv(Task(A, rho, collision_distance), EnvConfig.from_kwargs(**config))


def parallel_env(A, rho: float, collision_distance: float = 0.5, **config) -> MinikParallelEnv:
    """``minik_env.parallel_env(A, rho, **config)``: the PettingZoo ``ParallelEnv`` (see the module card)."""
    return raw_env(A, rho, collision_distance, **config)


def env(A, rho: float, collision_distance: float = 0.5, **config):
    """The AEC version, through PettingZoo's ``parallel_to_aec``."""
    return parallel_to_aec(raw_env(A, rho, collision_distance, **config))
