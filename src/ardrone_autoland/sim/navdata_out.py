"""The fake drone's navdata side, pure: which mode, which state bits, which packet.

Firmware behaviour (Parrot SDK 2.0 developer guide, section 7.1):

* Bootstrap: until the client sets ``general:navdata_demo`` the drone sends header-only
  packets (state bit 11 set), at the demo rate here.
* Demo (``general:navdata_demo`` TRUE): the demo option only, 15 times a second, bit 10.
* Full (FALSE): every option, 200 times a second (the firmware's control loop rate).
"""

from __future__ import annotations

import enum
import functools
import math
import struct

from ardrone_autoland.protocol import navdata as nd
from ardrone_autoland.sim.commands import CommandState
from ardrone_autoland.sim.dynamics import SimState
from ardrone_autoland.sim.sensors import SensorReading

BATTERY_LOW_PCT = 20  # VBAT_LOW: the 2.0 warns around 20 % (general:vbat_min 9 V)

# Bits that a healthy drone always has set (compare the real capture's 0x4F8000D0):
# video (1) and vision (2) enabled, altitude control (4), camera ready (7), PIC version
# ok (23), AT codec / navdata / video / acquisition threads on (24-27).
_ALWAYS = (1 << 1) | (1 << 2) | (1 << 4) | (1 << 7) | (1 << 23) | (0xF << 24)
_FLYING = 1 << 0
_ACK = 1 << 6
_DEMO = 1 << 10
_BOOTSTRAP = 1 << 11
_COM_LOST = 1 << 13
_VBAT_LOW = 1 << 15
_COM_WATCHDOG = 1 << 30
_EMERGENCY = 1 << 31


class Mode(enum.Enum):
    BOOTSTRAP = "bootstrap"
    DEMO = "demo"
    FULL = "full"


def mode(commands: CommandState) -> Mode:
    if not commands.navdata_configured:
        return Mode.BOOTSTRAP
    return Mode.DEMO if commands.navdata_demo else Mode.FULL


def state_bits(
    state: SimState, commands: CommandState, now_s: float, *, video_connected: bool = False
) -> int:
    """The 32 state bits for the true ``state`` and the AT side at ``now_s``."""
    bits = _ALWAYS
    if state.is_flying:
        bits |= _FLYING
    if commands.ack:
        bits |= _ACK
    m = mode(commands)
    if m is Mode.DEMO:
        bits |= _DEMO
    elif m is Mode.BOOTSTRAP:
        bits |= _BOOTSTRAP
    if commands.link_lost(now_s):
        bits |= _COM_LOST
    if state.battery_pct < BATTERY_LOW_PCT:
        bits |= _VBAT_LOW
    if commands.com_watchdog(now_s):
        bits |= _COM_WATCHDOG
    if state.emergency:
        bits |= _EMERGENCY
    return bits


def demo_option(reading: SensorReading, *, num_frames: int = 0) -> nd.Demo:
    return nd.Demo(
        ctrl_state=nd.CtrlState(int(reading.ctrl_state)),
        ctrl_minor=0,
        battery_pct=reading.battery_pct,
        theta_rad=reading.theta_rad,
        phi_rad=reading.phi_rad,
        psi_rad=reading.psi_rad,
        altitude_m=reading.altitude_m,
        vx_m_s=reading.vx_m_s,
        vy_m_s=reading.vy_m_s,
        vz_m_s=reading.vz_m_s,
        num_frames=num_frames,
    )


# The GPS block (27) of firmware 2.4.8 is 216 bytes with its prefix (real capture).
_GPS_PAYLOAD_BYTES = 212


@functools.cache
def _zero_blocks() -> tuple[nd.NavdataOption, ...]:
    """Options 2..27 with all-zero payloads of their firmware sizes.

    The fake does not model the raw sensors, PWM or vision internals; a full packet still
    carries every block at its real size so clients that parse the full layout see it.
    """
    blocks: list[nd.NavdataOption] = []
    for tag, cls in sorted(nd.OPTION_TYPES.items()):
        if tag < 2:
            continue
        layout = getattr(cls, "LAYOUT", None)
        if layout is None:
            size = _GPS_PAYLOAD_BYTES if tag == 27 else 0
        else:
            fmt = "<" + "".join(
                code if code.endswith("s") else f"{math.prod(shape)}{code}"
                for _, code, shape in layout
            )
            size = struct.calcsize(fmt)
        if size:
            blocks.append(nd.RawOption(tag, bytes(size)))
    return tuple(blocks)


def packet(
    reading: SensorReading,
    *,
    state_bits: int,
    sequence: int,
    mode: Mode,
    time_s: float,
    num_frames: int = 0,
) -> bytes:
    """One navdata datagram for ``mode`` (header and checksum only in bootstrap)."""
    state = nd.DroneState(state_bits & 0xFFFFFFFF)
    sequence &= 0xFFFFFFFF
    if mode is Mode.BOOTSTRAP:
        return nd.build_navdata(nd.Navdata.bootstrap(state, sequence))
    demo = demo_option(reading, num_frames=num_frames)
    if mode is Mode.DEMO:
        return nd.build_navdata(nd.Navdata.with_demo(state, sequence, demo))
    # The time block has 11 bits of seconds: it wraps after 2048 s like the firmware clock.
    options = (demo, nd.Time(time_s % 2048.0), *_zero_blocks())
    return nd.build_navdata(nd.Navdata(state, sequence, 0, options))
