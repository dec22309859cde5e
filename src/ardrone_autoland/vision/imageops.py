"""Small image and polygon helpers shared by detection and calibration."""

from __future__ import annotations

import math

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]


def to_gray(image: NDArray[np.uint8]) -> NDArray[np.uint8]:
    """8-bit grayscale from gray, single-channel, BGR or BGRA input.

    Decoded video frames are BGR, photos may be read with an alpha channel, and some
    pipelines keep a trailing channel axis of 1: all of them reach the detector.
    """
    if image.ndim == 2:
        return image
    if image.ndim == 3 and image.shape[2] == 1:
        return np.ascontiguousarray(image[:, :, 0])
    if image.ndim == 3 and image.shape[2] == 3:
        return np.asarray(cv2.cvtColor(image, cv2.COLOR_BGR2GRAY), dtype=np.uint8)
    if image.ndim == 3 and image.shape[2] == 4:
        return np.asarray(cv2.cvtColor(image, cv2.COLOR_BGRA2GRAY), dtype=np.uint8)
    raise ValueError(f"expected a gray, BGR or BGRA image, got shape {image.shape}")


def polygon_area_px(points: FloatArray) -> float:
    """Area of a simple polygon (Nx2, in order) by the shoelace formula."""
    x, y = points[:, 0], points[:, 1]
    # The shoelace sum without np.roll (called for every marker, several times a frame).
    inner = float(x[:-1] @ y[1:] - y[:-1] @ x[1:])
    return 0.5 * abs(inner + float(x[-1] * y[0] - y[-1] * x[0]))


def polygon_size_px(points: FloatArray) -> float:
    """Side of the square with the same area as the polygon."""
    return math.sqrt(polygon_area_px(points))


def detected_ids(ids: ArrayLike | None) -> NDArray[np.int64]:
    """ArUco's ``ids`` output as a flat int array, empty when nothing was found.

    OpenCV 4.x returns ``None`` when no marker is found, 5.x an empty ``(0,)`` array (and
    ``(N, 1)`` otherwise): every caller goes through here so both mean "nothing".
    """
    if ids is None:
        return np.zeros(0, dtype=np.int64)
    return np.asarray(ids, dtype=np.int64).reshape(-1)
