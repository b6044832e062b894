"""On-board observations: every robot's camera, odometry, messages and frame estimator (no overhead camera).

Card
----
:class:`OnboardProvider` (an :class:`~minik_env.observation.ObservationProvider`), one ``update`` per env step:

1. sense: ``detect_all(poses, sensor_config, rng)`` (``sensor="marker"``), the image pipeline
   ``minik_env.sensing.detect_image`` per observer (``sensor="aruco_image"``), or the fast model matched to it,
   ``detect_all(poses, image_matched(sensor_config), rng)`` (``sensor="marker_matched"``); under the last two the
   config's noise figures only set the estimator's weights, so all three run the same estimator;
2. every robot posts a :class:`~minik_env.estimation.Message` (its odometry and sightings in its own F^i(0)) on a
   :class:`~minik_env.estimation.MessageBus` (``comm_delay_steps``, ``comm_drop_rate``);
3. every robot's :class:`~minik_env.estimation.FrameEstimator` takes its inbox.

``estimates()`` places every robot j in i's current body frame from i's estimate of j in F^i(0) (seed eq. 25 with
the latest odometry of j that i received) and i's own odometry; ``initial_frame_positions()`` gives those F^i(0)
positions themselves (NaN where unknown). ``reset`` starts empty buses and estimators; the env's first ``update``
(t = 0, all odometry at the origin) senses the initial layout.

With a perfect bus (delay 0, no drops) every robot receives the same messages, so one estimator serves all robots
(``transforms(root=i)``); the results are those of N separate estimators (tests/test_onboard.py checks this).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from minik_env.config import SENSORS, EstimatorConfig, SensorConfig
from minik_env.estimation import FrameEstimator, Message, MessageBus, Weighting
from minik_env.geometry import world_to_body
from minik_env.observation import MAX_AGE, Estimates, ObservationProvider
from minik_env.sensing import DetectionBatch, detect_all, detect_image
from minik_env.sensing.fast import image_matched

#: A camera model: true world poses ``(N, 3)``, config, rng -> the detections of every observer.
Detector = Callable[[np.ndarray, SensorConfig, np.random.Generator], DetectionBatch]


class OnboardProvider(ObservationProvider):
    """Partial information: cameras + odometry + messages + frame estimators (seed sections 3.2-3.3)."""

    name = "onboard"

    def __init__(self, n: int, sensor_config: SensorConfig, estimator_config: EstimatorConfig,
                 sensor: str = "marker", *, weighting: Weighting | None = None, detector: Detector | None = None,
                 share_estimators: bool = True) -> None:
        """weighting: least-squares noise model (default: from the sensor config); detector: replaces the camera
        model named by ``sensor``; share_estimators: one estimator for all robots when the bus is perfect."""
        if sensor not in SENSORS:
            raise ValueError(f"sensor must be one of {list(SENSORS)}, got {sensor!r}")
        self.n, self.sensor_config, self.estimator_config, self.sensor = n, sensor_config, estimator_config, sensor
        self.weighting = weighting or Weighting.from_sensor(sensor_config)
        self._detector = detector
        self._share = share_estimators
        self._estimates: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None

    def reset(self, poses: np.ndarray, rng: np.random.Generator) -> None:
        sensor_rng, bus_rng = rng.spawn(2)
        cfg = self.estimator_config
        self._rng = sensor_rng
        self._bus = MessageBus(self.n, cfg.comm_delay_steps, cfg.comm_drop_rate, bus_rng)
        count = 1 if self._share and self._bus.perfect else self.n
        self._estimators = [FrameEstimator(i, self.n, cfg, self.weighting, all_roots=count == 1) for i in range(count)]
        if self._detector is None:
            self._detector = _DETECTORS[self.sensor]
        self._estimates = None

    def update(self, poses: np.ndarray, odometry: np.ndarray, t: float) -> None:
        batch = self._detector(np.asarray(poses, dtype=float), self.sensor_config, self._rng)
        self._estimates = None
        if self._bus.perfect and len(self._estimators) == 1:  # every message reaches everyone now: as arrays
            self._estimators[0].update_perfect(t, odometry, batch.seen, batch.rel, batch.heading)
            return
        # on a lossy link a robot also passes on its trusted pair estimates: a robot outside a pair then needs one
        # message of the pair's robots, not both a sighting and the matching odometry record (the square of the rate)
        fits = None if self._bus.perfect else [estimator.shared_fits() for estimator in self._estimators]
        for message in Message.from_batch(t, odometry, batch.seen, batch.rel, batch.heading, fits=fits):
            self._bus.post(message)
        inboxes = self._bus.deliver()
        for estimator in self._estimators:
            estimator.update(t, inboxes[estimator.index])

    def _estimator(self, i: int) -> FrameEstimator:
        return self._estimators[i if len(self._estimators) > 1 else 0]

    def _positions(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per robot i: positions of j in F^i(0) ``(N, N, 2)`` (NaN if unknown), known ``(N, N)``, age ``(N, N)``."""
        if self._estimates is None:
            if len(self._estimators) == 1:  # one estimator serves every root: all of them in one pass
                self._estimates = self._estimators[0].positions_of_roots(np.arange(self.n))
            else:
                rows = [self._estimator(i).positions(root=i) for i in range(self.n)]
                self._estimates = tuple(np.stack(x) for x in zip(*rows))
        return self._estimates

    def estimates(self) -> Estimates:
        positions, known, age = self._positions()
        own = np.stack([self._estimator(i).latest_odometry()[0][i] for i in range(self.n)])  # (N, 3) in F^i(0)
        rel = world_to_body(own[:, None, :], np.where(known[..., None], positions, 0.0))  # (N, N, 2)
        rel[~known] = 0.0
        return Estimates(rel, known.copy(), np.minimum(age, MAX_AGE))  # unknown: the age of a forming estimate

    def initial_frame_positions(self) -> np.ndarray:
        return self._positions()[0].copy()

    def all_known(self) -> bool:
        """Every robot knows every other robot (directly or through a chain)."""
        return bool(self._positions()[1].all())


def _detect_matched_all(poses: np.ndarray, config: SensorConfig, rng: np.random.Generator) -> DetectionBatch:
    """The image-matched fast model; the config's own noise figures only set the estimator's weights."""
    return detect_all(poses, image_matched(config), rng)


def _detect_image_all(poses: np.ndarray, config: SensorConfig, rng: np.random.Generator) -> DetectionBatch:
    """The image pipeline, one rendered camera image per observer, assembled into a batch."""
    n = poses.shape[0]
    seen, rel = np.zeros((n, n), dtype=bool), np.zeros((n, n, 2))
    heading, faces = np.zeros((n, n)), np.zeros((n, n, 4), dtype=bool)
    for i in range(n):
        others = np.delete(np.arange(n), i)  # the observer is not among its own targets
        for det in detect_image(poses[i], poses[others], config, rng):
            j = others[det.index]
            seen[i, j] = True
            rel[i, j] = det.x, det.y
            heading[i, j] = det.heading
            faces[i, j, [s - 1 for s in det.faces]] = True
    return DetectionBatch(seen, rel, heading, faces)


_DETECTORS: dict[str, Detector] = {"marker": detect_all, "aruco_image": _detect_image_all,
                                   "marker_matched": _detect_matched_all}
