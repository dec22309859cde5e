"""AT commands (UDP 5556): typed values, ``encode`` / ``pack`` / ``decode``. Sans-IO.

The wire format is ASCII text, one command per ``\\r``: ``AT*NAME=<seq>,<arg>,...\\r``.
Integers are decimal, strings are double-quoted, and floats travel as the decimal of
their IEEE-754 single-precision bits read as a signed int32 (the SDK's ``*(int*)&f``
trick): ``-0.8 -> -1085485875``, ``0.5 -> 1056964608``. Formats follow the Parrot SDK
(``ARDroneLib/Soft/Common/at_msgs.h`` and the developer guide, section 6).

Command values validate themselves when built (``AtCommandError`` for NaN, infinities,
out-of-range values, quotes or control characters in strings), so nothing invalid can
reach the wire; ``decode`` reuses the same validation for the fake drone.
"""

from __future__ import annotations

import math
import re
import struct
from collections.abc import Iterable
from dataclasses import dataclass

from ardrone_autoland.errors import AtCommandError

__all__ = [
    "AT_PORT",
    "CTRL_MODE_ACK",
    "CTRL_MODE_GET_CONFIG",
    "EMERGENCY",
    "HOVER",
    "LAND",
    "MAX_DATAGRAM_BYTES",
    "NAVDATA_PORT",
    "REF_BASE",
    "REF_EMERGENCY_BIT",
    "REF_TAKEOFF_BIT",
    "TAKEOFF",
    "VIDEO_PORT",
    "Anim",
    "AtCommand",
    "Calib",
    "Comwdg",
    "Config",
    "ConfigIds",
    "Ctrl",
    "Ftrim",
    "Led",
    "Pcmd",
    "PcmdMag",
    "Ref",
    "decode",
    "encode",
    "float_to_int32",
    "int32_to_float",
    "pack",
]

AT_PORT = 5556
NAVDATA_PORT = 5554
VIDEO_PORT = 5555

# The drone's AT receive buffer is 1024 bytes: a longer datagram is truncated by it.
MAX_DATAGRAM_BYTES = 1024

# Bits 18, 20, 22, 24 and 28 must always be set in AT*REF (SDK developer guide 6.5).
REF_BASE = (1 << 18) | (1 << 20) | (1 << 22) | (1 << 24) | (1 << 28)
REF_TAKEOFF_BIT = 1 << 9
REF_EMERGENCY_BIT = 1 << 8

# AT*CTRL modes used by the configuration handshake (SDK ``ARDRONE_CONTROL_MODE``).
CTRL_MODE_GET_CONFIG = 4
CTRL_MODE_ACK = 5

_PCMD_PROGRESSIVE = 1 << 0
_PCMD_COMBINED_YAW = 1 << 1
_PCMD_ABSOLUTE_CONTROL = 1 << 2

_INT32_MIN = -(2**31)
_INT32_MAX = 2**31 - 1
_UINT32_MAX = 2**32 - 1

_F32 = struct.Struct("<f")
_I32 = struct.Struct("<i")


def float_to_int32(value: float) -> int:
    """The IEEE-754 single-precision bits of ``value`` read as a signed int32."""
    try:
        return int(_I32.unpack(_F32.pack(value))[0])
    except (OverflowError, struct.error) as exc:
        raise AtCommandError(f"{value!r} does not fit a float32") from exc


def int32_to_float(bits: int) -> float:
    """Inverse of :func:`float_to_int32`: the float32 whose bits are ``bits``."""
    if not _INT32_MIN <= bits <= _INT32_MAX:
        raise AtCommandError(f"{bits} is not an int32")
    return float(_F32.unpack(_I32.pack(bits))[0])


# -- validation shared by construction and decode ---------------------------------------


def _unit(name: str, value: float) -> None:
    if not isinstance(value, int | float) or isinstance(value, bool):
        raise AtCommandError(f"{name} must be a number, got {value!r}")
    if math.isnan(value) or not -1.0 <= value <= 1.0:
        raise AtCommandError(f"{name} must be in [-1, 1], got {value!r}")


def _finite(name: str, value: float, *, minimum: float | None = None) -> None:
    if not isinstance(value, int | float) or isinstance(value, bool):
        raise AtCommandError(f"{name} must be a number, got {value!r}")
    if not math.isfinite(value):
        raise AtCommandError(f"{name} must be finite, got {value!r}")
    if minimum is not None and value < minimum:
        raise AtCommandError(f"{name} must be >= {minimum}, got {value!r}")
    try:
        _F32.pack(value)
    except OverflowError as exc:
        raise AtCommandError(f"{name} does not fit a float32: {value!r}") from exc


def _int(name: str, value: int, *, minimum: int = _INT32_MIN) -> None:
    if not isinstance(value, int) or isinstance(value, bool):
        raise AtCommandError(f"{name} must be an int, got {value!r}")
    if not minimum <= value <= _INT32_MAX:
        raise AtCommandError(f"{name} must be in [{minimum}, {_INT32_MAX}], got {value}")


def _text(name: str, value: str) -> None:
    if not isinstance(value, str):
        raise AtCommandError(f"{name} must be a str, got {value!r}")
    # A quote would end the string early and CR/LF would end the command: the drone
    # would then execute the remainder as a different command.
    if '"' in value or any(ord(c) < 0x20 or ord(c) == 0x7F for c in value):
        raise AtCommandError(f"{name} may not contain quotes or control characters: {value!r}")


# -- command values -----------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class Ref:
    """AT*REF: take off (``takeoff=True``), land (``False``), toggle emergency."""

    takeoff: bool = False
    emergency: bool = False

    @property
    def value(self) -> int:
        """The integer sent on the wire (base bits always set)."""
        return (
            REF_BASE
            | (REF_TAKEOFF_BIT if self.takeoff else 0)
            | (REF_EMERGENCY_BIT if self.emergency else 0)
        )


@dataclass(frozen=True, slots=True)
class Pcmd:
    """AT*PCMD: attitude command, each axis a fraction of its configured maximum.

    ``progressive=False`` sends flag 0, which the drone treats as "hover" (auto-stabilise
    on optical flow) and ignores the four numbers. Pitch < 0 flies forward, roll > 0 right,
    gaz > 0 climbs, yaw > 0 turns clockwise (seen from above), as in the SDK.
    """

    roll: float = 0.0
    pitch: float = 0.0
    gaz: float = 0.0
    yaw: float = 0.0
    progressive: bool = True
    combined_yaw: bool = False
    absolute_control: bool = False

    def __post_init__(self) -> None:
        for name in ("roll", "pitch", "gaz", "yaw"):
            _unit(name, getattr(self, name))

    @property
    def flag(self) -> int:
        return _flag(self.progressive, self.combined_yaw, self.absolute_control)


@dataclass(frozen=True, slots=True)
class PcmdMag:
    """AT*PCMD_MAG: PCMD plus the controller's magnetometer heading.

    ``psi`` is the normalised heading in [-1, 1] (-1 = -180 deg); ``psi_accuracy`` its
    accuracy in the same units (finite, >= 0).
    """

    roll: float = 0.0
    pitch: float = 0.0
    gaz: float = 0.0
    yaw: float = 0.0
    progressive: bool = True
    combined_yaw: bool = False
    absolute_control: bool = False
    psi: float = 0.0
    psi_accuracy: float = 0.0

    def __post_init__(self) -> None:
        for name in ("roll", "pitch", "gaz", "yaw", "psi"):
            _unit(name, getattr(self, name))
        _finite("psi_accuracy", self.psi_accuracy, minimum=0.0)

    @property
    def flag(self) -> int:
        return _flag(self.progressive, self.combined_yaw, self.absolute_control)


@dataclass(frozen=True, slots=True)
class Ftrim:
    """AT*FTRIM: flat trim (only on the ground, on a level surface)."""


@dataclass(frozen=True, slots=True)
class Calib:
    """AT*CALIB: calibrate a device (0 = magnetometer; only in flight)."""

    device: int = 0

    def __post_init__(self) -> None:
        _int("device", self.device, minimum=0)


@dataclass(frozen=True, slots=True)
class Config:
    """AT*CONFIG: set one configuration key, e.g. ``general:navdata_demo`` = ``TRUE``."""

    key: str
    value: str

    def __post_init__(self) -> None:
        _text("key", self.key)
        _text("value", self.value)
        if not self.key:
            raise AtCommandError("config key must not be empty")


@dataclass(frozen=True, slots=True)
class ConfigIds:
    """AT*CONFIG_IDS: the multiconfig ids that must precede each session-level CONFIG."""

    session_id: str
    user_id: str
    application_id: str

    def __post_init__(self) -> None:
        _text("session_id", self.session_id)
        _text("user_id", self.user_id)
        _text("application_id", self.application_id)


@dataclass(frozen=True, slots=True)
class Ctrl:
    """AT*CTRL: control mode (5 = ACK a config command, 4 = send the config file)."""

    mode: int
    arg: int = 0

    def __post_init__(self) -> None:
        _int("mode", self.mode)
        _int("arg", self.arg)


@dataclass(frozen=True, slots=True)
class Comwdg:
    """AT*COMWDG: reset the communication watchdog (state bit 30)."""


@dataclass(frozen=True, slots=True)
class Led:
    """AT*LED: play LED animation ``animation`` at ``frequency_hz`` for ``duration_s``."""

    animation: int
    frequency_hz: float
    duration_s: int

    def __post_init__(self) -> None:
        _int("animation", self.animation, minimum=0)
        _finite("frequency_hz", self.frequency_hz, minimum=0.0)
        _int("duration_s", self.duration_s, minimum=0)


@dataclass(frozen=True, slots=True)
class Anim:
    """AT*ANIM: play flight animation ``animation`` for ``duration_s``."""

    animation: int
    duration_s: int

    def __post_init__(self) -> None:
        _int("animation", self.animation, minimum=0)
        _int("duration_s", self.duration_s, minimum=0)


AtCommand = Ref | Pcmd | PcmdMag | Ftrim | Calib | Config | ConfigIds | Ctrl | Comwdg | Led | Anim

HOVER = Pcmd(progressive=False)
TAKEOFF = Ref(takeoff=True)
LAND = Ref()
EMERGENCY = Ref(emergency=True)


def _flag(progressive: bool, combined_yaw: bool, absolute_control: bool) -> int:
    return (
        (_PCMD_PROGRESSIVE if progressive else 0)
        | (_PCMD_COMBINED_YAW if combined_yaw else 0)
        | (_PCMD_ABSOLUTE_CONTROL if absolute_control else 0)
    )


# -- encode -------------------------------------------------------------------------------


def _q(text: str) -> str:
    return f'"{text}"'


def _args(command: AtCommand) -> tuple[str, list[str]]:
    f = float_to_int32
    match command:
        case Ref():
            return "REF", [str(command.value)]
        case Pcmd():
            c = command
            return "PCMD", [str(c.flag), *(str(f(v)) for v in (c.roll, c.pitch, c.gaz, c.yaw))]
        case PcmdMag():
            c2 = command
            values = (c2.roll, c2.pitch, c2.gaz, c2.yaw, c2.psi, c2.psi_accuracy)
            return "PCMD_MAG", [str(c2.flag), *(str(f(v)) for v in values)]
        case Ftrim():
            return "FTRIM", []
        case Calib():
            return "CALIB", [str(command.device)]
        case Config():
            return "CONFIG", [_q(command.key), _q(command.value)]
        case ConfigIds():
            c3 = command
            return "CONFIG_IDS", [_q(c3.session_id), _q(c3.user_id), _q(c3.application_id)]
        case Ctrl():
            return "CTRL", [str(command.mode), str(command.arg)]
        case Comwdg():
            return "COMWDG", []
        case Led():
            c4 = command
            return "LED", [str(c4.animation), str(f(c4.frequency_hz)), str(c4.duration_s)]
        case Anim():
            return "ANIM", [str(command.animation), str(command.duration_s)]
    raise AtCommandError(f"not an AT command: {command!r}")


def encode(command: AtCommand, seq: int) -> bytes:
    """``AT*NAME=<seq>,<args>\\r`` for one command with sequence number ``seq``."""
    if not isinstance(seq, int) or isinstance(seq, bool) or not 0 <= seq <= _UINT32_MAX:
        raise AtCommandError(f"sequence number must be a uint32, got {seq!r}")
    name, args = _args(command)
    return f"AT*{name}={','.join([str(seq), *args])}\r".encode()


def pack(encoded: Iterable[bytes]) -> list[bytes]:
    """Group encoded commands into datagrams of at most 1024 bytes, in order.

    A command is never split across datagrams (the drone parses each datagram on its
    own); a single command longer than the limit raises ``AtCommandError``.
    """
    datagrams: list[bytes] = []
    current = bytearray()
    for cmd in encoded:
        if len(cmd) > MAX_DATAGRAM_BYTES:
            raise AtCommandError(f"AT command of {len(cmd)} bytes exceeds {MAX_DATAGRAM_BYTES}")
        if len(current) + len(cmd) > MAX_DATAGRAM_BYTES:
            datagrams.append(bytes(current))
            current.clear()
        current += cmd
    if current:
        datagrams.append(bytes(current))
    return datagrams


# -- decode (the fake drone's side) -------------------------------------------------------

_COMMAND_RE = re.compile(r"AT\*([A-Z_]+)=(.*)", re.DOTALL)
# One argument: a quoted string without quotes, or a decimal integer.
_ARG_RE = re.compile(r'"([^"]*)"|(-?[0-9]{1,11})')

# name -> argument kinds after the sequence number: i = int, f = float-as-int32, s = string
_SIGNATURES: dict[str, str] = {
    "REF": "i",
    "PCMD": "iffff",
    "PCMD_MAG": "iffffff",
    "FTRIM": "",
    "CALIB": "i",
    "CONFIG": "ss",
    "CONFIG_IDS": "sss",
    "CTRL": "ii",
    "COMWDG": "",
    "LED": "ifi",
    "ANIM": "ii",
}


def _split_args(text: str, where: str) -> list[tuple[str | None, int | None]]:
    """Split ``a,b,"c,d"`` into (string, None) / (None, int) tuples; strings may hold commas."""
    out: list[tuple[str | None, int | None]] = []
    pos = 0
    while True:
        m = _ARG_RE.match(text, pos)
        if m is None:
            raise AtCommandError(f"{where}: malformed argument at {text[pos:]!r}")
        if m.group(1) is not None:
            out.append((m.group(1), None))
        else:
            out.append((None, int(m.group(2))))
        pos = m.end()
        if pos == len(text):
            return out
        if text[pos] != ",":
            raise AtCommandError(f"{where}: expected ',' at {text[pos:]!r}")
        pos += 1


def _decode_one(line: str) -> tuple[int, AtCommand]:
    m = _COMMAND_RE.fullmatch(line)
    if m is None:
        raise AtCommandError(f"not an AT command: {line!r}")
    name, rest = m.group(1), m.group(2)
    if name not in _SIGNATURES:
        raise AtCommandError(f"unknown AT command {name!r}")
    kinds = _SIGNATURES[name]
    raw = _split_args(rest, name)
    if len(raw) != len(kinds) + 1:
        raise AtCommandError(f"AT*{name} takes {len(kinds) + 1} arguments, got {len(raw)}")
    _, seq = raw[0]
    if seq is None or not 0 <= seq <= _UINT32_MAX:
        raise AtCommandError(f"AT*{name}: bad sequence number in {line!r}")
    values: list[int | float | str] = []
    for kind, (s, i) in zip(kinds, raw[1:], strict=True):
        if kind == "s":
            if s is None:
                raise AtCommandError(f"AT*{name}: expected a quoted string in {line!r}")
            values.append(s)
            continue
        if i is None:
            raise AtCommandError(f"AT*{name}: expected an integer in {line!r}")
        if kind == "f":
            values.append(int32_to_float(i))
        elif kind == "i":
            # REF and CALIB values may be written unsigned by some clients; the rest signed.
            if not _INT32_MIN <= i <= _UINT32_MAX:
                raise AtCommandError(f"AT*{name}: {i} does not fit 32 bits")
            values.append(i)
    return seq, _build(name, values)


def _build(name: str, v: list[int | float | str]) -> AtCommand:
    # The constructors validate ranges and raise AtCommandError on bad values.
    def flags(flag: object) -> tuple[bool, bool, bool]:
        assert isinstance(flag, int)
        if not 0 <= flag <= 7:
            raise AtCommandError(f"AT*{name}: unknown flag bits in {flag}")
        return (
            bool(flag & _PCMD_PROGRESSIVE),
            bool(flag & _PCMD_COMBINED_YAW),
            bool(flag & _PCMD_ABSOLUTE_CONTROL),
        )

    if name == "REF":
        value = int(v[0])
        # The firmware only looks at bits 9 and 8, so a bare 512 still takes off.
        return Ref(takeoff=bool(value & REF_TAKEOFF_BIT), emergency=bool(value & REF_EMERGENCY_BIT))
    if name == "PCMD":
        p, c, a = flags(v[0])
        r, pi, g, y = (float(x) for x in v[1:5])
        return Pcmd(r, pi, g, y, progressive=p, combined_yaw=c, absolute_control=a)
    if name == "PCMD_MAG":
        p, c, a = flags(v[0])
        r, pi, g, y, psi, acc = (float(x) for x in v[1:7])
        return PcmdMag(r, pi, g, y, p, c, a, psi=psi, psi_accuracy=acc)
    if name == "FTRIM":
        return Ftrim()
    if name == "CALIB":
        return Calib(int(v[0]))
    if name == "CONFIG":
        return Config(str(v[0]), str(v[1]))
    if name == "CONFIG_IDS":
        return ConfigIds(str(v[0]), str(v[1]), str(v[2]))
    if name == "CTRL":
        return Ctrl(int(v[0]), int(v[1]))
    if name == "COMWDG":
        return Comwdg()
    if name == "LED":
        return Led(int(v[0]), float(v[1]), int(v[2]))
    return Anim(int(v[0]), int(v[1]))


def decode(datagram: bytes) -> list[tuple[int, AtCommand]]:
    """Parse a datagram of ``\\r``-terminated AT commands into ``(seq, command)`` pairs.

    Malformed text of any kind raises ``AtCommandError``; the caller (the fake drone)
    decides whether to drop the datagram.
    """
    try:
        text = datagram.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise AtCommandError(f"AT datagram is not UTF-8 text: {exc}") from exc
    if not text:
        return []
    if not text.endswith("\r"):
        raise AtCommandError(f"AT datagram does not end with \\r: {text[-40:]!r}")
    return [_decode_one(line) for line in text[:-1].split("\r")]
