"""Success of the on-board controllers under one fault at a time: the ``faults`` suite.

Runs (or resumes) ``minik bench --suite faults --controllers discovery+law,discovery+planner --limit 3`` into
``OUT`` (default ``out/faults``): tree5 and cycle5 from the reference layouts pos1-pos3, on-board sensing at the
calibrated noise, with no fault and with detection dropout, detection outliers, message drop, message delay and
odometry noise at two levels each (``evaluation/suites/faults.json``). Then prints (and writes to
``OUT/faults_table.md``) a markdown table: per fault setting and controller the successes per goal and pooled, the
robot-robot contact begins per episode and the median placement error at the end.

The fault setting of an episode is read from its record (``settings``, see ``evaluation.runner.episode_settings``),
not from the task name.

Usage: ``python scripts/faults_table.py [--jobs 1] [--out out/faults] [--limit 3]
[--controllers discovery+law,discovery+planner]``
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from statistics import median

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from evaluation.cli import split_specs  # noqa: E402
from evaluation.runner import load_results  # noqa: E402
from minik_cli import main as minik  # noqa: E402

#: The fault fields of ``settings`` and their labels, in table order; an episode with none of them set is "none".
FAULTS = {"dropout_rate": "detection dropout", "outlier_rate": "detection outliers", "comm_drop_rate": "message drop",
          "comm_delay_steps": "message delay [steps]", "odometry_noise": "odometry noise"}
GOALS = ("tree5", "cycle5")


def fault_of(episode: dict) -> tuple[int, str, float]:
    """``(order, label, level)`` of the one fault an episode ran with (``(-1, "none", 0)`` without a fault)."""
    settings = episode["settings"]
    active = [(k, name, settings[name]) for k, name in enumerate(FAULTS) if settings[name]]
    if len(active) > 1:
        raise ValueError(f"episode {episode['key']} ({episode['task']}) has several faults: {active}")
    return (active[0][0], FAULTS[active[0][1]], active[0][2]) if active else (-1, "none", 0)


def goal_of(episode: dict) -> str:
    return next(goal for goal in GOALS if episode["task"].startswith(f"{goal}-"))


def table(episodes: list[dict], controllers: list[str]) -> str:
    groups: dict[tuple, list[dict]] = {}
    for e in episodes:
        groups.setdefault((fault_of(e), e["controller"]), []).append(e)
    lines = ["| fault | level | controller | " + " | ".join(GOALS) + " | all | collisions / ep. "
             "| median est. error [m] |", "|---|---|---|" + "---|" * len(GOALS) + "---|---|---|"]
    order = {c: k for k, c in enumerate(controllers)}
    for (fault, controller), runs in sorted(groups.items(), key=lambda g: (g[0][0], order.get(g[0][1], 99))):
        _, label, level = fault
        cells = []
        for goal in GOALS:
            mine = [e for e in runs if goal_of(e) == goal]
            cells.append(f"{sum(e['realized'] for e in mine)}/{len(mine)}")
        errors = [e["estimate_error"] for e in runs if e["estimate_error"] is not None]
        error = f"{median(errors):.3f}" if errors else "-"
        lines.append(f"| {label} | {'-' if label == 'none' else f'{level:g}'} | {controller} | " + " | ".join(cells)
                     + f" | {sum(e['realized'] for e in runs)}/{len(runs)} "
                     f"| {sum(e['collisions'] for e in runs) / len(runs):.2f} | {error} |")
    return "\n".join(lines) + "\n"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--jobs", type=int, default=1)
    parser.add_argument("--out", default="out/faults")
    parser.add_argument("--limit", type=int, default=3, help="first K layouts of every task (default 3: pos1-pos3)")
    parser.add_argument("--controllers", default="discovery+law,discovery+planner")
    args = parser.parse_args()
    out = Path(args.out)
    code = minik(["bench", "--suite", "faults", "--controllers", args.controllers, "--limit", str(args.limit),
                  "--jobs", str(args.jobs), "--out", str(out), "--quiet"])
    if code:
        return code
    controllers = split_specs(args.controllers)
    episodes = [e for e in load_results(out / "results.json")["episodes"] if e["controller"] in controllers]
    text = table(episodes, controllers)
    (out / "faults_table.md").write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
