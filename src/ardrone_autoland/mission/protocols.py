"""What :func:`~ardrone_autoland.mission.run_landing` needs of a drone, a detector and a
recorder, as protocols: a user's own client or a test double fits without subclassing."""

from __future__ import annotations

from collections.abc import Awaitable, Sequence
from typing import TYPE_CHECKING, Literal, Protocol, TypeVar

if TYPE_CHECKING:
    from ardrone_autoland.images import Image
    from ardrone_autoland.transport.navdata import NavdataSample
    from ardrone_autoland.transport.video import VideoFrame
    from ardrone_autoland.vision import MarkerObservation

_T_co = TypeVar("_T_co", covariant=True)

# What a drone command may return: None (the Drone's commands are synchronous, sent at
# once) or an awaitable, for a client whose commands are coroutines; the runner awaits it.
CommandResult = Awaitable[None] | None


class DataStream(Protocol[_T_co]):
    """A stream of values as :func:`run_landing` reads it: ``transport.streams.LatestStream``
    (what the Drone returns), or any async generator.

    ``__anext__`` gives the next (newest) value and raises ``StopAsyncIteration`` when the
    channel closed; ``aclose`` is called when the runner is done with the stream.
    """

    def __anext__(self) -> Awaitable[_T_co]: ...

    def aclose(self) -> Awaitable[None]: ...


class NavdataDropCounts(Protocol):
    """The one counter :class:`LandingResult` reports (``drone.DroneStats`` has it)."""

    @property
    def navdata_dropped(self) -> int: ...


class LandingDrone(Protocol):
    """Exactly what :func:`run_landing` uses of a drone.

    :class:`ardrone_autoland.drone.Drone` satisfies it; so can a user's own client or a
    test double, without subclassing. Streams: ``navdata()`` and ``frames()`` each return
    a new stream of ``transport.navdata.NavdataSample`` / ``transport.video.VideoFrame``
    values (plain frozen dataclasses; construct them from your own sources). Commands may
    be plain methods or coroutines (see ``CommandResult``); ``use_camera`` is awaited.
    ``emergency()`` is called at most once per landing, since it toggles on the drone.

    Optional, outside the protocol: a ``stats`` attribute with ``navdata_dropped``
    (:class:`NavdataDropCounts`, as ``drone.DroneStats``) fills
    ``LandingResult.dropped_packets``; without it that count is 0.
    """

    def navdata(self) -> DataStream[NavdataSample]: ...

    def frames(self) -> DataStream[VideoFrame]: ...

    def use_camera(self, camera: Literal["bottom", "front"]) -> Awaitable[None]: ...

    def flat_trim(self) -> CommandResult: ...

    def takeoff(self) -> CommandResult: ...

    def land(self) -> CommandResult: ...

    def hover(self) -> CommandResult: ...

    def emergency(self) -> CommandResult: ...

    def move(self, *, roll: float, pitch: float, gaz: float, yaw: float) -> CommandResult: ...


class Detector(Protocol):
    """What the runner uses of a marker detector (``vision.MarkerDetector`` is one).

    Called in a worker thread, one frame at a time, with the frame's image and the
    camera's (roll, pitch) from navdata near the capture time (or None).
    """

    def detect(
        self, image: Image, *, attitude_rad: tuple[float, float] | None = None
    ) -> Sequence[MarkerObservation]: ...


class RecorderLike(Protocol):
    """What the runner writes to (``recorder.FlightRecorder`` is one)."""

    def record(self, kind: str, t_s: float | None, **fields: object) -> None: ...

    def add_frame(
        self, image: Image, t_s: float, observation: MarkerObservation | None = None
    ) -> None: ...
