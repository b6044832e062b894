"""RLlib as a user would run it on minik: ``ParallelPettingZooEnv`` around the env, one shared PPO policy.

Usage (its own environment: RLlib pins gymnasium 1.2, which minik accepts)::

    python3 -m venv /tmp/rllib && /tmp/rllib/bin/pip install torch==2.13.0 "ray[rllib]" -e .
    /tmp/rllib/bin/python scripts/rllib_smoke.py [--iterations 1]

It resets and steps the wrapped env, then trains ``--iterations`` PPO iterations (new API stack, 400 env-steps
each, no remote env runners) and prints what RLlib sampled. Not part of the test suite (RLlib is not a dependency).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import minik_env  # noqa: E402
from minik_env import tasks  # noqa: E402


def make_env(config: dict | None = None):
    from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv

    task = tasks.reference_task("tree5")
    return ParallelPettingZooEnv(minik_env.parallel_env(task.A, task.rho, max_steps=200))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--iterations", type=int, default=1)
    args = parser.parse_args()
    if args.iterations < 1:
        parser.error("--iterations must be >= 1")
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.tune.registry import register_env

    env = make_env()
    observations, _ = env.reset(seed=0)
    env.step({agent: np.zeros(2, dtype=np.float32) for agent in observations})
    print(f"reset and step: {len(observations)} agents")
    register_env("minik", make_env)
    config = (PPOConfig().environment("minik")
              .multi_agent(policies={"shared"}, policy_mapping_fn=lambda agent, *args, **kwargs: "shared")
              .env_runners(num_env_runners=0)
              .training(train_batch_size_per_learner=400, minibatch_size=100, num_epochs=1))
    algo = config.build_algo()
    for k in range(args.iterations):
        runners = algo.train()["env_runners"]
        print(f"iteration {k + 1}: {int(runners['num_env_steps_sampled'])} env-steps sampled, "
              f"episode return mean {runners.get('episode_return_mean')}")
    algo.stop()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
