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
discovery+random:seed=0] [--goal 0] [--seed 0] [--steps 1500] [--trust-floor M] [--lever-arm M] [--out
out/estimate_health.md]``. ``--trust-floor`` and ``--lever-arm`` are experiments, not env settings
(``scripts/estimator_knobs.py``, as in ``scripts/time_split.py``): they loosen the estimator's trust gate for this
run, to see whether the error target still holds under it.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import minik_env  # noqa: E402
from controllers import make_controller  # noqa: E402
from evaluation.cli import split_specs  # noqa: E402
from evaluation.episode import start_episode, step_episode  # noqa: E402
from evaluation.metrics import write_lines  # noqa: E402
from evaluation.suite import load_suite  # noqa: E402
from scripts import estimator_knobs  # noqa: E402

WRONG = 0.3  # m: an estimate this far off is wrong
TARGET = 0.1  # m: the median error while connected by sight


def connected(adjacency: np.ndarray) -> bool:
    """Whether the undirected graph ``(N, N)`` bool connects every node."""
    reached, frontier = np.zeros(len(adjacency), dtype=bool), [0]
    reached[0] = True
    while frontier:
        new = adjacency[frontier].any(axis=0) & ~reached
        reached |= new
        frontier = np.flatnonzero(new).tolist()
    return bool(reached.all())


def episode(n: int, spec: str, goal: int, steps: int, seed: int = 0) -> dict:
    task = load_suite(f"random-{n}").tasks[goal].task
    env = minik_env.parallel_env(task.A, task.rho, task.collision_distance, max_steps=steps, noise_level=0.05)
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
    return {"n": n, "controller": spec, "steps": env.step_count, "realized": bool(env.hold >= env.config.hold_steps),
            "connected_steps": len(medians), "max_median": float(medians.max()) if medians.size else None,
            "share_over": float((medians > TARGET).mean()) if medians.size else None,
            "wrong": int(ages.size), "wrong_fresh": int((ages <= window).sum()),
            "wrong_median_age": float(np.median(ages)) if ages.size else None,
            "last_fresh_wrong": max(fresh_wrong_times) if fresh_wrong_times else None}


def fmt(value, pattern: str) -> str:
    return "-" if value is None else format(value, pattern)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sizes", default="3,5,7,10")
    parser.add_argument("--controllers", default="discovery+law,discovery+planner,discovery+random:seed=0")
    parser.add_argument("--goal", type=int, default=0, help="index of the random-N goal (0..4)")
    parser.add_argument("--seed", type=int, default=0, help="reset seed: the starts and the sensor noise")
    parser.add_argument("--steps", type=int, default=1500, help="episode limit (steps of 0.1 s)")
    estimator_knobs.add_arguments(parser)
    parser.add_argument("--out", type=Path, default=Path("out/estimate_health.md"))
    args = parser.parse_args()
    try:
        sizes = [int(x) for x in args.sizes.split(",")]
    except ValueError:
        parser.error(f"--sizes must be comma-separated integers, got {args.sizes!r}")
    specs = split_specs(args.controllers)
    for spec in specs:
        make_controller(spec)  # a bad spec fails before any episode runs
    if not 0 <= args.goal <= 4 or args.steps < 1 or args.seed < 0 or not all(3 <= n <= 10 for n in sizes):
        parser.error("--goal in 0..4, --seed >= 0, --steps >= 1, --sizes in 3..10")
    estimator_knobs.apply(parser, args)
    lines = [f"| N | controller | steps | realized | steps connected by sight | largest median error then [m] | "
             f"share of them over {TARGET} m | estimates off by > {WRONG} m (robot-pair-steps) | of them fresh "
             f"(age <= window_s) | their median age [s] | last step with a fresh wrong one [s] |", "|---" * 11 + "|"]
    for n in sizes:
        for spec in specs:
            r = episode(n, spec, args.goal, args.steps, args.seed)
            lines.append(f"| {n} | `{spec}` | {r['steps']} | {'yes' if r['realized'] else 'no'} | "
                         f"{r['connected_steps']} | {fmt(r['max_median'], '.3f')} | {fmt(r['share_over'], '.2f')} | "
                         f"{r['wrong']} | {r['wrong_fresh']} | {fmt(r['wrong_median_age'], '.1f')} | "
                         f"{fmt(r['last_fresh_wrong'], '.1f')} |")
            print(lines[-1], flush=True)
    write_lines(lines, args.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
