"""Uniformly random actions: a baseline and a smoke-test policy."""

from __future__ import annotations

import numpy as np

from controllers.base import check_int, register
from minik_env.spec import TeamSpec


@register("random")
class RandomController:
    """Actions drawn uniformly from [-1, 1]^2 for every agent present, independently at every call.

    seed: an integer >= 0 or None; robot i draws from its own generator ``default_rng([seed, i])``, made at its
    first call (episodes continue the same streams, so a run of episodes is reproducible without repeating itself;
    robots do not repeat each other). ``reset`` reads the robots' indices only.
    """

    def __init__(self, seed: int | None = None) -> None:
        check_int("seed", seed, low=0, none=True)
        self.seed = seed
        self._rngs: dict[str, np.random.Generator] = {}
        self._index: dict[str, int] = {}

    def reset(self, spec: TeamSpec) -> None:
        self._index = spec.index

    def __call__(self, observations: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        actions = {}
        for name in observations:
            if name not in self._rngs:
                self._rngs[name] = np.random.default_rng(None if self.seed is None else [self.seed, self._index[name]])
            actions[name] = self._rngs[name].uniform(-1.0, 1.0, size=2).astype(np.float32)
        return actions


@register("stop")
class StopController:
    """All-zero actions: every robot stands still. A baseline, and the inner controller of a bare discovery motion
    (``discovery+stop``: turn and explore until everyone is known, then wait)."""

    def reset(self, spec: TeamSpec) -> None:
        """Nothing to read."""

    def __call__(self, observations: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        return {name: np.zeros(2, dtype=np.float32) for name in observations}
