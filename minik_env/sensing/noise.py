"""Measurement noise of the fast marker sensor (:mod:`minik_env.sensing.fast`).

Position noise is added to each seen marker's centre ``p = (x, y)`` measured in the observer's *camera* frame
(x = depth along the optical axis, y to the left; same axes as the body frame). ``d = |p|`` is the camera-to-marker
distance. ``SensorConfig.noise_model`` picks the model, ``s = SensorConfig.noise_level`` its level:

==================== ====================================================================================
``none``              no position noise (``noise_level`` ignored)
``gaussian_relative`` ``x' = x + N(0, (s d)^2)``, ``y' = y + N(0, (s d)^2)`` (reference: s = 0.05)
``uniform``           ``x' = x + U(-s, s)``, ``y' = y + U(-s, s)``, s in metres (seed's turtlesim: 0.1 .. 2)
``stereo``            disparity noise of ``s`` pixels on a stereo pair of baseline ``b = camera.stereo_baseline``:
                      ``x' = x + e_z``, ``e_z ~ N(0, sigma_z^2)``, ``sigma_z = x^2 s / (fx b)`` (grows with x^2);
                      the point stays on its viewing ray and gets a small lateral pixel error:
                      ``y' = y x' / x + e_y``, ``e_y ~ N(0, (x s / fx)^2)``
==================== ====================================================================================

The other noise terms are independent of ``noise_model``:

- heading: each seen marker's normal angle gets ``N(0, heading_noise^2)`` (rad) before the robot centre and heading
  are derived from it, so heading noise also moves the centre estimate by about ``marker_offset * heading_noise``;
- dropout: a detection (observer/observed pair, after merging faces) is lost with probability ``dropout_rate``;
- outliers: a surviving detection is replaced with probability ``outlier_rate`` by a gross outlier: centre uniform in
  ``true centre + U(-outlier_scale, outlier_scale)`` per body axis, heading uniform in [-pi, pi).

Three more terms reproduce what the image pipeline does (``docs/sensing.md``; all off by default, on in the
image-matched model :data:`minik_env.sensing.fast.IMAGE_MATCHED`). With ``w0 = fx * marker_side / d`` the head-on
apparent width of a marker at distance d (px) and ``w`` its apparent width at its view angle:

- range bias: sub-pixel corners land inside the true ones, so the marker looks ``range_bias_px`` narrower and
  farther: ``p' = p (1 + range_bias_px / w0)`` before the position noise (deterministic);
- soft detection: with ``detection_softness_px > 0`` a face decodes with probability
  ``logistic((w - min_pixel_size) / detection_softness_px)`` instead of the hard ``w >= min_pixel_size`` gate;
- normal flips: with probability ``0.5 logistic((flip_cue_px - q) / flip_softness_px)`` (``flip_cue_px > 0``) the
  measured normal is IPPE's other solution, the true one mirrored about the line of sight, before heading noise.
  ``q = w0^2 |sin a| / fx`` (px, a the view angle) is the perspective cue that tells the two solutions apart: how
  much nearer the camera one vertical edge of the marker is than the other, in pixels of image height; a small or
  frontal marker is ambiguous, a near or turned one is not.

Random numbers: every term that is active draws one full-shape array per call, whether or not a marker is seen, so a
seeded generator gives the same stream for the same config and number of robots. The order: the soft gate, the
position noise, the flips, the heading noise, dropout, outliers; a term that is off draws nothing, so the default
config's stream is what it was before the image-matched terms existed. :func:`resolve_rng` returns
``None`` when nothing is random (``noise_model="none"``, ``heading_noise = dropout_rate = outlier_rate = 0`` and no
soft gate or flips);
otherwise it returns the given generator, or a fresh ``np.random.default_rng()`` when none is given.
"""

from __future__ import annotations

import numpy as np

from minik_env.config import NOISE_MODELS, SensorConfig


def is_random(config: SensorConfig) -> bool:
    """Whether the config asks for any random term (position, heading, dropout or outliers)."""
    check_noise_model(config)
    return (config.noise_model != "none" or config.heading_noise > 0 or config.dropout_rate > 0
            or config.outlier_rate > 0 or config.detection_softness_px > 0 or config.flip_cue_px > 0)


def check_noise_model(config: SensorConfig) -> None:
    if config.noise_model not in NOISE_MODELS:
        raise ValueError(f"noise_model must be one of {list(NOISE_MODELS)}, got {config.noise_model!r}")


def resolve_rng(config: SensorConfig, rng: np.random.Generator | None) -> np.random.Generator | None:
    """The generator to draw from: None if the config is noise-free, else ``rng`` or a fresh default one."""
    if not is_random(config):
        return None
    return rng if rng is not None else np.random.default_rng()


def logistic(x: np.ndarray) -> np.ndarray:
    """``1 / (1 + exp(-x))``, without overflow."""
    return 0.5 * (1.0 + np.tanh(0.5 * x))


def perspective_cue(head_on: np.ndarray, sin_view: np.ndarray, fx: float) -> np.ndarray:
    """The cue ``q = w0^2 |sin a| / fx`` (px) that tells IPPE's two solutions apart, from the head-on width ``w0``
    (px) and ``|sin a|`` of the view angle."""
    return head_on ** 2 * sin_view / fx


def flip_chance(cue: np.ndarray, config: SensorConfig) -> np.ndarray:
    """Probability that a marker of perspective cue ``cue`` (px) is posed as its mirror image."""
    return 0.5 * logistic((config.flip_cue_px - cue) / config.flip_softness_px)


def decoded(pixels: np.ndarray, config: SensorConfig, rng: np.random.Generator | None) -> np.ndarray:
    """Which faces of apparent width ``pixels`` (px, any shape) decode: the hard gate, or the soft one."""
    if config.detection_softness_px == 0:
        return pixels >= config.min_pixel_size
    chance = logistic((pixels - config.min_pixel_size) / config.detection_softness_px)
    return rng.random(pixels.shape) < chance


def biased_ranges(markers: np.ndarray, config: SensorConfig) -> np.ndarray:
    """Push marker centres ``(..., 2)`` (camera frames) outwards by the range bias."""
    if config.range_bias_px == 0:
        return markers
    head_on = config.camera.fx * config.camera.marker_side  # px at 1 m
    return markers * (1.0 + config.range_bias_px * np.linalg.norm(markers, axis=-1, keepdims=True) / head_on)


def flipped_normals(markers: np.ndarray, normals: np.ndarray, config: SensorConfig,
                    rng: np.random.Generator | None) -> np.ndarray:
    """Mirror normal angles ``(...)`` of markers at ``(..., 2)`` about their lines of sight, at the flip rate."""
    if config.flip_cue_px == 0:
        return normals
    fx = config.camera.fx
    head_on = fx * config.camera.marker_side / np.maximum(np.linalg.norm(markers, axis=-1), 1e-9)  # (...) w0
    sight = np.arctan2(-markers[..., 1], -markers[..., 0])  # direction marker -> camera
    chance = flip_chance(perspective_cue(head_on, np.abs(np.sin(normals - sight)), fx), config)
    return np.where(rng.random(normals.shape) < chance, 2.0 * sight - normals, normals)


def noisy_marker_positions(markers: np.ndarray, config: SensorConfig, rng: np.random.Generator | None) -> np.ndarray:
    """Apply the position noise model to marker centres in camera frames, ``(..., 2)`` -> ``(..., 2)``."""
    model, level = config.noise_model, config.noise_level
    if model == "none":
        return markers
    shape = markers.shape
    if model == "gaussian_relative":
        distance = np.linalg.norm(markers, axis=-1, keepdims=True)  # (..., 1)
        return markers + rng.normal(size=shape) * (level * distance)
    if model == "uniform":
        return markers + rng.uniform(-level, level, size=shape)
    # stereo
    fx, baseline = config.camera.fx, config.camera.stereo_baseline
    depth, lateral = markers[..., 0], markers[..., 1]  # (...)
    e = rng.normal(size=shape)  # (..., 2)
    noisy_depth = depth + e[..., 0] * (depth ** 2 * level / (fx * baseline))
    # Seen markers have depth > 0; unseen entries (depth <= 0) are never read, so only guard the division.
    ray_slope = np.divide(lateral, depth, out=np.zeros_like(depth), where=depth > 0)
    noisy_lateral = ray_slope * noisy_depth + e[..., 1] * (np.abs(depth) * level / fx)
    return np.stack([noisy_depth, noisy_lateral], axis=-1)


def noisy_normals(normals: np.ndarray, config: SensorConfig, rng: np.random.Generator | None) -> np.ndarray:
    """Add heading noise to marker normal angles, any shape."""
    if config.heading_noise == 0:
        return normals
    return normals + rng.normal(scale=config.heading_noise, size=normals.shape)


def dropout(seen: np.ndarray, config: SensorConfig, rng: np.random.Generator | None) -> np.ndarray:
    """Drop each detection of the bool array ``seen`` with probability ``dropout_rate``."""
    if config.dropout_rate == 0:
        return seen
    return seen & (rng.random(seen.shape) >= config.dropout_rate)


def outliers(rel: np.ndarray, heading: np.ndarray, truth: np.ndarray, config: SensorConfig,
             rng: np.random.Generator | None) -> tuple[np.ndarray, np.ndarray]:
    """Replace detections by gross outliers with probability ``outlier_rate``.

    rel ``(..., 2)`` measured centres, heading ``(...)`` measured headings, truth ``(..., 2)`` true centres.
    Returns the new ``(rel, heading)``.
    """
    if config.outlier_rate == 0:
        return rel, heading
    hit = rng.random(heading.shape) < config.outlier_rate  # (...)
    spread = config.outlier_scale
    fake_rel = truth + rng.uniform(-spread, spread, size=truth.shape)
    fake_heading = rng.uniform(-np.pi, np.pi, size=heading.shape)
    return np.where(hit[..., None], fake_rel, rel), np.where(hit, fake_heading, heading)
