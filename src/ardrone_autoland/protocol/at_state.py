"""The client's AT command state, with no socket and no clock: what it repeats, and when.

The drone drops to hover after 2 s without a command (its link watchdog) and ignores
commands whose sequence number is not newer than the last it took, so every command of a
client, keepalive or not, takes its number from one counter. Between commands the client
repeats REF (the take-off bit, and the emergency bit while a toggle is held) and the
current PCMD every 30 ms (the SDK's period); a PCMD not renewed within its hold falls
back to hover, so a stalled caller cannot leave the drone drifting.

`AtCommandState` is that state; ``transport.at.AtChannel`` sends what it says over UDP
and ``bench.links.ClientCommands`` over the bench's simulated link.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

from ardrone_autoland.protocol.at import HOVER, AtCommand, Pcmd, Ref, encode

__all__ = ["KEEPALIVE_PERIOD_S", "PCMD_HOLD_S", "AtCommandState"]

KEEPALIVE_PERIOD_S = 0.03  # the SDK's AT period
PCMD_HOLD_S = 1.0

# A keepalive is due this much before its time: the bench's virtual clock is a sum of
# float steps, which may land a hair short of the schedule's own sum.
_DUE_SLACK_S = 1e-12


class AtCommandState:
    """REF's take-off and emergency bits, the current PCMD, the sequence counter and the
    keepalive schedule of one client. Time is an argument (seconds, any one clock).

    `pcmd_hold_s` None: a PCMD stays until replaced.
    """

    def __init__(
        self,
        *,
        keepalive_period_s: float = KEEPALIVE_PERIOD_S,
        pcmd_hold_s: float | None = PCMD_HOLD_S,
    ) -> None:
        if not keepalive_period_s > 0:
            raise ValueError("keepalive_period_s must be > 0")
        self.keepalive_period_s = keepalive_period_s
        self.pcmd_hold_s = pcmd_hold_s
        self.pcmd_expiries = 0
        self.next_keepalive_s = 0.0
        self._seq = 0
        self._fly = False
        self._pcmd: Pcmd = HOVER
        self._pcmd_set_s = 0.0
        self._emergency_until_s = -math.inf
        self._emergency_from: bool | None = None

    # -- what is repeated ------------------------------------------------------------------

    @property
    def fly(self) -> bool:
        """Whether REF carries the take-off bit (what was last asked for)."""
        return self._fly

    @property
    def pcmd(self) -> Pcmd:
        return self._pcmd

    @property
    def sequence(self) -> int:
        """The last sequence number used."""
        return self._seq

    def set_fly(self, fly: bool) -> None:
        self._fly = fly

    def set_pcmd(self, pcmd: Pcmd, now_s: float) -> None:
        """Make `pcmd` the current motion command, renewed at `now_s`."""
        self._pcmd = pcmd
        self._pcmd_set_s = now_s

    def ref(self, now_s: float) -> Ref:
        return Ref(takeoff=self._fly, emergency=now_s < self._emergency_until_s)

    def current_pcmd(self, now_s: float) -> Pcmd:
        """The PCMD to send at `now_s`: hover once it was not renewed within the hold
        (`pcmd_expiries` counts those falls)."""
        if (
            self._pcmd is not HOVER
            and self.pcmd_hold_s is not None
            and now_s - self._pcmd_set_s > self.pcmd_hold_s
        ):
            self.pcmd_expiries += 1
            self._pcmd = HOVER
        return self._pcmd

    def state(self, now_s: float) -> tuple[Ref, Pcmd]:
        """REF and the current PCMD: what the keepalive repeats."""
        return self.ref(now_s), self.current_pcmd(now_s)

    # -- the emergency toggle --------------------------------------------------------------

    def pulse_emergency(self, until_s: float, *, was_emergency: bool | None = None) -> None:
        """Hold the REF emergency bit until `until_s`, or until the drone's emergency state
        differs from `was_emergency` (the SDK's rule: set it until the state changes; a
        single datagram could be lost). `was_emergency` None: only the time ends it."""
        self._emergency_until_s = until_s
        self._emergency_from = was_emergency

    def clear_emergency(self) -> None:
        self._emergency_until_s = -math.inf
        self._emergency_from = None

    def emergency_pending(self, now_s: float) -> bool:
        return now_s < self._emergency_until_s

    def emergency_seen(self, emergency: bool, now_s: float) -> bool:
        """The drone's emergency state at `now_s`; True when it shows the held toggle
        taken, which ends the hold (held longer, the bit would toggle back)."""
        if (
            self._emergency_from is not None
            and self.emergency_pending(now_s)
            and emergency != self._emergency_from
        ):
            self.clear_emergency()
            return True
        return False

    # -- numbering and the schedule --------------------------------------------------------

    def number(self, commands: Iterable[AtCommand]) -> list[bytes]:
        """`commands` encoded with the next sequence numbers, in order."""
        encoded = []
        for command in commands:
            self._seq += 1
            encoded.append(encode(command, self._seq))
        return encoded

    def start_keepalive(self, now_s: float) -> None:
        """The first keepalive is due at `now_s`."""
        self.next_keepalive_s = now_s

    def keepalive(self, now_s: float) -> tuple[Ref, Pcmd] | None:
        """What to repeat at `now_s` if a keepalive is due, else None.

        A deadline schedule rather than a period from the last send, so a late wake-up
        does not push every later send back; after a long stall it restarts from now
        instead of bursting to catch up."""
        if now_s < self.next_keepalive_s - _DUE_SLACK_S:
            return None
        state = self.state(now_s)
        self.next_keepalive_s += self.keepalive_period_s
        if self.next_keepalive_s < now_s:
            self.next_keepalive_s = now_s + self.keepalive_period_s
        return state
