"""How long the discovery motion takes to connect a team, by N and by the spread of the starts.

For each N and seed s: the goal ``random_feasible(N, 3.0, s)``, the env's random starts from ``reset(seed=s)``
(on-board, calibrated noise), and ``discovery+stop`` (the bare discovery motion: turn, then explore legs) until every
robot knows every other (``env.known_matrix()`` all True) or ``--limit-s`` passes (success never ends these
episodes: ``hold_steps`` is set beyond the limit).

Usage: ``python scripts/discovery_table.py [--sizes 3,5,7,10,15,20] [--seeds 5] [--limit-s 300]
[--out out/discovery_table.md]``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import minik_env  # noqa: E402
from controllers import make_controller  # noqa: E402
from controllers.base import receive_messages, send_messages  # noqa: E402
from evaluation.metrics import write_lines  # noqa: E402
from minik_env import tasks  # noqa: E402


def connect(n: int, seed: int, limit_s: float) -> tuple[float, float | None, float]:
    """(spread of the starts [m], time to connect [s] or None, share of known pairs at the end)."""
    A, _ = tasks.random_feasible(n, 3.0, seed)
    steps = max(1, round(limit_s / minik_env.EnvConfig.dt))
    env = minik_env.parallel_env(A, 3.0, max_steps=steps, hold_steps=steps + 1)
    obs, _ = env.reset(seed=seed)
    spread = float(np.ptp(env.world.poses[:, :2], axis=0).max())
    controller = make_controller("discovery+stop")
    controller.reset(env.team_spec())
    while env.agents:
        if env.known_matrix().all():
            return spread, env.time, 1.0
        actions = controller(obs)
        send_messages(controller, env.comm)
        obs, _, _, _, infos = env.step(actions)
        receive_messages(controller, infos)
    return spread, None, float(env.known_matrix().mean())


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sizes", default="3,5,7,10,15,20")
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--limit-s", type=float, default=300.0)
    parser.add_argument("--out", type=Path, default=Path("out/discovery_table.md"))
    args = parser.parse_args()
    try:
        sizes = [int(x) for x in args.sizes.split(",")]
    except ValueError:
        parser.error(f"--sizes must be comma-separated integers, got {args.sizes!r}")
    if args.seeds < 1 or not args.limit_s > 0 or min(sizes) < 2:
        parser.error("--seeds >= 1, --limit-s > 0, --sizes >= 2")
    lines = ["| N | connected | time to connect, per seed [s] (spread of the starts [m]) | not connected: share of "
             "known pairs at the limit |", "|---|---|---|---|"]
    for n in sizes:
        runs = [connect(n, seed, args.limit_s) for seed in range(args.seeds)]
        done = [f"{t:.1f} ({s:.1f})" for s, t, _ in runs if t is not None]
        missed = [f"{k:.2f} ({s:.1f} m)" for s, t, k in runs if t is None]
        lines.append(f"| {n} | {len(done)}/{len(runs)} | {', '.join(done) or '-'} | {', '.join(missed) or '-'} |")
        print(lines[-1], flush=True)
    write_lines(lines, args.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
