"""The seed's pos_calculator noise experiment (section 4.1.2), for the seed estimator and the least-squares one.

Setup (per seed): 3 robots in a random connected layout (neighbours 1.5-3 m apart, random headings), the fast
marker sensor with uniform position noise +-a on each detected marker centre (a = 0, 0.1, 0.5 m, as the seed's
turtlesim tests; the calibrated heading noise of ``SensorConfig``, 0.19 rad), exact odometry, a perfect message bus.
Motion: discovery (every robot turns in place at pi/6 rad/s, one full turn, 12 s), then every robot drives at
0.15 m/s on a smooth random curve for 30 s (kinematic, no collisions), so both of the seed's methods get data.
Every estimator sees the same layouts and the same detection noise (same seeds).

Metric: completed-position error |P^i_j(t) estimated - true| (m) for every ordered pair i != j and every step from
the end of discovery on, where known; median and 90th percentile over steps, pairs and seeds; and the fraction of
those samples that are known at all.

Estimators: ``seed`` (Method 1 + 2 + completion), ``lsq_positions`` (least squares on positions only: the seed's
information), ``lsq`` (least squares with the measured headings too).

Run (writes ``--out``, default out/figures/data/estimator_noise.json, and ``--plot``, default
out/figures/img/estimator_noise.png; the data and figure of docs/estimation.md are regenerated on purpose by passing
their paths: ``--out docs/data/estimator_noise.json --plot docs/img/estimator_noise.png``)::

    python scripts/estimator_noise_experiment.py --seeds 20
    python scripts/estimator_noise_experiment.py --timing   # ms per env step for N = 5 (prints)
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from minik_env.config import EstimatorConfig, SensorConfig  # noqa: E402
from minik_env.estimation import Weighting  # noqa: E402
from minik_env.geometry import world_to_body, wrap_angle  # noqa: E402
from minik_env.onboard import Detector, OnboardProvider  # noqa: E402
from minik_env.sensing import detect_all  # noqa: E402
from minik_env.tasks import reference_layout  # noqa: E402

NOISE_LEVELS = (0.0, 0.1, 0.5)
ESTIMATORS = ("seed", "lsq_positions", "lsq")
DT = 0.1
TURN_RATE = math.pi / 6  # rad/s, discovery
SPEED = 0.15  # m/s, driving phase


def random_layout(rng: np.random.Generator, n: int = 3) -> np.ndarray:
    """World poses ``(n, 3)``: each robot 1.5-3 m from an earlier one, at least 1.2 m from all, random headings."""
    while True:
        xy = [np.zeros(2)]
        for _ in range(n - 1):
            anchor = xy[rng.integers(len(xy))]
            angle, dist = rng.uniform(-np.pi, np.pi), rng.uniform(1.5, 3.0)
            xy.append(anchor + dist * np.array([np.cos(angle), np.sin(angle)]))
        xy = np.array(xy)
        gaps = np.hypot(*(xy[:, None] - xy[None]).transpose(2, 0, 1))[np.triu_indices(n, 1)]
        if gaps.min() >= 1.2:
            return np.column_stack([xy, rng.uniform(-np.pi, np.pi, n)])


def make_provider(estimator: str, noise: float, n: int, detector: Detector | None = None) -> OnboardProvider:
    sensor = SensorConfig(noise_model="uniform" if noise > 0 else "none", noise_level=noise)
    config = EstimatorConfig(method="seed" if estimator == "seed" else "lsq")
    weighting = Weighting.from_sensor(sensor, use_headings=estimator == "lsq")
    return OnboardProvider(n, sensor, config, weighting=weighting, detector=detector)


def motion(poses0: np.ndarray, steps: int, discovery_steps: int, rng: np.random.Generator) -> np.ndarray:
    """True world poses ``(steps + 1, N, 3)``: turn in place, then drive smooth random curves."""
    n = poses0.shape[0]
    phase, rate = rng.uniform(0, 2 * np.pi, n), rng.uniform(0.2, 0.5, n)
    poses = [poses0.copy()]
    for k in range(steps):
        p = poses[-1].copy()
        if k < discovery_steps:
            p[:, 2] += TURN_RATE * DT
        else:
            p[:, 2] += 0.5 * np.sin(rate * k * DT + phase) * DT
            p[:, :2] += SPEED * DT * np.column_stack([np.cos(p[:, 2]), np.sin(p[:, 2])])
        p[:, 2] = wrap_angle(p[:, 2])
        poses.append(p)
    return np.stack(poses)


def run_trial(estimator: str, noise: float, seed: int, discovery_s: float = 12.0, drive_s: float = 30.0,
              poses0: np.ndarray | None = None, detector: Detector | None = None) -> dict:
    """One episode. Returns errors ``(samples,)`` of known pairs after discovery, the known fraction, and times."""
    rng = np.random.default_rng(seed)
    poses0 = random_layout(rng) if poses0 is None else poses0
    n = poses0.shape[0]
    discovery_steps = round(discovery_s / DT)
    trajectory = motion(poses0, discovery_steps + round(drive_s / DT), discovery_steps, rng)
    provider = make_provider(estimator, noise, n, detector)
    provider.reset(poses0, np.random.default_rng([seed, 1]))
    off = ~np.eye(n, dtype=bool)
    errors, known_count, samples, elapsed = [], 0, 0, 0.0
    for k, poses in enumerate(trajectory):
        odometry = np.column_stack([world_to_body(poses0, poses[:, :2]), wrap_angle(poses[:, 2] - poses0[:, 2])])
        start = time.perf_counter()
        provider.update(poses, odometry, k * DT)
        provider.estimates()
        elapsed += time.perf_counter() - start
        if k < discovery_steps:
            continue
        truth = world_to_body(poses0[:, None, :], poses[None, :, :2])  # (N, N, 2) j in F^i(0)
        err = np.linalg.norm(provider.initial_frame_positions() - truth, axis=-1)[off]
        known = np.isfinite(err)
        errors.append(err[known])
        known_count, samples = known_count + known.sum(), samples + known.size
    return {"errors": np.concatenate(errors), "known_fraction": known_count / samples,
            "ms_per_step": 1e3 * elapsed / len(trajectory)}


def summarise(estimator: str, noise: float, seeds: range, **kwargs) -> dict:
    trials = [run_trial(estimator, noise, s, **kwargs) for s in seeds]
    errors = np.concatenate([t["errors"] for t in trials])
    return {"estimator": estimator, "noise": noise, "seeds": len(seeds),
            "median": float(np.median(errors)) if errors.size else math.nan,
            "p90": float(np.percentile(errors, 90)) if errors.size else math.nan,
            "known_fraction": float(np.mean([t["known_fraction"] for t in trials])),
            "ms_per_step": float(np.mean([t["ms_per_step"] for t in trials]))}


def timing(steps: int = 600, repeats: int = 3) -> None:
    """ms per env step (provider update + estimates, camera model included) for the 5 robots of reference layout
    pos2 turning in place, then driving; default sensor noise (gaussian_relative 0.02). Best of ``repeats`` runs."""
    poses0 = reference_layout("pos2")
    trajectory = motion(poses0, steps, steps // 2, np.random.default_rng(0))
    odometry = [np.column_stack([world_to_body(poses0, p[:, :2]), wrap_angle(p[:, 2] - poses0[:, 2])])
                for p in trajectory]
    settings = [("seed", {}, {}), ("lsq", {}, {}), ("lsq", {}, {"share_estimators": False}),
                ("lsq", {"comm_delay_steps": 2, "comm_drop_rate": 0.1}, {})]
    for method, bus, extra in settings:
        best = math.inf
        for _ in range(repeats):
            provider = OnboardProvider(5, SensorConfig(), EstimatorConfig(method=method, **bus), **extra)
            provider.reset(poses0, np.random.default_rng(0))
            start = time.perf_counter()
            for k, poses in enumerate(trajectory):
                provider.update(poses, odometry[k], k * DT)
                provider.estimates()
            best = min(best, time.perf_counter() - start)
        print({"method": method, **bus, **extra, "ms_per_step": 1e3 * best / len(trajectory)}, flush=True)
    best = math.inf
    for _ in range(repeats):
        rng, start = np.random.default_rng(0), time.perf_counter()
        for poses in trajectory:
            detect_all(poses, SensorConfig(), rng)
        best = min(best, time.perf_counter() - start)
    print({"method": "detect_all alone", "ms_per_step": 1e3 * best / len(trajectory)}, flush=True)


def plot(rows: list[dict], path: Path) -> None:
    from minik_env.rendering import new_figure  # own Agg canvas: the process's matplotlib backend stays as it is

    fig = new_figure(figsize=(10, 4))
    axes = fig.subplots(1, 2, sharey=False)
    width = 0.8 / len(ESTIMATORS)
    for ax, stat in zip(axes, ("median", "p90")):
        for e, est in enumerate(ESTIMATORS):
            vals = [next(r[stat] for r in rows if r["estimator"] == est and r["noise"] == a) for a in NOISE_LEVELS]
            x = np.arange(len(NOISE_LEVELS)) + (e - (len(ESTIMATORS) - 1) / 2) * width
            ax.bar(x, np.maximum(vals, 1e-6), width, label=est)
        ax.set_xticks(np.arange(len(NOISE_LEVELS)), [f"+-{a:g} m" if a else "none" for a in NOISE_LEVELS])
        ax.set_yscale("log")
        ax.set_ylabel(f"{stat} completed-position error (m)")
        ax.set_xlabel(f"uniform position noise (heading noise {SensorConfig().heading_noise:g} rad throughout)")
        ax.grid(axis="y", alpha=0.3)
    axes[0].legend()
    fig.suptitle("3 robots: discovery (12 s) then driving (30 s); errors after discovery")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seeds", type=int, default=20)
    # out/, not docs/: the docs figure and data are regenerated on purpose, by passing their paths
    parser.add_argument("--out", type=Path, default=ROOT / "out/figures/data/estimator_noise.json")
    parser.add_argument("--plot", type=Path, default=ROOT / "out/figures/img/estimator_noise.png")
    parser.add_argument("--timing", action="store_true", help="only measure ms per env step for N = 5")
    args = parser.parse_args()
    if args.timing:
        timing()
        return
    rows, total, start = [], len(NOISE_LEVELS) * len(ESTIMATORS), time.perf_counter()
    for noise in NOISE_LEVELS:
        for est in ESTIMATORS:
            rows.append(summarise(est, noise, range(args.seeds)))
            print(f"[{len(rows)}/{total}] {time.perf_counter() - start:6.1f}s noise +-{noise:g} {est:14s} "
                  f"median {rows[-1]['median']:.4f} p90 {rows[-1]['p90']:.4f} "
                  f"known {rows[-1]['known_fraction']:.3f}", flush=True)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({"about": __doc__.split("\n\n")[0], "seeds": args.seeds, "dt": DT,
                                    "rows": rows}, indent=1) + "\n")
    plot(rows, args.plot)
    print(f"wrote {args.out} and {args.plot}")


if __name__ == "__main__":
    main()
