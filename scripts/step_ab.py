"""Before/after timing of the on-board env step across source trees, interleaved (an A/B for a speed change).

Each tree (a checkout, e.g. ``git worktree add /tmp/before COMMIT``) is timed in its own fresh process, the trees
alternating within every round, so that a machine whose speed drifts treats them alike. One timing: the env (or the
batched env) on ``tasks.path(N)`` from ``reset(seed=0)``, random actions (``default_rng(0)``), 400 steps, the median
seconds of the last 300. Prints per tree and size the median over the rounds and the range.

Usage: ``python scripts/step_ab.py /tmp/before . [--sizes 5,50,100] [--batch 32] [--rounds 3]``
(``--batch K``: also K batched copies of N = 5; 0: none).
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
from pathlib import Path

STEPS, WARMUP = 400, 100


def time_step(tree: str, what: str) -> float:
    """Median ms per step of ``what`` (``"N"`` robots, or ``"batch:K"``) with the code of ``tree``."""
    sys.path.insert(0, tree)
    import numpy as np

    import minik_env
    from minik_env import tasks

    rng = np.random.default_rng(0)
    if what.startswith("batch:"):
        from minik_env.batch import batched_env

        copies = int(what.split(":")[1])
        env = batched_env(tasks.path(5), 3.0, num_envs=copies, max_steps=10**7)
        env.reset(seed=0)
        actions = list(rng.uniform(-1, 1, (STEPS, copies, 5, 2)).astype(np.float32))
    else:
        env = minik_env.parallel_env(tasks.path(int(what)), 3.0, max_steps=10**7)
        env.reset(seed=0)
        actions = [{a: rng.uniform(-1, 1, 2).astype(np.float32) for a in env.agents} for _ in range(STEPS)]
    import time

    seconds = []
    for step_actions in actions:
        start = time.perf_counter()
        env.step(step_actions)
        seconds.append(time.perf_counter() - start)
    return 1e3 * statistics.median(seconds[WARMUP:])


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("trees", nargs="+", help="source trees to compare (the first is the baseline)")
    parser.add_argument("--sizes", default="5,50,100")
    parser.add_argument("--batch", type=int, default=32, help="batched copies of N = 5 to time as well (0: none)")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--worker", nargs=2, metavar=("TREE", "WHAT"), help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker:
        print(f"{time_step(*args.worker):.4f}")
        return 0
    trees = [str(Path(t).resolve()) for t in args.trees]
    for tree in trees:
        if not (Path(tree) / "minik_env" / "env.py").exists():
            parser.error(f"{tree} is not a minik source tree (no minik_env/env.py)")
    if args.rounds < 1:
        parser.error("--rounds must be >= 1")
    whats = [str(int(n)) for n in args.sizes.split(",") if n.strip()] + ([f"batch:{args.batch}"] if args.batch else [])
    results: dict[tuple[str, str], list[float]] = {}
    for what in whats:
        for r in range(args.rounds):
            for tree in trees:
                out = subprocess.run([sys.executable, __file__, "--worker", tree, what], check=True,
                                     capture_output=True, text=True).stdout
                results.setdefault((tree, what), []).append(float(out.strip().splitlines()[-1]))
            print(f"  {what} round {r + 1}: " + ", ".join(f"{results[(t, what)][-1]:.2f} ms" for t in trees),
                  file=sys.stderr, flush=True)
    print("| step | " + " | ".join(f"{Path(t).name} [ms]" for t in trees) + " |")
    print("|---|" + "---|" * len(trees))
    for what in whats:
        label = f"{what.split(':')[1]} batched copies of N = 5" if what.startswith("batch:") else f"N = {what}"
        cells = []
        for tree in trees:
            values = results[(tree, what)]
            cells.append(f"{statistics.median(values):.2f} ({min(values):.2f}-{max(values):.2f})")
        print(f"| {label} | " + " | ".join(cells) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
