"""Calibrate the fast marker model against the image ArUco pipeline (docs/sensing.md).

Card
====
One observer at the origin facing +x, one target robot; for every sample the target is placed so that its *front*
face centre lies at camera-to-face distance ``d`` and bearing ``b`` from the camera, its normal turned by the view
angle ``a`` away from the line of sight. The image is rendered with a little blur and pixel noise
(:func:`minik_env.sensing.aruco_image.render_camera_view`) and decoded with
:func:`~minik_env.sensing.aruco_image.detect_markers`. A sample counts as a detection of the front face when marker
id 1 decodes; its errors are those of that marker alone, in the fast model's terms (:mod:`minik_env.sensing.fast`,
:mod:`minik_env.sensing.noise`): marker centre in the camera frame (x depth, y left), normal angle, and the robot centre
derived from them. Distances, view angles and the apparent width ``fx * side * cos(a) / depth`` are the fast model's.

sweeps    distance: d = 0.5 .. 6 m (0.25 m steps), |b| <= 35 deg, |a| <= 15 deg;
          view angle: a = 0 .. 85 deg (5 deg steps) at d = 1, 2, 3 m, |b| <= 20 deg.
derived   max_range, max_view_angle, min_pixel_size: the hard gates (grid search) that best agree with the image
          pipeline's detections over all samples (fewest disagreements; ties: smallest max_range);
          noise_level s of ``gaussian_relative``: RMS over both axes of (marker centre error / d), detected samples
          inside the gates; heading_noise: RMS normal-angle error there.
matched   the image-matched model of ``sensor="marker_matched"`` (:func:`fit_image_matched`, JSON key
          ``image_matched``): soft pixel gate, range bias, normal flips, zero-mean rest. The env renders without
          blur or pixel noise, so ``minik_env.sensing.fast.IMAGE_MATCHED`` comes from ``--blur 0 --pixel-noise 0``.
outputs   ``--png`` (default out/figures/img/sensor_calibration.png), ``--json`` (default
          out/figures/data/sensor_calibration.json: all numbers, plus the Gazebo table), and sensor_camera_view.png
          next to the ``--png`` file (an example camera view with the decoded markers).

Run: ``python scripts/calibrate_sensor.py --seed 0`` (about 1.5 min on 2 cores; writes under out/figures/).
Regenerate the figures and data of docs/sensing.md on purpose with
``python scripts/calibrate_sensor.py --seed 0 --png docs/img/sensor_calibration.png --json
docs/data/sensor_calibration.json`` and, for the image-matched model, ``python scripts/calibrate_sensor.py --seed 0
--blur 0 --pixel-noise 0 --png docs/img/sensor_calibration_noiseless.png --json
docs/data/sensor_calibration_noiseless.json``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from minik_env.config import CameraConfig, SensorConfig  # noqa: E402
from minik_env.geometry import wrap_angle  # noqa: E402
from minik_env.rendering import new_figure  # noqa: E402
from minik_env.sensing.aruco_image import detect_image, detect_markers, render_camera_view  # noqa: E402
from minik_env.sensing.noise import logistic, perspective_cue  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
DISTANCES = np.arange(0.5, 6.0 + 1e-9, 0.25)
VIEW_ANGLES = np.arange(0.0, 85.0 + 1e-9, 5.0)
ANGLE_SWEEP_DISTANCES = (1.0, 2.0, 3.0)
GAZEBO_TABLE = {(2, -2): (2.05, -2.04), (2, 0): (2.04, 0.04), (2, 2): (2.05, 2.05), (3, -2): (3.08, -2.05),
                (3, 2): (3.15, 2.12)}


def sample(camera: CameraConfig, distance: float, bearing: float, view_angle: float, rng: np.random.Generator,
           blur: float, pixel_noise: float) -> dict:
    """Render one target whose front face is at (distance, bearing) from the camera, turned by view_angle."""
    cam_xy = np.array([camera.forward_offset, 0.0])
    face = cam_xy + distance * np.array([np.cos(bearing), np.sin(bearing)])
    normal = bearing + np.pi + view_angle  # front face normal = robot heading
    centre = face - camera.marker_offset * np.array([np.cos(normal), np.sin(normal)])
    image = render_camera_view(np.zeros(3), np.array([[*centre, normal]]), camera, blur_sigma=blur,
                               pixel_noise=pixel_noise, rng=rng)
    ids, xy, normals = detect_markers(image, camera)
    depth = distance * np.cos(bearing)
    row = {"distance": distance, "bearing": bearing, "view_angle": abs(view_angle),
           "pixels": camera.fx * camera.marker_side * np.cos(view_angle) / depth, "detected": bool(np.any(ids == 1)),
           "error_x": np.nan, "error_y": np.nan, "error_normal": np.nan, "error_centre": np.nan,
           "error_radial": np.nan, "flipped": False}
    if row["detected"]:
        k = int(np.flatnonzero(ids == 1)[0])
        measured = xy[k]  # body frame; the camera frame is the same axes shifted by forward_offset
        row["error_x"], row["error_y"] = measured - face
        row["error_normal"] = float(wrap_angle(normals[k] - normal))
        row["error_radial"] = float(np.hypot(*(measured - cam_xy)) / distance - 1.0)  # relative range error
        # IPPE's other solution mirrors the normal about the line of sight: normal - 2 * view_angle
        row["flipped"] = bool(abs(wrap_angle(normals[k] - normal + 2 * view_angle)) < abs(row["error_normal"]))
        robot = measured - camera.marker_offset * np.array([np.cos(normals[k]), np.sin(normals[k])])
        row["error_centre"] = float(np.hypot(*(robot - centre)))
    return row


def sweep(camera: CameraConfig, trials: int, rng: np.random.Generator, blur: float, pixel_noise: float) -> dict:
    """Both sweeps; returns column arrays with a ``sweep`` label (0 distance, 1 view angle) and the grid value."""
    jobs = [(0, d, 35.0, 15.0, None) for d in DISTANCES]
    jobs += [(1, d, 20.0, None, a) for d in ANGLE_SWEEP_DISTANCES for a in VIEW_ANGLES]
    rows, start = [], time.perf_counter()
    for j, (kind, d, max_bearing, max_angle, angle) in enumerate(jobs):
        for _ in range(trials):
            bearing = np.radians(rng.uniform(-max_bearing, max_bearing))
            view = np.radians(rng.uniform(-max_angle, max_angle) if angle is None else angle * rng.choice([-1, 1]))
            rows.append({"sweep": kind, "grid": d if kind == 0 else angle,
                         **sample(camera, d, bearing, view, rng, blur, pixel_noise)})
        elapsed = time.perf_counter() - start
        print(f"\r[{j + 1}/{len(jobs)}] {len(rows)} renders, {elapsed:.0f} s", end="", file=sys.stderr, flush=True)
    print(file=sys.stderr)
    return {key: np.array([r[key] for r in rows]) for key in rows[0]}


def fit_gates(data: dict, camera: CameraConfig) -> dict:
    """Hard gates (max_range, max_view_angle, min_pixel_size) that disagree least with the image detections."""
    ranges = np.round(np.arange(1.0, 6.0 + 1e-9, 0.05), 2)
    angles = np.arange(40.0, 89.0 + 1e-9, 1.0)
    pixels = np.arange(4.0, 24.0 + 1e-9, 0.25)
    detected = data["detected"]
    by_px = data["pixels"][None, :] >= pixels[:, None]  # (P, S)
    by_angle = np.degrees(data["view_angle"])[None, :] <= angles[:, None]  # (A, S)
    best = (np.inf, None)
    for r in ranges:  # ascending: ties keep the smallest range
        gate = (data["distance"] <= r)[None, None, :] & by_angle[:, None, :] & by_px[None, :, :]  # (A, P, S)
        errors = np.sum(gate != detected, axis=-1)
        a, p = np.unravel_index(np.argmin(errors), errors.shape)
        if errors[a, p] < best[0]:
            best = (int(errors[a, p]), (float(r), float(angles[a]), float(pixels[p])))
    r, a, p = best[1]
    return {"max_range": r, "max_view_angle_deg": a, "min_pixel_size": p, "disagreements": best[0],
            "samples": int(len(detected)), "head_on_range_of_min_pixel_size": camera.fx * camera.marker_side / p,
            "pixels_90_percent": float(_reliable_width(data, 0.9)),
            "pixels_50_percent": float(_reliable_width(data, 0.5))}


def _bernoulli_loglik(p: np.ndarray, hit: np.ndarray) -> np.ndarray:
    """Log-likelihood of the outcomes ``hit (S,)`` under probabilities ``p (..., S)``, summed over S."""
    p = np.clip(p, 1e-4, 1.0 - 1e-4)
    return np.sum(np.where(hit, np.log(p), np.log1p(-p)), axis=-1)


def fit_image_matched(data: dict, camera: CameraConfig, gates: dict) -> dict:
    """The image-matched fast model (``sensor="marker_matched"``, :mod:`minik_env.sensing.fast`), by maximum
    likelihood / least squares over the samples:

    - detection: inside ``max_range`` and ``max_view_angle`` a face decodes with probability
      ``logistic((w - min_pixel_size) / detection_softness_px)`` of its apparent width w (grid search, most likely);
    - range bias: the relative range error is ``range_bias_px * d / (fx side)`` (least squares): the marker looks
      ``range_bias_px`` pixels narrower than it is;
    - normal flips: with probability ``0.5 * logistic((flip_cue_px - q) / flip_softness_px)`` of the perspective cue
      ``q = w0^2 |sin a| / fx`` (``w0 = fx side / d``) the normal is mirrored about the line of sight (most likely,
      over |view angle| >= 15 deg, where the two solutions are 30 deg or more apart);
    - the zero-mean rest: noise_level, RMS over both axes of (marker error - bias) / d, and heading_noise, RMS normal
      error of the detections that did not flip, both over the detections inside the gates.

    Also how well the soft gate and the hard ``gates`` (:func:`fit_gates`) predict the detections: the expected
    number of detections under each, and the RMS difference of the detection rate in 1 px bins of apparent width.
    """
    side_px = camera.fx * camera.marker_side
    detected, distance = data["detected"], data["distance"]
    view_deg = np.degrees(data["view_angle"])
    widths = np.arange(4.0, 16.0 + 1e-9, 0.25)
    softness = np.arange(0.25, 5.0 + 1e-9, 0.25)
    steep = (data["pixels"][None, None, :] - widths[:, None, None]) / softness[None, :, None]  # (W, K, S)
    soft_detect = logistic(steep)
    best = (-np.inf, None)
    for r in (4.0, 4.5, 5.0, 6.0):
        for a in np.arange(60.0, 89.0 + 1e-9, 1.0):
            hard = (distance <= r) & (view_deg <= a)
            loglik = _bernoulli_loglik(soft_detect * hard, detected)  # (W, K)
            w, k = np.unravel_index(np.argmax(loglik), loglik.shape)
            if loglik[w, k] > best[0]:
                best = (float(loglik[w, k]), (r, float(a), float(widths[w]), float(softness[k])))
    max_range, max_view, w50, soft_scale = best[1]
    gated = detected & (distance <= max_range) & (view_deg <= max_view)

    scale = distance[gated] / side_px  # (G,) d / (fx side)
    bias_px = float(np.sum(scale * data["error_radial"][gated]) / np.sum(scale ** 2))
    bearing = data["bearing"][gated]
    along = bias_px * scale * distance[gated]  # (G,) metres of outward bias
    rel_x = (data["error_x"][gated] - along * np.cos(bearing)) / distance[gated]
    rel_y = (data["error_y"][gated] - along * np.sin(bearing)) / distance[gated]

    wide = detected & (view_deg >= 15.0)
    cue = perspective_cue(side_px / distance[wide], np.sin(data["view_angle"][wide]), camera.fx)  # (F,)
    centres = np.arange(0.05, 3.0 + 1e-9, 0.05)
    spreads = np.arange(0.02, 1.0 + 1e-9, 0.02)
    p_flip = 0.5 * logistic((centres[:, None, None] - cue[None, None, :]) / spreads[None, :, None])  # (C, K, F)
    loglik = _bernoulli_loglik(p_flip, data["flipped"][wide])
    c, k = np.unravel_index(np.argmax(loglik), loglik.shape)
    steady = gated & ~data["flipped"]
    soft = logistic((data["pixels"] - w50) / soft_scale) * (distance <= max_range) * (view_deg <= max_view)  # (S,)
    hard = ((distance <= gates["max_range"]) & (view_deg <= gates["max_view_angle_deg"])
            & (data["pixels"] >= gates["min_pixel_size"]))
    which = np.digitize(data["pixels"], np.arange(0.0, 60.0 + 1e-9, 1.0))
    bins = [k for k in np.unique(which) if np.sum(which == k) >= 20]
    rate = lambda x: np.array([np.mean(x[which == k]) for k in bins])  # noqa: E731
    count = np.array([np.sum(which == k) for k in bins])
    binned_rms = lambda x: float(np.sqrt(np.average((rate(detected) - rate(x)) ** 2, weights=count)))  # noqa: E731
    return {"max_range": max_range, "max_view_angle_deg": max_view, "min_pixel_size": w50,
            "detection_softness_px": soft_scale, "detection_loglik": best[0], "range_bias_px": bias_px,
            "flip_cue_px": float(centres[c]), "flip_softness_px": float(spreads[k]),
            "flip_rate_observed": float(data["flipped"][wide].mean()), "flip_samples": int(wide.sum()),
            "noise_level": float(np.sqrt(np.mean(np.concatenate([rel_x, rel_y]) ** 2))),
            "heading_noise_rad": float(np.sqrt(np.mean(data["error_normal"][steady] ** 2))),
            "detections": int(detected.sum()), "expected_detections_soft": float(soft.sum()),
            "expected_detections_hard": int(hard.sum()), "binned_rate_rms_soft": binned_rms(soft),
            "binned_rate_rms_hard": binned_rms(hard.astype(float))}


def _reliable_width(data: dict, rate: float) -> float:
    """Smallest 1 px bin of apparent width from which on every wider bin the detection rate is >= ``rate``."""
    edges = np.arange(0.0, 60.0 + 1e-9, 1.0)
    which = np.digitize(data["pixels"], edges)
    rates = np.array([data["detected"][which == k].mean() if np.any(which == k) else 1.0
                      for k in range(1, len(edges))])
    below = np.flatnonzero(rates < rate)
    return edges[below[-1] + 1] if len(below) else edges[0]


def statistics(data: dict, mask: np.ndarray) -> dict:
    """Detection rate and error statistics of the samples in ``mask``."""
    hit = mask & data["detected"]
    d = data["distance"][hit]
    out = {"n": int(mask.sum()), "detection_rate": float(data["detected"][mask].mean()) if mask.any() else np.nan}
    if hit.sum() >= 5:
        e = np.hypot(data["error_x"][hit], data["error_y"][hit])
        out |= {"marker_error_median": float(np.median(e)), "marker_error_p90": float(np.percentile(e, 90)),
                "centre_error_median": float(np.median(data["error_centre"][hit])),
                "centre_error_p90": float(np.percentile(data["error_centre"][hit], 90)),
                "rel_std_x": float(np.std(data["error_x"][hit] / d)),
                "rel_std_y": float(np.std(data["error_y"][hit] / d)),
                "rel_bias_x": float(np.mean(data["error_x"][hit] / d)),
                "rel_bias_y": float(np.mean(data["error_y"][hit] / d)),
                "normal_error_rms_deg": float(np.degrees(np.sqrt(np.mean(data["error_normal"][hit] ** 2))))}
    return out


def gazebo_table(config: SensorConfig) -> list[dict]:
    """The seed's section 4.2.1 table, noiseless rendering (same set-up as tests/test_sensing_image.py)."""
    rows = []
    for (x, y), seed in GAZEBO_TABLE.items():
        turn = np.sign(y) * np.radians(10.0) if x == 2 else 0.0
        observer = np.array([0.0, 0.0, turn])
        (d,) = detect_image(observer, np.array([[x, y, np.arctan2(-y, -x)]]), config)
        c, s = np.cos(turn), np.sin(turn)
        ours = (c * d.x - s * d.y, s * d.x + c * d.y)  # back to the world frame
        rows.append({"real": [x, y], "seed": list(seed), "ours": [round(v, 3) for v in ours],
                     "seed_error": float(np.hypot(seed[0] - x, seed[1] - y)),
                     "our_error": float(np.hypot(ours[0] - x, ours[1] - y)),
                     "our_heading_error_deg": float(np.degrees(wrap_angle(d.heading + turn - np.arctan2(-y, -x))))})
    return rows


def example_view(config: SensorConfig, path: Path) -> None:
    """A camera view of four robots with the decoded markers outlined (the figure of docs/sensing.md)."""
    targets = np.array([[1.2, 0.6, np.pi], [2.0, -0.9, 2.8], [2.6, 1.5, -2.2], [3.0, 0.7, np.pi]])
    detections, image = detect_image(np.zeros(3), targets, config, return_image=True)
    corners, ids, _ = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_6X6_250)).detectMarkers(
        image)
    view = cv2.aruco.drawDetectedMarkers(cv2.cvtColor(image, cv2.COLOR_GRAY2BGR), corners, ids)
    fig = new_figure(figsize=(8, 6.4))
    ax = fig.subplots()
    ax.imshow(view[..., ::-1])
    ax.set_title("camera of a robot at the origin; robots at "
                 + ", ".join(f"({x:g}, {y:g})" for x, y, _ in targets) + "\ndetected: "
                 + "; ".join(f"#{d.index} at ({d.x:.2f}, {d.y:.2f}) faces {d.faces}" for d in detections), fontsize=8)
    ax.axis("off")
    fig.tight_layout()
    fig.savefig(path, dpi=100)


def plot(data: dict, gates: dict, noise_level: float, matched: dict, rendering: str, path: Path) -> None:
    fig = new_figure(figsize=(15, 8.5))
    ax = fig.subplots(2, 3)
    dist = data["sweep"] == 0
    stats = [statistics(data, dist & (data["grid"] == d)) for d in DISTANCES]
    get = lambda key, rows: np.array([s.get(key, np.nan) for s in rows])  # noqa: E731
    ax[0, 0].plot(DISTANCES, get("detection_rate", stats), "o-", label="image pipeline (front face)")
    ax[0, 0].axvline(gates["max_range"], color="k", ls="--", label=f"max_range {gates['max_range']:.2f} m")
    ax[0, 0].axvline(gates["head_on_range_of_min_pixel_size"], color="r", ls=":",
                     label=f"head-on min_pixel_size limit {gates['head_on_range_of_min_pixel_size']:.2f} m")
    ax[0, 0].set(xlabel="camera-to-marker distance (m)", ylabel="detection rate", title="detection vs distance")
    ax[0, 1].plot(DISTANCES, get("centre_error_median", stats), "o-", label="robot centre, median")
    ax[0, 1].plot(DISTANCES, get("centre_error_p90", stats), "s--", label="robot centre, 90th pct")
    ax[0, 1].plot(DISTANCES, get("marker_error_median", stats), "^-", label="marker centre, median")
    ax[0, 1].set(xlabel="camera-to-marker distance (m)", ylabel="position error (m)", yscale="log",
                 title="position error vs distance")
    ax[0, 2].plot(DISTANCES, get("rel_std_x", stats), "o-", label="std(err x) / d (depth)")
    ax[0, 2].plot(DISTANCES, get("rel_std_y", stats), "s-", label="std(err y) / d (lateral)")
    ax[0, 2].plot(DISTANCES, get("rel_bias_x", stats), "^:", label="mean(err x) / d")
    ax[0, 2].axhline(noise_level, color="k", ls="--", label=f"fitted s = {noise_level:.4f}")
    ax[0, 2].set(xlabel="camera-to-marker distance (m)", ylabel="relative error", title="marker centre error / d")
    angle = data["sweep"] == 1
    for d in ANGLE_SWEEP_DISTANCES:
        rows = [statistics(data, angle & (data["distance"] == d) & (data["grid"] == a)) for a in VIEW_ANGLES]
        ax[1, 0].plot(VIEW_ANGLES, get("detection_rate", rows), "o-", label=f"d = {d:.0f} m")
        ax[1, 1].plot(VIEW_ANGLES, get("centre_error_median", rows), "o-", label=f"d = {d:.0f} m")
    ax[1, 0].axvline(gates["max_view_angle_deg"], color="k", ls="--",
                     label=f"max_view_angle {gates['max_view_angle_deg']:.0f} deg")
    ax[1, 0].set(xlabel="view angle (deg)", ylabel="detection rate", title="detection vs view angle")
    ax[1, 1].set(xlabel="view angle (deg)", ylabel="robot centre error, median (m)", yscale="log",
                 title="position error vs view angle")
    edges = np.arange(4.0, 40.0 + 1e-9, 1.0)
    which = np.digitize(data["pixels"], edges)
    rate = [data["detected"][which == k].mean() if np.any(which == k) else np.nan for k in range(1, len(edges))]
    ax[1, 2].plot(edges[:-1] + 0.5, rate, "o-", label="all samples")
    ax[1, 2].axvline(gates["min_pixel_size"], color="k", ls="--",
                     label=f"min_pixel_size {gates['min_pixel_size']:g} px")
    width = np.linspace(edges[0], edges[-1], 200)
    ax[1, 2].plot(width, logistic((width - matched["min_pixel_size"]) / matched["detection_softness_px"]), "r-",
                  label=f"image-matched: logistic((w - {matched['min_pixel_size']:g}) / "
                        f"{matched['detection_softness_px']:g})")
    ax[1, 2].set(xlabel="apparent width fx side cos(a) / depth (px)", ylabel="detection rate",
                 title="detection vs apparent marker width")
    for a in ax.ravel():
        a.grid(alpha=0.3)
        a.legend(fontsize=8)
    fig.suptitle(f"Image ArUco pipeline vs distance and view angle ({rendering}); fitted fast-model gates")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--trials", type=int, default=100, help="renders per grid point")
    parser.add_argument("--blur", type=float, default=0.5, help="gaussian blur sigma, pixels")
    parser.add_argument("--pixel-noise", type=float, default=2.0, help="std of pixel noise, grey levels")
    # out/, not docs/: the docs figures are regenerated on purpose, by passing their paths
    parser.add_argument("--png", type=Path, default=ROOT / "out/figures/img/sensor_calibration.png")
    parser.add_argument("--json", type=Path, default=ROOT / "out/figures/data/sensor_calibration.json")
    args = parser.parse_args()

    config = SensorConfig()
    data = sweep(config.camera, args.trials, np.random.default_rng(args.seed), args.blur, args.pixel_noise)
    gates = fit_gates(data, config.camera)
    inside = (data["detected"] & (data["distance"] <= gates["max_range"])
              & (np.degrees(data["view_angle"]) <= gates["max_view_angle_deg"])
              & (data["pixels"] >= gates["min_pixel_size"]))
    rel_x, rel_y = (data[key][inside] / data["distance"][inside] for key in ("error_x", "error_y"))
    noise_level = float(np.sqrt(np.mean(np.concatenate([rel_x, rel_y]) ** 2)))
    heading_noise = float(np.sqrt(np.mean(data["error_normal"][inside] ** 2)))
    dist, angle = data["sweep"] == 0, data["sweep"] == 1
    result = {
        "command": f"python scripts/calibrate_sensor.py --seed {args.seed} --trials {args.trials} "
                   f"--blur {args.blur} --pixel-noise {args.pixel_noise}",
        "renders": int(len(data["detected"])),
        "derived": {**gates, "noise_model": "gaussian_relative", "noise_level": noise_level,
                    "heading_noise_rad": heading_noise,
                    "noise_level_depth_only": float(np.sqrt(np.mean(rel_x ** 2))),
                    "noise_level_lateral_only": float(np.sqrt(np.mean(rel_y ** 2))),
                    "inside_gates": statistics(data, inside)},
        "distance_sweep": {f"{d:.2f}": statistics(data, dist & (data["grid"] == d)) for d in DISTANCES},
        "view_angle_sweep": {f"{d:.0f}m": {f"{a:.0f}": statistics(data, angle & (data["distance"] == d)
                                                                  & (data["grid"] == a)) for a in VIEW_ANGLES}
                             for d in ANGLE_SWEEP_DISTANCES},
        "image_matched": fit_image_matched(data, config.camera, gates),
        "gazebo_table": gazebo_table(config),
    }
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(result, indent=1, allow_nan=True) + "\n")
    rendering = (f"blur {args.blur:g} px, pixel noise {args.pixel_noise:g}" if args.blur or args.pixel_noise
                 else "noiseless renders")
    plot(data, gates, noise_level, result["image_matched"], rendering, args.png)
    example_view(config, args.png.with_name("sensor_camera_view.png"))
    g = result["derived"]
    print(f"max_range {g['max_range']:.2f} m, max_view_angle {g['max_view_angle_deg']:.0f} deg, "
          f"min_pixel_size {g['min_pixel_size']:g} px ({g['disagreements']}/{g['samples']} disagreements), "
          f"noise_level {noise_level:.4f}, heading_noise {heading_noise:.4f} rad -> {args.json}, {args.png}")
    print("image-matched: " + ", ".join(f"{k} {v:.4g}" for k, v in result["image_matched"].items()))


if __name__ == "__main__":
    main()
