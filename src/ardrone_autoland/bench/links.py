"""The network and the client, in virtual time: what the sockets and the Drone client do
between the fake drone's bytes and the ground-station core.

Drone to ground: navdata datagrams (with the scenario's :class:`~ardrone_autoland.sim.
faults.NavdataFaults`) through the client's drop rules; video bytes (with
:class:`~ardrone_autoland.sim.faults.VideoFaults`, TCP order, the client's reconnect).
Ground to drone: the client's command state (REF take-off and emergency bits, the current
PCMD) repeated every 30 ms, encoded, packed and delayed (:class:`~ardrone_autoland.sim.
faults.AtFaults`).
"""

from __future__ import annotations

import heapq
from collections import deque
from collections.abc import Iterable
from dataclasses import dataclass

from ardrone_autoland.protocol import at
from ardrone_autoland.protocol import navdata as nd
from ardrone_autoland.protocol.at_state import KEEPALIVE_PERIOD_S, PCMD_HOLD_S, AtCommandState
from ardrone_autoland.protocol.navdata_filter import Accepted, NavdataFilter
from ardrone_autoland.sim.faults import AtFaults, FrameFate, NavdataFaults, VideoFaults
from ardrone_autoland.sim.scenario import Scenario

# The client's first reconnect delay after a dropped video connection
# (transport.video.VideoChannel reconnect_min_s, Drone(video_reconnect_min_s=0.1)).
VIDEO_RECONNECT_S = 0.1
EMERGENCY_HOLD_S = 1.0  # Drone.emergency(hold_s=1.0)
NAVDATA_TIMEOUT_S = 1.0  # Drone(navdata_timeout_s=1.0)
DRONE_HOST = "192.168.1.1"  # where the client expects navdata from, and where it comes from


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
    video_frames_replaced: int = 0  # the client's: a newer frame arrived during detection
    at_lost: int = 0

    def as_dict(self) -> dict[str, int]:
        return {name: getattr(self, name) for name in self.__slots__}


class NavdataLink:
    """Navdata datagrams from the drone to the client, and the client's acceptance rules
    (:class:`~ardrone_autoland.protocol.navdata_filter.NavdataFilter`, as in
    ``transport.navdata.NavdataChannel``)."""

    def __init__(self, scenario: Scenario, stats: FaultStats) -> None:
        self.faults = NavdataFaults(scenario, scenario.rng("navdata"), stats)
        self.stats = stats
        self._heap: list[tuple[float, int, bytes]] = []
        self._n = 0
        self.filter = NavdataFilter(
            DRONE_HOST, at.NAVDATA_PORT, timeout_s=NAVDATA_TIMEOUT_S, started_s=0.0
        )

    def send(self, now_s: float, packet: bytes) -> None:
        out, delay_s = self.faults.apply(packet)
        for datagram in out:
            self._n += 1
            heapq.heappush(self._heap, (now_s + delay_s, self._n, datagram))

    def received(self, now_s: float) -> list[tuple[float, nd.Navdata]]:
        """The packets the client accepts by ``now_s``, with their arrival times."""
        out = []
        while self._heap and self._heap[0][0] <= now_s + 1e-12:
            t_s, _, data = heapq.heappop(self._heap)
            for event in self.filter.receive(data, DRONE_HOST, at.NAVDATA_PORT, t_s):
                if isinstance(event, Accepted):
                    out.append((t_s, event.navdata))
        counts = self.filter.counts
        self.stats.navdata_dropped_invalid = counts.dropped_invalid
        self.stats.navdata_dropped_old = counts.dropped_old
        return out


class VideoLink:
    """The video TCP stream: the server's faults, TCP order, the client's reconnect."""

    def __init__(self, scenario: Scenario, stats: FaultStats) -> None:
        self.faults = VideoFaults(scenario, scenario.rng("video"), stats)
        self.connection = 1
        self.connected = True
        self.reconnect_s = 0.0
        self._queue: deque[tuple[float, int, bytes]] = deque()
        self._last_due_s = 0.0

    def frame_due(self, now_s: float) -> bool:
        """Whether the drone sends a frame now (False: stalled or disconnected)."""
        if not self.connected:
            if now_s < self.reconnect_s:
                return False  # the server's video loop is gone: nothing is drawn
            self.connected = True
            self.connection += 1
        fate = self.faults.next_frame(now_s)
        if fate is FrameFate.DISCONNECT:
            self.connected = False
            self.reconnect_s = now_s + VIDEO_RECONNECT_S
            self._queue.clear()  # in flight on the dropped connection: lost
        return fate is FrameFate.SEND

    def send(self, now_s: float, data: bytes) -> None:
        """The encoded bytes of the frame :meth:`frame_due` allowed."""
        data = self.faults.corrupt(data)
        due = max(self._last_due_s, now_s + self.faults.delay_s())  # TCP keeps the order
        self._last_due_s = due
        self._queue.append((due, self.connection, data))

    def received(self, now_s: float) -> list[tuple[float, int, bytes]]:
        """(arrival time, connection, bytes) delivered by ``now_s``."""
        out = []
        while self._queue and self._queue[0][0] <= now_s + 1e-12:
            out.append(self._queue.popleft())
        return out


class AtLink:
    """AT datagrams from the client to the drone, with the scenario's loss and delay."""

    def __init__(self, scenario: Scenario, stats: FaultStats) -> None:
        self.faults = AtFaults(scenario, scenario.rng("at"), stats)
        self._heap: list[tuple[float, int, bytes]] = []
        self._n = 0

    def send(self, now_s: float, datagram: bytes) -> None:
        delay_s = self.faults.apply()
        if delay_s is None:
            return
        self._n += 1
        heapq.heappush(self._heap, (now_s + delay_s, self._n, datagram))

    def received(self, now_s: float) -> list[tuple[float, bytes]]:
        out = []
        while self._heap and self._heap[0][0] <= now_s + 1e-12:
            t_s, _, datagram = heapq.heappop(self._heap)
            out.append((t_s, datagram))
        return out


class ClientCommands:
    """The Drone client's commands (``drone.Drone`` over ``transport.at.AtChannel``) on the
    client's command state (:class:`~ardrone_autoland.protocol.at_state.AtCommandState`):
    REF with the take-off bit and a held emergency bit, and the current PCMD, sent when
    they change and repeated every 30 ms; a PCMD not renewed within 1 s becomes hover."""

    def __init__(self, link: AtLink, *, fly: bool = False) -> None:
        self.link = link
        self.state = AtCommandState(keepalive_period_s=KEEPALIVE_PERIOD_S, pcmd_hold_s=PCMD_HOLD_S)
        self.state.set_fly(fly)
        self.state.start_keepalive(0.0)

    @property
    def fly(self) -> bool:
        return self.state.fly

    @property
    def pcmd(self) -> at.Pcmd:
        return self.state.pcmd

    def send(self, now_s: float, commands: Iterable[at.AtCommand]) -> None:
        """Encode ``commands`` with the next sequence numbers and send them now."""
        for datagram in at.pack(self.state.number(commands)):
            self.link.send(now_s, datagram)

    def set_pcmd(self, pcmd: at.Pcmd, now_s: float) -> None:
        self.state.set_pcmd(pcmd, now_s)
        self.send(now_s, [pcmd])

    def set_fly(self, fly: bool, now_s: float) -> None:
        self.state.set_fly(fly)
        self.send(now_s, self.state.state(now_s))

    # Drone.takeoff, land and emergency send an extra datagram or two the bench does not
    # (a PCMD before the REF); the stored bench results are flown without them.
    def takeoff(self, now_s: float) -> None:
        self.state.clear_emergency()
        self.state.set_pcmd(at.HOVER, now_s)
        self.set_fly(True, now_s)

    def land(self, now_s: float) -> None:
        self.state.set_pcmd(at.HOVER, now_s)
        self.set_fly(False, now_s)

    def emergency(self, now_s: float, emergency_now: bool | None) -> None:
        self.state.pulse_emergency(now_s + EMERGENCY_HOLD_S, was_emergency=emergency_now)
        self.set_fly(False, now_s)

    def on_navdata(self, state: int, now_s: float) -> None:
        """The SDK's rule: hold the emergency bit until the drone's emergency state changes."""
        self.state.emergency_seen(bool(state & nd.DroneState.EMERGENCY), now_s)

    def keepalive(self, now_s: float) -> None:
        repeated = self.state.keepalive(now_s)
        if repeated is not None:
            self.send(now_s, repeated)
