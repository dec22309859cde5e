"""The navdata channel: UDP from port 5554, start handshake, filtering, link-lost.

Parsing is `ardrone_autoland.protocol.navdata.parse_navdata`; which datagrams to believe
(source address and port, sequence numbers, counter restarts, surprising state changes
held for a second packet, reboots) is `ardrone_autoland.protocol.navdata_filter`'s
`NavdataFilter`. This module owns the socket, the clock and the listeners: on a reboot
it calls its reboot listeners (the `Drone` stops asking for take-off) and every stream
raises `DroneRebootedError` once.

Each kind of drop is counted in `NavdataStats` and logged at debug level; the channel keeps
going. The stream raises `LinkLostError` when nothing valid arrived for `timeout_s`.
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable
from dataclasses import dataclass

import structlog

from ardrone_autoland.clock import monotonic_s
from ardrone_autoland.errors import DroneRebootedError, LinkLostError
from ardrone_autoland.protocol import at as at_codec
from ardrone_autoland.protocol.navdata import (
    NAVDATA_WAKEUP,
    Demo,
    DroneState,
    Navdata,
    sequence_is_newer,
)
from ardrone_autoland.protocol.navdata_filter import (
    Accepted,
    FilterCounts,
    FilterEvent,
    Foreign,
    Held,
    Invalid,
    NavdataFilter,
    Rebooted,
    Restarted,
    Stale,
    Unconfirmed,
    surprising_changes,
)
from ardrone_autoland.transport.streams import Latest, LatestStream, cancel_and_wait

log = structlog.get_logger(__name__)

__all__ = [
    "NAVDATA_START",
    "NavdataChannel",
    "NavdataSample",
    "NavdataStats",
    "NavdataStream",
    "sequence_is_newer",
    "surprising_changes",
]

# The "start sending navdata to me" datagram (the SDK sends the int32 1, little-endian);
# one definition, in the codec.
NAVDATA_START = NAVDATA_WAKEUP


@dataclass(frozen=True, slots=True)
class NavdataSample:
    """One accepted navdata packet and when it arrived (local monotonic clock)."""

    received_s: float
    navdata: Navdata

    @property
    def demo(self) -> Demo | None:
        return self.navdata.demo

    @property
    def state(self) -> DroneState:
        return self.navdata.state


_Listener = Callable[[NavdataSample], None]
_EventListener = Callable[[str], None]


@dataclass(slots=True)
class NavdataStats(FilterCounts):
    """Mutable counters of the navdata channel (snapshotted into `DroneStats`): the
    filter's, and the channel's own."""

    start_requests: int = 0
    link_lost: int = 0


class _NavdataProtocol(asyncio.DatagramProtocol):
    def __init__(self, channel: NavdataChannel) -> None:
        self._channel = channel

    def datagram_received(self, data: bytes, addr: tuple[str | object, ...]) -> None:
        port = addr[1] if len(addr) > 1 and isinstance(addr[1], int) else -1
        self._channel._datagram(data, str(addr[0]), port)

    def error_received(self, exc: Exception) -> None:
        # ICMP unreachable for our start request while the drone is not up yet.
        log.debug("navdata_socket_error", error=str(exc))


class NavdataChannel:
    """Owns the navdata socket; publishes accepted packets as `NavdataSample`s.

    `source_port` is the port the drone's navdata comes from (None: `port`, which is what
    the firmware does: it answers from 5554).
    """

    def __init__(
        self,
        host: str,
        port: int = at_codec.NAVDATA_PORT,
        *,
        local_host: str = "0.0.0.0",
        timeout_s: float = 1.0,
        resend_s: float = 0.25,
        source_port: int | None = None,
    ) -> None:
        if not timeout_s > 0 or not resend_s > 0:
            raise ValueError("timeout_s and resend_s must be > 0")
        self._addr = (host, port)
        self._local_host = local_host
        self._resend_s = resend_s
        self.latest: Latest[NavdataSample] = Latest()
        self.stats = NavdataStats()
        self._filter = NavdataFilter(
            host,
            port if source_port is None else source_port,
            timeout_s=timeout_s,
            started_s=monotonic_s(),
            counts=self.stats,
        )
        self._transport: asyncio.DatagramTransport | None = None
        self._task: asyncio.Task[None] | None = None
        self._listeners: list[_Listener] = []
        self._reboot_listeners: list[_EventListener] = []
        self._lost_listeners: list[_EventListener] = []
        self.reboot_reason: str | None = None

    def add_listener(self, listener: _Listener) -> None:
        """Call `listener(sample)` synchronously for every accepted packet."""
        self._listeners.append(listener)

    def add_reboot_listener(self, listener: _EventListener) -> None:
        """Call `listener(reason)` when a reboot is detected, before its packet is published."""
        self._reboot_listeners.append(listener)

    def add_link_lost_listener(self, listener: _EventListener) -> None:
        """Call `listener(reason)` each time the link is declared lost."""
        self._lost_listeners.append(listener)

    # -- receiving -------------------------------------------------------------------------

    @property
    def timeout_s(self) -> float:
        """Seconds without a valid packet after which the link counts as lost."""
        return self._filter.timeout_s

    @timeout_s.setter
    def timeout_s(self, value: float) -> None:
        self._filter.timeout_s = value

    @property
    def last_valid_s(self) -> float | None:
        """When the last valid packet arrived (local monotonic clock), or None."""
        return self._filter.last_valid_s

    def _datagram(self, data: bytes, host: str, port: int) -> None:
        for event in self._filter.receive(data, host, port, monotonic_s()):
            self._handle(event)

    def _handle(self, event: FilterEvent) -> None:
        if isinstance(event, Accepted):
            self._publish(event)
        elif isinstance(event, Held):
            log.debug("navdata_held", sequence=event.sequence, changes=list(event.changes))
        elif isinstance(event, Unconfirmed):
            log.info(
                "navdata_dropped",
                reason="unconfirmed_state_change",
                sequence=event.sequence,
                changes=list(event.changes),
            )
        elif isinstance(event, Stale):
            log.debug(
                "navdata_dropped",
                reason="sequence_jump" if event.jump else "old_sequence",
                sequence=event.sequence,
                last_sequence=event.last_sequence,
            )
        elif isinstance(event, Restarted):
            log.warning(
                "navdata_sequence_restarted",
                sequence=event.sequence,
                last_sequence=event.last_sequence,
                packets=event.packets,
            )
        elif isinstance(event, Rebooted):
            self.reboot_reason = event.reason
            log.warning("drone_rebooted", reason=event.reason)
            self._notify(self._reboot_listeners, event.reason)
        elif isinstance(event, Foreign):
            reason = "foreign_host" if event.wrong_host else "foreign_port"
            log.debug(
                "navdata_dropped",
                reason=reason,
                host=event.host,
                port=event.port,
                size=event.size_bytes,
            )
        elif isinstance(event, Invalid):
            log.debug("navdata_dropped", reason="invalid", error=event.error, size=event.size_bytes)

    def _publish(self, event: Accepted) -> None:
        if event.restored:
            log.info("navdata_link_restored", sequence=event.navdata.sequence)
        sample = NavdataSample(received_s=event.received_s, navdata=event.navdata)
        for listener in self._listeners:
            try:
                listener(sample)
            except Exception:
                # A listener bug must not stop telemetry for everyone else.
                log.exception("navdata_listener_failed")
        self.latest.publish(sample)

    @staticmethod
    def _notify(listeners: list[_EventListener], reason: str) -> None:
        for listener in listeners:
            try:
                listener(reason)
            except Exception:
                log.exception("navdata_listener_failed")

    def link_lost(self, now_s: float) -> bool:
        """Whether nothing valid arrived for `timeout_s` (counting from start)."""
        return self._filter.link_lost(now_s)

    def link_deadline_s(self) -> float:
        """When the link counts as lost if nothing valid arrives before."""
        return self._filter.link_deadline_s()

    def _mark_lost(self) -> None:
        if self._filter.mark_lost():
            self.stats.link_lost += 1
            log.warning("navdata_link_lost", timeout_s=self.timeout_s)
            self._notify(self._lost_listeners, f"no valid navdata for {self.timeout_s:g} s")

    # -- lifecycle -------------------------------------------------------------------------

    async def start(self) -> None:
        loop = asyncio.get_running_loop()
        transport, _ = await loop.create_datagram_endpoint(
            lambda: _NavdataProtocol(self), local_addr=(self._local_host, 0)
        )
        self._transport = transport
        self._filter.started_s = monotonic_s()
        self._task = asyncio.create_task(self._request_loop(), name="ardrone-navdata-start")

    async def _request_loop(self) -> None:
        # The drone streams navdata to whoever sent it NAVDATA_START; UDP may lose that
        # datagram, and the drone stops streaming after its own watchdog, so ask again
        # whenever nothing valid arrived for `resend_s`.
        while True:
            now_s = monotonic_s()
            quiet_s = now_s - (self.last_valid_s if self.last_valid_s is not None else -1e9)
            if quiet_s >= self._resend_s:
                self._send_start()
            if self.link_lost(now_s):
                self._mark_lost()
            await asyncio.sleep(self._resend_s)

    def _send_start(self) -> None:
        if self._transport is None or self._transport.is_closing():
            return
        self._transport.sendto(NAVDATA_START, self._addr)
        self.stats.start_requests += 1
        log.debug("navdata_start_sent", host=self._addr[0], port=self._addr[1])

    async def wait_first(self, timeout_s: float) -> NavdataSample:
        """The first accepted packet; `LinkLostError` if none within `timeout_s`."""
        value = self.latest.value
        if value is not None:
            return value
        try:
            _, sample = await self.latest.wait_newer(0, timeout_s)
        except TimeoutError:
            raise LinkLostError(
                f"no navdata from {self._addr[0]}:{self._addr[1]} within {timeout_s:g} s"
            ) from None
        return sample

    def stream(self) -> NavdataStream:
        return NavdataStream(self)

    async def close(self) -> None:
        try:
            await cancel_and_wait(self._task)
        finally:
            self._task = None
            if self._transport is not None:
                self._transport.close()
            self.latest.close()


class NavdataStream(LatestStream[NavdataSample]):
    """``async for sample in drone.navdata()``: newest packet each time.

    Raises `LinkLostError` when nothing valid arrived for the channel's timeout, and
    `DroneRebootedError` (a `LinkLostError`) once after the channel detected a reboot. The
    stream stays usable: a read during a loss waits up to one more timeout, returning as soon as
    the link is back (or raising `LinkLostError` again).
    """

    def __init__(self, channel: NavdataChannel) -> None:
        super().__init__(channel.latest)
        self._channel = channel
        self._reboots_seen = channel.stats.reboots

    def _check_reboot(self) -> None:
        if self._channel.stats.reboots > self._reboots_seen:
            self._reboots_seen = self._channel.stats.reboots
            raise DroneRebootedError(f"the drone rebooted: {self._channel.reboot_reason}")

    async def _next(self, timeout_s: float | None) -> NavdataSample:
        self._check_reboot()
        sample = await self._next_sample(timeout_s)
        self._check_reboot()
        return sample

    async def _next_sample(self, timeout_s: float | None) -> NavdataSample:
        loop = asyncio.get_running_loop()
        user_deadline = None if timeout_s is None else loop.time() + timeout_s
        # A read that starts while the link is already lost gives the drone a full timeout
        # to come back, so a consumer can keep reading through a loss and see recovery.
        start_s = monotonic_s()
        grace_s = start_s + self._channel.timeout_s if self._channel.link_lost(start_s) else 0.0
        while True:
            # The link deadline moves with every valid packet, so recompute each round.
            deadline_s = max(self._channel.link_deadline_s(), grace_s)
            link_left_s = deadline_s - monotonic_s()
            if link_left_s <= 0 and self._source.version <= self._seen:
                self._channel._mark_lost()
                raise LinkLostError(f"no valid navdata for {self._channel.timeout_s:g} s")
            wait_s = link_left_s
            if user_deadline is not None:
                user_left_s = user_deadline - loop.time()
                if user_left_s <= 0:
                    raise TimeoutError
                wait_s = min(wait_s, user_left_s)
            try:
                return await super()._next(max(wait_s, 0.0))
            except TimeoutError:
                continue
