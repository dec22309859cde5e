"""The ground-station core: every decision of a landing, with no I/O (see :mod:`.core`)."""

from ardrone_autoland.groundstation.core import (
    Controller,
    GroundStation,
    describe_abort,
    estimate_of,
    pilot_config_from,
    preflight_problem,
)
from ardrone_autoland.groundstation.selection import attitude_at, select_observation
from ardrone_autoland.groundstation.types import (
    Action,
    ActionKind,
    DetectionRequest,
    FlightPhase,
    FrameInfo,
    LandingResult,
    MissionUpdate,
    Outcome,
    Record,
)

__all__ = [
    "Action",
    "ActionKind",
    "Controller",
    "DetectionRequest",
    "FlightPhase",
    "FrameInfo",
    "GroundStation",
    "LandingResult",
    "MissionUpdate",
    "Outcome",
    "Record",
    "attitude_at",
    "describe_abort",
    "estimate_of",
    "pilot_config_from",
    "preflight_problem",
    "select_observation",
]
