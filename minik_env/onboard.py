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
positions themselves (NaN where unknown). With ``EstimatorConfig.provisional_lever`` set, ``estimates()`` also
places the robots that i does not know but reaches through provisional pairs (``Estimates.provisional``).
``reset`` starts empty buses and estimators; the env's first ``update`` (t = 0, all odometry at the origin) senses the
initial layout.

With a perfect bus (delay 0, no drops) every robot receives the same messages, so one estimator serves all robots
(``transforms(root=i)``); the results are those of N separate estimators (tests/test_onboard.py checks this), and it
takes them as arrays (:meth:`~minik_env.estimation.FrameEstimator.update_perfect`), not as message records.

Teams (``teams=K``, what :class:`minik_env.batch.BatchedEnv` runs): the n robots are K teams of ``N = n / K`` (team k
is robots ``k N .. k N + N - 1``) that never see one another: ``detect_teams`` senses all of them at once, one
estimator serves all roots of all teams, ``reset`` takes one generator per team, ``update`` each team's time ``(K,)``
(a scalar: one clock for all), ``restart_team`` starts one team afresh, and ``estimates()`` and
``initial_frame_positions()`` have a leading team axis, ``(K, N, N, ...)``. Team k's numbers are those of a
provider of its N robots alone reset with its generator and updated at its times. Perfect bus and the fast marker
models only.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from minik_env.config import SENSORS, EstimatorConfig, SensorConfig
from minik_env.estimation import FrameEstimator, Message, MessageBus, Weighting
from minik_env.geometry import world_to_body
from minik_env.observation import MAX_AGE, Estimates, ObservationProvider
from minik_env.sensing import DetectionBatch, detect_all, detect_image, detect_teams
from minik_env.sensing.fast import image_matched
from minik_env.streams import StackedGenerators

#: A camera model: true world poses ``(N, 3)``, config, rng -> the detections of every observer.
Detector = Callable[[np.ndarray, SensorConfig, np.random.Generator], DetectionBatch]


class OnboardProvider(ObservationProvider):
    """Partial information: cameras + odometry + messages + frame estimators (seed sections 3.2-3.3)."""

    name = "onboard"

    def __init__(self, n: int, sensor_config: SensorConfig, estimator_config: EstimatorConfig,
                 sensor: str = "marker", *, weighting: Weighting | None = None, detector: Detector | None = None,
                 share_estimators: bool = True, teams: int | None = None, heading_drift: float = 0.0) -> None:
        """weighting: least-squares noise model (default: from the sensor config); detector: replaces the camera
        model named by ``sensor``; share_estimators: one estimator for all robots when the bus is perfect; teams: K
        independent teams of ``n / K`` robots (module card; None: one team, no team axis); heading_drift (rad^2/s):
        the default weighting's ``heading_drift_rate``, from the odometry noise (the env passes
        ``minik_env.estimation.heading_drift_rate``)."""
        if sensor not in SENSORS:
            raise ValueError(f"sensor must be one of {list(SENSORS)}, got {sensor!r}")
        if teams is not None and not (type(teams) is int and teams >= 1 and n % teams == 0):
            raise ValueError(f"teams must be None or an integer >= 1 that divides n = {n}, got {teams!r}")
        if teams is not None:
            link = (estimator_config.comm_delay_steps, estimator_config.comm_drop_rate)
            if link != (0, 0.0) or sensor == "aruco_image" or detector is not None or not share_estimators:
                raise ValueError(f"teams need a perfect link (comm_delay_steps 0, comm_drop_rate 0; got {link}), "
                                 f"a fast marker sensor ('marker' or 'marker_matched', got {sensor!r}), the built-in "
                                 f"detector and one shared estimator")
            if estimator_config.method != "lsq":
                raise ValueError(f"teams need the lsq estimator, got {estimator_config.method!r}")
        self.n, self.sensor_config, self.estimator_config, self.sensor = n, sensor_config, estimator_config, sensor
        self.teams = teams
        self.weighting = weighting or Weighting.from_sensor(sensor_config, heading_drift=heading_drift)
        self._detector = detector
        self._share = share_estimators
        self._estimates: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None

    def reset(self, poses: np.ndarray, rng: np.random.Generator | list[np.random.Generator]) -> None:
        """rng: the episode's generator, or with teams one generator per team."""
        cfg = self.estimator_config
        if self.teams is not None:
            if not (isinstance(rng, (list, tuple)) and len(rng) == self.teams):
                raise ValueError(f"{self.teams} teams need a list of {self.teams} generators, got {rng!r}")
            self._team_rngs = [r.spawn(2)[0] for r in rng]  # each team's as a provider of its own would spawn it
            self._rng, bus_rng = StackedGenerators(self._team_rngs, axis=0), None
        else:
            self._rng, bus_rng = rng.spawn(2)
        self._bus = MessageBus(self.n, cfg.comm_delay_steps, cfg.comm_drop_rate, bus_rng)
        count = 1 if self._share and self._bus.perfect else self.n
        self._estimators = [FrameEstimator(i, self.n, cfg, self.weighting, all_roots=count == 1, teams=self.teams or 1)
                            for i in range(count)]
        if self._detector is None:
            self._detector = _DETECTORS[self.sensor]
        self._estimates = None

    def restart_team(self, team: int, rng: np.random.Generator) -> None:
        """Start team ``team`` afresh with the generator of its new episode (teams only): its estimates are
        forgotten; the next :meth:`update_team` senses its start."""
        self._check_team(team)
        self._team_rngs[team] = rng.spawn(2)[0]
        self._rng = StackedGenerators(self._team_rngs, axis=0)
        self._estimators[0].forget_team(team)
        self._estimates = None

    def update_team(self, team: int, poses: np.ndarray, odometry: np.ndarray, t: np.ndarray) -> None:
        """Sense team ``team`` alone (its start after :meth:`restart_team`); poses ``(N, 3)`` its robots; odometry
        ``(n, 3)`` of every robot and t ``(K,)`` every team's time (the others' as of their last update)."""
        self._check_team(team)
        batch = self._detect(np.asarray(poses, dtype=float), self._team_rngs[team])
        blocks = []
        for x in (batch.seen, batch.rel, batch.heading):  # team's detections, nothing seen in the other teams
            block = np.zeros((self.teams,) + x.shape, dtype=x.dtype)
            block[team] = x
            blocks.append(_block_diagonal(block))
        self._estimators[0].update_perfect(t, odometry, *blocks)
        self._estimates = None

    def _check_team(self, team: int) -> None:
        if self.teams is None:
            raise ValueError("restart_team and update_team need a provider of teams (OnboardProvider(teams=K))")
        if not (isinstance(team, (int, np.integer)) and 0 <= team < self.teams):
            raise ValueError(f"team must be an integer in [0, {self.teams}), got {team!r}")

    def _detect(self, poses: np.ndarray, rng) -> DetectionBatch:
        """The detections of the teams ``(K, N, 3)`` (batch ``(K, N, N, ...)``) or of one team ``(N, 3)``."""
        config = image_matched(self.sensor_config) if self.sensor == "marker_matched" else self.sensor_config
        return detect_teams(poses, config, rng) if poses.ndim == 3 else detect_all(poses, config, rng)

    def update(self, poses: np.ndarray, odometry: np.ndarray, t: float) -> None:
        self._estimates = None
        if self.teams is not None:
            size = self.n // self.teams
            batch = self._detect(np.asarray(poses, dtype=float).reshape(self.teams, size, 3), self._rng)
            self._estimators[0].update_perfect(t, odometry, _block_diagonal(batch.seen), _block_diagonal(batch.rel),
                                               _block_diagonal(batch.heading))
            return
        batch = self._detector(np.asarray(poses, dtype=float), self.sensor_config, self._rng)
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
        """Per robot i: positions of j in F^i(0) ``(N, N, 2)`` (NaN if unknown), known ``(N, N)``, age ``(N, N)``;
        with teams ``(K, N, N, ...)``, each team's block. Cached until the next update."""
        if self._estimates is None:
            self._estimates = self._place_all()
        return self._estimates

    def _place_all(self, provisional: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`_positions`, computed; provisional: through the provisional pairs too (known: reached by those
        chains), which only :meth:`estimates` reads, once per update."""
        if len(self._estimators) == 1:  # one estimator serves every root: all of them in one pass
            placed = self._estimators[0].positions_of_roots(np.arange(self.n), provisional)
            if self.teams is not None:  # rows (R, M, ...) of each root's own team -> (K, M, M, ...)
                size = self.n // self.teams
                placed = tuple(x.reshape((self.teams, size) + x.shape[1:]) for x in placed)
            return placed
        rows = [self._estimator(i).positions_of_roots(np.array([i]), provisional) for i in range(self.n)]
        return tuple(np.concatenate(x) for x in zip(*rows))

    def estimates(self) -> Estimates:
        positions, known, age = self._positions()
        provisional = None
        if self.estimator_config.provisional_lever is not None:  # the robots only provisional chains reach
            provisional = np.zeros_like(known)
            if not known.all():  # once everyone knows everyone there is nobody left for those chains to place
                usable_positions, usable, _ = self._place_all(provisional=True)
                provisional = usable & ~known
                # their age stays that of a forming estimate, as without provisional estimates: a controller that
                # does not read them (the discovery's searcher reads the ages) sees the same observation but for the
                # flag
                positions = np.where(provisional[..., None], usable_positions, positions)
        if len(self._estimators) == 1:
            own = self._estimators[0].latest_odometry()[0]  # (n, 3): robot i's own pose in F^i(0)
        else:
            own = np.stack([self._estimator(i).latest_odometry()[0][i] for i in range(self.n)])
        own = own.reshape(known.shape[:-1] + (3,))  # (N, 3), with teams (K, N, 3)
        placed = known if provisional is None else known | provisional
        rel = world_to_body(own[..., :, None, :], np.where(placed[..., None], positions, 0.0))  # (..., N, N, 2)
        rel[~placed] = 0.0
        # unknown (provisional too): the age of a forming estimate
        return Estimates(rel, known.copy(), np.minimum(age, MAX_AGE), provisional)

    def initial_frame_positions(self) -> np.ndarray:
        return self._positions()[0].copy()

    def all_known(self) -> bool:
        """Every robot knows every other robot (directly or through a chain)."""
        return bool(self._positions()[1].all())


def _block_diagonal(blocks: np.ndarray) -> np.ndarray:
    """Team blocks ``(K, N, N, ...)`` as one ``(K N, K N, ...)`` array, zeros between teams."""
    k, n = blocks.shape[:2]
    out = np.zeros((k, n, k, n) + blocks.shape[3:], dtype=blocks.dtype)
    team = np.arange(k)
    out[team, :, team] = blocks  # (K, N, N, ...): team k's rows and columns
    return out.reshape((k * n, k * n) + blocks.shape[3:])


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
