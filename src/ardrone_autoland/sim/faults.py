"""Wire faults of a scenario: navdata, video, AT, byte corruption.

One implementation, used by the fake drone (``autoland sim``, ``autoland fly --sim``) and
by the virtual-time bench (``autoland bench``), so both see the same fault pattern for the
same seed.
"""

from __future__ import annotations

from enum import Enum
from typing import Protocol

import numpy as np

from ardrone_autoland.sim.latency import (
    LatencyVariation,
    LatencyWander,
    varied_latency_s,
    wander_step,
)
from ardrone_autoland.sim.scenario import Scenario


class NavdataFaultCounts(Protocol):
    navdata_lost: int
    navdata_corrupted: int
    navdata_duplicated: int
    navdata_reordered: int


class NavdataFaults:
    """Loss, corruption, duplication, reordering and delay of navdata, packet by packet."""

    def __init__(self, scenario: Scenario, rng: np.random.Generator, stats: NavdataFaultCounts):
        self.scenario, self.rng, self.stats = scenario, rng, stats
        self._held: bytes | None = None

    def apply(self, packet: bytes) -> tuple[list[bytes], float]:
        """The datagrams to send for ``packet`` (maybe none) and their delay in seconds."""
        sc, rng, stats = self.scenario, self.rng, self.stats
        # One draw per knob per packet, always in this order, so the fault pattern of a
        # seed does not depend on which other knobs are set.
        u_loss, u_corrupt, u_dup, u_reorder, u_jitter = rng.random(5)
        corrupt_at = int(rng.integers(0, len(packet)))
        corrupt_xor = int(rng.integers(1, 256))
        if u_loss < sc.navdata_loss:
            stats.navdata_lost += 1
            return [], 0.0
        if u_corrupt < sc.navdata_corruption:
            buf = bytearray(packet)
            buf[corrupt_at] ^= corrupt_xor
            packet = bytes(buf)
            stats.navdata_corrupted += 1
        out = [packet]
        if u_dup < sc.navdata_duplication:
            out.append(packet)
            stats.navdata_duplicated += 1
        if self._held is not None:
            # The held-back packet goes out after the newer one: reordered.
            out.append(self._held)
            self._held = None
        elif u_reorder < sc.navdata_reorder:
            self._held = packet
            stats.navdata_reordered += 1
            out = out[1:]
        return out, sc.navdata_latency_s + sc.navdata_jitter_s * float(u_jitter)


class VideoFaultCounts(Protocol):
    video_frames_stalled: int
    video_disconnects: int
    video_bytes_corrupted: int


class FrameFate(Enum):
    SEND = "send"
    STALLED = "stalled"  # no frame this period (a stall started or goes on)
    DISCONNECT = "disconnect"  # the server drops the video connection now


class VideoFaults:
    """Stalls, disconnects, byte corruption and delay of the video stream, frame by frame.

    Per frame period, :meth:`next_frame` decides the frame's fate; for a frame that is
    sent, :meth:`corrupt` may flip one byte of its PaVE bytes and :meth:`delay_s` is its
    extra delay (TCP keeps the order: the sender must not let it overtake the one before).
    """

    def __init__(self, scenario: Scenario, rng: np.random.Generator, stats: VideoFaultCounts):
        self.scenario, self.rng, self.stats = scenario, rng, stats
        self.period_s = 1.0 / scenario.video_fps
        self.stall_until_s = -1.0
        self._u_corrupt = self._u_jitter = 0.0
        d = scenario.dynamics
        self._variation = LatencyVariation(
            scenario.video_latency_walk_std_s,
            d.latency_walk_time_constant_s,
            scenario.video_latency_step_s,
            d.latency_step_rate_hz,
        )
        self._wander = LatencyWander()
        self._wander_rng = scenario.rng("video_latency") if self._variation.active else None
        self._last_frame_s: float | None = None

    def next_frame(self, now_s: float) -> FrameFate:
        sc, stats = self.scenario, self.stats
        # Four draws per frame period whatever happens, in this order (see NavdataFaults).
        u_stall, u_drop, u_corrupt, u_jitter = self.rng.random(4)
        self._u_corrupt, self._u_jitter = float(u_corrupt), float(u_jitter)
        if self._wander_rng is not None:
            dt_s = 0.0 if self._last_frame_s is None else now_s - self._last_frame_s
            self._wander = wander_step(self._wander, self._variation, dt_s, self._wander_rng)
            self._last_frame_s = now_s
        if now_s < self.stall_until_s:
            stats.video_frames_stalled += 1
            return FrameFate.STALLED
        if sc.video_stall_rate_hz > 0.0 and u_stall < sc.video_stall_rate_hz * self.period_s:
            self.stall_until_s = now_s + sc.video_stall_s
            stats.video_frames_stalled += 1
            return FrameFate.STALLED
        if (
            sc.video_disconnect_rate_hz > 0.0
            and u_drop < sc.video_disconnect_rate_hz * self.period_s
        ):
            stats.video_disconnects += 1
            return FrameFate.DISCONNECT
        return FrameFate.SEND

    def corrupt(self, data: bytes) -> bytes:
        """The frame's bytes, maybe with one byte flipped (this frame's draw)."""
        if not data or self._u_corrupt >= self.scenario.video_corruption:
            return data
        buf = bytearray(data)
        buf[int(self.rng.integers(0, len(buf)))] ^= int(self.rng.integers(1, 256))
        self.stats.video_bytes_corrupted += 1
        return bytes(buf)

    def delay_s(self) -> float:
        sc = self.scenario
        base_s = sc.video_latency_s + sc.video_jitter_s * self._u_jitter
        return varied_latency_s(base_s, self._wander) if self._wander_rng is not None else base_s


class AtFaultCounts(Protocol):
    at_lost: int


class AtFaults:
    """Loss and delay of AT datagrams."""

    def __init__(self, scenario: Scenario, rng: np.random.Generator, stats: AtFaultCounts):
        self.scenario, self.rng, self.stats = scenario, rng, stats

    def apply(self) -> float | None:
        """The delay of the next datagram in seconds, or None when it is lost."""
        sc = self.scenario
        if sc.at_loss > 0.0 and self.rng.random() < sc.at_loss:
            self.stats.at_lost += 1
            return None
        return sc.at_latency_s + (
            sc.at_jitter_s * float(self.rng.random()) if sc.at_jitter_s else 0.0
        )
