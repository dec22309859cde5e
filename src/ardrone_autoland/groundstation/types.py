"""The values the ground-station core takes in and gives out."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from enum import Enum, StrEnum

from ardrone_autoland.control.types import Command, Phase
from ardrone_autoland.estimation import Estimate


class FlightPhase(StrEnum):
    """What the landing is doing: the core's own stages, then the controller's phases.

    Equal to its string, which is what the recorder and the status line show.
    """

    PREFLIGHT = "preflight"
    TAKEOFF = "takeoff"
    APPROACH = "APPROACH"
    SEARCH = "SEARCH"
    CENTER = "CENTER"
    ALIGN = "ALIGN"
    DESCEND = "DESCEND"
    TOUCHDOWN = "TOUCHDOWN"
    ABORT = "ABORT"

    @classmethod
    def of(cls, phase: Phase) -> FlightPhase:
        return cls[phase.name]


class Outcome(StrEnum):
    """How a landing ended, as a kind; ``LandingResult.reason`` says it in words."""

    LANDED = "landed"
    ABORTED = "aborted"  # the controller aborted and landed in place
    REFUSED = "refused"  # never took off: the preflight said no
    VIDEO_LOST = "video_lost"
    TIMEOUT = "timeout"
    LINK_LOST = "link_lost"  # navdata stopped: the adapter raises LinkLostError
    TAKEOFF_FAILED = "takeoff_failed"  # the adapter raises MissionAborted
    ERROR = "error"  # the adapter's own failure (an exception, a cancellation)


class ActionKind(Enum):
    """A command for the drone client, in the order the core asks for them."""

    FLAT_TRIM = "flat_trim"
    SELECT_BOTTOM_CAMERA = "select_bottom_camera"  # answer with on_camera_selected()
    TAKEOFF = "takeoff"  # REF take-off bit: also "stay flying" for a drone taken over
    MOVE = "move"  # Action.command: a progressive PCMD
    HOVER = "hover"
    LAND = "land"
    EMERGENCY = "emergency"  # the toggle: the core asks for it once


@dataclass(frozen=True, slots=True)
class Action:
    kind: ActionKind
    command: Command | None = None  # for MOVE


@dataclass(frozen=True, slots=True)
class Record:
    """One entry for the flight recorder (``kind`` "event" is also a log line)."""

    kind: str
    t_s: float | None
    fields: Mapping[str, object] = field(default_factory=dict)


@dataclass(frozen=True, slots=True)
class FrameInfo:
    """What the core needs to know of a decoded video frame (not its pixels)."""

    frame_number: int
    received_s: float
    timestamp_ms: int  # PaVE timestamp, on the drone's clock
    width_px: int
    height_px: int


@dataclass(frozen=True, slots=True)
class DetectionRequest:
    """Detect markers in this frame, with the camera attitude at its capture time."""

    frame: FrameInfo
    capture_s: float
    attitude_rad: tuple[float, float] | None
    reference_s: float = 0.0
    """The frame's receive time corrected by its PaVE timestamp (``capture_s`` plus the
    base latency assumed): what the latency fit works with."""
    tilt_offset_rad: tuple[float, float] = (0.0, 0.0)
    """The measured camera tilt error already added to ``attitude_rad``."""


@dataclass(frozen=True, slots=True)
class LandingResult:
    """How a landing ended."""

    landed: bool
    """True only when the pilot brought the drone down on the marker."""
    reason: str
    """``"landed"``, or why it did not (an abort reason, a refusal)."""
    phase: str
    duration_s: float
    """From the start of the landing (take-off command or first tick) to the end."""
    final_estimate: Estimate | None
    """The pilot's last fused estimate, or None if the pilot never started."""
    distance_m: float | None
    """Horizontal distance from the camera to the marker centre at the end, from the last
    marker fix if one was recent, else from the estimate."""
    airborne: bool
    """Whether the drone may still be in the air as this returns: it flew during this call
    and navdata has not confirmed it landed (False after a confirmed touchdown or abort
    landing, and when it never left the ground). True means: go and check on it."""
    frames: int
    detections: int
    navdata_samples: int
    ticks: int
    dropped_packets: int
    max_nav_age_s: float
    max_frame_age_s: float
    flew: bool = False
    """Whether the drone was in the air during this call (took off, or was taken over while
    flying), whatever happened next."""
    marker_id: int | None = None
    """The marker the landing steered on: ``[marker] marker_id``, or without one the id
    locked onto at the first fix (see :func:`select_observation`); None if none was seen."""
    outcome: Outcome = Outcome.LANDED
    """The kind of ending; ``reason`` is the sentence."""
    touchdown_cut: bool = False
    """The motors were cut by this landing's own touchdown (the emergency toggle below the
    touchdown height), so an emergency state now is ours, not a crash's."""


@dataclass(frozen=True, slots=True)
class MissionUpdate:
    """What the status line shows, sent to ``on_update`` after each tick."""

    t_s: float
    phase: str
    position_m: tuple[float, float, float] | None
    distance_m: float | None
    fps: float
    battery_pct: float | None
    link_pct: float
    nav_age_s: float
    frame_age_s: float
    command: Command
    """What the controller asked for this tick (before a video-stall hover override)."""
    video_stalled: bool
    altitude_m: float | None = None
    """The latest navdata altitude (sonar), also before the pilot starts (take-off)."""


__all__ = [
    "Action",
    "ActionKind",
    "DetectionRequest",
    "FlightPhase",
    "FrameInfo",
    "LandingResult",
    "MissionUpdate",
    "Outcome",
    "Record",
]
