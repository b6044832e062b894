"""Uniformly random actions: a baseline and a smoke-test policy."""

from __future__ import annotations

import numpy as np

from controllers.base import check_int, register
from minik_env.spec import TeamSpec


@register("random")
class RandomController:
    """Actions drawn uniformly from [-1, 1]^2 for every agent present, independently at every call.

    seed: an integer >= 0 or None; seeds the generator once, at construction (episodes continue the same stream, so
    a run of episodes is reproducible without repeating itself). ``reset`` reads nothing from the spec.
    """

    def __init__(self, seed: int | None = None) -> None:
        check_int("seed", seed, low=0, none=True)
        self.seed = seed
        self._rng = np.random.default_rng(seed)

    def reset(self, spec: TeamSpec) -> None:
        """Nothing to read: the actions do not depend on the task."""

    def __call__(self, observations: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        actions = self._rng.uniform(-1.0, 1.0, size=(len(observations), 2)).astype(np.float32)  # (M, 2)
        return {name: actions[m] for m, name in enumerate(observations)}


@register("stop")
class StopController:
    """All-zero actions: every robot stands still. A baseline, and the inner controller of a bare discovery motion
    (``discovery+stop``: turn and explore until everyone is known, then wait)."""

    def reset(self, spec: TeamSpec) -> None:
        """Nothing to read."""

    def __call__(self, observations: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        return {name: np.zeros(2, dtype=np.float32) for name in observations}
