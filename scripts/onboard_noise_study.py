"""On-board sensing at the reference's noisiest level: success and the estimator's error over time.

Runs ``discovery+law`` on one reference goal from every layout, at gaussian_relative noise s (default 0.05, the
reference's noise05, where its on-board mode realized tree5 in 1/10 layouts), once with each frame estimator
(``seed``: the seed's Methods 1/2 and first-found chains; ``lsq``: weighted least squares with outlier rejection and
most-certain chains), and plots the median placement error of all robot pairs over time.

Usage: ``python scripts/onboard_noise_study.py [--goal tree5] [--noise 0.05] [--seed 0] [--out out/figures]``
Writes ``OUT/img/onboard_noise_<goal>.png`` and ``OUT/data/onboard_noise_<goal>.json`` (OUT defaults to
out/figures; the figure and data of docs/benchmark.md are regenerated on purpose with ``--out docs``).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import minik_env  # noqa: E402
from controllers import make_controller  # noqa: E402
from evaluation.episode import run_episode  # noqa: E402
from minik_env import tasks  # noqa: E402

ESTIMATORS = ("seed", "lsq")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--goal", default="tree5")
    parser.add_argument("--noise", type=float, default=0.05)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--layouts", default="1-10", help="e.g. 1-10 or 1,3,5")
    parser.add_argument("--out", default="out/figures", help="folder for img/ and data/ (docs: the docs' files)")
    args = parser.parse_args()
    first, _, last = args.layouts.partition("-")
    layouts = list(range(int(first), int(last) + 1)) if last else [int(k) for k in args.layouts.split(",")]
    task = tasks.reference_task(args.goal)
    runs: dict[str, list[dict]] = {name: [] for name in ESTIMATORS}
    for name in ESTIMATORS:
        for k in layouts:
            env = minik_env.parallel_env(task.A, task.rho, noise_model="gaussian_relative", noise_level=args.noise,
                                         estimator=name, max_steps=6000)
            record, trace = run_episode(env, make_controller("discovery+law"), seed=args.seed,
                                        initial_poses=tasks.reference_layout(k))
            runs[name].append({"layout": k, "realized": record.realized, "time_to_realize": record.time_to_realize,
                               "collisions": record.collisions, "final_error": record.estimate_error,
                               "error": trace.estimate_error[::10].tolist()})
            outcome = f"realized at {record.time_to_realize:.1f} s" if record.realized else "not realized"
            error = np.nan if record.estimate_error is None else record.estimate_error
            print(f"{args.goal} pos{k} s={args.noise} estimator={name}: {outcome}, final median error {error:.3f} m",
                  file=sys.stderr, flush=True)
    out = Path(args.out)
    (out / "data").mkdir(parents=True, exist_ok=True)
    summary = {name: {"realized": sum(r["realized"] for r in rs), "episodes": len(rs),
                      "median_final_error": float(np.nanmedian([r["final_error"] or np.nan for r in rs]))}
               for name, rs in runs.items()}
    (out / "data" / f"onboard_noise_{args.goal}.json").write_text(json.dumps(
        {"command": " ".join(sys.argv), "goal": args.goal, "noise": args.noise, "seed": args.seed,
         "summary": summary, "runs": runs}, indent=1))
    plot(runs, args, out / "img" / f"onboard_noise_{args.goal}.png")
    for name, row in summary.items():
        print(f"{name}: {row['realized']}/{row['episodes']} realized, "
              f"median final error {row['median_final_error']:.3f} m")
    return 0


def plot(runs: dict[str, list[dict]], args: argparse.Namespace, path: Path) -> None:
    from minik_env.rendering import new_figure  # own Agg canvas: the process's matplotlib backend stays as it is

    path.parent.mkdir(parents=True, exist_ok=True)
    fig = new_figure(figsize=(11, 4))
    axes = fig.subplots(1, len(runs), sharey=True)
    for ax, (name, rs) in zip(axes, runs.items()):
        for r in rs:
            error = np.array(r["error"], dtype=float)
            t = np.arange(len(error)) * 1.0  # every 10th step: 1 s
            ax.plot(t, error, lw=1, color="tab:green" if r["realized"] else "tab:red", alpha=0.8)
        won = sum(r["realized"] for r in rs)
        ax.set_title(f"estimator={name}: {won}/{len(rs)} realized")
        ax.set_xlabel("time [s]")
        ax.set_yscale("log")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("median placement error [m]")
    fig.suptitle(f"discovery+law on {args.goal}, pos1-pos10, on-board, gaussian_relative s = {args.noise} "
                 f"(green: realized, red: not)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)


if __name__ == "__main__":
    raise SystemExit(main())
