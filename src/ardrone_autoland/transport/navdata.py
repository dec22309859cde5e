"""The navdata channel: UDP from port 5554, start handshake, filtering, link-lost.

Parsing is `ardrone_autoland.protocol.navdata.parse_navdata`; this module owns the socket
and decides which datagrams to believe:

* only datagrams from the drone's address count (anyone on the Wi-Fi can send UDP);
* a packet that fails parsing is dropped (UDP is not checksummed end to end on every
  link, and the parser's checksum says so);
* a packet whose sequence number is not newer than the last accepted one is a late or
  duplicated datagram and is dropped. Newer is decided modulo 2**32 (serial-number
  arithmetic), so the counter may wrap. Two resets are accepted as the Parrot SDK does
  (``ardrone_navdata_client.c``): a packet with the com-watchdog bit set (the drone
  restarts its counter when its watchdog fires), and the first packet after the link was
  lost (the drone may have rebooted).

Each kind of drop is counted in `NavdataStats` and logged at debug level; the channel keeps
going. The stream raises `LinkLostError` when nothing valid arrived for `timeout_s`.
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable
from dataclasses import dataclass

import structlog

from ardrone_autoland.clock import monotonic_s
from ardrone_autoland.errors import LinkLostError, ProtocolError
from ardrone_autoland.protocol import at as at_codec
from ardrone_autoland.protocol.navdata import (
    NAVDATA_WAKEUP,
    Demo,
    DroneState,
    Navdata,
    parse_navdata,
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
]

# The "start sending navdata to me" datagram (the SDK sends the int32 1, little-endian);
# one definition, in the codec.
NAVDATA_START = NAVDATA_WAKEUP

_SEQ_MOD = 1 << 32


def sequence_is_newer(sequence: int, last: int) -> bool:
    """Whether `sequence` comes after `last` on the wrapping uint32 navdata counter."""
    delta = (sequence - last) % _SEQ_MOD
    return 0 < delta < _SEQ_MOD // 2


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


class NavdataStats:
    """Mutable counters of the navdata channel (snapshotted into `DroneStats`)."""

    __slots__ = (
        "dropped_foreign",
        "dropped_invalid",
        "dropped_old",
        "link_lost",
        "received",
        "start_requests",
    )

    def __init__(self) -> None:
        self.received = 0
        self.dropped_old = 0
        self.dropped_foreign = 0
        self.dropped_invalid = 0
        self.start_requests = 0
        self.link_lost = 0


class _NavdataProtocol(asyncio.DatagramProtocol):
    def __init__(self, channel: NavdataChannel) -> None:
        self._channel = channel

    def datagram_received(self, data: bytes, addr: tuple[str | object, ...]) -> None:
        self._channel._datagram(data, str(addr[0]))

    def error_received(self, exc: Exception) -> None:
        # ICMP unreachable for our start request while the drone is not up yet.
        log.debug("navdata_socket_error", error=str(exc))


class NavdataChannel:
    """Owns the navdata socket; publishes accepted packets as `NavdataSample`s."""

    def __init__(
        self,
        host: str,
        port: int = at_codec.NAVDATA_PORT,
        *,
        local_host: str = "0.0.0.0",
        timeout_s: float = 1.0,
        resend_s: float = 0.25,
    ) -> None:
        if not timeout_s > 0 or not resend_s > 0:
            raise ValueError("timeout_s and resend_s must be > 0")
        self._host = host
        self._addr = (host, port)
        self._local_host = local_host
        self.timeout_s = timeout_s
        self._resend_s = resend_s
        self.latest: Latest[NavdataSample] = Latest()
        self.stats = NavdataStats()
        self._last_seq: int | None = None
        self._started_s = monotonic_s()
        self.last_valid_s: float | None = None
        self._lost = False
        self._transport: asyncio.DatagramTransport | None = None
        self._task: asyncio.Task[None] | None = None
        self._listeners: list[_Listener] = []

    def add_listener(self, listener: _Listener) -> None:
        """Call `listener(sample)` synchronously for every accepted packet."""
        self._listeners.append(listener)

    # -- receiving -------------------------------------------------------------------------

    def _datagram(self, data: bytes, host: str) -> None:
        if host != self._host:
            self.stats.dropped_foreign += 1
            log.debug("navdata_dropped", reason="foreign_host", host=host, size=len(data))
            return
        try:
            navdata = parse_navdata(data)
        except ProtocolError as exc:
            self.stats.dropped_invalid += 1
            log.debug("navdata_dropped", reason="invalid", error=str(exc), size=len(data))
            return
        now_s = monotonic_s()
        watchdog = bool(navdata.state & DroneState.COM_WATCHDOG)
        if self.link_lost(now_s):
            # After a silence the drone may have rebooted and restarted its counter.
            self._last_seq = None
        if (
            self._last_seq is not None
            and not watchdog
            and not sequence_is_newer(navdata.sequence, self._last_seq)
        ):
            self.stats.dropped_old += 1
            log.debug(
                "navdata_dropped",
                reason="old_sequence",
                sequence=navdata.sequence,
                last_sequence=self._last_seq,
            )
            return
        self._last_seq = navdata.sequence
        self.last_valid_s = now_s
        self.stats.received += 1
        if self._lost:
            self._lost = False
            log.info("navdata_link_restored", sequence=navdata.sequence)
        sample = NavdataSample(received_s=now_s, navdata=navdata)
        for listener in self._listeners:
            try:
                listener(sample)
            except Exception:
                # A listener bug must not stop telemetry for everyone else.
                log.exception("navdata_listener_failed")
        self.latest.publish(sample)

    def link_lost(self, now_s: float) -> bool:
        """Whether nothing valid arrived for `timeout_s` (counting from start)."""
        since_s = self.last_valid_s if self.last_valid_s is not None else self._started_s
        return now_s - since_s > self.timeout_s

    def link_deadline_s(self) -> float:
        """When the link counts as lost if nothing valid arrives before."""
        since_s = self.last_valid_s if self.last_valid_s is not None else self._started_s
        return since_s + self.timeout_s

    def _mark_lost(self) -> None:
        if not self._lost:
            self._lost = True
            self.stats.link_lost += 1
            log.warning("navdata_link_lost", timeout_s=self.timeout_s)

    # -- lifecycle -------------------------------------------------------------------------

    async def start(self) -> None:
        loop = asyncio.get_running_loop()
        transport, _ = await loop.create_datagram_endpoint(
            lambda: _NavdataProtocol(self), local_addr=(self._local_host, 0)
        )
        self._transport = transport
        self._started_s = monotonic_s()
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

    Raises `LinkLostError` when nothing valid arrived for the channel's timeout. The stream
    stays usable: a read during a loss waits up to one more timeout, returning as soon as
    the link is back (or raising `LinkLostError` again).
    """

    def __init__(self, channel: NavdataChannel) -> None:
        super().__init__(channel.latest)
        self._channel = channel

    async def _next(self, timeout_s: float | None) -> NavdataSample:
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
