"""The relabelling planner on the 40 reference combinations (4 goals x pos1..pos10), next to the law.

Every episode: ``minik_env.parallel_env(A, 3.0, observation=..., max_steps=6000)`` (600 s), seed 0, the reference
layout as the start, ``evaluation.episode.run_episode``. Sensing settings (``--settings``, comma-separated):
``oracle``; ``oracle-0.05`` (gaussian noise of 0.05 m on every position, the reference's complete mode with
noise); ``onboard`` (default noise: gaussian_relative at the calibrated level); ``onboard-0.05`` (gaussian_relative,
sigma = 0.05 x distance). On-board episodes run ``discovery+SPEC``.

Per setting and controller the table gives successes per goal (failed layouts listed below it), the median time to
realize (s, the env's success time: it includes the 10 s hold) and to first realize, the median path length per
robot (m), the collisions (contact begins with robots / walls, all episodes), the smallest centre distance of any pair
in any episode (m; bodies touch at 0.42 m), and the controller's cost per call for all five robots together (µs,
median over all calls of all episodes; the planning calls are reported separately: median and largest, ms).

Usage: ``python scripts/planner_table.py [--jobs 2] [--settings oracle,oracle-0.05,onboard,onboard-0.05]
[--controllers planner,law] [--json out/planner_table.json]``
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import minik_env  # noqa: E402
from controllers import make_controller  # noqa: E402
from evaluation.cli import split_specs  # noqa: E402
from evaluation.episode import run_episode  # noqa: E402
from minik_env import tasks  # noqa: E402

SETTINGS = {"oracle": {"observation": "oracle"}, "oracle-0.05": {"observation": "oracle", "oracle_noise": 0.05},
            "onboard": {"observation": "onboard"},
            "onboard-0.05": {"observation": "onboard", "noise_model": "gaussian_relative", "noise_level": 0.05}}


class Timed:
    """A controller proxy that times every call (wall clock, µs)."""

    def __init__(self, controller) -> None:
        self.controller, self.calls = controller, []

    def reset(self, spec) -> None:
        self.controller.reset(spec)

    def __call__(self, observations):
        start = time.perf_counter()
        actions = self.controller(observations)
        self.calls.append((time.perf_counter() - start) * 1e6)
        return actions

    # The planner's robots agree on a leader and its plan through these: a proxy without them leaves every robot
    # alone, waiting out the leader's silence and planning for itself.
    def outbox(self) -> dict:
        return self.controller.outbox()

    def inbox(self, messages: dict) -> None:
        self.controller.inbox(messages)


def episode(job: tuple[str, str, str, int]) -> dict:
    setting, spec, goal, layout = job
    config = SETTINGS[setting]
    full_spec = spec if config["observation"] == "oracle" or spec.startswith("discovery") else f"discovery+{spec}"
    env = minik_env.parallel_env(tasks.reference_goal(goal), 3.0, max_steps=6000, **config)
    controller = Timed(make_controller(full_spec))
    record, _ = run_episode(env, controller, seed=0, initial_poses=tasks.reference_layout(layout))
    members = [getattr(m, "controller", m) for m in controller.controller.members.values()]  # under discovery+
    plans = sum(getattr(m, "plans", 0) for m in members)  # every leader's (one leader unless one fell silent)
    calls = np.array(controller.calls)
    heavy = np.argsort(calls)[len(calls) - plans:] if plans else np.array([], dtype=int)  # the planning calls
    return {"setting": setting, "controller": spec, "goal": goal, "layout": layout, "realized": record.realized,
            "time_to_realize": record.time_to_realize, "time_to_first_realize": record.time_to_first_realize,
            "path_length": float(np.mean(record.path_length)), "collisions": record.collisions,
            "wall_contacts": record.wall_contacts, "min_separation": record.min_separation, "plans": plans,
            "call_us": np.delete(calls, heavy).tolist(), "plan_ms": (calls[heavy] / 1e3).tolist()}


def median(values: list) -> str:
    values = [v for v in values if v is not None]
    return f"{np.median(values):.1f}" if values else "-"


def table(episodes: list[dict]) -> str:
    head = ("| setting | controller | " + " | ".join(tasks.REFERENCE_GOALS) + " | total | median time to realize (s) "
            "| median first realized (s) | median path / robot (m) | collisions (robots / walls) "
            "| min separation (m) | µs / call | planning call (ms) |")
    lines = [head, "|---|---|" + "---|" * (len(tasks.REFERENCE_GOALS) + 8)]
    failures = []
    for setting in dict.fromkeys(e["setting"] for e in episodes):
        for spec in dict.fromkeys(e["controller"] for e in episodes):
            runs = [e for e in episodes if e["setting"] == setting and e["controller"] == spec]
            if not runs:
                continue
            cells = []
            for goal in tasks.REFERENCE_GOALS:
                mine = [e for e in runs if e["goal"] == goal]
                won = sum(e["realized"] for e in mine)
                cells.append(f"{won}/{len(mine)}")
                failed = [e["layout"] for e in mine if not e["realized"]]
                if failed:
                    failures.append(f"- {setting}, {spec}: {goal} pos{{{','.join(map(str, failed))}}}")
            won = [e for e in runs if e["realized"]]
            calls = np.concatenate([e["call_us"] for e in runs])
            plan_ms = np.concatenate([e["plan_ms"] for e in runs]) if any(e["plan_ms"] for e in runs) else None
            planning = f"{np.median(plan_ms):.0f} (max {plan_ms.max():.0f})" if plan_ms is not None else "-"
            lines.append(f"| {setting} | {spec} | " + " | ".join(cells)
                         + f" | **{len(won)}/{len(runs)}** | {median([e['time_to_realize'] for e in won])} "
                         f"| {median([e['time_to_first_realize'] for e in won])} "
                         f"| {median([e['path_length'] for e in won])} | {sum(e['collisions'] for e in runs)} / "
                         f"{sum(e['wall_contacts'] for e in runs)} | {min(e['min_separation'] for e in runs):.2f} "
                         f"| {np.median(calls):.0f} | {planning} |")
    return "\n".join(lines + ["", "Failed layouts:", ""] + (failures or ["- none"])) + "\n"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--settings", default="oracle,oracle-0.05,onboard,onboard-0.05")
    parser.add_argument("--controllers", default="planner")
    parser.add_argument("--json", type=Path, help="also write every episode's record here")
    args = parser.parse_args()
    settings = args.settings.split(",")
    unknown = sorted(set(settings) - set(SETTINGS))
    if unknown:
        parser.error(f"unknown settings {unknown}; choose from {sorted(SETTINGS)}")
    jobs = [(setting, spec, goal, layout) for setting in settings for spec in split_specs(args.controllers)
            for goal in tasks.REFERENCE_GOALS for layout in range(1, 11)]
    with ProcessPoolExecutor(args.jobs) as pool:
        episodes = list(pool.map(episode, jobs))
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(episodes))
    print(table(episodes))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
