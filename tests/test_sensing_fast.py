"""Tests of the fast marker sensor model and its noise models (minik_env.sensing.fast, minik_env.sensing.noise)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from minik_env.config import SensorConfig
from minik_env.geometry import relative_positions, wrap_angle
from minik_env.sensing import Detection, DetectionBatch, detect, detect_all, visible_faces

EXACT = SensorConfig(noise_model="none", heading_noise=0.0)
CAM = EXACT.camera
SIDE_ANGLES = (0.0, -math.pi / 2, math.pi, math.pi / 2)


def config(**changes) -> SensorConfig:
    return dataclasses.replace(EXACT, **changes)


def truth(poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """True centres (N, N, 2) of j in i's body frame and headings (N, N) of j relative to i."""
    return relative_positions(poses), wrap_angle(poses[None, :, 2] - poses[:, None, 2])


def to_camera(cam: tuple[float, float, float], px: float, py: float) -> tuple[float, float]:
    dx, dy = px - cam[0], py - cam[1]
    c, s = math.cos(cam[2]), math.sin(cam[2])
    return c * dx + s * dy, -s * dx + c * dy


def camera_of(pose: np.ndarray) -> tuple[float, float, float]:
    x, y, theta = pose
    return x + CAM.forward_offset * math.cos(theta), y + CAM.forward_offset * math.sin(theta), theta


def face_of(pose: np.ndarray, f: int) -> tuple[float, float, float]:
    """Centre and outward normal angle of face f (0..3) of a robot."""
    normal = pose[2] + SIDE_ANGLES[f]
    return pose[0] + CAM.marker_offset * math.cos(normal), pose[1] + CAM.marker_offset * math.sin(normal), normal


def hidden(poses: np.ndarray, i: int, j: int, f: int, radius: float) -> bool:
    """Whether the segment from i's camera to the centre of face f of j passes through a third robot's disc."""
    cam, (px, py, _) = camera_of(poses[i]), face_of(poses[j], f)
    sx, sy = px - cam[0], py - cam[1]
    for k in range(len(poses)):
        if k in (i, j):
            continue
        ox, oy = poses[k, 0] - cam[0], poses[k, 1] - cam[1]
        t = min(1.0, max(0.0, (ox * sx + oy * sy) / (sx * sx + sy * sy)))
        if math.hypot(t * sx - ox, t * sy - oy) < radius:
            return True
    return False


def reference_faces(poses: np.ndarray, cfg: SensorConfig) -> np.ndarray:
    """Scalar re-implementation of the visibility gates, (N, N, 4) bool, one triple at a time."""
    n = len(poses)
    out = np.zeros((n, n, 4), dtype=bool)
    for i, j, f in np.ndindex(n, n, 4):
        if i == j:
            continue
        cam = camera_of(poses[i])
        px, py, normal = face_of(poses[j], f)
        half = CAM.marker_side / 2
        edges = [to_camera(cam, px + sgn * half * math.sin(normal), py - sgn * half * math.cos(normal))
                 for sgn in (1, -1)]
        in_fov = all(e[0] > 0 and abs(math.atan2(e[1], e[0])) <= CAM.horizontal_fov / 2 for e in edges)
        depth, lateral = to_camera(cam, px, py)
        dist = math.hypot(depth, lateral)
        cos_view = (math.cos(normal) * (cam[0] - px) + math.sin(normal) * (cam[1] - py)) / dist
        pixels = CAM.fx * CAM.marker_side * cos_view / depth if depth > 0 else 0.0
        view_angle = math.acos(max(-1.0, min(1.0, cos_view)))
        out[i, j, f] = (in_fov and dist <= cfg.max_range and view_angle <= cfg.max_view_angle
                        and pixels >= cfg.min_pixel_size and not hidden(poses, i, j, f, cfg.occlusion_radius))
    return out


@st.composite
def scenes(draw, max_robots: int = 6, half_width: float = 3.0) -> np.ndarray:
    """Non-overlapping robots (centres >= 2 * occlusion_radius apart) in a square."""
    n = draw(st.integers(2, max_robots))
    coord = st.floats(-half_width, half_width, allow_nan=False)
    angle = st.floats(-math.pi, math.pi, allow_nan=False)
    poses = np.array([[draw(coord), draw(coord), draw(angle)] for _ in range(n)])
    d = np.linalg.norm(poses[:, None, :2] - poses[None, :, :2], axis=-1)
    assume(np.all(d[~np.eye(n, dtype=bool)] >= 2 * EXACT.occlusion_radius))
    return poses


def single(observer, target, cfg=EXACT) -> list[Detection]:
    return detect(np.array(observer, dtype=float), np.array([target], dtype=float), cfg)


# ---------------------------------------------------------------------------------------------------------- exactness

def test_noiseless_detection_is_exact_single_face():
    (d,) = single([0.3, -0.2, 0.4], [0.3 + 2 * math.cos(0.5), -0.2 + 2 * math.sin(0.5), 0.4 + math.pi])
    assert d.faces == (1,)
    assert d.x == pytest.approx(2 * math.cos(0.1), abs=1e-9)
    assert d.y == pytest.approx(2 * math.sin(0.1), abs=1e-9)
    assert abs(wrap_angle(d.heading - math.pi)) < 1e-9


def test_noiseless_two_face_merge_is_exact():
    (d,) = single([0.0, 0.0, 0.0], [2.0, 0.3, 0.8])
    assert d.faces == (3, 4)
    assert (d.x, d.y) == (pytest.approx(2.0, abs=1e-9), pytest.approx(0.3, abs=1e-9))
    assert d.heading == pytest.approx(0.8, abs=1e-9)


@settings(max_examples=150, deadline=None)
@given(scenes())
def test_noiseless_batch_equals_truth(poses):
    batch = detect_all(poses, EXACT)
    rel, heading = truth(poses)
    seen = batch.seen
    np.testing.assert_allclose(batch.rel[seen], rel[seen], atol=1e-9, rtol=0)
    assert np.all(np.abs(wrap_angle(batch.heading[seen] - heading[seen])) < 1e-9)
    assert np.array_equal(seen, batch.faces.any(axis=-1))


# --------------------------------------------------------------------------------------------------------- properties

@settings(max_examples=200, deadline=None)
@given(scenes())
def test_visibility_matches_scalar_reference(poses):
    assert np.array_equal(visible_faces(poses, EXACT), reference_faces(poses, EXACT))


@settings(max_examples=200, deadline=None)
@given(scenes(max_robots=8, half_width=4.0), st.integers(0, 2 ** 32 - 1))
def test_never_reports_hidden_robots(poses, seed):
    cfg = SensorConfig(dropout_rate=0.1, outlier_rate=0.1)  # noise never changes what is seen
    batch = detect_all(poses, cfg, np.random.default_rng(seed))
    n = len(poses)
    assert not batch.seen[np.arange(n), np.arange(n)].any()
    rel = relative_positions(poses)  # (N, N, 2) centre of j in i's body frame
    depth = rel[..., 0] - CAM.forward_offset
    assert not batch.seen[depth <= 0].any(), "a robot behind the camera was reported"
    gap = np.linalg.norm(rel - np.array([CAM.forward_offset, 0.0]), axis=-1) - CAM.marker_offset
    assert not batch.seen[gap > cfg.max_range].any(), "a robot out of range was reported"
    for i, j in np.ndindex(n, n):
        if i != j and all(hidden(poses, i, j, f, cfg.occlusion_radius) for f in range(4)):
            assert not batch.seen[i, j], "a robot hidden behind others was reported"


@settings(max_examples=100, deadline=None)
@given(scenes())
def test_detect_matches_detect_all(poses):
    batch = detect_all(poses, EXACT)
    for i in range(len(poses)):
        others = [j for j in range(len(poses)) if j != i]
        single_view = detect(poses[i], poses[others], EXACT)
        expected = batch.for_observer(i)
        assert [others[d.index] for d in single_view] == [d.index for d in expected]
        for a, b in zip(single_view, expected, strict=True):
            assert a.faces == b.faces
            assert (a.x, a.y) == pytest.approx((b.x, b.y), abs=1e-12)
            assert abs(wrap_angle(a.heading - b.heading)) < 1e-12


# ------------------------------------------------------------------------------------------------------------- scenes

def test_target_ahead_facing_observer_shows_front_face():
    (d,) = single([0.0, 0.0, 0.0], [2.0, 0.0, math.pi])
    assert d.index == 0 and d.faces == (1,)
    assert (d.x, d.y) == (pytest.approx(2.0), pytest.approx(0.0))


def test_target_facing_away_shows_back_face():
    (d,) = single([0.0, 0.0, 0.0], [2.0, 0.0, 0.0])
    assert d.faces == (3,)
    assert d.heading == pytest.approx(0.0, abs=1e-12)


def test_range_gate():
    cfg = config(max_range=3.0)
    # Front face 0.3 m nearer the camera than the centre (camera offset + marker offset).
    assert single([0.0, 0.0, 0.0], [3.25, 0.0, math.pi], cfg)
    assert not single([0.0, 0.0, 0.0], [3.35, 0.0, math.pi], cfg)
    assert not single([0.0, 0.0, 0.0], [4.5, 0.0, math.pi])  # beyond the default max_range


def test_pixel_size_gate():
    # 278 px * 0.15 m / 12 px = 3.475 m head-on: a 12 px gate binds before max_range = 4.
    assert single([0.0, 0.0, 0.0], [3.45 + 0.3, 0.0, math.pi], config(min_pixel_size=12.0))
    assert not single([0.0, 0.0, 0.0], [3.50 + 0.3, 0.0, math.pi], config(min_pixel_size=12.0))
    assert single([0.0, 0.0, 0.0], [3.50 + 0.3, 0.0, math.pi], config(min_pixel_size=11.0))
    # the calibrated default (10 px) allows 4.17 m head-on, so max_range = 4 m binds instead
    assert single([0.0, 0.0, 0.0], [3.50 + 0.3, 0.0, math.pi])


def test_view_angle_gate():
    # Target 2 m ahead, turned by `turn` from facing the camera; the front face is then seen about 4.5 deg more
    # obliquely than `turn` (its centre is off the observer's axis). The pixel gate is off to isolate the view angle.
    cfg = config(min_pixel_size=0.0)
    for turn, front_seen in ((55, True), (80, False)):
        faces = single([0.0, 0.0, 0.0], [2.0, 0.0, math.pi + math.radians(turn)], cfg)[0].faces
        assert (1 in faces) is front_seen and 2 in faces  # the right side is seen at 90 - turn (+-4.5) deg
    assert single([0.0, 0.0, 0.0], [2.0, 0.0, math.pi + math.radians(45)])[0].faces == (1, 2)


def test_third_robot_between_blocks():
    observer, target, blocker = [0.0, 0.0, 0.0], [2.0, 0.0, math.pi], [1.0, 0.0, 0.3]
    assert [d.index for d in detect(np.array(observer), np.array([target, blocker]), EXACT)] == [1]
    batch = detect_all(np.array([observer, target, blocker]), EXACT)
    assert not batch.seen[0, 1] and not batch.seen[1, 0]
    assert batch.seen[0, 2]
    # Moved 0.5 m aside it no longer blocks.
    assert detect(np.array(observer), np.array([target, [1.0, 0.5, 0.3]]), EXACT)[0].index == 0


def test_observer_does_not_occlude_its_own_view():
    # Robot 0 looks at robot 1 straight through nothing; robot 2 sits right behind robot 0 and must not block.
    batch = detect_all(np.array([[0.0, 0.0, 0.0], [2.0, 0.0, math.pi], [-0.5, 0.0, 0.0]]), EXACT)
    assert batch.seen[0, 1]
    assert not batch.seen[2, 1]  # robot 2 looks at robot 1 through robot 0's body


@pytest.mark.parametrize("bearing_deg, seen", [(0, True), (30, True), (45, True), (60, False), (100, False),
                                                (-100, False), (180, False)])
def test_field_of_view(bearing_deg, seen):
    b = math.radians(bearing_deg)
    target = [2 * math.cos(b) + 0.15, 2 * math.sin(b), b + math.pi]  # 2 m from the camera, facing it
    assert bool(single([0.0, 0.0, 0.0], target)) is seen


def test_face_must_be_wholly_inside_field_of_view():
    # Face centre 2 m from the camera, facing it, at bearing fov/2 (outer edge outside) or 0.05 rad inside (the
    # edges are +-0.019 rad off the centre).
    for bearing, seen in ((CAM.horizontal_fov / 2, False), (CAM.horizontal_fov / 2 - 0.05, True)):
        target = [0.15 + 2.15 * math.cos(bearing), 2.15 * math.sin(bearing), bearing + math.pi]
        assert bool(single([0.0, 0.0, 0.0], target)) is seen


def test_batch_layout():
    poses = np.array([[0.0, 0.0, 0.0], [2.0, 0.0, math.pi], [5.0, 5.0, 0.0]])
    batch = detect_all(poses, EXACT)
    assert isinstance(batch, DetectionBatch)
    assert batch.seen.shape == (3, 3) and batch.rel.shape == (3, 3, 2)
    assert batch.heading.shape == (3, 3) and batch.faces.shape == (3, 3, 4)
    assert batch.seen.tolist() == [[False, True, False], [True, False, False], [False, False, False]]
    assert np.all(batch.rel[~batch.seen] == 0) and np.all(batch.heading[~batch.seen] == 0)


# -------------------------------------------------------------------------------------------------------------- noise

FACING = np.array([[0.0, 0.0, 0.0], [2.0, 0.0, math.pi]])  # each sees the other's front face, 1.7 m camera-marker


def errors(poses: np.ndarray, cfg: SensorConfig, runs: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Stacked position (M, 2) and heading (M,) errors of every detection over ``runs`` calls."""
    rng = np.random.default_rng(seed)
    rel, heading = truth(poses)
    pos_err, head_err = [], []
    for _ in range(runs):
        batch = detect_all(poses, cfg, rng)
        pos_err.append(batch.rel[batch.seen] - rel[batch.seen])
        head_err.append(wrap_angle(batch.heading[batch.seen] - heading[batch.seen]))
    return np.concatenate(pos_err), np.concatenate(head_err)


def test_gaussian_relative_std_scales_with_distance():
    for gap in (2.0, 3.0):
        poses = np.array([[0.0, 0.0, 0.0], [gap, 0.0, math.pi]])
        err, _ = errors(poses, config(noise_model="gaussian_relative", noise_level=0.05), runs=4000)
        expected = 0.05 * (gap - 0.3)  # camera-to-marker distance
        assert np.all(np.abs(err.std(axis=0) / expected - 1) < 0.1), (err.std(axis=0), expected)
        assert np.all(np.abs(err.mean(axis=0)) < 0.1 * expected)


def test_uniform_is_bounded():
    for a in (0.1, 0.5):
        err, _ = errors(FACING, config(noise_model="uniform", noise_level=a), runs=2000)
        assert np.all(np.abs(err) <= a + 1e-12)
        assert np.all(np.abs(err).max(axis=0) > 0.95 * a)
        assert np.all(np.abs(err.std(axis=0) / (a / math.sqrt(3)) - 1) < 0.1)


def test_stereo_depth_std_grows_with_square_of_depth():
    cfg = config(noise_model="stereo", noise_level=0.5)
    stds = {}
    for depth in (1.0, 2.0):
        poses = np.array([[0.0, 0.0, 0.0], [depth + 0.3, 0.0, math.pi]])  # marker `depth` ahead of the camera
        err, _ = errors(poses, cfg, runs=4000)
        stds[depth] = err.std(axis=0)
        expected = depth ** 2 * 0.5 / (CAM.fx * CAM.stereo_baseline)
        assert abs(stds[depth][0] / expected - 1) < 0.1
        assert abs(stds[depth][1] / (depth * 0.5 / CAM.fx) - 1) < 0.1  # lateral: small pixel error
    assert 3.6 < stds[2.0][0] / stds[1.0][0] < 4.4


def test_heading_noise_std():
    _, head_err = errors(FACING, config(heading_noise=0.05), runs=3000)
    assert abs(head_err.std() / 0.05 - 1) < 0.1


def test_range_bias_pushes_markers_outwards():
    (d,) = single([0.0, 0.0, 0.0], [2.0, 0.0, math.pi], config(range_bias_px=0.4))
    marker = 1.7 * (1 + 0.4 * 1.7 / (CAM.fx * CAM.marker_side))  # camera-to-marker 1.7 m, stretched along its ray
    assert d.x == pytest.approx(CAM.forward_offset + marker + CAM.marker_offset) and d.y == pytest.approx(0.0)
    oblique = np.array([[0.0, 0.0, 0.0], [2.0, 1.0, math.pi + 0.3]])
    batch = detect_all(oblique, config(range_bias_px=0.4))
    heading = batch.heading[0, 1]  # exact: the bias moves the marker along its ray and leaves the normal alone
    assert heading == pytest.approx(math.pi + 0.3 - 2 * math.pi)
    measured = batch.rel[0, 1] - [CAM.forward_offset, 0.0] + CAM.marker_offset * np.array([math.cos(heading),
                                                                                         math.sin(heading)])
    true = single_marker(oblique)
    scale = 1 + 0.4 * np.hypot(*true) / (CAM.fx * CAM.marker_side)
    assert measured == pytest.approx(true * scale, abs=1e-12)


def test_soft_pixel_gate_decodes_at_the_logistic_rate():
    rng = np.random.default_rng(4)
    for width, softness in ((10.0, 1.5), (12.0, 1.5), (10.0, 4.0)):
        # a marker of exactly `width` px head-on: 10 px at fx side / 10 = 4.17 m from the camera
        poses = np.array([[0.0, 0.0, 0.0], [CAM.fx * CAM.marker_side / width + 0.3, 0.0, math.pi]])
        cfg = config(max_range=6.0, min_pixel_size=10.0, detection_softness_px=softness)
        rate = np.mean([detect_all(poses, cfg, rng).seen[0, 1] for _ in range(4000)])
        assert rate == pytest.approx(1.0 / (1.0 + math.exp(-(width - 10.0) / softness)), abs=0.025)
    near = np.array([[0.0, 0.0, 0.0], [CAM.fx * CAM.marker_side / 10.5 + 0.3, 0.0, math.pi]])  # 10.5 px
    far = np.array([[0.0, 0.0, 0.0], [CAM.fx * CAM.marker_side / 9.5 + 0.3, 0.0, math.pi]])  # 9.5 px
    assert visible_faces(near, cfg)[0, 1, 0] and not visible_faces(far, cfg)[0, 1, 0]  # noise-free: the 50 % gate


def test_image_matched_terms_are_validated_and_match_the_calibration():
    import json
    from pathlib import Path

    from minik_env.sensing.fast import IMAGE_MATCHED

    for bad in ({"range_bias_px": -0.1}, {"detection_softness_px": -1.0}, {"flip_cue_px": -0.5},
                {"flip_softness_px": 0.0}, {"flip_softness_px": float("nan")}):
        with pytest.raises(ValueError, match=next(iter(bad))):
            config(**bad)
    fit = json.loads((Path(__file__).resolve().parents[1] / "docs/data/sensor_calibration_noiseless.json")
                     .read_text())["image_matched"]
    fitted = {**{k: fit[k] for k in ("max_range", "min_pixel_size", "detection_softness_px", "range_bias_px",
                                     "flip_cue_px", "flip_softness_px", "noise_level")},
              "max_view_angle": math.radians(fit["max_view_angle_deg"]), "heading_noise": fit["heading_noise_rad"]}
    for name, value in fitted.items():  # the shipped constants are the fit, to 3 significant digits
        assert IMAGE_MATCHED[name] == pytest.approx(value, rel=2e-3), name


def test_normal_flips_mirror_about_the_line_of_sight():
    rng = np.random.default_rng(5)
    for distance, cue_50 in ((3.0, 0.5), (3.0, 0.1), (1.0, 0.5)):
        poses = np.array([[0.0, 0.0, 0.0], [distance + 0.3, 0.0, math.pi + math.radians(35.0)]])
        # only the front face (35 deg from the line of sight; the left face is at 55 deg)
        cfg = config(max_range=6.0, max_view_angle=math.radians(45.0), flip_cue_px=cue_50, flip_softness_px=0.1)
        head = np.array([detect_all(poses, cfg, rng).heading[0, 1] for _ in range(3000)])
        marker = single_marker(poses)
        sight = math.atan2(-marker[1], -marker[0])  # marker -> camera
        view = poses[1, 2] - sight  # the view angle, signed
        error = wrap_angle(head - poses[1, 2])
        flipped = np.isclose(error, wrap_angle(-2 * view))
        assert np.all(flipped | np.isclose(error, 0.0, atol=1e-9))  # the mirror solution or the true one
        cue = (CAM.fx * CAM.marker_side / np.hypot(*marker)) ** 2 * abs(math.sin(view)) / CAM.fx
        assert flipped.mean() == pytest.approx(0.5 / (1.0 + math.exp(-(cue_50 - cue) / 0.1)), abs=0.03)


def single_marker(poses: np.ndarray) -> np.ndarray:
    """Camera-frame centre of robot 1's front face seen from robot 0 at the origin facing +x."""
    face = poses[1, :2] + CAM.marker_offset * np.array([math.cos(poses[1, 2]), math.sin(poses[1, 2])])
    return face - [CAM.forward_offset, 0.0]


def test_dropout_rate_is_honoured():
    rng = np.random.default_rng(3)
    cfg = config(dropout_rate=0.3)
    seen = np.array([detect_all(FACING, cfg, rng).seen[[0, 1], [1, 0]] for _ in range(5000)])
    assert abs(seen.mean() - 0.7) < 0.02


def test_outliers_rate_and_spread():
    cfg = config(outlier_rate=0.2, outlier_scale=2.0)
    err, head_err = errors(FACING, cfg, runs=5000)
    gross = np.any(np.abs(err) > 1e-9, axis=-1) | (np.abs(head_err) > 1e-9)
    assert abs(gross.mean() - 0.2) < 0.02
    assert np.all(np.abs(err) <= 2.0)
    assert np.abs(err[gross]).max() > 1.9


def test_seeded_rng_is_deterministic():
    poses = np.array([[0.0, 0.0, 0.0], [2.0, 0.3, 2.5], [1.0, 1.5, -1.0], [-1.0, 0.5, -0.5]])
    cfg = SensorConfig(dropout_rate=0.2, outlier_rate=0.1)
    a, b = detect_all(poses, cfg, np.random.default_rng(7)), detect_all(poses, cfg, np.random.default_rng(7))
    c = detect_all(poses, cfg, np.random.default_rng(8))
    for field in ("seen", "rel", "heading", "faces"):
        assert np.array_equal(getattr(a, field), getattr(b, field))
    assert not np.array_equal(a.rel, c.rel)


def test_rng_none():
    assert np.array_equal(detect_all(FACING, EXACT).rel, detect_all(FACING, EXACT).rel)  # noise-free: deterministic
    noisy = SensorConfig()
    assert not np.array_equal(detect_all(FACING, noisy).rel, detect_all(FACING, noisy).rel)


def test_unknown_noise_model_is_rejected():
    with pytest.raises(ValueError, match="noise_model"):
        detect_all(FACING, config(noise_model="laplace"))


def test_env_config_sets_the_sensor_gates_and_outlier_scale():
    from minik_env.config import DEFAULT_NOISE_LEVEL, EnvConfig, SensorConfig

    default = EnvConfig()
    assert default.sensor_config() == SensorConfig(occlusion_radius=default.radius)  # one source of the defaults
    assert DEFAULT_NOISE_LEVEL["gaussian_relative"] == SensorConfig.noise_level == default.sensor_config().noise_level
    changed = EnvConfig(max_range=1.0, min_pixel_size=25.0, max_view_angle=0.3, outlier_scale=0.5).sensor_config()
    assert (changed.max_range, changed.min_pixel_size, changed.max_view_angle, changed.outlier_scale) == (
        1.0, 25.0, 0.3, 0.5)

    def seen(poses, **kwargs) -> bool:
        cfg = EnvConfig(noise_model="none", **kwargs).sensor_config()
        return bool(detect_all(np.array(poses, dtype=float), cfg, np.random.default_rng(0)).seen[0, 1])

    facing = [[0.0, 0.0, 0.0], [2.0, 0.0, math.pi]]  # 2 m ahead, a face turned to the camera
    assert seen(facing) and not seen(facing, max_range=1.0) and seen(facing, max_range=2.5)
    # 278 px * 0.15 m / (2 m - 0.15 m - 0.15 m) = 24.5 px
    assert seen(facing, min_pixel_size=24.0) and not seen(facing, min_pixel_size=25.0)
    oblique = [[0.0, 0.0, 0.0], [2.0, 0.0, math.pi + math.pi / 4]]  # its faces at 45 deg to the line of sight
    assert seen(oblique) and not seen(oblique, max_view_angle=math.radians(40.0))
    # outliers spread +-outlier_scale around the true centre
    poses = np.array(facing)
    for scale in (0.5, 3.0):
        cfg = EnvConfig(noise_model="none", outlier_rate=0.9, outlier_scale=scale).sensor_config()
        rng = np.random.default_rng(1)
        errors = [np.abs(detect_all(poses, cfg, rng).rel[0, 1] - [2.0, 0.0]).max() for _ in range(200)]
        assert 0.6 * scale < max(errors) <= scale + 1e-9
    for bad in ({"max_range": 0.0}, {"max_view_angle": 4.0}, {"min_pixel_size": -1.0}, {"outlier_scale": -0.1}):
        with pytest.raises(ValueError, match=next(iter(bad))):
            EnvConfig(**bad)
    with pytest.raises(ValueError, match="max_range apply to sensor=.marker. only"):
        EnvConfig(sensor="aruco_image", max_range=3.0)


def every_pair_detect_all(poses: np.ndarray, config: SensorConfig, rng: np.random.Generator) -> DetectionBatch:
    """The fast sensor as first written: geometry, gates and noise for every (observer, target, face) triple."""
    from minik_env.geometry import world_to_body
    from minik_env.sensing import noise
    from minik_env.sensing.markers import (
        SIDES,
        camera_poses,
        centre_from_marker,
        face_centres,
        face_edges,
        face_normals,
    )

    n, cam = len(poses), config.camera
    cams = camera_poses(poses, cam.forward_offset)
    local = np.concatenate([world_to_body(cams[:, None, :], poses[None, :, :2]),
                            (poses[None, :, 2] - cams[:, None, 2])[..., None]], axis=-1)  # (N, N, 3)
    flat = local.reshape(-1, 3)
    centres, normals = face_centres(flat, cam.marker_offset), face_normals(flat)
    edges = face_edges(flat, cam.marker_offset, cam.marker_side, centres, normals).reshape(n, n, 4, 2, 2)
    centres, normals = centres.reshape(n, n, 4, 2), normals.reshape(n, n, 4)
    depth, dist2 = centres[..., 0], np.einsum("...k,...k->...", centres, centres)
    dist = np.sqrt(dist2)
    in_fov = np.all((edges[..., 0] > 0) & (np.abs(edges[..., 1]) <= edges[..., 0] * np.tan(0.5 * cam.horizontal_fov)),
                    axis=-1)
    cos_view = -(np.cos(normals) * centres[..., 0] + np.sin(normals) * centres[..., 1]) / np.maximum(dist, 1e-12)
    pixels = cam.fx * cam.marker_side * cos_view / np.where(depth > 0, depth, np.inf)
    k = np.arange(n)
    visible = (in_fov & (dist <= config.max_range) & (cos_view >= np.cos(config.max_view_angle))
               & noise.decoded(pixels, config, rng) & (k[None, :] != k[:, None])[..., None])
    a, b, f = np.nonzero(visible)
    seg = centres[a, b, f]
    occluders = local[a, :, :2]
    t = np.clip(np.einsum("fkc,fc->fk", occluders, seg) / dist2[a, b, f][:, None], 0.0, 1.0)
    gap = t[..., None] * seg[:, None, :] - occluders
    third = (k[None, :] != b[:, None]) & (k[None, :] != a[:, None])
    visible[a, b, f] &= ~np.any((np.einsum("fkc,fkc->fk", gap, gap) < config.occlusion_radius ** 2) & third, axis=-1)
    markers = noise.noisy_marker_positions(noise.biased_ranges(centres, config), config, rng)
    measured = noise.noisy_normals(noise.flipped_normals(centres, normals, config, rng), config, rng)
    face_rel, face_heading = centre_from_marker(markers, measured, np.array(SIDES), cam.marker_offset)
    weight = visible.astype(float)
    count = weight.sum(axis=-1)
    rel = (np.einsum("abf,abfk->abk", weight, face_rel) / np.maximum(count, 1.0)[..., None]
           + [cam.forward_offset, 0.0])
    heading = np.arctan2(np.sum(weight * np.sin(face_heading), -1), np.sum(weight * np.cos(face_heading), -1))
    seen = noise.dropout(count > 0, config, rng)
    rel, heading = noise.outliers(rel, heading, local[..., :2] + [cam.forward_offset, 0.0], config, rng)
    return DetectionBatch(np.asarray(seen), np.where(seen[..., None], rel, 0.0),
                          np.where(seen, wrap_angle(heading), 0.0), visible & seen[..., None])


@pytest.mark.parametrize("setting", ["calibrated", "matched", "stereo", "uniform", "faults"])
def test_measuring_the_candidate_pairs_equals_measuring_every_pair(setting):
    from minik_env.sensing.fast import IMAGE_MATCHED

    config = {"calibrated": SensorConfig(), "matched": SensorConfig(**IMAGE_MATCHED),
              "stereo": SensorConfig(noise_model="stereo", noise_level=0.5),
              "uniform": SensorConfig(noise_model="uniform", noise_level=0.2),
              "faults": SensorConfig(dropout_rate=0.2, outlier_rate=0.1)}[setting]
    rng = np.random.default_rng(7)
    for n, spread in ((2, 2.0), (6, 4.0), (30, 18.0)):  # close teams (all pairs candidates) and spread ones
        for _ in range(5):
            poses = np.c_[rng.uniform(0, spread, (n, 2)), rng.uniform(-np.pi, np.pi, n)]
            seed = int(rng.integers(2**31))
            got = detect_all(poses, config, np.random.default_rng(seed))
            want = every_pair_detect_all(poses, config, np.random.default_rng(seed))
            for name in ("seen", "rel", "heading", "faces"):
                np.testing.assert_array_equal(getattr(got, name), getattr(want, name))
    assert want.seen.any()
