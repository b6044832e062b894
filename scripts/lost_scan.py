"""Which planner episodes have a robot that becomes lost (``RelabelPlanner.lost``), suite by suite.

The planner's lost rule (a holding robot that has looked for two full turns and seen nobody searches again) changes
an episode only from the step at which some robot becomes lost: where none does, the episode is the same, action
for action, as without the rule, so every table made before it stands. This script runs every episode of the given
suites with ``discovery+planner`` (on board, noise 0.05 of the default model, as ``minik bench --sensor onboard
--noise 0.05`` does), polls each robot's planner after every step, and prints the episodes in which one became lost
(task, start, when, realized or not) and a count per suite.

Suites: shipped names (``reference``, ``holdout2``, ``random-7``, ...) or suite JSON files (``scripts/comm_table.py``
writes its two to ``OUT/suites/``), each optionally ``:K`` to keep the first K starts of every task, as ``--limit``.

Usage: ``python scripts/lost_scan.py SUITE[:K] [SUITE[:K] ...] [--jobs 2] [--out out/lost_scan.jsonl]``.
"""

from __future__ import annotations

import argparse
import json
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import minik_env  # noqa: E402
from controllers import make_controller  # noqa: E402
from evaluation.episode import run_episode  # noqa: E402
from evaluation.runner import Job, plan  # noqa: E402
from evaluation.suite import load_suite  # noqa: E402

CONTROLLER = "discovery+planner"


def lost_in(job: Job) -> dict:
    """One episode: whether it was realized, and when (s) a robot first became lost (None: never); its robot-robot
    contact begins."""
    env = minik_env.parallel_env(job.A, job.rho, job.collision_distance, **job.env)
    team = make_controller(job.controller)
    first: list[float] = []

    def poll(step: int, _max_steps: int, _realized: bool) -> None:
        # each robot's Discovery wraps its own planner (controllers.discovery); a planner is lost from a step on
        if not first and any(member.controller.lost for member in team.members.values()):
            first.append(round(step * env.config.dt, 1))

    record, _ = run_episode(env, team, seed=job.episode_seed, initial_poses=job.initial_poses, progress=poll)
    env.close()
    return {"task": job.task, "layout": job.layout, "seed": job.seed, "realized": record.realized,
            "time_to_realize": record.time_to_realize, "lost_at": first[0] if first else None,
            "collisions": record.collisions}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("suites", nargs="+", help="suite names or JSON files, each optionally :K (starts per task)")
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--out", type=Path, default=Path("out/lost_scan.jsonl"))
    args = parser.parse_args()
    if args.jobs < 1:
        parser.error(f"--jobs must be >= 1, got {args.jobs}")
    planned = []
    for arg in args.suites:  # every suite is read (and checked) before any episode runs
        head, _, tail = arg.rpartition(":")
        name, limit = (head, tail) if tail.isdigit() else (arg, "")
        try:
            suite = load_suite(name)
        except (OSError, ValueError) as exc:
            parser.error(f"suite {name!r}: {exc}")
        planned.append((name, plan(suite, [CONTROLLER], sensor="onboard", noise_levels=[0.05],
                                   limit=int(limit) if limit else None)))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    with args.out.open("a") as out, ProcessPoolExecutor(args.jobs) as pool:
        for name, jobs in planned:
            lost = 0
            for result in pool.map(lost_in, jobs):
                result["suite"] = name
                out.write(json.dumps(result) + "\n")
                out.flush()
                if result["lost_at"] is not None:
                    lost += 1
                    print(f"  lost: {name} {result['task']} layout {result['layout']} seed {result['seed']} at "
                          f"{result['lost_at']} s, realized {result['realized']} ({result['time_to_realize']})",
                          flush=True)
            print(f"{name}: {len(jobs)} episodes, {lost} with a robot lost", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
