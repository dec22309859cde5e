"""Closed-loop landing in virtual time, with no sockets.

The same pilot (:mod:`ardrone_autoland.control.pilot`), marker detector and H.264 decoder
that ``autoland fly`` uses run against the simulator's flight model, sensors and renderer.
Everything that crosses a socket in ``autoland fly --sim`` crosses a codec here instead:

* commands: ``pilot -> at_commands_for -> at.encode/pack -> CommandState`` (the fake
  drone's firmware rules) ``-> dynamics.step`` (which adds the command latency);
* navdata: ``sensors.measure -> navdata_out.packet`` (bytes) ``-> parse_navdata ->
  nav_reading_from_navdata -> observe_navdata``, with the scenario's loss and latency;
* video: ``Renderer.render -> PaveVideoSource (H.264 + PaVE) -> PaveFramer -> H264Decoder ->
  MarkerDetector.detect -> observe_marker`` at the frame's capture time, delivered after
  the scenario's video latency plus the ground station's processing time.

The scenario's wire faults are applied as the fake drone applies them, with the same
per-packet draws from the same seeded generators (``Scenario.rng("navdata")`` /
``("video")``, one draw per knob in the fake drone's order): navdata loss, corruption
(one flipped byte: the parser's checksum drops it), duplication, reordering, latency and
jitter (stale sequence numbers are dropped, as the client does); video stalls (no frames
for ``video_stall_s``), disconnects (the frames in flight are lost, the client reconnects
after ``VIDEO_RECONNECT_S`` to a fresh encoder and waits for its IDR, with a new framer and
a reset decoder), corrupted bytes (through the PaVE framer's resync and the decoder's
error recovery), latency and jitter (in order: TCP). So ``autoland bench`` and
``autoland fly --sim`` see the same faults for the same scenario.

Time is virtual: a fixed physics step (the scenario's ``physics_rate_hz``), navdata at the
demo rate, frames at ``video_fps``, commands every ``1 / control_rate_hz``. All randomness
comes from the scenario's seeded generators, so a trial repeats exactly.
"""

from __future__ import annotations

import heapq
import math
from collections import deque
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
import structlog

from ardrone_autoland.control import Command, Phase
from ardrone_autoland.control.pilot import (
    PilotConfig,
    PilotState,
    at_commands_for,
    initial_pilot,
    nav_reading_from_navdata,
    observe_marker,
    observe_navdata,
    tick,
)
from ardrone_autoland.errors import ProtocolError
from ardrone_autoland.estimation import estimate_at
from ardrone_autoland.geometry import camera_tilt_from_navdata
from ardrone_autoland.protocol import at
from ardrone_autoland.protocol import navdata as nd
from ardrone_autoland.protocol.pave import PaveFramer
from ardrone_autoland.sim import dynamics, navdata_out, sensors
from ardrone_autoland.sim.commands import CommandState
from ardrone_autoland.sim.encoder import PaveVideoSource
from ardrone_autoland.sim.faults import NavdataFaults
from ardrone_autoland.sim.scenario import Scenario

log = structlog.get_logger(__name__)

# The client's first reconnect delay after a dropped video connection
# (transport.video.VideoChannel reconnect_min_s, Drone(video_reconnect_min_s=0.1)).
VIDEO_RECONNECT_S = 0.1
SUCCESS_RADIUS_M = 0.05  # the success criterion: camera centre within 5 cm
UPRIGHT_TILT_RAD = 0.5  # landed tilted more than this (~30 deg) is a crash


@dataclass(frozen=True, slots=True)
class HarnessConfig:
    pilot: PilotConfig = field(default_factory=PilotConfig)
    max_time_s: float = 60.0
    control_rate_hz: float = 1.0 / 0.03  # the SDK's 30 ms AT command period
    # Where the controller believes the drone starts, relative to the truth (metres, world):
    # the "approximate marker position" error of the issue.
    position_error_m: tuple[float, float] = (0.0, 0.0)
    # Error of the compass-to-marker yaw offset given to the pilot (vision corrects it).
    yaw_offset_error_rad: float = 0.0
    # Decode + detect time on the ground station, added to the scenario's video latency.
    processing_latency_s: float = 0.03
    # The capture time the pilot is told is delivery minus this; None = the true latency.
    assumed_video_latency_s: float | None = None
    video: bool = True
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


@dataclass(frozen=True, slots=True)
class TrialResult:
    success: bool
    landed: bool
    failure: str | None  # None on success; "abort:<reason>", "missed", "timeout", "crash"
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
        }


@dataclass(slots=True)
class FaultStats:
    """Counts of the wire faults a trial saw (the fake drone's ``ServerStats`` names)."""

    navdata_lost: int = 0
    navdata_corrupted: int = 0
    navdata_duplicated: int = 0
    navdata_reordered: int = 0
    navdata_dropped_invalid: int = 0  # the client's drops: failed to parse
    navdata_dropped_old: int = 0  # the client's drops: sequence not newer
    video_frames_stalled: int = 0
    video_disconnects: int = 0
    video_bytes_corrupted: int = 0
    video_frames_skipped: int = 0  # the client's: not decodable before a connection's IDR

    def as_dict(self) -> dict[str, int]:
        return {name: getattr(self, name) for name in self.__slots__}


def _flip_byte(data: bytes, rng: np.random.Generator) -> bytes:
    buf = bytearray(data)
    buf[int(rng.integers(0, len(buf)))] ^= int(rng.integers(1, 256))
    return bytes(buf)


class _NavdataLink:
    """The fake drone's navdata faults (``FakeDrone._emit_navdata``), in virtual time."""

    def __init__(self, scenario: Scenario, stats: FaultStats) -> None:
        self.faults = NavdataFaults(scenario, scenario.rng("navdata"), stats)
        self._heap: list[tuple[float, int, bytes]] = []
        self._n = 0

    def send(self, now_s: float, packet: bytes) -> None:
        out, delay_s = self.faults.apply(packet)
        due = now_s + delay_s
        for datagram in out:
            self._n += 1
            heapq.heappush(self._heap, (due, self._n, datagram))

    def due(self, now_s: float) -> list[tuple[float, bytes]]:
        out = []
        while self._heap and self._heap[0][0] <= now_s + 1e-12:
            t, _, item = heapq.heappop(self._heap)
            out.append((t, item))
        return out


class _VideoLink:
    """The fake drone's video faults (``FakeDrone._video_stream``) and the client's
    reconnect, in virtual time. Frames stay in order (TCP)."""

    def __init__(self, scenario: Scenario, stats: FaultStats, extra_s: float) -> None:
        self.sc, self.stats, self.extra_s = scenario, stats, extra_s
        self.rng = scenario.rng("video")
        self.period_s = 1.0 / scenario.video_fps
        self.connection = 1
        self.connected = True
        self.reconnect_s = 0.0
        self.stall_until_s = -1.0
        self._queue: deque[tuple[float, float, int, bytes]] = deque()
        self._last_due_s = 0.0
        self._u = (1.0, 0.0)  # this frame's corruption and jitter draws

    def frame_due(self, now_s: float) -> bool:
        """Whether the drone sends a frame now (False: stalled or disconnected)."""
        sc = self.sc
        if not self.connected:
            if now_s < self.reconnect_s:
                return False  # the server's video loop is gone: nothing is drawn
            self.connected = True
            self.connection += 1
        u_stall, u_drop, u_corrupt, u_jitter = self.rng.random(4)
        self._u = (float(u_corrupt), float(u_jitter))
        if now_s < self.stall_until_s:
            self.stats.video_frames_stalled += 1
            return False
        if sc.video_stall_rate_hz > 0.0 and u_stall < sc.video_stall_rate_hz * self.period_s:
            self.stall_until_s = now_s + sc.video_stall_s
            self.stats.video_frames_stalled += 1
            return False
        if (
            sc.video_disconnect_rate_hz > 0.0
            and u_drop < sc.video_disconnect_rate_hz * self.period_s
        ):
            self.stats.video_disconnects += 1
            self.connected = False
            self.reconnect_s = now_s + VIDEO_RECONNECT_S
            self._queue.clear()  # in flight on the dropped connection: lost
            return False
        return True

    def send(self, now_s: float, data: bytes) -> None:
        """The encoded bytes of the frame :meth:`frame_due` allowed."""
        u_corrupt, u_jitter = self._u
        if data and u_corrupt < self.sc.video_corruption:
            data = _flip_byte(data, self.rng)
            self.stats.video_bytes_corrupted += 1
        delay = self.sc.video_latency_s + self.sc.video_jitter_s * u_jitter + self.extra_s
        due = max(self._last_due_s, now_s + delay)
        self._last_due_s = due
        self._queue.append((due, now_s, self.connection, data))

    def due(self, now_s: float) -> list[tuple[float, float, int, bytes]]:
        out = []
        while self._queue and self._queue[0][0] <= now_s + 1e-12:
            out.append(self._queue.popleft())
        return out


class _Channel:
    """A one-way link with latency, jitter and loss, ordered by arrival time."""

    def __init__(self, latency_s: float, jitter_s: float, loss: float, rng: np.random.Generator):
        self.latency_s, self.jitter_s, self.loss, self.rng = latency_s, jitter_s, loss, rng
        self._heap: list[tuple[float, int, Any]] = []
        self._n = 0
        self.lost = 0

    def send(self, now_s: float, item: Any, extra_s: float = 0.0) -> None:
        if self.loss > 0.0 and float(self.rng.random()) < self.loss:
            self.lost += 1
            return
        delay = self.latency_s + extra_s
        if self.jitter_s > 0.0:
            delay += self.jitter_s * float(self.rng.random())
        self._n += 1
        heapq.heappush(self._heap, (now_s + delay, self._n, item))

    def due(self, now_s: float) -> list[tuple[float, Any]]:
        out = []
        while self._heap and self._heap[0][0] <= now_s + 1e-12:
            t, _, item = heapq.heappop(self._heap)
            out.append((t, item))
        return out


def run_trial(scenario: Scenario, config: HarnessConfig | None = None) -> TrialResult:
    """Fly one landing of ``scenario`` (which should start airborne) in virtual time."""
    config = config or HarnessConfig()
    from ardrone_autoland.sim.render import Renderer, bottom_camera_rotation_world
    from ardrone_autoland.video import H264Decoder
    from ardrone_autoland.vision import CameraModel, MarkerDetector

    params = scenario.dynamics
    dt = 1.0 / scenario.physics_rate_hz
    rng_dyn = scenario.rng("dynamics")
    rng_sensors = scenario.rng("sensors")
    start = scenario.start_position()
    # Airborne like a drone that took off: with its per-flight trim error (the fake drone
    # does the same), which slicing's hover halts absorb and progressive commands do not.
    trim = dynamics.draw_trim_error(params, scenario.rng("trim"))
    truth = dynamics.SimState.hovering(start, scenario.start_yaw_rad, trim_error_rad=trim)
    sensor_state = sensors.SensorState()
    firmware = CommandState(com_watchdog_s=scenario.com_watchdog_s, params=params)
    seq = 1
    firmware.receive([(seq, at.Ref(takeoff=True))], 0.0)  # the drone is up: REF bit 9 set

    at_link = _Channel(
        scenario.at_latency_s, scenario.at_jitter_s, scenario.at_loss, scenario.rng("at")
    )
    faults = FaultStats()
    nav_link = _NavdataLink(scenario, faults)
    video_link = _VideoLink(scenario, faults, config.processing_latency_s)
    last_nav_seq: int | None = None

    camera = CameraModel.ardrone2_bottom()
    renderer = encoder = decoder = framer = detector = None
    if config.video:
        renderer = Renderer(camera, scenario.scene())
        encoder = PaveVideoSource(
            camera.width_px, camera.height_px, scenario.video_fps, scenario.video_gop
        )
        decoder = H264Decoder()
        framer = PaveFramer()
        detector = MarkerDetector(
            camera,
            marker_size_m=scenario.marker_size_m,
            dictionary=scenario.marker_dictionary,
            marker_id=scenario.marker_id,
            pad=scenario.pad(),  # the layout the scene renders, when it renders a pad
        )

    encoder_connection = rx_connection = 1
    need_idr = True

    pcfg = config.pilot
    guess = (start[0] + config.position_error_m[0], start[1] + config.position_error_m[1], start[2])
    yaw_offset = scenario.sensors.psi_offset_rad + config.yaw_offset_error_rad
    pilot: PilotState = initial_pilot(0.0, guess, pcfg, yaw_offset_rad=yaw_offset)

    nav_rate = (
        scenario.navdata_full_rate_hz if config.navdata_full else scenario.navdata_demo_rate_hz
    )
    mode = navdata_out.Mode.FULL if config.navdata_full else navdata_out.Mode.DEMO
    nav_period, frame_period, ctrl_period = (
        1.0 / nav_rate,
        1.0 / scenario.video_fps,
        1.0 / config.control_rate_hz,
    )
    next_nav = next_frame = next_ctrl = 0.0
    nav_seq = 0
    readings: list[Any] = []  # recent navdata readings, for the attitude at capture time
    trace: list[TraceSample] = []
    touchdown_s: float | None = None
    motors_off_altitude = 0.0
    steps = math.ceil(config.max_time_s / dt)
    command = Command(hover=True)
    assumed = config.assumed_video_latency_s
    phase_time: dict[str, float] = {}
    crossings = 0
    side = [0, 0]  # last side (-1, +1) of the centre per axis, 0 = unknown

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
        if config.video and now >= next_frame - 1e-12:
            next_frame += frame_period
            assert renderer is not None and encoder is not None
            if video_link.frame_due(now):
                if video_link.connection != encoder_connection:
                    # A new connection gets a fresh encoder: its first frame is an IDR.
                    encoder = PaveVideoSource(
                        camera.width_px, camera.height_px, scenario.video_fps, scenario.video_gop
                    )
                    encoder_connection = video_link.connection
                r_wc = bottom_camera_rotation_world(truth.yaw_rad, truth.theta_rad, truth.phi_rad)
                image = renderer.render(truth.position_m, r_wc)
                data = b"".join(encoder.encode(image, timestamp_ms=int(now * 1000)))
                video_link.send(now, data)

        # --- the ground station's side: receive, fuse, decide, send ------------------
        for t_arr, data in nav_link.due(now):
            # What the client's navdata channel does: drop what fails to parse, and
            # late or duplicated datagrams (sequence not newer, modulo 2**32).
            try:
                packet = nd.parse_navdata(data)
            except ProtocolError:
                faults.navdata_dropped_invalid += 1
                continue
            if last_nav_seq is not None and not 0 < (packet.sequence - last_nav_seq) % (1 << 32) < (
                1 << 31
            ):
                faults.navdata_dropped_old += 1
                continue
            last_nav_seq = packet.sequence
            reading_in = nav_reading_from_navdata(packet, t_arr)
            if reading_in is not None:
                pilot = observe_navdata(pilot, reading_in, pcfg)
                readings.append(reading_in)
                if len(readings) > 64:
                    del readings[:32]
        for t_arr, capture, connection, chunk in video_link.due(now):
            assert decoder is not None and detector is not None and framer is not None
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
                    capture_s = capture if assumed is None else t_arr - assumed
                    attitude = _attitude_at(readings, capture_s)
                    found = detector.detect(image, attitude_rad=attitude)
                    pilot = observe_marker(pilot, found[0] if found else None, capture_s, pcfg)
        if now >= next_ctrl - 1e-12:
            next_ctrl += ctrl_period
            command, pilot = tick(pilot, now, pcfg)
            phase_time[pilot.phase.value] = phase_time.get(pilot.phase.value, 0.0) + ctrl_period
            if pilot.phase is Phase.CENTER:
                for axis in (0, 1):
                    p = truth.position_m[axis]
                    now_side = 1 if p > 0.01 else -1 if p < -0.01 else 0
                    if now_side and side[axis] and now_side != side[axis]:
                        crossings += 1
                    if now_side:
                        side[axis] = now_side
            encoded = []
            for value in at_commands_for(command):
                seq += 1
                encoded.append(at.encode(value, seq))
            for datagram in at.pack(encoded):
                at_link.send(now, datagram)
            if config.record:
                est = estimate_at(pilot.estimator, now, pcfg.estimator)
                trace.append(
                    TraceSample(
                        now,
                        truth.position_m,
                        truth.velocity_m_s,
                        truth.yaw_rad,
                        est.position_m,
                        est.velocity_m_s,
                        est.yaw_rad,
                        pilot.phase.value,
                        command,
                    )
                )
        for t_arr, datagram in at_link.due(now):
            firmware.receive_datagram(datagram, t_arr)

        # --- physics ------------------------------------------------------------------
        was_on = truth.motors_on
        truth = dynamics.step(truth, firmware.motion(now), dt, params, rng_dyn)
        if was_on and not truth.motors_on:
            motors_off_altitude = truth.altitude_m
        if touchdown_s is None and truth.altitude_m <= 0.0:
            touchdown_s = truth.time_s
        if (pilot.done and truth.ctrl_state == nd.CtrlState.LANDED) or (
            touchdown_s is not None and not truth.motors_on and truth.altitude_m <= 0.0
        ):
            break

    result = _result(truth, pilot, touchdown_s, motors_off_altitude, tuple(trace))
    return replace(
        result, phase_time_s=phase_time, center_crossings=crossings, faults=faults.as_dict()
    )


def _attitude_at(readings: list[Any], t_s: float) -> tuple[float, float] | None:
    if not readings:
        return None
    best = min(readings[-16:], key=lambda r: abs(r.time_s - t_s))
    return camera_tilt_from_navdata(best.theta_rad, best.phi_rad)


def _result(
    truth: dynamics.SimState,
    pilot: PilotState,
    touchdown_s: float | None,
    motors_off_altitude_m: float,
    trace: tuple[TraceSample, ...],
) -> TrialResult:
    x, y, _ = truth.position_m
    error = math.hypot(x, y)
    landed = touchdown_s is not None and truth.altitude_m <= 0.0
    upright = max(abs(truth.theta_rad), abs(truth.phi_rad)) < UPRIGHT_TILT_RAD and (
        motors_off_altitude_m < 0.5
    )
    reason = pilot.controller.reason if pilot.phase is Phase.ABORT else None
    if not landed:
        failure: str | None = "timeout" if reason is None else f"abort:{reason}"
    elif reason is not None:
        failure = f"abort:{reason}"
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
        phase=pilot.phase.value,
        abort_reason=reason,
        frames=pilot.frames,
        frames_with_marker=pilot.frames_with_marker,
        trace=trace,
    )


def trial_scenario(
    base: Scenario,
    seed: int,
    *,
    max_offset_m: float = 1.0,
    height_range_m: tuple[float, float] = (1.0, 1.5),
    wind_m_s: float = 0.0,
) -> Scenario:
    """The bench's random start for trial ``seed``: up to ``max_offset_m`` from the marker,
    at a height in ``height_range_m``, with a random yaw and wind direction."""
    rng = np.random.default_rng(np.random.SeedSequence([seed, 0xBE7C4]))
    r = max_offset_m * math.sqrt(float(rng.random()))
    a = 2 * math.pi * float(rng.random())
    h = float(rng.uniform(*height_range_m))
    yaw = float(rng.uniform(-math.pi, math.pi))
    wind_dir = 2 * math.pi * float(rng.random())
    dyn = base.dynamics
    if wind_m_s > 0.0:
        dyn = replace(dyn, wind_m_s=(wind_m_s * math.cos(wind_dir), wind_m_s * math.sin(wind_dir)))
    return replace(
        base,
        seed=seed,
        start_position_m=(r * math.cos(a), r * math.sin(a), h),
        start_yaw_rad=yaw,
        start_airborne=True,
        start_altitude_m=h,
        marker_in_view=True,
        dynamics=dyn,
    )


def trial_position_error(seed: int, max_error_m: float = 0.3) -> tuple[float, float]:
    """The error of the approximate marker position given to the controller for ``seed``."""
    rng = np.random.default_rng(np.random.SeedSequence([seed, 0xE22]))
    r = max_error_m * math.sqrt(float(rng.random()))
    a = 2 * math.pi * float(rng.random())
    return r * math.cos(a), r * math.sin(a)
