"""Run every controller of a benchmark on the same tasks, layouts, seeds and noise levels.

One *job* is one episode: a controller spec on one task from one start (a layout, or a random start drawn from the
seed) at one noise level. Its episode seed is derived from the suite seed, the task name and the layout only, so
every controller and noise level meets the same start and the same random stream, whatever the job count, order or
backend.

Results (``evaluation.results``): every finished episode is appended (one fsync'd JSON line) to ``results.jsonl``
beside the ``results_path``; when :func:`run_suite` ends (also on an error or Ctrl-C) it rewrites ``results.json``
(atomically) from every stored episode, for the tools that read that file. A rerun with the same arguments reads
both (a ``results.json`` alone, from an earlier version, too) and skips the episodes they hold.

Backends: ``process`` runs the jobs in this process (``jobs=1``) or in ``jobs`` spawned worker processes, which die
with this one (also when it is SIGKILLed: :func:`_worker_init`); ``ray`` runs them as Ray tasks, on a local Ray or a
cluster. Ctrl-C stops the workers at once and raises :class:`Interrupted`, after the finished episodes are written.
"""

from __future__ import annotations

import ctypes
import hashlib
import json
import multiprocessing
import os
import signal
import subprocess
import sys
import threading
import time
import warnings
import zlib
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from contextlib import closing
from dataclasses import asdict, dataclass, field
from functools import cached_property, partial
from itertools import islice
from pathlib import Path
from typing import Any

import numpy as np

import minik_env
from evaluation.episode import EpisodeTrace, run_episode
from evaluation.metrics import SummaryRow, table_rows

# SCHEMA_VERSION and load_results are re-exported: scripts and tests import them from evaluation.runner
from evaluation.results import SCHEMA_VERSION, ResultsLog, load_results, load_stored, write_snapshot  # noqa: F401
from evaluation.suite import Suite, SuiteTask, load_suite
from minik_env.config import EnvConfig

#: ``--sensor`` choices and the EnvConfig fields each sets.
SENSOR_SETTINGS: dict[str, dict[str, str]] = {
    "onboard": {"observation": "onboard", "sensor": "marker"},
    "oracle": {"observation": "oracle"},
    "aruco_image": {"observation": "onboard", "sensor": "aruco_image"},
    "matched": {"observation": "onboard", "sensor": "marker_matched"},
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
    sensor: str  # onboard | oracle | aruco_image | matched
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

    @cached_property
    def key(self) -> str:
        """Identity of the episode in ``results.json``: a hash of everything that determines its outcome: the job's
        fields, the resolved EnvConfig (every field, defaults included), the controller spec's resolved parameters
        (:func:`controllers.base.resolved_spec`: defaults filled in, a ppo model's file hashes) and the package
        version, so that a changed default is a new episode. (The git commit is checked on resume, not keyed.)"""
        from controllers.base import resolved_spec

        identity = {k: v for k, v in asdict(self).items() if k != "keep_trajectory"}
        identity["resolved_env"] = asdict(EnvConfig.from_kwargs(**self.env))
        identity["resolved_controller"] = resolved_spec(self.controller)
        identity["package_version"] = minik_env.__version__
        return hashlib.sha1(json.dumps(identity, sort_keys=True, default=repr).encode()).hexdigest()[:16]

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
    return {"marker": "onboard", "aruco_image": "aruco_image", "marker_matched": "matched"}[config.sensor]


def noise_label(config: EnvConfig) -> str:
    """The noise model an episode ran with: the fast camera model's, ``image`` for the rendered-image pipeline (its
    errors come from the images, not from a noise model), ``gaussian_absolute`` for noisy oracles."""
    if config.observation == "onboard":
        return {"marker": config.noise_model, "aruco_image": "image", "marker_matched": "matched"}[config.sensor]
    return "gaussian_absolute" if config.oracle_noise > 0 else "none"


def noise_level(config: EnvConfig) -> float:
    """The level that goes with :func:`noise_label` (0 for the image pipeline and the image-matched model, whose
    noise is not one level)."""
    if config.observation == "oracle":
        return config.oracle_noise
    return config.sensor_config().noise_level if config.sensor == "marker" else 0.0


def episode_settings(config: EnvConfig) -> dict[str, Any]:
    """The sensing, noise and fault settings of an episode, resolved (the calibrated noise level where none was
    given): the ``settings`` field of its record, so that a dropout or message-drop run is told apart by its record,
    not by a task name. The camera model's settings (``noise_model`` .. ``outlier_rate``) act under on-board marker
    sensing only, ``oracle_noise`` under oracle observations only; they are recorded whatever the sensing (under
    ``aruco_image`` and ``marker_matched`` the noise figures are the estimator's weights; the matched model's own
    terms are ``minik_env.sensing.fast.IMAGE_MATCHED``). ``provisional_lever`` (None: off) says whether the
    observations held provisional estimates (records of before ``minik_v7`` have it only where it was set)."""
    camera = config.sensor_config()
    settings = {"observation": config.observation, "sensor": config.sensor, "noise_model": camera.noise_model,
                "noise_level": camera.noise_level, "heading_noise": camera.heading_noise,
                "dropout_rate": camera.dropout_rate, "outlier_rate": camera.outlier_rate,
                "odometry_noise": config.odometry_noise, "comm_delay_steps": config.comm_delay_steps,
                "comm_drop_rate": config.comm_drop_rate, "oracle_noise": config.oracle_noise,
                "estimator": config.estimator, "provisional_lever": config.provisional_lever}
    return settings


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


def recorded_job(record: dict[str, Any]) -> Job:
    """The job that reruns one recorded episode: ``record`` has its ``suite`` (a name or path for
    :func:`evaluation.suite.load_suite`) and the episode record's task, controller, layout, seed, sensor, noise
    model, noise and max_steps (as ``models/*/checks.json`` keeps them)."""
    suite = load_suite(record["suite"])
    return make_job(suite, suite.task(record["task"]), record["controller"], layout=record["layout"],
                    seed=record["seed"], sensor=record["sensor"], noise_model=record["noise_model"],
                    noise=record["noise"], max_steps=record["max_steps"])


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


PACKAGE_ROOT = Path(__file__).resolve().parent.parent  #: the checkout (or site-packages) this code runs from


def git_commit(root: Path = PACKAGE_ROOT) -> str | None:
    """``git rev-parse HEAD`` of the checkout this package runs from, plus ``-dirty`` when a tracked file differs
    from it; None outside a git checkout (an installed package) or without git. Reads only (no index refresh)."""
    def git(*args: str) -> str:
        return subprocess.run(["git", "--no-optional-locks", *args], cwd=root, capture_output=True, text=True,
                              check=True, timeout=30).stdout.strip()

    try:
        if Path(git("rev-parse", "--show-toplevel")).resolve() != root.resolve():
            return None  # some enclosing repository, not this package's checkout
        head = git("rev-parse", "HEAD")
        dirty = git("status", "--porcelain", "--untracked-files=no")
    except (OSError, subprocess.SubprocessError):
        return None
    return head + ("-dirty" if dirty else "")


def code_version() -> dict[str, str | None]:
    """``{"package_version", "git_commit"}`` of the running code, recorded in every episode dict (once per run)."""
    return {"package_version": minik_env.__version__, "git_commit": git_commit()}


def check_same_code(episodes: Sequence[dict], code: dict[str, str | None], where: Any) -> None:
    """Refuse to reuse stored episodes run by another package version or git commit (or by unknown code: episodes
    written before these fields were recorded); ``run_suite(allow_mixed=True)`` / ``--allow-mixed`` skips it."""
    other: dict[tuple[Any, Any], int] = {}
    for episode in episodes:
        ran = (episode.get("package_version"), episode.get("git_commit"))
        if ran != (code["package_version"], code["git_commit"]):
            other[ran] = other.get(ran, 0) + 1
    if other:
        def name(version: Any, commit: Any) -> str:
            return ("unknown code (no package_version/git_commit recorded)" if version is None and commit is None
                    else f"package version {version}, git commit {commit}")
        found = "; ".join(f"{count} by {name(*ran)}" for ran, count in sorted(other.items(), key=str))
        raise ValueError(f"{where}: {sum(other.values())} stored episode(s) to reuse were run by other code ({found});"
                         f" this is {name(code['package_version'], code['git_commit'])}. Rerun with --allow-mixed "
                         f"(run_suite(allow_mixed=True)) to reuse them anyway, or write to another folder")


def execute(job: Job, *, record_frames: bool = False, progress: Callable[[int, int, bool], None] | None = None,
            code: dict[str, str | None] | None = None) -> tuple[dict, EpisodeTrace]:
    """Run one job; returns its ``results.json`` episode dict and the trace (trajectory, frames). ``code``: the
    ``package_version`` and ``git_commit`` to record (None: :func:`code_version` now)."""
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
               "settings": episode_settings(env.config), "wall_s": round(time.perf_counter() - start, 3),
               **(code_version() if code is None else code)}
    if job.keep_trajectory:
        kept = np.concatenate([trace.trajectory[::TRAJECTORY_EVERY], trace.trajectory[-1:]])
        episode["trajectory"] = {"dt": TRAJECTORY_EVERY * env.config.dt, "poses": np.round(kept, 4).tolist()}
    env.close()
    return episode, trace


def _execute_record(job: Job) -> dict:
    return execute(job, code={})[0]  # run_suite adds its code version (computed once per run, not per episode)


class Interrupted(KeyboardInterrupt):
    """Ctrl-C (SIGINT) stopped :func:`run_suite`; the message says where the finished episodes are."""


def run_suite(suite: Suite | str | Path, controllers: str | Sequence[str], *, sensor: str | None = None,
              noise_model: str | None = None, noise_levels: Sequence[float] | None = None,
              max_steps: int | None = None, limit: int | None = None, trajectories: int = 0, jobs: int = 1,
              results_path: str | Path | None = None, progress: bool = True, backend: str = "process",
              address: str | None = None, allow_mixed: bool = False) -> Results:
    """Run controller spec(s) on a suite (see :func:`plan` for the episodes and :func:`make_job` for overrides).

    Args:
        suite: a :class:`Suite`, a shipped suite name or a suite file.
        controllers: one spec (``"law"``, ``"discovery+law"``, ``"law:k=3"``) or several; each is built with
            ``controllers.make_controller`` once up front (:func:`check_controllers`: a bad spec fails before any
            episode) and again inside the worker for every episode.
        sensor: ``onboard`` | ``oracle`` | ``aruco_image`` | ``matched`` (None: the suite's env).
        noise_model, noise_levels: override the suite's noise model and noise axis.
        jobs: worker processes (1: in this process), or the CPUs of a local Ray. Results do not depend on it.
        results_path: ``results.json`` (or ``.jsonl``) to resume from: every finished episode is appended to
            ``results.jsonl`` beside it, and ``results.json`` is rewritten from all stored episodes when the call
            ends, also when it fails or is interrupted (``evaluation.results``).
        progress: show a tqdm bar.
        backend: ``process`` (a pool of spawned worker processes, which die with this one) or ``ray`` (Ray tasks:
            a local Ray of ``jobs`` CPUs, or the cluster at ``address``); the same episodes either way.
        address: the Ray cluster to connect to (``ray.init(address=...)``: ``auto``, ``HOST:6379``,
            ``ray://HOST:10001``); only with ``backend="ray"``.
        allow_mixed: reuse stored episodes run by another package version or git commit (or by unknown code:
            episodes without these fields); by default that is a ValueError naming both and the count
            (:func:`check_same_code`). Every episode records ``package_version`` and ``git_commit``.

    Ctrl-C raises :class:`Interrupted` (a KeyboardInterrupt) after stopping the workers at once (the episodes in
    flight are lost; every finished one is in the log).
    """
    from tqdm import tqdm

    suite = suite if isinstance(suite, Suite) else load_suite(suite)
    specs = [controllers] if isinstance(controllers, str) else list(controllers)
    if not (_is_int(jobs) and jobs >= 1):
        raise ValueError(f"jobs must be an integer >= 1, got {jobs!r}")
    check_backend(backend, address)
    todo_all = plan(suite, specs, sensor=sensor, noise_model=noise_model, noise_levels=noise_levels,
                    max_steps=max_steps, limit=limit, trajectories=trajectories)
    check_controllers(todo_all)  # every spec, before the first episode
    stored, logged = load_stored(results_path, suite.name) if results_path is not None else ({}, set())
    done = {job.key: stored[job.key] for job in todo_all
            if job.key in stored and (not job.keep_trajectory or "trajectory" in stored[job.key])}
    code = code_version()
    if not allow_mixed:
        check_same_code(list(done.values()), code, results_path)
    todo = [job for job in todo_all if job.key not in done]
    log = ResultsLog(results_path, suite.name) if results_path is not None else None

    bar = tqdm(total=len(todo_all), initial=len(done), desc=suite.name, unit="ep", disable=not progress)
    computed, realized = 0, sum(bool(e["realized"]) for e in done.values())  # counted, not summed per episode
    try:
        if log is not None:
            log.open(e for key, e in stored.items() if key not in logged)  # the log alone then holds every episode
        with closing(_episodes(todo, jobs, backend, address)) as finished:
            for job, result in finished:
                try:
                    episode = {**result(), **code}
                except Exception as exc:
                    raise RuntimeError(f"episode failed: {job.describe()}: {type(exc).__name__}: {exc}") from exc
                done[episode["key"]] = stored[episode["key"]] = episode
                if log is not None:
                    log.append(episode)
                computed += 1
                realized += bool(episode["realized"])
                bar.update()
                bar.set_postfix(realized=realized)
    except KeyboardInterrupt:
        where = f"in {log.path}" if log is not None else "not saved (no results path)"
        raise Interrupted(f"{len(done)} of {len(todo_all)} episodes finished ({computed} in this run), {where}; "
                          f"rerun the same command to resume") from None
    finally:
        bar.close()
        if log is not None:
            log.close()
            write_snapshot(results_path, suite.name, stored.values())
    return Results(suite.name, [done[job.key] for job in todo_all], computed=len(todo))


BACKENDS = ("process", "ray")


def check_backend(backend: str, address: str | None) -> None:
    """The backend exists, ``address`` goes with ``ray`` only, and Ray is installed where it is asked for (checked
    before any episode runs)."""
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {list(BACKENDS)}, got {backend!r}")
    if address is not None and backend != "ray":
        raise ValueError(f"an address is for the ray backend only (got backend {backend!r}, address {address!r})")
    if backend == "ray":
        _import_ray()


def _import_ray():
    try:
        import ray
    except ImportError:
        raise ValueError("the ray backend needs Ray: pip install 'minik[ray]' (or pip install ray)") from None
    return ray


def _episodes(todo: list[Job], jobs: int, backend: str = "process",
              address: str | None = None) -> Iterator[tuple[Job, Callable[[], dict]]]:
    """Yield ``(job, result)`` as jobs finish; ``result()`` returns the episode or raises the worker's exception.
    At most a few jobs per worker are queued at a time, so a 100,000-episode plan does not become 100,000 futures
    (and a stop has little to cancel)."""
    if not todo:  # all resumed: start no workers (nor a Ray)
        return
    if backend == "ray":
        yield from _ray_episodes(todo, jobs, address)
    elif jobs <= 1:
        for job in todo:
            yield job, partial(_execute_record, job)
    else:
        yield from _process_episodes(todo, jobs)


def _process_episodes(todo: list[Job], jobs: int) -> Iterator[tuple[Job, Callable[[], dict]]]:
    """``jobs`` spawned worker processes (:func:`_worker_init`: they die with this process and ignore Ctrl-C,
    which this process handles): on a stop (Ctrl-C, an error, the caller closing the generator) they are killed at
    once instead of finishing the episodes in flight."""
    pool = ProcessPoolExecutor(max_workers=jobs, mp_context=multiprocessing.get_context("spawn"),
                               initializer=_worker_init, initargs=(os.getpid(),))
    queue = iter(todo)
    pending: dict[Future, Job] = {}
    finished_all = False

    def submit(count: int) -> None:
        for job in islice(queue, count):
            pending[pool.submit(_execute_record, job)] = job

    try:
        submit(2 * jobs)  # one running and one waiting per worker
        while pending:
            finished, _ = wait(pending, return_when=FIRST_COMPLETED)
            for future in finished:
                submit(1)
                yield pending.pop(future), future.result
        finished_all = True
    finally:
        if not finished_all:
            _kill_workers(pool)
        pool.shutdown(wait=True, cancel_futures=True)


def _kill_workers(pool: ProcessPoolExecutor) -> None:
    """SIGKILL the pool's workers (``terminate_workers`` from Python 3.14 on; before it, the pool's process table)."""
    terminate = getattr(pool, "terminate_workers", None)
    if terminate is not None:
        terminate(signal.SIGKILL)
        return
    for process in list((getattr(pool, "_processes", None) or {}).values()):
        if process.is_alive():
            process.kill()
    for process in list((getattr(pool, "_processes", None) or {}).values()):
        process.join(timeout=5)


PARENT_POLL_S = 0.5


def _worker_init(parent_pid: int) -> None:
    """Make a worker process die with the process that started it, also when that one is SIGKILLed (no cleanup runs
    there): on Linux the kernel sends SIGKILL on the parent's death (``prctl(PR_SET_PDEATHSIG)``); elsewhere, and as
    a fallback, a daemon thread exits the worker once its parent is gone. Ctrl-C in a terminal reaches the whole
    process group: workers ignore it, the parent stops them."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
        except (OSError, AttributeError):
            pass  # the watchdog below still works
    if not _parent_alive(parent_pid):  # it died before prctl: no signal will come
        os._exit(1)
    threading.Thread(target=_watch_parent, args=(parent_pid,), name="minik-parent-watchdog", daemon=True).start()


PR_SET_PDEATHSIG = 1  # <linux/prctl.h>


def _parent_alive(parent_pid: int) -> bool:
    # an orphan is re-parented (to init or a subreaper): a changed parent pid means the parent is gone
    return os.getppid() == parent_pid


def _watch_parent(parent_pid: int) -> None:
    while _parent_alive(parent_pid):
        time.sleep(PARENT_POLL_S)
    os._exit(1)


def _ray_episodes(todo: list[Job], jobs: int, address: str | None) -> Iterator[tuple[Job, Callable[[], dict]]]:
    """The jobs as Ray tasks of one CPU each: on a local Ray of ``jobs`` CPUs started here (and shut down at the
    end), or on the cluster at ``address``. On a stop the tasks in flight are cancelled (force: their workers are
    killed)."""
    import logging

    ray = _import_ray()
    started = not ray.is_initialized()
    if started:
        if address is None:
            ray.init(num_cpus=jobs, include_dashboard=False, logging_level=logging.WARNING)
        else:
            ray.init(address=address, logging_level=logging.WARNING)
    task = ray.remote(num_cpus=1)(_execute_record)
    window = 2 * max(jobs, int(ray.cluster_resources().get("CPU", jobs)))
    queue = iter(todo)
    pending: dict[Any, Job] = {}
    finished_all = False

    def submit(count: int) -> None:
        for job in islice(queue, count):
            pending[task.remote(job)] = job

    try:
        submit(window)
        while pending:
            [ready], _ = ray.wait(list(pending), num_returns=1)
            submit(1)
            yield pending.pop(ready), partial(ray.get, ready)
        finished_all = True
    finally:
        if not finished_all:
            for ref in pending:
                ray.cancel(ref, force=True)
        if started:
            ray.shutdown()
