"""Where the time to realize goes: discovery, travel and the hold, per controller, on the reference suite.

Every episode of the ``reference`` suite (4 goals x 10 layouts, seed 0, on-board sensing at noise 0.05 of
``gaussian_relative`` unless ``--noise`` says otherwise, behind the discovery motion), run step by step as the
benchmark runs it, records:

- *first known*: the first time some robot knows some other (``env.known_matrix()``): before it, no observation
  places any other robot (unknown slots hold zeros), so no controller can move towards anyone;
- *known*: the first time every robot knows every other;
- *discovery*: the first time every robot has left the discovery motion (its ``Discovery.phases`` entry is
  ``"task"``): for the law at least one full turn (12 s), for the planner as soon as it places every other robot
  (knows it, or places it provisionally: ``RelabelPlanner.discovery_min_time``, ``reads_provisional``), longer where
  the team must explore;
- *travel*: from there to the first time the true positions realize the goal;
- *hold*: from there to success (the goal held for ``hold_steps``, 10 s, unless it breaks and is realized again);
- with the env's ``provisional_lever`` (the default, 2 m; ``--env provisional_lever=null`` turns it off): *placed*,
  the first time every robot places every other (known, or provisionally), and the largest error of a provisional
  placement then and in the whole episode (``env.estimate_errors(provisional=True)``), in the episode rows and in a
  note under the table;
- for the planner, the *travel lower bound*: the largest displacement of the first plan (the leader's view at
  planning time) divided by v_max: the time its farthest robot needs to reach its target. The goal can be realized
  before the targets are reached (they clear every threshold by the plan's margin), so travel may be shorter.

Usage: ``python scripts/time_split.py [--controllers discovery+law,discovery+planner] [--limit K] [--noise S]
[--env KEY=VALUE ...] [--trust-floor M] [--lever-arm M] [--out out/time_split.md] [--episodes PATH]``. ``--env``
sets an EnvConfig field for every episode, as ``minik bench --env`` does (``--env trust_range_factor=1``; the noise
level is ``--noise``). Medians are over the realized
episodes; ``--episodes`` also writes every episode's row (controller, goal, layout and the times above, None where
an event did not happen) as one JSON line each, to see which episodes set the median. ``--trust-floor`` and
``--lever-arm`` are experiments, not env settings (``scripts/estimator_knobs.py``): they loosen the estimator's trust
gate for this run, to measure what it would give.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from controllers import make_controller  # noqa: E402
from controllers.discovery import Discovery  # noqa: E402
from evaluation.cli import env_setting, settings_note, split_specs  # noqa: E402
from evaluation.episode import start_episode, step_episode  # noqa: E402
from evaluation.metrics import write_lines  # noqa: E402
from evaluation.runner import make_job  # noqa: E402
from evaluation.suite import load_suite  # noqa: E402
from minik_env import parallel_env  # noqa: E402
from scripts import estimator_knobs  # noqa: E402


def split(job, spec: str) -> dict:
    env = parallel_env(np.array(job.A), job.rho, job.collision_distance, **job.env)
    team = make_controller(spec)
    obs = start_episode(env, team, seed=job.episode_seed, initial_poses=np.array(job.initial_poses))
    first_known = known = discovery = first_plan = placed = None
    provisional_error = None  # m, the largest error of a provisional placement (the env's provisional_lever)
    placed_error = None  # m, the same at the first step every robot placed every other
    planners = [getattr(m, "controller", m) for m in team.members.values()]
    terms: dict = {}
    for terms, _, _ in step_episode(env, team, obs):  # noqa: B007 (terms: read after the loop)
        known_now = env.known_matrix()  # (N, N), the diagonal True
        if first_known is None and known_now.sum() > len(known_now):
            first_known = env.time
        if known is None and known_now.all():
            known = env.time
        errors = env.estimate_errors(provisional=True)  # (N, N), NaN but where j is placed provisionally
        if placed is None and (known_now | ~np.isnan(errors)).all():
            placed = env.time
            placed_error = float(np.nanmax(errors)) if not np.isnan(errors).all() else None
        if not np.isnan(errors).all():
            provisional_error = max(provisional_error or 0.0, float(np.nanmax(errors)))
        if first_plan is None:
            first_plan = next((c.plan for c in planners if getattr(c, "plan", None) is not None), None)
        if discovery is None and all(isinstance(m, Discovery) and m.phases.get(a) == "task"
                                     for a, m in team.members.items()):
            discovery = env.time
    row = {"realized": any(terms.values()), "first known": first_known, "known": known, "placed": placed,
           "placed error": placed_error, "provisional error": provisional_error, "discovery": discovery,
           "first": env.time_first_realized, "done": env.time if any(terms.values()) else None, "bound": None}
    if first_plan is not None:  # the first plan: the largest displacement of the travel, at full speed
        row["bound"] = float(np.max(np.linalg.norm(first_plan.targets - first_plan.start, axis=1)) / env.config.v_max)
    return row


def median(rows: list[dict], key) -> float | None:
    values = [key(r) for r in rows]
    values = [v for v in values if v is not None]
    return float(np.median(values)) if values else None


def fmt(value) -> str:
    return "-" if value is None else f"{value:.1f}"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--controllers", default="discovery+law,discovery+planner")
    parser.add_argument("--limit", type=int, help="first K layouts of every goal only")
    parser.add_argument("--noise", type=float, default=0.05,
                        help="the on-board sensor's gaussian_relative level s (0.05, the suite's hardest)")
    parser.add_argument("--env", type=env_setting, action="append", metavar="KEY=VALUE", default=[],
                        help="set an EnvConfig field for every episode (repeatable): --env still_window_s=60")
    estimator_knobs.add_arguments(parser)
    parser.add_argument("--out", type=Path, default=Path("out/time_split.md"))
    parser.add_argument("--episodes", type=Path, help="also write every episode's row here (JSON lines)")
    args = parser.parse_args()
    if not (np.isfinite(args.noise) and args.noise >= 0):
        parser.error(f"--noise must be a finite level >= 0, got {args.noise}")
    specs = split_specs(args.controllers)
    for spec in specs:
        make_controller(spec)  # a bad spec fails before any episode runs
    if args.limit is not None and args.limit < 1:
        parser.error("--limit must be >= 1")
    try:
        suite = load_suite("reference").with_env(dict(args.env))  # a bad setting fails before any episode runs
    except ValueError as error:
        parser.error(f"--env: {error}")
    estimator_knobs.apply(parser, args)
    episodes: list[str] = []
    notes: list[str] = []
    lines = ["| controller | realized | first known [s] | all known [s] | discovery [s] | travel [s] | hold [s] | "
             "time to realize [s] | travel lower bound [s] |", "|---" * 9 + "|"]
    for spec in specs:
        rows = []
        for task in suite.tasks:
            for layout in range(1, len(task.layouts) + 1)[: args.limit]:
                job = make_job(suite, task, spec, layout=layout, seed=0, sensor="onboard", noise=args.noise)
                rows.append(split(job, spec))
                episodes.append(json.dumps({"controller": spec, "task": task.name, "layout": layout, **rows[-1]}))
        done = [r for r in rows if r["realized"]]
        lines.append(f"| `{spec}` | {len(done)}/{len(rows)} | {fmt(median(done, lambda r: r['first known']))} | "
                     f"{fmt(median(done, lambda r: r['known']))} | "
                     f"{fmt(median(done, lambda r: r['discovery']))} | "
                     f"{fmt(median(done, lambda r: r['first'] - r['discovery'] if r['discovery'] else None))} | "
                     f"{fmt(median(done, lambda r: r['done'] - r['first']))} | "
                     f"{fmt(median(done, lambda r: r['done']))} | {fmt(median(done, lambda r: r['bound']))} |")
        print(lines[-1], flush=True)
        guesses = [r["provisional error"] for r in rows if r["provisional error"] is not None]
        if guesses:  # the env's provisional_lever: when everyone was placed, how far off the first guesses were
            placed = fmt(median(done, lambda r: r["placed"]))
            at_placed = [r["placed error"] for r in rows if r["placed error"] is not None]
            notes.append(f"`{spec}`: every robot placed (known or provisional) after {placed} s (median of the "
                         f"realized), the largest error of a provisional placement then: median "
                         f"{np.median(at_placed):.2f} m, largest {max(at_placed):.2f} m; the largest error of one "
                         f"in an episode: median {np.median(guesses):.2f} m, 90th percentile "
                         f"{np.percentile(guesses, 90):.2f} m, largest {max(guesses):.2f} m ({len(guesses)} episodes)")
    if notes:
        lines += ["", *notes]
    if args.env:
        lines += ["", *settings_note(args.env)]
    write_lines(lines, args.out)
    if args.episodes is not None:
        write_lines(episodes, args.episodes)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
