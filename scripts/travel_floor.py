"""How far the farthest robot must travel on the reference suite: the planner's plans against the goal's own floor.

For each of the 40 reference starts (4 goals x pos1..pos10, the true start positions), the largest displacement
``max_r |y_r - b_r|`` (m) of:

- *least squares*: the planner's plan without the minimax placement (``PlanConfig(minimax=False)``);
- *minimax*: the planner's plan as it drives it (``PlanConfig()``: the same targets moved rigidly to where the
  farthest robot travels least, :func:`controllers.planner.minimax_placement`);
- *at the thresholds*: the same search with no margin (``margin=0``, ``slack=0.02``, a pull ten times weaker and
  1500 descent steps, so that pairs end at the thresholds themselves): a configuration that realizes the goal with
  nothing to spare, what no margin-keeping plan can beat by much, but not a proof of a floor;
- *pairwise bound* (a proof): every adjacent pair at distance ``d > rho`` must close ``d - rho``, every other pair
  at ``d < rho`` must open ``rho - d``, so one of the two robots travels at least half of it.

Divided by v_max (0.2 m/s) each is the time the team needs at full speed, the travel part of the time to realize
(``scripts/time_split.py``). Usage: ``python scripts/travel_floor.py [--out out/travel_floor.md]`` (about 5 s).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from controllers.planner import PlanConfig, plan_targets  # noqa: E402
from evaluation.metrics import write_lines  # noqa: E402
from minik_env import tasks  # noqa: E402
from minik_env.config import EnvConfig  # noqa: E402
from minik_env.task import upper_pairs  # noqa: E402

CONFIGS = {"least squares": PlanConfig(minimax=False), "minimax": PlanConfig(),
           "at the thresholds": PlanConfig(margin=0.0, slack=0.02, travel_weight=0.002, iterations=1500)}


def pairwise_bound(A: np.ndarray, start: np.ndarray, rho: float) -> float:
    """Half the largest gap of a pair to its side of rho (m): a lower bound on the farthest robot's travel."""
    i, j = upper_pairs(len(start))
    d = np.linalg.norm(start[i] - start[j], axis=1)  # (P,)
    gap = np.where(A[i, j] == 1, d - rho, rho - d)
    return max(float(gap.max()), 0.0) / 2


def farthest(A: np.ndarray, start: np.ndarray, rho: float, collision: float, config: PlanConfig) -> float:
    plan = plan_targets(A, start, rho, collision, config)
    if plan.violation > 0.0:
        raise RuntimeError(f"a plan misses its margin by {plan.violation:.3f} m: the figures would not be comparable")
    return float(np.linalg.norm(plan.targets - start, axis=1).max())


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=Path("out/travel_floor.md"))
    args = parser.parse_args()
    v_max = EnvConfig().v_max
    rows = []
    for goal in tasks.REFERENCE_GOALS:
        task = tasks.reference_task(goal)
        for k in range(1, 11):
            start = tasks.reference_layout(k)[:, :2]
            row = [farthest(task.A, start, task.rho, task.collision_distance, c) for c in CONFIGS.values()]
            rows.append(row + [pairwise_bound(task.A, start, task.rho)])
            print(f"{goal} pos{k}: " + ", ".join(f"{v:.2f}" for v in rows[-1]), flush=True)
    medians = np.median(np.array(rows), axis=0)
    lines = ["| over the 40 reference starts | " + " | ".join(CONFIGS) + " | pairwise bound |", "|---" * 5 + "|",
             "| median farthest travel (m) | " + " | ".join(f"{m:.2f}" for m in medians) + " |",
             f"| at v_max = {v_max:g} m/s (s) | " + " | ".join(f"{m / v_max:.1f}" for m in medians) + " |"]
    print("\n".join(lines))
    write_lines(lines, args.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
