"""Image-based ArUco pipeline (minik_env.sensing.aruco_image): the seed's Gazebo table and basic behaviour."""

import cv2
import numpy as np
import pytest

from minik_env.config import CameraConfig
from minik_env.geometry import world_to_body, wrap_angle
from minik_env.sensing.aruco_image import BACKGROUND, detect_image, detect_markers, render_camera_view

CAMERA = CameraConfig()
ORIGIN = np.zeros(3)

#: seed section 4.2.1: real (x, y) -> Gazebo's calculated (x, y); the target's front face is turned to the observer
GAZEBO_TABLE = {(2, -2): (2.05, -2.04), (2, 0): (2.04, 0.04), (2, 2): (2.05, 2.05), (3, -2): (3.08, -2.05),
                (3, 2): (3.15, 2.12)}


def facing_observer(x: float, y: float, observer=ORIGIN) -> float:
    """Heading that turns a target's front face (normal = heading) to the observer."""
    return float(np.arctan2(observer[1] - y, observer[0] - x))


@pytest.mark.parametrize("target", list(GAZEBO_TABLE))
def test_gazebo_table(target):
    x, y = target
    # (2, +-2) lies at the very edge of the 98 deg field of view (marker cut by the border): turn 10 deg to it.
    observer = np.array([0.0, 0.0, np.sign(y) * np.radians(10.0) if x == 2 else 0.0])
    pose = np.array([[x, y, facing_observer(x, y)]])
    detections = detect_image(observer, pose)
    assert [d.index for d in detections] == [0]
    d = detections[0]
    assert d.faces == (1,)
    true_xy = world_to_body(observer, np.array([x, y], float))
    error = np.hypot(d.x - true_xy[0], d.y - true_xy[1])
    seed_error = np.hypot(*(np.subtract(GAZEBO_TABLE[target], target)))
    assert error < 0.10, f"{target}: position error {error:.3f} m (seed's Gazebo: {seed_error:.3f} m)"
    heading_error = abs(wrap_angle(d.heading - (pose[0, 2] - observer[2])))
    assert heading_error < np.radians(4.0), f"{target}: heading error {np.degrees(heading_error):.2f} deg"


def test_ids_decode_to_robot_and_side():
    # target 0 shows its right side (2), target 1 its back (3), target 2 its left (4) to the observer
    xy = np.array([[2.0, -0.8], [2.5, 0.8], [1.5, 0.0]])
    side_angle = {2: -np.pi / 2, 3: np.pi, 4: np.pi / 2}
    sides = (2, 3, 4)
    poses = np.array([[x, y, facing_observer(x, y) - side_angle[s]] for (x, y), s in zip(xy, sides)])
    detections = detect_image(ORIGIN, poses)
    assert [d.index for d in detections] == [0, 1, 2]
    for d, s, pose in zip(detections, sides, poses):
        assert d.faces == (s,)
        assert np.hypot(d.x - pose[0], d.y - pose[1]) < 0.06
        # the normal of a ~20 px marker is good to a few degrees (4.9 deg for target 0)
        assert abs(wrap_angle(d.heading - pose[2])) < np.radians(6.0)


def test_two_faces_are_merged():
    pose = np.array([[2.0, 0.0, np.pi + np.radians(30.0)]])  # front face at 30 deg, right face at 60 deg
    (d,) = detect_image(ORIGIN, pose)
    assert d.faces == (1, 2)
    assert np.hypot(d.x - 2.0, d.y) < 0.06
    assert abs(wrap_angle(d.heading - pose[0, 2])) < np.radians(4.0)


def test_target_behind_is_not_detected():
    pose = np.array([[-2.0, 0.0, 0.0]])  # facing the observer, but behind it
    detections, image = detect_image(ORIGIN, pose, return_image=True)
    assert detections == []
    assert np.all(image == BACKGROUND)


def test_occluded_target_is_not_detected():
    poses = np.array([[3.0, 0.0, np.pi], [1.5, 0.0, np.pi]])  # robot 1 stands between the observer and robot 0
    assert [d.index for d in detect_image(ORIGIN, poses)] == [1]
    assert [d.index for d in detect_image(ORIGIN, poses[:1])] == [0]


def test_image_shape_dtype_and_seeded_noise():
    pose = np.array([[2.0, 0.3, np.pi]])
    image = render_camera_view(ORIGIN, pose, CAMERA)
    assert image.shape == (CAMERA.image_height, CAMERA.image_width) and image.dtype == np.uint8
    assert image.min() == 0 and image.max() == 255  # black marker cells, white quiet zone
    a = render_camera_view(ORIGIN, pose, CAMERA, blur_sigma=0.7, pixel_noise=3.0, rng=np.random.default_rng(1))
    b = render_camera_view(ORIGIN, pose, CAMERA, blur_sigma=0.7, pixel_noise=3.0, rng=np.random.default_rng(1))
    assert np.array_equal(a, b) and not np.array_equal(a, image)
    detections = detect_image(ORIGIN, pose, rng=np.random.default_rng(2), blur_sigma=0.7, pixel_noise=3.0)
    assert [d.index for d in detections] == [0]


@pytest.mark.parametrize("supersample", [1, 4, 8])
def test_pixel_centre_convention(supersample):
    """A marker centred on the optical axis images at (cx, cy): its detected corners average there."""
    pose = np.array([[1.45, 0.0, np.pi]])  # marker 1.15 m ahead of the camera, 36 px wide
    image = render_camera_view(ORIGIN, pose, CAMERA, supersample=supersample)
    detector = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_6X6_250))
    corners, ids, _ = detector.detectMarkers(image)
    assert ids.ravel().tolist() == [1]
    np.testing.assert_allclose(corners[0].reshape(4, 2).mean(axis=0), [CAMERA.cx, CAMERA.cy], atol=0.05)


def test_nearly_frontal_marker_is_posed():
    # with OpenCV 5.1 IPPE_SQUARE returns NaN (and success) for this render; the iterative fallback poses it
    target = np.array([[2.21897098, -0.58468718, 2.8661764021434237]])
    (detection,) = detect_image(ORIGIN, target)
    assert np.hypot(detection.x - target[0, 0], detection.y - target[0, 1]) < 0.06
    assert abs(wrap_angle(detection.heading - target[0, 2])) < 0.4


def test_a_marker_no_solver_poses_is_dropped_and_ippe_nan_falls_back(monkeypatch):
    import minik_env.sensing.aruco_image as aruco

    image = render_camera_view(ORIGIN, np.array([[2.0, 0.3, np.pi]]), CAMERA)
    expected = detect_markers(image, CAMERA)
    solve = cv2.solvePnP

    def failing(*args, flags, fail=(cv2.SOLVEPNP_IPPE_SQUARE,)):
        ok, rvec, tvec = solve(*args, flags=flags)
        return (True, rvec * np.nan, tvec * np.nan) if flags in fail else (ok, rvec, tvec)

    monkeypatch.setattr(aruco.cv2, "solvePnP", failing)
    ids, xy, normal = detect_markers(image, CAMERA)  # IPPE "fails": the iterative solver poses the marker
    assert list(ids) == list(expected[0]) and np.allclose(xy, expected[1], atol=0.02)
    monkeypatch.setattr(aruco.cv2, "solvePnP",
                        lambda *a, flags: failing(*a, flags=flags,
                                                  fail=(cv2.SOLVEPNP_IPPE_SQUARE, cv2.SOLVEPNP_ITERATIVE)))
    ids, xy, normal = detect_markers(image, CAMERA)
    assert ids.size == 0 and xy.shape == (0, 2) and normal.shape == (0,)
