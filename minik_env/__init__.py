"""minik: multi-robot realization of goal topologies with on-board ArUco sensing (a PettingZoo environment)."""

from minik_env.config import CameraConfig, EnvConfig, EstimatorConfig, SensorConfig
from minik_env.env import MinikParallelEnv, env, parallel_env, raw_env
from minik_env.task import Task

__version__ = "0.1.0"

__all__ = [
    "CameraConfig", "EnvConfig", "EstimatorConfig", "MinikParallelEnv", "SensorConfig", "Task", "env",
    "parallel_env", "raw_env", "__version__",
]
