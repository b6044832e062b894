"""K copies of one minik task stepped as arrays: on-board sensing at the throughput of a vectorised simulator.

====================  =====================================================================================
Import                ``from minik_env.batch import batched_env; env = batched_env(A, rho, num_envs=16)``
Copies                ``num_envs`` = K, 1 .. 32, every one the task ``(A, rho)`` with N robots, or each its own goal
                      A (same N, rho, collision distance and config) from an episode source
Actions               ``(K, N, 2)`` in [-1, 1] (clipped), as :func:`minik_env.parallel_env`'s per agent
Observations          ``(K, N, D)`` float32, D and layout of :func:`minik_env.parallel_env` with the same config
Rewards               ``(K,)`` the team reward of each copy; ``terminations``, ``truncations`` ``(K,)`` bool
====================  =====================================================================================

What it is: the VMAS design in numpy. The K copies are K teams of one world: one pymunk space whose teams never
touch (collision categories), one camera model call for all of them (:func:`minik_env.sensing.detect_teams`), one
frame estimator serving every robot of every team (:class:`minik_env.onboard.OnboardProvider` with ``teams=K``; with
oracle observations ``OracleProvider(teams=K)``),
and observations, rewards, goal tests and episode ends as ``(K, ...)`` arrays. Python runs once per step, not once
per copy.

**The same episodes as the env.** ``reset(seed=s)`` gives copy k the generator ``np.random.default_rng(s + k)`` and
draws its start, sensor and odometry noise from it exactly as ``parallel_env(A, rho, **config).reset(seed=s + k)``
does, and every copy's estimates run on its own episode clock: copy k's episodes are that env's episodes
(observations, rewards, ends and infos, to the bit; tests/test_batch.py, contacts included). A copy whose episode
ends is reset at once (*autoreset*, as stable-baselines3's ``VecEnv``): the observation returned for it is its next
episode's first, the final one is in ``infos["final_observation"]``; its next episodes draw from its generator as
the env's ``reset()`` without a seed does. One caveat: the copies share one pymunk space, whose contact solver
visits the contacts in an order that the other copies' shapes could change (``minik_env.world``, Teams); no test
has found a difference, but with contacts the guarantee is the same physics, not the same bits.

**A goal per copy** (``BatchedEnv(task, config, K, episodes=source)``): ``source(c)`` returns copy c's next episode,
``(A, rng)``: its goal ``(N, N)`` (checked as :class:`~minik_env.task.Task` checks one) and the generator the episode
draws from (``np.random.default_rng(seed)`` is ``parallel_env(A, rho, **config).reset(seed=seed)``'s). The batch
calls it for every copy at ``reset()`` (which then takes no seed: the source seeds) and for copy c at each of its
autoresets, so every episode of copy c is that env's episode, goal included. ``task`` still gives N, rho and the
collision distance of every copy; ``goals`` ``(K, N, N)`` holds each copy's current A, and the goal block of the
observation, the margins, the goal test and the reward all read it (:func:`minik_env.task.goal_margins`,
:func:`~minik_env.task.satisfied_from_margins` and :func:`~minik_env.observation.goal_block` over the copies' axis:
the env's own functions). :class:`training.vec_env.BatchedVecEnv` uses it to sample a task distribution.

**Infos** (a dict of arrays, one row per copy): ``time`` ``(K,)`` s of the episode (of the ended one where an
episode ended this step), ``hold`` ``(K,)``, ``realized`` ``(K,)``, ``collisions`` and ``wall_contacts`` ``(K, N)``
(contact begins so far), ``known`` ``(K, N)`` (how many robots each knows), on board ``estimate_error`` ``(K, N)``
(mean error of where it places the robots it knows relative to itself, m, as ``estimate_errors()`` of the env;
NaN while it knows nobody); where an episode ended:
``end_reason`` ``(K,)`` (``"realized"``, ``"max_steps"``, ``"unconnected"``; ``""`` for the others) and
``final_observation`` ``(K, N, D)`` (zeros for the others).

**Arguments** of ``batched_env(A, rho, collision_distance=0.5, num_envs=8, **config)``: those of
:func:`minik_env.parallel_env` (:class:`~minik_env.config.EnvConfig`): on-board observations (the default) with
the fast marker sensor (``"marker"`` or ``"marker_matched"``) and the lsq estimator, or ``observation="oracle"``
(with ``oracle_noise``); a perfect link (``comm_delay_steps=0``, ``comm_drop_rate=0``): anything else is refused,
naming it. No rendering, no radio
(``env.comm``): the batch is for sampling throughput; run :func:`minik_env.parallel_env` to watch or to talk.

Spaces as Gymnasium's vector envs name them: ``single_observation_space`` and ``single_action_space`` (one robot's,
those of each agent of the env), ``observation_space`` ``(K, N, D)`` and ``action_space`` ``(K, N, 2)``;
``possible_agents`` the env's agent names in the robot axis' order.

``reset(seed=None, options=None)``: ``options["initial_poses"]`` ``(K, N, 2 | 3)`` exact starts of every copy
(checked as the env checks them; unknown options as the env treats them; the start square must hold the team
even then, since every autoreset starts at random); returns ``(observations, infos)``. ``step(actions)`` returns
``(observations, rewards, terminations, truncations, infos)``. ``true_poses()`` ``(K, N, 3)``; ``goals``
``(K, N, N)`` each copy's current A.

**Version history**

- ``minik_batch_v4``: observations of ``minik_v7`` (provisional estimates by default, ``provisional_lever=2``).
- ``minik_batch_v3``: observations of ``minik_v6`` (the far-pair defaults ``trust_range_factor=1.25``,
  ``still_window_s=60``).
- ``minik_batch_v2``: observations of ``minik_v5`` (a new fit that falsifies a pair's estimate replaces it); the
  ``estimate_error`` info measures placements relative to each robot, as ``minik_v5``'s.
- ``minik_batch_v1``: observations of ``minik_v4`` (fits ranked at ``Weighting.rank_lever``).
- ``minik_batch_v0``: first release (observations of ``minik_v3``).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from gymnasium import spaces

from minik_env.config import EnvConfig
from minik_env.env import check_initial_poses, check_reset_options, check_start_area, random_poses
from minik_env.estimation import heading_drift_rate
from minik_env.geometry import placement_errors
from minik_env.observation import Estimates, ObservationLayout, OracleProvider, build_observations
from minik_env.odometry import Odometry
from minik_env.onboard import OnboardProvider
from minik_env.reward import closeness, team_reward
from minik_env.streams import StackedGenerators
from minik_env.task import Task, goal_margins, satisfied_from_margins
from minik_env.world import MAX_TEAMS, World

#: ``source(copy) -> (A (N, N), generator)``: a copy's next episode (see the module card, A goal per copy).
EpisodeSource = Callable[[int], tuple[np.ndarray, np.random.Generator]]


class BatchedEnv:
    """K copies of one task, stepped as arrays (see the module card)."""

    metadata = {"name": "minik_batch_v4", "render_modes": []}

    def __init__(self, task: Task, config: EnvConfig | None = None, num_envs: int = 8,
                 episodes: EpisodeSource | None = None) -> None:
        config = config or EnvConfig()
        if not (type(num_envs) is int and 1 <= num_envs <= MAX_TEAMS):
            raise ValueError(f"num_envs must be an integer in [1, {MAX_TEAMS}] (one pymunk collision category per "
                             f"copy), got {num_envs!r}")
        refused = {"comm_delay_steps": (config.comm_delay_steps, 0), "comm_drop_rate": (config.comm_drop_rate, 0.0),
                   "render_mode": (config.render_mode, None)}
        if config.observation == "onboard":
            refused["estimator"] = (config.estimator, "lsq")
        for name, (value, wanted) in refused.items():
            if value != wanted:
                raise ValueError(f"the batched env needs {name}={wanted!r}, got {value!r}; use "
                                 f"minik_env.parallel_env for it")
        if config.observation == "onboard" and config.sensor not in ("marker", "marker_matched"):
            raise ValueError(f"the batched env needs a fast marker sensor ('marker' or 'marker_matched'), got "
                             f"{config.sensor!r}; use minik_env.parallel_env for it")
        if episodes is not None and not callable(episodes):
            raise ValueError(f"episodes must be a callable source(copy) -> (A, generator), got {episodes!r}")
        self.task, self.config, self.num_envs, self.episodes = task, config, num_envs, episodes
        k, n = num_envs, task.n
        self.n = n
        self.layout = ObservationLayout(n, config.goal_in_observation, config.max_robots)
        self.possible_agents = [f"robot_{i}" for i in range(n)]  # the env's agents, in the robot axis' order
        # as Gymnasium's vector envs: one robot's spaces, and the batch's (copies, robots, ...)
        self.single_observation_space = self.layout.space()
        self.single_action_space = spaces.Box(-1.0, 1.0, (2,), dtype=np.float32)
        box = self.single_observation_space
        self.observation_space = spaces.Box(np.broadcast_to(box.low, (k, n) + box.shape),
                                            np.broadcast_to(box.high, (k, n) + box.shape), dtype=np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (k, n, 2), dtype=np.float32)
        self._teams = np.repeat(np.arange(k), n)  # (K N,) the copy of every robot row
        self.world = World(k * n, config, teams=self._teams)
        self.provider = (OracleProvider(config.oracle_noise, teams=k) if config.observation == "oracle" else
                         OnboardProvider(k * n, config.sensor_config(), config.estimator_config(), config.sensor,
                                         heading_drift=heading_drift_rate(config.odometry_noise, config.omega_max,
                                                                          config.dt), teams=k))
        self._upper = np.triu_indices(n, 1)
        self._rngs: list[np.random.Generator] = [np.random.default_rng() for _ in range(k)]
        self.goals = np.repeat(task.A[None], k, axis=0)  # (K, N, N) each copy's A (the task's unless a source's)
        self._started = False

    # --- episode ------------------------------------------------------------------------------------------------
    def reset(self, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
        """Start every copy (module card); ``seed`` s gives copy k ``default_rng(s + k)``; with an episode source
        every copy's goal and generator come from it (and ``seed`` must be None)."""
        k, n, config = self.num_envs, self.n, self.config
        given = check_reset_options(options).get("initial_poses")
        # every autoreset starts at random: the start square must hold the team even when this reset's are given
        check_start_area(n, self.task.rho, self.task.collision_distance, config)
        if given is not None:  # validate before changing anything
            given = np.asarray(given, dtype=float)
            if given.ndim != 3 or given.shape[0] != k:
                raise ValueError(f"initial_poses must have shape ({k}, {n}, 2) or ({k}, {n}, 3), got {given.shape}")
            starts = np.stack([check_initial_poses(p, n, config, f"initial_poses[{c}]") for c, p in enumerate(given)])
        if self.episodes is not None and seed is not None:
            raise ValueError("a batched env with an episode source takes no reset seed: the source gives every "
                             "episode its generator (seed the source)")
        if self.episodes is not None:
            drawn = [self._next_episode(c) for c in range(k)]
            self.goals = np.stack([goal for goal, _ in drawn])  # (K, N, N)
            self._rngs = [rng for _, rng in drawn]
        if seed is not None:
            self._rngs = [np.random.default_rng(seed + c) for c in range(k)]
        if given is None:
            starts = np.stack([random_poses(self.task, config, rng) for rng in self._rngs])  # (K, N, 3)
        self.world.reset(starts.reshape(k * n, 3))
        self.odometry = Odometry(k * n, config.odometry_noise, StackedGenerators(self._rngs, axis=1))
        self.provider.reset(starts.reshape(k * n, 3), self._rngs)
        for rng in self._rngs:
            rng.spawn(1)  # the env spawns its radio's generator here: the same children for every later episode
        self.provider.update(starts.reshape(k * n, 3), self.odometry.poses, 0.0)
        self.initial_poses = starts
        self.step_count = np.zeros(k, dtype=int)
        self.hold = np.zeros(k, dtype=int)
        self._margins = self._pair_margins(self.true_poses(), self.goals)  # (K, P)
        self._realized = satisfied_from_margins(self._margins, self.goals).all(axis=-1)  # (K,)
        self._started = True
        estimates = self.provider.estimates()
        return self._observations(estimates), self._infos(estimates)

    def step(self, actions) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict]:
        if not self._started:
            raise RuntimeError("step() before reset(); call reset() first")
        k, n, config = self.num_envs, self.n, self.config
        command = np.asarray(actions, dtype=np.float64)
        if command.shape != (k, n, 2):
            raise ValueError(f"actions must have shape ({k}, {n}, 2) (copies, robots, [v, omega]), got "
                             f"{command.shape}")
        if not np.all(np.isfinite(command)):
            bad = np.argwhere(~np.isfinite(command).all(axis=-1))[:, :2]
            raise ValueError(f"actions must be finite; (copy, robot) {bad.tolist()} are not")
        command = np.clip(command, -1.0, 1.0).reshape(k * n, 2)
        v, omega = command[:, 0] * config.v_max, command[:, 1] * config.omega_max
        new_contacts = self.world.step(v, omega)  # (K N, K N), zero between copies
        measured = (v, omega) if config.odometry == "encoder" else self.world.body_velocities.T
        self.odometry.update(*measured, config.dt)
        self.step_count += 1
        poses = self.true_poses()  # (K, N, 3)
        # each copy's estimates on its own episode clock, as the env's (its time stamps restart with the episode)
        self.provider.update(poses.reshape(k * n, 3), self.odometry.poses, self.step_count * config.dt)
        prev_margins, self._margins = self._margins, self._pair_margins(poses, self.goals)
        realized = self._realized = satisfied_from_margins(self._margins, self.goals).all(axis=-1)  # (K,)
        self.hold = np.where(realized, self.hold + 1, 0)
        success = self.hold >= config.hold_steps
        contacts = np.triu(new_contacts, 1).sum(axis=1).reshape(k, n).sum(axis=1)  # (K,) new pair contacts
        close = 0.0
        if config.proximity_penalty:
            close = closeness(self._distances(poses), 2.0 * config.radius, config.proximity_margin)
        rewards = team_reward(prev_margins, self._margins, self.task.rho, contacts, success, config.progress_weight,
                              config.collision_penalty, config.success_bonus, config.proximity_penalty, close)
        estimates = self.provider.estimates()
        time = self.step_count * config.dt
        unconnected = np.zeros(k, dtype=bool)
        if config.connect_limit_s is not None:
            everyone = (estimates.known | np.eye(n, dtype=bool)).all(axis=(1, 2))  # (K,)
            unconnected = (time >= config.connect_limit_s - 1e-9) & ~everyone
        truncations = (self.step_count >= config.max_steps) | unconnected
        truncations &= ~success
        observations = self._observations(estimates)
        infos = self._infos(estimates)
        done = success | truncations
        if done.any():
            infos["end_reason"] = np.where(success, "realized", np.where(unconnected, "unconnected",
                                                                         np.where(done, "max_steps", "")))
            infos["final_observation"] = np.where(done[:, None, None], observations, 0.0).astype(np.float32)
            for c in np.flatnonzero(done).tolist():
                self._restart(c)
            estimates = self.provider.estimates()
            observations = np.where(done[:, None, None], self._observations(estimates), observations)
        return observations, np.asarray(rewards, dtype=float), success, truncations, infos

    def close(self) -> None:
        """Nothing to release (no window, no worker); for symmetry with the env."""

    def _restart(self, c: int) -> None:
        """Copy c's next episode, drawn from its generator as the env's ``reset()`` without a seed (with an episode
        source: its next goal and generator, as a new env's ``reset(seed=...)``)."""
        if self.episodes is not None:
            self.goals[c], self._rngs[c] = self._next_episode(c)
            self.odometry.rng.replace(c, self._rngs[c])
        n, config, rng = self.n, self.config, self._rngs[c]
        start = random_poses(self.task, config, rng)
        self.world.replace(c, start)
        rows = np.arange(c * n, (c + 1) * n)
        self.odometry.reset(rows)
        self.provider.restart_team(c, rng)
        rng.spawn(1)  # the env's radio generator (see reset)
        self.initial_poses[c] = start
        self.step_count[c] = 0
        self.provider.update_team(c, start, self.odometry.poses, self.step_count * config.dt)
        self.hold[c] = 0
        self._margins[c] = self._pair_margins(start[None], self.goals[c])[0]
        self._realized[c] = satisfied_from_margins(self._margins[c], self.goals[c]).all()

    def _next_episode(self, c: int) -> tuple[np.ndarray, np.random.Generator]:
        """Copy c's next (A, generator) from the episode source, checked."""
        goal, rng = self.episodes(c)
        goal = np.asarray(goal)
        if goal.shape != (self.n, self.n):
            raise ValueError(f"the episode source gave copy {c} a goal of shape {goal.shape}; every copy of this "
                             f"batch has {self.n} robots: ({self.n}, {self.n})")
        if not isinstance(rng, np.random.Generator):
            raise ValueError(f"the episode source must give a numpy Generator with the goal, got {rng!r}")
        return Task(goal, self.task.rho, self.task.collision_distance).A, rng  # checked as the env checks its A

    # --- read-outs ----------------------------------------------------------------------------------------------
    def true_poses(self) -> np.ndarray:
        """``(K, N, 3)`` true world poses x, y, theta of every copy (theta in [-pi, pi))."""
        return self.world.poses.reshape(self.num_envs, self.n, 3)

    def _distances(self, poses: np.ndarray) -> np.ndarray:
        i, j = self._upper
        diff = poses[:, i, :2] - poses[:, j, :2]  # (K, P, 2)
        # C order (fancy indexing gives pair-major strides): each row then sums as the env's (P,) array does
        return np.ascontiguousarray(np.hypot(diff[..., 0], diff[..., 1]))  # (K, P)

    def _pair_margins(self, poses: np.ndarray, goals: np.ndarray) -> np.ndarray:
        """poses ``(K, N, 3)``, goals ``(K, N, N)`` (or ``(N, N)``) -> ``(K, P)`` signed margins."""
        return goal_margins(self._distances(poses), goals, self.task.rho)

    def _observations(self, estimates: Estimates) -> np.ndarray:
        odometry = self.odometry.poses.reshape(self.num_envs, self.n, 3)
        return build_observations(odometry, estimates, self.goals, self.task.rho, self.layout,
                                  self.task.collision_distance)

    def _infos(self, estimates: Estimates) -> dict:
        k, n = self.num_envs, self.n
        known = estimates.known.sum(axis=-1) - estimates.known[:, np.arange(n), np.arange(n)]
        infos = {"time": self.step_count * self.config.dt, "hold": self.hold.copy(), "realized": self._realized.copy(),
                 "collisions": self.world.total_contacts.sum(axis=1).reshape(k, n),
                 "wall_contacts": self.world.wall_contacts.reshape(k, n), "known": known}
        if self.provider.initial_frame_positions() is not None:  # None with oracle observations
            errors = placement_errors(estimates.rel, estimates.known, self.true_poses())  # (K, N, N), NaN: unknown
            finite = np.isfinite(errors)
            with np.errstate(invalid="ignore"):
                infos["estimate_error"] = np.where(finite, errors, 0.0).sum(axis=-1) / finite.sum(axis=-1)
        return infos


def batched_env(A, rho: float, collision_distance: float = 0.5, num_envs: int = 8, **config) -> BatchedEnv:
    """``batched_env(A, rho, num_envs=K, **config)``: K copies of the task stepped as arrays (see the card)."""
    return BatchedEnv(Task(A, rho, collision_distance), EnvConfig.from_kwargs(**config), num_envs)


__all__ = ["BatchedEnv", "batched_env"]
