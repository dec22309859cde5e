"""run_landing: the asyncio adapter around the ground-station core.

Three loops feed :class:`~ardrone_autoland.groundstation.GroundStation` and carry out what
it asks: navdata readings as they arrive, video frames through the detector in a worker
thread (the newest frame wins: the stream holds one), and ticks at the deadline the core
gives. Nothing here decides; every decision is the core's, so ``autoland bench`` (which
drives the same core in virtual time) measures this landing.

Safety that needs I/O lives here: any exception or cancellation while the drone may be
airborne makes the core land first, then re-raises. The Drone's keepalive repeats the last
command every 30 ms, so the drone always has a command stream while this runs.
"""

from __future__ import annotations

import asyncio
import contextlib
import inspect
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import structlog

from ardrone_autoland import clock
from ardrone_autoland.config import LandingConfig, make_detector
from ardrone_autoland.errors import (
    ArdroneError,
    LinkLostError,
    MissionAborted,
    StreamClosedError,
)
from ardrone_autoland.groundstation import (
    ActionKind,
    Controller,
    FrameInfo,
    GroundStation,
    LandingResult,
    MissionUpdate,
    Outcome,
)
from ardrone_autoland.mission.protocols import (
    CommandResult,
    DataStream,
    Detector,
    LandingDrone,
    RecorderLike,
)
from ardrone_autoland.protocol.navdata import LANDED_STATES
from ardrone_autoland.wire import nav_reading_from_navdata

if TYPE_CHECKING:
    from ardrone_autoland.estimation import NavReading

log = structlog.get_logger(__name__)


async def _sent(result: CommandResult) -> None:
    """Await a command's result when the client's commands are coroutines."""
    if inspect.isawaitable(result):
        await result


async def _aclose(stream: DataStream[object]) -> None:
    # Closing is cleanup after the landing's outcome is known: its failure must not
    # replace that outcome.
    with contextlib.suppress(Exception):
        await stream.aclose()


def _dropped(drone: LandingDrone) -> int:
    """Navdata packets the client dropped (old, foreign or invalid), 0 if it does not
    count them: ``stats`` is optional in :class:`LandingDrone`."""
    # getattr twice, as the attribute is optional and a user's client may have a ``stats``
    # of its own shape: a missing count must not fail a landing that is already over.
    stats = getattr(drone, "stats", None)
    return int(getattr(stats, "navdata_dropped", 0))


def _camera_size(detector: Detector) -> tuple[int, int] | None:
    camera = getattr(detector, "camera", None)
    size = getattr(camera, "size_px", None)
    return (int(size[0]), int(size[1])) if size is not None else None


class _Adapter:
    """One landing's wiring: lives on one event loop, so no locks around the core."""

    def __init__(
        self,
        drone: LandingDrone,
        core: GroundStation,
        recorder: RecorderLike | None,
        on_update: Callable[[MissionUpdate], object] | None,
        detector: Detector,
        now: Callable[[], float],
    ) -> None:
        self.drone, self.core, self.recorder = drone, core, recorder
        self.on_update, self.detector, self.now = on_update, detector, now
        self.wake = asyncio.Event()
        self.commands = asyncio.Lock()  # actions run in the order the core asked for them

    def event(self, name: str, **fields: object) -> None:
        """An event of the adapter's own (after the core is done), recorded and logged."""
        log.info(name, **fields)
        if self.recorder is not None:
            self.recorder.record("event", self.now(), event=name, **fields)

    async def flush(self) -> None:
        """Write the core's records, then carry out its actions in order."""
        self._write_records()
        async with self.commands:
            while actions := self.core.take_actions():
                for action in actions:
                    await self._execute(action.kind, action.command)
                self._write_records()
        self.wake.set()

    def _write_records(self) -> None:
        for record in self.core.take_records():
            if record.kind == "event":
                fields = dict(record.fields)
                name = str(fields.pop("event"))
                log.info(name, **fields)
            elif record.kind == "phase":
                log.info("phase_changed", **record.fields, t_s=round(record.t_s or 0.0, 3))
            if self.recorder is not None:
                self.recorder.record(record.kind, record.t_s, **record.fields)

    async def _execute(self, kind: ActionKind, command: Any) -> None:
        drone = self.drone
        if kind is ActionKind.MOVE:
            await _sent(
                drone.move(
                    roll=float(command.roll),
                    pitch=float(command.pitch),
                    gaz=float(command.gaz),
                    yaw=float(command.yaw),
                )
            )
        elif kind is ActionKind.HOVER:
            await _sent(drone.hover())
        elif kind is ActionKind.LAND:
            await _sent(drone.land())
        elif kind is ActionKind.EMERGENCY:
            await _sent(drone.emergency())
        elif kind is ActionKind.TAKEOFF:
            await _sent(drone.takeoff())
        elif kind is ActionKind.FLAT_TRIM:
            await _sent(drone.flat_trim())
        elif kind is ActionKind.SELECT_BOTTOM_CAMERA:
            await drone.use_camera("bottom")
            self.core.on_camera_selected(self.now())

    async def navdata_loop(self) -> None:
        stream = self.drone.navdata()
        try:
            while not self.core.done:
                try:
                    sample = await stream.__anext__()
                except StopAsyncIteration:
                    self.core.on_navdata_ended(self.now())
                    await self.flush()
                    return
                reading = nav_reading_from_navdata(sample.navdata, sample.received_s)
                if reading is None:  # a bootstrap packet without the demo option
                    continue
                self.core.on_navdata(
                    reading,
                    self.now(),
                    sequence=int(sample.navdata.sequence),
                    state=int(sample.navdata.state),
                )
                await self.flush()
        finally:
            await _aclose(stream)

    async def video_loop(self) -> None:
        stream = self.drone.frames()
        try:
            while not self.core.done:
                try:
                    frame = await stream.__anext__()
                except StopAsyncIteration:
                    log.warning("video_stream_ended")
                    return  # the stall watchdog takes it from here
                height, width = frame.image.shape[:2]
                info = FrameInfo(
                    frame_number=int(frame.frame_number),
                    received_s=float(frame.received_s),
                    timestamp_ms=int(frame.timestamp_ms),
                    width_px=int(width),
                    height_px=int(height),
                )
                request = self.core.on_frame(info, self.now())
                if request is None:
                    await self.flush()
                    continue
                # Never on the loop: OpenCV holds the GIL only briefly, so navdata and
                # ticks keep flowing while this runs. Frames arriving meanwhile replace
                # each other in the latest-value stream: the newest wins.
                observations = await asyncio.to_thread(
                    self.detector.detect, frame.image, attitude_rad=request.attitude_rad
                )
                chosen = self.core.on_detections(request, list(observations), self.now())
                if self.recorder is not None and self.core.flying:
                    self.recorder.add_frame(frame.image, info.received_s, chosen)
                await self.flush()
        finally:
            await _aclose(stream)

    async def tick_loop(self) -> None:
        core = self.core
        while not core.done:
            delay_s = core.next_deadline_s() - self.now()
            if delay_s > 0:
                self.wake.clear()
                with contextlib.suppress(TimeoutError):
                    async with asyncio.timeout(delay_s):
                        await self.wake.wait()
                continue  # re-read the deadline: an input may have moved it
            update = core.tick(self.now())
            await self.flush()
            if update is not None and self.on_update is not None:
                self.on_update(update)

    async def run(self) -> None:
        tasks = [
            asyncio.create_task(self.navdata_loop(), name="mission-navdata"),
            asyncio.create_task(self.video_loop(), name="mission-video"),
            asyncio.create_task(self.tick_loop(), name="mission-ticks"),
        ]
        pending = set(tasks)
        try:
            while pending and not self.core.done:
                done, pending = await asyncio.wait(pending, return_when=asyncio.FIRST_COMPLETED)
                for task in done:
                    # A loop that ended cleanly (the video stream closed) leaves the rest to
                    # the stall watchdog; one that failed ends the landing with its error.
                    error = None if task.cancelled() else task.exception()
                    if error is not None:
                        raise error
        except BaseException as error:
            # Ctrl-C (cancellation) and bugs alike: the drone must not be left flying.
            self.core.on_error(repr(error), self.now())
            await self.flush()
            raise
        finally:
            for task in tasks:
                task.cancel()
            await asyncio.gather(*tasks, return_exceptions=True)


async def run_landing(
    drone: LandingDrone,
    config: LandingConfig | None = None,
    *,
    recorder: RecorderLike | None = None,
    on_update: Callable[[MissionUpdate], object] | None = None,
    controller: Controller | None = None,
    detector: Detector | None = None,
    takeoff: bool = True,
    now: Callable[[], float] = clock.monotonic_s,
    clear_touchdown_emergency: bool = True,
) -> LandingResult:
    """Take off (unless already flying), find the marker and land on it.

    ``drone`` is typed as the :class:`LandingDrone` protocol rather than the concrete
    client: a connected :class:`ardrone_autoland.drone.Drone` is one, and so is a user's
    own client or a test double with the same two streams and six commands (commands may
    be coroutines). ``controller`` replaces the pilot's ``tick`` (see :data:`Controller`):
    ``(PilotState, now_s, PilotConfig) -> (Command, PilotState)``; wrap
    ``control.pilot.tick`` to change what it does. ``detector`` (a :class:`Detector`, such
    as ``vision.MarkerDetector``) replaces the one built from ``config``. ``on_update``
    receives a :class:`MissionUpdate` after each tick; its return value is ignored.
    ``takeoff=False`` refuses a drone on the ground (a flying one is still taken over).
    ``clear_touchdown_emergency``: after a landing that ended with this call's own
    touchdown motor cut (the emergency toggle), leave emergency once navdata shows the
    drone on the ground and still (``drone.clear_emergency()``, when the client has one),
    so the drone is ready for the next flight. Never after an emergency this call did not
    cause (a crash, a second Ctrl-C, the drone's own cut-out).

    Returns a :class:`LandingResult`; ``landed`` is true only when the drone came down on
    the marker. Raises :class:`LinkLostError` when navdata stops (after sending land),
    :class:`MissionAborted` when the take-off does not happen, and re-raises any other
    error after sending land.
    """
    config = config or LandingConfig()
    if detector is None:
        detector = await asyncio.to_thread(make_detector, config)
    core = GroundStation(
        config, now(), controller=controller, takeoff=takeoff, camera_size_px=_camera_size(detector)
    )
    adapter = _Adapter(drone, core, recorder, on_update, detector, now)
    await adapter.run()
    if core.outcome is Outcome.LINK_LOST:
        raise LinkLostError(core.reason)
    if core.outcome is Outcome.TAKEOFF_FAILED:
        raise MissionAborted(core.reason)
    result = core.result(now(), dropped_packets=_dropped(drone))
    if clear_touchdown_emergency and result.landed and result.touchdown_cut:
        # Our own touchdown cut, confirmed on the ground: the only emergency we clear.
        await _clear_touchdown_emergency(drone, adapter)
    return result


async def _clear_touchdown_emergency(drone: LandingDrone, adapter: _Adapter) -> None:
    """Leave the emergency of our own touchdown cut; a failure is recorded, not raised."""
    clear = getattr(drone, "clear_emergency", None)  # optional in LandingDrone
    if clear is None:
        adapter.event("emergency_left_set", reason="the client has no clear_emergency()")
        return
    try:
        cleared = await clear()
    except ArdroneError as error:
        adapter.event("emergency_not_cleared", error=str(error))
        return
    adapter.event("emergency_cleared" if cleared else "emergency_not_set")


async def _wait_for_state(
    drone: LandingDrone, accept: Callable[[NavReading], bool], timeout_s: float, what: str
) -> NavReading:
    stream = drone.navdata()
    try:
        async with asyncio.timeout(timeout_s):
            while True:
                try:
                    sample = await stream.__anext__()
                except StopAsyncIteration:
                    raise LinkLostError("the navdata stream ended") from None
                reading = nav_reading_from_navdata(sample.navdata, sample.received_s)
                if reading is not None and accept(reading):
                    return reading
    except TimeoutError:
        raise MissionAborted(f"{what} did not happen within {timeout_s:.1f} s") from None
    finally:
        await _aclose(stream)


async def land_and_wait(drone: LandingDrone, timeout_s: float) -> bool:
    """Send land and wait until navdata says landed; True when it did (the CLI's Ctrl-C
    path, outside a landing)."""
    await _sent(drone.land())
    try:
        await _wait_for_state(
            drone, lambda r: int(r.ctrl_state) in LANDED_STATES, timeout_s, "landing"
        )
    except (MissionAborted, LinkLostError, StreamClosedError):
        return False
    return True


__all__ = ["land_and_wait", "run_landing"]
