"""The landing over real sockets: :func:`run_landing`, the asyncio adapter around the
ground-station core (:mod:`ardrone_autoland.groundstation`), and what it needs of a drone.

The names of the old single ``mission`` module are re-exported here.
"""

from ardrone_autoland.config import make_detector
from ardrone_autoland.groundstation import (
    Controller,
    LandingResult,
    MissionUpdate,
    Outcome,
    describe_abort,
    pilot_config_from,
    preflight_problem,
    select_observation,
)
from ardrone_autoland.mission.protocols import (
    CommandResult,
    DataStream,
    Detector,
    LandingDrone,
    NavdataDropCounts,
    RecorderLike,
)
from ardrone_autoland.mission.runner import land_and_wait, run_landing

__all__ = [
    "CommandResult",
    "Controller",
    "DataStream",
    "Detector",
    "LandingDrone",
    "LandingResult",
    "MissionUpdate",
    "NavdataDropCounts",
    "Outcome",
    "RecorderLike",
    "describe_abort",
    "land_and_wait",
    "make_detector",
    "pilot_config_from",
    "preflight_problem",
    "run_landing",
    "select_observation",
]
