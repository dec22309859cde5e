"""`Drone`: the async client of one AR.Drone 2.0, owning its three channels.

    async with Drone("192.168.1.1") as drone:
        drone.takeoff()
        async for sample in drone.navdata():
            ...

Entering connects: it starts navdata (resending the start request until packets arrive;
`LinkLostError` if none come within `connect_timeout_s`), sets up this client's
multiconfig session (a drone keeps the session of the previous client until it reboots),
takes the drone out of bootstrap mode by setting ``general:navdata_demo``, and starts the
video channel. Leaving the block for any reason (exception, cancellation, Ctrl-C) sends
land while the drone is airborne, then stops every task and closes every socket.

REF's take-off bit means "stay flying", and a drone that rebooted takes it as "take off".
So the client withdraws the bit by itself whenever the drone it flew may be gone: a reboot
(navdata starting again from boot), the navdata link lost, the AT port unreachable (the
drone program stopped), or navdata showing the drone landed with no land asked for. Only
`takeoff()` sets it again, and after a reboot `takeoff()` raises `DroneRebootedError`, as
every navdata stream does once.

Commands are plain methods that send at once (the AT keepalive repeats the current REF and
PCMD every 30 ms); `configure` and `use_camera` are coroutines because they wait for the
drone to acknowledge.
"""

from __future__ import annotations

import asyncio
import math
import secrets
import socket
import zlib
from collections.abc import Callable
from dataclasses import dataclass
from types import TracebackType
from typing import Literal

import structlog

from ardrone_autoland.clock import monotonic_s
from ardrone_autoland.errors import (
    CommandRefusedError,
    ConfigHandshakeError,
    DroneRebootedError,
    LinkLostError,
)
from ardrone_autoland.protocol import at as at_codec
from ardrone_autoland.protocol.navdata import CtrlState, DroneState
from ardrone_autoland.transport.at import AtChannel
from ardrone_autoland.transport.navdata import NavdataChannel, NavdataSample, NavdataStream
from ardrone_autoland.transport.streams import LatestStream
from ardrone_autoland.transport.video import VideoChannel, VideoFrame

log = structlog.get_logger(__name__)

__all__ = ["Drone", "DroneStats", "NavdataSample", "VideoFrame"]

# video:video_channel on the 2.0 firmware: 0 = horizontal (front) camera, 1 = vertical
# (bottom) camera (ZAP_CHANNEL_HORI / ZAP_CHANNEL_VERT; the 1.0's picture-in-picture
# values 2 and 3 are gone on the 2.0).
CAMERA_CHANNELS: dict[str, str] = {"front": "0", "bottom": "1"}

_ON_GROUND_CTRL = frozenset({CtrlState.DEFAULT, CtrlState.INIT, CtrlState.LANDED})
# A motor cut this close to the ground is the touchdown of a landing (the paper cuts the
# motors below 20 cm), not an emergency in the air: it is logged as the expected event.
_TOUCHDOWN_CUT_MAX_ALTITUDE_M = 0.3

_APPLICATION_NAME = "ardrone_autoland"
_PROFILE_NAME = "ardrone_autoland_pilot"


_Predicate = Callable[[NavdataSample], bool]


def _crc_id(name: str) -> str:
    # The SDK derives application and profile ids as 8 hex digits from a CRC of a name.
    return f"{zlib.crc32(name.encode()):08x}"


@dataclass(frozen=True, slots=True)
class DroneStats:
    """A snapshot of the channel counters."""

    at_datagrams_sent: int
    at_commands_sent: int
    at_keepalives_sent: int
    at_sequence: int
    comwdg_sent: int
    navdata_received: int
    navdata_dropped_old: int
    navdata_dropped_foreign: int
    navdata_dropped_invalid: int
    navdata_start_requests: int
    navdata_link_lost: int
    video_connections: int
    video_connect_failures: int
    video_frames_received: int
    video_frames_decoded: int
    video_frames_skipped: int
    video_frames_dropped: int
    video_pave_resyncs: int
    navdata_dropped_jump: int = 0
    navdata_dropped_unconfirmed: int = 0
    navdata_sequence_restarts: int = 0
    navdata_reboots: int = 0
    takeoff_withdrawn: int = 0

    @property
    def navdata_dropped(self) -> int:
        return (
            self.navdata_dropped_old
            + self.navdata_dropped_foreign
            + self.navdata_dropped_invalid
            + self.navdata_dropped_jump
            + self.navdata_dropped_unconfirmed
        )


def _clamp_unit(name: str, value: float) -> float:
    value = float(value)
    if math.isnan(value):
        raise ValueError(f"{name} is NaN")
    return min(1.0, max(-1.0, value))


class Drone:
    """Async client of one AR.Drone 2.0 (see the module docstring).

    Parameters beyond the ports: `navdata_timeout_s` (silence after which the navdata
    stream raises `LinkLostError`), `keepalive_period_s` (AT keepalive, <= 30 ms keeps the
    drone's 2 s watchdog far away), `navdata_demo` (True: demo navdata at 15 Hz, False: all
    options at 200 Hz, None: leave the drone as it is), `video` (start the video channel on
    entry; `frames()` starts it anyway), `video_gray`, `config_timeout_s` (per handshake),
    `pcmd_hold_s` (a move() not renewed within this falls back to hover; None: never),
    `session_id` / `profile_id` / `application_id` (8 hex digits; a random session by
    default), `local_host` (address to bind the navdata socket), `navdata_source_port`
    (the port the drone's navdata comes from; None: `navdata_port`, as the firmware answers
    from 5554; datagrams from any other port are dropped).
    """

    def __init__(
        self,
        host: str = "192.168.1.1",
        *,
        at_port: int = at_codec.AT_PORT,
        navdata_port: int = at_codec.NAVDATA_PORT,
        video_port: int = at_codec.VIDEO_PORT,
        navdata_timeout_s: float = 1.0,
        keepalive_period_s: float = 0.03,
        navdata_resend_s: float = 0.25,
        connect_timeout_s: float = 5.0,
        config_timeout_s: float = 2.0,
        config_resend_s: float = 0.25,
        navdata_demo: bool | None = True,
        video: bool = True,
        video_gray: bool = False,
        video_reconnect_min_s: float = 0.1,
        video_reconnect_max_s: float = 2.0,
        pcmd_hold_s: float | None = 1.0,
        land_repeats: int = 5,
        session_id: str | None = None,
        profile_id: str | None = None,
        application_id: str | None = None,
        local_host: str = "0.0.0.0",
        navdata_source_port: int | None = None,
    ) -> None:
        self.host = host
        self._navdata_source_port = navdata_source_port
        self._ports = (at_port, navdata_port, video_port)
        self._navdata_timeout_s = navdata_timeout_s
        self._keepalive_period_s = keepalive_period_s
        self._navdata_resend_s = navdata_resend_s
        self._connect_timeout_s = connect_timeout_s
        self._config_timeout_s = config_timeout_s
        self._config_resend_s = config_resend_s
        self._navdata_demo = navdata_demo
        self._video_enabled = video
        self._video_gray = video_gray
        self._video_reconnect = (video_reconnect_min_s, video_reconnect_max_s)
        self._pcmd_hold_s = pcmd_hold_s
        self._land_repeats = max(1, land_repeats)
        self.session_id = session_id or secrets.token_hex(4)
        self.profile_id = profile_id or _crc_id(_PROFILE_NAME)
        self.application_id = application_id or _crc_id(_APPLICATION_NAME)
        for name, value in (
            ("session_id", self.session_id),
            ("profile_id", self.profile_id),
            ("application_id", self.application_id),
        ):
            if len(value) != 8 or any(c not in "0123456789abcdefABCDEF" for c in value):
                raise ValueError(f"{name} must be 8 hex digits, got {value!r}")
        self._local_host = local_host
        self._at: AtChannel | None = None
        self._nav: NavdataChannel | None = None
        self._video: VideoChannel | None = None
        self._config_lock = asyncio.Lock()
        self._ids_ready = False
        self._comwdg_sent = 0
        self._last_comwdg_s = -math.inf
        # Whether navdata showed the drone flying since the last takeoff() (or connect).
        self._seen_flying = False
        self._rebooted: str | None = None
        self._takeoff_withdrawn = 0

    # -- lifecycle -------------------------------------------------------------------------

    async def __aenter__(self) -> Drone:
        try:
            await self._connect()
        except BaseException:
            await self._close(land=False)
            raise
        return self

    async def _connect(self) -> None:
        at_port, navdata_port, video_port = self._ports
        ip = await self._resolve(self.host)
        self._at = AtChannel(
            ip, at_port, keepalive_period_s=self._keepalive_period_s, pcmd_hold_s=self._pcmd_hold_s
        )
        self._nav = NavdataChannel(
            ip,
            navdata_port,
            local_host=self._local_host,
            timeout_s=self._navdata_timeout_s,
            resend_s=self._navdata_resend_s,
            source_port=self._navdata_source_port,
        )
        self._nav.add_listener(self._on_navdata)
        self._nav.add_reboot_listener(self._on_reboot)
        self._nav.add_link_lost_listener(self._on_link_lost)
        self._at.error_listeners.append(self._on_at_error)
        self._video = VideoChannel(
            ip,
            video_port,
            gray=self._video_gray,
            reconnect_min_s=self._video_reconnect[0],
            reconnect_max_s=self._video_reconnect[1],
        )
        # The keepalive repeats REF; it waits for the first navdata so that a drone which
        # is already flying gets the take-off bit, not a land that starts it descending.
        await self._at.start(keepalive=False)
        await self._nav.start()
        first = await self._nav.wait_first(self._connect_timeout_s)
        self._seen_flying = bool(first.state & DroneState.FLYING)
        self._at.set_fly(self._seen_flying)
        self._at.start_keepalive()
        log.info(
            "drone_connected",
            host=self.host,
            bootstrap=bool(first.state & DroneState.NAVDATA_BOOTSTRAP),
            state=int(first.state),
        )
        if self._navdata_demo is not None:
            # Also the way out of bootstrap mode, where the drone sends headers only.
            await self.configure("general:navdata_demo", "TRUE" if self._navdata_demo else "FALSE")
        if self._video_enabled:
            self._video.start()

    @staticmethod
    async def _resolve(host: str) -> str:
        # Datagrams are matched against the drone's address, so compare numeric IPs.
        try:
            infos = await asyncio.get_running_loop().getaddrinfo(
                host, None, family=socket.AF_INET, type=socket.SOCK_DGRAM
            )
        except OSError as exc:
            raise LinkLostError(f"cannot resolve {host!r}: {exc}") from exc
        if not infos:
            raise LinkLostError(f"cannot resolve {host!r}")
        return str(infos[0][4][0])

    async def __aexit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if exc is not None and not isinstance(exc, asyncio.CancelledError | Exception):
            log.warning("drone_exit_interrupted", error=type(exc).__name__)
        await self._close(land=True)

    async def _close(self, *, land: bool) -> None:
        cancelled = False
        try:
            if land and self._at is not None and self.airborne:
                try:
                    await self._land_burst()
                except asyncio.CancelledError:
                    # Cancelled again while landing: finish the burst without waiting, still
                    # close everything, then let the cancellation through.
                    cancelled = True
                    for _ in range(self._land_repeats):
                        self._at.send(at_codec.LAND, at_codec.HOVER)
        finally:
            for channel in (self._video, self._nav, self._at):
                if channel is None:
                    continue
                try:
                    await channel.close()
                except asyncio.CancelledError:
                    cancelled = True
                    await channel.close()
        if cancelled:
            raise asyncio.CancelledError

    async def _land_burst(self) -> None:
        assert self._at is not None
        log.info("drone_landing_on_exit", repeats=self._land_repeats)
        self._at.clear_emergency()
        self._at.set_pcmd(at_codec.HOVER)
        # REF without the take-off bit, a few times spread over ~100 ms, because one UDP
        # datagram may be lost; the keepalive sends it too while we wait.
        self._at.set_fly(False)
        for i in range(self._land_repeats):
            self._at.send(at_codec.LAND, at_codec.HOVER)
            if i + 1 < self._land_repeats:
                await asyncio.sleep(self._keepalive_period_s)

    # -- state -----------------------------------------------------------------------------

    def _channels(self) -> tuple[AtChannel, NavdataChannel, VideoChannel]:
        if self._at is None or self._nav is None or self._video is None:
            raise RuntimeError("use Drone inside 'async with'")
        return self._at, self._nav, self._video

    @property
    def navdata_latest(self) -> NavdataSample | None:
        """The newest accepted navdata packet, or None before the first."""
        return None if self._nav is None else self._nav.latest.value

    @property
    def flying(self) -> bool:
        """Whether the newest navdata says the drone is flying (state bit 0)."""
        sample = self.navdata_latest
        return sample is not None and bool(sample.state & DroneState.FLYING)

    @property
    def airborne(self) -> bool:
        """Flying by navdata, or told to take off and not told to land since."""
        return self.flying or (self._at is not None and self._at.fly)

    @property
    def rebooted(self) -> str | None:
        """Why the client believes the drone rebooted under it, or None."""
        return self._rebooted

    @property
    def stats(self) -> DroneStats:
        at_stats = self._at.stats if self._at is not None else None
        nav = self._nav.stats if self._nav is not None else None
        vid = self._video.stats if self._video is not None else None
        return DroneStats(
            at_datagrams_sent=at_stats.datagrams_sent if at_stats else 0,
            at_commands_sent=at_stats.commands_sent if at_stats else 0,
            at_keepalives_sent=at_stats.keepalives_sent if at_stats else 0,
            at_sequence=self._at.sequence if self._at is not None else 0,
            comwdg_sent=self._comwdg_sent,
            navdata_received=nav.received if nav else 0,
            navdata_dropped_old=nav.dropped_old if nav else 0,
            navdata_dropped_foreign=nav.dropped_foreign if nav else 0,
            navdata_dropped_invalid=nav.dropped_invalid if nav else 0,
            navdata_start_requests=nav.start_requests if nav else 0,
            navdata_link_lost=nav.link_lost if nav else 0,
            video_connections=vid.connections if vid else 0,
            video_connect_failures=vid.connect_failures if vid else 0,
            video_frames_received=vid.frames_received if vid else 0,
            video_frames_decoded=vid.frames_decoded if vid else 0,
            video_frames_skipped=vid.frames_skipped if vid else 0,
            video_frames_dropped=vid.frames_dropped if vid else 0,
            video_pave_resyncs=vid.pave_resyncs if vid else 0,
            navdata_dropped_jump=nav.dropped_jump if nav else 0,
            navdata_dropped_unconfirmed=nav.dropped_unconfirmed if nav else 0,
            navdata_sequence_restarts=nav.sequence_restarts if nav else 0,
            navdata_reboots=nav.reboots if nav else 0,
            takeoff_withdrawn=self._takeoff_withdrawn,
        )

    def _withdraw_takeoff(self, reason: str) -> None:
        at = self._at
        if at is None or not at.fly:
            return
        self._takeoff_withdrawn += 1
        at.set_pcmd(at_codec.HOVER)
        at.set_fly(False)
        log.warning("takeoff_withdrawn", reason=reason)

    def _on_reboot(self, reason: str) -> None:
        self._rebooted = reason
        self._seen_flying = False
        self._withdraw_takeoff(f"the drone rebooted ({reason})")

    def _on_link_lost(self, reason: str) -> None:
        # Whatever answers after a silence may be a drone that rebooted on the ground; the
        # take-off bit would make it take off. A drone still flying and still hearing us
        # lands, which is what a lost link calls for anyway.
        self._withdraw_takeoff(f"navdata link lost ({reason})")

    def _on_at_error(self, exc: Exception) -> None:
        if isinstance(exc, ConnectionRefusedError):
            # ICMP port unreachable: nothing listens on the AT port, so the drone program
            # that flew is not running; the next one to listen is a new boot.
            self._withdraw_takeoff("the drone's AT port is unreachable (its program stopped)")

    def _on_navdata(self, sample: NavdataSample) -> None:
        at = self._at
        if at is None:
            return
        state = sample.state
        if state & DroneState.FLYING:
            self._seen_flying = True
        elif self._seen_flying and at.fly:
            # Landed with the take-off bit still set and no land asked for: the drone's
            # own cut-out or landing, or a reboot. Setting the bit again would be a
            # take-off nobody asked for (the channel confirmed this on two packets).
            self._seen_flying = False
            self._withdraw_takeoff("the drone reports landed without a land command")
        if (
            state & DroneState.COM_WATCHDOG
            and not state & DroneState.NAVDATA_BOOTSTRAP
            and sample.received_s - self._last_comwdg_s >= 0.05
        ):
            # The drone's com watchdog fired (no valid AT for a while); COMWDG resets it.
            # Not in bootstrap mode, as in the SDK's navdata client (ardrone_navdata_client.c
            # acknowledges only outside bootstrap). Once per 50 ms is plenty even at 200 Hz.
            self._last_comwdg_s = sample.received_s
            self._comwdg_sent += 1
            at.send(at_codec.Comwdg())
            log.info("comwdg_sent", sequence=sample.navdata.sequence)
        # The drone took a held toggle: the bit is no longer held, or it would toggle back.
        at.emergency_seen(bool(state & DroneState.EMERGENCY))

    # -- streams ---------------------------------------------------------------------------

    def navdata(self) -> NavdataStream:
        """A new stream of navdata samples (newest each read; `LinkLostError` on silence)."""
        _, nav, _ = self._channels()
        return nav.stream()

    def frames(self) -> LatestStream[VideoFrame]:
        """A new stream of decoded video frames (newest each read). Starts video if off."""
        _, _, video = self._channels()
        if not video.started:
            video.start()
        return video.stream()

    # -- commands --------------------------------------------------------------------------

    def takeoff(self) -> None:
        """Set the REF take-off bit (and keep it set: it is also "stay flying").

        Raises `DroneRebootedError` after the drone rebooted under this client: connect
        again (the drone lost its configuration) and decide again.
        """
        at, _, _ = self._channels()
        if self._rebooted is not None:
            raise DroneRebootedError(
                f"takeoff() refused: the drone rebooted ({self._rebooted}); connect again"
            )
        self._seen_flying = False
        sample = self.navdata_latest
        if sample is not None and sample.state & DroneState.EMERGENCY:
            log.warning("takeoff_in_emergency", hint="emergency() toggles the emergency state")
        at.clear_emergency()
        at.set_pcmd(at_codec.HOVER)
        at.set_fly(True)
        log.info("takeoff")

    def land(self) -> None:
        at, _, _ = self._channels()
        at.set_pcmd(at_codec.HOVER)
        at.set_fly(False)
        log.info("land")

    def emergency(self, hold_s: float = 1.0) -> None:
        """Toggle emergency: cut the motors, or leave emergency mode if in it.

        The REF emergency bit is held until navdata shows the emergency state change, or
        `hold_s` at most (the SDK's rule: set it until the state changes).
        """
        at, _, _ = self._channels()
        sample = self.navdata_latest
        was_emergency = bool(sample.state & DroneState.EMERGENCY) if sample else None
        at.set_fly(False)
        at.pulse_emergency(monotonic_s() + hold_s, was_emergency=was_emergency)
        demo = sample.demo if sample is not None else None
        altitude_m = float(demo.altitude_m) if demo is not None else None
        expected = was_emergency is True or (
            altitude_m is not None and altitude_m <= _TOUCHDOWN_CUT_MAX_ALTITUDE_M
        )
        # A cut at touchdown height ends every normal landing, and leaving emergency is a
        # reset: both are expected. A cut higher up is a real emergency.
        (log.info if expected else log.warning)(
            "emergency_toggled", was_emergency=was_emergency, altitude_m=altitude_m
        )

    async def clear_emergency(
        self,
        *,
        timeout_s: float = 5.0,
        settle_s: float = 0.5,
        max_speed_m_s: float = 0.15,
        max_altitude_m: float = 0.3,
        hold_s: float = 1.0,
    ) -> bool:
        """Leave emergency mode: only with the drone on the ground and its motors stopped.

        Returns False at once if navdata shows no emergency. Otherwise clears the take-off
        bit (so the drone stays down once the motors may run again), then waits up to
        `timeout_s` for navdata to show the drone on the ground and still for `settle_s`:
        flying bit clear, a landed control state, speed below `max_speed_m_s`, height below
        `max_altitude_m` (demo navdata is needed to judge). Only then it toggles REF bit 8
        once (held up to `hold_s` until the state changes, the SDK's rule) and waits up to
        `timeout_s` for the emergency bit to clear; returns True when it did.

        Raises `CommandRefusedError` when the drone was not seen on the ground in time
        (nothing was toggled) or stayed in emergency after the toggle (its cause may
        persist); `LinkLostError` when navdata never came.
        """
        at, nav, _ = self._channels()
        sample = nav.latest.value or await nav.wait_first(timeout_s)
        if not sample.state & DroneState.EMERGENCY:
            return False
        at.set_pcmd(at_codec.HOVER)
        at.set_fly(False)
        still_since_s: float | None = None

        def settled(s: NavdataSample) -> bool:
            nonlocal still_since_s
            if not s.state & DroneState.EMERGENCY:
                return True  # someone else cleared it
            if self._on_ground_still(s, max_speed_m_s, max_altitude_m):
                still_since_s = s.received_s if still_since_s is None else still_since_s
            else:
                still_since_s = None
            return still_since_s is not None and s.received_s - still_since_s >= settle_s

        if not await self._wait_navdata(settled, sample, timeout_s):
            raise CommandRefusedError(
                f"the drone was not seen on the ground and still within {timeout_s:g} s; "
                "the emergency is left as it is"
            )
        latest = nav.latest.value
        if latest is not None and not latest.state & DroneState.EMERGENCY:
            return True
        log.info("emergency_clearing")
        self.emergency(hold_s)
        cleared = await self._wait_navdata(
            lambda s: not s.state & DroneState.EMERGENCY, None, timeout_s
        )
        if not cleared:
            at.clear_emergency()
            raise CommandRefusedError(
                f"the drone stayed in emergency {timeout_s:g} s after the toggle; "
                "its cause may persist (a blocked motor, a fault): check the drone"
            )
        log.info("emergency_cleared")
        return True

    @staticmethod
    def _on_ground_still(
        sample: NavdataSample, max_speed_m_s: float, max_altitude_m: float
    ) -> bool:
        demo = sample.demo
        if sample.state & DroneState.FLYING or demo is None:
            return False
        speed_m_s = math.sqrt(demo.vx_m_s**2 + demo.vy_m_s**2 + demo.vz_m_s**2)
        return (
            demo.ctrl_state in _ON_GROUND_CTRL
            and speed_m_s <= max_speed_m_s
            and demo.altitude_m <= max_altitude_m
        )

    async def _wait_navdata(
        self, predicate: _Predicate, first: NavdataSample | None, timeout_s: float
    ) -> bool:
        """Whether `predicate` held for `first` or a newer sample within `timeout_s`."""
        _, nav, _ = self._channels()
        if first is not None and predicate(first):
            return True
        deadline_s = monotonic_s() + timeout_s
        version = nav.latest.version
        while (remaining_s := deadline_s - monotonic_s()) > 0:
            try:
                version, sample = await nav.latest.wait_newer(version, remaining_s)
            except TimeoutError:
                return False
            except StopAsyncIteration:
                raise LinkLostError("the navdata channel closed") from None
            if predicate(sample):
                return True
        return False

    def hover(self) -> None:
        at, _, _ = self._channels()
        at.set_pcmd(at_codec.HOVER)

    def move(
        self, *, roll: float = 0.0, pitch: float = 0.0, gaz: float = 0.0, yaw: float = 0.0
    ) -> None:
        """Progressive PCMD; each value is a fraction of its configured maximum in [-1, 1].

        Values beyond +-1 are clamped (a controller saturating is normal); NaN raises
        ValueError, since it means the caller's maths broke. Signs are the SDK's (see
        geometry.py): roll > 0 right, pitch < 0 forward, gaz > 0 up, yaw > 0 clockwise.
        """
        at, _, _ = self._channels()
        at.set_pcmd(
            at_codec.Pcmd(
                roll=_clamp_unit("roll", roll),
                pitch=_clamp_unit("pitch", pitch),
                gaz=_clamp_unit("gaz", gaz),
                yaw=_clamp_unit("yaw", yaw),
                progressive=True,
            )
        )

    def flat_trim(self) -> None:
        """Tell the drone it is level: only on the ground, on a level surface.

        Raises `CommandRefusedError` while airborne (flying by navdata, or take-off asked
        for): the firmware ignores FTRIM in flight, and a trim taken on a tilted, moving
        drone would bias every later hover.
        """
        at, _, _ = self._channels()
        if self.airborne:
            raise CommandRefusedError("flat_trim() only on the ground; the drone is airborne")
        at.send(at_codec.Ftrim())

    def calibrate_magnetometer(self) -> None:
        """Start the magnetometer calibration: only in flight (the drone spins once).

        Raises `CommandRefusedError` unless navdata shows the drone flying: the firmware
        ignores AT*CALIB on the ground, and a silent no-op would leave the compass as it was.
        """
        at, _, _ = self._channels()
        if not self.flying:
            raise CommandRefusedError("calibrate_magnetometer() only in flight (navdata bit 0)")
        at.send(at_codec.Calib(device=0))

    async def use_camera(self, camera: Literal["bottom", "front"]) -> None:
        """Switch the video stream to the bottom or front camera (a session setting)."""
        if camera not in CAMERA_CHANNELS:
            raise ValueError(f"camera must be 'bottom' or 'front', got {camera!r}")
        await self.configure("video:video_channel", CAMERA_CHANNELS[camera])

    async def configure(self, key: str, value: str) -> None:
        """Set one configuration key with the acknowledged handshake.

        CONFIG_IDS + CONFIG, wait for state bit 6 (COMMAND_ACK), send CTRL 5,0, wait for
        bit 6 to clear; each step resends its commands every `config_resend_s` and the
        whole handshake raises `ConfigHandshakeError` after `config_timeout_s`. The first
        configure of a connection sets up this client's session, profile and application
        ids first: a drone that an earlier client left in its multiconfig session (the
        drone keeps it until it reboots) ignores every CONFIG whose CONFIG_IDS does not
        name its current session, general keys included.
        """
        self._channels()
        async with self._config_lock:
            if not self._ids_ready:
                await self._setup_ids()
            await self._handshake(key, value)

    async def _setup_ids(self) -> None:
        # Order matters to the firmware: a session first (a CONFIG of custom:session_id is
        # taken whatever session the drone is in), then the profile and application inside
        # it, each with CONFIG_IDS already naming the new ids.
        self._ids_ready = True
        try:
            await self._handshake("custom:session_id", self.session_id)
            await self._handshake("custom:profile_id", self.profile_id)
            await self._handshake("custom:application_id", self.application_id)
        except BaseException:
            self._ids_ready = False
            raise
        log.info(
            "multiconfig_ready",
            session_id=self.session_id,
            profile_id=self.profile_id,
            application_id=self.application_id,
        )

    def _config_commands(self, key: str, value: str) -> tuple[at_codec.AtCommand, ...]:
        # CONFIG_IDS before every CONFIG, as the SDK's multiconfig clients do.
        config = at_codec.Config(key=key, value=value)
        ids = at_codec.ConfigIds(
            session_id=self.session_id, user_id=self.profile_id, application_id=self.application_id
        )
        return (ids, config)

    async def _handshake(self, key: str, value: str) -> None:
        _, nav, _ = self._channels()
        deadline_s = monotonic_s() + self._config_timeout_s
        ack = at_codec.Ctrl(mode=at_codec.CTRL_MODE_ACK, arg=0)

        def acked(sample: NavdataSample) -> bool:
            return bool(sample.state & DroneState.COMMAND_ACK)

        latest = nav.latest.value
        if latest is not None and acked(latest):
            # A stale ACK from an earlier command would look like ours: clear it first.
            await self._await_state(
                key, "stale_ack_clear", lambda s: not acked(s), (ack,), deadline_s
            )
        config = self._config_commands(key, value)
        await self._await_state(key, "ack", acked, config, deadline_s)
        await self._await_state(key, "ack_clear", lambda s: not acked(s), (ack,), deadline_s)
        log.info("config_set", key=key, value=value)

    async def _await_state(
        self,
        key: str,
        step: str,
        predicate: _Predicate,
        commands: tuple[at_codec.AtCommand, ...],
        deadline_s: float,
    ) -> None:
        at, nav, _ = self._channels()
        version = nav.latest.version
        next_send_s = -math.inf
        while True:
            now_s = monotonic_s()
            if now_s >= deadline_s:
                raise ConfigHandshakeError(
                    f"{key}: no {step} from the drone within {self._config_timeout_s:g} s"
                )
            if now_s >= next_send_s:
                at.send(*commands)
                next_send_s = now_s + self._config_resend_s
            wait_s = min(deadline_s, next_send_s) - now_s
            try:
                version, sample = await nav.latest.wait_newer(version, wait_s)
            except TimeoutError:
                continue
            except StopAsyncIteration:
                raise ConfigHandshakeError(f"{key}: drone closed during {step}") from None
            if predicate(sample):
                return
