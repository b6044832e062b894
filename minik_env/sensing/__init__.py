"""On-board camera sensing: the fast marker model (default), its image-matched variant and the image ArUco pipeline.

``detect_all(poses, config, rng)`` is the environment's hot path (``detect_teams`` the same for the K teams of a
batched env); ``detect(observer_pose, target_poses, config, rng)``
is the same model for one observer; ``detect_image(observer_pose, target_poses, config, rng)`` renders the camera
image and detects its markers with OpenCV (``sensor="aruco_image"``); ``fast.image_matched(config)`` is the fast
model with the terms fitted to that pipeline (``sensor="marker_matched"``). All return ``Detection`` records.
"""

from minik_env.sensing.aruco_image import detect_image, render_camera_view
from minik_env.sensing.fast import detect, detect_all, detect_teams, visible_faces
from minik_env.sensing.types import Detection, DetectionBatch

__all__ = ["Detection", "DetectionBatch", "detect", "detect_all", "detect_image", "detect_teams",
           "render_camera_view", "visible_faces"]
