"""One landing in virtual time: the ground-station core that ``autoland fly`` runs, flown
against the simulator's pure parts, with no sockets.

Everything that crosses a socket in ``autoland fly --sim`` crosses a codec here too:

* commands: ``GroundStation -> client command state (REF + PCMD every 30 ms) ->
  at.encode/pack -> AT faults -> CommandState`` (the fake drone's firmware rules)
  ``-> dynamics.step`` (which adds the command latency);
* navdata: ``sensors.measure -> navdata_out.packet`` (bytes) ``-> navdata faults ->
  parse_navdata`` and the client's drop rules ``-> wire.nav_reading_from_navdata ->
  GroundStation.on_navdata``;
* video: ``VideoPipeline`` (the fake drone's renderer with its image effects, H.264 and
  PaVE) ``-> video faults -> PaveFramer -> H264Decoder -> GroundStation.on_frame ->
  detector -> GroundStation.on_detections``. Detection takes ``processing_latency_s`` of
  virtual time; frames that arrive meanwhile replace each other (newest wins), as in the
  client's latest-value stream. The core estimates each frame's capture time from its
  arrival and PaVE timestamp, as it does on a real drone.

Time is virtual: a fixed physics step (the scenario's ``physics_rate_hz``), navdata at the
demo rate, frames at ``video_fps``, and the core's ticks at its own deadlines (rounded up
to the physics step). All randomness comes from the scenario's seeded generators, so a
trial repeats exactly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any

import numpy as np

from ardrone_autoland.bench.links import AtLink, ClientCommands, FaultStats, NavdataLink, VideoLink
from ardrone_autoland.config import LandingConfig
from ardrone_autoland.control import Command, Phase
from ardrone_autoland.estimation import estimate_at
from ardrone_autoland.groundstation import (
    ActionKind,
    DetectionRequest,
    FrameInfo,
    GroundStation,
    Outcome,
)
from ardrone_autoland.protocol import at
from ardrone_autoland.protocol import navdata as nd
from ardrone_autoland.protocol.pave import PaveFramer
from ardrone_autoland.sim import dynamics, navdata_out, sensors
from ardrone_autoland.sim.commands import CommandState
from ardrone_autoland.sim.fake_drone import camera_pose
from ardrone_autoland.sim.scenario import Scenario
from ardrone_autoland.wire import nav_reading_from_navdata, pcmd_for

if TYPE_CHECKING:
    from ardrone_autoland.vision import MarkerDetector, MarkerObservation

SUCCESS_RADIUS_M = 0.05  # camera centre within 5 cm of the marker centre
UPRIGHT_TILT_RAD = 0.5  # landed tilted more than this (~30 deg) is a crash
ON_FLOOR_WAIT_S = 1.0  # after the touchdown, at most this long for the core to confirm it


@dataclass(frozen=True, slots=True)
class TrialConfig:
    landing: LandingConfig = field(default_factory=LandingConfig)
    """What ``autoland fly`` would be given: controller, marker, mission (``target_m`` is
    where the ground station believes the marker is, in the drone's heading frame)."""
    max_time_s: float = 60.0
    # Decode + detect time on the ground station, in virtual time.
    processing_latency_s: float = 0.03
    video: bool = True  # False: the drone sends no video at all
    navdata_full: bool = False  # False: demo rate (15 Hz), as most clients configure it
    record: bool = False  # keep a per-tick trace (for plots and tuning)


@dataclass(frozen=True, slots=True)
class TraceSample:
    time_s: float
    true_position_m: tuple[float, float, float]
    true_velocity_m_s: tuple[float, float, float]
    true_yaw_rad: float
    est_position_m: tuple[float, float, float]
    est_velocity_m_s: tuple[float, float, float]
    est_yaw_rad: float
    phase: str
    command: Command
    committed: bool = False  # past the gate: the descent goes on to touchdown


@dataclass(frozen=True, slots=True)
class TrialResult:
    success: bool
    landed: bool
    failure: str | None  # None on success; "abort:<reason>", "missed", "timeout", "crash", ...
    final_error_m: float  # horizontal camera-centre distance to the marker centre at the end
    landing_time_s: float | None  # from the start to touching the floor
    sim_time_s: float
    phase: str
    abort_reason: str | None
    frames: int
    frames_with_marker: int
    phase_time_s: dict[str, float] = field(default_factory=dict)
    # Times the true position crossed the marker centre (per axis, 1 cm hysteresis) while
    # centring: the oscillation of the paper's Fig. 18.
    center_crossings: int = 0
    trace: tuple[TraceSample, ...] = ()
    # What the wire faults did (FaultStats fields): all zero in a fault-free scenario.
    faults: dict[str, int] = field(default_factory=dict)
    outcome: str | None = None  # the core's Outcome, None if it never ended
    reason: str = ""  # the core's sentence, as `autoland fly` prints it
    phases: tuple[str, ...] = ()  # the core's phases, in the order they were entered
    marker_id: int | None = None  # the marker the core steered on
    events: tuple[str, ...] = ()  # the core's events (its log lines), in order
    video_latency_s: float | None = None  # the base video latency the core used at the end
    # What the core learned in flight, and the truth it learned about: the command delay
    # of its last response fit (None: never fitted), and the optical-flow bias
    # (forward, right) it corrected by at the end against the simulator's.
    command_latency_s: float | None = None
    flow_bias_m_s: tuple[float, float] | None = None
    true_flow_bias_m_s: tuple[float, float] | None = None
    # Over a landing pad: the fixes fused whose pose came from the small markers
    # alone (the main marker not among them), and the lowest camera height of a fix that
    # used the main marker (None: none did).
    ring_only_fixes: int = 0
    main_marker_lowest_m: float | None = None
    # The camera tilt error the core measured at the end (None: not yet), and the one the
    # simulated IMU's zero error gives (None: none), both as (roll, pitch) to add.
    camera_tilt_offset_rad: tuple[float, float] | None = None
    true_camera_tilt_offset_rad: tuple[float, float] | None = None

    def summary(self) -> dict[str, Any]:
        return {
            "success": self.success,
            "landed": self.landed,
            "failure": self.failure,
            "final_error_m": self.final_error_m,
            "landing_time_s": self.landing_time_s,
            "sim_time_s": self.sim_time_s,
            "phase": self.phase,
            "abort_reason": self.abort_reason,
            "frames": self.frames,
            "frames_with_marker": self.frames_with_marker,
            "phase_time_s": dict(self.phase_time_s),
            "center_crossings": self.center_crossings,
            "faults": dict(self.faults),
            "outcome": self.outcome,
            "reason": self.reason,
            "marker_id": self.marker_id,
            "video_latency_s": self.video_latency_s,
            "command_latency_s": self.command_latency_s,
            "flow_bias_m_s": self.flow_bias_m_s,
            "true_flow_bias_m_s": self.true_flow_bias_m_s,
            "camera_tilt_offset_rad": self.camera_tilt_offset_rad,
            "true_camera_tilt_offset_rad": self.true_camera_tilt_offset_rad,
        }


class _Detection:
    """The ground station's detection worker: one frame at a time, the newest waiting."""

    def __init__(self, core: GroundStation, detector: MarkerDetector, busy_s: float) -> None:
        self.core, self.detector, self.busy_s = core, detector, busy_s
        self.running: tuple[float, DetectionRequest, list[MarkerObservation]] | None = None
        self.waiting: tuple[FrameInfo, Any] | None = None
        self.replaced = 0
        self.ring_only_fixes = 0
        self.main_marker_lowest_m: float | None = None

    def frame(self, info: FrameInfo, image: Any, now_s: float) -> None:
        if self.running is not None:
            if self.waiting is not None:
                self.replaced += 1
            self.waiting = (info, image)
            return
        self._start(info, image, now_s)

    def _start(self, info: FrameInfo, image: Any, now_s: float) -> None:
        request = self.core.on_frame(info, now_s)
        if request is None:
            return
        found = list(self.detector.detect(image, attitude_rad=request.attitude_rad))
        self.running = (now_s + self.busy_s, request, found)

    def poll(self, now_s: float) -> None:
        while self.running is not None and self.running[0] <= now_s + 1e-12:
            done_s, request, found = self.running
            self.running = None
            chosen = self.core.on_detections(request, found, done_s)
            # An ambiguous pose is recorded but not fused by the core: not a fix.
            if chosen is not None and chosen.marker_ids and not chosen.ambiguous:
                if chosen.marker_id not in chosen.marker_ids:
                    self.ring_only_fixes += 1
                else:
                    low = self.main_marker_lowest_m
                    height_m = chosen.camera_position_m[2]
                    self.main_marker_lowest_m = height_m if low is None else min(low, height_m)
            if self.waiting is not None:
                info, image = self.waiting
                self.waiting = None
                self._start(info, image, done_s)


def run_trial(scenario: Scenario, config: TrialConfig | None = None) -> TrialResult:
    """Fly one landing of ``scenario`` in virtual time with the ground-station core."""
    config = config or TrialConfig()
    from ardrone_autoland.config import make_detector
    from ardrone_autoland.h264 import H264Decoder
    from ardrone_autoland.sim.video_out import RendererCache, VideoPipeline

    params = scenario.dynamics
    dt = 1.0 / scenario.physics_rate_hz
    rng_dyn = scenario.rng("dynamics")
    rng_sensors = scenario.rng("sensors")
    # The fake drone's start, with its per-flight trim error when airborne.
    from ardrone_autoland.sim.fake_drone import initial_state

    truth = initial_state(scenario)
    sensor_state = sensors.SensorState()
    firmware = CommandState(com_watchdog_s=scenario.com_watchdog_s, params=params)
    faults = FaultStats()
    at_link = AtLink(scenario, faults)
    nav_link = NavdataLink(scenario, faults)
    video_link = VideoLink(scenario, faults)
    client = ClientCommands(at_link)
    if scenario.start_airborne:
        # The drone is up: its last client left the REF take-off bit set.
        firmware.receive([(1, at.Ref(takeoff=True))], 0.0)

    detector = make_detector(config.landing)
    core = GroundStation(config.landing, 0.0, camera_size_px=detector.camera.size_px, record=False)
    worker = _Detection(core, detector, config.processing_latency_s)
    renderers = RendererCache.for_scenario(scenario) if config.video else None
    pipeline = VideoPipeline(scenario, renderers=renderers) if renderers is not None else None
    encoder_connection = rx_connection = 1
    decoder = H264Decoder()
    framer = PaveFramer()
    need_idr = True

    nav_rate = (
        scenario.navdata_full_rate_hz if config.navdata_full else scenario.navdata_demo_rate_hz
    )
    mode = navdata_out.Mode.FULL if config.navdata_full else navdata_out.Mode.DEMO
    nav_period, frame_period = 1.0 / nav_rate, 1.0 / scenario.video_fps
    next_nav = next_frame = 0.0
    nav_seq = 0
    trace: list[TraceSample] = []
    touchdown_s: float | None = None
    motors_off_altitude = 0.0
    steps = math.ceil(config.max_time_s / dt)
    stats = _FlightStats(str(core.phase))
    events: list[str] = []

    def carry_out(now_s: float) -> None:
        events.extend(str(r.fields["event"]) for r in core.take_records() if r.kind == "event")
        _carry_out(core, client, now_s)

    for i in range(steps + 1):
        now = i * dt
        # --- the drone's side: navdata out, camera frame out --------------------------
        if now >= next_nav - 1e-12:
            next_nav += nav_period
            reading, sensor_state = sensors.measure(
                truth, sensor_state, scenario.sensors, rng_sensors
            )
            nav_seq += 1
            bits = navdata_out.state_bits(truth, firmware, now)
            data = navdata_out.packet(
                reading, state_bits=bits, sequence=nav_seq, mode=mode, time_s=now
            )
            nav_link.send(now, data)
        if pipeline is not None and now >= next_frame - 1e-12:
            next_frame += frame_period
            if video_link.frame_due(now):
                if video_link.connection != encoder_connection:
                    # A new connection gets a fresh encoder: its first frame is an IDR.
                    pipeline = VideoPipeline(scenario, renderers=renderers)
                    encoder_connection = video_link.connection
                position_m, r_wc = camera_pose(truth, True)
                data = pipeline.frame(
                    position_m,
                    r_wc,
                    True,
                    int(now * 1000),
                    truth.velocity_m_s,
                    truth.yaw_rate_rad_s,
                )
                video_link.send(now, data)

        # --- the ground station's side: receive, fuse, decide, send ------------------
        for t_arr, packet in nav_link.received(now):
            client.on_navdata(int(packet.state), t_arr)
            reading_in = nav_reading_from_navdata(packet, t_arr)
            if reading_in is not None:
                core.on_navdata(
                    reading_in, t_arr, sequence=int(packet.sequence), state=int(packet.state)
                )
                carry_out(t_arr)
        for t_arr, connection, chunk in video_link.received(now):
            if connection != rx_connection:
                # The client's reconnect: fresh framer, nothing decoded before an IDR.
                framer, need_idr, rx_connection = PaveFramer(), True, connection
                decoder.reset()
            for frame in framer.feed(chunk):
                if need_idr:
                    if not frame.is_idr:
                        faults.video_frames_skipped += 1
                        continue
                    need_idr = False
                for image in decoder.decode(frame):
                    h, w = image.shape[:2]
                    info = FrameInfo(int(frame.frame_number), t_arr, int(frame.timestamp_ms), w, h)
                    worker.frame(info, image, t_arr)
                    carry_out(t_arr)
        worker.poll(now)
        carry_out(now)
        while core.next_deadline_s() <= now:
            update = core.tick(now)
            carry_out(now)
            if update is None or not core.flying:
                if core.next_deadline_s() <= now:
                    break
                continue
            stats.tick(now, core, truth)
            if config.record:
                trace.append(_sample(now, truth, core, update.command))
        stats.phase(str(core.phase))
        client.keepalive(now)
        for t_arr, datagram in at_link.received(now):
            firmware.receive_datagram(datagram, t_arr)

        # --- physics ------------------------------------------------------------------
        was_on = truth.motors_on
        truth = dynamics.step(truth, firmware.motion(now), dt, params, rng_dyn)
        if was_on and not truth.motors_on:
            motors_off_altitude = truth.altitude_m
        if touchdown_s is None and truth.altitude_m <= 0.0 and core.airborne:
            touchdown_s = truth.time_s
        on_floor = truth.ctrl_state in nd.LANDED_STATES or not truth.motors_on
        down = on_floor and truth.altitude_m <= 0.0 and touchdown_s is not None
        # Down: give the core the time to see it in navdata (its on_ground), as fly does.
        if down and (core.done or now - (touchdown_s or 0.0) > ON_FLOOR_WAIT_S):
            break

    faults.video_frames_replaced = worker.replaced
    if config.record and core.pilot is not None:
        # The end of the flight, on the floor (the pilot stopped ticking at touchdown).
        last_command = trace[-1].command if trace else Command(hover=True)
        trace.append(_sample(truth.time_s, truth, core, last_command))
    return _result(
        truth,
        core,
        touchdown_s,
        motors_off_altitude,
        tuple(trace),
        phase_time_s=stats.phase_time_s,
        center_crossings=stats.crossings,
        faults=faults.as_dict(),
        phases=tuple(stats.phases),
        events=tuple(events),
        true_flow_bias_m_s=_true_flow_bias(sensor_state, scenario.sensors),
        true_camera_tilt_offset_rad=_true_tilt_offset(sensor_state, scenario.sensors),
        ring_only_fixes=worker.ring_only_fixes,
        main_marker_lowest_m=worker.main_marker_lowest_m,
    )


def _true_flow_bias(
    state: sensors.SensorState, params: sensors.SensorParams
) -> tuple[float, float]:
    (bf, br), (of, orr) = state.flow_bias_m_s, params.flow_bias_offset_m_s
    return bf + of, br + orr


def _true_tilt_offset(
    state: sensors.SensorState, params: sensors.SensorParams
) -> tuple[float, float] | None:
    """The camera (roll, pitch) that corrects the IMU's zero error: the camera tilt is
    (-phi, theta) (geometry.camera_tilt_from_navdata), the reported angles are the true
    ones plus the offset."""
    theta, phi = params.attitude_offset_rad
    if state.attitude_offset_rad is not None:
        theta, phi = theta + state.attitude_offset_rad[0], phi + state.attitude_offset_rad[1]
    if theta == 0.0 and phi == 0.0:
        return None
    return phi, -theta


def _carry_out(core: GroundStation, client: ClientCommands, now_s: float) -> None:
    """The core's actions, as the Drone client carries them out."""
    for action in core.take_actions():
        kind = action.kind
        if kind is ActionKind.MOVE:
            assert action.command is not None
            client.set_pcmd(pcmd_for(action.command), now_s)
        elif kind is ActionKind.HOVER:
            client.set_pcmd(at.HOVER, now_s)
        elif kind is ActionKind.LAND:
            client.land(now_s)
        elif kind is ActionKind.TAKEOFF:
            client.takeoff(now_s)
        elif kind is ActionKind.EMERGENCY:
            last = core.last_nav
            client.emergency(now_s, bool(last.emergency) if last is not None else None)
        elif kind is ActionKind.FLAT_TRIM:
            client.send(now_s, [at.Ftrim()])
        elif kind is ActionKind.SELECT_BOTTOM_CAMERA:
            # The renderer always shows the bottom camera: the switch is immediate.
            core.on_camera_selected(now_s)


class _FlightStats:
    """Per-tick figures of a trial: time per phase, the phases in order, and the crossings
    of the marker centre while centring (per axis, 1 cm hysteresis: the paper's Fig. 18)."""

    def __init__(self, first_phase: str) -> None:
        self.phase_time_s: dict[str, float] = {}
        self.phases = [first_phase]
        self.crossings = 0
        self._side = [0, 0]  # last side (-1, +1) of the centre per axis, 0 = unknown
        self._last_tick_s: float | None = None

    def phase(self, phase: str) -> None:
        if self.phases[-1] != phase:
            self.phases.append(phase)

    def tick(self, now_s: float, core: GroundStation, truth: dynamics.SimState) -> None:
        pilot = core.pilot
        assert pilot is not None
        tick_dt = 0.0 if self._last_tick_s is None else now_s - self._last_tick_s
        self._last_tick_s = now_s
        name = pilot.phase.value
        self.phase_time_s[name] = self.phase_time_s.get(name, 0.0) + tick_dt
        self.phase(str(core.phase))
        if pilot.phase is Phase.CENTER:
            for axis in (0, 1):
                p = truth.position_m[axis]
                now_side = 1 if p > 0.01 else -1 if p < -0.01 else 0
                if now_side and self._side[axis] and now_side != self._side[axis]:
                    self.crossings += 1
                if now_side:
                    self._side[axis] = now_side


def _sample(
    now_s: float, truth: dynamics.SimState, core: GroundStation, command: Command
) -> TraceSample:
    assert core.pilot is not None
    est = estimate_at(core.pilot.estimator, now_s, core.pilot_config.estimator)
    return TraceSample(
        now_s,
        truth.position_m,
        truth.velocity_m_s,
        truth.yaw_rad,
        est.position_m,
        est.velocity_m_s,
        est.yaw_rad,
        core.pilot.phase.value,
        command,
        core.pilot.controller.committed,
    )


def _result(
    truth: dynamics.SimState,
    core: GroundStation,
    touchdown_s: float | None,
    motors_off_altitude_m: float,
    trace: tuple[TraceSample, ...],
    **extra: Any,
) -> TrialResult:
    x, y, _ = truth.position_m
    error = math.hypot(x, y)
    landed = touchdown_s is not None and truth.altitude_m <= 0.0
    upright = max(abs(truth.theta_rad), abs(truth.phi_rad)) < UPRIGHT_TILT_RAD and (
        motors_off_altitude_m < 0.5
    )
    pilot = core.pilot
    reason = pilot.controller.reason if pilot is not None and pilot.phase is Phase.ABORT else None
    outcome = core.outcome
    failure: str | None
    if reason is not None:
        failure = f"abort:{reason}"
    elif outcome is not None and outcome is not Outcome.LANDED:
        failure = str(outcome)
    elif not landed:
        failure = "timeout"
    elif not upright:
        failure = "crash"
    elif error > SUCCESS_RADIUS_M:
        failure = "missed"
    else:
        failure = None
    return TrialResult(
        success=failure is None,
        landed=landed,
        failure=failure,
        final_error_m=error,
        landing_time_s=touchdown_s,
        sim_time_s=truth.time_s,
        phase=pilot.phase.value if pilot is not None else str(core.phase),
        abort_reason=reason,
        frames=pilot.frames if pilot is not None else 0,
        frames_with_marker=pilot.frames_with_marker if pilot is not None else 0,
        trace=trace,
        outcome=None if outcome is None else str(outcome),
        reason=core.reason,
        marker_id=core.marker_id,
        video_latency_s=core.video_latency_s,
        command_latency_s=(
            None if core.response_estimate is None else core.response_estimate.latency_s
        ),
        flow_bias_m_s=None if pilot is None else pilot.estimator.flow_bias_m_s,
        camera_tilt_offset_rad=core.tilt_offset_rad,
        **extra,
    )


# The start fields the bench draws per trial; a user who sets one keeps it (``keep``).
START_FIELDS = ("start_position_m", "start_yaw_rad", "start_airborne", "start_altitude_m")


def trial_scenario(
    base: Scenario,
    seed: int,
    *,
    max_offset_m: float = 1.0,
    height_range_m: tuple[float, float] = (1.0, 1.5),
    wind_m_s: float = 0.0,
    keep: tuple[str, ...] = (),
) -> Scenario:
    """The bench's random start for trial ``seed``: up to ``max_offset_m`` from the marker,
    at a height in ``height_range_m``, with a random yaw and wind direction.

    The fields named in ``keep`` (of :data:`START_FIELDS`: what the user set) keep the
    base scenario's value; the draws are made all the same, so the others do not shift.
    ``marker_in_view`` is the base's (the Scenario default, True, unless the user set it).
    """
    unknown = set(keep) - set(START_FIELDS)
    if unknown:
        raise ValueError(f"trial_scenario cannot keep {sorted(unknown)}")
    rng = np.random.default_rng(np.random.SeedSequence([seed, 0xBE7C4]))
    r = max_offset_m * math.sqrt(float(rng.random()))
    a = 2 * math.pi * float(rng.random())
    h = float(rng.uniform(*height_range_m))
    yaw = float(rng.uniform(-math.pi, math.pi))
    wind_dir = 2 * math.pi * float(rng.random())
    dyn = base.dynamics
    if wind_m_s > 0.0:
        dyn = replace(dyn, wind_m_s=(wind_m_s * math.cos(wind_dir), wind_m_s * math.sin(wind_dir)))
    drawn: dict[str, Any] = {
        "start_position_m": (r * math.cos(a), r * math.sin(a), h),
        "start_yaw_rad": yaw,
        "start_airborne": True,
        "start_altitude_m": h,
    }
    if "start_altitude_m" in keep and "start_position_m" not in keep:
        drawn["start_position_m"] = (r * math.cos(a), r * math.sin(a), base.start_altitude_m)
    for name in keep:
        del drawn[name]
    return replace(base, seed=seed, dynamics=dyn, **drawn)


def trial_position_error(seed: int, max_error_m: float = 0.3) -> tuple[float, float]:
    """The error of the approximate marker position given to the controller for ``seed``."""
    rng = np.random.default_rng(np.random.SeedSequence([seed, 0xE22]))
    r = max_error_m * math.sqrt(float(rng.random()))
    a = 2 * math.pi * float(rng.random())
    return r * math.cos(a), r * math.sin(a)


def believed_target_m(scenario: Scenario, error_m: tuple[float, float]) -> tuple[float, float]:
    """``[mission] target_m`` for a trial: where the marker is from the drone's start, in
    its heading frame (forward, right), as a user would give it, off by ``error_m``
    (metres, marker frame)."""
    from ardrone_autoland.geometry import world_to_heading

    x, y, _ = scenario.start_position()
    return world_to_heading(-(x + error_m[0]), -(y + error_m[1]), scenario.start_yaw_rad)
