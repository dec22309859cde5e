"""The landing as a sans-IO state machine: every decision of a landing, and no I/O.

:class:`GroundStation` is what ``autoland fly`` (through :func:`ardrone_autoland.mission.
run_landing`, over sockets in real time) and ``autoland bench`` (through
:mod:`ardrone_autoland.bench`, in virtual time) both fly. Inputs come in as method calls
with the time passed in; out come drone commands (:meth:`take_actions`), flight records
(:meth:`take_records`), detection requests (:meth:`on_frame`) and the time by which it
wants :meth:`tick` called again (:meth:`next_deadline_s`). Like h11's ``Connection`` and
aioquic's ``QuicConnection``: no asyncio, sockets, threads or clocks.

The stages:

1. preflight: the first navdata reading; a drone on the ground is refused in emergency or
   with a low battery; flat trim; the bottom camera; then decoded frames of the right size
   must flow before take-off (a drone found flying is taken over: it hovers until they
   do, and lands without them);
2. take-off: until navdata reports flying;
3. flying: the pilot (``control.pilot``) on navdata, marker fixes at their estimated
   capture time, and ticks at ``[mission] tick_hz`` plus one after every detection; the
   video-stall watchdog hovers, then lands; navdata silence is a lost link;
4. landing: land, and wait for navdata to confirm it.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable, Sequence
from enum import Enum
from typing import TYPE_CHECKING

from ardrone_autoland.config import LandingConfig, calibration_size_mismatch
from ardrone_autoland.control import AbortReason, Command, Phase
from ardrone_autoland.control import pilot as pilot_mod
from ardrone_autoland.control.pilot import PilotConfig, PilotState
from ardrone_autoland.control.types import LoopResponse
from ardrone_autoland.estimation import Estimate, EstimatorParams, NavReading, estimate_at
from ardrone_autoland.estimation import latency as lat
from ardrone_autoland.estimation import response as resp
from ardrone_autoland.estimation import tilt as tilt_mod
from ardrone_autoland.estimation import trim as trim_mod
from ardrone_autoland.estimation.fusion import world_velocity
from ardrone_autoland.geometry import world_to_heading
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
from ardrone_autoland.protocol.navdata import AIRBORNE_STATES, LANDED_STATES, TRANSITION_STATES

if TYPE_CHECKING:
    from ardrone_autoland.vision import MarkerObservation

Controller = Callable[[PilotState, float, PilotConfig], tuple[Command, PilotState]]
"""A controller is the pilot's tick, ``control.pilot.tick`` by default.

It receives the pilot state (estimator and controller state, with every navdata reading
and marker fix observed so far), the time ``now_s`` and the
:class:`~ardrone_autoland.control.pilot.PilotConfig` built from the landing config; it
returns the :class:`~ardrone_autoland.control.types.Command` to send now and the next
pilot state. The landing is over when the returned state's phase is terminal (TOUCHDOWN:
landed, ABORT: ``controller.reason``), so a wrapper around ``pilot.tick`` that edits the
command keeps those rules.
"""

# estimate_at at the estimator's own time does not predict, so the params do not matter.
_ESTIMATOR_DEFAULTS = EstimatorParams()
# The first navdata may take a while on a drone that just booted (bootstrap mode).
MIN_FIRST_NAVDATA_WAIT_S = 3.0
_NAV_HISTORY = 64  # readings kept for the attitude at capture time (4 s of demo navdata)
LATENCY_FIT_PERIOD_S = 0.5  # how often the video latency is fitted again
LATENCY_GAIN = 0.5  # the fraction of the fitted change applied each time
RESPONSE_FIT_PERIOD_S = 1.0  # how often the drone's response to commands is fitted again
TILT_EVENT_RAD = 0.002  # the tilt offset is logged again when it moved this far


class _Stage(Enum):
    WAIT_NAVDATA = "wait_navdata"
    CAMERA = "camera"  # waiting for the adapter to report the camera switched
    VIDEO_CHECK = "video_check"  # on the ground: frames must flow before take-off
    TAKING_OFF = "taking_off"
    FLYING = "flying"
    LANDING = "landing"  # land sent, waiting for navdata to say landed
    DONE = "done"


_BEFORE_PILOT = (_Stage.CAMERA, _Stage.VIDEO_CHECK, _Stage.TAKING_OFF)


def pilot_config_from(config: LandingConfig) -> PilotConfig:
    """The pure pilot's configuration from the landing config."""
    marker = config.marker
    return PilotConfig(
        estimator=config.estimator,
        controller=config.controller,
        min_quality=marker.min_quality,
        marker_id=_marker_id(config),
    )


def _marker_id(config: LandingConfig) -> int | None:
    marker_id = config.marker.marker_id
    return None if marker_id is None or marker_id < 0 else int(marker_id)


def preflight_problem(reading: NavReading, config: LandingConfig) -> str | None:
    """Why the drone must not take off, or None."""
    if reading.emergency:
        return (
            "the drone is in emergency mode (motors cut); fix the cause, then clear it with "
            "`autoland reset`"
        )
    if reading.battery_pct < config.mission.min_battery_pct:
        return (
            f"battery {reading.battery_pct:.0f} % is below the minimum "
            f"{config.mission.min_battery_pct:.0f} %"
        )
    return None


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
        return f"no navdata for {age:.1f} s"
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


def estimate_of(
    pilot: PilotState | None, now_s: float | None = None, params: EstimatorParams | None = None
) -> Estimate | None:
    """The pilot's estimate at ``now_s`` (default: its own time), None before the start."""
    if pilot is None:
        return None
    est = pilot.estimator
    return estimate_at(est, est.time_s if now_s is None else now_s, params or _ESTIMATOR_DEFAULTS)


def _controller_record(pilot: PilotState) -> dict[str, object]:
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


class GroundStation:
    """One landing's decisions. Feed it, call :meth:`tick` by :meth:`next_deadline_s`,
    and carry out what :meth:`take_actions` returns, in order.

    ``takeoff=False``: refuse a drone on the ground instead of taking off (a flying drone
    is still taken over). ``camera_size_px``: the detector's calibration size, checked
    against the first frame. ``record=False`` skips building flight records (the bench's
    choice: they never feed back into a decision).
    """

    def __init__(
        self,
        config: LandingConfig,
        now_s: float,
        *,
        controller: Controller | None = None,
        takeoff: bool = True,
        camera_size_px: tuple[int, int] | None = None,
        record: bool = True,
    ) -> None:
        self.config = config
        self.controller: Controller = controller or pilot_mod.tick
        self.pilot_config = pilot_config_from(config)
        self.takeoff_allowed = takeoff
        self.camera_size_px = camera_size_px
        self.recording = record
        self._stage = _Stage.WAIT_NAVDATA
        self._stage_deadline_s = now_s + max(
            config.mission.navdata_timeout_s, MIN_FIRST_NAVDATA_WAIT_S
        )
        self._actions: list[Action] = []
        self._records: list[Record] = []
        self.pilot: PilotState | None = None
        self.phase = FlightPhase.PREFLIGHT
        self.started_s = now_s
        self.airborne = False  # from the take-off command on, it may be in the air
        self.flew = False
        self.taken_over = False
        self.outcome: Outcome | None = None
        self.reason = ""
        self.landed = False
        self.confirmed_landed = False
        self.touchdown_cut = False
        self.emergency_sent = False
        self.marker_id: int | None = _marker_id(config)
        self._several_markers_logged = False
        self.last_nav: NavReading | None = None
        self.last_nav_s = -math.inf
        self.last_frame_s = -math.inf
        self.video_since_s = math.inf  # video silence counts from the pilot's start
        self.video_stalled = False
        self.nav_history: deque[NavReading] = deque(maxlen=_NAV_HISTORY)
        self.nav_times: deque[float] = deque(maxlen=60)
        self.frame_times: deque[float] = deque(maxlen=30)
        self.video_offset_s = math.inf
        self.preflight_frames: list[float] = []
        self.last_observation: MarkerObservation | None = None
        self.last_observation_s = -math.inf
        self.frames = 0
        self.ambiguous_skipped = 0
        self.detections = 0
        self.navdata_samples = 0
        self.ticks = 0
        self.max_nav_age_s = 0.0
        self.max_frame_age_s = 0.0
        self._tick_due = False
        self._next_tick_s = now_s
        self._mission_deadline_s = math.inf
        self._size_checked = False
        # The base video latency: the config's until the flight measures it.
        self.video_latency_s = config.mission.video_latency_s
        self.latency_estimate: lat.LatencyEstimate | None = None
        self._latency_samples = lat.LatencySamples()
        self._latency_params = lat.LatencyParams()
        self._next_latency_fit_s = -math.inf
        # The drone's response to our commands, measured from the navdata attitude.
        self.response_estimate: resp.ResponseEstimate | None = None
        self._response_samples = resp.ResponseSamples()
        self._response_params = resp.ResponseParams()
        self._next_response_fit_s = -math.inf
        # Heading-frame navdata velocities, for the trim fit (estimation/trim.py).
        self.trim_estimate: trim_mod.TrimEstimate | None = None
        self._trim_velocities: tuple[tuple[float, float, float], ...] = ()
        self._trim_params = trim_mod.TrimParams()
        # The camera tilt's error (IMU zero, camera mounting), measured against the marker
        # and added to the tilt the detector is given (estimation/tilt.py).
        self.tilt_offset_rad: tuple[float, float] | None = None
        self._tilt_samples = tilt_mod.TiltSamples()
        self._tilt_params = tilt_mod.TiltParams()
        self._tilt_logged_rad: tuple[float, float] | None = None

    # -- outputs --------------------------------------------------------------------------

    def take_actions(self) -> list[Action]:
        """The drone commands asked for since the last call, oldest first."""
        actions, self._actions = self._actions, []
        return actions

    def take_records(self) -> list[Record]:
        """The flight records made since the last call, oldest first."""
        records, self._records = self._records, []
        return records

    @property
    def done(self) -> bool:
        return self._stage is _Stage.DONE

    @property
    def flying(self) -> bool:
        """The pilot is running (between the start and the landing's outcome)."""
        return self._stage is _Stage.FLYING

    def next_deadline_s(self) -> float:
        """When :meth:`tick` must be called next (``-inf``: now; ``inf``: only on input)."""
        if self._stage is _Stage.DONE:
            return math.inf
        if self._tick_due:
            return -math.inf
        if self._stage is _Stage.FLYING:
            return min(self._next_tick_s, self._mission_deadline_s)
        if self._stage is _Stage.WAIT_NAVDATA:
            return self._stage_deadline_s
        return min(self._stage_deadline_s, self._next_tick_s)

    def _act(self, kind: ActionKind, command: Command | None = None) -> None:
        self._actions.append(Action(kind, command))

    def _record(self, kind: str, t_s: float | None, **fields: object) -> None:
        if self.recording:
            self._records.append(Record(kind, t_s, fields))

    def _event(self, name: str, t_s: float, **fields: object) -> None:
        # Events are rare and are also log lines: always kept.
        self._records.append(Record("event", t_s, {"event": name, **fields}))

    # -- navdata ------------------------------------------------------------------------

    def on_navdata(
        self, reading: NavReading, now_s: float, *, sequence: int = 0, state: int = 0
    ) -> None:
        """A navdata reading (``reading.time_s`` = when it was received)."""
        if self._stage is _Stage.DONE:
            return
        self.navdata_samples += 1
        self.last_nav = reading
        self.last_nav_s = reading.time_s
        self.nav_history.append(reading)
        self.nav_times.append(reading.time_s)
        if self.recording:
            self._record("navdata", reading.time_s, reading=reading, sequence=sequence, state=state)
        ctrl = int(reading.ctrl_state)
        if self._stage is _Stage.WAIT_NAVDATA:
            self._preflight(reading, now_s)
        elif self.airborne and reading.emergency and self._stage in _BEFORE_PILOT:
            # Motors cut before the pilot started (the pilot itself aborts on it later).
            self._event("emergency", now_s)
            self._finish(Outcome.ABORTED, "the drone went into emergency", now_s)
        elif self._stage is _Stage.TAKING_OFF:
            if ctrl in AIRBORNE_STATES:
                if not self.taken_over:
                    self._event("airborne", now_s, altitude_m=reading.altitude_m)
                self._start(now_s, reading)
        elif self._stage is _Stage.FLYING:
            assert self.pilot is not None
            self.pilot = pilot_mod.observe_navdata(self.pilot, reading, self.pilot_config)
            if self.config.mission.measure_command_latency:
                self._response_samples = resp.add_attitude(
                    self._response_samples,
                    reading.time_s,
                    reading.phi_rad,
                    reading.theta_rad,
                    self._response_params,
                )
                # The readings as the filter fuses them: less the learned flow bias.
                bf, br = self.pilot.estimator.flow_bias_m_s
                self._trim_velocities = trim_mod.add_velocity(
                    self._trim_velocities,
                    reading.time_s,
                    reading.vx_m_s - bf,
                    reading.vy_m_s - br,
                    self._trim_params,
                )
            if self.config.mission.measure_video_latency:
                v = world_velocity(reading, 0.0)
                self._latency_samples = lat.add_velocity(
                    self._latency_samples,
                    reading.time_s,
                    float(v[0]),
                    float(v[1]),
                    self._latency_params,
                )
        elif self._stage is _Stage.LANDING and ctrl in LANDED_STATES:
            self.confirmed_landed = True
            self._event("on_ground", now_s)
            self._stage = _Stage.DONE

    def on_navdata_ended(self, now_s: float) -> None:
        """The navdata stream closed: the link is gone."""
        if self._stage is _Stage.LANDING:
            self._not_confirmed(now_s)
        elif self._stage is not _Stage.DONE:
            self._link_lost("the navdata stream ended", now_s)

    def _preflight(self, reading: NavReading, now_s: float) -> None:
        self._event(
            "preflight",
            now_s,
            battery_pct=reading.battery_pct,
            ctrl_state=int(reading.ctrl_state),
            emergency=bool(reading.emergency),
        )
        ctrl = int(reading.ctrl_state)
        if ctrl in AIRBORNE_STATES | TRANSITION_STATES:
            # A drone already in the air (or on its way up or down) is taken over where it
            # is. The REF take-off bit is the "stay flying" state: without it a connected
            # client tells a flying drone to land.
            self.taken_over = self.airborne = self.flew = True
            self._act(ActionKind.TAKEOFF)
            self._act(ActionKind.SELECT_BOTTOM_CAMERA)
            self._stage = _Stage.CAMERA
            self._stage_deadline_s = math.inf  # the adapter's handshake has its own timeout
            return
        problem = preflight_problem(reading, self.config)
        if problem is None and not self.takeoff_allowed:
            problem = "the drone is on the ground"
        if problem is not None:
            self._event("refused", now_s, reason=problem)
            self._end(Outcome.REFUSED, f"refused: {problem}", now_s)
            return
        if self.config.mission.flat_trim:
            self._act(ActionKind.FLAT_TRIM)
            self._event("flat_trim", now_s)
        self._act(ActionKind.SELECT_BOTTOM_CAMERA)
        self._stage = _Stage.CAMERA
        self._stage_deadline_s = math.inf

    def on_camera_selected(self, now_s: float) -> None:
        """The adapter switched the video to the bottom camera (the config handshake)."""
        if self._stage is not _Stage.CAMERA:
            return
        self._event("camera_selected", now_s, camera="bottom")
        self._next_tick_s = now_s
        if self.taken_over:
            self.started_s = now_s
        # A drone taken over in the air hovers here too: it does not start its approach
        # blind, and without video it lands.
        self._stage = _Stage.VIDEO_CHECK
        self._stage_deadline_s = now_s + self.config.mission.preflight_video_timeout_s
        self.preflight_frames = []

    def _take_off(self, now_s: float) -> None:
        self.started_s = now_s
        self.airborne = self.flew = True
        self._act(ActionKind.TAKEOFF)
        self._event("takeoff", now_s)
        self._stage = _Stage.TAKING_OFF
        self._stage_deadline_s = now_s + self.config.mission.takeoff_timeout_s

    def _start(self, now_s: float, reading: NavReading) -> None:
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
        self._record(
            "start",
            now_s,
            position_m=position,
            yaw_offset_rad=float(reading.psi_rad),
            reading=reading,
        )
        self.phase = FlightPhase.of(self.pilot.phase)
        self.video_since_s = now_s
        self._record("phase", now_s, previous="takeoff", phase=self.phase)
        self._stage = _Stage.FLYING
        self._next_tick_s = now_s
        self._mission_deadline_s = now_s + self.config.mission.mission_timeout_s

    # -- video --------------------------------------------------------------------------

    def capture_time_s(self, received_s: float, timestamp_ms: int) -> float:
        """When the frame was taken, on our clock.

        The PaVE timestamp is on the drone's clock, so the smallest receive-minus-timestamp
        seen so far is the offset plus the fastest delivery; frames that took longer than
        that are moved back by the difference, and then by the base latency: the
        config's ``[mission] video_latency_s`` until the flight has measured it
        (``[mission] measure_video_latency``, :mod:`ardrone_autoland.estimation.latency`).
        """
        stamp_s = float(timestamp_ms) / 1000.0
        self.video_offset_s = min(self.video_offset_s, received_s - stamp_s)
        capture = min(received_s, stamp_s + self.video_offset_s)
        return capture - self.video_latency_s

    def on_frame(self, frame: FrameInfo, now_s: float) -> DetectionRequest | None:
        """A decoded frame: what to detect in it, or None (not needed now)."""
        if self._stage is _Stage.DONE:
            return None
        if not self._size_checked and self.camera_size_px is not None:
            self._size_checked = True
            problem = calibration_size_mismatch(
                self.camera_size_px, frame.width_px, frame.height_px
            )
            if problem is not None:
                self._no_usable_video(problem, now_s)
                return None
        capture_s = self.capture_time_s(frame.received_s, frame.timestamp_ms)
        if self._stage is _Stage.VIDEO_CHECK:
            self.preflight_frames.append(frame.received_s)
            if self._video_flows():
                self._event("video_ok", now_s, frames=len(self.preflight_frames))
                if self.taken_over:
                    self._stage = _Stage.TAKING_OFF  # the next airborne reading starts
                    self._stage_deadline_s = now_s + self.config.mission.takeoff_timeout_s
                else:
                    self._take_off(now_s)
            return None
        if self._stage is not _Stage.FLYING:
            return None
        attitude = attitude_at(self.nav_history, capture_s)
        offset = self.tilt_offset_rad or (0.0, 0.0)
        if attitude is not None:
            attitude = (attitude[0] + offset[0], attitude[1] + offset[1])
        return DetectionRequest(
            frame,
            capture_s,
            attitude,
            reference_s=capture_s + self.video_latency_s,
            tilt_offset_rad=offset,
        )

    def _video_flows(self) -> bool:
        mission = self.config.mission
        times = self.preflight_frames[-mission.preflight_video_frames :]
        if len(times) < mission.preflight_video_frames:
            return False
        span_s = times[-1] - times[0]
        return span_s > 0 and (len(times) - 1) / span_s >= mission.preflight_video_min_fps

    def _no_usable_video(self, problem: str, now_s: float) -> None:
        """No usable video: refuse on the ground, land where it is in the air."""
        if self.airborne:
            self._event("no_usable_video", now_s, reason=problem)
            self._finish(Outcome.VIDEO_LOST, problem, now_s)
        else:
            self._event("refused", now_s, reason=problem)
            self._end(Outcome.REFUSED, f"refused: {problem}", now_s)

    def on_detections(
        self, request: DetectionRequest, observations: Sequence[MarkerObservation], now_s: float
    ) -> MarkerObservation | None:
        """The detector's result for ``request``: the observation steered on, or None."""
        if self._stage is not _Stage.FLYING:
            return None
        assert self.pilot is not None
        observation = self._choose(observations, now_s)
        frame = request.frame
        self.frames += 1
        self.last_frame_s = frame.received_s
        self.frame_times.append(now_s)
        if self.video_stalled:
            self.video_stalled = False
            self._event("video_resumed", now_s)
        if observation is not None:
            self.detections += 1
            self.last_observation = observation
            self.last_observation_s = request.capture_s
            if self.config.mission.measure_video_latency:
                x, y, _ = (float(v) for v in observation.camera_position_m)
                self._latency_samples = lat.add_fix(
                    self._latency_samples, request.reference_s, x, y, self._latency_params
                )
            residual = getattr(observation, "tilt_residual_rad", None)
            if self.config.mission.measure_camera_tilt and residual is not None:
                self._measure_tilt(residual, request.tilt_offset_rad, now_s)
        self._record(
            "detection",
            now_s,
            frame_number=frame.frame_number,
            received_s=frame.received_s,
            capture_s=request.capture_s,
            latency_s=now_s - request.capture_s,
            observation=observation,
        )
        fused = observation
        if observation is not None and getattr(observation, "ambiguous", False):
            # Either of two planar poses (no prior told them apart): a fix centimetres
            # off at full weight would pull the filter there. Recorded, not fused.
            fused = None
            self.ambiguous_skipped += 1
            if self.ambiguous_skipped == 1:
                self._event("ambiguous_fix_skipped", now_s, marker_id=int(observation.marker_id))
        self.pilot = pilot_mod.observe_marker(
            self.pilot, fused, request.capture_s, self.pilot_config
        )
        self._tick_due = True
        return observation

    def _choose(
        self, observations: Sequence[MarkerObservation], now_s: float
    ) -> MarkerObservation | None:
        """The observation to steer on, locking onto its id when none is configured."""
        expected = None
        estimate = estimate_of(self.pilot)
        if estimate is not None:
            x, y, _ = (float(v) for v in estimate.position_m)
            expected = world_to_heading(-x, -y, float(estimate.yaw_rad))
        chosen = select_observation(observations, marker_id=self.marker_id, expected_fr_m=expected)
        ids = sorted({int(o.marker_id) for o in observations})
        if self.marker_id is None and len(ids) > 1 and not self._several_markers_logged:
            self._several_markers_logged = True
            self._event("several_markers", now_s, marker_ids=ids)
        if (
            self.marker_id is None
            and chosen is not None
            and chosen.quality >= self.config.marker.min_quality
        ):
            self.marker_id = int(chosen.marker_id)
            self._event("marker_locked", now_s, marker_id=self.marker_id, marker_ids=ids)
        return chosen

    # -- ticks --------------------------------------------------------------------------

    def tick(self, now_s: float) -> MissionUpdate | None:
        """Time has come to ``now_s``: run what is due. Returns the status when the drone
        is in the air or about to be (the status line's input), else None."""
        stage = self._stage
        if stage is _Stage.DONE:
            return None
        due = self._tick_due or now_s >= self._next_tick_s
        if due:
            self._tick_due = False
            period_s = 1.0 / self.config.mission.tick_hz
            if now_s >= self._next_tick_s:
                self._next_tick_s += period_s
                if self._next_tick_s < now_s - period_s:
                    # Fell behind (a loaded machine): do not burst to catch up.
                    self._next_tick_s = now_s + period_s
        if stage is _Stage.FLYING:
            if now_s >= self._mission_deadline_s:
                timeout_s = self.config.mission.mission_timeout_s
                self._finish(
                    Outcome.TIMEOUT, f"timeout: not landed within {timeout_s:.0f} s", now_s
                )
                return None
            return self._fly(now_s) if due else None
        if now_s >= self._stage_deadline_s:
            self._stage_timeout(now_s)
            return None
        mission = self.config.mission
        nav_age_s = now_s - self.last_nav_s
        if stage is not _Stage.WAIT_NAVDATA and nav_age_s > mission.navdata_timeout_s:
            if stage is _Stage.LANDING:
                return None  # the land timeout decides
            self._link_lost(f"no navdata for {nav_age_s:.1f} s", now_s)
            return None
        if due and stage in (_Stage.VIDEO_CHECK, _Stage.TAKING_OFF):
            return self._update(now_s, Command(hover=True))
        return None

    def _stage_timeout(self, now_s: float) -> None:
        mission = self.config.mission
        stage = self._stage
        if stage is _Stage.WAIT_NAVDATA:
            wait_s = max(mission.navdata_timeout_s, MIN_FIRST_NAVDATA_WAIT_S)
            self._end(Outcome.LINK_LOST, f"no navdata from the drone within {wait_s:.1f} s", now_s)
        elif stage is _Stage.VIDEO_CHECK:
            got = len(self.preflight_frames)
            problem = (
                f"no video from the bottom camera: {got} decoded frame(s) in "
                f"{mission.preflight_video_timeout_s:.1f} s, need "
                f"{mission.preflight_video_frames} at {mission.preflight_video_min_fps:g} fps"
            )
            self._no_usable_video(problem, now_s)
        elif stage is _Stage.TAKING_OFF:
            what = "holding altitude" if self.taken_over else "take-off"
            reason = f"{what} did not happen within {mission.takeoff_timeout_s:.1f} s"
            self._act(ActionKind.LAND)
            self._end(Outcome.TAKEOFF_FAILED, reason, now_s)
        elif stage is _Stage.LANDING:
            self._not_confirmed(now_s)

    def _fly(self, now_s: float) -> MissionUpdate | None:
        assert self.pilot is not None
        mission = self.config.mission
        nav_age_s = now_s - self.last_nav_s
        frame_age_s = now_s - max(self.last_frame_s, self.video_since_s)
        if nav_age_s > mission.navdata_timeout_s and math.isfinite(self.last_nav_s):
            self._link_lost(f"no navdata for {nav_age_s:.1f} s", now_s)
            return None
        self._fit_latency(now_s)
        self._fit_response(now_s)
        command, self.pilot = self.controller(self.pilot, now_s, self.pilot_config)
        self.ticks += 1
        if math.isfinite(self.last_nav_s):
            self.max_nav_age_s = max(self.max_nav_age_s, nav_age_s)
        if math.isfinite(self.last_frame_s):
            self.max_frame_age_s = max(self.max_frame_age_s, frame_age_s)
        override = None
        if frame_age_s > mission.video_abort_s:
            override = "video_abort"
        elif frame_age_s > mission.video_stall_s:
            override = "video_stall"
            if not self.video_stalled:
                self.video_stalled = True
                self._event("video_stalled", now_s, silent_s=round(frame_age_s, 3))
        if self.recording:
            self._record(
                "tick",
                now_s,
                nav_age_s=nav_age_s if math.isfinite(nav_age_s) else None,
                frame_age_s=frame_age_s,
                estimate=estimate_of(self.pilot, now_s, self.pilot_config.estimator),
                controller=_controller_record(self.pilot),
                command=command,
                override=override,
            )
        phase = FlightPhase.of(self.pilot.phase)
        if phase != self.phase:
            self._record("phase", now_s, previous=self.phase, phase=phase)
            self.phase = phase
        update = self._update(now_s, command)
        if override == "video_abort":
            self._finish(Outcome.VIDEO_LOST, f"video lost for {frame_age_s:.1f} s", now_s)
            return update
        if override == "video_stall" and not (command.land or command.emergency):
            self._act(ActionKind.HOVER)
            self._note_command(now_s, None)
        else:
            self._send(command)
            self._note_command(now_s, command)
        if self.pilot.done:
            c = self.pilot.controller
            if c.phase is Phase.TOUCHDOWN:
                self._finish(Outcome.LANDED, "landed", now_s)
            elif c.reason == AbortReason.LINK_LOST:
                self._link_lost(describe_abort(c.reason, self.pilot, now_s), now_s)
            else:
                self._finish(Outcome.ABORTED, describe_abort(c.reason, self.pilot, now_s), now_s)
        return update

    def _fit_latency(self, now_s: float) -> None:
        if not self.config.mission.measure_video_latency or now_s < self._next_latency_fit_s:
            return
        self._next_latency_fit_s = now_s + LATENCY_FIT_PERIOD_S
        assert self.pilot is not None
        estimate = lat.estimate_latency(
            self._latency_samples, self._latency_params, self.pilot.estimator.yaw_offset_rad
        )
        if estimate is None:
            return
        previous = self.video_latency_s
        self.latency_estimate = estimate
        # Half-way each time: the fit overshoots (see estimation.latency).
        self.video_latency_s += LATENCY_GAIN * (estimate.latency_s - self.video_latency_s)
        if abs(previous - self.video_latency_s) >= 0.02:
            self._event(
                "video_latency_measured",
                now_s,
                latency_s=round(self.video_latency_s, 3),
                fitted_s=round(estimate.latency_s, 3),
                assumed_s=self.config.mission.video_latency_s,
                contrast=round(estimate.contrast, 2),
                pairs=estimate.pairs,
            )

    def _measure_tilt(
        self, residual_rad: tuple[float, float], applied_rad: tuple[float, float], now_s: float
    ) -> None:
        params = self._tilt_params
        self._tilt_samples = tilt_mod.add_residual(
            self._tilt_samples, residual_rad, applied_rad, params
        )
        self.tilt_offset_rad = tilt_mod.tilt_offset(self._tilt_samples, params)
        if self.tilt_offset_rad is None:
            return
        logged = self._tilt_logged_rad
        if logged is None or math.dist(logged, self.tilt_offset_rad) >= TILT_EVENT_RAD:
            self._tilt_logged_rad = self.tilt_offset_rad
            roll, pitch = self.tilt_offset_rad
            self._event(
                "camera_tilt_measured",
                now_s,
                roll_rad=round(roll, 4),
                pitch_rad=round(pitch, 4),
                fixes=len(self._tilt_samples.residuals_rad),
            )

    def _fit_response(self, now_s: float) -> None:
        if not self.config.mission.measure_command_latency or now_s < self._next_response_fit_s:
            return
        self._next_response_fit_s = now_s + RESPONSE_FIT_PERIOD_S
        assert self.pilot is not None
        estimate = resp.estimate_response(self._response_samples, self._response_params)
        if estimate is None:
            return
        previous = self.response_estimate
        self.response_estimate = estimate
        gain = 0.5 * (abs(estimate.gain_rad[0]) + abs(estimate.gain_rad[1]))
        trim = trim_mod.estimate_trim(
            self._response_samples.commands,
            self._trim_velocities,
            estimate.latency_s,
            estimate.time_constant_s,
            gain,
            self._trim_params,
        )
        if trim is not None:
            before = self.trim_estimate
            self.trim_estimate = trim
            moved = math.inf
            if before is not None:
                moved = max(abs(a - b) for a, b in zip(before.tilt_rad, trim.tilt_rad, strict=True))
            if moved >= 0.002:  # log the first fit and the ones that moved
                self._event(
                    "trim_measured",
                    now_s,
                    forward_rad=round(trim.tilt_rad[0], 4),
                    right_rad=round(trim.tilt_rad[1], 4),
                    drag_per_s=round(trim.drag_per_s, 2),
                    progressive_s=round(trim.clean_s, 1),
                    std_rad=round(max(trim.std_rad), 4),
                )
        # A fit that fails later (a stretch of hovers) keeps the last good trim.
        kept = self.trim_estimate.tilt_rad if self.trim_estimate is not None else None
        response = LoopResponse(estimate.latency_s, estimate.time_constant_s, gain, kept)
        self.pilot = pilot_mod.observe_response(self.pilot, response)
        # What the pilot was told, exactly, so that a replay tells it the same.
        self._record(
            "response",
            now_s,
            latency_s=response.latency_s,
            time_constant_s=response.time_constant_s,
            tilt_gain_rad=response.tilt_gain_rad,
            trim_rad=list(kept) if kept is not None else None,
        )
        if previous is None or abs(previous.latency_s - estimate.latency_s) >= 0.02:
            self._event(
                "command_latency_measured",
                now_s,
                latency_s=round(estimate.latency_s, 3),
                time_constant_s=estimate.time_constant_s,
                tilt_gain_rad=round(gain, 3),
                contrast=round(estimate.contrast, 2),
                samples=estimate.samples,
            )

    def _note_command(self, now_s: float, command: Command | None) -> None:
        """What the drone will be flying from now on, for the response fit."""
        if not self.config.mission.measure_command_latency:
            return
        progressive = command is not None and not (
            command.hover or command.land or command.emergency
        )
        roll = command.roll if command is not None and progressive else 0.0
        pitch = command.pitch if command is not None and progressive else 0.0
        self._response_samples = resp.add_command(
            self._response_samples, now_s, roll, pitch, progressive, self._response_params
        )

    def _send(self, command: Command) -> None:
        if command.emergency:
            # Emergency is a toggle on the drone: a second one could start the motors
            # again, so it is sent once, and nothing else after it.
            if not self.emergency_sent:
                self.emergency_sent = True
                self.touchdown_cut = self.pilot is not None and self.pilot.phase is Phase.TOUCHDOWN
                self._act(ActionKind.EMERGENCY)
        elif self.emergency_sent:
            return
        elif command.land:
            self._act(ActionKind.LAND)
        elif command.hover:
            self._act(ActionKind.HOVER)
        else:
            self._act(ActionKind.MOVE, command)

    # -- endings ------------------------------------------------------------------------

    def _finish(self, outcome: Outcome, reason: str, now_s: float) -> None:
        """The flight is over: land and wait for navdata to confirm it."""
        self.outcome, self.reason = outcome, reason
        self.landed = outcome is Outcome.LANDED
        self._event("landing_finished", now_s, landed=self.landed, reason=reason)
        self._act(ActionKind.LAND)
        self._stage = _Stage.LANDING
        self._stage_deadline_s = now_s + self.config.mission.land_timeout_s

    def _end(self, outcome: Outcome, reason: str, now_s: float) -> None:
        self.outcome, self.reason = outcome, reason
        self.landed = False
        self._stage = _Stage.DONE

    def _link_lost(self, why: str, now_s: float) -> None:
        # Land anyway: if our commands still reach the drone, it comes down now.
        reason = f"{why}; the drone's watchdog will hover and land it"
        self._event("link_lost", now_s, error=reason)
        if self.airborne:
            self._act(ActionKind.LAND)
        self._end(Outcome.LINK_LOST, reason, now_s)

    def _not_confirmed(self, now_s: float) -> None:
        self._event("not_confirmed_landed", now_s)
        if self.landed:
            self.landed = False
            self.reason = "land command sent but the drone did not report landed"
        self._stage = _Stage.DONE

    def on_error(self, error: str, now_s: float) -> None:
        """The adapter failed (an exception, a cancellation): land if it may be flying."""
        if self._stage is _Stage.DONE:
            return
        if self.airborne and self._stage is not _Stage.LANDING:
            self._event("landing_on_error", now_s, error=error)
            self._act(ActionKind.LAND)
        self._end(Outcome.ERROR, error, now_s)

    # -- reporting ----------------------------------------------------------------------

    @property
    def may_be_airborne(self) -> bool:
        return self.airborne and not self.confirmed_landed

    def _update(self, now_s: float, command: Command) -> MissionUpdate:
        position = self.position_m()
        fps = 0.0
        if len(self.frame_times) >= 2 and now_s - self.frame_times[-1] < 1.0:
            span = self.frame_times[-1] - self.frame_times[0]
            fps = (len(self.frame_times) - 1) / span if span > 0 else 0.0
        link = 0.0
        recent = [t for t in self.nav_times if now_s - t <= 1.0]
        expected = self._expected_nav_hz()
        if expected > 0:
            link = min(100.0, 100.0 * len(recent) / expected)
        last = self.last_nav
        return MissionUpdate(
            t_s=now_s - self.started_s,
            phase=self.phase if self.pilot is not None else self._early_phase(),
            position_m=position,
            distance_m=math.hypot(position[0], position[1]) if position else None,
            fps=fps,
            battery_pct=float(last.battery_pct) if last else None,
            link_pct=link,
            nav_age_s=now_s - self.last_nav_s,
            frame_age_s=now_s - self.last_frame_s,
            command=command,
            video_stalled=self.video_stalled,
            altitude_m=float(last.altitude_m) if last else None,
        )

    def _early_phase(self) -> FlightPhase:
        return FlightPhase.TAKEOFF if self._stage is _Stage.TAKING_OFF else FlightPhase.PREFLIGHT

    def _expected_nav_hz(self) -> float:
        # Demo navdata comes at 15 Hz, full navdata at 200 Hz; judge from what we saw.
        if len(self.nav_times) >= 2:
            span = self.nav_times[-1] - self.nav_times[0]
            if span > 0:
                rate = (len(self.nav_times) - 1) / span
                return 200.0 if rate > 40.0 else 15.0
        return 15.0

    def position_m(self) -> tuple[float, float, float] | None:
        estimate = estimate_of(self.pilot)
        if estimate is None:
            return None
        x, y, z = (float(v) for v in estimate.position_m)
        return x, y, z

    def distance_m(self, now_s: float) -> float | None:
        if self.last_observation is not None and now_s - self.last_observation_s < 1.0:
            x, y, _ = (float(v) for v in self.last_observation.camera_position_m)
            return math.hypot(x, y)
        position = self.position_m()
        return math.hypot(position[0], position[1]) if position else None

    def result(self, now_s: float, *, dropped_packets: int = 0) -> LandingResult:
        return LandingResult(
            landed=self.landed,
            reason=self.reason,
            phase=self.phase,
            duration_s=now_s - self.started_s,
            final_estimate=estimate_of(self.pilot),
            distance_m=self.distance_m(now_s),
            airborne=self.may_be_airborne,
            frames=self.frames,
            detections=self.detections,
            navdata_samples=self.navdata_samples,
            ticks=self.ticks,
            dropped_packets=dropped_packets,
            max_nav_age_s=self.max_nav_age_s,
            max_frame_age_s=self.max_frame_age_s,
            flew=self.flew,
            marker_id=self.marker_id if self.detections else None,
            outcome=self.outcome or Outcome.ERROR,
            touchdown_cut=self.touchdown_cut,
        )
