"""The law on the reference scenarios next to the reference implementation's logged success counts.

Runs (or resumes) two ``minik bench`` runs of the ``reference`` suite and writes ``OUT/reference_table_CONTROLLER.md``:

- ``OUT/reference-oracle``: complete information (the reference's "complete" mode) with absolute gaussian noise of
  sigma = 0, 0.01, 0.05 m on every position (``oracle_noise``; the reference's noise00/01/05).
- ``OUT/reference-onboard``: on-board ArUco sensing (fast marker model, ``discovery+law``) with gaussian noise
  sigma = s x distance on every detection, s = 0, 0.01, 0.05 (the reference's "partial" mode noise00/01/05).

Usage: ``python scripts/reference_table.py [--jobs 2] [--out out/bench] [--controller law] [--limit K]``
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from evaluation.runner import load_results  # noqa: E402
from minik_cli import main as minik  # noqa: E402
from minik_env import tasks  # noqa: E402

LEVELS = (0.0, 0.01, 0.05)  # the reference's noise00, noise01, noise05


def logged_runs(goal: str, noise_index: int) -> int:
    """Layouts behind a logged count: 10, except path5 at noise00 (6, per the reference data's note)."""
    return 6 if goal == "path5" and noise_index == 0 else 10


def success_counts(episodes: list[dict], controller: str, noise: float) -> dict[str, tuple[int, int, list[int]]]:
    """Per goal: (successes, episodes, failed layouts) of one controller spec at one noise level."""
    counts = {}
    for goal in tasks.REFERENCE_GOALS:
        runs = [e for e in episodes if e["task"] == goal and e["noise"] == noise and e["controller"] == controller]
        failed = sorted(e["layout"] for e in runs if not e["realized"])
        counts[goal] = (len(runs) - len(failed), len(runs), failed)
    return counts


def table(oracle: list[dict], onboard: list[dict], controller: str) -> str:
    logged = tasks.reference_data()["logged_results"]
    columns = [(f"oracle, sigma = {s:g} m", success_counts(oracle, controller, s), logged["complete"], k)
               for k, s in enumerate(LEVELS)]
    columns += [(f"on-board, s = {s:g}", success_counts(onboard, f"discovery+{controller}", s), logged["partial"], k)
                for k, s in enumerate(LEVELS)]
    header = "| goal | " + " | ".join(f"{name} (ours) | logged" for name, *_ in columns) + " |"
    lines = [header, "|---|" + "---|---|" * len(columns)]
    totals = [[0, 0, 0, 0] for _ in columns]
    for goal in tasks.REFERENCE_GOALS:
        cells = []
        for c, (_, ours, reference, k) in enumerate(columns):
            won, runs, _ = ours[goal]
            totals[c][0] += won
            totals[c][1] += runs
            totals[c][2] += reference[goal][k]
            totals[c][3] += logged_runs(goal, k)
            cells.append(f"{won}/{runs} | {reference[goal][k]}/{logged_runs(goal, k)}")
        lines.append(f"| {goal} | " + " | ".join(cells) + " |")
    lines.append("| **total** | " + " | ".join(f"**{w}/{n}** | **{r}/{m}**" for w, n, r, m in totals) + " |")
    failures = ["", f"Failed layouts ({controller}):", ""]
    for name, ours, *_ in columns:
        failed = ", ".join(f"{goal} pos{{{','.join(map(str, ours[goal][2]))}}}" for goal in tasks.REFERENCE_GOALS
                           if ours[goal][2])
        failures.append(f"- {name}: {failed or 'none'}")
    note = ("\nLogged: the reference's complete mode (absolute gaussian noise of sigma metres on every position) and "
            "partial mode (sigma = s x distance on every ArUco detection) at its noise00/01/05; path5 noise00 has "
            "only 6 logged layouts.\n")
    return "\n".join(lines + failures) + "\n" + note


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--out", default="out/bench")
    parser.add_argument("--controller", default="law")
    parser.add_argument("--limit", type=int, help="first K layouts only (quick check)")
    args = parser.parse_args()
    out = Path(args.out)
    common = ["bench", "--suite", "reference", "--controllers", args.controller, "--jobs", str(args.jobs)]
    common += ["--limit", str(args.limit)] if args.limit else []
    levels = ",".join(map(str, LEVELS))
    runs = {"oracle": ["--sensor", "oracle", "--noise", levels],
            "onboard": ["--sensor", "onboard", "--noise-model", "gaussian_relative", "--noise", levels]}
    for name, options in runs.items():
        code = minik(common + options + ["--out", str(out / f"reference-{name}")])
        if code:
            return code
    text = table(load_results(out / "reference-oracle" / "results.json")["episodes"],
                 load_results(out / "reference-onboard" / "results.json")["episodes"], args.controller)
    (out / f"reference_table_{args.controller}.md").write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
