"""Pinhole camera model of the bottom camera, and its calibration files."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray


@dataclass(frozen=True, slots=True)
class CameraModel:
    """Intrinsics of one camera stream, in pixels of that stream."""

    width_px: int
    height_px: int
    fx_px: float
    fy_px: float
    cx_px: float
    cy_px: float
    distortion: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0)

    @classmethod
    def ardrone2_bottom(cls) -> CameraModel:
        """The paper's calibration of the AR.Drone 2.0 bottom camera for the 640x360 stream."""
        return cls(width_px=640, height_px=360, fx_px=687.6, fy_px=687.4, cx_px=315.5, cy_px=185.5)

    @property
    def matrix(self) -> NDArray[np.float64]:
        """The 3x3 camera matrix K."""
        return np.array(
            [[self.fx_px, 0.0, self.cx_px], [0.0, self.fy_px, self.cy_px], [0.0, 0.0, 1.0]]
        )

    @property
    def dist_coeffs(self) -> NDArray[np.float64]:
        return np.asarray(self.distortion, dtype=np.float64)
