"""Frozen configuration dataclasses.

`EnvConfig` is the one configuration of the environment; its fields are the keyword arguments of
:func:`minik_env.parallel_env`. The sensing, odometry and estimation modules take their own narrow configs
(`CameraConfig`, `SensorConfig`, `EstimatorConfig`), which `EnvConfig` builds for them.
Defaults come from the reference implementation (``minik_env/data/reference_scenarios.json``) unless noted.

Bounds (a ValueError names the field): ``substeps`` 1..1000, ``max_steps`` and ``hold_steps`` 1..10_000_000,
``comm_delay_steps`` 0..10_000, ``render_size`` 1..4096, ``max_robots`` 2..1000; ``max_range > 0``,
``0 < max_view_angle <= pi``, ``min_pixel_size >= 0``, ``outlier_scale >= 0`` (the gates are refused with
``sensor="aruco_image"`` and ``"marker_matched"`` unless left at their defaults: neither uses them; so is
``noise_level``), ``connect_limit_s > 0`` or None; ``SensorConfig``'s ``range_bias_px``, ``detection_softness_px``
and ``flip_cue_px >= 0``, ``flip_softness_px > 0``;
``dt * v_max / substeps <= radius``
(a body must not move further than its radius per physics substep, or it passes through walls and other robots).
``hold_steps <= max_steps`` is checked by :meth:`EnvConfig.check_success_possible`, which the benchmark harness calls
(the env accepts it: training runs truncated episodes).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

OBSERVATIONS = ("onboard", "oracle")
SENSORS = ("marker", "aruco_image", "marker_matched")
NOISE_MODELS = ("none", "gaussian_relative", "uniform", "stereo")
ESTIMATORS = ("seed", "lsq")
ODOMETRY_SOURCES = ("encoder", "exact")


@dataclass(frozen=True)
class CameraConfig:
    """Pinhole camera and ArUco marker cube of a minik robot (reference "camera" constants)."""

    image_width: int = 640
    image_height: int = 480
    fx: float = 278.0
    fy: float = 278.0
    cx: float = 320.0
    cy: float = 240.0
    horizontal_fov: float = 1.71103427  # rad
    forward_offset: float = 0.15  # camera ahead of the robot centre, m
    stereo_baseline: float = 0.10  # two webcams, left one 0.05 m off the axis
    aruco_dictionary: str = "DICT_6X6_250"
    marker_side: float = 0.15  # m
    marker_offset: float = 0.15  # marker face centre from robot centre, m


@dataclass(frozen=True)
class SensorConfig:
    """Detection gates and noise of the on-board camera sensor (fast model and image pipeline)."""

    camera: CameraConfig = field(default_factory=CameraConfig)
    max_range: float = 4.0  # m, calibrated against the image pipeline (docs/sensing.md)
    max_view_angle: float = math.radians(70.0)  # between a face normal and the line of sight
    min_pixel_size: float = 10.0  # apparent marker width in pixels (calibrated, docs/sensing.md)
    occlusion_radius: float = 0.21  # bodies of other robots block lines of sight
    noise_model: str = "gaussian_relative"
    noise_level: float = 0.016  # sigma / distance, calibrated against the image pipeline (docs/sensing.md)
    heading_noise: float = 0.19  # rad, std of the measured marker normal (calibrated: 10.7 deg RMS, docs/sensing.md)
    dropout_rate: float = 0.0  # probability a true detection is lost
    outlier_rate: float = 0.0  # probability a detection is replaced by a gross outlier
    outlier_scale: float = 2.0  # m, spread of outliers
    # terms of the image-matched model (minik_env.sensing.fast.IMAGE_MATCHED); their defaults switch them off
    range_bias_px: float = 0.0  # the marker looks this much narrower: ranges grow by range_bias_px * d / (fx side)
    detection_softness_px: float = 0.0  # > 0: faces decode with probability logistic((w - min_pixel_size) / this)
    flip_cue_px: float = 0.0  # > 0: normals flip with probability 0.5 logistic((this - cue) / flip_softness_px)
    flip_softness_px: float = 1.0  # cue = w0^2 |sin(view angle)| / fx, w0 = fx side / d (minik_env.sensing.noise)

    def __post_init__(self) -> None:
        for name in ("range_bias_px", "detection_softness_px", "flip_cue_px"):
            _check_number(name, getattr(self, name), low=0.0)
        _check_number("flip_softness_px", self.flip_softness_px, low=0.0, strict=True)


#: Noise level used when a noise model is chosen without a level. ``gaussian_relative``: sigma = s * distance,
#: SensorConfig's calibrated default (the reference implementation used 0.05); ``uniform``: +-a metres (the seed's
#: turtlesim tests used 0.1, 0.5, 1, 2); ``stereo``: disparity noise in pixels.
DEFAULT_NOISE_LEVEL = {"none": 0.0, "gaussian_relative": SensorConfig.noise_level, "uniform": 0.1, "stereo": 0.5}


@dataclass(frozen=True)
class EstimatorConfig:
    """Frame-transformation estimator (seed's pos_calculator) and robot-to-robot messaging."""

    method: str = "lsq"
    window_s: float = 10.0  # observations older than this are forgotten (reference)
    min_displacement: float = 0.3  # m between the two observations used by the seed's methods
    # lsq: a pair is trusted only once its variance at max(the gate's lever, this times the mean range of its
    # sightings) is under the gate (0: the gate's lever alone, minik_v5), so a far pair, whose rotation chains carry
    # farther, must be surer
    trust_range_factor: float = 1.25
    # s, lsq: correspondences of two robots that have both stayed within 5 cm (odometry) since they were made, such as
    # robots turning in place, outlive window_s up to this age (0: off, minik_v5; else longer than window_s)
    still_window_s: float = 60.0
    # m, lsq: a pair whose variance at this lever (no range factor) has once been under the trust gate is
    # *provisional*: the provisional chains follow it before it is trusted (None: off, the estimator's default; the
    # env's is 2, EnvConfig.provisional_lever)
    provisional_lever: float | None = None
    comm_delay_steps: int = 0
    comm_drop_rate: float = 0.0


@dataclass(frozen=True)
class EnvConfig:
    """Every setting of :class:`minik_env.MinikParallelEnv`. See the module card in ``minik_env/env.py``."""

    # world
    radius: float = 0.21  # m, circle around the reference 0.3 m box
    v_max: float = 0.2  # m/s
    omega_max: float = math.pi / 3  # rad/s
    dt: float = 0.1  # s, control step (10 Hz)
    substeps: int = 10  # physics substeps per control step
    arena: tuple[float, float, float, float] | None = (-14.0, 6.0, -10.0, 10.0)  # xmin, xmax, ymin, ymax
    # episode
    max_steps: int = 3000
    hold_steps: int = 100
    connect_limit_s: float | None = None  # s: end (truncate) an episode whose robots do not all know each other then
    start_extent: float | None = None  # m, side of the square of random starts; None: rho * sqrt(N) + 2
    # observation
    observation: str = "onboard"
    oracle_noise: float = 0.0  # m, std of gaussian noise on every position in oracle mode (reference complete mode)
    sensor: str = "marker"
    goal_in_observation: bool = False  # append the goal block (minik_env.observation): for learned policies
    max_robots: int | None = None  # robot slots of the observation (None: N); > N pads, needs goal_in_observation
    noise_model: str = "gaussian_relative"
    noise_level: float | None = None  # None: DEFAULT_NOISE_LEVEL of the model (gaussian_relative: SensorConfig's)
    heading_noise: float = SensorConfig.heading_noise
    dropout_rate: float = SensorConfig.dropout_rate
    outlier_rate: float = SensorConfig.outlier_rate
    outlier_scale: float = SensorConfig.outlier_scale
    # detection gates of the fast marker sensor (the image pipeline's come from its images)
    max_range: float = SensorConfig.max_range
    max_view_angle: float = SensorConfig.max_view_angle
    min_pixel_size: float = SensorConfig.min_pixel_size
    odometry_noise: float = 0.0  # per-step multiplicative std on v and omega (reference: off)
    odometry: str = "encoder"  # what odometry integrates: the commanded wheel speeds, or "exact" body velocities
    estimator: str = EstimatorConfig.method
    window_s: float = EstimatorConfig.window_s
    min_displacement: float = EstimatorConfig.min_displacement
    trust_range_factor: float = EstimatorConfig.trust_range_factor
    still_window_s: float = EstimatorConfig.still_window_s
    # m: observe provisional estimates, made through pairs trusted at this lever (None: off, minik_v6; lsq only, the
    # seed estimator places no robot provisionally; the env card)
    provisional_lever: float | None = 2.0
    comm_delay_steps: int = 0
    comm_drop_rate: float = 0.0
    comm_message_size: int = 512  # numbers per env.comm message (float32: 2 KiB)
    # reward
    progress_weight: float = 1.0
    collision_penalty: float = 1.0
    success_bonus: float = 10.0
    proximity_penalty: float = 0.0  # weight of the closeness term (minik_env.reward); 0: off
    proximity_margin: float = 0.1  # m of clearance where the closeness term starts
    # rendering
    render_mode: str | None = None
    render_size: int = 640
    show_rho: bool = False

    def __post_init__(self) -> None:
        _check_choice("observation", self.observation, OBSERVATIONS)
        _check_choice("sensor", self.sensor, SENSORS)
        _check_choice("noise_model", self.noise_model, NOISE_MODELS)
        _check_choice("estimator", self.estimator, ESTIMATORS)
        _check_choice("odometry", self.odometry, ODOMETRY_SOURCES)
        if self.render_mode not in (None, "rgb_array", "human"):
            raise ValueError(f"render_mode must be None, 'rgb_array' or 'human', got {self.render_mode!r}")
        for name in ("radius", "v_max", "omega_max", "dt", "window_s", "max_range", "max_view_angle",
                     "proximity_margin"):
            _check_number(name, getattr(self, name), low=0.0, strict=True)
        for name in ("heading_noise", "odometry_noise", "min_displacement", "oracle_noise", "progress_weight",
                     "collision_penalty", "success_bonus", "outlier_scale", "min_pixel_size", "proximity_penalty",
                     "trust_range_factor", "still_window_s"):
            _check_number(name, getattr(self, name), low=None if name in REWARD_WEIGHTS else 0.0)
        for name in ("dropout_rate", "outlier_rate", "comm_drop_rate"):
            _check_number(name, getattr(self, name), low=0.0)
            if not getattr(self, name) < 1.0:
                raise ValueError(f"{name} must be in [0, 1), got {getattr(self, name)!r}")
        for name, (low, high) in INT_BOUNDS.items():
            value = getattr(self, name)
            if not (type(value) is int and low <= value <= high):  # bool is an int subclass: reject it
                raise ValueError(f"{name} must be an integer in [{low}, {high}], got {value!r}")
        step = self.dt * self.v_max / self.substeps
        if step > self.radius:  # a body that jumps further than its radius per substep tunnels through walls
            raise ValueError(f"dt * v_max / substeps = {step:g} m exceeds the robot radius {self.radius:g} m: a robot "
                             f"would pass through walls and other robots; raise substeps or lower dt or v_max")
        if 0.0 < self.still_window_s <= self.window_s:
            raise ValueError(f"still_window_s must be 0 (off) or longer than window_s ({self.window_s:g} s), got "
                             f"{self.still_window_s!r}: with a window_s that long, set still_window_s=0 or above it")
        if not isinstance(self.goal_in_observation, bool):
            raise ValueError(f"goal_in_observation must be True or False, got {self.goal_in_observation!r}")
        if self.max_robots is not None and not (type(self.max_robots) is int and 2 <= self.max_robots <= 1000):
            raise ValueError(f"max_robots must be None or an integer in [2, 1000], got {self.max_robots!r}")
        if self.start_extent is not None:
            _check_number("start_extent", self.start_extent, low=0.0, strict=True)
        if self.connect_limit_s is not None:
            _check_number("connect_limit_s", self.connect_limit_s, low=0.0, strict=True)
        if self.noise_level is not None:
            _check_number("noise_level", self.noise_level, low=0.0)
        if self.provisional_lever is not None:
            _check_number("provisional_lever", self.provisional_lever, low=0.0, strict=True)
        if self.sensor == "aruco_image" and (self.noise_level is not None or self.dropout_rate or self.outlier_rate):
            # the image pipeline's errors come from the rendered images; a noise model would be silently unused
            raise ValueError("noise_level, dropout_rate and outlier_rate apply to the fast marker sensor only, "
                             "not to sensor='aruco_image' (its errors come from the rendered images)")
        if self.sensor == "marker_matched" and self.noise_level is not None:
            raise ValueError("noise_level applies to sensor='marker' only, not to sensor='marker_matched' (its noise "
                             "is the image-matched calibration, minik_env.sensing.fast.IMAGE_MATCHED)")
        if not self.max_view_angle <= math.pi:
            raise ValueError(f"max_view_angle must be in (0, pi] rad, got {self.max_view_angle!r}")
        gates = [name for name in SENSOR_GATES if getattr(self, name) != getattr(SensorConfig, name)]
        if self.sensor != "marker" and gates:  # the images, or their calibration, decide what is detected: unused
            raise ValueError(f"{', '.join(gates)} apply to sensor='marker' only, not to sensor={self.sensor!r} "
                             f"(its detections come from the rendered images or their calibration)")
        if self.arena is not None:
            if len(self.arena) != 4 or not all(_is_real(v) and math.isfinite(v) for v in self.arena):
                raise ValueError(f"arena must be (xmin, xmax, ymin, ymax) or None, got {self.arena!r}")
            xmin, xmax, ymin, ymax = self.arena
            if xmax - xmin <= 4 * self.radius or ymax - ymin <= 4 * self.radius:
                raise ValueError(f"arena {self.arena!r} is too small for robots of radius {self.radius}")
            object.__setattr__(self, "arena", tuple(float(v) for v in self.arena))

    @classmethod
    def from_kwargs(cls, **kwargs) -> EnvConfig:
        """Build a config from keyword arguments, rejecting unknown names with the list of valid ones."""
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(kwargs) - names)
        if unknown:
            raise TypeError(f"unknown EnvConfig field(s) {unknown}; valid fields: {sorted(names)}")
        return cls(**kwargs)

    def sensor_config(self) -> SensorConfig:
        """The camera-sensor config this environment config describes."""
        level = DEFAULT_NOISE_LEVEL[self.noise_model] if self.noise_level is None else self.noise_level
        return SensorConfig(
            max_range=self.max_range,
            max_view_angle=self.max_view_angle,
            min_pixel_size=self.min_pixel_size,
            occlusion_radius=self.radius,
            noise_model=self.noise_model,
            noise_level=float(level),
            heading_noise=self.heading_noise,
            dropout_rate=self.dropout_rate,
            outlier_rate=self.outlier_rate,
            outlier_scale=self.outlier_scale,
        )

    def estimator_config(self) -> EstimatorConfig:
        return EstimatorConfig(
            method=self.estimator,
            window_s=self.window_s,
            min_displacement=self.min_displacement,
            trust_range_factor=self.trust_range_factor,
            still_window_s=self.still_window_s,
            provisional_lever=self.provisional_lever if self.estimator == "lsq" else None,
            comm_delay_steps=self.comm_delay_steps,
            comm_drop_rate=self.comm_drop_rate,
        )


    def check_success_possible(self) -> None:
        """Refuse ``hold_steps > max_steps``, under which no episode can succeed (the benchmark harness calls it for
        every suite task and job; the env itself accepts it, for training on truncated episodes)."""
        if self.hold_steps > self.max_steps:
            raise ValueError(f"hold_steps ({self.hold_steps}) exceeds max_steps ({self.max_steps}): no episode could "
                             f"succeed; lower hold_steps or raise max_steps")


#: EnvConfig fields that gate the fast marker sensor's detections (SensorConfig's, under the same names).
SENSOR_GATES = ("max_range", "max_view_angle", "min_pixel_size")
REWARD_WEIGHTS = ("progress_weight", "collision_penalty", "success_bonus", "proximity_penalty")  # any finite sign
#: Inclusive bounds of the integer fields: beyond them a suite could exhaust the machine (comm_delay_steps=1e9 takes
#: gigabytes, substeps=1e7 takes minutes per step).
INT_BOUNDS: dict[str, tuple[int, int]] = {
    "substeps": (1, 1000),
    "max_steps": (1, 10_000_000),
    "hold_steps": (1, 10_000_000),
    "render_size": (1, 4096),
    "comm_delay_steps": (0, 10_000),
    "comm_message_size": (1, 1_000_000),
}


def _is_real(value) -> bool:
    """A real number: int or float (numpy's too), not a bool, not a string."""
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, (bool, np.bool_))


def _check_number(name: str, value, low: float | None, strict: bool = False) -> None:
    """A finite real number (not a bool, not a string) above ``low`` (``> low`` when strict, else ``>=``)."""
    ok = _is_real(value) and math.isfinite(value)
    if ok and low is not None:
        ok = value > low if strict else value >= low
    if not ok:
        bound = "" if low is None else f" {'>' if strict else '>='} {low:g}"
        raise ValueError(f"{name} must be a finite number{bound}, got {value!r}")


def _check_choice(name: str, value: str, choices: tuple[str, ...]) -> None:
    if value not in choices:
        raise ValueError(f"{name} must be one of {list(choices)}, got {value!r}")
