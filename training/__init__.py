"""PPO training on the minik tasks (stable-baselines3, torch: the ``rl`` extra).

- :mod:`training.vec_env`: :class:`TaskDistribution` (what a training episode is drawn from) and
  :class:`MinikVecEnv`, the parameter-sharing adapter (every robot of every env copy is one slot of one SB3
  ``VecEnv``; correct ``terminal_observation`` / ``TimeLimit.truncated``, seeding, in-process or subprocesses), and
  :class:`BatchedVecEnv`, the same slots over the batched env of one task (:mod:`minik_env.batch`).
- :mod:`training.train`: :class:`TrainConfig` and :func:`train`, one path from a config to a model folder that
  ``ppo:PATH`` loads (optional DAgger warm start from a teacher controller; a base controller the policy runs:
  ``residual`` over its action, or ``target``, guided by the planner's targets; validation with the best model
  kept; checkpoints and resume).
- :mod:`training.cli`: ``minik train``.

The names below load on first use, so that ``minik`` (which registers ``minik train``) works without the ``rl``
extra. See docs/learning.md for the commands that trained the shipped models and their results.
"""

from importlib import import_module

_EXPORTS = {"MinikVecEnv": "training.vec_env", "BatchedVecEnv": "training.vec_env", "Base": "training.vec_env",
            "TaskDistribution": "training.vec_env", "TrainConfig": "training.train", "train": "training.train"}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name in _EXPORTS:
        return getattr(import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'training' has no attribute {name!r}")
