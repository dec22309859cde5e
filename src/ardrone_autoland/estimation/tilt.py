"""The camera's tilt error, measured against the marker.

The detector fixes the camera's roll and pitch to the IMU's (``solve_with_attitude``): one
small marker tells its tilt poorly, the IMU well. But the IMU's zero is the floor the
flat trim was done on, and the camera may sit a little tilted on the hull. A constant
tilt error ``e`` puts every fix ``z * e`` off (2 cm at 1 m for 20 mrad); the error
shrinks as the drone descends, so the estimate, which still remembers the higher fixes,
is off by more than the last fix where the gate commits.

The free 6-DoF pose (``MarkerObservation.tilt_residual_rad``) sees the error: noisy frame
to frame (about 10 mrad for a 60 px marker at 1.2 m, 3 mrad at 0.5 m, measured on the
bench), unbiased. The median over the last ``window`` fixes is the offset to add to the
IMU's camera tilt. Samples are kept against the IMU's raw tilt, whatever offset was
applied to the fix that gave them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, slots=True)
class TiltParams:
    min_samples: int = 30  # fewer fixes than this: no offset yet
    window: int = 300  # the median of the last this many
    # A residual this large is a misread quad or a swing between the navdata reading and
    # the frame, not the IMU's zero (a floor 6 degrees off level would not be flown).
    max_residual_rad: float = 0.1


@dataclass(frozen=True, slots=True)
class TiltSamples:
    """Camera (roll, pitch) residuals against the IMU's raw tilt, oldest first."""

    residuals_rad: tuple[tuple[float, float], ...] = ()


def add_residual(
    samples: TiltSamples,
    residual_rad: tuple[float, float],
    applied_rad: tuple[float, float],
    params: TiltParams,
) -> TiltSamples:
    """One fix's ``tilt_residual_rad``, measured with ``applied_rad`` added to the IMU's
    tilt, as a residual against the raw tilt."""
    roll = residual_rad[0] + applied_rad[0]
    pitch = residual_rad[1] + applied_rad[1]
    if not (math.isfinite(roll) and math.isfinite(pitch)):
        return samples
    if math.hypot(roll, pitch) > params.max_residual_rad:
        return samples
    kept = (*samples.residuals_rad, (roll, pitch))[-params.window :]
    return TiltSamples(kept)


def tilt_offset(samples: TiltSamples, params: TiltParams) -> tuple[float, float] | None:
    """The (roll, pitch) to add to the IMU's camera tilt, or None (too few fixes)."""
    if len(samples.residuals_rad) < params.min_samples:
        return None
    median = np.median(np.asarray(samples.residuals_rad, dtype=np.float64), axis=0)
    return float(median[0]), float(median[1])
