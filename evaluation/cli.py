"""``minik run`` (one episode) and ``minik bench`` (a suite), added to the ``minik`` command line.

``minik run --task tree5 --layout 3 --controller law --sensor oracle --seed 0`` runs exactly the episode that
``minik bench --suite reference --sensor oracle`` runs for tree5 from pos3 with seed 0.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import platform
import re
import sys
import time
from collections.abc import Callable, Iterable
from pathlib import Path

from controllers.base import with_discovery
from evaluation.runner import BACKENDS, SENSOR_SETTINGS
from evaluation.suite import Suite, SuiteTask, load_suite, parse_suite, read_json, reference_env
from minik_env import tasks as goals
from minik_env.config import EnvConfig
from minik_env.rendering import check_video_path, check_writable_folder


def split_specs(text: str) -> list[str]:
    """``"law:k=3,mapping=near_identity,random"`` -> ``["law:k=3,mapping=near_identity", "random"]``: a part
    ``key=value`` without ``:`` continues the previous spec's parameters."""
    specs: list[str] = []
    for part in (p.strip() for p in text.split(",")):
        if not part:
            continue
        if specs and "=" in part and ":" not in part:
            specs[-1] += f",{part}"
        else:
            specs.append(part)
    if not specs:
        raise ValueError(f"no controller spec in {text!r}")
    return specs


def progress_line(label: str, dt: float):
    """A one-line progress display on stderr, redrawn in place."""
    start = time.perf_counter()
    tty = sys.stderr.isatty()
    every = 10 if tty else 500  # redraw in place on a terminal; a line every 50 s of simulated time in a log

    def show(step: int, max_steps: int, realized: bool) -> None:
        if step % every and step != max_steps:
            return
        bar = "#" * int(30 * step / max_steps)
        sys.stderr.write(f"{chr(13) if tty else ''}{label} [{bar:<30}] step {step}/{max_steps} "
                         f"t={step * dt:6.1f} s {'realized' if realized else 'moving  '} "
                         f"({time.perf_counter() - start:5.1f} s wall){'' if tty else chr(10)}")
        sys.stderr.flush()

    return show


def resolve_specs(specs: list[str], suite, sensor: str | None, discovery: bool) -> list[str]:
    """The specs the CLI runs: on on-board sensing (the suite's or ``--sensor``), ``discovery+`` is added to a spec
    that lacks it, unless ``--no-discovery``; the change is printed, and each record names the spec that ran."""
    observation = SENSOR_SETTINGS[sensor]["observation"] if sensor else suite.env.get("observation", "onboard")
    if observation != "onboard" or not discovery:
        return specs
    resolved = [with_discovery(spec) for spec in specs]
    changed = [f"{a} -> {b}" for a, b in zip(specs, resolved) if a != b]
    if changed:
        print(f"on-board sensing: running {', '.join(changed)} (the discovery turn first; --no-discovery runs the "
              f"specs as given)", file=sys.stderr)
    return resolved


# argparse types: a bad value is "minik CMD: error: argument --X: ..." before anything runs
def _int_at_least(low: int):
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            value = None
        if value is None or value < low:
            raise argparse.ArgumentTypeError(f"expected an integer >= {low}, got {text!r}")
        return value

    parse.__name__ = f"integer >= {low}"
    return parse


positive_int = _int_at_least(1)
nonnegative_int = _int_at_least(0)


def _number(text: str, positive: bool) -> float:
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not math.isfinite(value) or (value <= 0 if positive else value < 0):
        raise argparse.ArgumentTypeError(f"expected a finite number {'> 0' if positive else '>= 0'}, got {text!r}")
    return value


def positive_number(text: str) -> float:
    return _number(text, positive=True)


def level(text: str) -> float:
    """A noise level: a finite number >= 0."""
    return _number(text, positive=False)


def _floats(text: str) -> list[float]:
    parts = [x for x in text.split(",") if x.strip()]
    if not parts:
        raise argparse.ArgumentTypeError(f"expected comma-separated noise levels, got {text!r}")
    try:
        return [level(x) for x in parts]
    except argparse.ArgumentTypeError:
        raise argparse.ArgumentTypeError(f"expected comma-separated finite numbers >= 0, got {text!r}") from None


#: EnvConfig fields that ``--env`` may not set: each has its own option (``--sensor``, ``--noise-model``, ``--noise``
#: with a suite's noise axis, ``--max-steps``, ``--video``).
FLAGGED_FIELDS = {"observation": "--sensor", "sensor": "--sensor", "noise_model": "--noise-model",
                  "noise_level": "--noise", "max_steps": "--max-steps", "render_mode": "--video (minik run)"}


def env_setting(text: str) -> tuple[str, object]:
    """``--env KEY=VALUE``: an EnvConfig field and its value, read as JSON (``0.3``, ``true``, ``null``,
    ``[-10, 10, -10, 10]``), else as a string (``odometry=exact``). The field must exist and have no option of its
    own; the value is checked with the suite's settings (:meth:`evaluation.suite.Suite.with_env`)."""
    key, equals, raw = text.partition("=")
    key = key.strip()
    if not equals or not key:
        raise argparse.ArgumentTypeError(f"expected KEY=VALUE (an EnvConfig field), got {text!r}")
    fields = sorted(f.name for f in dataclasses.fields(EnvConfig))
    if key not in fields:
        raise argparse.ArgumentTypeError(f"unknown EnvConfig field {key!r}; valid fields: {fields}")
    if key in FLAGGED_FIELDS:
        raise argparse.ArgumentTypeError(f"set {key} with {FLAGGED_FIELDS[key]}, not --env")
    try:
        value = json.loads(raw)
    except json.JSONDecodeError:
        value = raw
    return key, tuple(value) if isinstance(value, list) else value


def env_setting_for(fixed: dict[str, str]) -> Callable[[str], tuple[str, object]]:
    """The ``--env`` argument type of a script that sets the fields ``fixed`` itself (field -> how it is set, for the
    message): :func:`env_setting`, refusing those fields too."""
    def parse(text: str) -> tuple[str, object]:
        key = text.partition("=")[0].strip()
        if key in fixed:
            raise argparse.ArgumentTypeError(f"{key} is {fixed[key]} in this script, not an --env setting")
        return env_setting(text)
    return parse


def settings_note(settings: Iterable[tuple[str, object]], per: str = "episode") -> list[str]:
    """The line a results file ends with when ``--env`` settings applied (none: no line)."""
    settings = list(settings)
    if not settings:
        return []
    return [f"EnvConfig settings for every {per}: " + ", ".join(f"{k}={v!r}" for k, v in settings) + "."]


def resolve_task(text: str, rho: float | None = None) -> tuple[Suite, SuiteTask]:
    """``--task``: ``SUITE:TASK`` (suite name or file), a suite or task JSON file, a reference goal (tree5, ...),
    a named goal (cycle6: random starts, rho ``rho``, default 3 m) or a one-task suite name. ``rho`` applies to a
    named goal only: every other task has its own, and a ``--rho`` that would be ignored is refused."""
    named = False
    if ":" in text:
        suite_text, _, name = text.rpartition(":")
        suite = load_suite(suite_text)
        task = suite.task(name)
    elif text in goals.REFERENCE_GOALS and not Path(text).is_file():
        suite = load_suite("reference")
        task = suite.task(text)
    else:
        path = Path(text)
        if path.suffix == ".json" or path.is_file():
            data = read_json(path)
            if isinstance(data, dict) and "tasks" not in data:  # a single task entry; the file stem may not be a slug
                stem = re.sub(r"[^A-Za-z0-9._-]", "-", path.stem).lstrip("._-")[:64] or "task"
                data = {"name": stem, "env": reference_env(), "tasks": [data], "seeds": [0]}
            suite = parse_suite(data, source=path.name)
        else:
            try:
                goals.goal_by_name(text)
            except ValueError as goal_error:
                try:
                    suite = load_suite(text)
                except ValueError as suite_error:
                    raise ValueError(f"--task {text!r} is neither a goal nor a suite: {goal_error}; "
                                     f"{suite_error}") from None
            else:
                named = True
                suite = parse_suite({"name": text, "env": reference_env(),
                                     "tasks": [{"name": text, "goal": text, "rho": 3.0 if rho is None else rho}],
                                     "seeds": [0]}, source=text)
        if len(suite.tasks) != 1:
            raise ValueError(f"suite {suite.name!r} has several tasks; pick one with {text}:TASK, one of "
                             f"{[t.name for t in suite.tasks]}")
        task = suite.tasks[0]
    if rho is not None and not named:
        raise ValueError(f"--rho applies to a named goal such as cycle6; task {text!r} has its own rho "
                         f"({task.task.rho:g} m)")
    return suite, task


def check_out_folder(out: Path) -> None:
    """``--out`` must be a folder this process can create or write into (checked before any episode runs)."""
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {str(out)!r} is a file, not a folder")
    check_writable_folder(out, what="--out")


def cmd_run(args: argparse.Namespace) -> int:
    from evaluation.runner import check_controllers, execute, make_job

    if args.video is not None:
        check_video_path(args.video)  # before the episode, not after it
    suite, task = resolve_task(args.task, args.rho)
    suite = suite.with_env(dict(args.env or []))
    task = suite.task(task.name)
    layout = args.layout if args.layout is not None or task.layouts is None else 1
    [spec] = resolve_specs([args.controller or suite.controllers[0]], suite, args.sensor, args.discovery)
    job = make_job(suite, task, spec, layout=layout, seed=args.seed,
                   sensor=args.sensor, noise_model=args.noise_model, noise=args.noise, max_steps=args.max_steps)
    check_controllers([job])
    progress = None if args.json else progress_line(f"  {job.task}", EnvConfig.from_kwargs(**job.env).dt)
    episode, trace = execute(job, record_frames=args.video is not None, progress=progress)
    if progress is not None:
        sys.stderr.write("\n")
    if args.video is not None:
        from minik_env.rendering import write_video

        write_video(trace.frames, args.video, fps=20)
    if args.json:
        print(json.dumps(episode, indent=2))
        return 0
    outcome = (f"REALIZED at t = {episode['time_to_realize']:.1f} s" if episode["realized"]
               else f"NOT realized within {episode['sim_time']:.0f} s")
    first = episode["time_to_first_realize"]
    path = sum(episode["path_length"]) / len(episode["path_length"])
    print(f"{job.describe()}: {outcome} (first realized {'-' if first is None else f'{first:.1f} s'}), "
          f"mean path {path:.2f} m, {episode['collisions']} collisions, min separation "
          f"{episode['min_separation']:.2f} m, {episode['wall_s']:.1f} s wall"
          + (f"; wrote {args.video}" if args.video else ""))
    return 0


def _task_names(text: str | None) -> list[str] | None:
    """``--tasks`` without blanks and repeats: ``" a, b,a"`` -> ``["a", "b"]``."""
    return None if text is None else list(dict.fromkeys(name.strip() for name in text.split(",") if name.strip()))


def _command_line(args: argparse.Namespace) -> str:
    """The ``minik bench`` command that reproduces ``args`` (for the header of summary.md)."""
    options = {"suite": args.suite, "controllers": args.controllers, "sensor": args.sensor,
               "noise-model": args.noise_model, "noise": ",".join(f"{x:g}" for x in args.noise or []) or None,
               "max-steps": args.max_steps, "limit": args.limit,
               "tasks": ",".join(_task_names(args.tasks) or []) or None, "max-robots": args.max_robots,
               "jobs": args.jobs,
               "backend": None if args.backend == "process" else args.backend, "address": args.address}
    settings = "".join(f" --env {k}={json.dumps(v)}" for k, v in args.env or [])
    return "minik bench " + " ".join(f"--{k} {v}" for k, v in options.items() if v is not None) + settings


def cmd_bench(args: argparse.Namespace) -> int:
    from evaluation import metrics, plots
    from evaluation.runner import run_suite

    suite = load_suite(args.suite)
    if args.tasks is not None or args.max_robots is not None:
        suite = suite.subset(_task_names(args.tasks), args.max_robots)
    suite = suite.with_env(dict(args.env or []))
    controllers = split_specs(args.controllers) if args.controllers else list(suite.controllers)
    controllers = resolve_specs(controllers, suite, args.sensor, args.discovery)
    out = Path(args.out or f"out/bench/{suite.name}")
    check_out_folder(out)  # run_suite then checks the plan and every spec: nothing is written before both pass
    start = time.perf_counter()
    results = run_suite(suite, controllers, sensor=args.sensor, noise_model=args.noise_model,
                        noise_levels=args.noise, max_steps=args.max_steps, limit=args.limit,
                        trajectories=args.trajectories, jobs=args.jobs, results_path=out / "results.json",
                        progress=not args.quiet, backend=args.backend, address=args.address,
                        allow_mixed=args.allow_mixed)
    rows = results.summary()
    metrics.write_csv(rows, out / "summary.csv")
    table = metrics.markdown_table(rows)
    machine = f"{platform.machine()} {os.cpu_count()} CPUs, Python {platform.python_version()}"
    (out / "summary.md").write_text(
        f"# {suite.name}\n\n{suite.description}\n\n`{_command_line(args)}`: "
        f"{len(results.episodes)} episodes ({results.computed} run now, {args.jobs} jobs"
        f"{'' if args.backend == 'process' else f' on {args.backend}'}, "
        f"{time.perf_counter() - start:.0f} s wall; {machine}), seeds {list(suite.seeds)}.\n\n{table}")
    plots.plot_success_vs_noise(results.episodes, out / "success_vs_noise.png")
    plots.plot_time_to_realize(results.episodes, out / "time_to_realize.png")
    plots.plot_episode_trajectories(results.episodes, suite, out / "trajectories")
    print(table, end="")
    print(f"wrote {out}/results.jsonl, results.json, summary.csv, summary.md, success_vs_noise.png, "
          f"time_to_realize.png, trajectories/ ({results.computed} episodes run, "
          f"{len(results.episodes) - results.computed} resumed)")
    return 0


def add_commands(subparsers) -> None:
    """Add ``run`` and ``bench`` to the ``minik`` subcommands."""
    from minik_env.config import NOISE_MODELS

    run = subparsers.add_parser("run", help="one episode of a controller on a task, with an optional video")
    run.add_argument("--task", default="tree5",
                     help="reference goal (tree5, ...), named goal with random starts (cycle6), suite or task JSON "
                          "file, or SUITE:TASK (default tree5)")
    run.add_argument("--layout", type=positive_int, help="start layout, from 1 (pos1..pos10 of the reference); "
                                                "default 1 where the task has layouts")
    run.add_argument("--controller", help="controller spec: law, law:k=3, random:seed=0, ... (default: the suite's "
                                          "first, else law)")
    run.add_argument("--rho", type=positive_number,
                     help="rho of a named goal such as cycle6 (default 3); other tasks have their own")
    run.add_argument("--json", action="store_true", help="print the episode record as JSON")
    run.add_argument("--video", help="write a .gif or .mp4 of the episode")
    run.set_defaults(func=cmd_run)

    bench = subparsers.add_parser("bench", help="every controller on every task, layout, seed and noise level of "
                                                "a suite: results.jsonl/.json, summary.csv/.md and plots")
    bench.add_argument("--suite", default="reference", help="suite name (minik tasks lists them) or JSON file")
    bench.add_argument("--controllers", help="comma-separated controller specs (default: the suite's)")
    bench.add_argument("--noise", type=_floats, help="comma-separated noise levels (default: the suite's)")
    bench.add_argument("--jobs", type=positive_int, default=1,
                       help="worker processes, or the CPUs of a local Ray (default 1; on a Ray cluster, its CPUs)")
    bench.add_argument("--backend", choices=list(BACKENDS), default="process",
                       help="process: spawned worker processes (default); ray: Ray tasks, on a local Ray of --jobs "
                            "CPUs or on the cluster at --address (needs the ray extra)")
    bench.add_argument("--address", help="Ray cluster to run on (auto, HOST:6379, ray://HOST:10001); --backend ray")
    bench.add_argument("--out", help="output folder (default out/bench/SUITE); rerunning resumes")
    bench.add_argument("--limit", type=positive_int, help="only the first K starts of every task (quick checks)")
    bench.add_argument("--tasks", help="comma-separated task names: only these tasks of the suite")
    bench.add_argument("--max-robots", type=positive_int,
                       help="only the tasks of at most M robots (e.g. a padded policy's observation slots)")
    bench.add_argument("--trajectories", type=nonnegative_int, default=4,
                       help="trajectory plots: first start of the first K tasks per controller (default 4)")
    bench.add_argument("--quiet", action="store_true", help="no progress bar")
    bench.add_argument("--allow-mixed", action="store_true",
                       help="on resume, reuse episodes run by another package version or git commit")
    bench.set_defaults(func=cmd_bench)

    for parser in (run, bench):
        parser.add_argument("--sensor", choices=list(SENSOR_SETTINGS),
                            help="onboard (fast marker model), oracle (complete information), aruco_image "
                                 "(rendered images) or matched (the fast model matched to the images) (default: "
                                 "onboard; a suite's env may say otherwise)")
        parser.add_argument("--noise-model", choices=list(NOISE_MODELS), help="detection noise model")
        parser.add_argument("--max-steps", type=positive_int, help="episode limit in steps (default: the suite's)")
        parser.add_argument("--env", type=env_setting, action="append", metavar="KEY=VALUE",
                            help="set an EnvConfig field for every episode, beating the suite's env "
                                 "(repeatable): --env comm_drop_rate=0.3 --env odometry=exact")
        parser.add_argument("--no-discovery", dest="discovery", action="store_false",
                            help="on on-board sensing, run the specs as given (default: add discovery+ where missing)")
    run.add_argument("--noise", type=level, help="noise level (default: the calibrated one)")
    run.add_argument("--seed", type=nonnegative_int, default=0,
                     help="suite seed: random starts and sensor noise (default 0)")
