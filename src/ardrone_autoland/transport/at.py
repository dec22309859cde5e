"""The AT command channel: UDP to port 5556, one sequence counter, a 30 ms keepalive.

All encoding goes through `ardrone_autoland.protocol.at`, and the command state (REF's bits,
the current PCMD, the sequence counter, the keepalive schedule) is
`ardrone_autoland.protocol.at_state.AtCommandState`; this module owns the socket, the clock
and the timer.
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable, Iterable

import structlog

from ardrone_autoland.clock import monotonic_s
from ardrone_autoland.protocol import at as at_codec
from ardrone_autoland.protocol.at_state import AtCommandState
from ardrone_autoland.transport.streams import cancel_and_wait

log = structlog.get_logger(__name__)

__all__ = ["AtChannel", "AtStats"]


class AtStats:
    """Mutable counters of the AT channel (snapshotted into `DroneStats`)."""

    __slots__ = ("commands_sent", "datagrams_sent", "keepalives_sent", "send_errors")

    def __init__(self) -> None:
        self.datagrams_sent = 0
        self.commands_sent = 0
        self.keepalives_sent = 0
        self.send_errors = 0


class _AtProtocol(asyncio.DatagramProtocol):
    def __init__(self, channel: AtChannel) -> None:
        self._channel = channel

    def error_received(self, exc: Exception) -> None:
        # ICMP port unreachable while the drone boots, or a Wi-Fi hiccup: keep sending,
        # the keepalive is what brings the link back.
        self._channel.stats.send_errors += 1
        log.debug("at_send_error", error=str(exc))
        for listener in self._channel.error_listeners:
            try:
                listener(exc)
            except Exception:
                log.exception("at_error_listener_failed")


class AtChannel:
    """Owns the AT socket; sends commands now and keeps the link alive in between.

    Between commands, every `keepalive_period_s` it sends the current REF (take-off and
    emergency bits) and the current PCMD; a PCMD not renewed within `pcmd_hold_s` falls
    back to hover, so a stalled caller cannot leave the drone drifting.
    """

    def __init__(
        self,
        host: str,
        port: int = at_codec.AT_PORT,
        *,
        keepalive_period_s: float = 0.03,
        pcmd_hold_s: float | None = 1.0,
    ) -> None:
        self._state = AtCommandState(keepalive_period_s=keepalive_period_s, pcmd_hold_s=pcmd_hold_s)
        self._addr = (host, port)
        self._transport: asyncio.DatagramTransport | None = None
        self._task: asyncio.Task[None] | None = None
        self.stats = AtStats()
        # Called with each send error the socket reports (ICMP port unreachable: nothing
        # listens on the drone's AT port, so the drone program is not running).
        self.error_listeners: list[Callable[[Exception], None]] = []

    # -- state the keepalive repeats -------------------------------------------------------

    @property
    def fly(self) -> bool:
        """Whether REF carries the take-off bit (what we last asked for)."""
        return self._state.fly

    @property
    def pcmd(self) -> at_codec.Pcmd:
        return self._state.pcmd

    @property
    def sequence(self) -> int:
        """The last sequence number used."""
        return self._state.sequence

    def set_fly(self, fly: bool) -> None:
        """Set the REF take-off bit and send REF + PCMD now (the keepalive repeats it)."""
        self._state.set_fly(fly)
        self.send_state()

    def pulse_emergency(self, until_s: float, *, was_emergency: bool | None = None) -> None:
        """Keep the REF emergency bit set until `until_s` (or `clear_emergency`, or
        `emergency_seen` showing the drone's emergency state no longer `was_emergency`).

        The SDK says to hold the bit until the drone's emergency state changes; a single
        datagram could be lost.
        """
        self._state.pulse_emergency(until_s, was_emergency=was_emergency)
        self.send_state()

    def clear_emergency(self) -> None:
        self._state.clear_emergency()

    @property
    def emergency_pending(self) -> bool:
        return self._state.emergency_pending(monotonic_s())

    def emergency_seen(self, emergency: bool) -> bool:
        """The drone's emergency state now; True when the held toggle was taken (the
        bit is no longer held)."""
        return self._state.emergency_seen(emergency, monotonic_s())

    def set_pcmd(self, pcmd: at_codec.Pcmd) -> None:
        """Make `pcmd` the current motion command and send it now."""
        self._state.set_pcmd(pcmd, monotonic_s())
        self.send(pcmd)

    def send_state(self) -> None:
        self.send(*self._repeated(monotonic_s()))

    def _repeated(self, now_s: float) -> tuple[at_codec.Ref, at_codec.Pcmd]:
        expiries = self._state.pcmd_expiries
        state = self._state.state(now_s)
        self._log_expiry(expiries)
        return state

    def _log_expiry(self, expiries_before: int) -> None:
        if self._state.pcmd_expiries != expiries_before:
            log.info("pcmd_expired", hold_s=self._state.pcmd_hold_s)

    # -- sending ---------------------------------------------------------------------------

    def send(self, *commands: at_codec.AtCommand) -> None:
        """Encode `commands` with consecutive sequence numbers and send them now.

        They go in as few datagrams as the 1024-byte limit allows, in order. Before `start`
        or after `close` this is a no-op (logged), never an exception: a land on the way
        out must not fail because the socket is already gone.
        """
        self._send(commands)

    def _send(self, commands: Iterable[at_codec.AtCommand]) -> int:
        encoded = self._state.number(commands)
        if self._transport is None or self._transport.is_closing():
            log.debug("at_send_while_closed", commands=len(encoded))
            return 0
        datagrams = at_codec.pack(encoded)
        for datagram in datagrams:
            self._transport.sendto(datagram)
        self.stats.datagrams_sent += len(datagrams)
        self.stats.commands_sent += len(encoded)
        return len(datagrams)

    # -- lifecycle -------------------------------------------------------------------------

    async def start(self, *, keepalive: bool = True) -> None:
        loop = asyncio.get_running_loop()
        transport, _ = await loop.create_datagram_endpoint(
            lambda: _AtProtocol(self), remote_addr=self._addr
        )
        self._transport = transport
        if keepalive:
            self.start_keepalive()

    def start_keepalive(self) -> None:
        if self._task is None:
            self._task = asyncio.create_task(self._keepalive(), name="ardrone-at-keepalive")

    async def _keepalive(self) -> None:
        state = self._state
        state.start_keepalive(monotonic_s())
        while True:
            expiries = state.pcmd_expiries
            repeated = state.keepalive(monotonic_s())
            if repeated is not None:
                self._log_expiry(expiries)
                self._send(repeated)
                self.stats.keepalives_sent += 1
            await asyncio.sleep(max(0.0, state.next_keepalive_s - monotonic_s()))

    async def stop_keepalive(self) -> None:
        task, self._task = self._task, None
        await cancel_and_wait(task)

    async def close(self) -> None:
        try:
            await self.stop_keepalive()
        finally:
            if self._transport is not None:
                self._transport.close()
        log.debug("at_closed", sequence=self._state.sequence, datagrams=self.stats.datagrams_sent)
