"""A learned policy (trained by :mod:`training`, PPO from stable-baselines3) as a controller: ``ppo:models/NAME``.

Card
----
``PPOController(path)``, registered as ``"ppo"`` (spec ``ppo:models/NAME``; with on-board sensing
``discovery+ppo:models/NAME``, as for the law). ``path`` is a model folder with

- ``config.json``: the architecture (input size, hidden layers, activation), the observation layout it reads
  (robot slots M, the N it was trained for), the feature version, and how it was trained (command, every
  hyperparameter, package version, git commit, wall-clock time);
- ``policy.safetensors``: the weights and the observation normaliser, tensors only. safetensors holds no code, so
  loading a model never executes anything from the file (an SB3 ``.zip`` holds pickles: the trainer keeps one under
  ``checkpoints/`` for ``--resume`` only, and this controller never opens it).

A model may carry a **base** controller, which the controller runs as its own instance (reset from the same spec),
so the base is part of the policy. ``base_mode`` says how the network uses it:

- ``residual`` (``--base law``): the network also reads the base's action ``(2,)`` and outputs a correction; the
  robot sends ``clip(base + residual_scale * correction, -1, 1)``.
- ``target`` (``--base planner --base-mode target``, a *guided* policy): the network reads the base's ``intent``
  ``(4,)`` (the planner's target for this robot in its ego frame, whether it has one, whether its view holds the
  goal) and acts alone. The planner decides where each robot goes; the network decides how it drives there, from
  its own estimates of the others (collision avoidance included). Where the planner looks round (``looking``: its
  view holds the goal but places a near robot on a stale estimate, so it turns in place to see it again), the
  robot sends the planner's action: the intent says only "hold", and the network was never trained to look. The
  controller passes the planner's ``lost`` and ``poor_link`` on, so ``discovery+ppo`` searches again for a guided
  robot that the planner finds lost, as ``discovery+planner`` does, and its ``pass_hints``, so ``safe+ppo`` passes
  robots the way the plan turns them (:class:`controllers.safety.PassHints`).

Inference is numpy (no torch needed): the same network as SB3's ``MlpPolicy`` actor, evaluated at the mean action
(deterministic). Every robot runs the same network on its own observation (parameter sharing); the network's input
is :func:`policy_features` of the goal layout of :mod:`minik_env.observation`. When the env gives the default layout,
the controller appends the goal block itself from the :class:`~minik_env.spec.TeamSpec` it was reset with: the same
facts the law reads at reset, placed where the network expects them.

Version history: a guided policy passes on its planner's ``pass_hints`` (December 2026, for ``safe+ppo``); a
guided policy sends its planner's look round, and passes on ``lost`` and ``poor_link``
(December 2026; before, the network held still on the planner's "hold": ppo8-guided on random3-g4 seed 2 stood
240 s on estimates 2.0 m off, unrealized at 600 s, and realizes at 429.4 s with the look).
"""

from __future__ import annotations

import functools
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from controllers.base import register
from minik_env.observation import OWN, PER_OTHER, ObservationLayout, goal_block, hide_provisional, obs_size
from minik_env.spec import TeamSpec

MODEL_FORMAT = "minik-ppo"
MODEL_FORMAT_VERSION = 1
#: Version of :func:`policy_features`: a model records the one it was trained with, and a different one is refused.
FEATURES_VERSION = 1
#: What the network reads from its base controller, per mode: the base's action, or its ``intent`` (the planner's).
BASE_MODES = {"residual": 2, "target": 4}
ACTIVATIONS = {"tanh": np.tanh, "relu": lambda x: np.maximum(x, 0.0)}


def policy_features(obs: np.ndarray, base_features: np.ndarray | None = None) -> np.ndarray:
    """Network input from goal-layout observations ``(K, size)`` -> ``(K, size - 4)`` (``+ B`` with a base
    controller): everything but the own odometry pose in F^i(0), which locates the robot in a frame that says nothing
    about the task (the others are already given in its current body frame), then what the network reads from its
    base ``(K, B)`` (``BASE_MODES``: the base's action of a residual policy, the planner's intent of a guided one)."""
    features = obs[..., OWN:]
    return features if base_features is None else np.concatenate([features, base_features.astype(obs.dtype)], axis=-1)


def base_features(base, observations: dict[str, np.ndarray], names: list[str], mode: str) -> tuple[np.ndarray, ...]:
    """Run the base controller on ``observations``; its actions ``(K, 2)`` and what the network reads from it
    ``(K, BASE_MODES[mode])`` for the agents ``names``."""
    from controllers.base import Team

    taught = base(observations)
    actions = np.stack([taught[name] for name in names]).astype(np.float32)  # (K, 2)
    if mode == "residual":
        return actions, actions
    intent = [(base.members[name] if isinstance(base, Team) else base).intent[name] for name in names]
    return actions, np.stack(intent).astype(np.float32)


def check_base(spec: str, mode: str) -> None:
    """A ValueError unless ``spec`` builds a controller that serves ``mode`` (``target`` needs an ``intent``)."""
    from controllers.base import build_controller

    if mode not in BASE_MODES:
        raise ValueError(f"base mode must be one of {sorted(BASE_MODES)}, got {mode!r}")
    controller = build_controller(spec)
    if mode == "target" and getattr(type(controller), "intent_size", None) != BASE_MODES["target"]:
        raise ValueError(f"base mode 'target' reads a planner's intent; {spec!r} has none (use planner)")


def residual_action(base_actions: np.ndarray, policy_actions: np.ndarray, scale: float) -> np.ndarray:
    """What a residual policy sends: ``clip(base + scale * policy, -1, 1)`` ``(K, 2)``."""
    return np.clip(base_actions + scale * policy_actions, -1.0, 1.0).astype(np.float32)


def to_goal_layout(obs: np.ndarray, layout: ObservationLayout, index: np.ndarray, goal_rows: np.ndarray,
                   slots: int) -> np.ndarray:
    """Observations ``(K, layout.size)`` of robots ``index`` ``(K,)`` in the goal layout with ``slots`` robot slots.

    A goal layout with that many slots is returned as it is; the default layout gets the absent robots' zero slots,
    rho and the goal block (``goal_rows`` ``(N, goal_block_size(slots))``, from the team spec) appended.
    """
    if layout.goal:
        if layout.slots != slots:
            raise ValueError(f"the env's observation has {layout.slots} robot slots (max_robots), the model reads "
                             f"{slots}")
        return obs
    k, n = len(obs), layout.n
    padding = np.zeros((k, PER_OTHER * (slots - n)), dtype=obs.dtype)
    rho = obs[:, obs_size(n) - 1:obs_size(n)]
    return np.concatenate([obs[:, :obs_size(n) - 1], padding, rho, goal_rows[index].astype(obs.dtype)], axis=1)


@dataclass(frozen=True)
class PolicyNetwork:
    """The actor: ``clip((x - mean) / sqrt(var + eps), -clip, clip)`` -> hidden layers -> mean action."""

    obs_mean: np.ndarray  # (D,)
    obs_var: np.ndarray  # (D,)
    layers: tuple[tuple[np.ndarray, np.ndarray], ...]  # (weight (out, in), bias (out,)), the last one linear
    activation: str
    obs_clip: float
    obs_eps: float

    def __call__(self, features: np.ndarray) -> np.ndarray:
        """Mean actions ``(K, 2)`` in [-1, 1] of features ``(K, D)``."""
        x = np.clip((features - self.obs_mean) / np.sqrt(self.obs_var + self.obs_eps), -self.obs_clip, self.obs_clip)
        act = ACTIVATIONS[self.activation]
        for weight, bias in self.layers[:-1]:
            x = act(x @ weight.T + bias)
        weight, bias = self.layers[-1]
        return np.clip(x @ weight.T + bias, -1.0, 1.0)

    def tensors(self) -> dict[str, np.ndarray]:
        """The weights as named float32 arrays (what ``policy.safetensors`` holds)."""
        out = {"obs_mean": self.obs_mean, "obs_var": self.obs_var}
        for k, (weight, bias) in enumerate(self.layers):
            out[f"layer{k}.weight"], out[f"layer{k}.bias"] = weight, bias
        return {name: np.ascontiguousarray(a, dtype=np.float32) for name, a in out.items()}

    @classmethod
    def from_tensors(cls, tensors: dict[str, np.ndarray], activation: str, obs_clip: float,
                     obs_eps: float) -> PolicyNetwork:
        count = sum(1 for name in tensors if name.endswith(".weight"))
        layers = tuple((tensors[f"layer{k}.weight"].astype(np.float64), tensors[f"layer{k}.bias"].astype(np.float64))
                       for k in range(count))
        return cls(tensors["obs_mean"].astype(np.float64), tensors["obs_var"].astype(np.float64), layers,
                   activation, float(obs_clip), float(obs_eps))


@dataclass(frozen=True)
class LoadedModel:
    """A model folder: its ``config.json`` and its network."""

    path: Path
    config: dict
    network: PolicyNetwork

    @property
    def slots(self) -> int:
        return int(self.config["observation"]["max_robots"])

    @property
    def robots(self) -> list[int]:
        return [int(n) for n in self.config["observation"]["robots"]]

    @property
    def base(self) -> str | None:
        """The base controller spec of a residual policy (None: the network acts alone)."""
        return self.config.get("policy", {}).get("base")

    @property
    def base_mode(self) -> str:
        return str(self.config.get("policy", {}).get("base_mode", "residual"))

    @property
    def residual_scale(self) -> float:
        return float(self.config.get("policy", {}).get("residual_scale", 1.0))


def save_model(path: Path | str, network: PolicyNetwork, config: dict) -> Path:
    """Write ``config.json`` and ``policy.safetensors`` into the folder ``path`` (each atomically)."""
    from safetensors.numpy import save

    path = Path(path)
    path.mkdir(parents=True, exist_ok=True)
    config = {"format": MODEL_FORMAT, "format_version": MODEL_FORMAT_VERSION, "features_version": FEATURES_VERSION,
              **config, "network": {**config.get("network", {}), "activation": network.activation,
                                    "obs_clip": network.obs_clip, "obs_eps": network.obs_eps,
                                    "input_size": int(network.obs_mean.size),
                                    "hidden": [int(w.shape[0]) for w, _ in network.layers[:-1]]}}
    weights_tmp = path / "policy.safetensors.tmp"
    weights_tmp.write_bytes(save(network.tensors()))  # save_file would make it 0600: unreadable to other users
    weights_tmp.replace(path / "policy.safetensors")
    config_tmp = path / "config.json.tmp"
    config_tmp.write_text(json.dumps(config, indent=2) + "\n")
    config_tmp.replace(path / "config.json")
    return path


def load_model(path: Path | str) -> LoadedModel:
    """Read a model folder, checking its format; errors name the file and the problem. Cached on the files' paths,
    sizes and modification times: every robot of a team runs its own controller on one read-only model."""
    path = Path(path)
    config_path, weights_path = path / "config.json", path / "policy.safetensors"
    if not path.is_dir():
        raise ValueError(f"ppo model {str(path)!r} is not a folder (expected config.json and policy.safetensors in it)")
    for required in (config_path, weights_path):
        if not required.is_file():
            raise ValueError(f"ppo model {str(path)!r}: {required.name} is missing")
    stamp = tuple((f.stat().st_size, f.stat().st_mtime_ns) for f in (config_path, weights_path))
    return _load_model(str(path), stamp)


@functools.lru_cache(maxsize=16)
def _load_model(folder: str, stamp: tuple) -> LoadedModel:
    from safetensors import SafetensorError
    from safetensors.numpy import load_file

    path = Path(folder)
    config_path, weights_path = path / "config.json", path / "policy.safetensors"
    try:
        config = json.loads(config_path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ValueError(f"{config_path}: not valid JSON: {exc}") from None
    if not isinstance(config, dict) or config.get("format") != MODEL_FORMAT:
        raise ValueError(f"{config_path}: not a minik PPO model (format {MODEL_FORMAT!r} expected)")
    if config.get("format_version") != MODEL_FORMAT_VERSION or config.get("features_version") != FEATURES_VERSION:
        raise ValueError(f"{config_path}: model format {config.get('format_version')} / features "
                         f"{config.get('features_version')}, this version reads {MODEL_FORMAT_VERSION} / "
                         f"{FEATURES_VERSION}")
    try:
        tensors = load_file(str(weights_path))
    except (SafetensorError, OSError) as exc:
        raise ValueError(f"{weights_path}: not a readable safetensors file: {exc}") from None
    net = config["network"]
    network = PolicyNetwork.from_tensors(tensors, net["activation"], net["obs_clip"], net["obs_eps"])
    model = LoadedModel(path, config, network)
    base, mode = model.base, model.base_mode
    if base:
        check_base(base, mode)  # a bad base spec or mode fails at load
    expected = ObservationLayout(2, goal=True, max_robots=model.slots).size - OWN + (BASE_MODES[mode] if base else 0)
    if network.obs_mean.size != expected or net["input_size"] != expected:
        raise ValueError(f"{weights_path}: the network reads {network.obs_mean.size} features, its observation layout "
                         f"({model.slots} robot slots{f', base {base} ({mode})' if base else ''}) gives {expected}")
    return model


@register("ppo")
class PPOController:
    """A trained PPO policy, one shared network evaluated per robot from its own observation (mean action).

    path: the model folder (``config.json`` + ``policy.safetensors``, see the module card).

    Reads at ``reset(spec)``: the number of robots (refused with a message naming both when the model was not
    trained for it), A, rho's place in the observation, the collision distance and the observation layout (the goal
    block is built from the spec when the env does not provide it); a model with a base resets its base controller
    from the same spec. The network keeps no state between calls (a base controller may).
    """

    def __init__(self, path: str) -> None:
        self.path = str(path)
        self.model = load_model(path)
        self._base = None  # the model's base controller, built at reset

    @classmethod
    def from_model(cls, model: LoadedModel) -> PPOController:
        """A controller around a model in memory (the trainer's validation runs use it)."""
        controller = cls.__new__(cls)
        controller.path, controller.model, controller._base = str(model.path), model, None
        return controller

    def reset(self, spec: TeamSpec) -> None:
        model = self.model
        if spec.n not in model.robots or spec.n > model.slots:
            raise ValueError(f"ppo model {self.path!r} was trained for {model.robots} robots "
                             f"({model.slots} observation slots); this task has {spec.n}")
        self._layout = spec.layout
        self._index = spec.index
        self._goal_rows = goal_block(spec.adjacency, model.slots, spec.collision_distance)  # (N, G)
        self._base = None
        if model.base:
            from controllers.base import build_controller

            self._base = build_controller(model.base)
            self._base.reset(spec)

    @property
    def looking(self) -> bool:
        """Whether the base controller looks round this step (the planner's ``looking``; a guided policy then
        sends the planner's action)."""
        return getattr(self._base, "looking", False)

    @property
    def lost(self) -> bool:
        """Whether the base controller is lost (the planner's ``lost``: ``discovery+ppo`` then searches again)."""
        return getattr(self._base, "lost", False)

    @property
    def poor_link(self) -> bool:
        """Whether the base controller judges its link poor (the planner's ``poor_link``)."""
        return getattr(self._base, "poor_link", False)

    @property
    def pass_hints(self):
        """The base controller's :class:`controllers.safety.PassHints` of this step (the planner's, from its plan:
        ``safe+ppo`` then passes each robot the way the plan turns the pair), or None."""
        return getattr(self._base, "pass_hints", None)

    def outbox(self) -> dict[str, np.ndarray]:
        """The base controller's messages (the planner of a guided policy talks)."""
        return getattr(self._base, "outbox", dict)()

    def inbox(self, messages: dict[str, list]) -> None:
        if hasattr(self._base, "inbox"):
            self._base.inbox(messages)

    def __call__(self, observations: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        if not observations:
            return {}
        names = list(observations)
        obs = np.stack([np.asarray(observations[name], dtype=np.float32) for name in names])  # (K, size)
        if obs.shape[1] != self._layout.size:
            raise ValueError(f"observations of size {obs.shape[1]} do not match the layout the controller was reset "
                             f"with ({self._layout.describe()})")
        # trained without provisional estimates (minik train turns them off), so the network and its base read
        # the observation as it was then
        obs = hide_provisional(obs, self._layout)
        index = np.array([self._index[name] for name in names])
        goal_obs = to_goal_layout(obs, self._layout, index, self._goal_rows, self.model.slots)
        base_actions = extra = None
        if self._base is not None:
            base_actions, extra = base_features(self._base, dict(zip(names, obs)), names, self.model.base_mode)
        actions = self.model.network(policy_features(goal_obs, extra).astype(np.float64))  # (K, 2)
        if self._base is not None and self.model.base_mode == "residual":
            actions = residual_action(base_actions, actions, self.model.residual_scale)
        if self._base is not None and self.model.base_mode == "target" and self.looking:
            # the planner decides where the robot goes and when it must look round (turn in place to see again a
            # robot it holds the goal with on a stale estimate); the network was never shown a look: its intent
            # says "hold", and robots stood still for 240 s on estimates 2 m off (random3-g4 seed 2, ppo8-guided)
            actions = base_actions
        actions = actions.astype(np.float32)
        return {name: actions[k] for k, name in enumerate(names)}
