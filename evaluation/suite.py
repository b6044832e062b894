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

Besides the files, ``random-N`` (N = 3..10) names a generated suite: 5 random feasible goals of N robots x 5 seeds
of random starts, with the reference's parameters.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from minik_env import tasks as goals
from minik_env.config import EnvConfig
from minik_env.task import Task

SUITE_KEYS = {"name", "description", "env", "tasks", "seeds", "noise_levels", "controllers"}
TASK_KEYS = {"name", "A", "goal", "reference", "random_feasible", "rho", "collision_distance", "layouts", "env"}
GOAL_KEYS = ("A", "goal", "reference", "random_feasible")
RANDOM_KEYS = {"n", "count", "seed"}
RANDOM_SUITE = re.compile(r"random-(\d+)")
RANDOM_SIZES = range(3, 11)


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
    if path.suffix == ".json" or path.exists():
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
        names = [n for n, _ in list_suites()]
        raise ValueError(f"unknown suite {name!r}; shipped suites: {names}, or give a path to a suite JSON file")
    return parse_suite(json.loads(shipped.read_text()), source=f"{name}.json")


def read_json(path: Path) -> Any:
    """The JSON content of a suite (or task) file; a syntax error names the file."""
    if not path.exists():
        raise FileNotFoundError(f"suite file {str(path)!r} does not exist")
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as exc:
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
    if not isinstance(data["name"], str) or not data["name"]:
        raise fail(f"must be a non-empty string, got {data['name']!r}", key="name")
    env = data.get("env", {})
    if not isinstance(env, dict):
        raise fail(f"must be an object of EnvConfig fields, got {env!r}", key="env")
    seeds = data["seeds"]
    if not (isinstance(seeds, list) and seeds and all(isinstance(s, int) and s >= 0 for s in seeds)
            and len(set(seeds)) == len(seeds)):
        raise fail(f"must be a non-empty list of distinct integers >= 0, got {seeds!r}", key="seeds")
    noise_levels = data.get("noise_levels")
    if noise_levels is not None and not (isinstance(noise_levels, list) and noise_levels and all(
            isinstance(x, (int, float)) and x >= 0 for x in noise_levels)):
        raise fail(f"must be a non-empty list of numbers >= 0, got {noise_levels!r}", key="noise_levels")
    controllers = data.get("controllers", ["law"])
    if not (isinstance(controllers, list) and controllers and all(isinstance(c, str) and c for c in controllers)):
        raise fail(f"must be a non-empty list of controller specs, got {controllers!r}", key="controllers")
    if not isinstance(data["tasks"], list) or not data["tasks"]:
        raise fail("must be a non-empty list of tasks", key="tasks")

    suite_tasks: list[SuiteTask] = []
    for index, entry in enumerate(data["tasks"], start=1):
        label = entry.get("name", entry.get("reference", f"#{index}")) if isinstance(entry, dict) else f"#{index}"
        try:
            suite_tasks.extend(_parse_task(entry, env))
        except _FieldError as exc:
            raise fail(exc.message, str(label), exc.key) from None
    names = [t.name for t in suite_tasks]
    duplicates = sorted({n for n in names if names.count(n) > 1})
    if duplicates:
        raise fail(f"task names must be unique, repeated: {duplicates}", key="tasks")
    return Suite(name=data["name"], description=str(data.get("description", "")), env=dict(env),
                 tasks=tuple(suite_tasks), seeds=tuple(seeds),
                 noise_levels=tuple(float(x) for x in noise_levels) if noise_levels is not None else None,
                 controllers=tuple(controllers), source=source)


class _FieldError(Exception):
    def __init__(self, key: str | None, message: str) -> None:
        super().__init__(message)
        self.key, self.message = key, message


def _parse_task(entry: Any, suite_env: dict) -> list[SuiteTask]:
    """One task entry -> one SuiteTask (or ``count`` of them for ``random_feasible``)."""
    if not isinstance(entry, dict):
        raise _FieldError(None, f"a task must be a JSON object, got {type(entry).__name__}")
    unknown = sorted(set(entry) - TASK_KEYS)
    if unknown:
        raise _FieldError(None, f"unknown key(s) {unknown}; valid keys: {sorted(TASK_KEYS)}")
    given = [k for k in GOAL_KEYS if k in entry]
    if len(given) != 1:
        raise _FieldError(None, f"give the goal by exactly one of {list(GOAL_KEYS)}, got {given or 'none'}")
    kind = given[0]

    overrides = entry.get("env", {})
    if not isinstance(overrides, dict):
        raise _FieldError("env", f"must be an object of EnvConfig fields, got {overrides!r}")
    env = {**suite_env, **overrides}
    try:
        config = EnvConfig.from_kwargs(**env)
    except (TypeError, ValueError) as exc:
        raise _FieldError("env", str(exc)) from None

    if kind == "reference":
        if set(entry) - {"reference", "name", "env"}:
            raise _FieldError(None, "a reference task takes its rho, collision distance and layouts from the "
                                    "reference data; only 'name' and 'env' may be added")
        try:
            task = goals.reference_task(entry["reference"])
        except ValueError as exc:
            raise _FieldError("reference", str(exc)) from None
        layouts = tuple(goals.reference_layout(k) for k in range(1, len(goals.reference_data()["layouts"]) + 1))
        return [SuiteTask(entry.get("name", entry["reference"]), task, layouts, overrides)]

    if "name" not in entry or not isinstance(entry["name"], str) or not entry["name"]:
        raise _FieldError("name", f"every task needs a non-empty string name, got {entry.get('name')!r}")
    if "rho" not in entry:
        raise _FieldError("rho", "missing")
    rho, collision_distance = entry["rho"], entry.get("collision_distance", 0.5)

    if kind == "random_feasible":
        if "layouts" in entry:
            raise _FieldError("layouts", "random goals start from random poses; drop the layouts")
        return [SuiteTask(f"{entry['name']}-g{k + 1}", task, None, overrides)
                for k, task in enumerate(_random_goals(entry["random_feasible"], rho, collision_distance))]

    if kind == "goal":
        try:
            A = goals.goal_by_name(entry["goal"])
        except (TypeError, ValueError) as exc:
            raise _FieldError("goal", str(exc)) from None
    else:
        A = entry["A"]
    try:
        task = Task(A, rho, collision_distance)
    except ValueError as exc:  # Task checks A, then rho, then collision_distance; its messages start with the name
        message = str(exc)
        key = next((k for k in ("collision_distance", "rho") if message.startswith(k)), kind)
        raise _FieldError(key, message) from None
    layouts = _parse_layouts(entry["layouts"], task.n, config) if "layouts" in entry else None
    return [SuiteTask(entry["name"], task, layouts, overrides)]


def _random_goals(spec: Any, rho: Any, collision_distance: Any) -> list[Task]:
    if not isinstance(spec, dict) or set(spec) - RANDOM_KEYS or "n" not in spec:
        raise _FieldError("random_feasible", f"must be an object {{'n': N, 'count': K, 'seed': S}} ('count' "
                                             f"default 5, 'seed' default 0), got {spec!r}")
    n, count, seed = spec["n"], spec.get("count", 5), spec.get("seed", 0)
    for key, value, minimum in (("n", n, 2), ("count", count, 1), ("seed", seed, 0)):
        if not isinstance(value, int) or value < minimum:
            raise _FieldError("random_feasible", f"{key} must be an integer >= {minimum}, got {value!r}")
    try:
        rho = float(rho)
        return [Task(goals.random_feasible(n, rho, np.random.default_rng([seed, k]), connected=True)[0], rho,
                     collision_distance) for k in range(count)]
    except (TypeError, ValueError) as exc:
        raise _FieldError("rho", str(exc)) from None


def _parse_layouts(layouts: Any, n: int, config: EnvConfig) -> tuple[np.ndarray, ...]:
    if not isinstance(layouts, list) or not layouts:
        raise _FieldError("layouts", f"must be a non-empty list of start layouts, got {layouts!r}")
    parsed = []
    for k, layout in enumerate(layouts, start=1):
        try:
            poses = np.asarray(layout, dtype=float)
        except (TypeError, ValueError):
            raise _FieldError("layouts", f"layout {k} is not a list of [x, y] or [x, y, theta] poses") from None
        if poses.ndim != 2 or poses.shape[0] != n or poses.shape[1] not in (2, 3):
            raise _FieldError("layouts", f"layout {k} must have shape ({n}, 2) or ({n}, 3) for {n} robots, "
                                         f"got {poses.shape}")
        if not np.all(np.isfinite(poses)):
            raise _FieldError("layouts", f"layout {k} contains NaN or infinite values")
        gaps = np.linalg.norm(poses[:, None, :2] - poses[None, :, :2], axis=-1)[np.triu_indices(n, 1)]
        if gaps.min() < 2 * config.radius:
            raise _FieldError("layouts", f"layout {k}: robots overlap ({gaps.min():.3f} m apart, bodies of radius "
                                         f"{config.radius} need {2 * config.radius:.3f} m)")
        parsed.append(poses if poses.shape[1] == 3 else np.concatenate([poses, np.zeros((n, 1))], axis=1))
    return tuple(parsed)
