"""Trace one benchmark episode: every few seconds, how well the robots place each other and how close they come.

Runs one episode of a suite task, as ``minik bench`` would (the task's env, on-board sensing by the given sensor, the
fast marker model at the given noise, the suite's episode seed), and prints at every ``--every`` seconds of simulated
time: the median and largest placement error over the known pairs (``env.estimate_errors()``: where robot i places
robot j relative to itself, against the truth; NaN before anyone is known), the smallest centre distance of two
robots, the robot and wall contact begins so far, the largest odometry error with its robot
(``env.odometry_errors()``: how far a robot's odometry has left its true position, which a push or a slide along a
wall that the encoders did not count does), and the fraction of ordered robot pairs (i, j) in which i knows j
(``env.known_matrix()``: 1 once the team is connected). The last line gives the outcome: the time to realize, or that
the episode ended unrealized.

With the env's ``provisional_lever`` (the default, 2 m; ``--env provisional_lever=null`` turns it off) a last
column gives the fraction of ordered pairs that i places (knows, or places provisionally) and the largest error of a
provisional placement (``env.estimate_errors(provisional=True)``).

Usage: ``python scripts/trace_episode.py SUITE TASK [--layout K] [--seed S] [--controller SPEC] [--noise X]
[--sensor onboard|matched|aruco_image] [--env KEY=VALUE ...] [--every 5] [--until T]``;
SUITE is a shipped suite name or a suite file (e.g.
the communication table's ``OUT/suites/comm-reference.json``). The figures of docs/benchmark.md's communication
section (path5 layout 5 at 5 s of delay):
``python scripts/trace_episode.py out/comm/suites/comm-reference.json path5-delay-50 --layout 5``.
"""

from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import minik_env  # noqa: E402
from controllers import make_controller  # noqa: E402
from evaluation.cli import env_setting  # noqa: E402
from evaluation.episode import start_episode, step_episode  # noqa: E402
from evaluation.runner import SENSOR_SETTINGS, make_job  # noqa: E402
from evaluation.suite import load_suite  # noqa: E402
from minik_env.geometry import pairwise_distances  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("suite")
    parser.add_argument("task")
    parser.add_argument("--layout", type=int, default=None, help="start layout (tasks with layouts), 1-based")
    parser.add_argument("--seed", type=int, default=0, help="the suite seed (default 0)")
    parser.add_argument("--controller", default="discovery+planner")
    parser.add_argument("--sensor", choices=[s for s in SENSOR_SETTINGS if s != "oracle"], default="onboard",
                        help="on-board sensing: the fast marker model (default), the image-matched model or the images")
    parser.add_argument("--noise", type=float, default=0.05,
                        help="the fast marker model's noise level (default 0.05; the other sensors have their own)")
    parser.add_argument("--env", type=env_setting, action="append", metavar="KEY=VALUE", default=[],
                        help="set an EnvConfig field, as minik bench --env does (repeatable)")
    parser.add_argument("--every", type=float, default=5.0, help="seconds of simulated time between lines")
    parser.add_argument("--until", type=float, default=None, help="stop after this many simulated seconds")
    args = parser.parse_args(argv)
    if not args.every > 0:
        parser.error(f"--every must be > 0, got {args.every}")
    try:
        suite = load_suite(args.suite).with_env(dict(args.env))  # a bad setting fails before the episode runs
    except ValueError as error:
        parser.error(f"--env: {error}")
    job = make_job(suite, suite.task(args.task), args.controller, layout=args.layout, seed=args.seed,
                   sensor=args.sensor, noise=args.noise if args.sensor == "onboard" else None)
    controller = make_controller(job.controller)  # a bad spec fails here, before the env is built
    env = minik_env.parallel_env(job.A, job.rho, job.collision_distance, **job.env)
    observations = start_episode(env, controller, seed=job.episode_seed, initial_poses=job.initial_poses)
    print(f"# {job.describe()}")
    print("# time [s] | median / largest placement error [m] | smallest separation [m] | robot / wall contacts | "
          "largest odometry error [m] (robot) | known" + (" | placed, largest provisional error [m]"
                                                          if env.config.provisional_lever is not None else ""))
    due, terminated, stopped = args.every, False, False
    for terminations, _, _ in step_episode(env, controller, observations):
        terminated = any(terminations.values())  # terminated by success: the goal held for the hold time
        if env.time + 1e-9 < due:
            continue
        due += args.every
        errors = env.estimate_errors()
        with warnings.catch_warnings():  # nobody known yet: NaN, as printed
            warnings.simplefilter("ignore", RuntimeWarning)
            median, largest = np.nanmedian(errors), np.nanmax(errors)
        distance = pairwise_distances(env.world.poses[:, :2])  # (N, N)
        np.fill_diagonal(distance, np.inf)
        drift = env.odometry_errors()  # (N,)
        known = env.known_matrix()  # (N, N), the diagonal True
        n = len(known)
        line = (f"{env.time:7.1f} | {median:6.3f} / {largest:5.2f} | {distance.min():5.2f} | "
                f"{int(env.world.total_contacts.sum() // 2)} / {int(env.world.wall_contacts.sum())} | "
                f"{drift.max():5.2f} ({int(drift.argmax())}) | {(known.sum() - n) / (n * (n - 1)):.2f}")
        if env.config.provisional_lever is not None:
            provisional = env.estimate_errors(provisional=True)  # (N, N), NaN but where placed provisionally
            placed = known | ~np.isnan(provisional)
            guess = np.nanmax(provisional) if not np.isnan(provisional).all() else np.nan
            line += f" | {(placed.sum() - n) / (n * (n - 1)):.2f}, {guess:5.2f}"
        print(line)
        if args.until is not None and env.time >= args.until:
            stopped = True
            break
    outcome = "stopped (--until)" if stopped else "realized" if terminated else "not realized"
    print(f"# end at {env.time:.1f} s: {outcome}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
