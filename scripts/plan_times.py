"""Wall-clock seconds per plan of the planner inside on-board episodes: every plan a leader makes (the first one
after the discovery turn and every replan), not only plans from the env's starts (``benchmarks/speed.py``).

Runs the episodes of a suite one after another in this process (``discovery+planner``, on-board sensing at noise
0.05 of ``gaussian_relative``, the suite's seeds; ``--limit K``: the first K starts of every goal), reads each
robot's ``RelabelPlanner.plan_seconds`` at the end, and prints per episode and over all: plans, median, largest.
The times are wall-clock: run it with nothing else on the machine.

Usage: ``python scripts/plan_times.py [--suite random-20] [--limit K] [--out out/plan_times.json]``
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from controllers import make_controller  # noqa: E402
from evaluation.episode import run_episode  # noqa: E402
from evaluation.runner import plan  # noqa: E402
from evaluation.suite import load_suite  # noqa: E402
from minik_env import parallel_env  # noqa: E402

SPEC = "discovery+planner"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--suite", default="random-20")
    parser.add_argument("--limit", type=int, help="the first K starts of every goal only")
    parser.add_argument("--out", type=Path, default=Path("out/plan_times.json"))
    args = parser.parse_args()
    if args.limit is not None and args.limit < 1:
        parser.error("--limit must be >= 1")
    jobs = plan(load_suite(args.suite), [SPEC], sensor="onboard", noise_levels=[0.05], limit=args.limit)
    episodes = []
    for job in jobs:
        env = parallel_env(job.A, job.rho, job.collision_distance, **job.env)
        team = make_controller(SPEC)
        record, _ = run_episode(env, team, seed=job.episode_seed, initial_poses=job.initial_poses)
        seconds = [s for member in team.members.values() for s in member.controller.plan_seconds]
        episodes.append({"task": job.task, "layout": job.layout, "seed": job.seed, "realized": record.realized,
                         "plan_seconds": seconds})
        print(f"{job.describe()}: {len(seconds)} plans, largest {max(seconds, default=0.0):.2f} s", flush=True)
    every = [s for e in episodes for s in e["plan_seconds"]]
    summary = {"suite": args.suite, "episodes": len(episodes), "plans": len(every),
               "median_s": statistics.median(every) if every else None, "max_s": max(every, default=None)}
    print(json.dumps(summary))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({**summary, "episodes": episodes}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
