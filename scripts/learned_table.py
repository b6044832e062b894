"""Law vs planner vs PPO (from scratch and warm-started) vs random on the same suites, seeds and noise.

Runs (or resumes) one ``minik bench`` per suite, on-board sensing (fast marker model) at noise 0.05 of the suite's
noise model (``gaussian_relative`` sigma = 0.05 x distance; ``uniform`` +-0.05 m for seed-turtlesim), every
controller behind the discovery motion, and writes ``OUT/learned_table.md`` (pooled rows per suite and controller:
success with its 95% Wilson interval, median time to realize, median path length, collisions per episode) and the
learning curves of the models (``OUT/learning_curves.png``, from each model's ``progress.csv``), and the table of
the models themselves (how each was trained, from its ``config.json``).

Usage: ``python scripts/learned_table.py [--jobs 2] [--out out/learned] [--suites random-3,random-5,reference,
seed-turtlesim] [--limit K] [--allow-mixed]``. The policies: ``models/ppo3-{scratch,dagger,residual,batched}`` on the
3-robot suites, ``models/ppo5-{scratch,dagger,residual,guided,guided-clear}`` on the 5-robot ones, and on those the
law and the guided policy also behind the safety layer (``safe+``).
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from evaluation.metrics import summarize  # noqa: E402
from evaluation.runner import load_results  # noqa: E402
from minik_cli import main as minik  # noqa: E402

#: The policies per N: from scratch, warm-started by DAgger from the planner, the residual over the law, (3 robots)
#: from scratch on the batched sampler, and (5 robots) the policy guided by the planner's targets.
MODELS = {3: tuple(f"models/ppo3-{kind}" for kind in ("scratch", "dagger", "residual", "batched")),
          5: tuple(f"models/ppo5-{kind}" for kind in ("scratch", "dagger", "residual", "guided", "guided-clear"))}
#: Controllers also run behind the safety layer (``safe+``, the planner's collision barrier on the action), per N.
SAFE = {3: (), 5: ("law", "ppo:models/ppo5-guided")}
SUITES = {"random-3": 3, "seed-turtlesim": 3, "random-5": 5, "reference": 5}
NOISE = 0.05


def controllers(n: int) -> list[str]:
    models = [f"ppo:{m}" for m in MODELS[n]]
    safe = [f"safe+{spec}" for spec in SAFE[n]]
    return [f"discovery+{spec}" for spec in ("law", "planner", *models, *safe, "random:seed=0")]


def fmt(value, pattern: str) -> str:
    return "-" if value is None else format(value, pattern)


def table(rows_by_suite: dict[str, list]) -> str:
    lines = ["| suite | controller | success | 95% CI | median time to realize (s) | median path (m) | "
             "collisions / episode |", "|---|---|---|---|---|---|---|"]
    for suite, rows in rows_by_suite.items():
        for row in rows:
            name = row.controller.removeprefix("discovery+")
            lines.append(f"| {suite} | `{name}` | {row.successes}/{row.episodes} | "
                         f"{row.ci_low:.2f}-{row.ci_high:.2f} | {fmt(row.median_time_to_realize, '.1f')} | "
                         f"{row.median_path_length:.2f} | {row.collisions_per_episode:.2f} |")
    return "\n".join(lines) + "\n"


def models_table(model_dirs: list[Path]) -> str:
    """The shipped models: how each was trained (from its config.json) and what its kept weights scored."""
    lines = ["| model | N | kind | timesteps (robot-steps) | env-steps | wall-clock (warm start + PPO) | kept weights: "
             "validation success (at timesteps) | command |", "|---|---|---|---|---|---|---|---|"]
    for folder in model_dirs:
        if not (folder / "config.json").is_file():
            continue
        config = json.loads((folder / "config.json").read_text())
        training = config["training"]
        settings = training["config"]
        policy = config.get("policy", {})
        kind = ("PPO from scratch" if not settings.get("init_from") else f"DAgger from `{settings['init_from']}` + PPO")
        if settings.get("init_weights"):
            kind = f"PPO from the weights of `{settings['init_weights']}`"
        if settings.get("sampler") == "batched":
            kind += " on the batched sampler"
        penalty = settings["distribution"].get("proximity_penalty", 0.0)
        if penalty:
            kind += f", closeness penalty {penalty:g}"
        if policy.get("base"):
            kind = (f"guided by `{policy['base']}`'s targets, {kind}" if policy.get("base_mode") == "target" else
                    f"residual over `{policy['base']}`")
        validation = training.get("validation", {})
        warm_s = (training.get("warm_start") or {}).get("wall_s", 0)
        lines.append(f"| `{folder}` | {', '.join(map(str, config['observation']['robots']))} | {kind} | "
                     f"{training['total_timesteps']:,} | {training['total_env_steps']:,} | "
                     f"{(training['total_wall_s'] + warm_s) / 60:.0f} min | "
                     f"{validation.get('success', 0):.2f} "
                     f"({validation.get('timesteps', 0):,}) | `{training['command']}` |")
    return "\n".join(lines) + "\n"


def plot_learning_curves(model_dirs: list[Path], path: Path) -> Path:
    """Validation success and contacts per episode against robot-steps (PPO timesteps), one line per model: the
    axis that counts the same samples whichever sampler gathered them (an env-step in ``progress.csv`` moves every
    copy of the sampler: 8 for most models, 64 for ``ppo3-batched``)."""
    import matplotlib.pyplot as plt

    fig, (ax, ax_contacts) = plt.subplots(1, 2, figsize=(12, 4.2))
    for folder in model_dirs:
        progress = folder / "progress.csv"
        if not progress.is_file():
            continue
        with progress.open() as handle:
            rows = list(csv.DictReader(handle))
        steps = [int(r["timesteps"]) / 1e6 for r in rows]
        ax.plot(steps, [float(r["success"]) for r in rows], marker="o", ms=3, label=folder.name)
        ax_contacts.plot(steps, [float(r["collisions_per_episode"]) for r in rows], marker="o", ms=3,
                         label=folder.name)
    for axis in (ax, ax_contacts):
        axis.set_xlabel("robot-steps, millions (PPO timesteps: one per robot and step of an env copy)")
        axis.grid(alpha=0.3)
    ax.set_ylabel("validation success (12 or 24 episodes)")
    ax.set_ylim(-0.02, 1.02)
    ax.legend(fontsize=8)
    ax.set_title("validation success")
    ax_contacts.set_ylabel("contact begins per validation episode")
    ax_contacts.set_title("validation contacts")
    fig.suptitle("PPO learning curves against robot-steps")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--out", default="out/learned")
    parser.add_argument("--suites", default=",".join(SUITES))
    parser.add_argument("--limit", type=int, help="first K starts of every task only (quick check)")
    parser.add_argument("--allow-mixed", action="store_true", help="passed to minik bench: resume episodes of "
                        "another git commit (only where the commits between change nothing an episode does)")
    args = parser.parse_args()
    out = Path(args.out)
    rows_by_suite = {}
    for suite in args.suites.split(","):
        specs = controllers(SUITES[suite])
        command = ["bench", "--suite", suite, "--sensor", "onboard", "--noise", str(NOISE), "--controllers",
                   ",".join(specs), "--jobs", str(args.jobs), "--out", str(out / suite), "--quiet"]
        command += ["--limit", str(args.limit)] if args.limit else []
        command += ["--allow-mixed"] if args.allow_mixed else []
        code = minik(command)
        if code:
            return code
        episodes = load_results(out / suite / "results.json")["episodes"]
        rows = summarize(episodes, pool_tasks=True)
        rows_by_suite[suite] = sorted(rows, key=lambda r: specs.index(r.controller))
    model_dirs = [Path(m) for n in sorted({SUITES[s] for s in rows_by_suite}) for m in MODELS[n]]
    text = table(rows_by_suite) + "\n" + models_table(model_dirs)
    (out / "learned_table.md").write_text(text)
    plot_learning_curves(model_dirs, out / "learning_curves.png")
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
