"""The pure pilot: estimator + controller in one value.

The ground-station core (:mod:`ardrone_autoland.groundstation`) drives these three
functions, for ``autoland fly`` and ``autoland bench`` alike:

* :func:`observe_navdata` whenever a navdata reading arrives,
* :func:`observe_marker` whenever a video frame has been through the detector, with the
  frame's *capture* time (lag-compensated fusion),
* :func:`tick` at the control rate, giving the :class:`Command` to send.

Wire conversions (navdata packets to readings, commands to AT values) live with the
adapters, in :mod:`ardrone_autoland.wire`.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

from ardrone_autoland.control.phases import ControllerConfig, ControllerState
from ardrone_autoland.control.step import step
from ardrone_autoland.control.types import Command, LoopResponse, Observation, Phase
from ardrone_autoland.estimation.fusion import (
    EstimatorParams,
    EstimatorState,
    NavReading,
    VisionFix,
    estimate_at,
    fuse_navdata,
    fuse_vision,
    initial_estimator,
)
from ardrone_autoland.geometry import heading_to_world

__all__ = [
    "NavReading",
    "PilotConfig",
    "PilotState",
    "initial_pilot",
    "observe_marker",
    "observe_navdata",
    "observe_response",
    "position_from_marker_offset",
    "tick",
]


@dataclass(frozen=True, slots=True)
class PilotConfig:
    estimator: EstimatorParams = field(default_factory=EstimatorParams)
    controller: ControllerConfig = field(default_factory=ControllerConfig)
    # Detections worse than this are ignored (a partly hidden or blurred marker).
    min_quality: float = 0.0
    marker_id: int | None = None  # None: any marker id


@dataclass(frozen=True, slots=True, eq=False)
class PilotState:
    estimator: EstimatorState
    controller: ControllerState = field(default_factory=ControllerState)
    navdata_time_s: float | None = None
    battery_pct: float = 100.0
    flying: bool = True
    emergency: bool = False
    last_marker: Any = None  # the latest vision.MarkerObservation
    last_marker_capture_s: float | None = None
    frames: int = 0
    frames_with_marker: int = 0
    response: LoopResponse | None = None  # the drone's response, once measured in flight

    @property
    def phase(self) -> Phase:
        return self.controller.phase

    @property
    def done(self) -> bool:
        return self.controller.done


def position_from_marker_offset(
    forward_m: float, right_m: float, altitude_m: float, yaw_rad: float = 0.0
) -> tuple[float, float, float]:
    """The drone's position in the marker frame, given where the user says the marker is
    (``forward_m`` ahead, ``right_m`` to the right of the drone) and the drone's yaw."""
    dx, dy = heading_to_world(forward_m, right_m, yaw_rad)
    return -dx, -dy, altitude_m


def initial_pilot(
    now_s: float,
    position_m: tuple[float, float, float],
    config: PilotConfig,
    *,
    yaw_offset_rad: float = 0.0,
) -> PilotState:
    """A pilot starting at ``position_m`` (marker frame; an approximate guess is fine).

    ``yaw_offset_rad`` maps the navdata heading to the marker frame
    (``yaw = -psi + offset``); the first marker fixes refine it.
    """
    est = initial_estimator(now_s, position_m, yaw_offset_rad, config.estimator)
    return PilotState(estimator=est)


def observe_navdata(pilot: PilotState, reading: NavReading, config: PilotConfig) -> PilotState:
    est = fuse_navdata(pilot.estimator, reading, config.estimator)
    return replace(
        pilot,
        estimator=est,
        navdata_time_s=reading.time_s
        if pilot.navdata_time_s is None
        else max(pilot.navdata_time_s, reading.time_s),
        battery_pct=reading.battery_pct,
        flying=reading.flying,
        emergency=reading.emergency,
    )


def observe_marker(
    pilot: PilotState, observation: Any, capture_time_s: float, config: PilotConfig
) -> PilotState:
    """Fuse one processed frame: ``observation`` is a vision.MarkerObservation or None."""
    pilot = replace(pilot, frames=pilot.frames + 1)
    if observation is None:
        return pilot
    if config.marker_id is not None and observation.marker_id != config.marker_id:
        return pilot
    quality = getattr(observation, "quality", 1.0)
    if quality is not None and quality < config.min_quality:
        return pilot
    x, y, z = (float(v) for v in observation.camera_position_m)
    fix = VisionFix(capture_time_s, (x, y, z), float(observation.yaw_rad))
    est = fuse_vision(pilot.estimator, fix, config.estimator)
    return replace(
        pilot,
        estimator=est,
        last_marker=observation,
        last_marker_capture_s=capture_time_s,
        frames_with_marker=pilot.frames_with_marker + 1,
    )


def observe_response(pilot: PilotState, response: LoopResponse | None) -> PilotState:
    """The drone's response to commands as measured so far (None: forget it)."""
    return replace(pilot, response=response)


def tick(pilot: PilotState, now_s: float, config: PilotConfig) -> tuple[Command, PilotState]:
    """One control tick at ``now_s``: the estimate propagated to now, then ``step``."""
    estimate = estimate_at(pilot.estimator, now_s, config.estimator)
    obs = Observation(
        time_s=now_s,
        estimate=estimate,
        navdata_time_s=pilot.navdata_time_s,
        battery_pct=pilot.battery_pct,
        flying=pilot.flying,
        emergency=pilot.emergency,
        marker=pilot.last_marker,
        response=pilot.response,
    )
    command, controller = step(pilot.controller, obs, config.controller)
    return command, replace(pilot, controller=controller)
