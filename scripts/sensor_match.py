"""Does the image-matched fast model predict the image pipeline in the loop? The reference suite under three sensors.

Runs the ``reference`` suite (4 goals x 10 layouts, seed 0, 600 s limit) with ``law`` and ``planner`` behind the
discovery motion, as ``minik bench`` runs it, under ``--sensor aruco_image`` (rendered images, the truth),
``matched`` (the fast model with the image-matched terms, ``minik_env.sensing.fast.IMAGE_MATCHED``) and ``onboard``
(the default fast model), into ``OUT/<sensor>/results.json`` (resumable: a rerun computes only missing episodes).
Then it tabulates, per controller and sensor: successes, the median over episodes of the final median
completed-position error (the benchmark's ``estimate_error``), contacts per episode and the median time to realize;
and, per controller, the two prediction targets of the fast model: its error within 25 % of the image pipeline's,
its success count within one episode.

Usage: ``python scripts/sensor_match.py [--out out/sensor_match] [--jobs 2] [--limit K] [--table PATH]
[--allow-mixed]``
(about 45 min on 2 cores, nearly all of it the image pipeline).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from evaluation.runner import run_suite  # noqa: E402

SENSORS = ("aruco_image", "matched", "onboard")
CONTROLLERS = ("discovery+law", "discovery+planner")


def summary(episodes: list[dict]) -> dict:
    errors = [e["estimate_error"] for e in episodes if e["estimate_error"] is not None]
    times = [e["time_to_realize"] for e in episodes if e["realized"]]
    return {"success": sum(e["realized"] for e in episodes), "episodes": len(episodes),
            "error": float(np.median(errors)) if errors else float("nan"),
            "contacts": float(np.mean([e["collisions"] for e in episodes])),
            "time": float(np.median(times)) if times else float("nan")}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=Path("out/sensor_match"))
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--limit", type=int, default=None, help="only the first K layouts of every goal")
    parser.add_argument("--table", type=Path, default=None, help="markdown table (default: OUT/table.md)")
    parser.add_argument("--allow-mixed", action="store_true",
                        help="on resume, reuse episodes run by another package version or git commit")
    args = parser.parse_args()
    if args.jobs < 1 or (args.limit is not None and args.limit < 1):
        parser.error("--jobs and --limit must be >= 1")
    rows = {}
    for sensor in SENSORS:
        results = run_suite("reference", list(CONTROLLERS), sensor=sensor, jobs=args.jobs, limit=args.limit,
                            results_path=args.out / sensor / "results.json", progress=True,
                            allow_mixed=args.allow_mixed)
        for controller in CONTROLLERS:
            rows[controller, sensor] = summary([e for e in results.episodes if e["controller"] == controller])
    lines = ["| controller | sensor | success | median est. error [m] | contacts / ep. | median time [s] |",
             "|---|---|---|---|---|---|"]
    verdicts = ["", "| controller | matched / image error | matched - image successes | targets (25 %, 1 episode) |",
                "|---|---|---|---|"]
    for controller in CONTROLLERS:
        for sensor in SENSORS:
            r = rows[controller, sensor]
            lines.append(f"| {controller} | {sensor} | {r['success']}/{r['episodes']} | {r['error']:.3f} | "
                         f"{r['contacts']:.2f} | {r['time']:.1f} |")
        image, matched = rows[controller, "aruco_image"], rows[controller, "matched"]
        ratio, gap = matched["error"] / image["error"], matched["success"] - image["success"]
        met = "met" if abs(ratio - 1.0) <= 0.25 and abs(gap) <= 1 else "not met"
        verdicts.append(f"| {controller} | {ratio:.2f} | {gap:+d} | {met} |")
    text = "\n".join(lines + verdicts) + "\n"
    print(text)
    table = args.table or args.out / "table.md"
    table.parent.mkdir(parents=True, exist_ok=True)
    table.write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
