"""How wrong a pair's fit is when the estimator would first trust it, for several trust gates.

The reference suite (4 goals, layouts 1-8: the starts in the cameras' range, so no search; seed 0; on-board sensing
at ``gaussian_relative`` 0.05, behind the discovery motion of ``discovery+planner``), run for the first ``--seconds``
of each episode. At every step, every direct pair fit (a, b) of the shared estimator (a perfect link: one estimator
serves every robot) is compared with the truth: the error of ``d^a_b``, robot b's start in robot a's start frame,
which is where b stands while it turns in place. For each gate G the script records the first step at which the
fit's claimed standard deviation (the square root of its variance at the gate's lever arm, ``Weighting.lever_arm``,
which the estimator's trust gate compares with ``max(sigma(1 m)^2 / trust_sightings, TRUST_FLOOR^2)``) is at most G,
and the actual error then.

Usage: ``python scripts/trust_gate_errors.py [--gates 0.10,0.085,0.07] [--limit K] [--seconds 8] [--out PATH]``.
Prints (and writes to ``--out``) one row per gate: pairs that reached it, the median time, the median claimed
standard deviation and the median, 90th percentile and largest actual error (m). Reads the estimator's internals
(``FrameEstimator._solver``), so it is a measurement, not an API.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from controllers import make_controller  # noqa: E402
from evaluation.episode import start_episode, step_episode  # noqa: E402
from evaluation.metrics import write_lines  # noqa: E402
from evaluation.runner import make_job  # noqa: E402
from evaluation.suite import load_suite  # noqa: E402
from minik_env import parallel_env  # noqa: E402
from minik_env.geometry import rotate  # noqa: E402

SPEC = "discovery+planner"


def first_passes(job, gates: list[float], seconds: float) -> dict[float, list[tuple[float, float, float]]]:
    """gate -> [(time, claimed std, actual error)] for every pair whose claimed std reached the gate."""
    env = parallel_env(np.array(job.A), job.rho, job.collision_distance, **job.env)
    starts = np.array(job.initial_poses)  # (N, 3)
    team = make_controller(SPEC)
    obs = start_episode(env, team, seed=job.episode_seed, initial_poses=starts)
    solver = env.provider._estimators[0]._solver
    a, b = solver.pair_a, solver.pair_b  # (P,)
    truth = np.stack([rotate(-starts[i, 2], starts[j, :2] - starts[i, :2]) for i, j in zip(a, b)])  # (P, 2)
    passed = {gate: np.zeros(len(a), dtype=bool) for gate in gates}
    rows: dict[float, list[tuple[float, float, float]]] = {gate: [] for gate in gates}
    for _ in step_episode(env, team, obs):
        std = np.sqrt(solver.weighting.variance(solver.var_centroid, solver.var_rotation,
                                                solver.weighting.lever_arm))  # (P,), the gate's; inf where never fitted
        error = np.linalg.norm(solver.d - truth, axis=1)  # (P,)
        for gate in gates:
            new = solver.estimated & (std <= gate) & ~passed[gate]
            rows[gate] += [(env.time, float(std[p]), float(error[p])) for p in np.flatnonzero(new)]
            passed[gate] |= new
        if env.time >= seconds:
            break
    return rows


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--gates", default="0.10,0.085,0.07", help="claimed standard deviations (m), comma-separated")
    parser.add_argument("--limit", type=int, default=8, help="first K layouts of every goal (at most 8)")
    parser.add_argument("--seconds", type=float, default=8.0, help="simulated seconds of each episode")
    parser.add_argument("--out", type=Path, default=Path("out/trust_gate_errors.md"))
    args = parser.parse_args()
    try:
        gates = [float(g) for g in args.gates.split(",") if g]
    except ValueError:
        parser.error(f"--gates must be numbers separated by commas, got {args.gates!r}")
    if not gates or not all(np.isfinite(g) and g > 0 for g in gates):
        parser.error(f"--gates must be finite standard deviations > 0 (m), got {args.gates!r}")
    if not 1 <= args.limit <= 8:
        parser.error("--limit must be 1..8 (layouts 9 and 10 start beyond the cameras' range)")
    if not (np.isfinite(args.seconds) and args.seconds > 0):
        parser.error("--seconds must be a finite duration > 0")
    suite = load_suite("reference")
    rows: dict[float, list[tuple[float, float, float]]] = {gate: [] for gate in gates}
    for task in suite.tasks:
        for layout in range(1, args.limit + 1):
            job = make_job(suite, task, SPEC, layout=layout, seed=0, sensor="onboard", noise=0.05)
            for gate, found in first_passes(job, gates, args.seconds).items():
                rows[gate] += found
    lines = ["| gate (claimed std) [m] | pairs | median time [s] | median claimed std [m] | median error [m] | "
             "90th percentile [m] | largest [m] |", "|---" * 7 + "|"]
    for gate in gates:
        x = np.array(rows[gate]).reshape(-1, 3)
        if not len(x):
            lines.append(f"| {gate:g} | 0 | - | - | - | - | - |")
            continue
        lines.append(f"| {gate:g} | {len(x)} | {np.median(x[:, 0]):.1f} | {np.median(x[:, 1]):.3f} | "
                     f"{np.median(x[:, 2]):.3f} | {np.percentile(x[:, 2], 90):.3f} | {x[:, 2].max():.3f} |")
    print("\n".join(lines))
    write_lines(lines, args.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
