"""Several teams' random streams drawn as one array (what a batched env needs to equal its copies, draw for draw).

:class:`StackedGenerators` looks like the part of ``np.random.Generator`` that minik's sensors and odometry call
(``random``, ``normal``, ``uniform``, ``standard_normal``): a draw of shape ``S`` splits ``S[axis]`` into one equal
block per generator, draws each block from its own generator, and concatenates them. Team k's numbers are then
exactly what its generator alone would draw for a world of its robots only (axis 0: observers of the sensor's
``(observers, targets, ...)`` arrays; axis 1: the robots of the odometry's ``(2, robots)`` factors).
"""

from __future__ import annotations

import numpy as np


class StackedGenerators:
    """K generators drawn as one: a draw of shape ``S`` has ``S[axis] = K * block``; block k comes from
    ``generators[k]`` at the same shape with ``block`` there."""

    def __init__(self, generators: list[np.random.Generator], axis: int = 0) -> None:
        if not generators:
            raise ValueError("StackedGenerators needs at least one generator")
        self.generators, self.axis = list(generators), axis

    def replace(self, index: int, generator: np.random.Generator) -> None:
        """Block ``index`` draws from ``generator`` from now on (a team of a batched env starting an episode with a
        generator of its own)."""
        self.generators[index] = generator

    def _draw(self, method: str, size, *args, **kwargs) -> np.ndarray:
        size = (size,) if isinstance(size, int) else tuple(size)
        count = len(self.generators)
        if size[self.axis] % count:
            raise ValueError(f"a draw of shape {size} does not split into {count} equal blocks along axis {self.axis}")
        block = size[:self.axis] + (size[self.axis] // count,) + size[self.axis + 1:]
        return np.concatenate([getattr(g, method)(*args, size=block, **kwargs) for g in self.generators],
                              axis=self.axis)

    def random(self, size) -> np.ndarray:
        return self._draw("random", size)

    def standard_normal(self, size) -> np.ndarray:
        return self._draw("standard_normal", size)

    def normal(self, loc: float = 0.0, scale: float = 1.0, size=()) -> np.ndarray:
        return self._draw("normal", size, loc, scale)

    def uniform(self, low: float = 0.0, high: float = 1.0, size=()) -> np.ndarray:
        return self._draw("uniform", size, low, high)
