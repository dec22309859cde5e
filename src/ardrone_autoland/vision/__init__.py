"""Marker detection, pose from the bottom camera and camera calibration (OpenCV)."""

from ardrone_autoland.vision.camera import (
    CameraModel,
    format_ros_camera_info,
    load_camera,
    parse_ros_camera_info,
    save_camera,
)
from ardrone_autoland.vision.markers import (
    LandingPad,
    MarkerDetector,
    MarkerObservation,
    PadMarker,
    aruco_dictionary,
)

__all__ = [
    "CameraModel",
    "LandingPad",
    "MarkerDetector",
    "MarkerObservation",
    "PadMarker",
    "aruco_dictionary",
    "format_ros_camera_info",
    "load_camera",
    "parse_ros_camera_info",
    "save_camera",
]
