"""Do the on-board estimates stay right while the team sees itself, and are wrong ones marked stale?

For each N and controller, one episode of ``random-N``'s goal K from ``reset(seed=S)`` (S = 0 unless ``--seed``;
on-board, noise 0.05 of ``gaussian_relative``, encoder odometry), step by step:

- *connected by sight*: the graph of the pairs in which one robot detected the other within the last ``window_s``
  (the true detections of the camera model) connects the team, and every robot knows every other;
- the median over pairs of the placement error (``env.estimate_errors()``: where robot i places robot j relative to
  itself, against the truth; with exact odometry the error of j's completed position in i's initial frame) on those
  steps: its largest value, and the share of those steps on
  which it exceeds 0.1 m;
- the estimates off by more than 0.3 m (robot-pair-steps, connected or not) and how many of them were *fresh*
  (``age <= window_s`` in the observation): a wrong estimate should be stale, not confident; and the last time a
  fresh one was wrong.

Usage: ``python scripts/estimate_health.py [--sizes 3,5,7,10] [--controllers discovery+law,discovery+planner,
discovery+random:seed=0] [--goal 0] [--seed 0 | --seed 0-24 | --seed 3,7] [--steps 1500] [--jobs 1] [--env
KEY=VALUE ...] [--trust-floor M] [--lever-arm M] [--out out/estimate_health.md] [--plot PATH]``. One row per seed,
N and controller, then the verdict on the target: how many episodes' teams connected by sight, and which of them
broke 0.1 m; then per controller how many episodes were realized within ``--steps`` and their median time. The
plot (``--plot``, by default ``--out`` with ``.png``) shows every connected episode's largest median error against
N.
``--jobs`` runs episodes in that many processes (the rows are the same). ``--env KEY=VALUE`` sets an EnvConfig field
for every episode, as ``minik bench --env`` does (``--env window_s=30``; not ``noise_level`` or ``max_steps``, which
the script fixes), and the verdict names the settings. ``--trust-floor`` and ``--lever-arm`` are experiments, not
env settings (``scripts/estimator_knobs.py``, as in ``scripts/time_split.py``): they loosen the estimator's trust
gate for this run, to see whether the error target still holds under it.
"""

from __future__ import annotations

import argparse
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import minik_env  # noqa: E402
from controllers import make_controller  # noqa: E402
from evaluation.cli import env_setting_for, settings_note, split_specs  # noqa: E402
from evaluation.episode import start_episode, step_episode  # noqa: E402
from evaluation.metrics import write_lines  # noqa: E402
from evaluation.suite import load_suite  # noqa: E402
from minik_env.env import MinikParallelEnv  # noqa: E402
from scripts import estimator_knobs  # noqa: E402

WRONG = 0.3  # m: an estimate this far off is wrong
TARGET = 0.1  # m: the median error while connected by sight
FIXED = {"noise_level": "0.05 (the issue's level)", "max_steps": "set by --steps"}  # fields --env may not set


def connected(adjacency: np.ndarray) -> bool:
    """Whether the undirected graph ``(N, N)`` bool connects every node."""
    reached, frontier = np.zeros(len(adjacency), dtype=bool), [0]
    reached[0] = True
    while frontier:
        new = adjacency[frontier].any(axis=0) & ~reached
        reached |= new
        frontier = np.flatnonzero(new).tolist()
    return bool(reached.all())


def make_env(n: int, goal: int, steps: int, settings: tuple = ()) -> MinikParallelEnv:
    """random-N's goal ``goal`` on board at noise 0.05, with the ``--env`` settings ``((field, value), ...)``."""
    task = load_suite(f"random-{n}").tasks[goal].task
    return minik_env.parallel_env(task.A, task.rho, task.collision_distance, max_steps=steps, noise_level=0.05,
                                  **dict(settings))


def episode(n: int, spec: str, goal: int, steps: int, seed: int = 0, settings: tuple = ()) -> dict:
    env = make_env(n, goal, steps, settings)
    controller = make_controller(spec)
    obs = start_episode(env, controller, seed=seed)
    last_seen = np.full((n, n), -np.inf)
    detector = env.provider._detector

    def watched(poses, config, rng):  # the camera model's true detections, for the connectivity test only
        batch = detector(poses, config, rng)
        last_seen[batch.seen | batch.seen.T] = env.time
        return batch

    env.provider._detector = watched
    window, off = env.config.window_s, ~np.eye(n, dtype=bool)
    connected_medians, wrong_ages, fresh_wrong_times = [], [], []
    for _ in step_episode(env, controller, obs):
        errors, age = env.estimate_errors(), env.provider.estimates().age  # (N, N) each
        if np.isfinite(errors[off]).all() and connected(env.time - last_seen <= window):
            connected_medians.append(float(np.median(errors[off])))
        wrong = np.isfinite(errors) & (errors > WRONG)
        wrong_ages.extend(age[wrong].tolist())
        if (age[wrong] <= window).any():
            fresh_wrong_times.append(env.time)
    medians, ages = np.array(connected_medians), np.array(wrong_ages)
    return {"seed": seed, "goal": goal, "n": n, "controller": spec, "steps": env.step_count,
            "realized": bool(env.hold >= env.config.hold_steps),
            "connected_steps": len(medians), "max_median": float(medians.max()) if medians.size else None,
            "share_over": float((medians > TARGET).mean()) if medians.size else None,
            "wrong": int(ages.size), "wrong_fresh": int((ages <= window).sum()),
            "wrong_median_age": float(np.median(ages)) if ages.size else None,
            "last_fresh_wrong": max(fresh_wrong_times) if fresh_wrong_times else None}


def fmt(value, pattern: str) -> str:
    return "-" if value is None else format(value, pattern)


def parse_seeds(text: str) -> list[int]:
    """``"4"``, ``"0-24"`` (both ends included) or ``"3,7,10"`` -> the seeds, each >= 0."""
    seeds: list[int] = []
    for part in text.split(","):
        low, dash, high = part.strip().partition("-")
        if not (low.isdigit() and (high.isdigit() or not dash)):
            raise ValueError(f"seeds must be S, A-B or comma-separated seeds >= 0, got {text!r}")
        if int(high or low) < int(low):
            raise ValueError(f"seed range {part.strip()!r} runs backwards")
        seeds.extend(range(int(low), int(high or low) + 1))
    return seeds


def verdict(rows: list[dict]) -> list[str]:
    """The target over all rows: the episodes whose team connected by sight, and those of them over TARGET."""
    connected = [r for r in rows if r["connected_steps"]]
    over = [r for r in connected if r["max_median"] > TARGET]
    lines = [f"Episodes whose team connected by sight: {len(connected)} of {len(rows)}; of them with a median error "
             f"over {TARGET} m on some connected step: {len(over)}."]
    lines += [f"- seed {r['seed']}, N = {r['n']}, `{r['controller']}`: {r['max_median']:.3f} m" for r in over]
    return lines


def realized(rows: list[dict], dt: float = 0.1) -> list[str]:
    """Per controller: its episodes realized within the limit, and their median time to realize (s)."""
    lines = []
    for spec in dict.fromkeys(r["controller"] for r in rows):
        done = [r["steps"] * dt for r in rows if r["controller"] == spec and r["realized"]]
        total = sum(r["controller"] == spec for r in rows)
        median = f", median {np.median(done):.1f} s" if done else ""
        lines.append(f"- `{spec}` realized {len(done)} of {total}{median}")
    return lines


def plot(rows: list[dict], path: Path, settings: tuple = ()) -> None:
    """Every connected episode's largest median error against N, one colour per controller, and the target; the
    ``--env`` settings in the title."""
    from minik_env.rendering import new_figure  # own Agg canvas: the process's matplotlib backend stays as it is

    fig = new_figure(figsize=(7, 4))
    ax = fig.subplots()
    specs = list(dict.fromkeys(r["controller"] for r in rows))
    for k, spec in enumerate(specs):
        mine = [r for r in rows if r["controller"] == spec]
        done = [r for r in mine if r["connected_steps"]]
        x = np.array([r["n"] for r in done]) + 0.25 * (k - (len(specs) - 1) / 2)
        ax.scatter(x, [r["max_median"] for r in done], s=14, alpha=0.7,
                   label=f"{spec} ({len(done)} of {len(mine)} connected)")
    ax.axhline(TARGET, color="k", lw=1, ls="--", label=f"target {TARGET} m")
    ax.set_xticks(sorted({r["n"] for r in rows}))
    ax.set_xlabel("robots N")
    ax.set_ylabel("largest median placement error while connected (m)")
    seeds = sorted({r["seed"] for r in rows})
    extra = "".join(f", {k}={v}" for k, v in settings)
    ax.set_title(f"random-N, goal {rows[0]['goal']}, seeds {seeds[0]}-{seeds[-1]}, on-board 0.05{extra}", fontsize=9)
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)


def _run(job: tuple) -> dict:
    return episode(*job)


def episodes(jobs: list[tuple], processes: int):
    """:func:`episode` of every job, in order, in ``processes`` processes (1: this one)."""
    if processes == 1:
        yield from map(_run, jobs)
        return
    with ProcessPoolExecutor(processes) as pool:
        yield from pool.map(_run, jobs)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sizes", default="3,5,7,10")
    parser.add_argument("--controllers", default="discovery+law,discovery+planner,discovery+random:seed=0")
    parser.add_argument("--goal", type=int, default=0, help="index of the random-N goal (0..4)")
    parser.add_argument("--seed", default="0",
                        help="reset seed(s): the starts and the sensor noise; S, A-B or comma-separated")
    parser.add_argument("--steps", type=int, default=1500, help="episode limit (steps of 0.1 s)")
    parser.add_argument("--jobs", type=int, default=1, help="episodes run in this many processes")
    parser.add_argument("--env", type=env_setting_for(FIXED), action="append", metavar="KEY=VALUE", default=[],
                        help="set an EnvConfig field for every episode (repeatable): --env window_s=30")
    estimator_knobs.add_arguments(parser)
    parser.add_argument("--out", type=Path, default=Path("out/estimate_health.md"))
    parser.add_argument("--plot", type=Path, help="the plot (default: --out with .png)")
    args = parser.parse_args()
    try:
        seeds = parse_seeds(args.seed)
    except ValueError as error:
        parser.error(f"--seed: {error}")
    try:
        sizes = [int(x) for x in args.sizes.split(",")]
    except ValueError:
        parser.error(f"--sizes must be comma-separated integers, got {args.sizes!r}")
    specs = split_specs(args.controllers)
    for spec in specs:
        make_controller(spec)  # a bad spec fails before any episode runs
    if not 0 <= args.goal <= 4 or args.steps < 1 or args.jobs < 1 or not all(3 <= n <= 10 for n in sizes):
        parser.error("--goal in 0..4, --steps >= 1, --jobs >= 1, --sizes in 3..10")
    settings = tuple(args.env)
    try:
        for n in sizes:
            make_env(n, args.goal, args.steps, settings)  # a bad setting fails before any episode runs
    except (TypeError, ValueError) as error:
        parser.error(f"--env: {error}")
    estimator_knobs.apply(parser, args)
    lines = [f"| seed | N | controller | steps | realized | steps connected by sight | largest median error then [m] | "
             f"share of them over {TARGET} m | estimates off by > {WRONG} m (robot-pair-steps) | of them fresh "
             f"(age <= window_s) | their median age [s] | last step with a fresh wrong one [s] |", "|---" * 12 + "|"]
    jobs = [(n, spec, args.goal, args.steps, seed, settings) for seed in seeds for n in sizes for spec in specs]
    rows = []
    for r in episodes(jobs, args.jobs):
        rows.append(r)
        lines.append(f"| {r['seed']} | {r['n']} | `{r['controller']}` | {r['steps']} | "
                     f"{'yes' if r['realized'] else 'no'} | {r['connected_steps']} | {fmt(r['max_median'], '.3f')} | "
                     f"{fmt(r['share_over'], '.2f')} | {r['wrong']} | {r['wrong_fresh']} | "
                     f"{fmt(r['wrong_median_age'], '.1f')} | {fmt(r['last_fresh_wrong'], '.1f')} |")
        print(lines[-1], flush=True)
    summary = verdict(rows) + ["Realized within --steps:"] + realized(rows) + settings_note(settings)
    lines += [""] + summary
    print("\n".join(summary), flush=True)
    write_lines(lines, args.out)
    plot(rows, args.plot or args.out.with_suffix(".png"), settings)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
