"""The mission runner: the only place that wires the drone's streams to the pure core.

:func:`run_landing` reads ``drone.navdata()`` and ``drone.frames()``, runs marker detection
and pose in a worker thread, feeds the pure pilot (``control.pilot``: navdata readings, and
marker fixes at their capture time) and calls its ``tick`` at a fixed rate and on each new
frame, then sends the command. Everything the pilot sees and decides goes to the flight
recorder in the order it happened, so ``autoland replay`` can repeat it.

Safety belongs here too, because only this layer knows what the drone is doing:

* the preflight refuses to take off in emergency or with a low battery;
* navdata silent beyond ``mission.navdata_timeout_s``: the link is lost; we cannot tell
  whether our commands still arrive, so we say that the drone's own watchdog will hover
  and land it, and raise :class:`LinkLostError`;
* video silent beyond ``mission.video_stall_s``: hover in place (the pilot would otherwise
  start searching on a blind estimate); beyond ``mission.video_abort_s``: land;
* any exception or cancellation while airborne: land first, then re-raise. The Drone's
  keepalive repeats the last command every 30 ms, so the drone always has a command
  stream while this runs.
"""

from __future__ import annotations

import asyncio
import contextlib
import inspect
import math
from collections import deque
from collections.abc import Awaitable, Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Literal, Protocol, TypeVar

import structlog

from ardrone_autoland import clock
from ardrone_autoland.config import LandingConfig, landing_pad, vision_kwargs
from ardrone_autoland.control import AbortReason, Command, Phase
from ardrone_autoland.control import pilot as pilot_mod
from ardrone_autoland.control.pilot import PilotConfig, PilotState
from ardrone_autoland.errors import LinkLostError, MissionAborted, StreamClosedError
from ardrone_autoland.estimation import Estimate, EstimatorParams, NavReading, estimate_at
from ardrone_autoland.geometry import camera_tilt_from_navdata, world_to_heading

if TYPE_CHECKING:
    # Types only: importing vision loads OpenCV, and the transport types come with the
    # asyncio client, neither of which the runner needs to be imported.
    from ardrone_autoland.transport.navdata import NavdataSample
    from ardrone_autoland.transport.video import Image, VideoFrame
    from ardrone_autoland.vision import MarkerDetector, MarkerObservation

log = structlog.get_logger(__name__)

# estimate_at at the estimator's own time does not predict, so the params do not matter.
_ESTIMATOR_DEFAULTS = EstimatorParams()

# ctrl_state major values (protocol.navdata.CtrlState) used here.
_LANDED_STATES = {0, 1, 2}  # DEFAULT, INIT, LANDED
_AIRBORNE_STATES = {3, 4, 7, 9}  # FLYING, HOVERING, TRANS_GOTOFIX, TRANS_LOOPING
_TAKEOFF_STATE = 6
_LANDING_STATE = 8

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


Controller = Callable[[PilotState, float, PilotConfig], tuple[Command, PilotState]]
"""A controller is the pilot's tick, ``control.pilot.tick`` by default.

It receives the pilot state (estimator and controller state, with every navdata reading
and marker fix observed so far), the time ``now_s`` on the runner's clock and the
:class:`~ardrone_autoland.control.pilot.PilotConfig` built from the landing config; it
returns the :class:`~ardrone_autoland.control.types.Command` to send now and the next
pilot state. The runner decides the landing is over when the returned state's phase is
terminal (TOUCHDOWN: landed, ABORT: ``controller.reason``), so a wrapper around
``pilot.tick`` that edits the command keeps those rules.
"""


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


async def _sent(result: CommandResult) -> None:
    """Await a command's result when the client's commands are coroutines."""
    if inspect.isawaitable(result):
        await result


class _Runner:
    """One landing's mutable wiring state. Lives on one event loop: no locks needed,
    because every pilot update is a synchronous call between awaits."""

    def __init__(
        self,
        drone: LandingDrone,
        config: LandingConfig,
        recorder: RecorderLike | None,
        on_update: Callable[[MissionUpdate], object] | None,
        controller: Controller | None,
        detector: Detector,
        now: Callable[[], float],
    ) -> None:
        self.drone = drone
        self.config = config
        self.recorder = recorder
        self.on_update = on_update
        self.controller: Controller = controller or pilot_mod.tick
        self.detector = detector
        self.now = now
        self.pilot_config = pilot_config_from(config)
        self.pilot: PilotState | None = None  # created when the drone is airborne: start()
        self.phase = "preflight"
        self.last_nav: NavReading | None = None
        self.last_nav_s = -math.inf
        self.last_frame_s = -math.inf
        self.nav_history: deque[NavReading] = deque(maxlen=64)
        self.frames = 0
        self.detections = 0
        self.navdata_samples = 0
        self.ticks = 0
        self.max_nav_age_s = 0.0
        self.max_frame_age_s = 0.0
        self.last_observation: MarkerObservation | None = None
        self.last_observation_s = -math.inf
        self.frame_times: deque[float] = deque(maxlen=30)
        self.nav_times: deque[float] = deque(maxlen=60)
        self.video_offset_s = math.inf
        self.video_stalled = False
        self.done = asyncio.Event()
        self.outcome: tuple[bool, str] | None = None
        self.started_s = now()
        # Video silence counts from when the pilot starts (frames may not flow on the
        # ground or during take-off) or from the last frame.
        self.video_since_s = math.inf
        self.last_command: Command | None = None
        self.emergency_sent = False
        marker_id = config.marker.marker_id
        # Without a configured id, the id of the first marker fused: later frames use it
        # only, so a second marker that comes into view cannot take over the landing.
        self.marker_id: int | None = None if marker_id < 0 else marker_id
        self.several_markers_logged = False

    # -- recording helpers -------------------------------------------------------------

    def record(self, kind: str, t_s: float | None, **fields: object) -> None:
        if self.recorder is not None:
            self.recorder.record(kind, t_s, **fields)

    def event(self, name: str, **fields: object) -> None:
        t = self.now()
        self.record("event", t, event=name, **fields)
        log.info(name, **fields)

    def flying_pilot(self) -> PilotState:
        """The pilot, for the loops: they run only after :meth:`start` created it."""
        if self.pilot is None:
            raise RuntimeError("the mission loops ran before the pilot started")
        return self.pilot

    # -- navdata -----------------------------------------------------------------------

    def on_navdata(self, sample: NavdataSample) -> None:
        reading = pilot_mod.nav_reading_from_navdata(sample.navdata, sample.received_s)
        if reading is None:  # a bootstrap packet without the demo option
            return
        self.navdata_samples += 1
        self.last_nav = reading
        self.last_nav_s = sample.received_s
        self.nav_history.append(reading)
        self.nav_times.append(sample.received_s)
        self.record(
            "navdata",
            sample.received_s,
            reading=reading,
            sequence=int(sample.navdata.sequence),
            state=int(sample.navdata.state),
        )
        if self.pilot is not None:
            self.pilot = pilot_mod.observe_navdata(self.pilot, reading, self.pilot_config)

    def start(self, now_s: float, reading: NavReading) -> None:
        """Create the pilot once airborne.

        The world yaw is taken as 0 at the start (``offset = psi``): the user gave the
        marker position in the drone's heading frame, and the first marker fix corrects
        the offset to the marker's real axes.
        """
        forward, right = self.config.mission.target_m
        position = pilot_mod.position_from_marker_offset(forward, right, reading.altitude_m, 0.0)
        pilot = pilot_mod.initial_pilot(
            now_s, position, self.pilot_config, yaw_offset_rad=float(reading.psi_rad)
        )
        self.pilot = pilot_mod.observe_navdata(pilot, reading, self.pilot_config)
        self.record(
            "start",
            now_s,
            position_m=position,
            yaw_offset_rad=float(reading.psi_rad),
            reading=reading,
        )
        self.phase = _phase_name(self.pilot)
        self.video_since_s = now_s
        self.record("phase", now_s, previous="takeoff", phase=self.phase)

    async def navdata_loop(self) -> None:
        stream = self.drone.navdata()
        try:
            while True:
                try:
                    sample = await stream.__anext__()
                except StopAsyncIteration:
                    raise LinkLostError("the navdata stream ended") from None
                self.on_navdata(sample)
        finally:
            await _aclose(stream)

    # -- video -------------------------------------------------------------------------

    def capture_time_s(self, frame: VideoFrame) -> float:
        """When the frame was taken, on our clock.

        The PaVE timestamp is on the drone's clock, so the smallest receive-minus-timestamp
        seen so far is the offset plus the fastest delivery; frames that took longer than
        that are moved back by the difference, and then by the configured base latency.
        """
        received = float(frame.received_s)
        stamp_s = float(frame.timestamp_ms) / 1000.0
        self.video_offset_s = min(self.video_offset_s, received - stamp_s)
        capture = min(received, stamp_s + self.video_offset_s)
        return capture - self.config.mission.video_latency_s

    def attitude_at(self, t_s: float) -> tuple[float, float] | None:
        """Camera (roll, pitch) from the navdata reading closest to ``t_s``."""
        if not self.nav_history:
            return None
        reading = min(self.nav_history, key=lambda r: abs(r.time_s - t_s))
        return camera_tilt_from_navdata(reading.theta_rad, reading.phi_rad)

    def detect(self, image: Image, attitude: tuple[float, float] | None) -> list[MarkerObservation]:
        """Worker thread: detection and pose of every marker in the image."""
        return list(self.detector.detect(image, attitude_rad=attitude))

    def choose(self, observations: Sequence[MarkerObservation]) -> MarkerObservation | None:
        """On the loop: the observation to steer on (see :func:`select_observation`),
        locking onto its id when no marker id is configured."""
        expected = None
        estimate = _estimate_of(self.pilot)
        if estimate is not None:
            x, y, _ = (float(v) for v in estimate.position_m)
            expected = world_to_heading(-x, -y, float(estimate.yaw_rad))
        chosen = select_observation(observations, marker_id=self.marker_id, expected_fr_m=expected)
        ids = sorted({int(o.marker_id) for o in observations})
        if self.marker_id is None and len(ids) > 1 and not self.several_markers_logged:
            self.several_markers_logged = True
            self.event("several_markers", marker_ids=ids)
        if (
            self.marker_id is None
            and chosen is not None
            and chosen.quality >= self.config.marker.min_quality
        ):
            self.marker_id = int(chosen.marker_id)
            self.event("marker_locked", marker_id=self.marker_id, marker_ids=ids)
        return chosen

    async def video_loop(self) -> None:
        stream = self.drone.frames()
        try:
            while True:
                try:
                    frame = await stream.__anext__()
                except StopAsyncIteration:
                    log.warning("video_stream_ended")
                    return  # the stall watchdog takes it from here
                capture_s = self.capture_time_s(frame)
                attitude = self.attitude_at(capture_s)
                # Never on the loop: OpenCV holds the GIL only briefly, so navdata and
                # ticks keep flowing while this runs. Frames arriving meanwhile replace
                # each other in the latest-value stream: the newest wins.
                observations = await asyncio.to_thread(self.detect, frame.image, attitude)
                observation = self.choose(observations)
                done_s = self.now()
                self.frames += 1
                self.last_frame_s = float(frame.received_s)
                self.frame_times.append(done_s)
                if self.video_stalled:
                    self.video_stalled = False
                    self.event("video_resumed")
                if observation is not None:
                    self.detections += 1
                    self.last_observation = observation
                    self.last_observation_s = capture_s
                self.record(
                    "detection",
                    done_s,
                    frame_number=int(frame.frame_number),
                    received_s=float(frame.received_s),
                    capture_s=capture_s,
                    latency_s=done_s - capture_s,
                    observation=observation,
                )
                if self.recorder is not None:
                    self.recorder.add_frame(frame.image, float(frame.received_s), observation)
                self.pilot = pilot_mod.observe_marker(
                    self.flying_pilot(), observation, capture_s, self.pilot_config
                )
                await self.tick()
        finally:
            await _aclose(stream)

    # -- ticks -------------------------------------------------------------------------

    async def tick(self) -> None:
        if self.outcome is not None:
            return
        now = self.now()
        mission = self.config.mission
        nav_age = now - self.last_nav_s
        frame_age = now - max(self.last_frame_s, self.video_since_s)
        if nav_age > mission.navdata_timeout_s and math.isfinite(self.last_nav_s):
            raise LinkLostError(
                f"no navdata for {nav_age:.1f} s; the drone's watchdog will hover and land it"
            )
        command, self.pilot = self.controller(self.flying_pilot(), now, self.pilot_config)
        self.ticks += 1
        if math.isfinite(self.last_nav_s):
            self.max_nav_age_s = max(self.max_nav_age_s, nav_age)
        if math.isfinite(self.last_frame_s):
            self.max_frame_age_s = max(self.max_frame_age_s, frame_age)
        override = None
        if frame_age > mission.video_abort_s:
            override = "video_abort"
        elif frame_age > mission.video_stall_s:
            override = "video_stall"
            if not self.video_stalled:
                self.video_stalled = True
                self.event("video_stalled", silent_s=round(frame_age, 3))
        self.record(
            "tick",
            now,
            nav_age_s=nav_age if math.isfinite(nav_age) else None,
            frame_age_s=frame_age,
            estimate=_estimate_of(self.pilot, now, self.pilot_config.estimator),
            controller=_controller_of(self.pilot),
            command=command,
            override=override,
        )
        phase = _phase_name(self.pilot)
        if phase != self.phase:
            self.record("phase", now, previous=self.phase, phase=phase)
            log.info("phase_changed", previous=self.phase, phase=phase, t_s=round(now, 3))
            self.phase = phase
        if override == "video_abort":
            await _sent(self.drone.land())
            self.finish(False, f"video lost for {frame_age:.1f} s")
        elif override == "video_stall" and not (command.land or command.emergency):
            await _sent(self.drone.hover())
        else:
            await self.send(command)
        self.last_command = command
        terminal = _outcome(self.pilot, now)
        if terminal is not None:
            if terminal[1].startswith("link lost"):
                await _sent(self.drone.land())
                raise LinkLostError(f"{terminal[1]}; the drone's watchdog will hover and land it")
            self.finish(*terminal)
        if self.on_update is not None:
            self.on_update(self.update(now, command))

    async def send(self, command: Command) -> None:
        if command.emergency:
            # Emergency is a toggle on the drone: a second one could start the motors
            # again, so it is sent once, and nothing else after it.
            if not self.emergency_sent:
                self.emergency_sent = True
                await _sent(self.drone.emergency())
        elif self.emergency_sent:
            return
        elif command.land:
            await _sent(self.drone.land())
        elif command.hover:
            await _sent(self.drone.hover())
        else:
            await _sent(
                self.drone.move(
                    roll=float(command.roll),
                    pitch=float(command.pitch),
                    gaz=float(command.gaz),
                    yaw=float(command.yaw),
                )
            )

    async def tick_loop(self) -> None:
        period = 1.0 / self.config.mission.tick_hz
        next_s = self.now()
        while self.outcome is None:
            await self.tick()
            next_s += period
            delay = next_s - self.now()
            if delay < -period:  # fell behind (a loaded machine): do not burst to catch up
                next_s = self.now()
                delay = 0.0
            await asyncio.sleep(max(0.0, delay))

    def finish(self, landed: bool, reason: str) -> None:
        if self.outcome is None:
            self.outcome = (landed, reason)
            self.event("landing_finished", landed=landed, reason=reason)
            self.done.set()

    def update(self, now: float, command: Command) -> MissionUpdate:
        position = _position_of(self.pilot)
        fps = 0.0
        if len(self.frame_times) >= 2 and now - self.frame_times[-1] < 1.0:
            span = self.frame_times[-1] - self.frame_times[0]
            fps = (len(self.frame_times) - 1) / span if span > 0 else 0.0
        link = 0.0
        recent = [t for t in self.nav_times if now - t <= 1.0]
        expected = self.expected_nav_hz()
        if expected > 0:
            link = min(100.0, 100.0 * len(recent) / expected)
        return MissionUpdate(
            t_s=now - self.started_s,
            phase=self.phase,
            position_m=position,
            distance_m=math.hypot(position[0], position[1]) if position else None,
            fps=fps,
            battery_pct=float(self.last_nav.battery_pct) if self.last_nav else None,
            link_pct=link,
            nav_age_s=now - self.last_nav_s,
            frame_age_s=now - self.last_frame_s,
            command=command,
            video_stalled=self.video_stalled,
        )

    def expected_nav_hz(self) -> float:
        # Demo navdata comes at 15 Hz, full navdata at 200 Hz; judge from what we saw.
        if len(self.nav_times) >= 2:
            span = self.nav_times[-1] - self.nav_times[0]
            if span > 0:
                rate = (len(self.nav_times) - 1) / span
                return 200.0 if rate > 40.0 else 15.0
        return 15.0

    def distance_m(self) -> float | None:
        if self.last_observation is not None and self.now() - self.last_observation_s < 1.0:
            x, y, _ = (float(v) for v in self.last_observation.camera_position_m)
            return math.hypot(x, y)
        position = _position_of(self.pilot)
        return math.hypot(position[0], position[1]) if position else None

    def result(self, landed: bool, reason: str, *, flew: bool, airborne: bool) -> LandingResult:
        return LandingResult(
            landed=landed,
            reason=reason,
            phase=self.phase,
            duration_s=self.now() - self.started_s,
            final_estimate=_estimate_of(self.pilot),
            distance_m=self.distance_m(),
            airborne=airborne,
            frames=self.frames,
            detections=self.detections,
            navdata_samples=self.navdata_samples,
            ticks=self.ticks,
            dropped_packets=_dropped(self.drone),
            max_nav_age_s=self.max_nav_age_s,
            max_frame_age_s=self.max_frame_age_s,
            flew=flew,
            marker_id=self.marker_id if self.detections else None,
        )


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


def _phase_name(pilot: PilotState | None) -> str:
    if pilot is None:
        return "takeoff"
    return str(pilot.phase.name)


def _estimate_of(
    pilot: PilotState | None, now_s: float | None = None, params: EstimatorParams | None = None
) -> Estimate | None:
    if pilot is None:
        return None
    est = pilot.estimator
    return estimate_at(est, est.time_s if now_s is None else now_s, params or _ESTIMATOR_DEFAULTS)


def _controller_of(pilot: PilotState | None) -> dict[str, object] | None:
    if pilot is None:
        return None
    c = pilot.controller
    # The PID and slicing internals are reproducible by replay; keep the log readable.
    return {
        "phase": c.phase.name,
        "phase_since_s": c.phase_since_s,
        "reason": c.reason,
        "marker_ever_seen": c.marker_ever_seen,
        "last_seen_s": c.last_seen_s,
        "slicing": c.slicing,
        # Why DESCEND waits (the gate, the committed blind descent): for the live view.
        "gusty": c.gusty,
        "gate_since_s": c.gate_since_s,
        "committed_s": c.committed_s,
    }


def _outcome(pilot: PilotState | None, now_s: float) -> tuple[bool, str] | None:
    """(landed, reason) once the pilot reached TOUCHDOWN or ABORT, else None."""
    if pilot is None or not pilot.done:
        return None
    c = pilot.controller
    if c.phase is Phase.TOUCHDOWN:
        return True, "landed"
    return False, describe_abort(c.reason, pilot, now_s)


def describe_abort(reason: str | None, pilot: PilotState, now_s: float) -> str:
    """A sentence for an abort reason: ``marker lost for 5.0 s``."""
    c = pilot.controller
    if reason == AbortReason.MARKER_LOST:
        since = c.last_seen_s if c.last_seen_s is not None else c.start_s
        lost_s = now_s - since if since is not None else math.nan
        return f"marker lost for {lost_s:.1f} s"
    if reason == AbortReason.MARKER_NOT_FOUND:
        since = c.start_s if c.start_s is not None else now_s
        return f"marker not found in {now_s - since:.1f} s"
    if reason == AbortReason.LINK_LOST:
        age = now_s - pilot.navdata_time_s if pilot.navdata_time_s is not None else math.inf
        return f"link lost: no navdata for {age:.1f} s"
    if reason == AbortReason.BATTERY_LOW:
        return f"battery low ({pilot.battery_pct:.0f} %)"
    if reason == AbortReason.TIMEOUT:
        since = c.start_s if c.start_s is not None else now_s
        return f"timeout after {now_s - since:.1f} s"
    if reason == AbortReason.EMERGENCY:
        return "the drone went into emergency"
    if reason == AbortReason.NOT_FLYING:
        return "the drone stopped flying"
    return str(reason or "aborted")


def _position_of(pilot: PilotState | None) -> tuple[float, float, float] | None:
    estimate = _estimate_of(pilot)
    if estimate is None:
        return None
    x, y, z = (float(v) for v in estimate.position_m)
    return x, y, z


def _heading_offset_m(observation: MarkerObservation) -> tuple[float, float]:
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
    return min(
        observations,
        key=lambda o: math.hypot(_heading_offset_m(o)[0] - ef, _heading_offset_m(o)[1] - er),
    )


def pilot_config_from(config: LandingConfig) -> PilotConfig:
    """The pure pilot's configuration from the landing config."""
    marker = config.marker
    return PilotConfig(
        estimator=config.estimator,
        controller=config.controller,
        min_quality=marker.min_quality,
        marker_id=None if marker.marker_id < 0 else marker.marker_id,
    )


def make_detector(config: LandingConfig) -> MarkerDetector:
    """The marker detector the config describes (camera file, marker id, size, dictionary,
    landing pad). Raises ConfigError for a pad the config cannot build."""
    from ardrone_autoland.vision import MarkerDetector
    from ardrone_autoland.vision.camera import CameraModel, load_camera

    camera = (
        load_camera(config.camera.file) if config.camera.file else CameraModel.ardrone2_bottom()
    )
    marker = config.marker
    return MarkerDetector(
        camera,
        marker_size_m=marker.marker_size_m,
        dictionary=marker.dictionary,
        marker_id=None if marker.marker_id < 0 else marker.marker_id,
        pad=landing_pad(config),
        **vision_kwargs(config),
    )


async def _first_navdata(drone: LandingDrone, timeout_s: float) -> NavReading:
    stream = drone.navdata()
    try:
        async with asyncio.timeout(timeout_s):
            while True:
                sample = await stream.__anext__()
                reading = pilot_mod.nav_reading_from_navdata(sample.navdata, sample.received_s)
                if reading is not None:
                    return reading
    except TimeoutError:
        raise LinkLostError(f"no navdata from the drone within {timeout_s:.1f} s") from None
    finally:
        await _aclose(stream)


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
                reading = pilot_mod.nav_reading_from_navdata(sample.navdata, sample.received_s)
                if reading is not None and accept(reading):
                    return reading
    except TimeoutError:
        raise MissionAborted(f"{what} did not happen within {timeout_s:.1f} s") from None
    finally:
        await _aclose(stream)


def preflight_problem(reading: NavReading, config: LandingConfig) -> str | None:
    """Why the drone must not take off, or None."""
    if reading.emergency:
        return "the drone is in emergency mode (motors cut); fix the cause and reset it"
    if reading.battery_pct < config.mission.min_battery_pct:
        return (
            f"battery {reading.battery_pct:.0f} % is below the minimum "
            f"{config.mission.min_battery_pct:.0f} %"
        )
    return None


async def land_and_wait(drone: LandingDrone, timeout_s: float) -> bool:
    """Send land and wait until navdata says landed; True when it did."""
    await _sent(drone.land())
    try:
        await _wait_for_state(
            drone, lambda r: int(r.ctrl_state) in _LANDED_STATES, timeout_s, "landing"
        )
    except (MissionAborted, LinkLostError, StreamClosedError):
        return False
    return True


async def _run_tasks(runner: _Runner, timeout_s: float) -> None:
    """Run the navdata, video and tick loops until the landing ends or one of them fails."""
    tasks = [
        asyncio.create_task(runner.navdata_loop(), name="mission-navdata"),
        asyncio.create_task(runner.video_loop(), name="mission-video"),
        asyncio.create_task(runner.tick_loop(), name="mission-ticks"),
    ]
    done_task = asyncio.create_task(runner.done.wait(), name="mission-done")
    deadline_s = runner.now() + timeout_s
    pending: set[asyncio.Task[Any]] = {*tasks, done_task}
    try:
        while runner.outcome is None:
            remaining_s = deadline_s - runner.now()
            if remaining_s <= 0:
                runner.finish(False, f"timeout: not landed within {timeout_s:.0f} s")
                break
            done, pending = await asyncio.wait(
                pending, timeout=remaining_s, return_when=asyncio.FIRST_COMPLETED
            )
            for task in done:
                # A loop that ended cleanly (the video stream closed) leaves the rest to
                # the stall watchdog; one that failed ends the landing with its error.
                if task is not done_task and not task.cancelled():
                    error = task.exception()
                    if error is not None:
                        raise error
    finally:
        for task in [*tasks, done_task]:
            task.cancel()
        await asyncio.gather(*tasks, done_task, return_exceptions=True)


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

    Returns a :class:`LandingResult`; ``landed`` is true only when the drone came down on
    the marker. Raises :class:`LinkLostError` when navdata stops, and re-raises any other
    error after sending land.
    """
    config = config or LandingConfig()
    if detector is None:
        detector = await asyncio.to_thread(make_detector, config)
    mission = config.mission
    runner = _Runner(drone, config, recorder, on_update, controller, detector, now)
    airborne = False
    first = await _first_navdata(drone, max(mission.navdata_timeout_s, 3.0))
    runner.event(
        "preflight",
        battery_pct=first.battery_pct,
        ctrl_state=int(first.ctrl_state),
        emergency=bool(first.emergency),
    )
    # A drone already in the air (or on its way down) is taken over where it is.
    flying = int(first.ctrl_state) in _AIRBORNE_STATES | {_TAKEOFF_STATE, _LANDING_STATE}
    if not flying:
        problem = preflight_problem(first, config)
        if problem is not None:
            runner.event("refused", reason=problem)
            return runner.result(False, f"refused: {problem}", flew=False, airborne=False)
        if not takeoff:
            return runner.result(
                False, "refused: the drone is on the ground", flew=False, airborne=False
            )
    try:
        if not flying:
            if mission.flat_trim:
                await _sent(drone.flat_trim())
                runner.event("flat_trim")
            await drone.use_camera("bottom")
            runner.event("camera_selected", camera="bottom")
            runner.started_s = now()
            airborne = True  # from the takeoff command on, assume it may be in the air
            await _sent(drone.takeoff())
            runner.event("takeoff")
            reading = await _wait_for_state(
                drone,
                lambda r: int(r.ctrl_state) in _AIRBORNE_STATES,
                mission.takeoff_timeout_s,
                "take-off",
            )
            runner.event("airborne", altitude_m=reading.altitude_m)
        else:
            airborne = True
            # The REF takeoff bit is the "stay flying" state: without it a connected
            # client tells a flying drone to land.
            await _sent(drone.takeoff())
            await drone.use_camera("bottom")
            runner.started_s = now()
            reading = await _wait_for_state(
                drone,
                lambda r: int(r.ctrl_state) in _AIRBORNE_STATES,
                mission.takeoff_timeout_s,
                "holding altitude",
            )
        runner.start(now(), reading)
        await _run_tasks(runner, mission.mission_timeout_s)
    except LinkLostError as error:
        runner.event("link_lost", error=str(error))
        # Land anyway: if our commands still reach the drone, it comes down now.
        await _sent(drone.land())
        raise
    except BaseException as error:
        # Ctrl-C (cancellation) and bugs alike: the drone must not be left flying.
        if airborne:
            runner.event("landing_on_error", error=repr(error))
            await _sent(drone.land())
        raise
    assert runner.outcome is not None
    landed, reason = runner.outcome
    still_airborne = airborne
    if landed or airborne:
        # The pilot's touchdown already sent land; an abort lands in place.
        ok = await land_and_wait(drone, mission.land_timeout_s)
        runner.event("on_ground" if ok else "not_confirmed_landed")
        still_airborne = not ok
        if not ok and landed:
            landed, reason = False, "land command sent but the drone did not report landed"
    return runner.result(landed, reason, flew=airborne, airborne=still_airborne)
