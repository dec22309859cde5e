"""control layer: PID, motion slicing, landing phases, ``step()`` and the pure pilot."""

from ardrone_autoland.control.phases import STRATEGIES, ControllerConfig, ControllerState
from ardrone_autoland.control.pid import ALTITUDE_PID, YAW_PID, PidConfig, PidState, pid_update
from ardrone_autoland.control.slicing import SlicingConfig, SlicingState, plan_slot, slicing_update
from ardrone_autoland.control.step import step, velocity_to_tilt
from ardrone_autoland.control.types import (
    HOVER_COMMAND,
    LAND_COMMAND,
    AbortReason,
    Command,
    Observation,
    Phase,
)

__all__ = [
    "ALTITUDE_PID",
    "HOVER_COMMAND",
    "LAND_COMMAND",
    "STRATEGIES",
    "YAW_PID",
    "AbortReason",
    "Command",
    "ControllerConfig",
    "ControllerState",
    "Observation",
    "Phase",
    "PidConfig",
    "PidState",
    "SlicingConfig",
    "SlicingState",
    "pid_update",
    "plan_slot",
    "slicing_update",
    "step",
    "velocity_to_tilt",
]
