"""Marker detection, pose from the bottom camera and camera calibration (OpenCV)."""

from ardrone_autoland.vision.camera import CameraModel

__all__ = ["CameraModel"]
