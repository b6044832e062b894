"""Does the image-matched fast model predict the image pipeline in the loop? The reference suite under three sensors.

Runs the ``reference`` suite (4 goals x 10 layouts, seed 0, 600 s limit) with ``law`` and ``planner`` behind the
discovery motion, as ``minik bench`` runs it, under ``--sensor aruco_image`` (rendered images, the truth),
``matched`` (the fast model with the image-matched terms, ``minik_env.sensing.fast.IMAGE_MATCHED``) and ``onboard``
(the default fast model), into ``OUT/<sensor>/results.json`` (resumable: a rerun computes only missing episodes).
Then it tabulates, per controller and sensor: successes, the median over episodes of the final median
placement error (the benchmark's ``estimate_error``), contacts per episode and the median time to realize;
per controller, the two prediction targets of the fast model (its error within 25 % of the image pipeline's, its
success count within one episode) and in how many episodes the two sensors end the same way; and the env's time per
step under each sensor (N = 5, reference layout pos1, random actions, median of 3 runs of 100 steps). The plot
(``--plot``, default ``OUT/sensor_match.png``) shows one episode's median placement error over time under
each sensor (the planner on tree5 from pos1, as the suite runs it) and the distribution of the final errors of all
episodes.

Usage: ``python scripts/sensor_match.py [--out out/sensor_match] [--jobs 2] [--limit K] [--controllers A,B]
[--table PATH] [--plot PATH] [--allow-mixed]``
(about 45 min on 2 cores, nearly all of it the image pipeline).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import minik_env  # noqa: E402
from controllers import make_controller  # noqa: E402
from evaluation.cli import split_specs  # noqa: E402
from evaluation.episode import run_episode  # noqa: E402
from evaluation.metrics import write_lines  # noqa: E402
from evaluation.runner import SENSOR_SETTINGS, make_job, run_suite  # noqa: E402
from evaluation.suite import load_suite  # noqa: E402
from minik_env import tasks  # noqa: E402
from minik_env.rendering import new_figure  # noqa: E402

SENSOR_LABELS = ("aruco_image", "matched", "onboard")  # --sensor names (evaluation.runner.SENSOR_SETTINGS)
CONTROLLERS = ("discovery+law", "discovery+planner")
ERROR_TOLERANCE = 0.25  # the matched model's median error within 25 % of the image pipeline's
SUCCESS_TOLERANCE = 1  # its successes within one episode


def summary(episodes: list[dict]) -> dict:
    """Successes, median final estimate error, contacts per episode and median time to realize of some episodes."""
    errors = [e["estimate_error"] for e in episodes if e["estimate_error"] is not None]
    times = [e["time_to_realize"] for e in episodes if e["realized"]]
    return {"success": sum(e["realized"] for e in episodes), "episodes": len(episodes),
            "error": float(np.median(errors)) if errors else float("nan"),
            "contacts": float(np.mean([e["collisions"] for e in episodes])),
            "time": float(np.median(times)) if times else float("nan")}


def step_ms(sensor: str, steps: int = 100, repeats: int = 3) -> float:
    """Median over ``repeats`` of the mean env step (ms) under ``--sensor`` ``sensor``: N = 5, pos1, random actions."""
    env = minik_env.parallel_env(tasks.reference_goal("tree5"), 3.0, max_steps=10 * steps,
                                 **SENSOR_SETTINGS[sensor])
    rng = np.random.default_rng(0)
    actions = [{a: rng.uniform(-1, 1, 2).astype(np.float32) for a in env.possible_agents} for _ in range(steps)]
    times = []
    for _ in range(repeats):
        env.reset(seed=0, options={"initial_poses": tasks.reference_layout(1)})
        start = time.perf_counter()
        for action in actions:
            env.step(action)
        times.append((time.perf_counter() - start) / steps * 1e3)
    return statistics.median(times)


def error_trace(sensor: str, controller: str = "discovery+planner", task: str = "tree5",
                layout: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Times (s) and the median placement error (m) at every step of one suite episode under ``sensor``."""
    suite = load_suite("reference")
    job = make_job(suite, next(t for t in suite.tasks if t.name == task), controller, layout=layout, seed=0,
                   sensor=sensor)
    env = minik_env.parallel_env(np.array(job.A), job.rho, job.collision_distance, **job.env)
    _, trace = run_episode(env, make_controller(controller), seed=job.episode_seed,
                           initial_poses=np.array(job.initial_poses))
    return trace.times, trace.estimate_error


def plot(finals: dict[str, list[float]], path: Path) -> None:
    """One episode's error over time per sensor, and the sorted final errors of every episode per sensor."""
    fig = new_figure(figsize=(12, 4.2))
    over_time, spread = fig.subplots(1, 2)
    for sensor in SENSOR_LABELS:
        times, errors = error_trace(sensor)
        over_time.plot(times, errors, label=sensor)
        values = np.sort(finals[sensor])
        spread.plot(values, np.arange(1, len(values) + 1) / len(values), label=f"{sensor} ({len(values)} episodes)")
    over_time.set(xlabel="time (s)", ylabel="median placement error (m)", yscale="log",
                  title="discovery+planner, tree5 from pos1")
    spread.set(xlabel="final median placement error (m)", ylabel="share of episodes", xscale="log",
               title="reference suite, law and planner")
    for ax in (over_time, spread):
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=Path("out/sensor_match"))
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--limit", type=int, default=None, help="only the first K layouts of every goal")
    parser.add_argument("--controllers", default=",".join(CONTROLLERS),
                        help="comma-separated specs (default: the law and the planner, both behind discovery)")
    parser.add_argument("--table", type=Path, default=None, help="markdown table (default: OUT/table.md)")
    parser.add_argument("--plot", type=Path, default=None, help="figure (default: OUT/sensor_match.png)")
    parser.add_argument("--allow-mixed", action="store_true",
                        help="on resume, reuse episodes run by another package version or git commit")
    args = parser.parse_args()
    if args.jobs < 1 or (args.limit is not None and args.limit < 1):
        parser.error("--jobs and --limit must be >= 1")
    controllers = split_specs(args.controllers)
    if not controllers:
        parser.error("--controllers names no controller")
    for spec in controllers:
        make_controller(spec)  # a bad spec fails before any episode runs
    rows: dict[tuple[str, str], dict] = {}
    outcomes: dict[str, dict[tuple, bool]] = {}
    finals: dict[str, list[float]] = {}
    for sensor in SENSOR_LABELS:
        results = run_suite("reference", controllers, sensor=sensor, jobs=args.jobs, limit=args.limit,
                            results_path=args.out / sensor / "results.json", progress=True,
                            allow_mixed=args.allow_mixed)
        for controller in controllers:
            rows[controller, sensor] = summary([e for e in results.episodes if e["controller"] == controller])
        outcomes[sensor] = {(e["controller"], e["task"], e["layout"]): e["realized"] for e in results.episodes}
        finals[sensor] = [e["estimate_error"] for e in results.episodes if e["estimate_error"] is not None]
    lines = ["| controller | sensor | success | median est. error [m] | contacts / ep. | median time [s] |",
             "|---|---|---|---|---|---|"]
    verdicts = ["", "| controller | matched / image error | matched - image successes | same outcome | "
                    f"targets ({ERROR_TOLERANCE:.0%}, {SUCCESS_TOLERANCE} episode) |", "|---|---|---|---|---|"]
    for controller in controllers:
        for sensor in SENSOR_LABELS:
            r = rows[controller, sensor]
            lines.append(f"| {controller} | {sensor} | {r['success']}/{r['episodes']} | {r['error']:.3f} | "
                         f"{r['contacts']:.2f} | {r['time']:.1f} |")
        image, matched = rows[controller, "aruco_image"], rows[controller, "matched"]
        ratio = matched["error"] / image["error"] if image["error"] > 0 else float("inf")
        gap = matched["success"] - image["success"]
        met = "met" if abs(ratio - 1.0) <= ERROR_TOLERANCE and abs(gap) <= SUCCESS_TOLERANCE else "not met"
        keys = [k for k in outcomes["aruco_image"] if k[0] == controller and k in outcomes["matched"]]
        same = sum(outcomes["aruco_image"][k] == outcomes["matched"][k] for k in keys)
        verdicts.append(f"| {controller} | {ratio:.2f} | {gap:+d} | {same}/{len(keys)} | {met} |")
    timing = ["", "| sensor | env step, N = 5 [ms] |", "|---|---|"]
    timing += [f"| {sensor} | {step_ms(sensor):.2f} |" for sensor in SENSOR_LABELS]
    text = "\n".join(lines + verdicts + timing) + "\n"
    print(text)
    write_lines(text.splitlines(), args.table or args.out / "table.md")
    plot(finals, args.plot or args.out / "sensor_match.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
