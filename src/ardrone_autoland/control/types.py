"""The values the controller consumes and produces, independent of the wire format."""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum, StrEnum
from typing import Any

from ardrone_autoland.estimation.fusion import Estimate


class Phase(Enum):
    APPROACH = "approach"  # marker not seen: fly on the Kalman estimate to the given position
    SEARCH = "search"  # arrived, marker not seen: bounded climb and square pattern
    CENTER = "center"  # motion slicing (or PID) on the vision-corrected pose
    ALIGN = "align"  # yaw PID, only while centred so the marker stays in view
    DESCEND = "descend"  # altitude PID while holding the centre
    TOUCHDOWN = "touchdown"  # below the touchdown height: land, motors off
    ABORT = "abort"  # lands in place; ControllerState.reason says why

    @property
    def terminal(self) -> bool:
        return self in (Phase.TOUCHDOWN, Phase.ABORT)


class AbortReason(StrEnum):
    """Why the controller aborted (``ControllerState.reason``); equal to its string."""

    MARKER_LOST = "marker_lost"
    MARKER_NOT_FOUND = "marker_not_found"
    LINK_LOST = "link_lost"
    BATTERY_LOW = "battery_low"
    TIMEOUT = "timeout"
    EMERGENCY = "emergency"
    NOT_FLYING = "not_flying"


def _bounded(value: float) -> float:
    if not math.isfinite(value):
        return 0.0
    return max(-1.0, min(1.0, value))


@dataclass(frozen=True, slots=True)
class Command:
    """Normalised PCMD values in [-1, 1] (Parrot signs, see geometry.py) and mode flags.

    ``hover`` = PCMD flag 0 (the drone's own position hold; the values are ignored),
    ``land`` = land now, ``emergency`` = cut the motors.
    """

    roll: float = 0.0
    pitch: float = 0.0
    gaz: float = 0.0
    yaw: float = 0.0
    hover: bool = False
    land: bool = False
    emergency: bool = False

    @classmethod
    def move(cls, roll: float, pitch: float, gaz: float, yaw: float) -> Command:
        """A progressive command with every value forced finite and into [-1, 1]."""
        return cls(_bounded(roll), _bounded(pitch), _bounded(gaz), _bounded(yaw))


HOVER_COMMAND = Command(hover=True)
LAND_COMMAND = Command(land=True)
EMERGENCY_COMMAND = Command(emergency=True)


@dataclass(frozen=True, slots=True)
class LoopResponse:
    """The drone's measured response to progressive commands: the attitude follows the
    commanded tilt ``latency_s`` later (command trip, firmware, navdata trip) through a
    first-order lag, at ``tilt_gain_rad`` radians per PCMD unit."""

    latency_s: float
    time_constant_s: float
    tilt_gain_rad: float
    # (forward, right) tilt-equivalent of the acceleration the commands do not explain:
    # the trim error (estimation/trim.py); None until measured.
    trim_rad: tuple[float, float] | None = None


@dataclass(frozen=True, slots=True)
class Observation:
    """Everything one controller tick may look at, measured up to ``time_s``."""

    time_s: float
    estimate: Estimate
    navdata_time_s: float | None = None  # reception time of the latest navdata; None = never
    battery_pct: float = 100.0
    flying: bool = True
    emergency: bool = False
    marker: Any = None  # the latest vision.MarkerObservation, or None; informational
    response: LoopResponse | None = None  # measured in flight; None: not yet

    @property
    def navdata_age_s(self) -> float:
        return math.inf if self.navdata_time_s is None else self.time_s - self.navdata_time_s
