"""Image-based ArUco camera sensor (``sensor="aruco_image"``): render what a robot's camera sees, then detect.

The slow, faithful counterpart of the fast marker model: it reproduces the seed's ``detect_aruco_object`` package
(seed section 3.4.4) on a synthetic image instead of a Gazebo one, and is the ground truth the fast model's gates
and noise are calibrated against (``scripts/calibrate_sensor.py``, ``docs/sensing.md``).

Pipeline
    :func:`render_camera_view`  pinhole projection (fx, fy, cx, cy of :class:`CameraConfig`) of every target's cube
                                faces that are turned towards the camera: a white face ``2 * marker_offset`` wide
                                with the DICT_6X6_250 marker (``marker_side``) in its centre, warped with the
                                homography of its projected corners; painter's order far to near (nearer robots
                                occlude farther ones); rendered ``supersample`` times larger and area-averaged down
                                (anti-aliasing); optional gaussian blur and pixel noise; light-grey background.
    :func:`detect_markers`      ``cv2.aruco.ArucoDetector`` with sub-pixel corner refinement, one
                                ``cv2.solvePnP(SOLVEPNP_IPPE_SQUARE)`` per marker; marker centre and outward normal
                                in the observer's body frame.
    :func:`detect_image`        render + detect + marker id -> (robot, side) + centre/heading of the robot
                                (``markers.centre_from_marker``), faces of one robot averaged (seed: "takes their
                                averages"). Returns the fast model's :class:`Detection` records.

Conventions: camera frame x right, y down, z forward; the camera is ``forward_offset`` ahead of the robot centre,
optical axis along the heading, at the height of the marker centres (a marker centre projects to row ``cy``).
Pixel (u, v) has its centre at integer coordinates (OpenCV); at supersampling s the intrinsics are
``f * s`` and ``c * s + (s - 1) / 2`` so that area-averaging s x s blocks lands exactly on the nominal camera.
Target k of ``target_poses`` carries marker ids ``4 k + side``; the observer is not among the targets.
Faces with a corner closer than ``NEAR_PLANE`` to the camera plane are not drawn (no polygon clipping).
Speed: about 3.5 ms per :func:`detect_image` call for one observer and 4 targets, 7 ms with pixel noise (3 ms of
which is drawing the noise); see docs/sensing.md.
"""

from __future__ import annotations

import functools

import cv2
import numpy as np

from minik_env.config import CameraConfig, SensorConfig
from minik_env.geometry import wrap_angle
from minik_env.sensing.markers import (
    camera_poses,
    centre_from_marker,
    face_centres,
    face_edges,
    face_normals,
    marker_id,
    robot_and_side,
)
from minik_env.sensing.types import Detection

__all__ = ["BACKGROUND", "NEAR_PLANE", "detect_image", "detect_markers", "render_camera_view"]

BACKGROUND = 190  #: grey level of the empty scene
NEAR_PLANE = 0.05  #: m; faces with a corner nearer than this to the camera plane are skipped
_TEXTURE_PX_PER_CELL = 32  # texture resolution: marker cells (6 data + 2 border) of 32 x 32 texels


@functools.cache
def _dictionary(name: str) -> cv2.aruco.Dictionary:
    return cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, name))


@functools.cache
def _detector(name: str) -> cv2.aruco.ArucoDetector:
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    return cv2.aruco.ArucoDetector(_dictionary(name), params)


@functools.cache
def _face_texture(marker: int, dictionary: str, marker_side: float, face_side: float) -> np.ndarray:
    """A cube face as printed: the black marker (8 cells) centred on a white square of ``face_side`` metres."""
    marker_px = 8 * _TEXTURE_PX_PER_CELL
    face_px = max(marker_px, int(round(marker_px * face_side / marker_side)))
    face_px += (face_px - marker_px) % 2  # keep the marker exactly centred
    texture = np.full((face_px, face_px), 255, np.uint8)
    start = (face_px - marker_px) // 2
    texture[start:start + marker_px, start:start + marker_px] = cv2.aruco.generateImageMarker(
        _dictionary(dictionary), marker, marker_px, borderBits=1)
    return texture


def _intrinsics(camera: CameraConfig, scale: int = 1) -> np.ndarray:
    """Camera matrix at ``scale`` times the resolution (pixel centres at integers at every scale)."""
    shift = 0.5 * (scale - 1)
    return np.array([[camera.fx * scale, 0.0, camera.cx * scale + shift],
                     [0.0, camera.fy * scale, camera.cy * scale + shift],
                     [0.0, 0.0, 1.0]])


def _to_camera(camera_pose: np.ndarray, xy: np.ndarray, height: np.ndarray) -> np.ndarray:
    """World points (xy ``(..., 2)``, height above the camera ``(...)``) -> camera frame ``(..., 3)``."""
    d = xy - camera_pose[:2]
    c, s = np.cos(camera_pose[2]), np.sin(camera_pose[2])
    forward = c * d[..., 0] + s * d[..., 1]
    left = -s * d[..., 0] + c * d[..., 1]
    return np.stack([-left, -np.broadcast_to(height, forward.shape), forward], axis=-1)


def render_camera_view(observer_pose: np.ndarray, target_poses: np.ndarray, camera: CameraConfig,
                       supersample: int = 4, blur_sigma: float = 0.0, pixel_noise: float = 0.0,
                       rng: np.random.Generator | None = None) -> np.ndarray:
    """Grayscale ``(image_height, image_width)`` uint8 view of the observer's camera.

    observer_pose ``(3,)`` and target_poses ``(M, 3)`` are world poses; target k shows marker ids ``4 k + 1..4``.
    blur_sigma: gaussian blur of the final image in pixels; pixel_noise: std of additive gaussian noise in grey
    levels (drawn from ``rng``, a fresh default generator if None).
    """
    s = int(supersample)
    width, height = camera.image_width * s, camera.image_height * s
    image = np.full((height, width), BACKGROUND, np.uint8)
    targets = np.asarray(target_poses, float).reshape(-1, 3)
    cam = camera_poses(np.asarray(observer_pose, float)[None], camera.forward_offset)[0]
    if len(targets):
        face_side = max(2.0 * camera.marker_offset, camera.marker_side)
        half = 0.5 * face_side
        edges = face_edges(targets, camera.marker_offset, face_side)  # (M, 4, edge, 2)
        # corners in texture order: top-left, top-right, bottom-right, bottom-left
        corners_xy = edges[:, :, [0, 1, 1, 0], :]
        corners = _to_camera(cam, corners_xy, np.array([half, half, -half, -half]))  # (M, 4, 4, 3)
        to_camera = cam[:2] - face_centres(targets, camera.marker_offset)
        normals = face_normals(targets)
        facing = np.cos(normals) * to_camera[..., 0] + np.sin(normals) * to_camera[..., 1] > 0.0
        drawable = facing & (corners[..., 2] > NEAR_PLANE).all(axis=-1)
        k = _intrinsics(camera, s)
        uv = (corners[..., :2] / np.maximum(corners[..., 2:], NEAR_PLANE)) @ k[:2, :2].T + k[:2, 2]
        depth = np.hypot(*(targets[:, :2] - cam[:2]).T)
        for r in np.argsort(-depth, kind="stable"):  # painter's order: far to near
            for f in np.flatnonzero(drawable[r]):
                _draw_face(image, _face_texture(int(marker_id(int(r), int(f) + 1)), camera.aruco_dictionary,
                                                camera.marker_side, face_side), uv[r, f])
    if s > 1:
        image = cv2.resize(image, (camera.image_width, camera.image_height), interpolation=cv2.INTER_AREA)
    if blur_sigma > 0.0:
        image = cv2.GaussianBlur(image, (0, 0), blur_sigma)
    if pixel_noise > 0.0:
        rng = np.random.default_rng() if rng is None else rng
        noise = rng.standard_normal(image.shape, dtype=np.float32) * np.float32(pixel_noise)
        image = np.clip(image + noise, 0, 255).astype(np.uint8)
    return image


def _draw_face(image: np.ndarray, texture: np.ndarray, quad: np.ndarray) -> None:
    """Warp ``texture`` onto the image quad ``(4, 2)`` (TL, TR, BR, BL), in place, inside its bounding box only."""
    h, w = image.shape
    x0, y0 = np.maximum(np.floor(quad.min(axis=0)).astype(int), 0)
    x1, y1 = np.minimum(np.ceil(quad.max(axis=0)).astype(int) + 1, [w, h])
    if x1 <= x0 or y1 <= y0:
        return
    n = texture.shape[0]
    src = np.array([[-0.5, -0.5], [n - 0.5, -0.5], [n - 0.5, n - 0.5], [-0.5, n - 0.5]], np.float32)
    homography = cv2.getPerspectiveTransform(src, (quad - [x0, y0]).astype(np.float32))
    roi = image[y0:y1, x0:x1].copy()
    cv2.warpPerspective(texture, homography, (x1 - x0, y1 - y0), dst=roi, flags=cv2.INTER_LINEAR,
                        borderMode=cv2.BORDER_TRANSPARENT)
    image[y0:y1, x0:x1] = roi


def detect_markers(image: np.ndarray, camera: CameraConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """ArUco markers in a camera image, posed with IPPE_SQUARE.

    Returns ``ids (K,)``, marker centres in the observer's body frame ``(K, 2)`` (x forward, y left, from the robot
    centre) and the outward marker normals' angles in that frame ``(K,)``, in the detector's order.
    """
    corners, ids, _ = _detector(camera.aruco_dictionary).detectMarkers(image)
    if ids is None:
        return np.zeros(0, int), np.zeros((0, 2)), np.zeros(0)
    h = 0.5 * camera.marker_side
    object_points = np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]])
    k = _intrinsics(camera)
    centres, normals = np.zeros((len(ids), 3)), np.zeros((len(ids), 3))
    posed = np.zeros(len(ids), dtype=bool)
    for i, c in enumerate(corners):
        image_points = c.reshape(4, 2).astype(np.float64)
        for flags in (cv2.SOLVEPNP_IPPE_SQUARE, cv2.SOLVEPNP_ITERATIVE):
            # IPPE returns NaN, and success, for some nearly frontal squares; the iterative solver poses them
            ok, rvec, tvec = cv2.solvePnP(object_points, image_points, k, None, flags=flags)
            if ok and np.isfinite(rvec).all() and np.isfinite(tvec).all():
                centres[i] = tvec.ravel()
                normals[i] = cv2.Rodrigues(rvec)[0][:, 2]  # marker z axis points out of the face, towards the camera
                posed[i] = True
                break
    # camera (x right, y down, z forward) -> body (x forward, y left), camera forward_offset ahead of the centre
    xy = np.stack([centres[:, 2] + camera.forward_offset, -centres[:, 0]], axis=-1)
    ids = ids.ravel().astype(int)
    return ids[posed], xy[posed], np.arctan2(-normals[posed, 0], normals[posed, 2])  # a marker no solver posed is lost


def detect_image(observer_pose: np.ndarray, target_poses: np.ndarray, config: SensorConfig | None = None,
                 rng: np.random.Generator | None = None, return_image: bool = False, *, supersample: int = 4,
                 blur_sigma: float = 0.0, pixel_noise: float = 0.0,
                 ) -> list[Detection] | tuple[list[Detection], np.ndarray]:
    """Robots seen by the observer's camera, found in a rendered image (see the module card).

    Same records as the fast model: one :class:`Detection` per target index whose marker(s) decode, centre and
    heading in the observer's body frame, faces averaged. Gates and noise of ``config`` are not applied — range,
    view angle, occlusion and error come from the image itself; only ``config.camera`` is used. The keyword-only
    rendering options are those of :func:`render_camera_view` (noise drawn from ``rng``).
    """
    camera = (config or SensorConfig()).camera
    targets = np.asarray(target_poses, float).reshape(-1, 3)
    image = render_camera_view(observer_pose, targets, camera, supersample, blur_sigma, pixel_noise, rng)
    ids, xy, normal = detect_markers(image, camera)
    robot, side = robot_and_side(ids)
    keep = (ids >= 1) & (robot < len(targets))
    robot, side = robot[keep], side[keep]
    centre, heading = centre_from_marker(xy[keep], normal[keep], side, camera.marker_offset)
    detections = []
    for r in np.unique(robot):
        mine = robot == r
        mean_heading = np.arctan2(np.sin(heading[mine]).mean(), np.cos(heading[mine]).mean())
        x, y = centre[mine].mean(axis=0)
        detections.append(Detection(int(r), float(x), float(y), float(wrap_angle(mean_heading)),
                                    tuple(sorted(int(v) for v in side[mine]))))
    return (detections, image) if return_image else detections
