"""Marker detection, pose from the bottom camera and camera calibration (OpenCV)."""

from ardrone_autoland.vision.calibration import (
    CalibrationResult,
    ViewSelector,
    calibrate_chessboard,
    find_chessboard,
    format_report,
)
from ardrone_autoland.vision.camera import (
    CameraModel,
    format_ros_camera_info,
    load_camera,
    parse_ros_camera_info,
    save_camera,
)
from ardrone_autoland.vision.dictionaries import aruco_dictionary
from ardrone_autoland.vision.markers import (
    LandingPad,
    MarkerDetector,
    MarkerObservation,
    PadMarker,
)

__all__ = [
    "CalibrationResult",
    "CameraModel",
    "LandingPad",
    "MarkerDetector",
    "MarkerObservation",
    "PadMarker",
    "ViewSelector",
    "aruco_dictionary",
    "calibrate_chessboard",
    "find_chessboard",
    "format_report",
    "format_ros_camera_info",
    "load_camera",
    "parse_ros_camera_info",
    "save_camera",
]
