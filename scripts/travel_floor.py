"""How far the farthest robot must travel on the reference suite: the planner's plans against the goal's own floor.

For each of the 40 reference starts (4 goals x pos1..pos10, the true start positions), the largest displacement
``max_r |y_r - b_r|`` (m) of:

- *least squares*: the planner's plan without the minimax placement (``PlanConfig(minimax=False)``);
- *minimax*: the planner's plan as it drives it (``PlanConfig()``: the same targets moved rigidly to where the
  farthest robot travels least, :func:`controllers.planner.minimax_placement`);
- *at the thresholds*: the same search with no margin (``margin=0``, ``slack=0.02``, a pull ten times weaker and
  1500 descent steps, so that pairs end at the thresholds themselves): a configuration that realizes the goal with
  nothing to spare, what no margin-keeping plan can beat by much, but not a proof of a floor;
- *least at the thresholds*: the least farthest travel of any configuration that realizes the goal with no margin
  that SLSQP finds (``scipy.optimize``: minimise t subject to every constraint and ``|y_r - b_r| <= t``), started
  from every relabelling's descent at the thresholds and from the plan at the thresholds: the floor of every
  controller that drives straight at full speed from the start, as far as a local search from 121 starts can tell
  (not a proof either, but below the column before it wherever the descent's pull left travel to spare);
- *least with the margin*: the same SLSQP search, with every constraint kept by the planner's margin (adjacent pairs
  at ``<= rho - margin``, the others at ``>= rho + margin``, every pair at ``>= collision_distance + margin``),
  started from every relabelling's descent of the planner's search and from the plan itself: how much shorter the
  farthest travel of any plan that keeps the planner's margin can be than the minimax plan's;
- *pairwise bound* (a proof): every adjacent pair at distance ``d > rho`` must close ``d - rho``, every other pair
  at ``d < rho`` must open ``rho - d``, so one of the two robots travels at least half of it.

Divided by v_max (0.2 m/s) each is the time the team needs at full speed, the travel part of the time to realize
(``scripts/time_split.py``). Usage: ``python scripts/travel_floor.py [--out out/travel_floor.md] [--split PATH]``
(about 3 min; the SLSQP column needs scipy, which the ``bench`` extra installs).

``--split PATH`` reads ``scripts/time_split.py --episodes PATH``'s rows and adds, per controller, the *know-then-go
floor* of its realized episodes: episode by episode, the time every robot first knew every other (or placed it,
known or provisionally: the rows' *placed*, where the run had the env's ``provisional_lever``), plus the least
travel at the thresholds of its start at v_max, plus the hold (``(hold_steps - 1) dt``, 9.9 s: the step that
realizes the goal is the hold's first). It is what a controller would take that waits to know (or place) everyone,
as every controller here does, and then drives the least farthest travel at full speed, with no turn, no margin and no
latency; its median set against the controller's median time to realize.
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from controllers.planner import PlanConfig, chiral_bend, descend, plan_targets  # noqa: E402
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
    return float(np.linalg.norm(checked_plan(A, start, rho, collision, config) - start, axis=1).max())


def checked_plan(A: np.ndarray, start: np.ndarray, rho: float, collision: float, config: PlanConfig) -> np.ndarray:
    """The targets ``(N, 2)`` of the planner's plan with ``config``; an error where it misses its margin."""
    plan = plan_targets(A, start, rho, collision, config)
    if plan.violation > 0.0:
        raise RuntimeError(f"a plan misses its margin by {plan.violation:.3f} m: the figures would not be comparable")
    return plan.targets


def least_farthest(A: np.ndarray, start: np.ndarray, rho: float, collision: float, guesses: np.ndarray,
                   margin: float = 0.0) -> float:
    """The least ``max_r |y_r - b_r|`` (m) of a configuration y that realizes A with ``margin`` (m), by SLSQP from
    each of ``guesses`` ``(B, N, 2)`` (the variables: y and the bound t; minimise t): the best feasible end, inf if
    none."""
    try:
        from scipy.optimize import minimize
    except ImportError as missing:
        raise SystemExit("travel_floor.py needs scipy for its SLSQP column: pip install -e '.[bench]'") from missing
    n = len(start)
    i, j = upper_pairs(n)
    adjacent = A[i, j] == 1  # (P,)

    def constraints(x: np.ndarray) -> np.ndarray:
        """>= 0 where feasible: each pair on its side of rho and beyond the collision distance, each travel <= t."""
        y, t = x[:-1].reshape(n, 2), x[-1]
        d2 = ((y[i] - y[j]) ** 2).sum(axis=1)  # (P,)
        side = np.where(adjacent, (rho - margin) ** 2 - d2, d2 - (rho + margin) ** 2)
        return np.concatenate([side, d2 - (collision + margin) ** 2, t ** 2 - ((y - start) ** 2).sum(axis=1)])

    best = np.inf
    for y0 in guesses:
        x0 = np.append(y0.ravel(), np.linalg.norm(y0 - start, axis=1).max())
        bounds = [(None, None)] * (2 * n) + [(0.0, None)]  # t >= 0: t^2 >= travel^2 alone admits any t <= -travel
        result = minimize(lambda x: x[-1], x0, method="SLSQP", bounds=bounds,
                          constraints=[{"type": "ineq", "fun": constraints}], options={"maxiter": 300, "ftol": 1e-9})
        if constraints(result.x).min() >= -1e-6:
            best = min(best, float(np.linalg.norm(result.x[:-1].reshape(n, 2) - start, axis=1).max()))
    return best


def guesses(A: np.ndarray, start: np.ndarray, rho: float, collision: float, config: PlanConfig) -> np.ndarray:
    """SLSQP's starts ``(N! + 1, N, 2)``: every relabelling's descent under ``config``, and its plan."""
    perms = np.array(list(itertools.permutations(range(len(start)))))
    bent = start + config.perturbation * chiral_bend(start)
    descended = descend(bent[perms], start, A, rho, collision, config)
    return np.concatenate([descended, checked_plan(A, start, rho, collision, config)[None]])


def know_then_go(split_rows: list[dict], floors: dict[tuple[str, int], float], config: EnvConfig) -> list[str]:
    """Markdown rows, one per controller of ``split_rows`` (``time_split.py --episodes``' rows), over its realized
    episodes: the median all-known time (all placed, where the rows have it), the median know-then-go floor (that
    time + ``floors[(goal, layout)]`` (m) / v_max + the hold) and the median time to realize."""
    hold = (config.hold_steps - 1) * config.dt
    lines = ["| controller | realized | all known (or placed) [s] | know-then-go floor [s] | time to realize [s] |",
             "|---" * 5 + "|"]
    for controller in dict.fromkeys(row["controller"] for row in split_rows):
        done = [r for r in split_rows if r["controller"] == controller and r["realized"]]
        if not done:
            lines.append(f"| `{controller}` | 0 | - | - | - |")
            continue
        start = [_start(r) for r in done]  # s
        bound = [t + floors[(r["task"], r["layout"])] / config.v_max + hold for t, r in zip(start, done)]
        lines.append(f"| `{controller}` | {len(done)} | {np.median(start):.1f} | "
                     f"{np.median(bound):.2f} | {np.median([r['done'] for r in done]):.1f} |")
    return lines


def _start(row: dict) -> float | None:
    """When a split row's team could first plan: every robot placed (known or provisionally), else all known."""
    return row["known"] if row.get("placed") is None else row["placed"]


def read_split(path: Path) -> list[dict]:
    """``time_split.py --episodes``' rows, refused with a clear error before any search runs."""
    try:
        rows = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
    except (OSError, json.JSONDecodeError) as error:
        raise SystemExit(f"--split: cannot read {path}: {error}") from error
    keys = {"controller", "task", "layout", "realized", "known", "done"}
    if not rows:
        raise SystemExit(f"--split: {path} has no rows")
    bad = [k for k, row in enumerate(rows, 1) if not isinstance(row, dict) or not keys <= row.keys()
           or (row["realized"] and not isinstance(_start(row), (int, float)))]
    if bad:
        raise SystemExit(f"--split: {path} is not time_split.py --episodes output: rows {bad[:5]} lack one of "
                         f"{sorted(keys)}, or a realized one its all-known (or all-placed) time")
    starts = {(goal, k) for goal in tasks.REFERENCE_GOALS for k in range(1, 11)}
    foreign = sorted({f"{r['task']} pos{r['layout']}" for r in rows if (r["task"], r["layout"]) not in starts})
    if foreign:
        raise SystemExit(f"--split: {path} has episodes of no reference start: {', '.join(foreign[:5])}")
    return rows


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=Path("out/travel_floor.md"))
    parser.add_argument("--split", type=Path, help="time_split.py --episodes rows: add the know-then-go floor")
    args = parser.parse_args()
    split_rows = read_split(args.split) if args.split else None
    config = EnvConfig()
    v_max = config.v_max
    rows, floors = [], {}
    for goal in tasks.REFERENCE_GOALS:
        task = tasks.reference_task(goal)
        for k in range(1, 11):
            start = tasks.reference_layout(k)[:, :2]
            row = [farthest(task.A, start, task.rho, task.collision_distance, c) for c in CONFIGS.values()]
            for name, margin in (("at the thresholds", 0.0), ("minimax", PlanConfig().margin)):
                starts = guesses(task.A, start, task.rho, task.collision_distance, CONFIGS[name])
                row.append(least_farthest(task.A, start, task.rho, task.collision_distance, starts, margin))
            rows.append(row + [pairwise_bound(task.A, start, task.rho)])
            floors[(goal, k)] = row[3]  # least at the thresholds
            print(f"{goal} pos{k}: " + ", ".join(f"{v:.2f}" for v in rows[-1]), flush=True)
    medians = np.median(np.array(rows), axis=0)
    columns = [*CONFIGS, "least at the thresholds", "least with the margin", "pairwise bound"]
    lines = ["| over the 40 reference starts | " + " | ".join(columns) + " |",
             "|---" * 7 + "|",
             "| median farthest travel (m) | " + " | ".join(f"{m:.2f}" for m in medians) + " |",
             f"| at v_max = {v_max:g} m/s (s) | " + " | ".join(f"{m / v_max:.1f}" for m in medians) + " |"]
    if split_rows is not None:
        lines += ["", *know_then_go(split_rows, floors, config)]
    print("\n".join(lines))
    write_lines(lines, args.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
