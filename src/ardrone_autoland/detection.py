"""The marker detector a landing config describes, for the adapters that fly it."""

from __future__ import annotations

from typing import TYPE_CHECKING

from ardrone_autoland.config import LandingConfig, landing_pad, vision_kwargs

if TYPE_CHECKING:
    from ardrone_autoland.vision import MarkerDetector


def make_detector(config: LandingConfig) -> MarkerDetector:
    """The marker detector the config describes (camera file, marker id, size, dictionary,
    landing pad). Reads the camera file: call it off the event loop. Raises ConfigError
    for a pad the config cannot build."""
    from ardrone_autoland.vision import MarkerDetector
    from ardrone_autoland.vision.camera import CameraModel, load_camera

    camera = (
        load_camera(config.camera.file) if config.camera.file else CameraModel.ardrone2_bottom()
    )
    marker = config.marker
    marker_id = marker.marker_id
    return MarkerDetector(
        camera,
        marker_size_m=marker.marker_size_m,
        dictionary=marker.dictionary,
        marker_id=None if marker_id is None or marker_id < 0 else marker_id,
        pad=landing_pad(config),
        **vision_kwargs(config),
    )
