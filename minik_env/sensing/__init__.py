"""On-board camera sensing: the fast marker model (default) and the image ArUco pipeline.

``detect_all(poses, config, rng)`` is the environment's hot path; ``detect(observer_pose, target_poses, config, rng)``
is the same model for one observer. ``detect_image`` (image pipeline) is exported by ``aruco_image``'s author.
"""

from minik_env.sensing.fast import detect, detect_all, visible_faces
from minik_env.sensing.types import Detection, DetectionBatch

__all__ = ["Detection", "DetectionBatch", "detect", "detect_all", "visible_faces"]
from minik_env.sensing.aruco_image import detect_image, render_camera_view  # noqa: E402

__all__ += ["detect_image", "render_camera_view"]
