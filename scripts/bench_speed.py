"""Per-step cost of the environment and the controllers (median of repetitions, wall clock).

Usage: ``python scripts/bench_speed.py [--steps 600] [--repeats 5]``. Every repetition resets tree5 at reference
layout pos2 (seed 0) and runs ``--steps`` steps; the table gives the median over repetitions of the mean time per
step, for the env step alone (controller outside the timing) and for one controller call for all 5 robots (one
instance per robot; the planner's messages routed through ``env.comm`` count as the controller's).
"""

from __future__ import annotations

import argparse
import platform
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import minik_env  # noqa: E402
from controllers import make_controller  # noqa: E402
from controllers.base import receive_messages, send_messages  # noqa: E402
from minik_env import tasks  # noqa: E402

SETTINGS = {"oracle": {"observation": "oracle"}, "onboard (marker, lsq)": {"observation": "onboard"},
            "onboard (marker, seed)": {"observation": "onboard", "estimator": "seed"},
            "onboard (aruco_image)": {"observation": "onboard", "sensor": "aruco_image"}}


def time_episode(config: dict, spec: str, steps: int) -> tuple[float, float]:
    """Mean seconds per env step and per controller call over one run of ``steps`` steps."""
    task = tasks.reference_task("tree5")
    env = minik_env.parallel_env(task.A, task.rho, max_steps=steps + 1, **config)
    controller = make_controller(spec)
    obs, _ = env.reset(seed=0, options={"initial_poses": tasks.reference_layout(2)})
    controller.reset(env.team_spec())
    env_s = ctrl_s = 0.0
    for _ in range(steps):
        if not env.agents:  # realized: start again, so that every run times `steps` steps
            obs, _ = env.reset(seed=0, options={"initial_poses": tasks.reference_layout(2)})
            controller.reset(env.team_spec())
        start = time.perf_counter()
        actions = controller(obs)
        send_messages(controller, env.comm)
        middle = time.perf_counter()
        obs, _, _, _, infos = env.step(actions)
        end = time.perf_counter()
        receive_messages(controller, infos)
        env_s += end - middle
        ctrl_s += middle - start + time.perf_counter() - end
    return env_s / steps, ctrl_s / steps


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=600)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    print(f"machine: {platform.machine()}, {platform.processor() or 'cpu'}, Python {platform.python_version()}; "
          f"median of {args.repeats} runs of {args.steps} steps (tree5, pos2, seed 0)")
    print("| sensing | controller | env step [ms] | controller call, 5 robots [ms] |")
    print("|---|---|---|---|")
    for name, config in SETTINGS.items():
        spec_list = ["law", "planner"] if config["observation"] == "oracle" else ["discovery+law", "discovery+planner"]
        spec_list = spec_list if config.get("sensor") != "aruco_image" else ["discovery+law"]
        for spec in spec_list:
            steps = args.steps if config.get("sensor") != "aruco_image" else max(args.steps // 10, 10)
            runs = np.array([time_episode(config, spec, steps) for _ in range(args.repeats)])
            env_ms, ctrl_ms = np.median(runs, axis=0) * 1e3
            print(f"| {name} | {spec} | {env_ms:.3f} | {ctrl_ms:.3f} |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
