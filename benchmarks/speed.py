"""Speed of the env beside its peers, its scaling with N, and the training sampler (wall clock, medians).

Usage::

    pip install -e ".[rl,bench]"          # the peers (mpe2, vmas) are the bench extra, never runtime dependencies
    python benchmarks/speed.py [--steps 500] [--repeats 5] [--sizes 5,10,20,50,100] [--json docs/data/speed.json]
                               [--plot docs/img/speed_scaling.png]
                               [--skip peers,scaling,sampler,distribution,image,goals,planning]

Six parts (the third in two: sampler and distribution), in one process and one sitting:

1. **peers** (random actions, N = 5): minik on-board (the default) and oracle, the batched env
   (:mod:`minik_env.batch`, 8 and 32 copies on board, 32 with oracle observations: env-steps/s counts every copy's
   step, as VMAS's vectorised envs do), the SB3 slots over the batch (:class:`training.vec_env.BatchedVecEnv`, 64
   copies in 2 worker processes: the sampler of ``minik train --sampler batched``, timed here beside VMAS rather than
   only in the sampler part, whose machine load may differ), ``mpe2`` ``simple_spread_v4``
   (continuous actions, N = 5) and VMAS ``navigation`` (5 agents, CPU, 1 and 32 vectorised envs). Repetitions are
   interleaved (one of each, then again), so that every peer sees the same machine load; the table gives the median
   env-steps/s and robot-steps/s (env-steps/s x agents; VMAS: x envs too) and the ratio of minik's to each peer's.
   Actions are drawn before the timing.
2. **scaling** (on-board, random actions on ``tasks.path(N)`` from the env's random starts): the median per env step
   of its parts -- physics (``World.step``), sensing (the camera model), estimation (message bus, frame estimators
   and the positions they give, whoever asks first), observations (estimates placed in the body frames and the
   observation vectors) and the rest of ``step`` (reward, infos, odometry) -- and the median per robot of one
   controller call of the law and of the planner (one instance per robot, its radio included; the median leaves out
   the planner's rare planning steps; the planner up to N = 20 only: beyond, one plan takes minutes).
3. **sampler**: robot-steps/s of the SB3 adapters, N = 5 on-board, random actions, after a reset: the training
   sampler :class:`training.vec_env.MinikVecEnv` (the discovery warm-up of a reset is not timed) with 1, 4 and 16
   env copies, in-process and in 2 worker processes, and the batched one, :class:`training.vec_env.BatchedVecEnv`
   (``tasks.path(5)``), with 32 copies in-process and 32 and 64 copies in 2 worker processes.
   **distribution** (the same timer): the samplers of ``minik train`` on the default task distribution (N = 3,
   random goals, on board without the warm-up, ``TaskDistribution(warmup=False)``): ``MinikVecEnv`` with 16 copies
   in 2 worker processes (``--sampler env``) and :meth:`training.vec_env.BatchedVecEnv.from_distribution` with 32
   copies in-process and 64 in 2 worker processes (``--sampler batched``).
4. **image**: frames per second of the image pipeline (render + ArUco detection + pose) per robot camera at N = 5.
5. **goals**: seconds per goal of ``tasks.random_feasible(N, 3.0, seed)`` at N = 20, 50, 100 (seeds 0-4), plain
   and connected.
6. **planning**: seconds per plan of the planner's target search (:func:`controllers.planner.plan_targets`) at
   N = 5, 6, 10, 15, 20: goals ``random_feasible(N, 3.0, s)``, starts uniform in a square of side ``3 sqrt(N)``
   (seed s), s = 0, 1, 2; with the local search's screening (the default) and without it (``screen_keep=None``:
   every neighbour descended in full; N <= 6 search exhaustively either way), and the travel of each plan; then
   the default search on the goals and seeds of the ``random-20`` suite, from the env's random starts of those
   seeds (what the suite's episodes plan from) and from starts uniform in the whole arena: median and longest plan
   of each.

Figures depend on the machine and its load: they are printed with the machine they came from.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import minik_env  # noqa: E402
from controllers import make_controller  # noqa: E402
from controllers.base import receive_messages, send_messages  # noqa: E402
from minik_env import tasks  # noqa: E402

PEER_N = 5
BATCH_COPIES = (8, 32)  # copies of the batched env in the peers table
SLOTS_COPIES = 64  # copies of the SB3 slots over the batch in the peers table (in 2 worker processes)
PLANNER_MAX_N = 20  # the scaling table times the planner up to this N


# --- 1. peers -----------------------------------------------------------------------------------------------------
def parallel_runner(env, actions: list[dict]):
    """A callable that steps the PettingZoo ParallelEnv ``env`` through ``actions`` (one dict per step, resetting
    where an episode ends) and returns the seconds taken."""
    def run() -> float:
        start = time.perf_counter()
        for step_actions in actions:
            if not env.agents:
                env.reset()
            env.step(step_actions)
        return time.perf_counter() - start
    return run


def stepping_runner(step, actions):
    """A callable that calls ``step`` on each of ``actions`` in turn and returns the seconds taken."""
    def run() -> float:
        start = time.perf_counter()
        for step_actions in actions:
            step(step_actions)
        return time.perf_counter() - start
    return run


def minik_runner(observation: str, steps: int):
    """minik (N = 5, ``tasks.path(5)``, random starts) under random actions: (run, agents, envs)."""
    env = minik_env.parallel_env(tasks.path(PEER_N), 3.0, observation=observation, max_steps=10**7)
    rng = np.random.default_rng(0)
    actions = [{a: rng.uniform(-1, 1, 2).astype(np.float32) for a in env.possible_agents} for _ in range(steps)]
    env.reset(seed=0)
    return parallel_runner(env, actions), PEER_N, 1


def batched_runner(copies: int, steps: int, observation: str = "onboard"):
    """minik batched (:mod:`minik_env.batch`, ``copies`` copies of N = 5 on ``tasks.path(5)``, random starts) under
    random actions: (run, agents, envs)."""
    from minik_env.batch import batched_env

    env = batched_env(tasks.path(PEER_N), 3.0, num_envs=copies, max_steps=10**7, observation=observation)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, (steps, copies, PEER_N, 2)).astype(np.float32)
    return stepping_runner(env.step, actions), PEER_N, copies


def mpe2_runner(steps: int):
    """``mpe2`` ``simple_spread_v4`` (N = 5, continuous actions) under random actions: (run, agents, envs)."""
    from mpe2 import simple_spread_v4

    env = simple_spread_v4.parallel_env(N=PEER_N, continuous_actions=True, max_cycles=10**7)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    shape = env.action_space(env.possible_agents[0]).shape
    actions = [{a: rng.uniform(0, 1, shape).astype(np.float32) for a in env.possible_agents} for _ in range(steps)]
    return parallel_runner(env, actions), PEER_N, 1


def vmas_runner(num_envs: int, steps: int):
    import torch
    import vmas

    env = vmas.make_env("navigation", num_envs=num_envs, device="cpu", continuous_actions=True, seed=0,
                        n_agents=PEER_N)
    env.reset()
    generator = torch.Generator().manual_seed(0)
    actions = [[torch.rand(num_envs, 2, generator=generator) * 2 - 1 for _ in range(PEER_N)] for _ in range(steps)]
    return stepping_runner(env.step, actions), PEER_N, num_envs


def slots_runner(copies: int, workers: int, steps: int):
    """The SB3 slots over the batch (:class:`training.vec_env.BatchedVecEnv`, ``copies`` copies of N = 5 on
    ``tasks.path(5)`` over ``workers`` worker processes) under random actions: (run, agents, envs). The workers live
    until the process ends."""
    from training.vec_env import BatchedVecEnv

    venv = BatchedVecEnv(minik_env.Task(tasks.path(PEER_N), 3.0), minik_env.EnvConfig(), copies=copies,
                         workers=workers)
    venv.seed(0)
    venv.reset()
    actions = np.random.default_rng(0).uniform(-1, 1, (steps, venv.num_envs, 2)).astype(np.float32)
    return stepping_runner(venv.step, actions), PEER_N, copies


def bench_peers(steps: int, repeats: int) -> list[dict]:
    entries = {"minik on-board (N = 5)": lambda: minik_runner("onboard", steps),
               "minik oracle (N = 5)": lambda: minik_runner("oracle", steps),
               **{f"minik on-board batched (N = 5, {k} copies)": (lambda k=k: batched_runner(k, steps))
                  for k in BATCH_COPIES},
               f"minik oracle batched (N = 5, {BATCH_COPIES[-1]} copies)": lambda: batched_runner(
                   BATCH_COPIES[-1], steps, "oracle"),
               f"minik SB3 slots over the batch (N = 5, {SLOTS_COPIES} copies, 2 workers)": lambda: slots_runner(
                   SLOTS_COPIES, 2, steps),
               "mpe2 simple_spread_v4 (N = 5, continuous)": lambda: mpe2_runner(steps),
               "VMAS navigation (5 agents, CPU, 1 env)": lambda: vmas_runner(1, steps),
               "VMAS navigation (5 agents, CPU, 32 envs)": lambda: vmas_runner(32, steps)}
    runners, rows = {}, []
    for name, make in entries.items():
        try:
            runners[name] = make()
        except ImportError as exc:
            rows.append({"name": name, "missing": f"not installed ({exc.name}): pip install -e '.[bench]'"})
    times: dict[str, list[float]] = {name: [] for name in runners}
    for run, _, _ in runners.values():
        run()  # warm-up (imports, caches, first resets)
    for _ in range(repeats):
        for name, (run, _, _) in runners.items():
            times[name].append(run())
    for name, (_, agents, envs) in runners.items():
        seconds = statistics.median(times[name])
        env_rate = steps * envs / seconds
        rows.append({"name": name, "env_steps_per_s": env_rate, "robot_steps_per_s": env_rate * agents,
                     "ms_per_step": 1e3 * seconds / steps})
    return rows


# --- 2. scaling ---------------------------------------------------------------------------------------------------
class Timer:
    """Accumulates the wall time of wrapped callables under named parts, exclusive: a wrapped call made inside
    another counts to its own part only."""

    def __init__(self) -> None:
        self.parts: dict[str, float] = {}
        self._inner: list[float] = []  # per open call: time spent in wrapped calls inside it

    def wrap(self, part: str, function):
        def timed(*args, **kwargs):
            start = time.perf_counter()
            self._inner.append(0.0)
            try:
                return function(*args, **kwargs)
            finally:
                elapsed = time.perf_counter() - start
                inner = self._inner.pop()
                self.parts[part] = self.parts.get(part, 0.0) + elapsed - inner
                if self._inner:
                    self._inner[-1] += elapsed
        return timed


def step_parts(n: int, steps: int) -> dict[str, float]:
    """Median seconds per env step of each part, on-board, random actions, N robots (see the module card)."""
    env = minik_env.parallel_env(tasks.path(n), 3.0, max_steps=10**7)
    env.reset(seed=0)
    timer = Timer()
    provider = env.provider
    env.world.step = timer.wrap("physics", env.world.step)
    provider._detector = timer.wrap("sensing", provider._detector)
    provider._bus.post = timer.wrap("estimation", provider._bus.post)
    provider._bus.deliver = timer.wrap("estimation", provider._bus.deliver)
    for estimator in provider._estimators:  # the message path, and the array path of a perfect bus
        estimator.update = timer.wrap("estimation", estimator.update)
        estimator.update_perfect = timer.wrap("estimation", estimator.update_perfect)
    provider._positions = timer.wrap("estimation", provider._positions)  # the chains' solve, cached per step
    provider.estimates = timer.wrap("observations", provider.estimates)
    env._observations = timer.wrap("observations", env._observations)
    rng = np.random.default_rng(0)
    per_step: dict[str, list[float]] = {}
    for _ in range(steps):
        timer.parts = {}
        actions = {a: rng.uniform(-1, 1, 2).astype(np.float32) for a in env.agents}
        start = time.perf_counter()
        env.step(actions)
        total = time.perf_counter() - start
        parts = dict(timer.parts)
        parts["rest of step"] = total - sum(parts.values())
        parts["total"] = total
        for key, value in parts.items():
            per_step.setdefault(key, []).append(value)
    return {key: statistics.median(values) for key, values in per_step.items()}


def controller_cost(spec: str, n: int, steps: int) -> float:
    """Median seconds per robot of one controller call (all robots, radio included), on-board observations."""
    env = minik_env.parallel_env(tasks.path(n), 3.0, max_steps=10**7)
    obs, _ = env.reset(seed=0)
    controller = make_controller(spec)
    controller.reset(env.team_spec())
    costs = []
    for _ in range(steps):
        start = time.perf_counter()
        actions = controller(obs)
        send_messages(controller, env.comm)
        costs.append(time.perf_counter() - start)
        obs, _, _, _, infos = env.step(actions)
        start = time.perf_counter()
        receive_messages(controller, infos)
        costs[-1] += time.perf_counter() - start
        if not env.agents:
            break
    return statistics.median(costs) / n


def bench_scaling(sizes: list[int], steps: int) -> list[dict]:
    rows = []
    for n in sizes:
        parts = step_parts(n, steps)
        row = {"n": n, **{f"{k}_ms": 1e3 * v for k, v in parts.items()}}
        for spec in ("discovery+law", "discovery+planner"):
            if spec.endswith("planner") and n > PLANNER_MAX_N:  # one plan of its local search takes minutes there
                row[f"{spec}_ms_per_robot"] = None
                continue
            row[f"{spec}_ms_per_robot"] = 1e3 * controller_cost(spec, n, min(steps, 300))
        rows.append(row)
        print(f"  N = {n}: {row['total_ms']:.2f} ms per step", file=sys.stderr, flush=True)
    return rows


# --- 3. sampler ---------------------------------------------------------------------------------------------------
def bench_sampler(steps: int, repeats: int) -> list[dict]:
    from training.vec_env import BatchedVecEnv, MinikVecEnv, TaskDistribution

    distribution = TaskDistribution(robots=(5,), episode_s=10**5)  # no episode ends inside the timing
    task = minik_env.Task(tasks.path(PEER_N), 3.0)
    batch_config = minik_env.EnvConfig(max_steps=10**7)
    samplers = [("MinikVecEnv", copies, subprocess, lambda c=copies, s=subprocess: MinikVecEnv(
        distribution, copies=c, subprocess=s, workers=2)) for subprocess in (False, True) for copies in (1, 4, 16)]
    samplers += [("BatchedVecEnv", copies, workers > 1, lambda c=copies, w=workers: BatchedVecEnv(
        task, batch_config, copies=c, workers=w)) for copies, workers in ((32, 1), (32, 2), (64, 2))]
    return time_samplers(samplers, steps, repeats)


def bench_distribution_sampler(steps: int, repeats: int) -> list[dict]:
    """The samplers of ``minik train`` on the default N = 3 distribution, on board without the warm-up (what
    ``--sampler batched`` runs): ``MinikVecEnv`` (``--sampler env``) and ``BatchedVecEnv.from_distribution``."""
    from training.vec_env import BatchedVecEnv, MinikVecEnv, TaskDistribution

    distribution = TaskDistribution(warmup=False)  # the default task distribution (N = 3), episodes of 120 s
    samplers = [("MinikVecEnv", 16, True, lambda: MinikVecEnv(distribution, copies=16, subprocess=True, workers=2))]
    samplers += [("BatchedVecEnv", copies, workers > 1, lambda c=copies, w=workers: BatchedVecEnv.from_distribution(
        distribution, copies=c, workers=w)) for copies, workers in ((32, 1), (64, 2))]
    return time_samplers(samplers, steps, repeats)


def time_samplers(samplers: list[tuple], steps: int, repeats: int) -> list[dict]:
    """Median robot-steps/s of ``steps`` random-action steps after a seeded reset, per ``(name, copies, subprocess,
    make)``."""
    rows = []
    for name, copies, subprocess, make in samplers:
        venv = make()
        venv.seed(0)
        venv.reset()
        rng = np.random.default_rng(0)
        actions = [rng.uniform(-1, 1, (venv.num_envs, 2)).astype(np.float32) for _ in range(steps)]
        samples = []
        for _ in range(repeats):
            start = time.perf_counter()
            for step in range(steps):
                venv.step(actions[step])
            samples.append(time.perf_counter() - start)
        venv.close()
        seconds = statistics.median(samples)
        rows.append({"sampler": name, "copies": copies, "subprocess": subprocess,
                     "robot_steps_per_s": steps * venv.num_envs / seconds, "env_steps_per_s": steps * copies / seconds})
        print(f"  {name} {copies} copies{' (2 workers)' if subprocess else ''}: "
              f"{rows[-1]['robot_steps_per_s']:.0f} robot-steps/s", file=sys.stderr, flush=True)
    return rows


# --- 4. image pipeline --------------------------------------------------------------------------------------------
def bench_image(steps: int) -> float:
    """Frames per second per robot camera (the env's image sensor, N = 5, random actions)."""
    env = minik_env.parallel_env(tasks.path(PEER_N), 3.0, sensor="aruco_image", max_steps=10**7)
    env.reset(seed=0)
    timer = Timer()
    env.provider._detector = timer.wrap("sensing", env.provider._detector)
    rng = np.random.default_rng(0)
    for _ in range(steps):
        env.step({a: rng.uniform(-1, 1, 2).astype(np.float32) for a in env.agents})
    return steps * PEER_N / timer.parts["sensing"]


# --- 5. goals ------------------------------------------------------------------------------------------------------
def bench_goals(sizes=(20, 50, 100), seeds=range(5)) -> list[dict]:
    """Seconds per goal of ``tasks.random_feasible(N, 3.0, seed)``, plain and ``connected=True``: median and
    longest over the seeds."""
    rows = []
    for n in sizes:
        for connected in (False, True):
            seconds = []
            for seed in seeds:
                began = time.perf_counter()
                tasks.random_feasible(n, 3.0, seed, connected=connected)
                seconds.append(time.perf_counter() - began)
            rows.append({"n": n, "connected": connected, "median_s": statistics.median(seconds),
                         "max_s": max(seconds)})
    return rows


# --- 6. planning ---------------------------------------------------------------------------------------------------
def bench_planning(sizes=(5, 6, 10, 15, 20), seeds=(0, 1, 2)) -> list[dict]:
    from controllers.planner import PlanConfig, plan_targets

    rows = []
    for n in sizes:
        for seed in seeds:
            A, _ = tasks.random_feasible(n, 3.0, seed)
            start = np.random.default_rng(seed).uniform(0.0, 3.0 * np.sqrt(n), (n, 2))
            row = {"n": n, "seed": seed}
            for name, config in (("screened", PlanConfig()), ("full", PlanConfig(screen_keep=None))):
                began = time.perf_counter()
                plan = plan_targets(A, start, 3.0, 0.5, config)
                row[name] = {"s": time.perf_counter() - began, "travel": plan.travel, "violation": plan.violation}
            rows.append(row)
            print(f"  plan N = {n}, seed {seed}: {row['screened']['s']:.2f} s screened, {row['full']['s']:.2f} s "
                  f"full", file=sys.stderr, flush=True)
    return rows


def bench_suite_plans(suite: str = "random-20", starts: str = "arena") -> dict:
    """Seconds per default plan on ``suite``'s goals and seeds: from the starts its episodes begin at (``"env"``: the
    env's random starts of ``reset(seed)``, where the first plan of an episode is made after the discovery turn), or
    from starts uniform in the env's whole arena (``"arena"``, seeded likewise)."""
    from controllers.planner import plan_targets
    from evaluation.suite import load_suite

    loaded = load_suite(suite)
    xmin, xmax, ymin, ymax = minik_env.EnvConfig().arena
    seconds, violations = [], []
    for task in loaded.tasks:
        for seed in loaded.seeds:
            if starts == "env":
                env = minik_env.parallel_env(task.task.A, task.task.rho, task.task.collision_distance,
                                             observation="oracle")
                env.reset(seed=seed)
                start = env.unwrapped.world.poses[:, :2]
            else:
                start = np.random.default_rng(seed).uniform([xmin, ymin], [xmax, ymax], (task.task.n, 2))
            began = time.perf_counter()
            plan = plan_targets(task.task.A, start, task.task.rho, task.task.collision_distance)
            seconds.append(time.perf_counter() - began)
            violations.append(plan.violation)
    return {"suite": suite, "starts": starts, "plans": len(seconds), "median_s": statistics.median(seconds),
            "max_s": max(seconds), "violation_min": min(violations), "violation_max": max(violations)}


# --- report -------------------------------------------------------------------------------------------------------
def machine() -> str:
    import torch

    return (f"{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}, "
            f"numpy {np.__version__}, torch {torch.__version__}")


def print_peers(rows: list[dict]) -> None:
    batched = f"minik on-board batched (N = 5, {BATCH_COPIES[-1]} copies)"
    print(f"| env | env-steps/s | robot-steps/s | ms per step | on-board minik / this | on-board batched "
          f"({BATCH_COPIES[-1]} copies) / this | oracle minik / this |")
    print("|---|---|---|---|---|---|---|")
    ours = {r["name"]: r for r in rows if "env_steps_per_s" in r}
    mine = [ours.get(name) for name in ("minik on-board (N = 5)", batched, "minik oracle (N = 5)")]
    for r in rows:
        if "missing" in r:
            print(f"| {r['name']} | {r['missing']} | | | | | |")
            continue
        ratio = [f"{m['env_steps_per_s'] / r['env_steps_per_s']:.2f}" if m else "" for m in mine]
        print(f"| {r['name']} | {r['env_steps_per_s']:,.0f} | {r['robot_steps_per_s']:,.0f} | {r['ms_per_step']:.3f} "
              f"| {' | '.join(ratio)} |")


def print_scaling(rows: list[dict]) -> None:
    parts = ["physics", "sensing", "estimation", "observations", "rest of step", "total"]
    print("| N | " + " | ".join(f"{p} [ms]" for p in parts) + " | law [ms/robot] | planner [ms/robot] |")
    print("|---" * (len(parts) + 3) + "|")
    for r in rows:
        cells = [f"{r.get(p + '_ms', 0.0):.3f}" for p in parts]
        planner = r["discovery+planner_ms_per_robot"]
        print(f"| {r['n']} | " + " | ".join(cells) + f" | {r['discovery+law_ms_per_robot']:.3f} | "
              f"{'-' if planner is None else format(planner, '.3f')} |")


def plot_scaling(rows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = np.array([r["n"] for r in rows])
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    for part in ("physics", "sensing", "estimation", "observations", "rest of step", "total"):
        ax.loglog(n, [r.get(part + "_ms", np.nan) for r in rows], "o-", label=part, lw=2.5 if part == "total" else 1)
    ax.loglog(n, rows[0]["total_ms"] * (n / n[0]) ** 2, "k:", label=f"O(N^2) from N = {n[0]}")
    ax.set_xlabel("robots N")
    ax.set_ylabel("median ms per env step (on-board)")
    ax.legend(fontsize=8)
    ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)


def print_samplers(rows: list[dict]) -> None:
    print("| sampler | copies | processes | robot-steps/s | env-steps/s |\n|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['sampler']} | {r['copies']} | {'2 workers' if r['subprocess'] else 'in-process'} | "
              f"{r['robot_steps_per_s']:,.0f} | {r['env_steps_per_s']:,.0f} |")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=500, help="env steps per repetition (default 500)")
    parser.add_argument("--repeats", type=int, default=5, help="repetitions; the median is reported (default 5)")
    parser.add_argument("--sizes", default="5,10,20,50,100", help="N of the scaling table (default 5,10,20,50,100)")
    parser.add_argument("--skip", default="",
                        help="parts to skip, comma-separated: peers,scaling,sampler,distribution,image,goals,planning")
    parser.add_argument("--json", type=Path, help="write every figure to this JSON file")
    parser.add_argument("--plot", type=Path, help="write the scaling plot to this PNG")
    args = parser.parse_args()
    skip = {s for s in args.skip.split(",") if s}
    unknown = skip - {"peers", "scaling", "sampler", "distribution", "image", "goals", "planning"}
    if unknown or args.steps < 1 or args.repeats < 1:
        parser.error(f"unknown --skip parts {sorted(unknown)}" if unknown else "--steps and --repeats must be >= 1")
    try:
        sizes = [int(x) for x in args.sizes.split(",") if x.strip()]
    except ValueError:
        parser.error(f"--sizes must be comma-separated integers, got {args.sizes!r}")
    if not sizes or min(sizes) < 2:
        parser.error("--sizes must be integers >= 2")
    result = {"machine": machine(), "steps": args.steps, "repeats": args.repeats}
    print(f"machine: {result['machine']}; median of {args.repeats} repetitions of {args.steps} steps")
    if "peers" not in skip:
        result["peers"] = bench_peers(args.steps, args.repeats)
        print_peers(result["peers"])
    if "scaling" not in skip:
        result["scaling"] = bench_scaling(sizes, args.steps)
        print_scaling(result["scaling"])
        if args.plot:
            plot_scaling(result["scaling"], args.plot)
    if "sampler" not in skip:
        result["sampler"] = bench_sampler(max(50, args.steps // 5), args.repeats)
        print_samplers(result["sampler"])
    if "distribution" not in skip:
        result["distribution_sampler"] = bench_distribution_sampler(max(50, args.steps // 5), args.repeats)
        print_samplers(result["distribution_sampler"])
    if "image" not in skip:
        result["image_fps_per_camera"] = bench_image(max(20, args.steps // 10))
        print(f"image pipeline: {result['image_fps_per_camera']:.1f} frames/s per robot camera (N = 5)")
    if "goals" not in skip:
        result["goals"] = bench_goals()
        for r in result["goals"]:
            print(f"random_feasible({r['n']}, 3.0{', connected=True' if r['connected'] else ''}): median "
                  f"{r['median_s']:.3f} s, longest {r['max_s']:.3f} s (5 seeds)")
    if "planning" not in skip:
        result["planning"] = bench_planning()
        print("| N | seed | plan, screened [s] | plan, every neighbour in full [s] | travel screened / full [m^2] | "
              "violation screened / full [m] |\n|---|---|---|---|---|---|")
        for r in result["planning"]:
            a, b = r["screened"], r["full"]
            print(f"| {r['n']} | {r['seed']} | {a['s']:.2f} | {b['s']:.2f} | {a['travel']:.1f} / {b['travel']:.1f} | "
                  f"{a['violation']:.4f} / {b['violation']:.4f} |")
        result["suite_plans"] = [bench_suite_plans(starts=starts) for starts in ("env", "arena")]
        for plans in result["suite_plans"]:
            where = {"env": "the env's random starts", "arena": "starts uniform in the arena"}[plans["starts"]]
            print(f"{plans['plans']} plans on {plans['suite']}'s goals from {where}: median {plans['median_s']:.2f} s, "
                  f"longest {plans['max_s']:.2f} s, violation {plans['violation_min']:.3f} to "
                  f"{plans['violation_max']:.3f} m")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(result, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
