"""Soak test of the environment: many steps across resets, watching memory and speed.

Runs ``--steps`` env steps (default 10^6) of random actions (uniform in [-1, 1]^2, seeded) on ``--goal``
(default tree5: N = 5, rho 3 m) with the env's default settings (on-board sensing, fast marker model, calibrated
noise, random starts, 3000-step episodes unless ``--max-steps``), resetting whenever an episode ends. Every
``--every`` steps (default 10^5) it samples the resident set size (``/proc/self/statm``; elsewhere the peak so far),
and at the end it reports the peak RSS (``resource.getrusage(RUSAGE_SELF).ru_maxrss``), env steps per second (wall
clock, actions included) and the RSS growth from the sample at ``--every`` steps (after the warm-up) to the last.
Written as JSON to ``--out`` (default out/soak/soak.json) and printed.

Usage: ``python scripts/soak.py [--steps 1000000] [--every 100000] [--goal tree5] [--seed 0] [--max-steps M]
[--out out/soak/soak.json]``
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import minik_env  # noqa: E402
from minik_env import tasks  # noqa: E402


def peak_rss_mib() -> float:
    """Peak resident set size of this process so far (ru_maxrss: KiB on Linux, bytes on macOS)."""
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return peak / 2**20 if sys.platform == "darwin" else peak / 2**10


def rss_mib() -> float:
    """Resident set size now (Linux); elsewhere the peak so far, the best getrusage offers."""
    try:
        pages = int(Path("/proc/self/statm").read_text().split()[1])
    except (OSError, IndexError, ValueError):
        return peak_rss_mib()
    return pages * os.sysconf("SC_PAGE_SIZE") / 2**20


def soak(steps: int, every: int, goal: str, seed: int, max_steps: int | None = None) -> dict:
    A = tasks.goal_by_name(goal)
    env = minik_env.parallel_env(A, 3.0, **({} if max_steps is None else {"max_steps": max_steps}))
    rng = np.random.default_rng(seed)
    env.reset(seed=seed)  # later resets continue the env's generator: the whole run is reproducible
    episodes, samples = 1, []
    start = time.perf_counter()
    samples.append({"step": 0, "rss_mib": round(rss_mib(), 1), "elapsed_s": 0.0})
    for step in range(1, steps + 1):
        if not env.agents:
            env.reset()
            episodes += 1
        actions = {a: rng.uniform(-1.0, 1.0, 2).astype(np.float32) for a in env.agents}
        env.step(actions)
        if step % every == 0 or step == steps:
            samples.append({"step": step, "rss_mib": round(rss_mib(), 1),
                            "elapsed_s": round(time.perf_counter() - start, 1)})
    wall = time.perf_counter() - start
    env.close()
    return {"steps": steps, "episodes": episodes, "goal": goal, "n_robots": len(A), "seed": seed,
            "settings": f"defaults (on-board sensing, fast marker model, calibrated noise), "
                        f"{env.config.max_steps}-step episodes",
            "wall_s": round(wall, 1), "steps_per_s": round(steps / wall, 1), "peak_rss_mib": round(peak_rss_mib(), 1),
            "rss_growth_mib": round(samples[-1]["rss_mib"] - samples[1 if len(samples) > 2 else 0]["rss_mib"], 1),
            "rss": samples,
            "machine": f"{platform.machine()} {os.cpu_count()} CPUs, Python {platform.python_version()}, "
                       f"numpy {np.__version__}"}


def positive_int(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {text!r}")
    return value


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=positive_int, default=1_000_000)
    parser.add_argument("--every", type=positive_int, default=100_000, help="steps between RSS samples")
    parser.add_argument("--goal", default="tree5", help="goal name (tree5, cycle6, ...; rho 3 m)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--max-steps", type=positive_int, help="episode length (default: the env's, 3000)")
    parser.add_argument("--out", default="out/soak/soak.json")
    args = parser.parse_args()
    report = {"command": " ".join(["python", "scripts/soak.py", *sys.argv[1:]]),
              **soak(args.steps, args.every, args.goal, args.seed, args.max_steps)}
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(report, indent=2) + "\n")
    print(json.dumps(report, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
