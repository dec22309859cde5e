"""A fake AR.Drone 2.0 on real sockets: any AR.Drone 2.0 client can fly it.

:class:`FakeDrone` listens where the drone does (AT commands UDP 5556, navdata UDP 5554,
video TCP 5555, control TCP 5559; ephemeral ports in tests) and answers with the codecs of
:mod:`ardrone_autoland.protocol` run in reverse: ``at.decode`` on what arrives,
``build_navdata`` and ``build_pave`` for what leaves. It never imports the client's
transport: a fake built on the client's own adapters would share their bugs.

Inside, everything is the pure simulator: :class:`~.commands.CommandState` (the firmware's
AT rules), :func:`~.dynamics.step` at a fixed rate on the event loop, :func:`~.sensors.measure`
for navdata, the renderer and H.264 encoder in one worker thread (so the loop stays
responsive) for video. The faults of the :class:`~.scenario.Scenario` are applied on the
wire: latency, jitter, loss, duplication, reordering, corruption, video stalls and drops.

Time is the event loop's clock (``loop.time()``), never the wall clock, so the fake runs
under any loop, virtual-time ones included. Every random draw comes from per-channel
generators seeded by the scenario, so a run's fault pattern per packet repeats; the exact
interleaving of packets still depends on scheduling (use ``sim.harness`` for runs that
repeat bit for bit).
"""

from __future__ import annotations

import asyncio
import contextlib
import functools
import math
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, replace
from types import TracebackType
from typing import TYPE_CHECKING, Any

import structlog

from ardrone_autoland.protocol import at
from ardrone_autoland.protocol.navdata import CtrlState
from ardrone_autoland.sim import navdata_out
from ardrone_autoland.sim.commands import CommandState
from ardrone_autoland.sim.dynamics import (
    DynamicsParams,
    SimState,
    draw_trim_error,
    step,
)
from ardrone_autoland.sim.faults import AtFaults, FrameFate, NavdataFaults, VideoFaults
from ardrone_autoland.sim.render import bottom_camera_rotation_world, front_camera_rotation_world
from ardrone_autoland.sim.scenario import Scenario
from ardrone_autoland.sim.sensors import SensorState, measure

if TYPE_CHECKING:
    from ardrone_autoland.sim.video_out import RendererCache

log = structlog.get_logger(__name__)

CONTROL_PORT = 5559  # TCP: the config file after AT*CTRL=4 (SDK 2.0 guide, section 7.1.3)
MAX_CATCH_UP_STEPS = 40  # after a stall of the loop, simulate at most 0.2 s at once


@dataclass(frozen=True, slots=True)
class MarkerTruth:
    """Where a marker really is (world = the landing marker's frame, so it sits at 0)."""

    marker_id: int
    size_m: float
    position_m: tuple[float, float, float]
    yaw_rad: float
    dictionary: str


@dataclass(frozen=True, slots=True)
class Truth:
    """Ground truth for tests: the true drone state and the markers' poses."""

    state: SimState
    markers: tuple[MarkerTruth, ...]

    @property
    def time_s(self) -> float:
        return self.state.time_s

    @property
    def position_m(self) -> tuple[float, float, float]:
        return self.state.position_m

    @property
    def velocity_m_s(self) -> tuple[float, float, float]:
        return self.state.velocity_m_s

    @property
    def yaw_rad(self) -> float:
        return self.state.yaw_rad

    @property
    def ctrl_state(self) -> CtrlState:
        return self.state.ctrl_state

    @property
    def flying(self) -> bool:
        return self.state.is_flying

    @property
    def emergency(self) -> bool:
        return self.state.emergency

    @property
    def marker(self) -> MarkerTruth:
        return self.markers[0]


@dataclass(slots=True)
class FakeDroneStats:
    """Live counters (mutable on purpose: the server bumps them as packets pass)."""

    at_datagrams: int = 0
    at_lost: int = 0
    navdata_built: int = 0
    navdata_sent: int = 0
    navdata_lost: int = 0
    navdata_duplicated: int = 0
    navdata_reordered: int = 0
    navdata_corrupted: int = 0
    video_clients: int = 0
    video_refused: int = 0
    video_frames_sent: int = 0
    video_frames_stalled: int = 0
    video_frames_skipped: int = 0
    video_bytes_corrupted: int = 0
    video_disconnects: int = 0
    physics_steps: int = 0
    physics_steps_dropped: int = 0


def markers_of(scenario: Scenario) -> tuple[MarkerTruth, ...]:
    """Every marker of the scenario's scene (landing marker first, then its pad ring, then
    the decoy), read off the scene the camera renders so the two cannot disagree."""
    return tuple(
        MarkerTruth(
            m.marker_id, m.size_m, (m.center_m[0], m.center_m[1], 0.0), m.yaw_rad, m.dictionary
        )
        for m in scenario.scene().markers
    )


def initial_state(scenario: Scenario) -> SimState:
    position = scenario.start_position()
    if scenario.start_airborne:
        trim = draw_trim_error(scenario.dynamics, scenario.rng("trim"))
        return SimState.hovering(
            position,
            scenario.start_yaw_rad,
            battery_pct=scenario.start_battery_pct,
            trim_error_rad=trim,
        )
    battery_pct = scenario.start_battery_pct
    return SimState.initial(position, scenario.start_yaw_rad, battery_pct=battery_pct)


def camera_pose(state: SimState, bottom: bool) -> tuple[tuple[float, float, float], Any]:
    """Camera position and camera-to-world rotation: the camera is rigid to the body."""
    rotation = bottom_camera_rotation_world if bottom else front_camera_rotation_world
    return state.position_m, rotation(state.yaw_rad, state.theta_rad, state.phi_rad)


# Config keys that feed the flight model: key -> (params field, wire-to-SI factor).
_CONFIG_TO_PARAMS: dict[str, tuple[str, float]] = {
    "control:euler_angle_max": ("euler_angle_max_rad", 1.0),
    "control:altitude_max": ("altitude_max_m", 1e-3),
    "control:altitude_min": ("altitude_min_m", 1e-3),
    "control:control_vz_max": ("control_vz_max_m_s", 1e-3),
    "control:control_yaw": ("control_yaw_rad_s", 1.0),
}


def config_from_params(params: DynamicsParams) -> dict[str, str]:
    """The config-file values that describe ``params`` (so CTRL 4 reports the truth)."""
    out: dict[str, str] = {}
    for key, (name, factor) in _CONFIG_TO_PARAMS.items():
        value = getattr(params, name) / factor
        out[key] = str(round(value)) if factor != 1.0 else f"{value:.8g}"
    return out


def params_from_config(params: DynamicsParams, config: dict[str, str]) -> DynamicsParams:
    """``params`` updated with the config keys the client has set (bad values ignored)."""
    changes: dict[str, Any] = {}
    for key, (name, factor) in _CONFIG_TO_PARAMS.items():
        text = config.get(key)
        if text is None:
            continue
        try:
            value = float(text) * factor
        except ValueError:
            continue
        if math.isfinite(value) and value > 0.0 and value != getattr(params, name):
            changes[name] = value
    return replace(params, **changes) if changes else params


class _AtProtocol(asyncio.DatagramProtocol):
    def __init__(self, drone: FakeDrone) -> None:
        self._drone = drone

    def datagram_received(self, data: bytes, addr: tuple[str | Any, int]) -> None:
        self._drone._at_datagram(data)


class _NavdataProtocol(asyncio.DatagramProtocol):
    def __init__(self, drone: FakeDrone) -> None:
        self._drone = drone

    def datagram_received(self, data: bytes, addr: tuple[str | Any, int]) -> None:
        # Any datagram subscribes its sender (clients send 01 00 00 00); the firmware
        # streams to the last address that asked.
        self._drone._navdata_subscribe((addr[0], addr[1]))


class FakeDrone:
    """The fake AR.Drone 2.0 server. ``async with FakeDrone() as drone:`` then read ports.

    After entry, ``at_port``, ``navdata_port``, ``video_port`` and ``control_port`` hold the
    bound ports (0 asks for ephemeral ones). ``truth`` is the ground truth, ``stats`` the
    counters, ``config`` the drone's config store.
    """

    def __init__(
        self,
        host: str = "127.0.0.1",
        at_port: int = 0,
        navdata_port: int = 0,
        video_port: int = 0,
        scenario: Scenario | None = None,
        *,
        control_port: int = 0,
    ) -> None:
        self.host = host
        self.at_port = at_port
        self.navdata_port = navdata_port
        self.video_port = video_port
        self.control_port = control_port
        self.scenario = scenario if scenario is not None else Scenario()
        self.stats = FakeDroneStats()
        self.params = self.scenario.dynamics
        self.commands = CommandState(
            com_watchdog_s=self.scenario.com_watchdog_s, params=self.params
        )
        self.commands.config.update(config_from_params(self.params))
        self._state = initial_state(self.scenario)
        self._markers = markers_of(self.scenario)
        self._sensor_state = SensorState()
        self._rng_dynamics = self.scenario.rng("dynamics")
        self._rng_sensors = self.scenario.rng("sensors")
        self._at_faults = AtFaults(self.scenario, self.scenario.rng("at"), self.stats)
        self._navdata_faults = NavdataFaults(
            self.scenario, self.scenario.rng("navdata"), self.stats
        )
        self._video_faults = VideoFaults(self.scenario, self.scenario.rng("video"), self.stats)
        self._loop: asyncio.AbstractEventLoop | None = None
        self._t0 = 0.0
        self._tasks: set[asyncio.Task[None]] = set()
        self._transports: list[asyncio.BaseTransport] = []
        self._servers: list[asyncio.base_events.Server] = []
        self._navdata_transport: asyncio.DatagramTransport | None = None
        self._navdata_addr: tuple[str, int] | None = None
        self._navdata_sequence = 0
        self._video_writer: asyncio.StreamWriter | None = None
        self._control_writers: set[asyncio.StreamWriter] = set()
        self._config_requests_served = 0
        self._executor: ThreadPoolExecutor | None = None
        # Built on the first video connection (in the worker thread), kept for the next.
        self._renderers: RendererCache | None = None

    # --- lifecycle ---------------------------------------------------------------------

    async def __aenter__(self) -> FakeDrone:
        loop = asyncio.get_running_loop()
        self._loop = loop
        self._t0 = loop.time()
        self._state = replace(self._state, time_s=0.0, state_since_s=0.0)
        if self.scenario.start_airborne:
            self.commands.assume_flying(0.0)
        self._executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix="fake-drone-video")
        try:
            at_transport, _ = await loop.create_datagram_endpoint(
                lambda: _AtProtocol(self), local_addr=(self.host, self.at_port)
            )
            self._transports.append(at_transport)
            self.at_port = at_transport.get_extra_info("sockname")[1]
            nav_transport, _ = await loop.create_datagram_endpoint(
                lambda: _NavdataProtocol(self), local_addr=(self.host, self.navdata_port)
            )
            self._transports.append(nav_transport)
            self._navdata_transport = nav_transport
            self.navdata_port = nav_transport.get_extra_info("sockname")[1]
            video_server = await asyncio.start_server(
                self._video_client, self.host, self.video_port, reuse_address=True
            )
            self._servers.append(video_server)
            self.video_port = video_server.sockets[0].getsockname()[1]
            control_server = await asyncio.start_server(
                self._control_client, self.host, self.control_port, reuse_address=True
            )
            self._servers.append(control_server)
            self.control_port = control_server.sockets[0].getsockname()[1]
        except BaseException:
            await self._close()
            raise
        self._spawn(self._physics_loop())
        self._spawn(self._navdata_loop())
        log.info(
            "fake_drone_ready",
            host=self.host,
            at_port=self.at_port,
            navdata_port=self.navdata_port,
            video_port=self.video_port,
            control_port=self.control_port,
            seed=self.scenario.seed,
        )
        return self

    async def __aexit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        await self._close()

    async def _close(self) -> None:
        tasks = list(self._tasks)
        for task in tasks:
            task.cancel()
        for task in tasks:
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await task
        self._tasks.clear()
        self._drop_video("server closing")
        for writer in list(self._control_writers):
            writer.close()
        self._control_writers.clear()
        for server in self._servers:
            server.close()
        for server in self._servers:
            with contextlib.suppress(Exception):
                await asyncio.wait_for(server.wait_closed(), 1.0)
        self._servers.clear()
        for transport in self._transports:
            transport.close()
        self._transports.clear()
        if self._executor is not None:
            self._executor.shutdown(wait=True, cancel_futures=True)
            self._executor = None

    def _spawn(self, coro: Any) -> asyncio.Task[None]:
        task: asyncio.Task[None] = asyncio.ensure_future(coro)
        self._tasks.add(task)
        task.add_done_callback(self._task_done)
        return task

    def _task_done(self, task: asyncio.Task[None]) -> None:
        self._tasks.discard(task)
        if not task.cancelled() and task.exception() is not None:
            log.error("fake_drone_task_failed", error=repr(task.exception()))

    # --- public views ------------------------------------------------------------------

    @property
    def truth(self) -> Truth:
        return Truth(self._state, self._markers)

    @property
    def config(self) -> dict[str, str]:
        return dict(self.commands.config)

    @property
    def navdata_subscriber(self) -> tuple[str, int] | None:
        return self._navdata_addr

    @property
    def video_connected(self) -> bool:
        return self._video_writer is not None

    def now_s(self) -> float:
        """Seconds since the server started, on the loop's clock."""
        assert self._loop is not None, "FakeDrone is not running"
        return self._loop.time() - self._t0

    # --- AT ----------------------------------------------------------------------------

    def _at_datagram(self, data: bytes) -> None:
        self.stats.at_datagrams += 1
        delay_s = self._at_faults.apply()
        if delay_s is None:
            return
        if delay_s > 0.0 and self._loop is not None:
            self._loop.call_later(delay_s, self._handle_at, data)
        else:
            self._handle_at(data)

    def _handle_at(self, data: bytes) -> None:
        commands = self.commands
        accepted = commands.receive_datagram(data, self.now_s())
        if any(isinstance(c, at.Config) for c in accepted):
            self.params = params_from_config(self.params, commands.config)
            commands.params = self.params
        if commands.config_requests > self._config_requests_served:
            self._config_requests_served = commands.config_requests
            self._send_config_file()

    # --- physics -----------------------------------------------------------------------

    async def _physics_loop(self) -> None:
        assert self._loop is not None
        loop = self._loop
        dt_s = 1.0 / self.scenario.physics_rate_hz
        next_s = self.now_s()
        while True:
            now_s = loop.time() - self._t0
            steps = 0
            while next_s <= now_s and steps < MAX_CATCH_UP_STEPS:
                self._step(dt_s, next_s)
                next_s += dt_s
                steps += 1
            if next_s <= now_s:
                # The loop was blocked: skip the lost time instead of spiralling behind.
                dropped = int((now_s - next_s) / dt_s) + 1
                self.stats.physics_steps_dropped += dropped
                next_s += dropped * dt_s
            await asyncio.sleep(max(0.0, next_s - (loop.time() - self._t0)))

    def _step(self, dt_s: float, now_s: float) -> None:
        was_emergency = self._state.emergency
        was_up = self._state.altitude_m > 0.0
        command = self.commands.motion(now_s)
        self._state = step(self._state, command, dt_s, self.params, self._rng_dynamics)
        self.stats.physics_steps += 1
        if self._state.emergency and not was_emergency:
            # The real drone drops its video connection when the motors are cut.
            self._drop_video("emergency")
        if was_up and self._state.altitude_m <= 0.0:
            # The ground truth of a landing, for whoever flies `autoland sim` from outside.
            x, y, _ = self._state.position_m
            mx, my, _ = self.truth.marker.position_m
            log.info(
                "sim_touchdown",
                x_m=round(x, 4),
                y_m=round(y, 4),
                marker_distance_m=round(math.hypot(x - mx, y - my), 4),
                time_s=round(now_s, 3),
            )

    # --- navdata -----------------------------------------------------------------------

    def _navdata_subscribe(self, addr: tuple[str, int]) -> None:
        if addr != self._navdata_addr:
            log.info("navdata_subscribed", host=addr[0], port=addr[1])
        self._navdata_addr = addr

    def state_bits(self) -> int:
        """The 32 drone state bits navdata carries now."""
        now_s = self.now_s()
        return navdata_out.state_bits(
            self._state,
            self.commands,
            now_s,
            video_connected=self._video_writer is not None,
        )

    def build_navdata_packet(self) -> bytes:
        """The next navdata datagram (advances the sequence number and sensor errors)."""
        reading, self._sensor_state = measure(
            self._state, self._sensor_state, self.scenario.sensors, self._rng_sensors
        )
        self._navdata_sequence += 1
        mode = navdata_out.mode(self.commands)
        self.stats.navdata_built += 1
        return navdata_out.packet(
            reading,
            state_bits=self.state_bits(),
            sequence=self._navdata_sequence,
            mode=mode,
            time_s=self.now_s(),
            num_frames=self.stats.video_frames_sent,
        )

    async def _navdata_loop(self) -> None:
        assert self._loop is not None
        loop = self._loop
        next_s = loop.time()
        while True:
            mode = navdata_out.mode(self.commands)
            rate_hz = (
                self.scenario.navdata_full_rate_hz
                if mode is navdata_out.Mode.FULL
                else self.scenario.navdata_demo_rate_hz
            )
            if self._navdata_addr is not None:
                self._emit_navdata(self.build_navdata_packet())
            next_s += 1.0 / rate_hz
            now = loop.time()
            if next_s < now - 0.5:
                next_s = now  # long stall of the loop: do not burst to catch up
            await asyncio.sleep(max(0.0, next_s - now))

    def _emit_navdata(self, packet: bytes) -> None:
        out, delay_s = self._navdata_faults.apply(packet)
        for datagram in out:
            if delay_s > 0.0 and self._loop is not None:
                self._loop.call_later(delay_s, self._send_navdata, datagram)
            else:
                self._send_navdata(datagram)

    def _send_navdata(self, datagram: bytes) -> None:
        transport, addr = self._navdata_transport, self._navdata_addr
        if transport is None or addr is None or transport.is_closing():
            return
        transport.sendto(datagram, addr)
        self.stats.navdata_sent += 1

    # --- video -------------------------------------------------------------------------

    async def _video_client(
        self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter
    ) -> None:
        if self._video_writer is not None or self._state.emergency:
            # One video client at a time, as the real drone: the second one is closed.
            self.stats.video_refused += 1
            log.info("video_client_refused", peer=str(writer.get_extra_info("peername")))
            writer.close()
            return
        self._video_writer = writer
        self.stats.video_clients += 1
        log.info("video_client_connected", peer=str(writer.get_extra_info("peername")))
        task = self._spawn(self._video_stream(reader, writer))
        with contextlib.suppress(asyncio.CancelledError):
            await task

    def _drop_video(self, reason: str) -> None:
        writer = self._video_writer
        if writer is None:
            return
        self._video_writer = None
        log.info("video_client_dropped", reason=reason)
        writer.close()

    async def _video_stream(
        self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter
    ) -> None:
        assert self._loop is not None and self._executor is not None
        loop = self._loop
        sc = self.scenario
        faults = self._video_faults
        # The client may send bytes (some send 01 00 00 00); read them so EOF is seen.
        drain_task = self._spawn(_drain(reader))
        frame_period_s = 1.0 / sc.video_fps
        last_due_s = 0.0
        try:
            # Imported here: the encoder (PyAV) is only needed once a client connects.
            from ardrone_autoland.sim.video_out import RendererCache, VideoPipeline

            if self._renderers is None:
                self._renderers = RendererCache.for_scenario(sc)
            pipeline = await loop.run_in_executor(
                self._executor, functools.partial(VideoPipeline, sc, renderers=self._renderers)
            )
            next_s = loop.time()
            while self._video_writer is writer and not drain_task.done():
                stalled = faults.stall_until_s
                fate = faults.next_frame(loop.time())
                if fate is FrameFate.STALLED:
                    if faults.stall_until_s != stalled:
                        log.info("video_stall", duration_s=sc.video_stall_s)
                elif fate is FrameFate.DISCONNECT:
                    self._drop_video("fault: disconnect")
                    break
                else:
                    bottom = self.commands.bottom_camera
                    state = self._state  # the pose at this instant, rendered off the loop
                    position_m, r_world_cam = camera_pose(state, bottom)
                    data = await loop.run_in_executor(
                        self._executor,
                        pipeline.frame,
                        position_m,
                        r_world_cam,
                        bottom,
                        int(self.now_s() * 1000.0),
                        state.velocity_m_s,
                        state.yaw_rate_rad_s,
                    )
                    if self._video_writer is not writer:
                        break
                    data = faults.corrupt(data)
                    delay_s = faults.delay_s()
                    if delay_s > 0.0:
                        # TCP keeps order: a frame never overtakes the one before it.
                        due_s = max(last_due_s, loop.time() + delay_s)
                        last_due_s = due_s
                        loop.call_at(due_s, _write, writer, data)
                    else:
                        writer.write(data)
                    self.stats.video_frames_sent += 1
                    if writer.transport.get_write_buffer_size() > 1_000_000:
                        # A client that does not read: wait for it rather than buffer.
                        await writer.drain()
                next_s += frame_period_s
                now = loop.time()
                if next_s < now:
                    skipped = int((now - next_s) / frame_period_s)
                    self.stats.video_frames_skipped += skipped
                    next_s += (skipped + 1) * frame_period_s
                await asyncio.sleep(max(0.0, next_s - now))
        except (ConnectionError, OSError) as exc:
            log.info("video_client_gone", error=repr(exc))
        finally:
            drain_task.cancel()
            if self._video_writer is writer:
                self._drop_video("client gone")
            else:
                writer.close()

    # --- control port (config file) ----------------------------------------------------

    async def _control_client(
        self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter
    ) -> None:
        self._control_writers.add(writer)
        try:
            await _drain(reader)
        finally:
            self._control_writers.discard(writer)
            writer.close()

    def _send_config_file(self) -> None:
        text = self.commands.config_file().encode()
        for writer in list(self._control_writers):
            if not writer.is_closing():
                writer.write(text)
        log.debug("config_file_sent", clients=len(self._control_writers), size_bytes=len(text))


async def _drain(reader: asyncio.StreamReader) -> None:
    with contextlib.suppress(ConnectionError, OSError):
        while await reader.read(4096):
            pass


def _write(writer: asyncio.StreamWriter, data: bytes) -> None:
    if not writer.is_closing():
        writer.write(data)
