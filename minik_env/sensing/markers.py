"""The ArUco marker cube every minik robot carries (seed section 3.4.4, Fig. 13-14).

Side s = 1, 2, 3, 4 (front, right, back, left) of robot r carries marker id ``4 r + s``; its outward normal points at
``theta + SIDE_NORMAL_ANGLES[s - 1]`` and its centre lies ``marker_offset`` from the robot centre along that normal.
"""

from __future__ import annotations

import numpy as np

from minik_env.geometry import rotate

SIDES = (1, 2, 3, 4)
#: Outward normal of each side relative to the robot heading, shape (4,).
SIDE_NORMAL_ANGLES = np.array([0.0, -np.pi / 2, np.pi, np.pi / 2])


def marker_id(robot: int | np.ndarray, side: int | np.ndarray) -> int | np.ndarray:
    """Marker id of a robot's side (sides 1..4)."""
    return 4 * np.asarray(robot) + np.asarray(side)


def robot_and_side(marker: int | np.ndarray) -> tuple[int | np.ndarray, int | np.ndarray]:
    """Inverse of :func:`marker_id`: ``robot = (id - 1) // 4``, ``side = (id - 1) % 4 + 1``."""
    marker = np.asarray(marker)
    return (marker - 1) // 4, (marker - 1) % 4 + 1


def face_centres(poses: np.ndarray, offset: float) -> np.ndarray:
    """World positions of the four face centres. poses ``(N, 3)`` -> ``(N, 4, 2)``."""
    normals = poses[:, None, 2] + SIDE_NORMAL_ANGLES[None, :]
    return poses[:, None, :2] + offset * np.stack([np.cos(normals), np.sin(normals)], axis=-1)


def face_normals(poses: np.ndarray) -> np.ndarray:
    """Outward normal angles of the four faces in the world. ``(N, 3)`` -> ``(N, 4)``."""
    return poses[:, None, 2] + SIDE_NORMAL_ANGLES[None, :]


def face_edges(poses: np.ndarray, offset: float, side_length: float, centres: np.ndarray | None = None,
               normals: np.ndarray | None = None) -> np.ndarray:
    """World positions of the two vertical edges of each face, ``(N, 4, 2, 2)``.

    Edge 0 is the marker's left edge as seen from in front of the face (looking against the normal), edge 1 its
    right edge; the marker's top-left image corner lies on edge 0. ``centres`` and ``normals``: the
    :func:`face_centres` and :func:`face_normals` of the same poses, when the caller has them already.
    """
    centres = face_centres(poses, offset) if centres is None else centres
    normals = face_normals(poses) if normals is None else normals
    # Looking at the face from outside, the viewer's left is the face normal rotated by -90 degrees.
    half = 0.5 * side_length
    left_dir = np.stack([np.cos(normals - np.pi / 2), np.sin(normals - np.pi / 2)], axis=-1)
    return np.stack([centres + half * left_dir, centres - half * left_dir], axis=-2)


def centre_from_marker(marker_xy: np.ndarray, marker_normal: np.ndarray, side: np.ndarray,
                       offset: float) -> tuple[np.ndarray, np.ndarray]:
    """Robot centre and heading from a marker's centre and outward normal (any frame, broadcast).

    The centre lies ``offset`` behind the face along the normal; heading = normal - side angle.
    """
    side_angle = SIDE_NORMAL_ANGLES[np.asarray(side) - 1]
    centre = marker_xy - offset * np.stack([np.cos(marker_normal), np.sin(marker_normal)], axis=-1)
    return centre, marker_normal - side_angle


def camera_poses(poses: np.ndarray, forward_offset: float) -> np.ndarray:
    """Camera poses: ``forward_offset`` ahead of the robot centre, same heading. ``(N, 3)`` -> ``(N, 3)``."""
    ahead = rotate(poses[:, 2], np.array([forward_offset, 0.0]))
    return np.concatenate([poses[:, :2] + ahead, poses[:, 2:3]], axis=-1)
