"""Maps from a desired planar motion, in each robot's body frame (x forward, y left), to unicycle commands.

Both functions are vectorised over robots: inputs ``(N, 2)``, outputs two ``(N,)`` arrays ``(v, omega)`` in m/s and
rad/s. A zero input row gives ``v = omega = 0``.
"""

from __future__ import annotations

import numpy as np

#: The mappings from a direction or velocity in the body frame to (v, omega) that controllers accept
#: (:func:`to_unicycle` applies one by name).
MAPPINGS = ("heading", "near_identity", "reversible")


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


REVERSIBLE_GAIN_ANGLE = 0.2  # rad: below this heading error the turn rate is proportional, beyond it omega_max


def reversible_mapping(velocity_xy: np.ndarray, v_max: float, omega_max: float,
                       forward_only: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Drive forwards or backwards, whichever end of the robot faces the desired velocity ``u`` (m/s, body frame)
    more nearly: with ``e`` the heading error of that end (|e| <= pi/2), ``v = +-|u| cos(e)`` and
    ``omega = omega_max clip(e / REVERSIBLE_GAIN_ANGLE, -1, 1)``. ``forward_only`` ``(N,)`` bool: robots that may
    not back up (the camera looks forwards; the planner's blind rear); they lead with the front, ``e`` of up to pi,
    and ``v = |u| max(cos(e), 0)``: a velocity behind them turns them in place until it lies ahead.

    Why: a robot whose target lies behind it would otherwise turn by up to pi at omega_max (3 s at the reference
    robots' pi/3 rad/s) before it moves; this one turns by at most pi/2 and moves while it turns. The turn always
    carries the error away from pi/2, so the choice of end does not flip back and forth.
    """
    velocity_xy = np.asarray(velocity_xy, dtype=float)
    x, y = velocity_xy[..., 0], velocity_xy[..., 1]
    speed = np.hypot(x, y)  # (N,)
    backwards = x < 0.0
    front = np.zeros_like(backwards) if forward_only is None else np.asarray(forward_only, dtype=bool)
    backwards &= ~front
    error = np.where(front, np.arctan2(y, x),  # (N,) of the end that leads: in [-pi/2, pi/2], at the front [-pi, pi]
                     np.arctan2(np.where(backwards, -y, y), np.abs(x)))
    v = np.where(backwards, -1.0, 1.0) * np.minimum(speed, v_max) * np.maximum(np.cos(error), 0.0)
    omega = omega_max * np.clip(error / REVERSIBLE_GAIN_ANGLE, -1.0, 1.0)
    moving = speed > 0.0
    return np.where(moving, v, 0.0), np.where(moving, omega, 0.0)


def to_unicycle(mapping: str, velocity_xy: np.ndarray, v_max: float, omega_max: float,
                look_ahead: float, forward_only: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``(v, omega)`` from a desired velocity ``(N, 2)`` (m/s, body frame) by the mapping named ``mapping`` (one of
    :data:`MAPPINGS`; ``look_ahead`` serves the near-identity mapping only, ``forward_only`` the reversible one only,
    the heading mapping reads only the direction)."""
    if mapping == "near_identity":
        return near_identity_mapping(velocity_xy, look_ahead, v_max, omega_max)
    if mapping == "reversible":
        return reversible_mapping(velocity_xy, v_max, omega_max, forward_only)
    if mapping == "heading":
        return heading_error_mapping(velocity_xy, v_max, omega_max)
    raise ValueError(f"mapping must be one of {list(MAPPINGS)}, got {mapping!r}")
