"""Planner and law under communication faults: message drop and delay on the env's link.

Every message of the robots (the estimator's odometry and sightings, and the planner's status and plan broadcasts
through ``env.comm``) goes through one link with ``comm_drop_rate`` and ``comm_delay_steps``. This script runs (or
resumes) ``minik bench`` on two suites written to ``OUT/suites/``: the reference suite (4 goals x 10 layouts) and
random-5 (5 random feasible connected goals x 5 seeds of random starts), each task repeated once per link setting:
no fault, drop in {0.1, 0.3, 0.5, 0.9}, delay in {5, 20, 50} steps (0.5, 2, 5 s). On-board sensing at noise 0.05,
both controllers behind the discovery motion. It prints and writes ``OUT/comm_table.md`` (per suite, setting and
controller: successes, 95% Wilson interval, median time to realize, collisions per episode) and
``OUT/comm_faults.png`` (success versus drop rate and versus delay).

The link setting of an episode is read from its record (``settings``), not from the task name.

Usage: ``python scripts/comm_table.py [--jobs 2] [--out out/comm] [--limit K]
[--controllers discovery+law,discovery+planner] [--allow-mixed]``
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from evaluation.cli import split_specs  # noqa: E402
from evaluation.metrics import summarize  # noqa: E402
from evaluation.runner import load_results  # noqa: E402
from evaluation.suite import reference_env  # noqa: E402
from minik_cli import main as minik  # noqa: E402
from minik_env import tasks  # noqa: E402

DROPS = (0.1, 0.3, 0.5, 0.9)
DELAYS = (5, 20, 50)
NOISE = 0.05


def settings() -> list[tuple[str, dict]]:
    """``(label, env override)`` of every link setting, the fault-free one first."""
    return ([("none", {})] + [(f"drop-{p:g}", {"comm_drop_rate": p}) for p in DROPS]
            + [(f"delay-{d}", {"comm_delay_steps": d}) for d in DELAYS])


def suites() -> dict[str, dict]:
    """The two suites, every task once per link setting."""
    reference = [{"reference": g, "name": f"{g}-{label}", **({"env": env} if env else {})}
                 for label, env in settings() for g in tasks.REFERENCE_GOALS]
    random5 = [{"name": f"random5-{label}", "random_feasible": {"n": 5, "count": 5, "seed": 0}, "rho": 3.0,
                "collision_distance": 0.5, **({"env": env} if env else {})} for label, env in settings()]
    return {
        "comm-reference": {"name": "comm-reference", "env": reference_env(), "tasks": reference, "seeds": [0],
                           "description": "the reference suite once per link setting (scripts/comm_table.py)"},
        "comm-random5": {"name": "comm-random5", "env": reference_env(), "tasks": random5, "seeds": [0, 1, 2, 3, 4],
                         "description": "random-5 once per link setting (scripts/comm_table.py)"},
    }


def link_of(episode: dict) -> tuple[float, int]:
    return float(episode["settings"]["comm_drop_rate"]), int(episode["settings"]["comm_delay_steps"])


def grouped(episodes: list[dict]) -> dict[tuple, list[dict]]:
    groups: dict[tuple, list[dict]] = {}
    for e in episodes:
        groups.setdefault((link_of(e), e["controller"]), []).append(e)
    return groups


def table(by_suite: dict[str, list[dict]], controllers: list[str]) -> str:
    lines = ["| suite | drop rate | delay (steps) | controller | success | 95% CI | median time to realize (s) | "
             "collisions / episode |", "|---|---|---|---|---|---|---|---|"]
    order = {c: k for k, c in enumerate(controllers)}
    for suite, episodes in by_suite.items():
        for ((drop, delay), controller), runs in sorted(grouped(episodes).items(),
                                                         key=lambda g: (g[0][0][1], g[0][0][0], order[g[0][1]])):
            row = summarize(runs, pool_tasks=True)[0]
            time = "-" if row.median_time_to_realize is None else f"{row.median_time_to_realize:.1f}"
            lines.append(f"| {suite} | {drop:g} | {delay} | `{controller.removeprefix('discovery+')}` | "
                         f"{row.successes}/{row.episodes} | {row.ci_low:.2f}-{row.ci_high:.2f} | {time} | "
                         f"{row.collisions_per_episode:.2f} |")
    return "\n".join(lines) + "\n"


def plot(by_suite: dict[str, list[dict]], controllers: list[str], path: Path) -> None:
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8), sharey=True)
    for suite, episodes in by_suite.items():
        groups = grouped(episodes)
        for controller in controllers:
            style = "-" if "planner" in controller else "--"
            label = f"{controller.removeprefix('discovery+')}, {suite.removeprefix('comm-')}"
            for ax, key, values in ((axes[0], 0, (0.0, *DROPS)), (axes[1], 1, (0, *DELAYS))):
                xs, ys = [], []
                for value in values:
                    link = (value, 0) if key == 0 else (0.0, value)
                    runs = groups.get((link, controller))
                    if runs:
                        xs.append(value)
                        ys.append(sum(e["realized"] for e in runs) / len(runs))
                ax.plot(xs, ys, style, marker="o", label=label)
    axes[0].set(xlabel="message drop rate", ylabel="success rate", ylim=(-0.02, 1.02))
    axes[1].set(xlabel="message delay (steps of 0.1 s)")
    for ax in axes:
        ax.axhline(0.95, color="grey", lw=0.8, ls=":")
        ax.grid(alpha=0.3)
    axes[1].legend(fontsize=8, loc="lower left")
    fig.suptitle("Success under communication faults (on-board sensing, noise 0.05)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--jobs", type=int, default=1)
    parser.add_argument("--out", default="out/comm")
    parser.add_argument("--limit", type=int, help="only the first K starts of every task (quick checks)")
    parser.add_argument("--controllers", default="discovery+law,discovery+planner")
    parser.add_argument("--allow-mixed", action="store_true", help="passed to minik bench: resume episodes of "
                        "another git commit (only where the commits between change nothing an episode does)")
    args = parser.parse_args()
    out = Path(args.out)
    (out / "suites").mkdir(parents=True, exist_ok=True)
    controllers = split_specs(args.controllers)
    by_suite = {}
    for name, data in suites().items():
        suite_path = out / "suites" / f"{name}.json"
        suite_path.write_text(json.dumps(data, indent=1) + "\n")
        command = ["bench", "--suite", str(suite_path), "--controllers", args.controllers, "--sensor", "onboard",
                   "--noise", str(NOISE), "--jobs", str(args.jobs), "--out", str(out / name), "--quiet",
                   "--trajectories", "0"]
        if args.limit:
            command += ["--limit", str(args.limit)]
        if args.allow_mixed:
            command.append("--allow-mixed")
        code = minik(command)
        if code:
            return code
        by_suite[name] = [e for e in load_results(out / name / "results.json")["episodes"]
                          if e["controller"] in controllers]
    text = table(by_suite, controllers)
    (out / "comm_table.md").write_text(text)
    plot(by_suite, controllers, out / "comm_faults.png")
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
