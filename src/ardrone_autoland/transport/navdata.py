"""The navdata channel: UDP from port 5554, start handshake, filtering, link-lost.

Parsing is `ardrone_autoland.protocol.navdata.parse_navdata`; this module owns the socket
and decides which datagrams to believe:

* only datagrams from the drone's address *and* its navdata port count (anyone on the
  Wi-Fi can send UDP, and another program on the drone itself could too);
* a packet that fails parsing is dropped (UDP is not checksummed end to end on every
  link, and the parser's checksum says so);
* a packet whose sequence number is not newer than the last accepted one is a late or
  duplicated datagram and is dropped. Newer is decided modulo 2**32 (serial-number
  arithmetic), so the counter may wrap. The counter may move ahead by at most what the
  drone can send in the time since the last accepted packet (plus a margin): one forged
  packet numbered 10,000,000 would otherwise make every genuine packet after it "old".
  Counter resets are accepted as the Parrot SDK does (``ardrone_navdata_client.c``): a
  packet with the com-watchdog bit set (the drone restarts its counter when its watchdog
  fires), and the first packet after the link was lost. A counter that restarted (a
  reboot) is believed once `CONFIRM_PACKETS` consecutive packets agree on it while
  nothing newer arrived for `RESTART_QUIET_S`;
* a packet that changes the state in a way that makes a client act (emergency raised,
  flying dropped, a landed control state after flying, bootstrap navdata again) is held
  until the next packet confirms it, so one forged or corrupted packet cannot abort a
  landing or confirm one. A genuine change therefore arrives one packet later (5 ms at
  200 Hz, 67 ms at 15 Hz).

A **reboot** is told apart from a jump: a counter that restarts below
`REBOOT_MAX_SEQUENCE`, or bootstrap navdata after the drone had left bootstrap, each
confirmed by more than one packet. The channel then calls its reboot listeners (the
`Drone` stops asking for take-off) and every stream raises `DroneRebootedError` once.

Each kind of drop is counted in `NavdataStats` and logged at debug level; the channel keeps
going. The stream raises `LinkLostError` when nothing valid arrived for `timeout_s`.
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable
from dataclasses import dataclass

import structlog

from ardrone_autoland.clock import monotonic_s
from ardrone_autoland.errors import DroneRebootedError, LinkLostError, ProtocolError
from ardrone_autoland.protocol import at as at_codec
from ardrone_autoland.protocol.navdata import (
    AIRBORNE_STATES,
    LANDED_STATES,
    NAVDATA_WAKEUP,
    TRANSITION_STATES,
    Demo,
    DroneState,
    Navdata,
    parse_navdata,
    sequence_is_newer,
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

_SEQ_MOD = 1 << 32

# The drone sends at most 200 packets a second: twice that over the time since the last
# accepted packet, plus a margin, is more than a genuine counter ever moves ahead.
SEQUENCE_JUMP_MARGIN = 200
SEQUENCE_JUMP_RATE_HZ = 400.0
# A counter that restarted (every packet "old", or far ahead) is believed after this many
# consecutive packets on the new counter, with nothing accepted for `RESTART_QUIET_S`:
# late and duplicated datagrams come between newer ones, a restart does not.
CONFIRM_PACKETS = 3
RESTART_QUIET_S = 0.2
# A counter that restarts below this is a reboot (two minutes of full-rate navdata after
# boot); a restart to a larger number is only an unexplained resync.
REBOOT_MAX_SEQUENCE = 24_000

_LANDED_CTRL = LANDED_STATES
_AIRBORNE_CTRL = AIRBORNE_STATES | TRANSITION_STATES


def surprising_changes(previous: Navdata | None, navdata: Navdata) -> frozenset[str]:
    """The changes from `previous` that make a client act, and so need a second packet:
    ``emergency`` (bit 31 raised), ``landed`` (flying bit dropped, or the demo control
    state fell from airborne to landed) and ``bootstrap`` (bootstrap navdata again)."""
    if previous is None:
        return frozenset()
    was, now = previous.state, navdata.state
    kinds = set()
    if now & DroneState.EMERGENCY and not was & DroneState.EMERGENCY:
        kinds.add("emergency")
    if was & DroneState.FLYING and not now & DroneState.FLYING:
        kinds.add("landed")
    if now & DroneState.NAVDATA_BOOTSTRAP and not was & DroneState.NAVDATA_BOOTSTRAP:
        kinds.add("bootstrap")
    before, after = previous.demo, navdata.demo
    if (
        before is not None
        and after is not None
        and before.ctrl_state in _AIRBORNE_CTRL
        and after.ctrl_state in _LANDED_CTRL
    ):
        kinds.add("landed")
    return frozenset(kinds)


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


class NavdataStats:
    """Mutable counters of the navdata channel (snapshotted into `DroneStats`)."""

    __slots__ = (
        "dropped_foreign",
        "dropped_invalid",
        "dropped_jump",
        "dropped_old",
        "dropped_unconfirmed",
        "link_lost",
        "reboots",
        "received",
        "sequence_restarts",
        "start_requests",
    )

    def __init__(self) -> None:
        self.received = 0
        self.dropped_old = 0
        self.dropped_jump = 0
        self.dropped_foreign = 0
        self.dropped_invalid = 0
        self.dropped_unconfirmed = 0
        self.start_requests = 0
        self.link_lost = 0
        self.sequence_restarts = 0
        self.reboots = 0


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
        self._host = host
        self._addr = (host, port)
        self._source_port = port if source_port is None else source_port
        self._local_host = local_host
        self.timeout_s = timeout_s
        self._resend_s = resend_s
        self.latest: Latest[NavdataSample] = Latest()
        self.stats = NavdataStats()
        self._last_seq: int | None = None
        self._last_nav: Navdata | None = None
        self._left_bootstrap = False
        # A surprising packet waiting for its confirmation, and a run of packets on a
        # counter far from ours waiting for theirs (with arrival times).
        self._held: Navdata | None = None
        self._restart_run: list[tuple[Navdata, float]] = []
        self._started_s = monotonic_s()
        self.last_valid_s: float | None = None
        self._lost = False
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

    def _datagram(self, data: bytes, host: str, port: int) -> None:
        if host != self._host or port != self._source_port:
            self.stats.dropped_foreign += 1
            reason = "foreign_host" if host != self._host else "foreign_port"
            log.debug("navdata_dropped", reason=reason, host=host, port=port, size=len(data))
            return
        try:
            navdata = parse_navdata(data)
        except ProtocolError as exc:
            self.stats.dropped_invalid += 1
            log.debug("navdata_dropped", reason="invalid", error=str(exc), size=len(data))
            return
        now_s = monotonic_s()
        if self.link_lost(now_s):
            # After a silence the drone may have rebooted and restarted its counter.
            self._last_seq = None
        verdict = self._sequence_verdict(navdata, now_s)
        if verdict == "new":
            self._restart_run.clear()
            self._accept(navdata, now_s, confirmed=False)
            return
        if self._restart_confirmed(navdata, now_s):
            self._restart(navdata, now_s, behind=verdict == "old")
            return
        if verdict == "jump":
            self.stats.dropped_jump += 1
        else:
            self.stats.dropped_old += 1
        log.debug(
            "navdata_dropped",
            reason="sequence_jump" if verdict == "jump" else "old_sequence",
            sequence=navdata.sequence,
            last_sequence=self._last_seq,
        )

    def _jump_bound(self, since_s: float | None, now_s: float) -> float:
        elapsed_s = 0.0 if since_s is None else max(0.0, now_s - since_s)
        return SEQUENCE_JUMP_MARGIN + SEQUENCE_JUMP_RATE_HZ * elapsed_s

    def _sequence_verdict(self, navdata: Navdata, now_s: float) -> str:
        """``new``, ``old`` (not newer: a late or duplicated datagram, or a counter that
        restarted) or ``jump`` (further ahead than the drone can send)."""
        last = self._last_seq
        if last is None:
            return "new"
        ahead = (navdata.sequence - last) % _SEQ_MOD
        if 0 < ahead < _SEQ_MOD // 2:
            return "new" if ahead <= self._jump_bound(self.last_valid_s, now_s) else "jump"
        if navdata.state & DroneState.COM_WATCHDOG:
            return "new"  # the drone restarts its counter when its watchdog fires (SDK)
        return "old"

    def _restart_confirmed(self, navdata: Navdata, now_s: float) -> bool:
        """Whether this packet completes a run of consecutive packets on one new counter."""
        run = self._restart_run
        if run:
            previous, previous_s = run[-1]
            ahead = (navdata.sequence - previous.sequence) % _SEQ_MOD
            if not (0 < ahead <= self._jump_bound(previous_s, now_s)):
                run.clear()
        run.append((navdata, now_s))
        since_s = self.last_valid_s if self.last_valid_s is not None else self._started_s
        return len(run) >= CONFIRM_PACKETS and now_s - since_s >= RESTART_QUIET_S

    def _restart(self, navdata: Navdata, now_s: float, *, behind: bool) -> None:
        run = [n for n, _ in self._restart_run]
        self._restart_run = []
        self.stats.sequence_restarts += 1
        bootstrap = self._left_bootstrap and all(
            n.state & DroneState.NAVDATA_BOOTSTRAP for n in run
        )
        log.warning(
            "navdata_sequence_restarted",
            sequence=navdata.sequence,
            last_sequence=self._last_seq,
            packets=len(run),
        )
        if (behind and navdata.sequence < REBOOT_MAX_SEQUENCE) or bootstrap:
            self._reboot(
                f"navdata counter restarted at {run[0].sequence} (was {self._last_seq})"
                + (" with bootstrap navdata" if bootstrap else "")
            )
        self._accept(navdata, now_s, confirmed=True)

    def _accept(self, navdata: Navdata, now_s: float, *, confirmed: bool) -> None:
        kinds = surprising_changes(self._last_nav, navdata)
        held = self._held
        self._held = None
        if kinds and not confirmed:
            if held is None or not (surprising_changes(self._last_nav, held) & kinds):
                if held is not None:
                    self._drop_unconfirmed(held)
                self._held = navdata
                log.debug("navdata_held", sequence=navdata.sequence, changes=sorted(kinds))
                return
            # A second packet agrees: the change is real. The first one goes out too.
            if "bootstrap" in kinds and self._left_bootstrap:
                self._reboot("bootstrap navdata again: the drone restarted")
            if sequence_is_newer(navdata.sequence, held.sequence):
                self._publish(held, now_s)
        elif held is not None:
            self._drop_unconfirmed(held)
        self._publish(navdata, now_s)

    def _drop_unconfirmed(self, held: Navdata) -> None:
        self.stats.dropped_unconfirmed += 1
        log.info(
            "navdata_dropped",
            reason="unconfirmed_state_change",
            sequence=held.sequence,
            changes=sorted(surprising_changes(self._last_nav, held)),
        )

    def _publish(self, navdata: Navdata, now_s: float) -> None:
        self._last_seq = navdata.sequence
        self._last_nav = navdata
        if not navdata.state & DroneState.NAVDATA_BOOTSTRAP:
            self._left_bootstrap = True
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

    def _reboot(self, reason: str) -> None:
        self.stats.reboots += 1
        self.reboot_reason = reason
        # After a reboot the drone is back in bootstrap until someone configures it.
        self._left_bootstrap = False
        log.warning("drone_rebooted", reason=reason)
        self._notify(self._reboot_listeners, reason)

    @staticmethod
    def _notify(listeners: list[_EventListener], reason: str) -> None:
        for listener in listeners:
            try:
                listener(reason)
            except Exception:
                log.exception("navdata_listener_failed")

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
            self._notify(self._lost_listeners, f"no valid navdata for {self.timeout_s:g} s")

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
