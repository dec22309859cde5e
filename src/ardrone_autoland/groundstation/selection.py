"""Which marker to steer on, and the camera attitude at a frame's capture time."""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from typing import TYPE_CHECKING

from ardrone_autoland.estimation import NavReading
from ardrone_autoland.geometry import camera_tilt_from_navdata, world_to_heading

if TYPE_CHECKING:
    from ardrone_autoland.vision import MarkerObservation


def attitude_at(readings: Iterable[NavReading], t_s: float) -> tuple[float, float] | None:
    """Camera (roll, pitch) from the navdata reading closest in time to ``t_s``."""
    best = min(readings, key=lambda r: abs(r.time_s - t_s), default=None)
    if best is None:
        return None
    return camera_tilt_from_navdata(best.theta_rad, best.phi_rad)


def heading_offset_m(observation: MarkerObservation) -> tuple[float, float]:
    """Where the observed marker is from the drone: (forward, right) metres."""
    x, y, _ = (float(v) for v in observation.camera_position_m)
    return world_to_heading(-x, -y, float(observation.yaw_rad))


def select_observation(
    observations: Sequence[MarkerObservation],
    *,
    marker_id: int | None,
    expected_fr_m: tuple[float, float] | None,
) -> MarkerObservation | None:
    """The observation to steer on, or None.

    With ``marker_id`` (configured, or locked onto at the first fix) only that marker
    counts. Without one, quality does not choose: a decoy seen sharper than the landing
    marker would win. The marker chosen is the one nearest to where the estimate expects
    it, ``expected_fr_m`` = (forward, right) from the drone; that comparison is in the
    drone's heading frame because each observation's position is in its own marker's axes,
    and before the first fix the estimate's axes are the take-off heading, not the
    marker's. The estimate starts from ``[mission] target_m``, so that is the user's word
    on which marker is meant.
    """
    if marker_id is not None:
        observations = [o for o in observations if int(o.marker_id) == marker_id]
    if not observations:
        return None
    if marker_id is not None or expected_fr_m is None or len(observations) == 1:
        return max(observations, key=lambda o: float(o.quality))
    ef, er = expected_fr_m

    def miss_m(o: MarkerObservation) -> float:
        f, r = heading_offset_m(o)
        return math.hypot(f - ef, r - er)

    return min(observations, key=miss_m)
