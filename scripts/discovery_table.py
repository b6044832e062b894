"""How long the discovery motion takes to connect a team, by N and by the spread of the starts, against its bound.

For each N and seed s: the goal ``random_feasible(N, 3.0, s)``, the env's random starts from ``reset(seed=s)``
(on-board, calibrated noise; ``--start-extent`` widens the square of starts; ``--corners``: the anchor at the
arena's centre and the other robots in its corners, :func:`corner_starts`, where every spiral meets the walls),
and ``discovery:omega=OMEGA+stop`` (the bare discovery motion: turn, then the anchored spiral search; ``--omega``:
pi/6 rad/s, the law's and the policies' turn, by default; 1.0471975511965976 is the planner's, pi/3) until every
robot knows every other (``env.known_matrix()`` all True) or the team's time runs out: by default LIMIT_FACTOR
times its bound, ``controllers.discovery.connect_time_bound(sqrt(2) * spread, ...)`` for the spread of its starts;
with ``--limit-s``, that many seconds for every team (success never ends these episodes: ``hold_steps`` is set
beyond the limit).

Columns: teams connected; of them, those connected within their bound; the median and the slowest time to connect
(with the spread of its starts, the larger side of their bounding box); the largest ratio of a team's time to its
bound (at most 1: every team within its bound); the teams not connected, with the share of known robot pairs when
their time ran out.

Usage: ``python scripts/discovery_table.py [--sizes 3,5,7,10,15,20] [--seeds 25] [--limit-s S]
[--start-extent M | --corners] [--omega W] [--seen-turns T] [--env KEY=VALUE ...] [--out out/discovery_table.md]``.
``--seen-turns`` is the discovery's ``seen_turns`` (``discovery:seen_turns=T``; its default, 6; 2 is the least); each
team's bound then counts one stop of that many turns. ``--env`` sets
an EnvConfig field for every team, as ``minik bench --env`` does (``--env trust_range_factor=1.25``; not the fields
the script sets itself: ``max_steps``, ``hold_steps``, ``start_extent``).
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import minik_env  # noqa: E402
from controllers import make_controller  # noqa: E402
from controllers.discovery import DEFAULT_OMEGA, SEEN_TURNS, connect_time_bound  # noqa: E402
from evaluation.cli import env_setting_for, settings_note  # noqa: E402
from evaluation.episode import start_episode, step_episode  # noqa: E402
from evaluation.metrics import write_lines  # noqa: E402
from minik_env import tasks  # noqa: E402

CORNER_M = 3.0  # m, side of the squares in the arena's corners that --corners starts robots in
LIMIT_FACTOR = 2.0  # a team is given this many times its bound, so that the table shows by how much one exceeds it
CLOCK_S = 6100.0  # s, the env's clock then (the bound of starts across the 20 m arena: 3,025 s)
FIXED = {"max_steps": "set by --limit-s", "hold_steps": "set by --limit-s",
         "start_extent": "set by --start-extent"}  # EnvConfig fields the script sets: not --env settings


def corner_starts(n: int, seed: int, config: minik_env.EnvConfig) -> np.ndarray:
    """``(n, 3)`` starts that put the search against the walls: robot 0 (the anchor) at the arena's centre, heading
    0, the others in the arena's corners in turn, each at random in the square of side CORNER_M in its corner (no
    closer than 0.3 m to the walls or 0.6 m to each other), at random headings (generator ``seed``)."""
    rng = np.random.default_rng(seed)
    xmin, xmax, ymin, ymax = config.arena
    poses = [np.array([(xmin + xmax) / 2, (ymin + ymax) / 2, 0.0])]
    for k in range(n - 1):
        corner_x, corner_y = (xmin, xmax)[k % 2], (ymin, ymax)[(k // 2) % 2]
        while True:
            offset = rng.uniform(0.3, CORNER_M, size=2)
            xy = np.array([corner_x + offset[0] if corner_x == xmin else corner_x - offset[0],
                           corner_y + offset[1] if corner_y == ymin else corner_y - offset[1]])
            if all(np.hypot(*(xy - pose[:2])) >= 0.6 for pose in poses):
                break
        poses.append(np.array([*xy, rng.uniform(-math.pi, math.pi)]))
    return np.array(poses)


def connect(n: int, seed: int, limit_s: float | None = None, start_extent: float | None = None,
            omega: float = DEFAULT_OMEGA, corners: bool = False, settings: tuple = (),
            seen_turns: float = SEEN_TURNS) -> dict:
    """One team: spread of the starts [m], time to connect [s] (None: not within ``limit_s``, or LIMIT_FACTOR times
    its bound where ``limit_s`` is None), its bound [s], and the share of known pairs at the end. ``corners``: the
    starts of :func:`corner_starts` instead of the env's random ones; ``settings``: the ``--env`` fields and values;
    ``seen_turns``: the discovery's (its bound counts a stop of that many turns)."""
    A, _ = tasks.random_feasible(n, 3.0, seed)
    steps = max(1, round((CLOCK_S if limit_s is None else limit_s) / minik_env.EnvConfig.dt)) + 1
    env = minik_env.parallel_env(A, 3.0, max_steps=steps, hold_steps=steps + 1, start_extent=start_extent,
                                 **dict(settings))
    controller = make_controller(f"discovery:omega={omega!r},seen_turns={seen_turns!r}+stop")
    starts = corner_starts(n, seed, env.config) if corners else None
    obs = start_episode(env, controller, seed=seed, initial_poses=starts)
    spread = float(np.ptp(env.world.poses[:, :2], axis=0).max())
    search = next(iter(controller.members.values()))  # one robot's Discovery (the team runs one per robot)
    bound = connect_time_bound(math.sqrt(2) * spread, search.spacing, env.config.v_max, search.full_turn,
                               search.seen_turns)
    limit = LIMIT_FACTOR * bound if limit_s is None else limit_s
    if limit > steps * env.config.dt:
        raise ValueError(f"team of {n}, seed {seed}: its time, {limit:.0f} s, exceeds the {CLOCK_S:.0f} s clock")
    stepping = step_episode(env, controller, obs)
    while not env.known_matrix().all() and env.time < limit - 1e-9 and next(stepping, None) is not None:
        pass  # one step per test, until every robot knows every other, the time runs out or the episode ends
    time = env.time if env.known_matrix().all() else None
    return {"spread": spread, "time": time, "bound": bound, "known": float(env.known_matrix().mean())}


def row(n: int, runs: list[dict]) -> str:
    done = [r for r in runs if r["time"] is not None]
    missed = ", ".join(f"{r['known']:.2f} ({r['spread']:.1f} m)" for r in runs if r["time"] is None) or "-"
    if not done:
        return f"| {n} | 0/{len(runs)} | 0 | - | - | - | {missed} |"
    within = sum(r["time"] <= r["bound"] for r in done)
    slowest = max(done, key=lambda r: r["time"])
    ratio = max(r["time"] / r["bound"] for r in done)
    median = float(np.median([r["time"] for r in done]))
    return (f"| {n} | {len(done)}/{len(runs)} | {within} | {median:.1f} | {slowest['time']:.1f} "
            f"({slowest['spread']:.1f} m) | {ratio:.2f} | {missed} |")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sizes", default="3,5,7,10,15,20")
    parser.add_argument("--seeds", type=int, default=25)
    parser.add_argument("--limit-s", type=float, default=None,
                        help="seconds every team is given (default: LIMIT_FACTOR times its own bound)")
    parser.add_argument("--start-extent", type=float, default=None, help="side of the square of starts [m]")
    parser.add_argument("--omega", type=float, default=DEFAULT_OMEGA, help="turning rate [rad/s], not 0")
    parser.add_argument("--corners", action="store_true",
                        help="the anchor at the arena's centre, the others in its corners (corner_starts)")
    parser.add_argument("--seen-turns", type=float, default=float(SEEN_TURNS),
                        help="the discovery's seen_turns (>= 2): the most turns a searcher stops while seen")
    parser.add_argument("--env", type=env_setting_for(FIXED), action="append", metavar="KEY=VALUE", default=[],
                        help="set an EnvConfig field for every team (repeatable): --env still_window_s=60")
    parser.add_argument("--out", type=Path, default=Path("out/discovery_table.md"))
    args = parser.parse_args()
    try:
        sizes = [int(x) for x in args.sizes.split(",")]
    except ValueError:
        parser.error(f"--sizes must be comma-separated integers, got {args.sizes!r}")
    if args.seeds < 1 or (args.limit_s is not None and not args.limit_s > 0) or min(sizes) < 2:
        parser.error("--seeds >= 1, --limit-s > 0, --sizes >= 2")
    if not (math.isfinite(args.omega) and args.omega != 0):
        parser.error(f"--omega must be a finite non-zero turning rate, got {args.omega}")
    if args.start_extent is not None and not args.start_extent > 0:
        parser.error(f"--start-extent must be > 0 m, got {args.start_extent}")
    try:
        make_controller(f"discovery:seen_turns={args.seen_turns!r}+stop")  # a bad value fails before any team runs
    except ValueError as error:
        parser.error(f"--seen-turns: {error}")
    settings = tuple(args.env)
    try:
        minik_env.EnvConfig.from_kwargs(**dict(settings))  # a bad setting fails before any team runs
    except (TypeError, ValueError) as error:
        parser.error(f"--env: {error}")
    lines = ["| N | connected | within its bound | median time to connect [s] | slowest [s] (spread of its starts) | "
             "largest time / bound | not connected: share of known pairs when its time ran out (spread) |",
             "|---|---|---|---|---|---|---|"]
    for n in sizes:
        runs = [connect(n, seed, args.limit_s, args.start_extent, args.omega, args.corners, settings,
                        args.seen_turns)
                for seed in range(args.seeds)]
        lines.append(row(n, runs))
        print(lines[-1], flush=True)
    if settings:
        lines += ["", *settings_note(settings, per="team")]
    write_lines(lines, args.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
