"""Fast marker sensor model: which marker faces each camera sees, and what it measures (the env's default sensor).

Card
====
Robot j is detected by observer i when at least one face f of j's marker cube passes every gate below. All gates use
the true poses; noise only changes what is measured. Geometry and gates are vectorised over the (observer, observed,
face) triples of the pairs that can pass the range gate (the target's centre within ``max_range + marker_offset`` of
the camera; about a tenth of the pairs of a team spread at random at N = 50); occlusion is then tested for the faces
that passed the other gates against every possible occluder at once. The random draws are made for every pair
whatever the candidates, so results are those of measuring every pair, draw for draw.

========================= ================= ==========================================================================
field                     default           role
========================= ================= ==========================================================================
camera.forward_offset     0.15 m            camera ahead of the robot centre, optical axis along the heading
camera.horizontal_fov     1.71103427 rad    field of view: *both* vertical edges of the face must lie in front of
                                            the camera (depth > 0) within ``|bearing| <= fov / 2`` (the image
                                            pipeline cuts markers at the border, so a half-visible face is lost)
camera.fx                 278.0 px          focal length of the apparent-size gate and of the stereo noise
camera.marker_side        0.15 m            marker side length
camera.marker_offset      0.15 m            face centre from the robot centre
camera.stereo_baseline    0.10 m            baseline of the ``stereo`` noise model
max_range                 4.0 m             camera-to-face-centre distance ``<= max_range``
max_view_angle            70 deg            angle between the face's outward normal and the direction from the
                                            face centre to the camera ``<= max_view_angle``
min_pixel_size            10.0 px           apparent width ``fx * marker_side * cos(view angle) / depth >= 10``
                                            (depth = face centre along the optical axis); head-on this alone
                                            limits the range to ``fx * side / 10 = 4.17 m``
occlusion_radius          0.21 m            the segment camera -> face centre must not enter the body disc of any
                                            third robot (neither observer nor target; the target's own faces are
                                            handled by the view-angle gate)
noise_model               gaussian_relative position noise on the measured marker centre, see :mod:`.noise`
noise_level               0.016             level of the noise model (meaning per model in :mod:`.noise`)
heading_noise             0.19 rad          std of the measured marker normal (calibrated)
dropout_rate              0.0               probability a true detection is lost
outlier_rate              0.0               probability a detection is replaced by a gross outlier
outlier_scale             2.0 m             half-width of the outlier box around the true centre
range_bias_px             0 px              the marker looks this much narrower, so farther (:mod:`.noise`)
detection_softness_px     0 px              > 0: the pixel gate is soft, a face decodes with probability
                                            ``logistic((w - min_pixel_size) / detection_softness_px)``
flip_cue_px               0 px              > 0: the measured normal flips to IPPE's mirror solution at a rate
flip_softness_px          1 px              set by the perspective cue (:mod:`.noise`)
========================= ================= ==========================================================================

The last four are off by default. :data:`IMAGE_MATCHED` switches them on with the values fitted to the image
pipeline (``sensor="marker_matched"`` in the environment; docs/sensing.md, "The image-matched fast model").

The vertical field of view is not modelled: the camera is at the height of the marker centres and a marker fits in
the 480 px image height down to a depth of ``fy * side / (2 cy) = 0.087 m``, closer than two robots can be.

Measurement: for each seen face the camera measures the marker centre ``p`` and outward normal angle ``n`` in its own
frame (same axes as the body frame), noise is added (:mod:`.noise`), the robot centre follows from
:func:`~minik_env.sensing.markers.centre_from_marker` (``p - marker_offset * (cos n, sin n)``, heading = n minus the
side's normal angle), and the camera offset ``(forward_offset, 0)`` moves it into the body frame. When several faces
of one robot are seen (at most two with ``max_view_angle < 90 deg``) the detection is their merge as in the seed:
mean of the centre estimates and circular mean of the headings. Then dropout and outliers apply per detection.
The range bias applies before the position noise and the normal flips before the heading noise.

Randomness: with ``rng=None`` a config with ``noise_model="none"``, zero ``heading_noise``, ``dropout_rate`` and
``outlier_rate``, and neither soft gate nor flips, is deterministic; any random term draws from a fresh
``np.random.default_rng()``. Pass a seeded generator for reproducible runs.
"""

from __future__ import annotations

import functools
from dataclasses import replace
from types import MappingProxyType

import numpy as np

from minik_env.config import SensorConfig
from minik_env.geometry import world_to_body, wrap_angle
from minik_env.sensing import noise
from minik_env.sensing.markers import SIDES, camera_poses, centre_from_marker, face_centres, face_edges, face_normals
from minik_env.sensing.types import Detection, DetectionBatch

_SIDES = np.array(SIDES)  # (4,)

#: The image-matched model (``sensor="marker_matched"``): what the image pipeline does as the env runs it (noiseless
#: renders), fitted by ``scripts/calibrate_sensor.py --seed 0 --blur 0 --pixel-noise 0`` (docs/sensing.md, key
#: ``image_matched`` of docs/data/sensor_calibration_noiseless.json): soft detection, range bias, normal flips and
#: the zero-mean rest.
IMAGE_MATCHED = MappingProxyType({
    "max_range": 5.0, "max_view_angle": float(np.radians(80.0)), "min_pixel_size": 11.5, "detection_softness_px": 2.25,
    "range_bias_px": 0.368, "flip_cue_px": 0.35, "flip_softness_px": 0.12,
    "noise_model": "gaussian_relative", "noise_level": 0.00725, "heading_noise": 0.0614})


@functools.lru_cache(maxsize=16)  # the env asks once per step with the same config
def image_matched(config: SensorConfig) -> SensorConfig:
    """``config`` with the image-matched gates and noise (:data:`IMAGE_MATCHED`); its dropout and outliers stay."""
    return replace(config, **IMAGE_MATCHED)


class _CandidateDraws:
    """A generator's draws for the candidate pairs only: every draw is made at the full ``(A, B, ...)`` shape, as if
    every pair were measured, and the candidates' entries are returned, so the stream (and each candidate's numbers)
    are those of the computation over every pair (:mod:`.noise` draws one full-shape array per term)."""

    def __init__(self, rng: np.random.Generator, pairs: tuple[int, int], index: tuple[np.ndarray, np.ndarray]):
        self._rng, self._pairs, self._index = rng, pairs, index

    def _full(self, shape: tuple[int, ...]) -> tuple[int, ...]:
        return self._pairs + tuple(shape[1:])  # (C, ...) -> (A, B, ...)

    def random(self, shape: tuple[int, ...]) -> np.ndarray:
        return self._rng.random(self._full(shape))[self._index]

    def normal(self, loc: float = 0.0, scale: float = 1.0, size: tuple[int, ...] = ()) -> np.ndarray:
        return self._rng.normal(loc, scale, self._full(size))[self._index]

    def uniform(self, low: float = 0.0, high: float = 1.0, size: tuple[int, ...] = ()) -> np.ndarray:
        return self._rng.uniform(low, high, self._full(size))[self._index]


def _candidates(local: np.ndarray, config: SensorConfig, observer_index: np.ndarray) -> tuple[np.ndarray, ...]:
    """The (observer, target) pairs ``(C,)``, ``(C,)`` that may pass the range gate: target centre within
    ``max_range + marker_offset`` of the camera (a face centre lies ``marker_offset`` from it), the observer itself
    excluded. local: ``(A, B, 3)`` target poses in the camera frames."""
    reach = config.max_range + config.camera.marker_offset
    near = local[..., 0] ** 2 + local[..., 1] ** 2 <= reach * reach  # (A, B)
    near &= np.arange(local.shape[1])[None, :] != observer_index[:, None]
    return np.nonzero(near)


def _face_geometry(observers: np.ndarray, targets: np.ndarray, config: SensorConfig, observer_index: np.ndarray,
                   rng: np.random.Generator | None = None) -> tuple[np.ndarray, ...]:
    """Visibility gates of every (observer, target, face) triple, computed for the candidate pairs only.

    observers ``(A, 3)``, targets ``(B, 3)`` world poses, or ``(A, B, 3)``: each observer's own targets (the teams
    of :func:`detect_teams`); ``observer_index`` ``(A,)``: the index of each observer in its targets (it neither
    detects nor occludes itself), or -1 when it is not among them; ``rng`` draws the soft
    pixel gate (``detection_softness_px > 0``; None: the hard gate), at the full ``(A, B, 4)`` shape.
    Returns the candidates ``a``, ``b`` ``(C,)`` (:func:`_candidates`), their ``visible (C, 4)`` bool, marker
    centres ``(C, 4, 2)`` and normal angles ``(C, 4)``, and the target poses ``local (A, B, 3)``, in the observers'
    camera frames, and the candidates' draws from ``rng`` (None without it) for the measurement noise. A pair that
    is not a candidate has no visible face.
    """
    cam = config.camera
    cams = camera_poses(observers, cam.forward_offset)  # (A, 3)
    targets = targets if targets.ndim == 3 else targets[None]  # (A or 1, B, 3)
    # Target poses in each observer's camera frame, so the cube helpers give camera-frame faces directly.
    local = np.concatenate([world_to_body(cams[:, None, :], targets[..., :2]),
                            (targets[..., 2] - cams[:, None, 2])[..., None]], axis=-1)  # (A, B, 3)
    a, b = _candidates(local, config, observer_index)  # (C,) each
    flat = local[a, b]  # (C, 3)
    centres, normals = face_centres(flat, cam.marker_offset), face_normals(flat)  # (C, 4, 2), (C, 4)
    edges = face_edges(flat, cam.marker_offset, cam.marker_side, centres, normals)  # (C, 4, 2, 2)

    depth = centres[..., 0]  # (C, 4)
    dist2 = np.einsum("...k,...k->...", centres, centres)  # (C, 4)
    dist = np.sqrt(dist2)
    edge_depth = edges[..., 0]  # (C, 4, 2)
    in_fov = np.all((edge_depth > 0) & (np.abs(edges[..., 1]) <= edge_depth * np.tan(0.5 * cam.horizontal_fov)),
                    axis=-1)  # (C, 4)
    # cos of the angle between the outward normal and the face -> camera direction (-centres / dist).
    cos_view = -(np.cos(normals) * centres[..., 0] + np.sin(normals) * centres[..., 1]) / np.maximum(dist, 1e-12)
    pixels = cam.fx * cam.marker_side * cos_view / np.where(depth > 0, depth, np.inf)  # (C, 4)
    draws = None if rng is None else _CandidateDraws(rng, local.shape[:2], (a, b))
    decodes = pixels >= config.min_pixel_size if rng is None else noise.decoded(pixels, config, draws)
    visible = in_fov & (dist <= config.max_range) & (cos_view >= np.cos(config.max_view_angle)) & decodes

    # Occlusion, only for the F faces that passed so far: closest point of the segment camera -> face centre to the
    # centre of every third robot (occluders = targets other than this target and the observer).
    c, f = np.nonzero(visible)  # (F,) each
    seg = centres[c, f]  # (F, 2)
    occluders = local[a[c], :, :2]  # (F, K, 2)
    t = np.clip(np.einsum("fkc,fc->fk", occluders, seg) / dist2[c, f][:, None], 0.0, 1.0)  # (F, K)
    gap = t[..., None] * seg[:, None, :] - occluders  # (F, K, 2)
    k = np.arange(local.shape[1])
    third = (k[None, :] != b[c][:, None]) & (k[None, :] != observer_index[a[c]][:, None])  # (F, K)
    blocked = np.any((np.einsum("fkc,fkc->fk", gap, gap) < config.occlusion_radius ** 2) & third, axis=-1)  # (F,)
    visible[c[blocked], f[blocked]] = False
    return a, b, visible, centres, normals, local, draws


def _detect(observers: np.ndarray, targets: np.ndarray, config: SensorConfig | None,
            rng: np.random.Generator | None, observer_index: np.ndarray) -> DetectionBatch:
    """The sensor model for observers ``(A, 3)`` and targets ``(B, 3)`` (or ``(A, B, 3)``, see
    :func:`_face_geometry`); shapes of the batch are ``(A, B, ...)``.

    Faces are measured for the candidate pairs only (:func:`_candidates`); the random draws are those of every
    pair (:class:`_CandidateDraws`), so a seeded generator gives what measuring every pair would give."""
    config = config if config is not None else SensorConfig()
    rng = noise.resolve_rng(config, rng)
    a, b, visible, centres, normals, local, draws = _face_geometry(observers, targets, config, observer_index, rng)
    offset = np.array([config.camera.forward_offset, 0.0])  # camera frame -> body frame

    markers = noise.noisy_marker_positions(noise.biased_ranges(centres, config), config, draws)  # (C, 4, 2)
    measured_normals = noise.noisy_normals(noise.flipped_normals(centres, normals, config, draws), config, draws)
    face_rel, face_heading = centre_from_marker(markers, measured_normals, _SIDES, config.camera.marker_offset)

    weight = visible.astype(float)  # (C, 4)
    count = weight.sum(axis=-1)  # (C,)
    pairs = local.shape[:2]
    seen = np.zeros(pairs, dtype=bool)
    seen[a, b] = count > 0
    rel = np.zeros(pairs + (2,))
    rel[a, b] = np.einsum("cf,cfk->ck", weight, face_rel) / np.maximum(count, 1.0)[..., None] + offset  # body frame
    heading = np.zeros(pairs)
    heading[a, b] = np.arctan2(np.sum(weight * np.sin(face_heading), axis=-1),
                               np.sum(weight * np.cos(face_heading), axis=-1))  # 0 where unseen
    faces = np.zeros(pairs + (4,), dtype=bool)
    faces[a, b] = visible

    seen = noise.dropout(seen, config, rng)
    rel, heading = noise.outliers(rel, heading, local[..., :2] + offset, config, rng)
    return DetectionBatch(seen=seen, rel=np.where(seen[..., None], rel, 0.0),
                          heading=np.where(seen, wrap_angle(heading), 0.0), faces=faces & seen[..., None])


def detect_all(poses: np.ndarray, config: SensorConfig | None = None,
               rng: np.random.Generator | None = None) -> DetectionBatch:
    """Every robot's detections of every other robot. poses ``(N, 3)`` world -> batch of shape ``(N, N, ...)``.

    Entries where ``seen`` is False hold zeros.
    """
    poses = np.asarray(poses, dtype=float)
    return _detect(poses, poses, config, rng, np.arange(len(poses)))


def detect_teams(poses: np.ndarray, config: SensorConfig | None = None, rng=None) -> DetectionBatch:
    """:func:`detect_all` of K teams that never see one another, at once: poses ``(K, N, 3)`` world -> batch of
    shape ``(K, N, N, ...)``. ``rng``: a :class:`~minik_env.streams.StackedGenerators` of one generator per team
    (axis 0), so that team k's detections are those of ``detect_all(poses[k], config, generators[k])``, draw for
    draw; or None (noise-free configs)."""
    poses = np.asarray(poses, dtype=float)
    k, n = poses.shape[:2]
    observers = poses.reshape(k * n, 3)  # (K N, 3): observer (team, i) in row team * N + i
    targets = np.repeat(poses, n, axis=0)  # (K N, N, 3): each observer's targets are its own team
    batch = _detect(observers, targets, config, rng, np.tile(np.arange(n), k))
    return DetectionBatch(*(x.reshape((k, n) + x.shape[1:]) for x in (batch.seen, batch.rel, batch.heading,
                                                                       batch.faces)))


def detect(observer_pose: np.ndarray, target_poses: np.ndarray, config: SensorConfig | None = None,
           rng: np.random.Generator | None = None) -> list[Detection]:
    """Detections by one observer ``(3,)`` of targets ``(M, 3)`` (world poses), in target order.

    The targets occlude each other; the observer does not occlude and must not be among the targets.
    ``Detection.index`` is the index in ``target_poses``.
    """
    observer = np.asarray(observer_pose, dtype=float).reshape(1, 3)
    targets = np.asarray(target_poses, dtype=float).reshape(-1, 3)
    return _detect(observer, targets, config, rng, np.array([-1])).for_observer(0)


def visible_faces(poses: np.ndarray, config: SensorConfig | None = None) -> np.ndarray:
    """Noise-free face visibility ``(N, N, 4)`` bool: ``[i, j, s - 1]`` = robot i's camera sees side s of robot j."""
    poses = np.asarray(poses, dtype=float)
    config = config if config is not None else SensorConfig()
    a, b, visible, *_ = _face_geometry(poses, poses, config, np.arange(len(poses)))
    faces = np.zeros((len(poses), len(poses), 4), dtype=bool)
    faces[a, b] = visible
    return faces
