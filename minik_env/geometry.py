"""Small pure functions for planar rigid-body geometry (SE(2)).

Conventions used throughout minik:
- a pose is ``(x, y, theta)``; theta is measured from +x, counter-clockwise, in radians;
- a robot's *body frame* has x forward and y to the left;
- a transform ``(theta, d)`` maps a point ``p`` of frame B to frame A as ``R(theta) @ p + d``.

All functions broadcast over leading axes: shapes are given as ``(..., k)``.
"""

from __future__ import annotations

import numpy as np


def wrap_angle(angle: np.ndarray | float) -> np.ndarray | float:
    """Wrap angles to [-pi, pi)."""
    return (np.asarray(angle) + np.pi) % (2.0 * np.pi) - np.pi


def rotate(theta: np.ndarray | float, points: np.ndarray) -> np.ndarray:
    """Rotate points ``(..., 2)`` by ``theta`` (broadcast against ``points[..., 0]``)."""
    c, s = np.cos(theta), np.sin(theta)
    x, y = points[..., 0], points[..., 1]
    return np.stack([c * x - s * y, s * x + c * y], axis=-1)


def world_to_body(poses: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Express world points in body frames.

    poses: ``(..., 3)``; points: ``(..., 2)`` (broadcast). Returns ``(..., 2)``.
    """
    return rotate(-poses[..., 2], points - poses[..., :2])


def placement_errors(placed: np.ndarray, known: np.ndarray, poses: np.ndarray) -> np.ndarray:
    """Error (m) of where each robot i places each robot j relative to itself, ``(..., N, N)``, NaN where i does not
    know j and on the diagonal.

    placed ``(..., N, N, 2)``: j in i's body frame as i estimates it (``Estimates.rel``: its completed position of j
    taken through i's own odometry); known ``(..., N, N)``; poses ``(..., N, 3)``: the true world poses. A jump of i's
    own odometry (a wall pushing it sideways unseen) moves i and its estimates alike and counts only where it makes
    the placement wrong. With exact odometry it is the error of j's position in i's initial frame.
    """
    truth = world_to_body(poses[..., :, None, :], poses[..., None, :, :2])
    errors = np.where(known, np.linalg.norm(placed - truth, axis=-1), np.nan)
    n = errors.shape[-1]
    errors[..., np.arange(n), np.arange(n)] = np.nan
    return errors


def body_to_world(poses: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Inverse of :func:`world_to_body`."""
    return rotate(poses[..., 2], points) + poses[..., :2]


def relative_positions(poses: np.ndarray) -> np.ndarray:
    """``rel[i, j]`` = position of robot j in robot i's body frame. poses ``(N, 3)`` -> ``(N, N, 2)``."""
    return world_to_body(poses[:, None, :], poses[None, :, :2])


def pairwise_distances(positions: np.ndarray) -> np.ndarray:
    """Euclidean distance matrix, ``(N, 2)`` -> ``(N, N)``."""
    diff = positions[:, None, :] - positions[None, :, :]
    return np.sqrt(np.einsum("ijk,ijk->ij", diff, diff))


def compose(t_ab: tuple[np.ndarray, np.ndarray], t_bc: tuple[np.ndarray, np.ndarray]):
    """Compose transforms: (A<-B) o (B<-C) = A<-C. Each is ``(theta, d)`` with d ``(..., 2)``."""
    th_ab, d_ab = t_ab
    th_bc, d_bc = t_bc
    return wrap_angle(th_ab + th_bc), d_ab + rotate(th_ab, d_bc)


def invert(t_ab: tuple[np.ndarray, np.ndarray]):
    """Invert a transform: (A<-B)^-1 = B<-A, i.e. ``d_ba = -R(-theta) d_ab`` (seed eq. 11)."""
    th, d = t_ab
    return wrap_angle(-th), -rotate(-th, d)


def apply(t_ab: tuple[np.ndarray, np.ndarray], points: np.ndarray) -> np.ndarray:
    """Map points of frame B to frame A (seed eq. 25)."""
    th, d = t_ab
    return rotate(th, points) + d
