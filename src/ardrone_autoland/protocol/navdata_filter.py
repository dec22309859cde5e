"""Which navdata datagrams a client believes: the rules, with no socket and no clock.

`NavdataFilter.receive(data, host, port, now_s)` takes one datagram and returns what
became of it, as events in the order they happened: dropped (and why), held for a second
packet, a restarted counter, a reboot, accepted packets. The asyncio adapter
(``transport.navdata.NavdataChannel``) logs and publishes them; the bench's client model
(``bench.links.NavdataLink``) runs the same rules in virtual time.

The rules:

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
confirmed by more than one packet.
"""

from __future__ import annotations

from dataclasses import dataclass

from ardrone_autoland.errors import ProtocolError
from ardrone_autoland.protocol.navdata import (
    AIRBORNE_STATES,
    LANDED_STATES,
    TRANSITION_STATES,
    DroneState,
    Navdata,
    parse_navdata,
    sequence_is_newer,
)

__all__ = [
    "CONFIRM_PACKETS",
    "REBOOT_MAX_SEQUENCE",
    "RESTART_QUIET_S",
    "SEQUENCE_JUMP_MARGIN",
    "SEQUENCE_JUMP_RATE_HZ",
    "Accepted",
    "FilterCounts",
    "FilterEvent",
    "Foreign",
    "Held",
    "Invalid",
    "NavdataFilter",
    "Rebooted",
    "Restarted",
    "Stale",
    "Unconfirmed",
    "surprising_changes",
]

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


@dataclass(slots=True)
class FilterCounts:
    """The filter's counters (mutable: the filter counts into them)."""

    received: int = 0
    dropped_old: int = 0
    dropped_jump: int = 0
    dropped_foreign: int = 0
    dropped_invalid: int = 0
    dropped_unconfirmed: int = 0
    sequence_restarts: int = 0
    reboots: int = 0


# --- what became of a datagram ------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class Foreign:
    """Dropped: not from the drone's address and navdata port."""

    host: str
    port: int
    size_bytes: int
    wrong_host: bool


@dataclass(frozen=True, slots=True)
class Invalid:
    """Dropped: failed to parse."""

    error: str
    size_bytes: int


@dataclass(frozen=True, slots=True)
class Stale:
    """Dropped: not newer than the last accepted packet (``jump``: too far ahead)."""

    sequence: int
    last_sequence: int | None
    jump: bool


@dataclass(frozen=True, slots=True)
class Held:
    """A surprising packet, kept until the next one confirms it."""

    sequence: int
    changes: tuple[str, ...]


@dataclass(frozen=True, slots=True)
class Unconfirmed:
    """Dropped: the held packet, which the next one did not confirm."""

    sequence: int
    changes: tuple[str, ...]


@dataclass(frozen=True, slots=True)
class Restarted:
    """A run of packets on a new counter was believed."""

    sequence: int
    last_sequence: int | None
    packets: int


@dataclass(frozen=True, slots=True)
class Rebooted:
    """The drone rebooted under the client (reported before the packet that shows it)."""

    reason: str


@dataclass(frozen=True, slots=True)
class Accepted:
    """A packet to publish. ``restored``: the first one after the link was marked lost."""

    navdata: Navdata
    received_s: float
    restored: bool


FilterEvent = Foreign | Invalid | Stale | Held | Unconfirmed | Restarted | Rebooted | Accepted


class NavdataFilter:
    """The client's navdata acceptance rules as a state machine; time is an argument.

    `host` and `source_port` are where the drone's navdata comes from; `timeout_s` how
    long without a valid packet counts as a lost link (counted from `started_s` until the
    first one). The filter counts into `counts` (a new `FilterCounts` by default).
    """

    def __init__(
        self,
        host: str,
        source_port: int,
        *,
        timeout_s: float,
        started_s: float,
        counts: FilterCounts | None = None,
    ) -> None:
        self.host = host
        self.source_port = source_port
        self.timeout_s = timeout_s
        self.started_s = started_s
        self.counts = counts if counts is not None else FilterCounts()
        self.last_valid_s: float | None = None
        self.last_sequence: int | None = None
        self._last_nav: Navdata | None = None
        self._left_bootstrap = False
        self._lost = False
        # A surprising packet waiting for its confirmation, and a run of packets on a
        # counter far from ours waiting for theirs (with arrival times).
        self._held: Navdata | None = None
        self._restart_run: list[tuple[Navdata, float]] = []

    # -- the link ----------------------------------------------------------------------------

    def link_lost(self, now_s: float) -> bool:
        """Whether nothing valid arrived for `timeout_s` (counting from start)."""
        return now_s - self._since_s() > self.timeout_s

    def link_deadline_s(self) -> float:
        """When the link counts as lost if nothing valid arrives before."""
        return self._since_s() + self.timeout_s

    def mark_lost(self) -> bool:
        """Note that the link was declared lost; True the first time since a valid packet."""
        if self._lost:
            return False
        self._lost = True
        return True

    def _since_s(self) -> float:
        return self.last_valid_s if self.last_valid_s is not None else self.started_s

    # -- receiving ---------------------------------------------------------------------------

    def receive(self, data: bytes, host: str, port: int, now_s: float) -> list[FilterEvent]:
        """What became of one datagram from `host`:`port` that arrived at `now_s`."""
        counts = self.counts
        if host != self.host or port != self.source_port:
            counts.dropped_foreign += 1
            return [Foreign(host, port, len(data), wrong_host=host != self.host)]
        try:
            navdata = parse_navdata(data)
        except ProtocolError as exc:
            counts.dropped_invalid += 1
            return [Invalid(str(exc), len(data))]
        events: list[FilterEvent] = []
        if self.link_lost(now_s):
            # After a silence the drone may have rebooted and restarted its counter.
            self.last_sequence = None
        verdict = self._sequence_verdict(navdata, now_s)
        if verdict == "new":
            self._restart_run.clear()
            self._accept(navdata, now_s, events, confirmed=False)
            return events
        if self._restart_confirmed(navdata, now_s):
            self._restart(navdata, now_s, events, behind=verdict == "old")
            return events
        if verdict == "jump":
            counts.dropped_jump += 1
        else:
            counts.dropped_old += 1
        events.append(Stale(navdata.sequence, self.last_sequence, jump=verdict == "jump"))
        return events

    def _jump_bound(self, since_s: float | None, now_s: float) -> float:
        elapsed_s = 0.0 if since_s is None else max(0.0, now_s - since_s)
        return SEQUENCE_JUMP_MARGIN + SEQUENCE_JUMP_RATE_HZ * elapsed_s

    def _sequence_verdict(self, navdata: Navdata, now_s: float) -> str:
        """``new``, ``old`` (not newer: a late or duplicated datagram, or a counter that
        restarted) or ``jump`` (further ahead than the drone can send)."""
        last = self.last_sequence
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
        return len(run) >= CONFIRM_PACKETS and now_s - self._since_s() >= RESTART_QUIET_S

    def _restart(
        self, navdata: Navdata, now_s: float, events: list[FilterEvent], *, behind: bool
    ) -> None:
        run = [n for n, _ in self._restart_run]
        self._restart_run = []
        self.counts.sequence_restarts += 1
        bootstrap = self._left_bootstrap and all(
            n.state & DroneState.NAVDATA_BOOTSTRAP for n in run
        )
        events.append(Restarted(navdata.sequence, self.last_sequence, len(run)))
        if (behind and navdata.sequence < REBOOT_MAX_SEQUENCE) or bootstrap:
            self._reboot(
                f"navdata counter restarted at {run[0].sequence} (was {self.last_sequence})"
                + (" with bootstrap navdata" if bootstrap else ""),
                events,
            )
        self._accept(navdata, now_s, events, confirmed=True)

    def _accept(
        self, navdata: Navdata, now_s: float, events: list[FilterEvent], *, confirmed: bool
    ) -> None:
        kinds = surprising_changes(self._last_nav, navdata)
        held = self._held
        self._held = None
        if kinds and not confirmed:
            if held is None or not (surprising_changes(self._last_nav, held) & kinds):
                if held is not None:
                    self._drop_unconfirmed(held, events)
                self._held = navdata
                events.append(Held(navdata.sequence, tuple(sorted(kinds))))
                return
            # A second packet agrees: the change is real. The first one goes out too.
            if "bootstrap" in kinds and self._left_bootstrap:
                self._reboot("bootstrap navdata again: the drone restarted", events)
            if sequence_is_newer(navdata.sequence, held.sequence):
                self._publish(held, now_s, events)
        elif held is not None:
            self._drop_unconfirmed(held, events)
        self._publish(navdata, now_s, events)

    def _drop_unconfirmed(self, held: Navdata, events: list[FilterEvent]) -> None:
        self.counts.dropped_unconfirmed += 1
        changes = tuple(sorted(surprising_changes(self._last_nav, held)))
        events.append(Unconfirmed(held.sequence, changes))

    def _publish(self, navdata: Navdata, now_s: float, events: list[FilterEvent]) -> None:
        self.last_sequence = navdata.sequence
        self._last_nav = navdata
        if not navdata.state & DroneState.NAVDATA_BOOTSTRAP:
            self._left_bootstrap = True
        self.last_valid_s = now_s
        self.counts.received += 1
        restored, self._lost = self._lost, False
        events.append(Accepted(navdata, now_s, restored))

    def _reboot(self, reason: str, events: list[FilterEvent]) -> None:
        self.counts.reboots += 1
        # After a reboot the drone is back in bootstrap until someone configures it.
        self._left_bootstrap = False
        events.append(Rebooted(reason))
