"""The bottom camera's real detail: a small sensor whose frames the firmware upscales.

The AR.Drone 2.0's bottom camera is a QVGA sensor (320x240, SDK guide section 2); the
firmware streams it as 640x360 H.264. The detail is the sensor's, the geometry the
stream's: the renderer draws the 640x360 view with the stream's calibration, and this
module throws the extra detail away by reducing the frame to the sensor size (area
average, as a sensor integrates light) and scaling it back up (bilinear, as a cheap
firmware scaler would). The calibration is unchanged, so the marker lands on the same
pixels, only blurrier.
"""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray

from ardrone_autoland.sim.scenario import Scenario


def sensor_view(image: NDArray[np.uint8], scenario: Scenario, bottom: bool) -> NDArray[np.uint8]:
    """The rendered frame as the scenario's camera sensor delivers it (bottom camera only)."""
    if not bottom:
        return image
    return native_resolution(
        image, (scenario.camera_native_width_px, scenario.camera_native_height_px)
    )


def native_resolution(image: NDArray[np.uint8], native_px: tuple[int, int]) -> NDArray[np.uint8]:
    """``image`` as a ``native_px`` (width, height) sensor upscaled to its size would show it.

    ``(0, 0)`` (or the image's own size) returns ``image`` itself.
    """
    w, h = native_px
    height, width = image.shape[:2]
    if w <= 0 or h <= 0 or (w, h) == (width, height):
        return image
    small = cv2.resize(image, (w, h), interpolation=cv2.INTER_AREA)
    return np.asarray(cv2.resize(small, (width, height), interpolation=cv2.INTER_LINEAR))
