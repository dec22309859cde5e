"""Wire faults of a scenario, shared by the fake drone and the socketless harness.

One implementation, so `autoland bench` and `autoland fly --sim` see the same fault pattern
for the same seed.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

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
