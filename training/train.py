"""One path from a config to a trained policy: PPO (stable-baselines3) with parameter sharing, optionally warm-started
by behaviour cloning (DAgger) from a teacher controller.

``train(TrainConfig(...))`` (or ``minik train ...``) does, in order:

1. build the sampler, ``sampler="env"``: :class:`training.vec_env.MinikVecEnv` (every robot of ``copies`` env
   copies is one slot), or ``sampler="batched"``: :meth:`training.vec_env.BatchedVecEnv.from_distribution` (the same
   slots and episodes, the copies stepped as arrays split over ``workers`` processes, 1: in-process; for the
   distributions it can run: one N, rho, body and noise level, no curriculum, no base, on board no warm-up; anything
   else is refused when the config is made), wrapped in SB3's ``VecNormalize`` (observation and reward
   normalisation); validation, checkpoints and the model do not depend on the sampler;
2. with ``base`` (a controller spec), every robot also runs its own instance of that controller: ``base_mode``
   ``residual`` feeds the network its action and sends ``clip(base + scale * action)``; ``target`` feeds it the
   planner's intent (its target for the robot) and sends the network's action (a guided policy, whose teacher,
   when ``init_from`` names the same spec, is the base itself);
3. with ``init_from`` (a teacher spec such as ``planner``): collect ``bc_episodes`` teacher episodes, then
   ``bc_rounds - 1`` DAgger rounds in which the learner drives with probability ``1 - beta`` per step while the
   teacher labels every step (beta halves each round), fitting the actor's mean action to the teacher's actions by
   mean squared error after each round; the observation normaliser starts from the collected data; or, with
   ``init_weights`` (a model folder of the same architecture and base), start the actor and the normaliser from that
   model (fine-tuning, e.g. with another reward such as ``distribution.proximity_penalty``);
4. PPO for ``timesteps`` robot-steps (SB3 counts one step of one slot as one timestep; env-steps = timesteps /
   slots); with a warm start, the actor is frozen for the first ``critic_warmup`` rollouts so that the value function
   learns the teacher's returns before the policy gradient moves the actor;
5. with a curriculum (``distribution.curriculum_timesteps``), the adapter's progress is set at every rollout;
6. every ``eval_every`` timesteps: the deterministic policy runs the fixed validation episodes (``eval_episodes``
   goals and starts drawn from the task distribution with ``eval_seed``, never the benchmark suites) through the
   benchmark's own episode runner as ``discovery+ppo``; the best validation success (ties: fewer contacts per
   episode, then lower mean time) is written as the model (``config.json`` + ``policy.safetensors``, what
   ``ppo:OUT`` loads), the curve goes to ``progress.csv`` and TensorBoard (``OUT/tb``), and ``checkpoints/`` gets
   the SB3 state for ``--resume``.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from controllers.base import Team
from controllers.discovery import Discovery
from controllers.ppo import BASE_MODES, LoadedModel, PolicyNetwork, PPOController, load_model, save_model
from training.vec_env import Base, BatchedVecEnv, EpisodeCopy, MinikVecEnv, TaskDistribution

CHECKPOINTS = "checkpoints"
SAMPLERS = ("env", "batched")
# PPO's rollout when n_steps is not given: 256 steps per slot on the env sampler (6,144 samples a rollout at its 8
# copies of 3 robots); on the batched sampler, whose copies are many, the steps per slot that give ROLLOUT_SAMPLES
# (32 at 64 copies of 3). With 256 steps per slot those 192 slots gather 49,152 samples a rollout, 8x fewer updates
# for the same timesteps: on random-3 that policy realized 18/25, the one with 32 steps 22/25 (learning.md)
ENV_ROLLOUT_STEPS = 256
ROLLOUT_SAMPLES = 6144
PROGRESS_FIELDS = ["timesteps", "env_steps", "wall_s", "success", "episodes", "mean_time_s", "collisions_per_episode",
                   "best"]


@dataclass(frozen=True)
class TrainConfig:
    """Every setting of a training run (all of it goes into ``config.json``)."""

    out: str = "models/ppo"
    distribution: TaskDistribution = field(default_factory=TaskDistribution)
    timesteps: int = 1_000_000  # robot-steps
    seed: int = 0
    copies: int = 8
    subprocess: bool = False
    workers: int = 2
    sampler: str = "env"  # "env": MinikVecEnv; "batched": BatchedVecEnv over the distribution (copies over workers)
    # PPO (stable-baselines3)
    learning_rate: float = 3e-4
    # per slot and rollout; None: the sampler's default (default_rollout_steps), resolved once when the config is
    # made (dataclasses.replace keeps it: pass n_steps=None with a new sampler or copies to derive it again)
    n_steps: int | None = None
    batch_size: int = 1024
    n_epochs: int = 5
    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip_range: float = 0.2
    ent_coef: float = 0.0
    vf_coef: float = 0.5
    max_grad_norm: float = 0.5
    target_kl: float | None = 0.03
    hidden: tuple[int, ...] = (128, 128)
    activation: str = "tanh"
    log_std_init: float = -0.5
    # a base controller the policy runs (None: the network acts alone); base_mode "residual": the network corrects
    # its action; "target": the network reads the planner's intent (its target) and acts alone (a guided policy)
    base: str | None = None
    base_mode: str = "residual"
    residual_scale: float = 1.0
    # warm start
    init_from: str | None = None  # teacher controller spec (planner, law, ...)
    init_weights: str | None = None  # a model folder whose actor and normaliser the run starts from (fine-tuning)
    bc_episodes: int = 40
    bc_rounds: int = 3
    bc_epochs: int = 40
    bc_learning_rate: float = 1e-3
    bc_log_std: float = -1.2
    critic_warmup: int = 3  # rollouts with the actor frozen after a warm start
    # validation and checkpoints
    eval_every: int = 100_000
    eval_episodes: int = 12
    eval_seed: int = 10_000

    def __post_init__(self) -> None:
        if self.sampler not in SAMPLERS:
            raise ValueError(f"sampler must be one of {SAMPLERS}, got {self.sampler!r}")
        positive_ints = ("timesteps", "copies", "workers", "n_steps", "batch_size", "n_epochs", "bc_episodes",
                         "bc_rounds", "bc_epochs", "eval_every", "eval_episodes")
        for name in positive_ints:
            if name == "n_steps" and self.n_steps is None:  # derived from the copies, checked just before
                object.__setattr__(self, "n_steps", self.default_rollout_steps())
            value = getattr(self, name)
            if not (type(value) is int and value >= 1):
                raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
        if self.timesteps > 10**10 or self.copies > 1024 or self.eval_episodes > 10_000:
            raise ValueError("timesteps <= 1e10, copies <= 1024 and eval_episodes <= 10000")
        for name in ("learning_rate", "bc_learning_rate", "clip_range", "max_grad_norm"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and not isinstance(value, bool) and 0 < value < math.inf):
                raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
        for name in ("gamma", "gae_lambda"):
            if not 0 < getattr(self, name) <= 1:
                raise ValueError(f"{name} must be in (0, 1], got {getattr(self, name)!r}")
        if not self.hidden or not all(type(h) is int and 1 <= h <= 4096 for h in self.hidden):
            raise ValueError(f"hidden must be layer widths in [1, 4096], got {self.hidden!r}")
        if self.activation not in ("tanh", "relu"):
            raise ValueError(f"activation must be 'tanh' or 'relu', got {self.activation!r}")
        if type(self.critic_warmup) is not int or self.critic_warmup < 0:
            raise ValueError(f"critic_warmup must be an integer >= 0, got {self.critic_warmup!r}")
        if self.init_from is not None:
            from controllers import make_controller

            make_controller(self.init_from)  # a bad teacher spec fails here, before anything runs
        if self.init_weights is not None:
            self.check_init_weights()
        if self.sampler == "batched":
            if self.subprocess:
                raise ValueError("the batched sampler splits its copies over workers processes itself (workers=1: "
                                 "in-process); subprocess is the env sampler's option: drop it")
            BatchedVecEnv.check_distribution(self.distribution, self.base_policy)
            BatchedVecEnv.check_split(self.copies, self.workers)
        if self.base is not None:
            if self.init_from is not None and self.base_mode == "residual":
                raise ValueError("a residual policy (base) starts at its base's behaviour: init_from does not apply")
            Base(self.base, self.base_mode, self.residual_scale)  # checks the spec, the mode and the scale

    def check_init_weights(self) -> LoadedModel:
        """The ``init_weights`` model, refused unless its network and base are what this run trains."""
        if self.init_from is not None:
            raise ValueError("init_weights and init_from both start the actor: give one")
        model = load_model(self.init_weights)
        network = model.network
        hidden = tuple(len(bias) for _, bias in network.layers[:-1])
        found = (len(network.obs_mean), hidden, network.activation, model.base, model.base_mode)
        wanted = (self.feature_size, self.hidden, self.activation, self.base, self.base_mode)
        if found != wanted:
            raise ValueError(f"init_weights {self.init_weights!r}: (input size, hidden, activation, base, base mode) "
                             f"is {found}, this run trains {wanted}")
        return model

    @property
    def warm(self) -> bool:
        """The actor starts from a teacher or from a model (the critic warm-up applies)."""
        return self.init_from is not None or self.init_weights is not None

    @property
    def base_policy(self) -> Base | None:
        return None if self.base is None else Base(self.base, self.base_mode, self.residual_scale)

    @property
    def feature_size(self) -> int:
        """The network's input size: the observation features, plus what it reads from its base."""
        return self.distribution.feature_size + (0 if self.base is None else BASE_MODES[self.base_mode])

    def default_rollout_steps(self) -> int:
        """PPO's steps per slot when ``n_steps`` is not given: ``ENV_ROLLOUT_STEPS`` on the env sampler; on the
        batched one (one N), ``ROLLOUT_SAMPLES`` over its slots (``copies x N``), at least 1."""
        if self.sampler == "env":
            return ENV_ROLLOUT_STEPS
        return max(1, ROLLOUT_SAMPLES // (self.copies * max(self.distribution.robots)))

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> TrainConfig:
        data = dict(data)
        dist = data.pop("distribution")
        dist = TaskDistribution(**{k: tuple(tuple(x) if isinstance(x, list) else x for x in v)
                                   if isinstance(v, list) else v for k, v in dist.items()})
        data["hidden"] = tuple(data["hidden"])
        return cls(distribution=dist, **data)


# --- export -----------------------------------------------------------------------------------------------------------
def export_network(model, normalizer, activation: str) -> PolicyNetwork:
    """The SB3 actor (``mlp_extractor.policy_net`` + ``action_net``) and the VecNormalize statistics as numpy."""
    import torch

    layers = [m for m in model.policy.mlp_extractor.policy_net if isinstance(m, torch.nn.Linear)]
    layers.append(model.policy.action_net)
    weights = tuple((layer.weight.detach().cpu().numpy().astype(np.float64),
                     layer.bias.detach().cpu().numpy().astype(np.float64)) for layer in layers)
    rms = normalizer.obs_rms
    return PolicyNetwork(np.array(rms.mean, dtype=np.float64), np.array(rms.var, dtype=np.float64), weights,
                         activation, float(normalizer.clip_obs), float(normalizer.epsilon))


def import_network(model, normalizer, network: PolicyNetwork, log_std: float) -> None:
    """The inverse of :func:`export_network`: the actor's layers and the normaliser's statistics from ``network``
    (the statistics keep moving with training, from a large count so that they move slowly)."""
    import torch

    layers = [m for m in model.policy.mlp_extractor.policy_net if isinstance(m, torch.nn.Linear)]
    layers.append(model.policy.action_net)
    with torch.no_grad():
        for layer, (weight, bias) in zip(layers, network.layers, strict=True):
            layer.weight.copy_(torch.as_tensor(weight))
            layer.bias.copy_(torch.as_tensor(bias))
        model.policy.log_std.fill_(log_std)
    normalizer.obs_rms.mean = network.obs_mean.copy()
    normalizer.obs_rms.var = network.obs_var.copy()
    normalizer.obs_rms.count = 1e6


def model_config(config: TrainConfig, extra: dict) -> dict:
    """``config.json`` of a trained model: observation layout, training settings, provenance."""
    from minik_env import __version__

    dist = config.distribution
    return {"observation": {"max_robots": dist.slots, "robots": sorted(set(dist.robots)), "goal": True,
                            "sensing": dist.observation},
            "policy": {"base": config.base, "base_mode": config.base_mode, "residual_scale": config.residual_scale},
            "training": {"config": config.to_dict(), "package_version": __version__, "git_commit": _git_commit(),
                         **extra}}


def _git_commit() -> str | None:
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, timeout=10,
                             cwd=Path(__file__).resolve().parent)
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], capture_output=True,
                               text=True, timeout=10, cwd=Path(__file__).resolve().parent).stdout.strip()
        return out.stdout.strip() + ("-dirty" if dirty else "") if out.returncode == 0 else None
    except (OSError, subprocess.SubprocessError):
        return None


# --- validation -------------------------------------------------------------------------------------------------------
def validation_episodes(config: TrainConfig) -> list[tuple[int, int]]:
    """The fixed validation set: ``(N, seed)`` per episode; the seed draws goal, rho, body, noise and start."""
    robots = config.distribution.robots
    return [(robots[k % len(robots)], config.eval_seed + k) for k in range(config.eval_episodes)]


def evaluate(network: PolicyNetwork, config: TrainConfig, model_info: dict) -> dict:
    """Run the validation episodes with the deterministic policy (``discovery+ppo``) through the benchmark runner."""
    import minik_env
    from evaluation.episode import run_episode

    model = LoadedModel(Path(config.out), model_info, network)
    dist = config.distribution
    outcomes = []
    for n, seed in validation_episodes(config):
        rng = np.random.default_rng(seed)
        episode = dist.draw_episode(n, rng)  # the same draw as training; evaluated on the default layout, like bench
        train_env = dist.episode_env(episode)
        env = minik_env.parallel_env(train_env.task.A, train_env.task.rho, train_env.task.collision_distance,
                                     **{k: getattr(train_env.config, k) for k in
                                        ("radius", "observation", "max_steps", "noise_level", "oracle_noise")})
        def robot_controller():  # one per robot, as ppo:PATH runs
            controller = PPOController.from_model(model)
            return Discovery(controller) if dist.observation == "onboard" else controller

        record, _ = run_episode(env, Team(robot_controller), seed=episode.seed)
        outcomes.append(record)
    success = [r.realized for r in outcomes]
    times = [r.time_to_realize for r in outcomes if r.realized]
    return {"success": float(np.mean(success)), "episodes": len(outcomes),
            "mean_time_s": float(np.mean(times)) if times else None,
            "collisions_per_episode": float(np.mean([r.collisions for r in outcomes]))}


# --- behaviour cloning ------------------------------------------------------------------------------------------------
def collect_teacher(config: TrainConfig, teacher_spec: str, learner: PolicyNetwork | None, beta: float,
                    episodes: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Features ``(S, D)`` and teacher actions ``(S, 2)`` of ``episodes`` episodes; per step the teacher drives with
    probability ``beta`` (always when there is no learner), else the learner."""
    from controllers.base import make_controller, receive_messages, send_messages

    dist = config.distribution
    rng = np.random.default_rng([seed, 7])
    features, labels = [], []
    for episode in range(episodes):
        copy = EpisodeCopy(dist, dist.robots[episode % len(dist.robots)], episode, config.base_policy)
        copy.seed(seed)
        obs, _ = copy.reset()
        # a guided policy's base is its teacher: the base's own actions label (one planner per robot on the radio)
        teacher = None if teacher_spec == config.base else make_controller(teacher_spec)
        if teacher is not None:
            teacher.reset(copy.env.team_spec())
        while True:
            if teacher is None:
                target = copy.base_actions.copy()
            else:
                taught = teacher(copy.raw)
                send_messages(teacher, copy.env.comm)
                target = np.stack([taught[a] for a in copy.agents])  # (N, 2)
            features.append(obs)
            labels.append(target)
            drive = target if learner is None or rng.random() < beta else learner(obs.astype(np.float64))
            obs, _, dones, infos = copy.step(drive.astype(np.float32))
            if dones.any():
                break
            if teacher is not None:
                receive_messages(teacher, dict(zip(copy.agents, infos)))
        copy.env.close()
    return np.concatenate(features).astype(np.float32), np.concatenate(labels).astype(np.float32)


def fit_actor(model, normalizer, features: np.ndarray, actions: np.ndarray, config: TrainConfig, log) -> float:
    """Mean squared error fit of the actor's mean action to ``actions`` (normalised features); the final loss."""
    import torch

    policy = model.policy
    x = torch.as_tensor(normalizer.normalize_obs(features), dtype=torch.float32)
    y = torch.as_tensor(np.clip(actions, -1.0, 1.0), dtype=torch.float32)
    params = list(policy.mlp_extractor.policy_net.parameters()) + list(policy.action_net.parameters())
    optimizer = torch.optim.Adam(params, lr=config.bc_learning_rate)
    generator = torch.Generator().manual_seed(config.seed)
    loss_value = math.nan
    for epoch in range(config.bc_epochs):
        order = torch.randperm(len(x), generator=generator)
        total = 0.0
        for start in range(0, len(x), 256):
            batch = order[start:start + 256]
            mean = policy.action_net(policy.mlp_extractor.forward_actor(x[batch]))
            loss = torch.mean((mean - y[batch]) ** 2)
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
            total += loss.item() * len(batch)
        loss_value = total / len(x)
        if epoch % 10 == 9 or epoch == config.bc_epochs - 1:
            log(f"  bc epoch {epoch + 1}/{config.bc_epochs}: mse {loss_value:.4f}")
    with torch.no_grad():
        policy.log_std.fill_(config.bc_log_std)
    return loss_value


def warm_start(model, normalizer, config: TrainConfig, log) -> dict:
    """DAgger from ``config.init_from``; returns what the warm start did (for ``config.json``)."""
    started = time.perf_counter()
    features = np.zeros((0, config.feature_size), dtype=np.float32)
    actions = np.zeros((0, 2), dtype=np.float32)
    learner, beta, losses = None, 1.0, []
    for round_ in range(config.bc_rounds):
        new_x, new_y = collect_teacher(config, config.init_from, learner, beta, config.bc_episodes,
                                       seed=config.seed * 1000 + round_)
        features, actions = np.concatenate([features, new_x]), np.concatenate([actions, new_y])
        if round_ == 0:  # the normaliser starts from the teacher's states
            normalizer.obs_rms.mean = features.mean(axis=0).astype(np.float64)
            normalizer.obs_rms.var = features.var(axis=0).astype(np.float64)
            normalizer.obs_rms.count = float(len(features))
        log(f"warm start round {round_ + 1}/{config.bc_rounds} (beta {beta:.2f}): {len(new_x)} new samples, "
            f"{len(features)} in all")
        losses.append(fit_actor(model, normalizer, features, actions, config, log))
        learner = export_network(model, normalizer, config.activation)
        beta /= 2
    return {"teacher": config.init_from, "samples": int(len(features)), "mse": losses,
            "wall_s": round(time.perf_counter() - started, 1)}


def make_sampler(config: TrainConfig) -> MinikVecEnv | BatchedVecEnv:
    """The training ``VecEnv`` of ``config.sampler`` (see the module docstring, step 1)."""
    if config.sampler == "batched":
        return BatchedVecEnv.from_distribution(config.distribution, copies=config.copies, workers=config.workers)
    return MinikVecEnv(config.distribution, copies=config.copies, subprocess=config.subprocess,
                       workers=config.workers, base=config.base_policy)


def _interrupt(signum, frame) -> None:
    raise KeyboardInterrupt


# --- training ---------------------------------------------------------------------------------------------------------
def train(config: TrainConfig, *, resume: bool = False, command: str | None = None, log=print) -> Path:
    """Train and write the model folder ``config.out``; returns its path (see the module docstring)."""
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.vec_env import VecNormalize
    from tqdm import tqdm

    out = Path(config.out)
    checkpoints = out / CHECKPOINTS
    state_path = checkpoints / "state.json"
    if resume:
        if not state_path.is_file():
            raise ValueError(f"--resume: {state_path} does not exist (nothing to resume in {out})")
        state = json.loads(state_path.read_text())
        recorded = TrainConfig.from_dict(state["config"])
        if dataclasses.replace(recorded, timesteps=config.timesteps, out=config.out) != config:
            changed = [f"{f.name}: {getattr(recorded, f.name)!r} in the run, {getattr(config, f.name)!r} now"
                       for f in dataclasses.fields(config) if f.name not in ("timesteps", "out")
                       and getattr(config, f.name) != getattr(recorded, f.name)]
            raise ValueError(f"--resume: the settings differ from the run in {out} ({'; '.join(changed)}); only "
                             f"--timesteps may change")
        state["config"] = config.to_dict()  # a moved folder resumes under its new path
        if "commands" not in state:  # runs started before commands were kept: the model's config has the first
            first = json.loads((out / "config.json").read_text())["training"].get("command")
            state["commands"] = [first]
        state["commands"].append(command)
    else:
        if out.exists() and any(out.iterdir()):
            raise ValueError(f"--out {out} exists and is not empty; pass --resume to continue it or choose another")
        state = {"timesteps": 0, "wall_s": 0.0, "best": None, "config": config.to_dict(), "warm_start": None,
                 "commands": [command]}
    checkpoints.mkdir(parents=True, exist_ok=True)
    torch.set_num_threads(1)

    venv = make_sampler(config)
    slots = venv.num_envs
    if resume:
        normalizer = VecNormalize.load(str(checkpoints / "vecnormalize.pkl"), venv)
        model = PPO.load(str(checkpoints / "last.zip"), env=normalizer, device="cpu")
        model.tensorboard_log = str(out / "tb")
    else:
        normalizer = VecNormalize(venv, gamma=config.gamma)
        model = PPO("MlpPolicy", normalizer, learning_rate=config.learning_rate, n_steps=config.n_steps,
                    batch_size=config.batch_size, n_epochs=config.n_epochs, gamma=config.gamma,
                    gae_lambda=config.gae_lambda, clip_range=config.clip_range, ent_coef=config.ent_coef,
                    vf_coef=config.vf_coef, max_grad_norm=config.max_grad_norm, target_kl=config.target_kl,
                    policy_kwargs={"net_arch": {"pi": list(config.hidden), "vf": list(config.hidden)},
                                   "activation_fn": {"tanh": torch.nn.Tanh, "relu": torch.nn.ReLU}[config.activation],
                                   "log_std_init": config.log_std_init},
                    tensorboard_log=str(out / "tb"), seed=config.seed, device="cpu", verbose=0)
        if config.init_from is not None:
            state["warm_start"] = warm_start(model, normalizer, config, log)
        if config.init_weights is not None:
            import_network(model, normalizer, config.check_init_weights().network, config.bc_log_std)
            state["warm_start"] = {"weights": config.init_weights}
    started = time.perf_counter()
    wall_before = state["wall_s"]
    progress_path = out / "progress.csv"

    def model_info(extra: dict) -> dict:
        info = {"command": state["commands"][0], "resumed_with": state["commands"][1:],
                "timesteps": model.num_timesteps, "env_steps": model.num_timesteps // slots,
                "slots": slots, "wall_s": round(wall_before + time.perf_counter() - started, 1),
                "warm_start": state["warm_start"], **extra}
        return model_config(config, info)

    def run_validation() -> None:
        network = export_network(model, normalizer, config.activation)
        result = evaluate(network, config, model_config(config, {}))
        def score(row: dict) -> tuple:  # success first, then fewer contacts, then a shorter time
            return row["success"], -row["collisions_per_episode"], -(row["mean_time_s"] or 1e9)

        best = state["best"]
        improved = best is None or score(result) > score(best)
        row = {"timesteps": model.num_timesteps, "env_steps": model.num_timesteps // slots,
               "wall_s": round(wall_before + time.perf_counter() - started, 1), **result, "best": improved}
        if improved:
            state["best"] = row
            save_model(out, network, model_info({"validation": row, "validation_set": validation_episodes(config)}))
        new_file = not progress_path.exists()
        with progress_path.open("a", newline="") as handle:
            writer = csv.DictWriter(handle, fieldnames=PROGRESS_FIELDS)
            if new_file:
                writer.writeheader()
            writer.writerow(row)
        if getattr(model, "_logger", None) is not None:  # SB3 makes its logger in learn(): none when resuming done
            for key in ("success", "collisions_per_episode"):
                model.logger.record(f"validation/{key}", result[key])
        log(f"[{row['timesteps']:>9} steps, {row['wall_s']:7.0f} s] validation success {result['success']:.2f} "
            f"({result['episodes']} episodes), mean time {result['mean_time_s']}, collisions "
            f"{result['collisions_per_episode']:.2f}{'  (best, saved)' if improved else ''}")

    def save_checkpoint() -> None:
        model.save(str(checkpoints / "last-tmp.zip"))
        (checkpoints / "last-tmp.zip").replace(checkpoints / "last.zip")
        normalizer.save(str(checkpoints / "vecnormalize.pkl.tmp"))
        (checkpoints / "vecnormalize.pkl.tmp").replace(checkpoints / "vecnormalize.pkl")
        state.update(timesteps=model.num_timesteps, wall_s=round(wall_before + time.perf_counter() - started, 1))
        tmp = state_path.with_suffix(".tmp")
        tmp.write_text(json.dumps(state, indent=2))
        tmp.replace(state_path)

    class Periodic(BaseCallback):
        """Progress bar; validation, best model and checkpoint every ``eval_every`` timesteps; the critic warm-up."""

        def _on_training_start(self) -> None:
            self.bar = tqdm(total=config.timesteps, initial=self.model.num_timesteps, unit="step", smoothing=0.05,
                            desc=out.name, file=sys.stderr, mininterval=5)
            self.next_eval = (self.model.num_timesteps // config.eval_every + 1) * config.eval_every
            self.rollouts = 0
            self.frozen = config.warm and not resume and config.critic_warmup > 0
            self._set_actor_frozen(self.frozen)
            self._curriculum()
            if self.model.num_timesteps == 0:
                run_validation()

        def _curriculum(self) -> None:
            if config.distribution.curriculum_timesteps:
                venv.set_progress(self.model.num_timesteps / config.distribution.curriculum_timesteps)

        def _set_actor_frozen(self, frozen: bool) -> None:
            policy = self.model.policy
            for p in [*policy.mlp_extractor.policy_net.parameters(), *policy.action_net.parameters(),
                      policy.log_std]:
                p.requires_grad_(not frozen)

        def _on_step(self) -> bool:
            self.bar.update(self.model.num_timesteps - self.bar.n)
            return True

        def _on_rollout_end(self) -> None:
            self.rollouts += 1
            self._curriculum()
            if self.frozen and self.rollouts > config.critic_warmup:
                self.frozen = False
                self._set_actor_frozen(False)
            if self.model.num_timesteps >= self.next_eval:
                self.next_eval += config.eval_every
                run_validation()
                save_checkpoint()

        def _on_training_end(self) -> None:
            self.bar.close()

    remaining = config.timesteps - model.num_timesteps
    log(f"training {out}: {slots} slots ({config.copies} copies of N = {list(config.distribution.robots)}, "
        f"{config.sampler} sampler), "
        f"{remaining} timesteps to go" + (f", warm start from {config.init_from}" if config.init_from else "")
        + (f", from the weights of {config.init_weights}" if config.init_weights else ""))
    previous = signal.signal(signal.SIGTERM, _interrupt)  # kill (TERM) stops like Ctrl-C: checkpoint kept
    try:
        if remaining > 0:
            model.learn(total_timesteps=remaining, callback=Periodic(), reset_num_timesteps=False,
                        tb_log_name="ppo")
        run_validation()
    except KeyboardInterrupt:
        log(f"interrupted at {model.num_timesteps} timesteps: checkpoint saved, --resume continues")
        if state["best"] is None:
            run_validation()
    finally:
        signal.signal(signal.SIGTERM, previous)
        save_checkpoint()
        venv.close()
    best = state["best"]
    final = json.loads((out / "config.json").read_text())  # the best model's config, with the whole run's totals
    final["training"].update(total_timesteps=model.num_timesteps, total_env_steps=model.num_timesteps // slots,
                             total_wall_s=state["wall_s"], resumed_with=state["commands"][1:])
    tmp = out / "config.json.tmp"
    tmp.write_text(json.dumps(final, indent=2) + "\n")
    tmp.replace(out / "config.json")
    log(f"done: {model.num_timesteps} timesteps, {state['wall_s']:.0f} s wall; best validation success "
        f"{best['success']:.2f} at {best['timesteps']} timesteps -> {out}/config.json, policy.safetensors")
    return out
