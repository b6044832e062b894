"""``minik train``: one PPO run from the command line (see :mod:`training.train`)."""

from __future__ import annotations

import argparse
import shlex
import sys


def _ints(text: str) -> tuple[int, ...]:
    try:
        values = tuple(int(x) for x in text.split(",") if x.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers, got {text!r}") from None
    if not values:
        raise argparse.ArgumentTypeError(f"expected at least one integer, got {text!r}")
    return values


def _range(text: str) -> tuple[float, float]:
    try:
        values = [float(x) for x in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected LOW[,HIGH], got {text!r}") from None
    if len(values) not in (1, 2):
        raise argparse.ArgumentTypeError(f"expected LOW[,HIGH], got {text!r}")
    return (values[0], values[-1])


def _bodies(text: str) -> tuple[tuple[float, float], ...]:
    try:
        pairs = tuple(tuple(float(x) for x in part.split(":")) for part in text.split(",") if part.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected RADIUS:COLLISION[,RADIUS:COLLISION], got {text!r}") from None
    if not pairs or any(len(p) != 2 for p in pairs):
        raise argparse.ArgumentTypeError(f"expected RADIUS:COLLISION[,RADIUS:COLLISION], got {text!r}")
    return pairs


def cmd_train(args: argparse.Namespace) -> int:
    try:
        from training.train import TrainConfig, train
        from training.vec_env import TaskDistribution
    except ImportError as exc:
        raise ValueError(f"minik train needs the rl extra (pip install -e '.[rl]'): {exc}") from None
    distribution = TaskDistribution(robots=args.robots, max_robots=args.max_robots, rho=args.rho, bodies=args.bodies,
                                    observation=args.sensor, noise=args.noise, episode_s=args.episode_s,
                                    curriculum_timesteps=args.curriculum, warmup=not args.no_warmup,
                                    proximity_penalty=args.proximity_penalty)
    config = TrainConfig(out=args.out, distribution=distribution, timesteps=args.timesteps, seed=args.seed,
                         copies=args.copies, subprocess=args.subprocess, workers=args.workers, sampler=args.sampler,
                         init_from=args.init_from, init_weights=args.init_weights, n_steps=args.n_steps,
                         batch_size=args.batch_size,
                         learning_rate=args.learning_rate, hidden=args.hidden, bc_episodes=args.bc_episodes,
                         bc_rounds=args.bc_rounds, eval_every=args.eval_every, eval_episodes=args.eval_episodes,
                         ent_coef=args.ent_coef, log_std_init=args.log_std_init, base=args.base,
                         base_mode=args.base_mode, residual_scale=args.residual_scale)
    command = "minik train " + " ".join(shlex.quote(a) for a in sys.argv[2:]) if sys.argv[1:2] == ["train"] else None
    train(config, resume=args.resume, command=command, log=lambda message: print(message, flush=True))
    return 0


def add_commands(subparsers) -> None:
    """Add ``train`` to the ``minik`` subcommands."""
    p = subparsers.add_parser("train", help="train a PPO policy (parameter sharing) on random feasible goals")
    p.add_argument("--robots", type=_ints, default=(3,), help="N of the env copies, e.g. 3 or 3,4,5 (default 3)")
    p.add_argument("--max-robots", type=int, help="observation slots (default: the largest N)")
    p.add_argument("--timesteps", type=int, default=1_000_000, help="robot-steps to train (default 1e6)")
    p.add_argument("--sensor", choices=["onboard", "oracle"], default="onboard", help="what the policy observes")
    p.add_argument("--noise", type=_range, default=(0.05, 0.05),
                   help="LOW[,HIGH] of the gaussian_relative level (oracle: oracle_noise, m); default 0.05")
    p.add_argument("--rho", type=_range, default=(3.0, 3.0), help="LOW[,HIGH] of rho in m (default 3)")
    p.add_argument("--bodies", type=_bodies, default=((0.21, 0.5),),
                   help="RADIUS:COLLISION pairs drawn per episode (default 0.21:0.5, the reference robots)")
    p.add_argument("--episode-s", type=float, default=120.0, help="episode limit in s, discovery included (120)")
    p.add_argument("--no-warmup", action="store_true",
                   help="on board: learning episodes start at the reset, without the discovery warm-up (the batched "
                        "sampler needs it; validation still runs discovery+ppo)")
    p.add_argument("--curriculum", type=int, default=0,
                   help="K: random starts grow from half to full spread over the first K timesteps (0: off)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", required=True, help="model folder (models/NAME); ppo:models/NAME loads it")
    p.add_argument("--init-from", help="warm start by DAgger from this teacher controller spec (e.g. planner)")
    p.add_argument("--init-weights", metavar="MODEL",
                   help="start the actor and the normaliser from this model folder (fine-tuning; same --hidden and "
                        "--base); not with --init-from")
    p.add_argument("--proximity-penalty", type=float, default=0.0,
                   help="reward weight of the closeness term (minik_env.reward: 0 at 0.1 m of clearance, 1 per pair "
                        "in contact, every step); default 0")
    p.add_argument("--base", help="a base controller the policy runs (e.g. law, planner); see --base-mode")
    p.add_argument("--base-mode", choices=["residual", "target"], default="residual",
                   help="residual: the network corrects the base's action; target: it reads the planner's target for "
                        "its robot and drives itself (a guided policy; --init-from planner warm-starts it)")
    p.add_argument("--residual-scale", type=float, default=1.0, help="scale of the correction (default 1)")
    p.add_argument("--bc-episodes", type=int, default=40, help="teacher episodes per DAgger round (default 40)")
    p.add_argument("--bc-rounds", type=int, default=3, help="DAgger rounds (default 3)")
    p.add_argument("--resume", action="store_true", help="continue the run in --out from its last checkpoint")
    p.add_argument("--copies", type=int, default=8, help="env copies (default 8)")
    p.add_argument("--sampler", choices=["env", "batched"], default="env",
                   help="env: one env per copy (MinikVecEnv, every distribution); batched: the copies stepped as "
                        "arrays (BatchedVecEnv, the same episodes at 12-16x the robot-steps/s; one N, rho, body and "
                        "noise, no curriculum, no --base, on board --no-warmup), split over --workers processes "
                        "(<= 32 copies each)")
    p.add_argument("--subprocess", action="store_true", help="env sampler: step the copies in worker processes")
    p.add_argument("--workers", type=int, default=2,
                   help="worker processes with --subprocess, or of the batched sampler (1: in-process); default 2")
    p.add_argument("--n-steps", type=int, default=None,
                   help="PPO rollout length per slot (default: 256 with the env sampler; with the batched one "
                        "6144 / (copies x N): 32 at 64 copies of 3 robots)")
    p.add_argument("--batch-size", type=int, default=1024)
    p.add_argument("--learning-rate", type=float, default=3e-4)
    p.add_argument("--ent-coef", type=float, default=0.0)
    p.add_argument("--log-std-init", type=float, default=-0.5)
    p.add_argument("--hidden", type=_ints, default=(128, 128), help="hidden layer widths (default 128,128)")
    p.add_argument("--eval-every", type=int, default=100_000, help="validation every K timesteps (default 1e5)")
    p.add_argument("--eval-episodes", type=int, default=12, help="validation episodes (default 12)")
    p.set_defaults(func=cmd_train)
