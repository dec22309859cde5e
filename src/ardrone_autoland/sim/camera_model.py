"""The bottom camera as it really is: its sensor's detail, its intrinsics, its mounting.

The AR.Drone 2.0's bottom camera is a QVGA sensor (320x240, SDK guide section 2); the
firmware streams it as 640x360 H.264. The detail is the sensor's, the geometry the
stream's: the renderer draws the 640x360 view with the stream's calibration, and this
module throws the extra detail away by reducing the frame to the sensor size (area
average, as a sensor integrates light) and scaling it back up (bilinear, as a cheap
firmware scaler would). The calibration is unchanged, so the marker lands on the same
pixels, only blurrier.

A real camera also differs from its calibration: :func:`true_bottom_camera` is the camera
the renderer draws with (the scenario's focal-length and principal-point errors applied to
the calibration the ground station keeps), and :func:`mounting_rotation` its fixed
rotation against the body. Both change only the rendered image, never the truth the
bench scores against.
"""

from __future__ import annotations

from dataclasses import replace

import cv2
import numpy as np
from numpy.typing import NDArray

from ardrone_autoland.geometry import rot_x, rot_y
from ardrone_autoland.sim.scenario import Scenario
from ardrone_autoland.vision.camera import CameraModel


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


def true_bottom_camera(scenario: Scenario, calibrated: CameraModel) -> CameraModel:
    """The bottom camera the scenario's drone really has, given the ``calibrated`` one.

    ``calibrated`` itself when the scenario has no calibration error.
    """
    scale = 1.0 + scenario.camera_focal_error
    dx, dy = scenario.camera_principal_point_offset_px
    if scale == 1.0 and dx == 0.0 and dy == 0.0:
        return calibrated
    return replace(
        calibrated,
        fx_px=calibrated.fx_px * scale,
        fy_px=calibrated.fy_px * scale,
        cx_px=calibrated.cx_px + dx,
        cy_px=calibrated.cy_px + dy,
    )


def mounting_rotation(scenario: Scenario) -> NDArray[np.float64] | None:
    """The true bottom camera's axes in the nominal one's (None: mounted as designed).

    ``r_world_cam @ mounting_rotation(...)`` is the true camera-to-world rotation: a turn
    about the camera's x axis, then about its (turned) y axis.
    """
    ax, ay = scenario.camera_misalignment_rad
    if ax == 0.0 and ay == 0.0:
        return None
    rotation: NDArray[np.float64] = rot_x(ax) @ rot_y(ay)
    return rotation
