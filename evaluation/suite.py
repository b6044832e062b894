"""Benchmark suites: which goals, start layouts, seeds and noise levels every controller is run on.

A suite is a JSON file (``evaluation/suites/*.json`` ships with the package)::

    {"name": "tiny", "description": "...",
     "env": {EnvConfig fields},                  # shared by every task
     "tasks": [TASK, ...],
     "seeds": [0, 1],                            # every layout runs once per seed; random starts: one per seed
     "noise_levels": [0.01, 0.05],               # optional: the noise axis (default: the env's noise_level)
     "controllers": ["law"]}                     # optional: what ``minik bench`` runs by default

A TASK gives its goal in exactly one of four ways:

- ``{"name": "t", "A": [[0, 1], [1, 0]], "rho": 3.0}``: an adjacency matrix;
- ``{"name": "t", "goal": "cycle6", "rho": 3.0}``: a named goal (``minik_env.tasks.goal_by_name``);
- ``{"reference": "tree5"}``: a reference scenario: its goal, rho, collision distance and layouts pos1..pos10;
- ``{"name": "random5", "random_feasible": {"n": 5, "count": 5, "seed": 0}, "rho": 3.0}``: ``count`` random feasible
  connected goals (``minik_env.tasks.random_feasible``), named ``random5-g1`` .. ``random5-g5``.

and optionally ``"collision_distance"`` (default 0.5), ``"layouts"`` (a list of start layouts, each N x 2 or N x 3;
without layouts every seed gives a random start) and ``"env"`` (per-task EnvConfig overrides).
Unknown keys are rejected; errors name the file, the task and the field.

Everything is checked when the suite is parsed, before any episode runs: numbers are JSON numbers (not bools, not
strings), layouts lie inside the task's arena without overlapping bodies (``minik_env.env.check_initial_poses``),
random starts fit in their start square, ``hold_steps <= max_steps``. Names become output paths (results folders,
plot files), so the suite name and every task name must be a slug: ``[A-Za-z0-9][A-Za-z0-9._-]{0,63}`` (no ``/``, no
``..``, not absolute). Bounds, so that a suite cannot exhaust the machine: a file of at most 10 MB (``MAX_FILE_BYTES``),
at most 1000 tasks after ``random_feasible`` expansion (``count <= 1000``), at most 100 robots per task, 10000 seeds,
100 noise levels, 1000 layouts per task, 100 controllers; the EnvConfig bounds of ``minik_env.config`` apply to
``env``. A goal that ``minik_env.task.infeasibility`` proves unrealizable (a star with 6 or more leaves) is accepted
with a warning, and its episodes record the reason in ``extra["infeasible"]``.

Besides the files, ``random-N`` (N = 3..20) names a generated suite: 5 random feasible goals of N robots x 5 seeds
of random starts, with the reference's parameters.
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from minik_env import tasks as goals
from minik_env.config import EnvConfig
from minik_env.env import check_initial_poses, check_start_area
from minik_env.task import Task, check_thresholds

SUITE_KEYS = {"name", "description", "env", "tasks", "seeds", "noise_levels", "controllers"}
TASK_KEYS = {"name", "A", "goal", "reference", "random_feasible", "rho", "collision_distance", "layouts", "env"}
GOAL_KEYS = ("A", "goal", "reference", "random_feasible")
RANDOM_KEYS = {"n", "count", "seed"}
RANDOM_SUITE = re.compile(r"random-(\d+)")
RANDOM_SIZES = range(3, 21)
#: Suite and task names: they become folder and file names, so no separators, no leading dot, at most 64 characters.
NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]{0,63}")
MAX_FILE_BYTES = 10_000_000
MAX_TASKS = 1000  # after random_feasible expansion
MAX_ROBOTS = 100
MAX_RANDOM_COUNT = 1000
MAX_SEEDS = 10_000
MAX_NOISE_LEVELS = 100
MAX_LAYOUTS = 1000
MAX_CONTROLLERS = 100


class SuiteError(ValueError):
    """A malformed suite; the message reads ``FILE: task 'NAME': field 'KEY': problem``."""


@dataclass(frozen=True)
class SuiteTask:
    """One goal of a suite, with its start layouts (None: random starts) and its EnvConfig overrides."""

    name: str
    task: Task
    layouts: tuple[np.ndarray, ...] | None
    env: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class Suite:
    """A validated suite (see the module docstring for the file format)."""

    name: str
    description: str
    env: dict[str, Any]
    tasks: tuple[SuiteTask, ...]
    seeds: tuple[int, ...]
    noise_levels: tuple[float, ...] | None = None
    controllers: tuple[str, ...] = ("law",)
    source: str = "<dict>"

    def task(self, name: str) -> SuiteTask:
        for t in self.tasks:
            if t.name == name:
                return t
        raise ValueError(f"suite {self.name!r} has no task {name!r}; tasks: {[t.name for t in self.tasks]}")

    def subset(self, names: list[str] | None = None, max_robots: int | None = None) -> Suite:
        """The suite with only the named tasks (None: all), of those only the ones of at most ``max_robots``
        robots (None: any; e.g. the slots of a padded policy). The name stays, so results files resume across
        subsets. An unknown name, a bad bound or an empty subset is a ValueError naming it."""
        if max_robots is not None and not (isinstance(max_robots, (int, np.integer))
                                           and not isinstance(max_robots, (bool, np.bool_)) and max_robots >= 1):
            raise ValueError(f"max_robots must be None or an integer >= 1, got {max_robots!r}")
        if isinstance(names, str):  # a bare string would be read letter by letter
            raise ValueError(f"names must be a list of task names, got the string {names!r}")
        chosen = [self.task(name) for name in dict.fromkeys(names)] if names is not None else list(self.tasks)
        if names is not None and not chosen:
            raise ValueError(f"no task names given; suite {self.name!r} has {[t.name for t in self.tasks]}")
        kept = tuple(t for t in chosen if max_robots is None or len(t.task.A) <= max_robots)
        if not kept:
            which = f"of suite {self.name!r}" if names is None else f"of {[t.name for t in chosen]}"
            raise ValueError(f"no task {which} has at most {max_robots} robots (the fewest: "
                             f"{min(len(t.task.A) for t in chosen)})")
        return replace(self, tasks=kept)

    def with_env(self, overrides: dict[str, Any]) -> Suite:
        """The suite with EnvConfig fields ``overrides`` set for every task, beating the suite's env and the tasks'
        own. The name stays; a results file still resumes only the episodes of the same settings (a job's key
        hashes its resolved EnvConfig). An unknown field, a bad value, or a start layout that the new settings
        refuse (an arena that no longer holds it, bodies that now overlap) is a ValueError naming the task."""
        if not overrides:
            return self
        tasks = []
        for t in self.tasks:
            env = {**t.env, **overrides}
            try:
                config = EnvConfig.from_kwargs(**{**self.env, **env})
                config.check_success_possible()
                for k, layout in enumerate(t.layouts or (), start=1):
                    check_initial_poses(layout, len(t.task.A), config, name=f"layout {k}")
            except (TypeError, ValueError) as exc:
                raise ValueError(f"env overrides {overrides} on task {t.name!r} of suite {self.name!r}: {exc}") \
                    from None
            tasks.append(replace(t, env=env))
        return replace(self, env={**self.env, **overrides}, tasks=tuple(tasks))


SUITE_DIR = Path(__file__).with_name("suites")


def list_suites() -> list[tuple[str, str]]:
    """``[(name, description)]`` of the shipped suites and the generated ``random-N`` family."""
    shipped = sorted(p.name[:-len(".json")] for p in SUITE_DIR.iterdir() if p.name.endswith(".json"))
    rows = [(name, load_suite(name).description) for name in shipped]
    sizes = f"N = {RANDOM_SIZES.start}..{RANDOM_SIZES.stop - 1}"
    rows.append(("random-N", _random_suite_data(5)["description"].replace("of 5 robots", f"of N robots ({sizes})")))
    return rows


def load_suite(name_or_path: str | Path) -> Suite:
    """A shipped suite by name (``reference``, ``seed-turtlesim``, ``random-5``, ...) or a suite JSON file."""
    path = Path(name_or_path)
    if path.suffix == ".json" or path.is_file():
        return parse_suite(read_json(path), source=path.name)
    name = str(name_or_path)
    match = RANDOM_SUITE.fullmatch(name)
    if match:
        n = int(match.group(1))
        if n not in RANDOM_SIZES:
            raise ValueError(f"random-N suites exist for N = {RANDOM_SIZES.start}..{RANDOM_SIZES.stop - 1}, got {n}")
        return parse_suite(_random_suite_data(n), source=name)
    shipped = SUITE_DIR / f"{name}.json"
    if not shipped.is_file():
        if path.is_dir():
            raise SuiteError(f"{name}: is a folder, not a suite JSON file")
        names = [n for n, _ in list_suites()]
        raise ValueError(f"unknown suite {name!r}; shipped suites: {names}, or give a path to a suite JSON file")
    return parse_suite(json.loads(shipped.read_text()), source=f"{name}.json")


def read_json(path: Path) -> Any:
    """The JSON content of a suite (or task) file; every problem (a folder, a binary or oversized file, a syntax
    error, nesting too deep for the parser) is a SuiteError naming the file."""
    if not path.exists():
        raise FileNotFoundError(f"suite file {str(path)!r} does not exist")
    if path.is_dir():
        raise SuiteError(f"{path.name}: is a folder, not a suite JSON file")
    size = path.stat().st_size
    if size > MAX_FILE_BYTES:
        raise SuiteError(f"{path.name}: {size} bytes; a suite file may have at most {MAX_FILE_BYTES}")
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise SuiteError(f"{path.name}: not a UTF-8 text file (a suite is a JSON file)") from None
    except OSError as exc:
        raise SuiteError(f"{path.name}: cannot be read: {exc.strerror or exc}") from None
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise SuiteError(f"{path.name}: not valid JSON: {exc}") from None
    except RecursionError:
        raise SuiteError(f"{path.name}: not valid JSON: nested too deeply") from None
    except ValueError as exc:  # e.g. an integer of more than 4300 digits
        raise SuiteError(f"{path.name}: not valid JSON: {exc}") from None


def reference_env() -> dict[str, Any]:
    """The EnvConfig fields of the ``reference`` suite (the defaults of goals given by name and of ``random-N``)."""
    return dict(json.loads(SUITE_DIR.joinpath("reference.json").read_text())["env"])


def _random_suite_data(n: int) -> dict:
    return {
        "name": f"random-{n}",
        "description": f"5 random feasible connected goals of {n} robots x 5 seeds of random starts, rho 3 m, "
                       f"reference parameters",
        "env": reference_env(),
        "tasks": [{"name": f"random{n}", "random_feasible": {"n": n, "count": 5, "seed": 0}, "rho": 3.0,
                   "collision_distance": 0.5}],
        "seeds": [0, 1, 2, 3, 4],
    }


def parse_suite(data: Any, source: str = "<dict>") -> Suite:
    """Validate a suite given as a dict (as read from JSON); errors name ``source``, the task and the field."""

    def fail(message: str, task: str | None = None, key: str | None = None) -> SuiteError:
        where = [source] + ([f"task {task!r}"] if task is not None else []) + ([f"field {key!r}"] if key else [])
        return SuiteError(": ".join(where + [message]))

    if not isinstance(data, dict):
        raise fail(f"a suite must be a JSON object, got {type(data).__name__}")
    unknown = sorted(set(data) - SUITE_KEYS)
    if unknown:
        raise fail(f"unknown key(s) {unknown}; valid keys: {sorted(SUITE_KEYS)}")
    for key in ("name", "tasks", "seeds"):
        if key not in data:
            raise fail("missing", key=key)
    problem = _name_problem(data["name"])
    if problem:
        raise fail(problem, key="name")
    env = data.get("env", {})
    if not isinstance(env, dict):
        raise fail(f"must be an object of EnvConfig fields, got {env!r}", key="env")
    seeds = data["seeds"]
    if not (isinstance(seeds, list) and 0 < len(seeds) <= MAX_SEEDS and all(_is_int(s) and s >= 0 for s in seeds)
            and len(set(seeds)) == len(seeds)):
        raise fail(f"must be a non-empty list of at most {MAX_SEEDS} distinct integers >= 0, got {_short(seeds)}",
                   key="seeds")
    noise_levels = data.get("noise_levels")
    if noise_levels is not None and not (isinstance(noise_levels, list) and 0 < len(noise_levels) <= MAX_NOISE_LEVELS
                                         and all(_is_real(x) and math.isfinite(x) and x >= 0 for x in noise_levels)):
        raise fail(f"must be a non-empty list of at most {MAX_NOISE_LEVELS} finite numbers >= 0, got "
                   f"{_short(noise_levels)}", key="noise_levels")
    controllers = data.get("controllers", ["law"])
    if not (isinstance(controllers, list) and 0 < len(controllers) <= MAX_CONTROLLERS
            and all(isinstance(c, str) and c.strip() for c in controllers)):
        raise fail(f"must be a non-empty list of at most {MAX_CONTROLLERS} controller specs, got "
                   f"{_short(controllers)}", key="controllers")
    if not isinstance(data["tasks"], list) or not data["tasks"]:
        raise fail("must be a non-empty list of tasks", key="tasks")

    suite_tasks: list[SuiteTask] = []
    for index, entry in enumerate(data["tasks"], start=1):
        label = entry.get("name", entry.get("reference", f"#{index}")) if isinstance(entry, dict) else f"#{index}"
        try:
            suite_tasks.extend(_parse_task(entry, env, MAX_TASKS - len(suite_tasks)))
        except _FieldError as exc:
            raise fail(exc.message, _cut(str(label)), exc.key) from None
    names = [t.name for t in suite_tasks]
    duplicates = sorted({n for n in names if names.count(n) > 1})
    if duplicates:
        raise fail(f"task names must be unique, repeated: {duplicates}", key="tasks")
    return Suite(name=data["name"], description=str(data.get("description", "")), env=dict(env),
                 tasks=tuple(suite_tasks), seeds=tuple(seeds),
                 noise_levels=tuple(float(x) for x in noise_levels) if noise_levels is not None else None,
                 controllers=tuple(controllers), source=source)


def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _is_real(value: Any) -> bool:
    """A JSON number: int or float, not a bool (JSON true is Python True, an int) and not a string."""
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _short(value: Any, limit: int = 80) -> str:
    """``repr(value)``, cut to ``limit`` characters: an error message must not print a 10 MB list."""
    return _cut(repr(value), limit)


def _cut(text: str, limit: int = 80) -> str:
    return text if len(text) <= limit else f"{text[:limit]}..."


def _name_problem(name: Any) -> str | None:
    """Why ``name`` cannot be a suite or task name (it becomes a folder or file name), or None."""
    if isinstance(name, str) and NAME.fullmatch(name):
        return None
    return (f"must be a name of letters, digits, '.', '_' and '-' that starts with a letter or digit, at most 64 "
            f"characters (it names output files), got {_short(name)}")


class _FieldError(Exception):
    def __init__(self, key: str | None, message: str) -> None:
        super().__init__(message)
        self.key, self.message = key, message


def _parse_task(entry: Any, suite_env: dict, room: int) -> list[SuiteTask]:
    """One task entry -> one SuiteTask (or ``count`` of them for ``random_feasible``); at most ``room`` tasks."""
    if not isinstance(entry, dict):
        raise _FieldError(None, f"a task must be a JSON object, got {type(entry).__name__}")
    unknown = sorted(set(entry) - TASK_KEYS)
    if unknown:
        raise _FieldError(None, f"unknown key(s) {unknown}; valid keys: {sorted(TASK_KEYS)}")
    given = [k for k in GOAL_KEYS if k in entry]
    if len(given) != 1:
        raise _FieldError(None, f"give the goal by exactly one of {list(GOAL_KEYS)}, got {given or 'none'}")
    kind = given[0]
    if room < 1:
        raise _FieldError(None, f"a suite may have at most {MAX_TASKS} tasks")

    overrides = entry.get("env", {})
    if not isinstance(overrides, dict):
        raise _FieldError("env", f"must be an object of EnvConfig fields, got {_short(overrides)}")
    env = {**suite_env, **overrides}
    try:
        config = EnvConfig.from_kwargs(**env)
        config.check_success_possible()
    except (TypeError, ValueError) as exc:
        raise _FieldError("env", str(exc)) from None

    if kind == "reference":
        if set(entry) - {"reference", "name", "env"}:
            raise _FieldError(None, "a reference task takes its rho, collision distance and layouts from the "
                                    "reference data; only 'name' and 'env' may be added")
        if not isinstance(entry["reference"], str):
            raise _FieldError("reference", f"must be a reference goal name, got {_short(entry['reference'])}")
        try:
            task = goals.reference_task(entry["reference"])
        except ValueError as exc:
            raise _FieldError("reference", str(exc)) from None
        name = entry.get("name", entry["reference"])
        problem = _name_problem(name)
        if problem:
            raise _FieldError("name", problem)
        layouts = tuple(goals.reference_layout(k) for k in range(1, len(goals.reference_data()["layouts"]) + 1))
        for k, layout in enumerate(layouts, start=1):  # a task env may shrink the arena or grow the bodies
            _check_layout(layout, task.n, config, k)
        return [SuiteTask(name, task, layouts, overrides)]

    if "name" not in entry:
        raise _FieldError("name", "every task needs a name")
    problem = _name_problem(entry["name"])
    if problem:
        raise _FieldError("name", problem)
    if "rho" not in entry:
        raise _FieldError("rho", "missing")
    rho, collision_distance = entry["rho"], entry.get("collision_distance", 0.5)

    if kind == "random_feasible":
        if "layouts" in entry:
            raise _FieldError("layouts", "random goals start from random poses; drop the layouts")
        tasks = _random_goals(entry["random_feasible"], rho, collision_distance, room)
        names = [f"{entry['name']}-g{k + 1}" for k in range(len(tasks))]
        if _name_problem(names[-1]):
            raise _FieldError("name", f"{names[-1]!r}, the name of the last random goal, is longer than 64 "
                                      f"characters; shorten the task name")
        _check_random_starts(tasks[0], config)
        return [SuiteTask(name, task, None, overrides) for name, task in zip(names, tasks)]

    if kind == "goal":
        if not isinstance(entry["goal"], str):
            raise _FieldError("goal", f"must be a goal name such as 'cycle6', got {_short(entry['goal'])}")
        try:
            A = goals.goal_by_name(entry["goal"])
        except ValueError as exc:
            raise _FieldError("goal", str(exc)) from None
    else:
        A = entry["A"]
        if isinstance(A, list) and len(A) > MAX_ROBOTS:  # before building a large matrix
            raise _FieldError("A", f"a suite task may have at most {MAX_ROBOTS} robots, got {len(A)}")
    try:
        task = Task(A, rho, collision_distance)
    except ValueError as exc:  # Task checks A, then rho, then collision_distance; its messages start with the name
        message = str(exc)
        key = next((k for k in ("collision_distance", "rho") if message.startswith(k)), kind)
        raise _FieldError(key, message) from None
    if task.n > MAX_ROBOTS:
        raise _FieldError(kind, f"a suite task may have at most {MAX_ROBOTS} robots, got {task.n}")
    if "layouts" in entry:
        layouts = _parse_layouts(entry["layouts"], task.n, config)
    else:
        layouts = None
        _check_random_starts(task, config)
    return [SuiteTask(entry["name"], task, layouts, overrides)]


def _random_goals(spec: Any, rho: Any, collision_distance: Any, room: int) -> list[Task]:
    if not isinstance(spec, dict) or set(spec) - RANDOM_KEYS or "n" not in spec:
        raise _FieldError("random_feasible", f"must be an object {{'n': N, 'count': K, 'seed': S}} ('count' "
                                             f"default 5, 'seed' default 0), got {_short(spec)}")
    n, count, seed = spec["n"], spec.get("count", 5), spec.get("seed", 0)
    for key, value, low, high in (("n", n, 2, MAX_ROBOTS), ("count", count, 1, MAX_RANDOM_COUNT),
                                  ("seed", seed, 0, None)):
        if not (_is_int(value) and value >= low and (high is None or value <= high)):
            bound = f">= {low}" if high is None else f"in [{low}, {high}]"
            raise _FieldError("random_feasible", f"{key} must be an integer {bound}, got {_short(value)}")
    if count > room:  # checked before generating: each goal costs sampling time
        raise _FieldError("random_feasible", f"count {count} would take the suite beyond {MAX_TASKS} tasks")
    try:
        rho, collision_distance = check_thresholds(rho, collision_distance)
    except ValueError as exc:
        raise _FieldError("collision_distance" if str(exc).startswith("collision_distance") else "rho",
                          str(exc)) from None
    try:
        return [Task(goals.random_feasible(n, rho, np.random.default_rng([seed, k]), connected=True)[0], rho,
                     collision_distance) for k in range(count)]
    except (TypeError, ValueError, RuntimeError) as exc:
        raise _FieldError("random_feasible", str(exc)) from None


def _check_random_starts(task: Task, config: EnvConfig) -> None:
    """Random starts of ``task`` must fit in the start square (the env's own check, here before any episode)."""
    try:
        check_start_area(task.n, task.rho, task.collision_distance, config)
    except ValueError as exc:
        raise _FieldError("env", str(exc)) from None


def _check_layout(poses: np.ndarray, n: int, config: EnvConfig, k: int) -> None:
    """The env's rule for start poses (bodies apart, inside the arena), applied when the suite is parsed."""
    try:
        check_initial_poses(poses, n, config, name=f"layout {k}")
    except ValueError as exc:
        raise _FieldError("layouts", str(exc)) from None


def _parse_layouts(layouts: Any, n: int, config: EnvConfig) -> tuple[np.ndarray, ...]:
    if not isinstance(layouts, list) or not layouts:
        raise _FieldError("layouts", f"must be a non-empty list of start layouts, got {_short(layouts)}")
    if len(layouts) > MAX_LAYOUTS:
        raise _FieldError("layouts", f"at most {MAX_LAYOUTS} layouts per task, got {len(layouts)}")
    parsed = []
    for k, layout in enumerate(layouts, start=1):
        if not (isinstance(layout, list) and all(isinstance(pose, list) for pose in layout)):
            raise _FieldError("layouts", f"layout {k} is not a list of [x, y] or [x, y, theta] poses")
        bad = [v for pose in layout for v in pose if not _is_real(v)]  # true and "3" would pass as 1.0 and 3.0
        if bad:
            raise _FieldError("layouts", f"layout {k}: coordinates must be numbers, got {_short(bad[0])}")
        try:
            poses = np.asarray(layout, dtype=float)
        except (TypeError, ValueError):
            raise _FieldError("layouts", f"layout {k} is not a list of [x, y] or [x, y, theta] poses") from None
        if poses.ndim != 2 or poses.shape[0] != n or poses.shape[1] not in (2, 3):
            raise _FieldError("layouts", f"layout {k} must have shape ({n}, 2) or ({n}, 3) for {n} robots, "
                                         f"got {poses.shape}")
        _check_layout(poses, n, config, k)
        parsed.append(poses if poses.shape[1] == 3 else np.concatenate([poses, np.zeros((n, 1))], axis=1))
    return tuple(parsed)
