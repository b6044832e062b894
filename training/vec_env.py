"""Parameter sharing for stable-baselines3: every robot of every env copy is one slot of one ``VecEnv``.

Card
----
``MinikVecEnv(distribution, copies=8, subprocess=False, workers=2, base=None)`` is a
``stable_baselines3.common.vec_env.VecEnv`` with ``num_envs = sum of N over the copies``: copy c holds
``distribution.robots[c % len(robots)]`` robots for its whole life, and each of its episodes is a fresh
:class:`TaskDistribution` draw (goal, rho, body, noise, start). Slot order: copy 0's robots 0..N-1, then copy 1's, ...

- **Observations** ``(num_envs, D)`` float32: :func:`controllers.ppo.policy_features` of the env's goal layout
  (``goal_in_observation=True``, ``max_robots`` = the distribution's slots), exactly what ``ppo:PATH`` feeds the
  network at evaluation. Training never reads ``state()`` or true positions; the reward (the env's) does.
- **Actions** ``(num_envs, 2)`` in [-1, 1] (the env clips). With ``base=Base("law")`` every copy runs its own
  instance of the base controller (reset from the episode's team spec after the warm-up): the observation gets the
  base's action appended and the env receives ``clip(base + scale * action, -1, 1)``, exactly as ``ppo:PATH`` does
  with a residual model; with ``Base("planner", mode="target")`` the observation gets the planner's intent (its
  target for the robot) appended and the env receives the action itself (a guided policy).
- **Rewards**: the env's cooperative team reward, the same for every robot of a copy.
- **Episode ends** (every robot of a copy at once): ``dones`` is True for the copy's slots, each slot's info holds
  ``terminal_observation`` (the final observation; the returned one is the next episode's first), and
  ``TimeLimit.truncated`` is True exactly when the episode ended by the step limit and not by success, so that
  PPO bootstraps the value there. The infos are the final step's (the env's per-agent infos plus ``is_success`` and
  ``episode = {r, l, t}``); the next episode's reset infos are in ``reset_infos``.
- **Discovery warm-up** (on-board sensing, ``warmup=True``): after ``reset`` the robots first run the discovery motion
  (``discovery+stop``: turn, explore, wait) until every robot knows every other, and the learning episode starts
  from there; the policy is evaluated the same way, as ``discovery+ppo:PATH``. A draw whose team does not connect
  within ``warmup_max_s``, or that ends during the warm-up, is replaced by the next draw (``warmup_redraws`` counts
  them).
- **Curriculum** (``distribution.curriculum_timesteps``): the trainer calls ``set_progress(timesteps / K)``; episodes
  drawn after that start closer together (see :class:`TaskDistribution`).
- **Seeding**: ``seed(s)`` gives copy c the generator ``SeedSequence([s, c])`` from its next reset on, so a rollout is
  reproducible and the same in-process and in subprocesses. ``subprocess=True`` runs the copies in ``workers``
  spawned processes (copies split in contiguous blocks), step for step equal to in-process.

``BatchedVecEnv(task, config, copies=32, workers=1)`` is the same slot layout over K copies of *one* task stepped as
arrays (:class:`minik_env.batch.BatchedEnv`, the fast sampler): features of the goal layout, the copy's team reward on
its robots' slots, ``terminal_observation``, ``TimeLimit.truncated``, ``is_success`` and ``episode`` where a copy's
episode ends (it is reset at once; the other infos are empty: no per-agent env infos, no ``reset_infos``). No
discovery warm-up (an episode starts at the reset); ``workers=W`` splits the copies over W spawned processes, one
batch of at most 32 each, step for step equal to in-process (``seed(s)`` gives copy c the env's ``reset(seed=s + c)``
either way).

``BatchedVecEnv.from_distribution(distribution, copies=32, workers=1)`` runs it over a :class:`TaskDistribution`
(``minik train --sampler batched``): every copy draws its episodes with :meth:`TaskDistribution.draw_episode` from
``SeedSequence([s, c])`` as ``EpisodeCopy`` does (:class:`DistributionEpisodes`, the batch's episode source: a new
goal per episode, each copy its own), so with the same seed its slots give ``MinikVecEnv``'s features, rewards, dones
and end infos, to the bit (tests/test_training.py; the batch's one caveat: its copies share one pymunk space, whose
contact order the other copies' shapes could change; no test has found a difference). It runs the distributions
one batch can hold, and :meth:`BatchedVecEnv.check_distribution` refuses the others by field before anything is
built: one N (``robots`` of length 1), one rho (low == high), one body, one noise level (low == high), no curriculum,
no base controller, and on board ``warmup=False`` (a copy warming up cannot hold back the others' slots; oracle
observations need no warm-up). For those, use ``MinikVecEnv``.
"""

from __future__ import annotations

import math
import multiprocessing
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env import VecEnv

import minik_env
from controllers.base import make_controller, receive_messages, send_messages
from controllers.discovery import Discovery
from controllers.ppo import BASE_MODES, base_features, check_base, policy_features, residual_action
from controllers.random_policy import StopController
from minik_env import tasks
from minik_env.batch import BatchedEnv
from minik_env.observation import OWN, ObservationLayout
from minik_env.world import MAX_TEAMS

MAX_REDRAWS = 100  # consecutive draws replaced during the warm-up before a distribution is declared unusable


@dataclass(frozen=True)
class TaskDistribution:
    """What a training episode is drawn from.

    robots: N of each env copy (cycled over the copies); max_robots: observation slots M (None: max of robots).
    rho: (low, high) of the uniform threshold (m). bodies: ((radius, collision distance), ...) drawn uniformly (the
    reference robots: (0.21, 0.5); the seed's turtlesim: (0.5, 1.0)). connected_fraction: share of goals drawn
    connected (``random_feasible(connected=True)``); the rest are any rho-disk graph. Goals: ``random_feasible`` in
    its default square of side ``rho sqrt(N)``. Starts: the env's random starts (uniform headings, positions uniform
    in a square of side ``rho sqrt(N) + 2`` m at the arena centre, no overlap). observation: ``onboard`` or
    ``oracle``; noise: (low, high) of the uniform ``gaussian_relative`` level (on-board) or of ``oracle_noise`` (m).
    episode_s: step limit of an episode (s, discovery included); warmup: run the discovery motion first
    (on-board); warmup_max_s: give up a draw whose team is not connected by then. curriculum_timesteps: 0 (off) or
    K: the square of random starts grows linearly from half the env's default side to the full side over the first
    K training timesteps (closer starts: the team connects sooner and the goal is nearer), as set by
    :meth:`MinikVecEnv.set_progress`; validation always draws from the full distribution. proximity_penalty: the
    env's ``proximity_penalty`` reward weight (0: off; the closeness term of :mod:`minik_env.reward`, 0.1 m margin).
    """

    robots: tuple[int, ...] = (3,)
    max_robots: int | None = None
    rho: tuple[float, float] = (3.0, 3.0)
    bodies: tuple[tuple[float, float], ...] = ((0.21, 0.5),)
    connected_fraction: float = 0.5
    observation: str = "onboard"
    noise: tuple[float, float] = (0.05, 0.05)
    episode_s: float = 120.0
    warmup: bool = True
    warmup_max_s: float = 120.0
    curriculum_timesteps: int = 0
    proximity_penalty: float = 0.0

    def __post_init__(self) -> None:
        if not self.robots or not all(type(n) is int and 2 <= n <= 100 for n in self.robots):
            raise ValueError(f"robots must be integers in [2, 100], got {self.robots!r}")
        if self.max_robots is not None and not (type(self.max_robots) is int and self.max_robots >= max(self.robots)):
            raise ValueError(f"max_robots must be >= every N of robots {self.robots}, got {self.max_robots!r}")
        for name in ("rho", "noise"):
            low, high = getattr(self, name)
            if not (math.isfinite(low) and math.isfinite(high) and 0 <= low <= high):
                raise ValueError(f"{name} must be a range (low, high) with 0 <= low <= high, got {getattr(self, name)}")
        if not self.bodies or any(not (0 < r and 2 * r <= c + 1e-9 and c < self.rho[0]) for r, c in self.bodies):
            raise ValueError(f"bodies must be (radius, collision distance) pairs with 2 radius <= collision distance "
                             f"< rho low ({self.rho[0]}), got {self.bodies!r}")
        if not 0 <= self.connected_fraction <= 1:
            raise ValueError(f"connected_fraction must be in [0, 1], got {self.connected_fraction!r}")
        if self.observation not in ("onboard", "oracle"):
            raise ValueError(f"observation must be 'onboard' or 'oracle', got {self.observation!r}")
        if not (self.episode_s > 0 and self.warmup_max_s > 0):
            raise ValueError("episode_s and warmup_max_s must be > 0")
        if not (type(self.curriculum_timesteps) is int and 0 <= self.curriculum_timesteps <= 10**10):
            raise ValueError(f"curriculum_timesteps must be an integer in [0, 1e10], got {self.curriculum_timesteps!r}")
        if not (isinstance(self.proximity_penalty, (int, float)) and 0 <= self.proximity_penalty < math.inf):
            raise ValueError(f"proximity_penalty must be a finite number >= 0, got {self.proximity_penalty!r}")

    @property
    def slots(self) -> int:
        return self.max_robots or max(self.robots)

    @property
    def feature_size(self) -> int:
        return ObservationLayout(2, goal=True, max_robots=self.slots).size - OWN

    def draw_episode(self, n: int, rng: np.random.Generator, progress: float = 1.0) -> EpisodeDraw:
        """One episode of ``n`` robots drawn from ``rng``, in this order: rho, body, connected or not, the goal
        (``tasks.random_feasible``), the noise level, the seed of the env's reset. ``progress`` in [0, 1] is how far
        the curriculum has come (1: the full distribution). Every sampler draws its episodes here (``EpisodeCopy``,
        ``BatchedVecEnv.from_distribution``, the validation set), so that equal generators give equal episodes."""
        rho = float(rng.uniform(*self.rho))
        radius, collision = self.bodies[int(rng.integers(len(self.bodies)))]
        connected = bool(rng.random() < self.connected_fraction)
        A, _ = tasks.random_feasible(n, rho, rng, min_separation=collision + 0.1, connected=connected)
        level = float(rng.uniform(*self.noise))
        extent = None  # the env's default square of random starts
        if self.curriculum_timesteps and progress < 1.0:
            extent = (rho * math.sqrt(n) + 2.0) * (0.5 + 0.5 * max(progress, 0.0))  # default side: rho sqrt(N) + 2
        return EpisodeDraw(A, rho, (float(radius), float(collision)), level, extent, int(rng.integers(2**31)))

    def env_kwargs(self, radius: float, noise: float, extent: float | None = None) -> dict[str, Any]:
        """The env settings of an episode with this body radius, noise level and start square (everything of
        :func:`minik_env.parallel_env` but the goal, rho and collision distance)."""
        noise_key = "noise_level" if self.observation == "onboard" else "oracle_noise"
        return {"radius": radius, "observation": self.observation,
                "max_steps": max(1, round(self.episode_s / minik_env.EnvConfig.dt)), "goal_in_observation": True,
                "max_robots": self.slots, "start_extent": extent, "proximity_penalty": float(self.proximity_penalty),
                "provisional_lever": None, noise_key: noise}

    def episode_env(self, episode: EpisodeDraw) -> minik_env.MinikParallelEnv:
        """The env of a drawn episode (reset it with ``seed=episode.seed``)."""
        radius, collision = episode.body
        return minik_env.parallel_env(episode.A, episode.rho, collision,
                                      **self.env_kwargs(radius, episode.noise, episode.extent))

    def make_env(self, n: int, rng: np.random.Generator, progress: float = 1.0) -> minik_env.MinikParallelEnv:
        """One episode's env, drawn from ``rng`` (:meth:`draw_episode`, whose reset seed it leaves unused)."""
        return self.episode_env(self.draw_episode(n, rng, progress))


@dataclass(frozen=True, eq=False)
class EpisodeDraw:
    """One training episode drawn by :meth:`TaskDistribution.draw_episode`: goal ``A`` ``(N, N)``, ``rho`` (m),
    ``body`` (radius, collision distance) (m), ``noise`` level, ``extent`` (side of the square of random starts, m;
    None: the env's default) and ``seed``, the env's ``reset(seed=...)`` (its start, sensor and odometry noise)."""

    A: np.ndarray
    rho: float
    body: tuple[float, float]
    noise: float
    extent: float | None
    seed: int


@dataclass(frozen=True)
class Base:
    """A policy's base controller (see controllers.ppo): its spec and how the network uses it, ``mode``
    ``residual`` (the network corrects the base's action: the robot sends ``clip(base + scale * action, -1, 1)``)
    or ``target`` (the network reads the planner's intent and acts alone; ``scale`` is unused)."""

    spec: str
    mode: str = "residual"
    scale: float = 1.0

    def __post_init__(self) -> None:
        check_base(self.spec, self.mode)  # a bad spec or mode fails here
        if not 0 < self.scale <= 2:
            raise ValueError(f"residual scale must be in (0, 2], got {self.scale!r}")


class EpisodeCopy:
    """One env copy: draws episodes, runs the warm-up, and steps its N robots as N slots."""

    def __init__(self, distribution: TaskDistribution, n: int, copy_index: int, base: Base | None = None) -> None:
        self.distribution, self.n, self.copy_index, self.base = distribution, n, copy_index, base
        self.base_controller = None
        self.base_actions: np.ndarray | None = None  # (N, 2)
        self.base_features: np.ndarray | None = None  # (N, BASE_MODES[mode])
        self.agents = [f"robot_{i}" for i in range(n)]
        self.rng = np.random.default_rng()
        self.env: minik_env.MinikParallelEnv | None = None
        self.raw: dict[str, np.ndarray] = {}
        self.warmup_redraws = 0
        self.progress = 1.0  # of the curriculum (MinikVecEnv.set_progress)
        self.episode_return = 0.0
        self.episode_steps = 0

    def seed(self, seed: int) -> None:
        self.rng = np.random.default_rng(np.random.SeedSequence([seed, self.copy_index]))

    def reset(self) -> tuple[np.ndarray, list[dict]]:
        """Draw episodes until one is ready to learn from; its features ``(N, D)`` and reset infos."""
        for _ in range(MAX_REDRAWS):
            if self.env is not None:
                self.env.close()
            episode = self.distribution.draw_episode(self.n, self.rng, self.progress)
            self.env = self.distribution.episode_env(episode)
            observations, infos = self.env.reset(seed=episode.seed)
            if self.distribution.warmup and self.distribution.observation == "onboard":
                observations, infos = self._warm_up(observations, infos)
            if observations is not None:
                break
            self.warmup_redraws += 1
        else:
            raise RuntimeError(f"{MAX_REDRAWS} draws in a row were not ready to learn from (the team did not connect "
                               f"within warmup_max_s, or the episode ended during the discovery warm-up: is episode_s "
                               f"({self.distribution.episode_s} s) long enough?)")
        self.raw = observations
        self.episode_return, self.episode_steps = 0.0, 0
        if self.base is not None:
            self.base_controller = make_controller(self.base.spec)
            self.base_controller.reset(self.env.team_spec())
            self._update_base()
        return self.features(), [infos[a] for a in self.agents]

    def _update_base(self) -> None:
        self.base_actions, self.base_features = base_features(self.base_controller, self.raw, self.agents,
                                                              self.base.mode)
        send_messages(self.base_controller, self.env.comm)  # the planner's broadcasts go through the env's link

    def _warm_up(self, observations: dict, infos: dict) -> tuple[dict | None, dict]:
        """Discovery motion until everyone knows everyone; (None, {}) when the draw must be replaced."""
        discovery = Discovery(StopController())
        discovery.reset(self.env.team_spec())
        limit = round(self.distribution.warmup_max_s / self.env.config.dt)
        for _ in range(limit):
            if all(phase == "task" for phase in discovery.phases.values()):
                return observations, infos
            observations, _, _, _, infos = self.env.step(discovery(observations))
            if not self.env.agents:
                return None, {}
        return None, {}

    def features(self) -> np.ndarray:
        return policy_features(np.stack([self.raw[a] for a in self.agents]), self.base_features)

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict]]:
        """Actions ``(N, 2)`` -> features ``(N, D)``, rewards ``(N,)``, dones ``(N,)``, infos (final step's)."""
        if self.base is not None and self.base.mode == "residual":
            actions = residual_action(self.base_actions, actions, self.base.scale)
        observations, rewards, terms, truncs, infos = self.env.step(
            {a: actions[i] for i, a in enumerate(self.agents)})
        if self.base is not None:
            receive_messages(self.base_controller, infos)
        reward = float(rewards[self.agents[0]])
        self.episode_return += reward
        self.episode_steps += 1
        self.raw = observations
        infos = [dict(infos[a]) for a in self.agents]
        if self.env.agents:
            if self.base is not None:
                self._update_base()
            return self.features(), np.full(self.n, reward, dtype=np.float32), np.zeros(self.n, dtype=bool), infos
        terminated = bool(terms[self.agents[0]])
        truncated = bool(truncs[self.agents[0]]) and not terminated
        final = self.features()
        episode = {"r": self.episode_return, "l": self.episode_steps, "t": self.env.time}
        for i, info in enumerate(infos):
            info.update({"terminal_observation": final[i], "TimeLimit.truncated": truncated,
                         "is_success": terminated, "episode": episode})
        features, reset_infos = self.reset()
        for info, reset_info in zip(infos, reset_infos):
            info["reset_info"] = reset_info
        return features, np.full(self.n, reward, dtype=np.float32), np.ones(self.n, dtype=bool), infos


def _serve(remote, handlers: dict) -> None:
    """A worker process's loop: answer each ``(command, data)`` with ``handlers[command](data)`` until ``close``."""
    try:
        while True:
            command, data = remote.recv()
            if command == "close":
                remote.send(None)
                break
            remote.send(handlers[command](data))
    except (EOFError, KeyboardInterrupt):
        pass


def _worker(remote, distribution: TaskDistribution, sizes: list[int], first_copy: int, base: Base | None) -> None:
    copies = [EpisodeCopy(distribution, n, first_copy + k, base) for k, n in enumerate(sizes)]

    def seed(value: int) -> None:
        for copy in copies:
            copy.seed(value)

    def progress(value: float) -> None:
        for copy in copies:
            copy.progress = value

    _serve(remote, {
        "step": lambda data: [copy.step(a) for copy, a in zip(copies, np.split(data, np.cumsum(sizes)[:-1]))],
        "reset": lambda data: [copy.reset() for copy in copies],
        "seed": seed, "progress": progress,
        "redraws": lambda data: sum(copy.warmup_redraws for copy in copies)})


class _Slots(VecEnv):
    """What the robot slots of minik's VecEnvs do not have: per-slot attributes and methods (SB3 asks for
    ``render_mode`` only)."""

    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        if attr_name == "render_mode":
            return [None for _ in self._get_indices(indices)]
        raise AttributeError(f"{type(self).__name__} slots expose no attribute {attr_name!r}")

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        raise AttributeError(f"{type(self).__name__} slots have no settable attribute {attr_name!r}")

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs) -> list[Any]:
        raise AttributeError(f"{type(self).__name__} slots have no method {method_name!r}")

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]


def _close_workers(remotes: list, processes: list) -> None:
    """Ask every worker process to stop, then wait a little for it (terminate one that hangs)."""
    for remote in remotes:
        try:
            remote.send(("close", None))
            remote.recv()
        except (BrokenPipeError, EOFError):
            pass
    for process in processes:
        process.join(timeout=5)
        if process.is_alive():
            process.terminate()


class MinikVecEnv(_Slots):
    """Every robot of ``copies`` env copies as one slot of an SB3 ``VecEnv`` (see the module card)."""

    def __init__(self, distribution: TaskDistribution, copies: int = 8, subprocess: bool = False,
                 workers: int = 2, base: Base | None = None) -> None:
        if not (type(copies) is int and 1 <= copies <= 1024):
            raise ValueError(f"copies must be an integer in [1, 1024], got {copies!r}")
        if not (type(workers) is int and 1 <= workers <= 64):
            raise ValueError(f"workers must be an integer in [1, 64], got {workers!r}")
        self.distribution = distribution
        self.sizes = [distribution.robots[c % len(distribution.robots)] for c in range(copies)]
        self.base = base
        size = distribution.feature_size + (BASE_MODES[base.mode] if base is not None else 0)
        obs_space = spaces.Box(-np.inf, np.inf, (size,), dtype=np.float32)
        super().__init__(sum(self.sizes), obs_space, spaces.Box(-1.0, 1.0, (2,), dtype=np.float32))
        self.subprocess = subprocess
        self._actions: np.ndarray | None = None
        if subprocess:
            context = multiprocessing.get_context("spawn")
            blocks = np.array_split(np.arange(copies), min(workers, copies))
            self._blocks = [[int(c) for c in block] for block in blocks]
            self._remotes, self._processes = [], []
            for block in self._blocks:
                parent, child = context.Pipe()
                process = context.Process(target=_worker, args=(child, distribution, [self.sizes[c] for c in block],
                                                                block[0], base), daemon=True)
                process.start()
                child.close()
                self._remotes.append(parent)
                self._processes.append(process)
        else:
            self.copies = [EpisodeCopy(distribution, n, c, base) for c, n in enumerate(self.sizes)]
        self._closed = False

    # --- VecEnv ---------------------------------------------------------------------------------------------------
    def seed(self, seed: int | None = None) -> list[int | None]:
        if seed is None:
            seed = int(np.random.SeedSequence().generate_state(1)[0])
        if self.subprocess:
            self._gather("seed", seed)
        else:
            for copy in self.copies:
                copy.seed(seed)
        return [seed] * self.num_envs

    def reset(self) -> np.ndarray:
        results = self._gather("reset", None) if self.subprocess else [copy.reset() for copy in self.copies]
        self.reset_infos = [info for _, infos in results for info in infos]
        return np.concatenate([features for features, _ in results]).astype(np.float32)

    def step_async(self, actions: np.ndarray) -> None:
        actions = np.asarray(actions, dtype=np.float32).reshape(self.num_envs, 2)
        self._actions = actions

    def step_wait(self):
        actions, self._actions = self._actions, None
        if actions is None:
            raise RuntimeError("step_wait() without step_async()")
        if self.subprocess:
            splits = np.split(actions, np.cumsum(self.sizes)[:-1])
            for remote, block in zip(self._remotes, self._blocks):
                remote.send(("step", np.concatenate([splits[c] for c in block])))
            results = [r for remote in self._remotes for r in remote.recv()]
        else:
            results = [copy.step(a) for copy, a in zip(self.copies, np.split(actions, np.cumsum(self.sizes)[:-1]))]
        features = np.concatenate([r[0] for r in results]).astype(np.float32)
        rewards = np.concatenate([r[1] for r in results])
        dones = np.concatenate([r[2] for r in results])
        infos = [info for r in results for info in r[3]]
        for slot in np.flatnonzero(dones):
            self.reset_infos[slot] = infos[slot].pop("reset_info", {})
        return features, rewards, dones, infos

    def set_progress(self, progress: float) -> None:
        """How far the curriculum has come, in [0, 1] (clipped); episodes drawn from now on use it."""
        progress = float(np.clip(progress, 0.0, 1.0))
        if self.subprocess:
            self._gather("progress", progress)
        else:
            for copy in self.copies:
                copy.progress = progress

    def warmup_redraws(self) -> int:
        """Draws replaced because the team did not connect in time or the episode ended during the warm-up."""
        if self.subprocess:
            return sum(self._gather("redraws", None))
        return sum(copy.warmup_redraws for copy in self.copies)

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        if self.subprocess:
            _close_workers(self._remotes, self._processes)


    def _gather(self, command: str, data: Any) -> list:
        """Send one command to every worker, then collect the answers (lists are flattened in copy order)."""
        for remote in self._remotes:
            remote.send((command, data))
        gathered = [remote.recv() for remote in self._remotes]
        return [item for part in gathered for item in part] if isinstance(gathered[0], list) else gathered


class DistributionEpisodes:
    """The episode source (:data:`minik_env.batch.EpisodeSource`) of copies ``first .. first + copies - 1`` of a
    :class:`BatchedVecEnv` over a distribution: copy c draws its episodes with :meth:`TaskDistribution.draw_episode`
    from ``SeedSequence([seed, c])`` (``EpisodeCopy``'s generator), and each episode runs on
    ``default_rng(episode.seed)`` (the env's ``reset(seed=episode.seed)``): the episodes of ``MinikVecEnv``'s copy c."""

    def __init__(self, distribution: TaskDistribution, n: int, first: int, copies: int) -> None:
        self.distribution, self.n, self.first, self.copies = distribution, n, first, copies
        self.rngs = [np.random.default_rng() for _ in range(copies)]

    def seed(self, seed: int) -> None:
        self.rngs = [np.random.default_rng(np.random.SeedSequence([seed, self.first + c])) for c in range(self.copies)]

    def __call__(self, copy: int) -> tuple[np.ndarray, np.random.Generator]:
        episode = self.distribution.draw_episode(self.n, self.rngs[copy])
        return episode.A, np.random.default_rng(episode.seed)


def _reset_batch(env: BatchedEnv, seed: int | None) -> tuple[np.ndarray, dict]:
    """Reset a batch: ``seed`` seeds its episode source if it has one (the source gives every copy its generator),
    else the batch itself."""
    if env.episodes is None:
        return env.reset(seed=seed)
    if seed is not None:
        env.episodes.seed(seed)
    return env.reset()


def _batch_worker(remote, task, config: minik_env.EnvConfig, copies: int,
                  episodes: DistributionEpisodes | None) -> None:
    env = BatchedEnv(task, config, copies, episodes)
    _serve(remote, {"step": env.step, "reset": lambda seed: _reset_batch(env, seed)})


class BatchedVecEnv(_Slots):
    """Every robot of ``copies`` batched copies of one task (or of a task distribution, :meth:`from_distribution`)
    as one slot of an SB3 ``VecEnv`` (see the module card)."""

    def __init__(self, task, config: minik_env.EnvConfig | None = None, copies: int = 32, workers: int = 1,
                 distribution: TaskDistribution | None = None) -> None:
        config = replace(config or minik_env.EnvConfig(), goal_in_observation=True)
        self.check_split(copies, workers)
        self.task, self.config, self.copies, self.n = task, config, copies, task.n
        self.distribution = distribution
        self._blocks = [len(block) for block in np.array_split(np.arange(copies), workers)]  # copies per worker
        self._first = np.cumsum([0] + self._blocks[:-1])  # each worker's first copy
        sources = [None if distribution is None else DistributionEpisodes(distribution, task.n, int(first), block)
                   for first, block in zip(self._first, self._blocks)]
        if workers == 1:
            self._batch = BatchedEnv(task, config, copies, sources[0])  # checks config and copies before anything runs
        else:
            BatchedEnv(task, config, max(self._blocks))  # the same checks, before any process starts
            context = multiprocessing.get_context("spawn")
            self._remotes, self._processes = [], []
            for block, source in zip(self._blocks, sources):
                parent, child = context.Pipe()
                process = context.Process(target=_batch_worker, args=(child, task, config, block, source),
                                          daemon=True)
                process.start()
                child.close()
                self._remotes.append(parent)
                self._processes.append(process)
        layout = ObservationLayout(task.n, goal=True, max_robots=config.max_robots)
        obs_space = spaces.Box(-np.inf, np.inf, (layout.size - OWN,), dtype=np.float32)
        super().__init__(copies * task.n, obs_space, spaces.Box(-1.0, 1.0, (2,), dtype=np.float32))
        self._seed: int | None = None
        self._actions: np.ndarray | None = None
        self._returns, self._lengths = np.zeros(copies), np.zeros(copies, dtype=int)
        self._closed = False

    @classmethod
    def from_distribution(cls, distribution: TaskDistribution, copies: int = 32, workers: int = 1,
                          base: Base | None = None) -> BatchedVecEnv:
        """The batched sampler over a task distribution that it can run (:meth:`check_distribution`): every episode
        of copy c is ``MinikVecEnv``'s copy c's with the same seed (goal, start, noise, observations, rewards)."""
        cls.check_distribution(distribution, base)
        cls.check_split(copies, workers)
        n, (radius, collision) = distribution.robots[0], distribution.bodies[0]
        config = minik_env.EnvConfig.from_kwargs(**distribution.env_kwargs(radius, distribution.noise[0]))
        # N, rho and collision distance of every copy; each copy's goal comes from its episode source
        template = minik_env.Task(np.ones((n, n), dtype=int) - np.eye(n, dtype=int), distribution.rho[0], collision)
        return cls(template, config, copies, workers, distribution=distribution)

    @staticmethod
    def check_distribution(distribution: TaskDistribution, base: Base | None = None) -> None:
        """ValueError naming the first setting that the batched sampler cannot run, and what to do instead."""
        fixed = {"robots": (len(distribution.robots) == 1, "one N per batch (a batch steps one team size)"),
                 "rho": (distribution.rho[0] == distribution.rho[1], "low == high (one rho per batch)"),
                 "bodies": (len(distribution.bodies) == 1, "one body (one radius and collision distance per batch)"),
                 "noise": (distribution.noise[0] == distribution.noise[1], "low == high (one sensor configuration "
                                                                            "per batch)"),
                 "curriculum_timesteps": (distribution.curriculum_timesteps == 0, "0 (no curriculum)")}
        for name, (ok, wanted) in fixed.items():
            if not ok:
                raise ValueError(f"the batched sampler needs {name}: {wanted}, got {getattr(distribution, name)!r}; "
                                 f"use MinikVecEnv (--sampler env) for it")
        if distribution.observation == "onboard" and distribution.warmup:
            raise ValueError("the batched sampler has no discovery warm-up (a copy warming up cannot hold back the "
                             "others' slots): on board it needs warmup=False (--no-warmup); use MinikVecEnv "
                             "(--sampler env) for the warm-up")
        if base is not None:
            raise ValueError(f"the batched sampler runs no base controller (got base {base.spec!r}); drop the base or "
                             f"use MinikVecEnv (--sampler env)")

    @staticmethod
    def check_split(copies: int, workers: int) -> None:
        """ValueError unless ``copies`` split over ``workers`` processes with at most MAX_TEAMS in a batch."""
        if not (type(copies) is int and copies >= 1):
            raise ValueError(f"copies must be an integer >= 1, got {copies!r}")
        if not (type(workers) is int and 1 <= workers <= copies):
            raise ValueError(f"workers must be an integer in [1, copies = {copies}], got {workers!r}")
        if math.ceil(copies / workers) > MAX_TEAMS:
            raise ValueError(f"{copies} copies over {workers} worker(s) put more than {MAX_TEAMS} in one batch (its "
                             f"limit): use workers >= {math.ceil(copies / MAX_TEAMS)}")

    def _call(self, command: str, per_worker: list) -> list:
        if len(self._blocks) == 1:
            return [_reset_batch(self._batch, per_worker[0]) if command == "reset" else self._batch.step(per_worker[0])]
        for remote, data in zip(self._remotes, per_worker):
            remote.send((command, data))
        return [remote.recv() for remote in self._remotes]

    def seed(self, seed: int | None = None) -> list[int | None]:
        self._seed = int(np.random.SeedSequence().generate_state(1)[0]) if seed is None else seed
        return [self._seed] * self.num_envs

    def reset(self) -> np.ndarray:
        # a distribution's sources seed copy c with SeedSequence([seed, c]); one task's batch gives it seed + c
        offsets = [0] * len(self._first) if self.distribution is not None else [int(c) for c in self._first]
        seeds = [None if self._seed is None else self._seed + offset for offset in offsets]
        self._seed = None  # as VecEnv.seed: it applies to the next reset only
        observations = np.concatenate([obs for obs, _ in self._call("reset", seeds)])  # (K, N, D)
        self._returns[:], self._lengths[:] = 0.0, 0
        return policy_features(observations).reshape(self.num_envs, -1)

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions, dtype=np.float32).reshape(self.copies, self.n, 2)

    def step_wait(self):
        actions, self._actions = self._actions, None
        if actions is None:
            raise RuntimeError("step_wait() without step_async()")
        parts = self._call("step", np.split(actions, np.cumsum(self._blocks)[:-1]))
        observations, rewards, terms, truncs = (np.concatenate([part[i] for part in parts]) for i in range(4))
        features = policy_features(observations).reshape(self.num_envs, -1)
        self._returns += rewards
        self._lengths += 1
        infos: list[dict] = [{} for _ in range(self.num_envs)]
        ended = np.flatnonzero(terms | truncs)
        if ended.size:
            final = {}
            for part, start in zip(parts, self._first):
                if "final_observation" in part[4]:
                    for c in np.flatnonzero(part[2] | part[3]):
                        final[start + c] = (policy_features(part[4]["final_observation"][c]), part[4]["time"][c])
            for c in ended.tolist():
                terminal, time = final[c]
                episode = {"r": float(self._returns[c]), "l": int(self._lengths[c]), "t": float(time)}
                for i in range(self.n):
                    infos[c * self.n + i] = {"terminal_observation": terminal[i], "is_success": bool(terms[c]),
                                             "TimeLimit.truncated": bool(truncs[c] and not terms[c]),
                                             "episode": episode}
            self._returns[ended], self._lengths[ended] = 0.0, 0
        dones = np.repeat(terms | truncs, self.n)
        return features, np.repeat(rewards, self.n).astype(np.float32), dones, infos

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        if len(self._blocks) > 1:
            _close_workers(self._remotes, self._processes)

