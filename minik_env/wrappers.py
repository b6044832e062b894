"""PettingZoo wrappers for clients that need more of the env than PettingZoo does.

Card
----
``NumericInfos(env)`` (a ``pettingzoo.utils.BaseParallelWrapper``): every info value a number or an array of a
fixed shape, as TorchRL's ``PettingZooWrapper`` needs (it builds its info spec from the reset infos with
``torch.as_tensor`` and reads the same keys every step):

- ``estimate_error`` is NaN, not None, for a robot that knows nobody yet (None cannot be a tensor; the env keeps
  None because PettingZoo's seed test compares infos with ``==``, and NaN != NaN);
- ``messages`` (the radio's deliveries, a list of a length that changes) is dropped: a client that routes
  messages, as the planner's team does, uses the env itself (``env.unwrapped.comm`` and its infos);
- ``end_reason`` (a string on the last step only) is dropped too: the terminations and truncations carry the end;
- arrays are copied (the env shares one read-only ``margins`` array between agents).

Use::

    from torchrl.envs import PettingZooWrapper
    import minik_env
    from minik_env.wrappers import NumericInfos

    env = PettingZooWrapper(env=NumericInfos(minik_env.parallel_env(A, rho)), use_mask=False)

Everything else (observations, actions, spaces, rewards, ends, ``render``, ``state``, attributes such as
``team_spec()``) passes through unchanged. Version history: added with ``minik_v2``.
"""

from __future__ import annotations

import math

import numpy as np
from pettingzoo.utils import BaseParallelWrapper

#: Info keys that ``NumericInfos`` drops: ``messages`` changes length from step to step, ``end_reason`` (a string)
#: appears on the last step only (the ends themselves are the terminations and truncations).
VARIABLE_INFOS = ("messages", "end_reason")


def numeric_info(info: dict) -> dict:
    """One agent's info with fixed-shape numeric values (see the module card)."""
    out = {}
    for key, value in info.items():
        if key in VARIABLE_INFOS:
            continue
        out[key] = math.nan if value is None else (np.array(value) if isinstance(value, np.ndarray) else value)
    return out


class NumericInfos(BaseParallelWrapper):
    """The env with tensor-friendly infos (see the module card)."""

    def __init__(self, env) -> None:
        super().__init__(env)
        self.metadata = env.metadata  # the base class's empty metadata would hide the env's (render_fps, name)

    def reset(self, seed: int | None = None, options: dict | None = None):
        observations, infos = self.env.reset(seed=seed, options=options)
        return observations, {agent: numeric_info(info) for agent, info in infos.items()}

    def step(self, actions: dict):
        observations, rewards, terminations, truncations, infos = self.env.step(actions)
        return observations, rewards, terminations, truncations, {a: numeric_info(i) for a, i in infos.items()}
