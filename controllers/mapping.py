"""Maps from a desired planar motion, in each robot's body frame (x forward, y left), to unicycle commands.

Both functions are vectorised over robots: inputs ``(N, 2)``, outputs two ``(N,)`` arrays ``(v, omega)`` in m/s and
rad/s. A zero input row gives ``v = omega = 0``.
"""

from __future__ import annotations

import numpy as np

#: The mappings from a direction or velocity in the body frame to (v, omega) that controllers accept.
MAPPINGS = ("heading", "near_identity")


def heading_error_mapping(direction_xy: np.ndarray, v_max: float, omega_max: float) -> tuple[np.ndarray, np.ndarray]:
    """The reference mapping: psi = atan2(direction), delta = wrap(psi - 0) (own heading is 0 in the body frame),
    ``v = v_max cos(delta)``, ``omega = omega_max sin(delta)``.

    Only the direction matters, not the magnitude. Kept exactly as the reference: for |delta| > pi/2, cos(delta) < 0
    and the robot backs up while it turns, at up to full speed when the goal direction is straight behind.
    """
    direction_xy = np.asarray(direction_xy, dtype=float)
    x, y = direction_xy[..., 0], direction_xy[..., 1]
    delta = np.arctan2(y, x)  # already in [-pi, pi]: the wrap of psi - 0
    moving = (x != 0.0) | (y != 0.0)  # the reference sends zero velocities for a zero direction
    return np.where(moving, v_max * np.cos(delta), 0.0), np.where(moving, omega_max * np.sin(delta), 0.0)


def near_identity_mapping(velocity_xy: np.ndarray, look_ahead: float, v_max: float,
                          omega_max: float) -> tuple[np.ndarray, np.ndarray]:
    """The usual single-integrator to unicycle map: drive the point ``look_ahead`` metres ahead of the robot with
    the holonomic velocity ``u`` (m/s, body frame): ``v = u_x``, ``omega = u_y / look_ahead``.

    Saturation scales ``(v, omega)`` together by ``min(1, v_max / |v|, omega_max / |omega|)``, so the commanded
    curvature (the path shape) is kept and only the speed drops.
    """
    if look_ahead <= 0.0:
        raise ValueError(f"look_ahead must be > 0, got {look_ahead!r}")
    velocity_xy = np.asarray(velocity_xy, dtype=float)
    v = velocity_xy[..., 0]  # (N,)
    omega = velocity_xy[..., 1] / look_ahead  # (N,)
    with np.errstate(divide="ignore"):
        factor = np.minimum(1.0, np.minimum(v_max / np.abs(v), omega_max / np.abs(omega)))  # inf where zero
    return v * factor, omega * factor
