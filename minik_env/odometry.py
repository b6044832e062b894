"""Dead reckoning of each robot in its own initial frame F^i(0).

Every robot integrates its measured forward speed ``v`` and yaw rate ``omega`` (from
:attr:`minik_env.world.World.body_velocities`) starting at ``(0, 0, 0)``. Integration is the exact unicycle arc
with ``(v, omega)`` held over ``dt``: the robot moves along the chord at angle ``theta + omega dt / 2`` by
``v dt sinc(omega dt / 2)``. The world reports velocities by inverting that same arc, so noiseless odometry
reproduces the true motion in free space to rounding error.

Noise (``noise > 0``): each update multiplies ``v`` and ``omega`` of every robot by independent factors
``1 + noise * N(0, 1)``, i.e. a per-step relative error that accumulates into drift, as wheel slip and encoder
quantisation do.
"""

from __future__ import annotations

import numpy as np

from minik_env.geometry import wrap_angle


class Odometry:
    """Poses of ``n`` robots, each in its own initial frame."""

    def __init__(self, n: int, noise: float = 0.0, rng: np.random.Generator | None = None):
        if not (isinstance(n, (int, np.integer)) and n >= 1):
            raise ValueError(f"n must be an integer >= 1, got {n!r}")
        if not (np.isfinite(noise) and noise >= 0):
            raise ValueError(f"noise must be a finite number >= 0, got {noise!r}")
        self.n = int(n)
        self.noise = float(noise)
        self.rng = rng if rng is not None else np.random.default_rng()  # or a StackedGenerators (axis 1)
        self._poses = np.zeros((self.n, 3))

    def reset(self, robots: np.ndarray | None = None) -> None:
        """Every robot (or those of ``robots``, a team of a batched env) back at the origin of its own initial frame."""
        if robots is None:
            self._poses = np.zeros((self.n, 3))
        else:
            self._poses[robots] = 0.0

    def update(self, v_body: np.ndarray, omega: np.ndarray, dt: float) -> None:
        """Integrate measured forward speeds and yaw rates, each (N,), over ``dt`` seconds."""
        v_body = np.asarray(v_body, dtype=np.float64)
        omega = np.asarray(omega, dtype=np.float64)
        for name, arr in (("v_body", v_body), ("omega", omega)):
            if arr.shape != (self.n,):
                raise ValueError(f"{name} must have shape ({self.n},), got {arr.shape}")
            if not np.all(np.isfinite(arr)):
                raise ValueError(f"{name} must be finite, got {arr}")
        if not (np.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be a finite number > 0, got {dt!r}")
        if self.noise > 0:
            factors = 1.0 + self.noise * self.rng.standard_normal((2, self.n))
            v_body = v_body * factors[0]
            omega = omega * factors[1]

        half = 0.5 * omega * dt
        chord = v_body * dt * np.sinc(half / np.pi)  # np.sinc(x) = sin(pi x) / (pi x)
        heading = self._poses[:, 2] + half
        self._poses[:, 0] += chord * np.cos(heading)
        self._poses[:, 1] += chord * np.sin(heading)
        self._poses[:, 2] = wrap_angle(self._poses[:, 2] + omega * dt)

    @property
    def poses(self) -> np.ndarray:
        """(N, 3) x, y, theta of each robot in its own F^i(0), theta in [-pi, pi)."""
        return self._poses.copy()
