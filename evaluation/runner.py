"""Run every controller of a benchmark on the same tasks, layouts, seeds and noise levels.

One *job* is one episode: a controller spec on one task from one start (a layout, or a random start drawn from the
seed) at one noise level. Its episode seed is derived from the suite seed, the task name and the layout only, so
every controller and noise level meets the same start and the same random stream, whatever the job count or order.
Finished episodes are written (atomically) to ``results.json`` as they complete; a rerun with the same arguments
skips them.
"""

from __future__ import annotations

import hashlib
import json
import multiprocessing
import os
import time
import warnings
import zlib
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import asdict, dataclass, field
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from evaluation.episode import EpisodeTrace, run_episode
from evaluation.metrics import SummaryRow, table_rows
from evaluation.suite import Suite, SuiteTask, load_suite
from minik_env.config import EnvConfig

SCHEMA_VERSION = 1
#: ``--sensor`` choices and the EnvConfig fields each sets.
SENSOR_SETTINGS: dict[str, dict[str, str]] = {
    "onboard": {"observation": "onboard", "sensor": "marker"},
    "oracle": {"observation": "oracle"},
    "aruco_image": {"observation": "onboard", "sensor": "aruco_image"},
}
TRAJECTORY_EVERY = 10  # steps between the poses kept for trajectory plots (1 s at 10 Hz)


@dataclass(frozen=True)
class Job:
    """Everything one episode needs (it pickles, so workers in other processes can run it)."""

    task: str
    layout: int | None  # 1-based index into the task's layouts; None: random start from the seed
    seed: int  # the suite seed
    controller: str  # the spec that is run, exactly (the CLI adds ``discovery+`` for on-board sensing, see
    # controllers.with_discovery; the runner never does)
    sensor: str  # onboard | oracle | aruco_image
    noise_model: str
    noise: float
    A: tuple[tuple[int, ...], ...]
    rho: float
    collision_distance: float
    env: dict[str, Any]  # every EnvConfig keyword of the episode
    initial_poses: tuple[tuple[float, ...], ...] | None
    keep_trajectory: bool = field(default=False, compare=False)

    @property
    def episode_seed(self) -> int:
        """Reset seed: from the suite seed, the task and the layout (not the controller, noise or job order)."""
        entropy = [self.seed, zlib.crc32(self.task.encode()), 0 if self.layout is None else self.layout]
        return int(np.random.SeedSequence(entropy).generate_state(1)[0])

    @property
    def key(self) -> str:
        """Identity of the episode in ``results.json``: a hash of everything that determines its outcome."""
        identity = {k: v for k, v in asdict(self).items() if k != "keep_trajectory"}
        return hashlib.sha1(json.dumps(identity, sort_keys=True).encode()).hexdigest()[:16]

    def describe(self) -> str:
        start = f"layout {self.layout}" if self.layout is not None else "random start"
        return (f"{self.controller} on {self.task} ({start}, seed {self.seed}), {self.sensor} sensing, "
                f"noise {self.noise_model} {self.noise:g}")


@dataclass
class Results:
    """The episodes of one :func:`run_suite` call, in plan order (``computed`` of them were run by this call)."""

    suite: str
    episodes: list[dict]
    computed: int = 0

    def summary(self) -> list[SummaryRow]:
        """Per-task rows and pooled rows (the rows of ``summary.md``)."""
        return table_rows(self.episodes)


def sensor_label(config: EnvConfig) -> str:
    """The ``--sensor`` name of an environment config."""
    if config.observation == "oracle":
        return "oracle"
    return "onboard" if config.sensor == "marker" else "aruco_image"


def noise_label(config: EnvConfig) -> str:
    """The noise model an episode ran with: the fast camera model's, ``image`` for the rendered-image pipeline (its
    errors come from the images, not from a noise model), ``gaussian_absolute`` for noisy oracles."""
    if config.observation == "onboard":
        return "image" if config.sensor == "aruco_image" else config.noise_model
    return "gaussian_absolute" if config.oracle_noise > 0 else "none"


def noise_level(config: EnvConfig) -> float:
    """The level that goes with :func:`noise_label` (0 for the image pipeline)."""
    if config.observation == "oracle":
        return config.oracle_noise
    return 0.0 if config.sensor == "aruco_image" else config.sensor_config().noise_level


def make_job(suite: Suite, task: SuiteTask, controller: str, *, layout: int | None, seed: int,
             sensor: str | None = None, noise_model: str | None = None, noise: float | None = None,
             max_steps: int | None = None, keep_trajectory: bool = False) -> Job:
    """The job of one episode; the overrides (sensor, noise model and level, step limit) beat the suite's env.

    Under oracle sensing the noise level is ``oracle_noise`` (gaussian, absolute, metres, the reference's complete
    mode): it is recorded as noise model ``gaussian_absolute`` (``none`` at 0).
    """
    if sensor is not None and sensor not in SENSOR_SETTINGS:
        raise ValueError(f"sensor must be one of {list(SENSOR_SETTINGS)}, got {sensor!r}")
    env = {**suite.env, **task.env}
    env.update(SENSOR_SETTINGS[sensor] if sensor is not None else {})
    env.update({k: v for k, v in (("noise_model", noise_model), ("noise_level", noise), ("max_steps", max_steps))
                if v is not None})
    if env.get("observation", EnvConfig.observation) == "oracle":
        level = env.pop("noise_level", None)
        env.pop("noise_model", None)
        if level is not None:
            env["oracle_noise"] = float(level)
    config = EnvConfig.from_kwargs(**env)
    config.check_success_possible()  # e.g. --max-steps below the suite's hold_steps
    if task.layouts is None:
        if layout is not None:
            raise ValueError(f"task {task.name!r} has random starts; drop the layout (the seed picks the start)")
        poses = None
    else:
        if layout is None or not 1 <= layout <= len(task.layouts):
            raise ValueError(f"task {task.name!r} has layouts 1..{len(task.layouts)}, got {layout!r}")
        poses = tuple(map(tuple, task.layouts[layout - 1].tolist()))
    return Job(task=task.name, layout=layout, seed=seed, controller=controller.strip(),
               sensor=sensor_label(config), noise_model=noise_label(config),
               noise=noise_level(config),
               A=tuple(map(tuple, task.task.A.tolist())), rho=task.task.rho,
               collision_distance=task.task.collision_distance, env=env, initial_poses=poses,
               keep_trajectory=keep_trajectory)


def plan(suite: Suite, controllers: Sequence[str], *, sensor: str | None = None, noise_model: str | None = None,
         noise_levels: Sequence[float] | None = None, max_steps: int | None = None, limit: int | None = None,
         trajectories: int = 0) -> list[Job]:
    """Every job of a benchmark: controller x task x start (layout x seed, or seed) x noise level.

    ``limit`` (None or >= 1) keeps the first ``limit`` starts of every task; ``trajectories`` (>= 0) keeps the
    trajectory of the first start of the first ``trajectories`` tasks at the first noise level, per controller (for
    the plots). ``noise_levels``: None (the suite's) or a non-empty sequence of finite numbers >= 0.
    """
    if isinstance(controllers, str) or not controllers or not all(isinstance(c, str) for c in controllers):
        raise ValueError(f"controllers must be a non-empty list of controller specs, got {controllers!r}")
    if limit is not None and not (_is_int(limit) and limit >= 1):  # 0 or -1 would silently drop starts
        raise ValueError(f"limit must be None or an integer >= 1, got {limit!r}")
    if not (_is_int(trajectories) and trajectories >= 0):
        raise ValueError(f"trajectories must be an integer >= 0, got {trajectories!r}")
    if noise_levels is not None and not (len(noise_levels) > 0 and all(_is_level(x) for x in noise_levels)):
        raise ValueError(f"noise_levels must be None or a non-empty list of finite numbers >= 0, got "
                         f"{list(noise_levels)!r}")
    levels = list(noise_levels if noise_levels is not None else suite.noise_levels or [None])
    jobs: list[Job] = []
    for controller in controllers:
        for t, task in enumerate(suite.tasks):
            layouts = [None] if task.layouts is None else range(1, len(task.layouts) + 1)
            starts = [(layout, seed) for layout in layouts for seed in suite.seeds][:limit]
            for s, (layout, seed) in enumerate(starts):
                for n, level in enumerate(levels):
                    jobs.append(make_job(suite, task, controller, layout=layout, seed=seed, sensor=sensor,
                                         noise_model=noise_model, noise=level, max_steps=max_steps,
                                         keep_trajectory=t < trajectories and s == 0 and n == 0))
    unique: dict[str, Job] = {}
    for job in jobs:  # duplicates (e.g. a suite listing a level twice) run once; the first keeps its trajectory flag
        unique.setdefault(job.key, job)
    return list(unique.values())


def _is_int(value: Any) -> bool:
    return isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))


def _is_level(value: Any) -> bool:
    return (isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, (bool, np.bool_))
            and bool(np.isfinite(value)) and value >= 0)


def check_controllers(jobs: Sequence[Job]) -> None:
    """Build every controller spec of ``jobs`` once and reset it on every task it will meet, so that a bad spec
    (``law:k=abc``, ``nope``, a ppo model for another N, a planner margin that leaves no room) is a ValueError naming
    the spec before any episode runs, not a traceback after others have."""
    from controllers import make_controller
    from minik_env.spec import TeamSpec
    from minik_env.task import Task

    built: dict[str, Any] = {}
    checked: set[tuple] = set()
    for job in jobs:
        if job.controller not in built:
            built[job.controller] = make_controller(job.controller)  # its errors name the spec
        config = EnvConfig.from_kwargs(**job.env)
        spec_key = (job.controller, job.task, config.v_max, config.omega_max, config.dt, config.goal_in_observation,
                    config.max_robots)
        if spec_key in checked:
            continue
        checked.add(spec_key)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # an infeasible goal warned when the suite was parsed
            task = Task(job.A, job.rho, job.collision_distance)
        try:
            built[job.controller].reset(TeamSpec.from_task(task, config))
        except (TypeError, ValueError) as exc:
            raise ValueError(f"controller spec {job.controller!r} cannot run task {job.task!r}: {exc}") from None


def execute(job: Job, *, record_frames: bool = False,
            progress: Callable[[int, int, bool], None] | None = None) -> tuple[dict, EpisodeTrace]:
    """Run one job; returns its ``results.json`` episode dict and the trace (trajectory, frames)."""
    import minik_env
    from controllers import make_controller

    env = minik_env.parallel_env(job.A, job.rho, job.collision_distance, **job.env)
    controller = make_controller(job.controller)
    start = time.perf_counter()
    record, trace = run_episode(env, controller, seed=job.episode_seed, initial_poses=job.initial_poses,
                                record_frames=record_frames, progress=progress)
    episode = {"key": job.key, "task": job.task, "layout": job.layout, "seed": job.seed,
               "episode_seed": job.episode_seed, "controller": job.controller, "sensor": job.sensor,
               "noise_model": job.noise_model, "noise": job.noise, "n_robots": len(job.A),
               "max_steps": env.config.max_steps, **record.to_dict(),
               "wall_s": round(time.perf_counter() - start, 3)}
    if job.keep_trajectory:
        kept = np.concatenate([trace.trajectory[::TRAJECTORY_EVERY], trace.trajectory[-1:]])
        episode["trajectory"] = {"dt": TRAJECTORY_EVERY * env.config.dt, "poses": np.round(kept, 4).tolist()}
    env.close()
    return episode, trace


def _execute_record(job: Job) -> dict:
    return execute(job)[0]


def run_suite(suite: Suite | str | Path, controllers: str | Sequence[str], *, sensor: str | None = None,
              noise_model: str | None = None, noise_levels: Sequence[float] | None = None,
              max_steps: int | None = None, limit: int | None = None, trajectories: int = 0, jobs: int = 1,
              results_path: str | Path | None = None, progress: bool = True) -> Results:
    """Run controller spec(s) on a suite (see :func:`plan` for the episodes and :func:`make_job` for overrides).

    Args:
        suite: a :class:`Suite`, a shipped suite name or a suite file.
        controllers: one spec (``"law"``, ``"discovery+law"``, ``"law:k=3"``) or several; each is built with
            ``controllers.make_controller`` once up front (:func:`check_controllers`: a bad spec fails before any
            episode) and again inside the worker for every episode.
        sensor: ``onboard`` | ``oracle`` | ``aruco_image`` (None: the suite's env).
        noise_model, noise_levels: override the suite's noise model and noise axis.
        jobs: worker processes (1: in this process). Results do not depend on it.
        results_path: ``results.json`` to resume from and write to after every episode.
        progress: show a tqdm bar.
    """
    from tqdm import tqdm

    suite = suite if isinstance(suite, Suite) else load_suite(suite)
    specs = [controllers] if isinstance(controllers, str) else list(controllers)
    if not (_is_int(jobs) and jobs >= 1):
        raise ValueError(f"jobs must be an integer >= 1, got {jobs!r}")
    todo_all = plan(suite, specs, sensor=sensor, noise_model=noise_model, noise_levels=noise_levels,
                    max_steps=max_steps, limit=limit, trajectories=trajectories)
    check_controllers(todo_all)  # every spec, before the first episode
    stored = _load_episodes(results_path, suite.name) if results_path is not None else {}
    done = {job.key: stored[job.key] for job in todo_all
            if job.key in stored and (not job.keep_trajectory or "trajectory" in stored[job.key])}
    todo = [job for job in todo_all if job.key not in done]

    bar = tqdm(total=len(todo_all), initial=len(done), desc=suite.name, unit="ep", disable=not progress)

    def finish(episode: dict) -> None:
        done[episode["key"]] = stored[episode["key"]] = episode
        if results_path is not None:
            _write_results(results_path, suite.name, stored)
        bar.update()
        bar.set_postfix(realized=sum(e["realized"] for e in done.values()))

    try:
        for job, result in _episodes(todo, jobs):
            try:
                episode = result()
            except Exception as exc:
                raise RuntimeError(f"episode failed: {job.describe()}: {type(exc).__name__}: {exc}") from exc
            finish(episode)
    finally:
        bar.close()
    return Results(suite.name, [done[job.key] for job in todo_all], computed=len(todo))


def _episodes(todo: list[Job], jobs: int) -> Iterator[tuple[Job, Callable[[], dict]]]:
    """Yield ``(job, result)`` as jobs finish (in ``jobs`` spawned worker processes when > 1); ``result()`` returns
    the episode or raises the worker's exception."""
    if jobs <= 1:
        for job in todo:
            yield job, partial(_execute_record, job)
        return
    with ProcessPoolExecutor(max_workers=jobs, mp_context=multiprocessing.get_context("spawn")) as pool:
        pending = {pool.submit(_execute_record, job): job for job in todo}
        try:
            while pending:
                finished, _ = wait(pending, return_when=FIRST_COMPLETED)
                for future in finished:
                    yield pending.pop(future), future.result
        finally:
            pool.shutdown(wait=False, cancel_futures=True)


def load_results(path: str | Path) -> dict:
    """A ``results.json`` as a dict (``suite``, ``schema_version``, ``episodes``)."""
    data = json.loads(Path(path).read_text())
    if data.get("schema_version", 0) > SCHEMA_VERSION:
        raise ValueError(f"{path}: schema_version {data['schema_version']} is newer than this code "
                         f"({SCHEMA_VERSION})")
    return data


def _load_episodes(path: str | Path, suite_name: str) -> dict[str, dict]:
    if not Path(path).exists():
        return {}
    data = load_results(path)
    if data["suite"] != suite_name:
        raise ValueError(f"{path} holds results of suite {data['suite']!r}, not {suite_name!r}; "
                         "write to another folder")
    return {e["key"]: e for e in data["episodes"]}


def _write_results(path: str | Path, suite_name: str, episodes: dict[str, dict]) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(json.dumps({"suite": suite_name, "schema_version": SCHEMA_VERSION,
                               "episodes": list(episodes.values())}))
    os.replace(tmp, path)
