"""Are the on-board pair fits as sure of their rotation as they say?

One episode of ``random-N``'s goal K from ``reset(seed=S)`` (on-board, noise 0.05 of ``gaussian_relative``, encoder
odometry), behind the discovery motion. Every ``--every`` steps, for every trusted pair (a, b) of robot 0's
estimator, the rotation error of its fit, against the rotation between the two robots' odometry frames as they
really are (each frame's world heading is the robot's true heading minus its odometry heading, so a frame that a
wall slide turned counts as turned), divided by the fit's own rotation standard deviation: z. If the fits'
variances are right, z is a standard normal: rms 1, median |z| 0.67, |z| > 2 on 4.6 % and > 3 on 0.3 % of them.
Two rows: the fits at most ``window_s`` old, and all (an old fit's error also holds the drift since). A fit kept
for several samples counts in each, so the samples are not independent.

Usage: ``python scripts/fit_calibration.py [--size 5] [--controller discovery+law] [--goal 0] [--seed 0] [--steps
1500] [--every 10]`` (docs/estimation.md, the seed-13 trace of issue 11's section 1).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from controllers import make_controller  # noqa: E402
from evaluation.episode import start_episode, step_episode  # noqa: E402
from minik_env.geometry import wrap_angle  # noqa: E402
from scripts.estimate_health import make_env  # noqa: E402


def rotation_z(n: int, spec: str, goal: int = 0, seed: int = 0, steps: int = 1500, every: int = 10) -> dict:
    """z of every trusted pair fit, every ``every`` steps: ``{"z": (K,), "age": (K,) s}``."""
    env = make_env(n, goal, steps)
    controller = make_controller(spec)
    obs = start_episode(env, controller, seed=seed)
    z, age = [], []
    for k, _ in enumerate(step_episode(env, controller, obs)):
        if k % every:
            continue
        estimator = env.provider._estimators[0]
        solver = estimator._solver
        odometry, _ = estimator.latest_odometry()  # (N, 3), each robot in its own F^j(0)
        frame_heading = wrap_angle(env.world.poses[:, 2] - odometry[:, 2])  # (N,) world heading of each F^j(0)
        p = np.flatnonzero(solver.trusted)  # (F,)
        truth = wrap_angle(frame_heading[solver.pair_b[p]] - frame_heading[solver.pair_a[p]])  # theta_ab
        z.extend((wrap_angle(solver.theta[p] - truth) / np.sqrt(solver.var_rotation[p])).tolist())
        age.extend((env.time - solver.updated[p]).tolist())
    return {"z": np.array(z), "age": np.array(age), "window": env.config.window_s}


def summary(z: np.ndarray) -> str:
    if not z.size:
        return "no trusted fit"
    return (f"{z.size} samples: rms z {np.sqrt(np.mean(z**2)):.2f} (1), median |z| {np.median(np.abs(z)):.2f} (0.67), "
            f"|z| > 2 {np.mean(np.abs(z) > 2):.3f} (0.046), |z| > 3 {np.mean(np.abs(z) > 3):.3f} (0.003)")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--size", type=int, default=5)
    parser.add_argument("--controller", default="discovery+law")
    parser.add_argument("--goal", type=int, default=0, help="index of the random-N goal (0..4)")
    parser.add_argument("--seed", type=int, default=0, help="reset seed: the starts and the sensor noise")
    parser.add_argument("--steps", type=int, default=1500, help="episode limit (steps of 0.1 s)")
    parser.add_argument("--every", type=int, default=10, help="sample the fits every this many steps")
    args = parser.parse_args()
    if not 3 <= args.size <= 10 or not 0 <= args.goal <= 4 or args.seed < 0 or args.steps < 1 or args.every < 1:
        parser.error("--size in 3..10, --goal in 0..4, --seed >= 0, --steps >= 1, --every >= 1")
    make_controller(args.controller)  # a bad spec fails before the episode runs
    r = rotation_z(args.size, args.controller, args.goal, args.seed, args.steps, args.every)
    print(f"random-{args.size} goal {args.goal}, seed {args.seed}, `{args.controller}`")
    print(f"- fits at most {r['window']:g} s old: {summary(r['z'][r['age'] <= r['window']])}")
    print(f"- all fits: {summary(r['z'])}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
