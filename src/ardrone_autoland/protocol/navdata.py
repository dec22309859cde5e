"""Navdata (UDP 5554): ``parse_navdata`` / ``build_navdata``, state flags, option layouts.

A navdata datagram is a 16-byte header (magic ``0x55667788``, the 32 drone state bits,
sequence number, vision flag), then option blocks ``<tag u16><size u16><payload>`` where
``size`` counts the 4-byte prefix, and last a checksum block (tag ``0xFFFF``, size 8)
holding the 32-bit sum of every byte before it. Everything is little-endian and packed
(no padding), as in the Parrot SDK's ``navdata_common.h``.

Every option id 0..27 has a typed value whose fields follow the SDK structure in order,
with the SDK names in snake_case (arrays become tuples, ``bool_t`` stays an int so odd
values survive a round trip). The layouts are the ones firmware 2.4.8 sends, checked
byte for byte against a real capture: some SDK headers list extra trailing fields
(``pwm`` motor status, magneto background errors, wind ``state_x7/8``) that this
firmware does not send. A block whose size does not match its layout, an unknown id,
or a value that cannot be typed without loss is kept as :class:`RawOption`, so
``build_navdata(parse_navdata(b)) == b`` for any packet that parses.

Wire units exist only inside this module: :class:`Demo`, :class:`Time` and every field
of the other blocks whose unit the SDK documents or the real capture pins down (angles,
altitudes, accelerations, rates, battery voltage, temperature, pressure, wind, headings)
are converted once at parse time and carry the SI unit in their name (``altitude_raw_m``,
``phys_gyros_rad_s``, ...); ``SI_SCALES`` on each class lists the factors. The build is
the exact inverse, so a rebuilt packet is byte-exact. Fields of undocumented unit (raw
sensor LSB, estimator internals) keep the SDK's value and name; see ``navdata_common.h``.
"""

from __future__ import annotations

import math
import struct
import zlib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, fields
from enum import IntEnum, IntFlag
from types import MappingProxyType
from typing import Any, ClassVar, TypeVar

from ardrone_autoland.errors import NavdataError
from ardrone_autoland.protocol._slots import slots_code, slots_function, slots_lines

__all__ = [
    "BOOTSTRAP_SIZE",
    "CHECKSUM_TAG",
    "NAVDATA_MAGIC",
    "NAVDATA_WAKEUP",
    "OPTION_TYPES",
    "AdcDataFrame",
    "Altitude",
    "CtrlState",
    "Demo",
    "DroneState",
    "EulerAngles",
    "Games",
    "Gps",
    "GyrosOffsets",
    "HdvideoStream",
    "KalmanPressure",
    "Magneto",
    "Navdata",
    "NavdataOption",
    "PhysMeasures",
    "PressureRaw",
    "Pwm",
    "RawMeasures",
    "RawOption",
    "RcReferences",
    "References",
    "Time",
    "TrackersSend",
    "Trims",
    "VideoStream",
    "Vision",
    "VisionDetect",
    "VisionOf",
    "VisionPerf",
    "VisionRaw",
    "Watchdog",
    "Wifi",
    "WindSpeed",
    "build_navdata",
    "checksum",
    "parse_navdata",
    "payload_size",
]

NAVDATA_MAGIC = 0x55667788
CHECKSUM_TAG = 0xFFFF
# Header (16) + checksum block (8): what the drone sends in bootstrap mode.
BOOTSTRAP_SIZE = 24
# Sent by the client to UDP 5554 to make the drone start streaming navdata to it.
NAVDATA_WAKEUP = b"\x01\x00\x00\x00"

_HEADER = struct.Struct("<IIII")
_PREFIX = struct.Struct("<HH")
_CHECKSUM_BLOCK = struct.Struct("<HHI")
_U32 = 0xFFFFFFFF


class DroneState(IntFlag):
    """The 32 drone state bits (SDK ``def_ardrone_state_mask_t`` in ``config.h``)."""

    FLYING = 1 << 0  # ARDRONE_FLY_MASK
    VIDEO_ENABLED = 1 << 1
    VISION_ENABLED = 1 << 2
    ANGULAR_SPEED_CONTROL = 1 << 3  # ARDRONE_CONTROL_MASK: 0 euler angles, 1 angular speed
    ALTITUDE_CONTROL = 1 << 4
    USER_FEEDBACK_START = 1 << 5
    COMMAND_ACK = 1 << 6  # ARDRONE_COMMAND_MASK: config/control command acknowledged
    CAMERA_READY = 1 << 7  # ARDRONE_CAMERA_MASK
    TRAVELLING = 1 << 8
    USB_READY = 1 << 9
    NAVDATA_DEMO = 1 << 10
    NAVDATA_BOOTSTRAP = 1 << 11
    MOTORS_PROBLEM = 1 << 12
    COM_LOST = 1 << 13
    SOFTWARE_FAULT = 1 << 14
    BATTERY_LOW = 1 << 15  # ARDRONE_VBAT_LOW
    USER_EMERGENCY_LANDING = 1 << 16  # ARDRONE_USER_EL
    TIMER_ELAPSED = 1 << 17
    MAGNETO_NEEDS_CALIB = 1 << 18
    ANGLES_OUT_OF_RANGE = 1 << 19
    TOO_MUCH_WIND = 1 << 20  # ARDRONE_WIND_MASK
    ULTRASOUND_DEAF = 1 << 21  # ARDRONE_ULTRASOUND_MASK
    CUTOUT_DETECTED = 1 << 22
    PIC_VERSION_OK = 1 << 23
    ATCODEC_THREAD_ON = 1 << 24
    NAVDATA_THREAD_ON = 1 << 25
    VIDEO_THREAD_ON = 1 << 26
    ACQ_THREAD_ON = 1 << 27
    CTRL_WATCHDOG = 1 << 28
    ADC_WATCHDOG = 1 << 29
    COM_WATCHDOG = 1 << 30
    EMERGENCY = 1 << 31


class CtrlState(IntEnum):
    """Major control state: the high 16 bits of the demo ``ctrl_state`` (SDK CTRL_STATES)."""

    DEFAULT = 0
    INIT = 1
    LANDED = 2
    FLYING = 3
    HOVERING = 4
    TEST = 5
    TRANS_TAKEOFF = 6
    TRANS_GOTOFIX = 7
    TRANS_LANDING = 8
    TRANS_LOOPING = 9


# Where the drone is, by ctrl_state: the groups every ground-station decision uses.
LANDED_STATES = frozenset({CtrlState.DEFAULT, CtrlState.INIT, CtrlState.LANDED})
AIRBORNE_STATES = frozenset(
    {CtrlState.FLYING, CtrlState.HOVERING, CtrlState.TRANS_GOTOFIX, CtrlState.TRANS_LOOPING}
)
# On its way up or down: in the air, but not yet (or no longer) under PCMD control.
TRANSITION_STATES = frozenset({CtrlState.TRANS_TAKEOFF, CtrlState.TRANS_LANDING})


def sequence_is_newer(sequence: int, last: int) -> bool:
    """Whether ``sequence`` comes after ``last`` on the wrapping uint32 navdata counter."""
    delta = (sequence - last) % (1 << 32)
    return 0 < delta < 1 << 31


class NavdataOption:
    """Base of every option value; ``TAG`` is the block id on the wire."""

    __slots__ = ()
    TAG: ClassVar[int]
    # (field, struct code, shape) for the table-driven options 2..27; () for the rest.
    LAYOUT: ClassVar[tuple[tuple[str, str, tuple[int, ...]], ...]] = ()
    # field -> factor from its wire unit to the SI unit in its name (parse multiplies).
    SI_SCALES: ClassVar[Mapping[str, float]] = MappingProxyType({})


@dataclass(frozen=True, slots=True)
class RawOption(NavdataOption):
    """A block kept as bytes: unknown id, unexpected size, or not typeable losslessly."""

    tag: int
    data: bytes


Vec3 = tuple[float, float, float]
Mat33 = tuple[float, float, float, float, float, float, float, float, float]
_ZERO3: Vec3 = (0.0, 0.0, 0.0)
_ZERO33: Mat33 = (0.0,) * 9


@dataclass(frozen=True, slots=True)
class Demo(NavdataOption):
    """Option 0, ``navdata_demo_t``: the 15 Hz summary, converted to SI units.

    Angles are the SDK's theta (pitch), phi (roll), psi (yaw) in radians; velocities are
    in the body frame as the SDK reports them (x forward, y right). ``ctrl_state`` is a
    :class:`CtrlState`, or a plain int if a firmware reports a major state we don't know.
    The deprecated detection/camera fields are kept only so a rebuild is byte-exact.
    """

    TAG: ClassVar[int] = 0

    ctrl_state: CtrlState | int = CtrlState.LANDED
    ctrl_minor: int = 0
    battery_pct: int = 100
    theta_rad: float = 0.0
    phi_rad: float = 0.0
    psi_rad: float = 0.0
    altitude_m: float = 0.0
    vx_m_s: float = 0.0
    vy_m_s: float = 0.0
    vz_m_s: float = 0.0
    num_frames: int = 0
    detection_camera_rot: Mat33 = _ZERO33
    detection_camera_trans: Vec3 = _ZERO3
    detection_tag_index: int = 0
    detection_camera_type: int = 0
    drone_camera_rot: Mat33 = _ZERO33
    drone_camera_trans: Vec3 = _ZERO3


@dataclass(frozen=True, slots=True)
class Time(NavdataOption):
    """Option 1, ``navdata_time_t``: drone time since boot, in seconds."""

    TAG: ClassVar[int] = 1

    time_s: float


# -- generic layouts for options 2..27 ----------------------------------------------------

# (field name, struct code, shape): shape () is a scalar, (n,) a tuple, (n, m) a tuple of
# n tuples of m values. A code like "32s" with shape () is a bytes field.
_Field = tuple[str, str, tuple[int, ...]]

_T = TypeVar("_T", bound=NavdataOption)
_Opt = TypeVar("_Opt", bound=NavdataOption)


@dataclass(frozen=True, slots=True)
class _Codec:
    cls: type[NavdataOption]
    size: int  # payload bytes, without the 4-byte prefix
    build: Callable[[Any], bytes]
    # The decode, read in place: (packet, payload offset) -> value, or None when the
    # payload is not typeable (the block is kept raw).
    parse_from: Callable[[bytes, int], NavdataOption | None]
    # For a packet's one unpack of all its blocks: the struct codes of the payload, how
    # many values they unpack to, and body(base, suffix) -> the statements that set the
    # fields of ``o`` from f[base:], and the names they use (suffixed, one set a block).
    # None for a decode that can refuse a block (Time).
    fmt: str = ""
    count: int = 0
    body: Callable[[int, str], tuple[list[str], dict[str, Any]]] | None = None


_CODECS: dict[int, _Codec] = {}
_CODECS_BY_CLASS: dict[type[NavdataOption], _Codec] = {}


def _register(codec: _Codec) -> None:
    _CODECS[codec.cls.TAG] = codec
    _CODECS_BY_CLASS[codec.cls] = codec


def _layout(
    tag: int, layout: tuple[_Field, ...], scales: Mapping[str, float] | None = None
) -> Callable[[type[_T]], type[_T]]:
    """Register a dataclass as option ``tag`` with a packed little-endian ``layout``.

    ``scales`` maps a field to the factor from its wire unit to SI (millidegrees -> rad:
    pi/180000): parse multiplies, build divides (and rounds integer codes), so SI values
    exist outside this module and the wire units stay here. Non-finite floats pass
    through unscaled: NaN * k may change a NaN's payload bits, and a rebuild must be
    byte-exact.
    """
    scales = dict(scales or {})

    def wrap(cls: type[_T]) -> type[_T]:
        names = tuple(f.name for f in fields(cls))  # type: ignore[arg-type]
        if names != tuple(name for name, _, _ in layout):
            raise TypeError(f"{cls.__name__}: fields {names} do not match the layout")
        unknown = set(scales) - set(names)
        if unknown:
            raise TypeError(f"{cls.__name__}: scales for unknown fields {sorted(unknown)}")
        fmt = "<" + "".join(
            code if code.endswith("s") else f"{math.prod(shape)}{code}" for _, code, shape in layout
        )
        st = struct.Struct(fmt)
        # Per field: (start, end, row, scale, integer) into the flat unpacked tuple; row
        # 0 = scalar, -1 = flat tuple, m > 0 = tuple of rows of m; scale 0.0 = none.
        # Precomputed, and compiled into one parse function per layout: this runs 200x/s.
        plan: list[tuple[int, int, int, float, bool]] = []
        i = 0
        for name, code, shape in layout:
            n = 1 if code.endswith("s") else math.prod(shape)
            row = 0 if not shape else -1 if len(shape) == 1 else shape[1]
            plan.append((i, i + n, row, scales.get(name, 0.0), code not in "fd"))
            i += n

        def body(base: int, suffix: str) -> tuple[list[str], dict[str, Any]]:
            return _layout_body(names, plan, base, suffix)

        parse_from = _compile_parse(cls, st, body)

        def build(option: Any) -> bytes:
            flat: list[Any] = []
            for (name, _, _), (_, _, row, k, integer) in zip(layout, plan, strict=True):
                value = getattr(option, name)
                if row == 0:
                    flat.append(_to_wire(value, k, integer) if k else value)
                elif row < 0:
                    flat.extend((_to_wire(v, k, integer) for v in value) if k else value)
                else:
                    for r in value:
                        flat.extend(r)
            return st.pack(*flat)

        cls.TAG = tag
        cls.LAYOUT = layout
        cls.SI_SCALES = MappingProxyType(scales)
        _register(_Codec(cls, st.size, build, parse_from, fmt[1:], plan[-1][1], body))
        return cls

    return wrap


def _layout_body(
    names: tuple[str, ...], plan: list[tuple[int, int, int, float, bool]], base: int, suffix: str
) -> tuple[list[str], dict[str, Any]]:
    """The statements that set each field of ``o`` from the unpacked tuple ``f`` (this
    layout's values start at ``f[base]``), and the scale factors they name.

    Each field's expression is the one the table-driven loop used, written out: a scaled
    scalar keeps its wire value when the product is not finite (``x - x == 0`` is False
    just for inf and NaN), a scaled tuple keeps each element whose wire value is not
    finite, so every value and NaN payload is as before.
    """
    env: dict[str, Any] = {}
    statements: list[str] = []
    for i, (name, (a, b, row, k, _)) in enumerate(zip(names, plan, strict=True)):
        a, b = a + base, b + base
        if row == 0 and not k:
            statements.append(f"o.{name} = f[{a}]")
            continue
        if k:
            env[f"_k{i}{suffix}"] = k
        kname = f"_k{i}{suffix}"
        if row == 0:
            value = f"(x if (x := f[{a}] * {kname}) - x == 0 else f[{a}])"
        elif row < 0:
            if k:
                items = "".join(
                    f"f[{j}] * {kname} if f[{j}] - f[{j}] == 0 else f[{j}], " for j in range(a, b)
                )
                value = f"({items})"
            else:
                value = f"f[{a}:{b}]"
        else:
            value = "(" + "".join(f"f[{j}:{j + row}], " for j in range(a, b, row)) + ")"
        statements.append(f"o.{name} = {value}")
    return statements, env


def _compile_parse(
    cls: type[_T], st: struct.Struct, body: Callable[[int, str], tuple[list[str], dict[str, Any]]]
) -> Callable[[bytes, int], NavdataOption]:
    """The straight-line parse function of one block, ``parse_from(data, offset)``: unpack
    the payload in place from the packet (no slice), then build the value."""
    statements, env = body(0, "")
    env.update(_unpack_from=st.unpack_from)
    names = [f.name for f in fields(cls)]  # type: ignore[arg-type]
    return slots_code(
        cls, "data, offset", ["f = _unpack_from(data, offset)"], statements, names, env
    )


def _to_wire(si: float, scale: float, integer: bool) -> float:
    if integer:
        return round(si / scale)
    return si / scale if math.isfinite(si) else si


# Wire unit -> SI factors for the scaled fields of options 2..27.
_MM = 1e-3  # mm -> m, mm/s -> m/s, mV -> V
_MDEG = math.pi / 180_000.0  # millidegrees -> rad
_DEG = math.pi / 180.0  # deg -> rad, deg/s -> rad/s
_MILLI_G = 9.80665e-3  # mg -> m/s^2 (standard gravity)


def payload_size(option: type[NavdataOption]) -> int:
    """The payload bytes of a typed option block (without the 4-byte tag/size prefix).

    The size the firmware sends and the only size that parses as ``option``; any other
    size is kept as :class:`RawOption`. Add 4 for the block's wire size.
    """
    codec = _CODECS_BY_CLASS.get(option)
    if codec is None:
        raise NavdataError(f"not a typed navdata option: {option!r}")
    return codec.size


def _s(*names: str, code: str = "f") -> tuple[_Field, ...]:
    return tuple((n, code, ()) for n in names)


@_layout(
    2,
    (
        ("raw_accs", "H", (3,)),
        ("raw_gyros", "h", (3,)),
        ("raw_gyros_110", "h", (2,)),
        ("vbat_v", "I", ()),
        *_s(
            "us_debut_echo",
            "us_fin_echo",
            "us_association_echo",
            "us_distance_echo",
            "us_courbe_temps",
            "us_courbe_valeur",
            "us_courbe_ref",
            "flag_echo_ini",
            "nb_echo",
            code="H",
        ),
        ("sum_echo", "I", ()),
        ("alt_temp_m", "i", ()),
        ("gradient", "h", ()),
    ),
    {"vbat_v": _MM, "alt_temp_m": _MM},
)
@dataclass(frozen=True, slots=True)
class RawMeasures(NavdataOption):
    """Option 2, ``navdata_raw_measures_t``: raw IMU (LSB), battery and sonar echo data.

    ``vbat_v`` is the SDK's ``vbat_raw`` (mV on the wire); ``alt_temp_m`` its
    ``alt_temp_raw``, the raw sonar altitude (mm on the wire; it equals the altitude
    block's ``altitude_raw`` in the real capture).
    """

    raw_accs: tuple[int, int, int]
    raw_gyros: tuple[int, int, int]
    raw_gyros_110: tuple[int, int]
    vbat_v: float
    us_debut_echo: int
    us_fin_echo: int
    us_association_echo: int
    us_distance_echo: int
    us_courbe_temps: int
    us_courbe_valeur: int
    us_courbe_ref: int
    flag_echo_ini: int
    nb_echo: int
    sum_echo: int
    alt_temp_m: float
    gradient: int


@_layout(
    3,
    (
        ("accs_temp_c", "f", ()),
        ("gyro_temp", "H", ()),
        ("phys_accs_m_s2", "f", (3,)),
        ("phys_gyros_rad_s", "f", (3,)),
        *_s("alim3v3", "vref_epson", "vref_idg", code="I"),
    ),
    {"phys_accs_m_s2": _MILLI_G, "phys_gyros_rad_s": _DEG},
)
@dataclass(frozen=True, slots=True)
class PhysMeasures(NavdataOption):
    """Option 3, ``navdata_phys_measures_t``: calibrated accelerometers and gyros.

    Body axes as the SDK's. On the wire ``phys_accs`` is in mg (a landed drone reads about
    -1000 on z) and ``phys_gyros`` in deg/s; ``accs_temp_c`` is the accelerometer
    temperature in deg C. ``gyro_temp`` and the three reference voltages are raw LSB.
    """

    accs_temp_c: float
    gyro_temp: int
    phys_accs_m_s2: Vec3
    phys_gyros_rad_s: Vec3
    alim3v3: int
    vref_epson: int
    vref_idg: int


@_layout(4, (("offset_g", "f", (3,)),))
@dataclass(frozen=True, slots=True)
class GyrosOffsets(NavdataOption):
    """Option 4, ``navdata_gyros_offsets_t``."""

    offset_g: Vec3


@_layout(5, _s("theta_a_rad", "phi_a_rad"), {"theta_a_rad": _MDEG, "phi_a_rad": _MDEG})
@dataclass(frozen=True, slots=True)
class EulerAngles(NavdataOption):
    """Option 5, ``navdata_euler_angles_t``: accelerometer-only pitch and roll.

    Millidegrees on the wire, like the demo angles.
    """

    theta_a_rad: float
    phi_a_rad: float


@_layout(
    6,
    (
        *_s(
            "ref_theta",
            "ref_phi",
            "ref_theta_i",
            "ref_phi_i",
            "ref_pitch",
            "ref_roll",
            "ref_yaw",
            "ref_psi",
            code="i",
        ),
        *_s("vx_ref", "vy_ref", "theta_mod", "phi_mod", "k_v_x", "k_v_y"),
        ("k_mode", "I", ()),
        *_s("ui_time", "ui_theta", "ui_phi", "ui_psi", "ui_psi_accuracy"),
        ("ui_seq", "i", ()),
    ),
)
@dataclass(frozen=True, slots=True)
class References(NavdataOption):
    """Option 6, ``navdata_references_t``: controller references."""

    ref_theta: int
    ref_phi: int
    ref_theta_i: int
    ref_phi_i: int
    ref_pitch: int
    ref_roll: int
    ref_yaw: int
    ref_psi: int
    vx_ref: float
    vy_ref: float
    theta_mod: float
    phi_mod: float
    k_v_x: float
    k_v_y: float
    k_mode: int
    ui_time: float
    ui_theta: float
    ui_phi: float
    ui_psi: float
    ui_psi_accuracy: float
    ui_seq: int


@_layout(7, _s("angular_rates_trim_r", "euler_angles_trim_theta", "euler_angles_trim_phi"))
@dataclass(frozen=True, slots=True)
class Trims(NavdataOption):
    """Option 7, ``navdata_trims_t``."""

    angular_rates_trim_r: float
    euler_angles_trim_theta: float
    euler_angles_trim_phi: float


@_layout(8, _s("rc_ref_pitch", "rc_ref_roll", "rc_ref_yaw", "rc_ref_gaz", "rc_ref_ag", code="i"))
@dataclass(frozen=True, slots=True)
class RcReferences(NavdataOption):
    """Option 8, ``navdata_rc_references_t``."""

    rc_ref_pitch: int
    rc_ref_roll: int
    rc_ref_yaw: int
    rc_ref_gaz: int
    rc_ref_ag: int


@_layout(
    9,
    (
        ("motors", "B", (4,)),
        ("sat_motors", "B", (4,)),
        *_s("gaz_feed_forward", "gaz_altitude", "altitude_integral", "vz_ref"),
        *_s("u_pitch", "u_roll", "u_yaw", code="i"),
        ("yaw_u_i", "f", ()),
        *_s("u_pitch_planif", "u_roll_planif", "u_yaw_planif", code="i"),
        ("u_gaz_planif", "f", ()),
        ("current_motors", "H", (4,)),
        *_s("altitude_prop", "altitude_der"),
    ),
)
@dataclass(frozen=True, slots=True)
class Pwm(NavdataOption):
    """Option 9, ``navdata_pwm_t`` (76 bytes: without the later motor status words)."""

    motors: tuple[int, int, int, int]
    sat_motors: tuple[int, int, int, int]
    gaz_feed_forward: float
    gaz_altitude: float
    altitude_integral: float
    vz_ref: float
    u_pitch: int
    u_roll: int
    u_yaw: int
    yaw_u_i: float
    u_pitch_planif: int
    u_roll_planif: int
    u_yaw_planif: int
    u_gaz_planif: float
    current_motors: tuple[int, int, int, int]
    altitude_prop: float
    altitude_der: float


@_layout(
    10,
    (
        ("altitude_vision_m", "i", ()),
        ("altitude_vz_m_s", "f", ()),
        ("altitude_ref_m", "i", ()),
        ("altitude_raw_m", "i", ()),
        *_s("obs_acc_z", "obs_alt"),
        ("obs_x", "f", (3,)),
        ("obs_state", "I", ()),
        ("est_vb", "f", (2,)),
        ("est_state", "I", ()),
    ),
    {
        "altitude_vision_m": _MM,
        "altitude_vz_m_s": _MM,
        "altitude_ref_m": _MM,
        "altitude_raw_m": _MM,
    },
)
@dataclass(frozen=True, slots=True)
class Altitude(NavdataOption):
    """Option 10, ``navdata_altitude_t``.

    The four ``altitude_*`` fields are mm (mm/s for ``altitude_vz``) on the wire. The
    observer and estimator internals (``obs_*``, ``est_*``) keep the SDK's values.
    """

    altitude_vision_m: float
    altitude_vz_m_s: float
    altitude_ref_m: float
    altitude_raw_m: float
    obs_acc_z: float
    obs_alt: float
    obs_x: Vec3
    obs_state: int
    est_vb: tuple[float, float]
    est_state: int


@_layout(11, _s("vision_tx_raw", "vision_ty_raw", "vision_tz_raw"))
@dataclass(frozen=True, slots=True)
class VisionRaw(NavdataOption):
    """Option 11, ``navdata_vision_raw_t``."""

    vision_tx_raw: float
    vision_ty_raw: float
    vision_tz_raw: float


@_layout(12, (("of_dx", "f", (5,)), ("of_dy", "f", (5,))))
@dataclass(frozen=True, slots=True)
class VisionOf(NavdataOption):
    """Option 12, ``navdata_vision_of_t``: optical flow."""

    of_dx: tuple[float, float, float, float, float]
    of_dy: tuple[float, float, float, float, float]


@_layout(
    13,
    (
        ("vision_state", "I", ()),
        ("vision_misc", "i", ()),
        *_s("vision_phi_trim", "vision_phi_ref_prop", "vision_theta_trim", "vision_theta_ref_prop"),
        ("new_raw_picture", "i", ()),
        *_s("theta_capture", "phi_capture", "psi_capture"),
        ("altitude_capture", "i", ()),
        ("time_capture", "I", ()),
        ("body_v", "f", (3,)),
        *_s("delta_phi", "delta_theta", "delta_psi"),
        *_s("gold_defined", "gold_reset", code="I"),
        *_s("gold_x", "gold_y"),
    ),
)
@dataclass(frozen=True, slots=True)
class Vision(NavdataOption):
    """Option 13, ``navdata_vision_t``."""

    vision_state: int
    vision_misc: int
    vision_phi_trim: float
    vision_phi_ref_prop: float
    vision_theta_trim: float
    vision_theta_ref_prop: float
    new_raw_picture: int
    theta_capture: float
    phi_capture: float
    psi_capture: float
    altitude_capture: int
    time_capture: int
    body_v: Vec3
    delta_phi: float
    delta_theta: float
    delta_psi: float
    gold_defined: int
    gold_reset: int
    gold_x: float
    gold_y: float


@_layout(
    14,
    (
        *_s(
            "time_szo", "time_corners", "time_compute", "time_tracking", "time_trans", "time_update"
        ),
        ("time_custom", "f", (20,)),
    ),
)
@dataclass(frozen=True, slots=True)
class VisionPerf(NavdataOption):
    """Option 14, ``navdata_vision_perf_t``."""

    time_szo: float
    time_corners: float
    time_compute: float
    time_tracking: float
    time_trans: float
    time_update: float
    time_custom: tuple[float, ...]


@_layout(15, (("locked", "i", (30,)), ("point", "i", (30, 2))))
@dataclass(frozen=True, slots=True)
class TrackersSend(NavdataOption):
    """Option 15, ``navdata_trackers_send_t``: 6x5 trackers, ``point`` as (x, y) pixels."""

    locked: tuple[int, ...]
    point: tuple[tuple[int, int], ...]


@_layout(
    16,
    (
        ("nb_detected", "I", ()),
        ("type", "I", (4,)),
        ("xc", "I", (4,)),
        ("yc", "I", (4,)),
        ("width", "I", (4,)),
        ("height", "I", (4,)),
        ("dist", "I", (4,)),
        ("orientation_angle", "f", (4,)),
        ("rotation", "f", (4, 9)),
        ("translation", "f", (4, 3)),
        ("camera_source", "I", (4,)),
    ),
)
@dataclass(frozen=True, slots=True)
class VisionDetect(NavdataOption):
    """Option 16, ``navdata_vision_detect_t``: the drone's own tag detection (4 results)."""

    nb_detected: int
    type: tuple[int, int, int, int]
    xc: tuple[int, int, int, int]
    yc: tuple[int, int, int, int]
    width: tuple[int, int, int, int]
    height: tuple[int, int, int, int]
    dist: tuple[int, int, int, int]
    orientation_angle: tuple[float, float, float, float]
    rotation: tuple[tuple[float, ...], ...]
    translation: tuple[tuple[float, ...], ...]
    camera_source: tuple[int, int, int, int]


@_layout(17, (("watchdog", "i", ()),))
@dataclass(frozen=True, slots=True)
class Watchdog(NavdataOption):
    """Option 17, ``navdata_watchdog_t``."""

    watchdog: int


@_layout(18, (("version", "I", ()), ("data_frame", "32s", ())))
@dataclass(frozen=True, slots=True)
class AdcDataFrame(NavdataOption):
    """Option 18, ``navdata_adc_data_frame_t``."""

    version: int
    data_frame: bytes


@_layout(
    19,
    (
        ("quant", "B", ()),
        *_s("frame_size", "frame_number", "atcmd_ref_seq", "atcmd_mean_ref_gap", code="I"),
        ("atcmd_var_ref_gap", "f", ()),
        *_s("atcmd_ref_quality", "out_bitrate", "desired_bitrate", code="I"),
        ("data", "i", (5,)),
        *_s("tcp_queue_level", "fifo_queue_level", code="I"),
    ),
)
@dataclass(frozen=True, slots=True)
class VideoStream(NavdataOption):
    """Option 19, ``navdata_video_stream_t`` (65 bytes; ``data`` is SDK data1..data5)."""

    quant: int
    frame_size: int
    frame_number: int
    atcmd_ref_seq: int
    atcmd_mean_ref_gap: int
    atcmd_var_ref_gap: float
    atcmd_ref_quality: int
    out_bitrate: int
    desired_bitrate: int
    data: tuple[int, int, int, int, int]
    tcp_queue_level: int
    fifo_queue_level: int


@_layout(20, _s("double_tap_counter", "finish_line_counter", code="I"))
@dataclass(frozen=True, slots=True)
class Games(NavdataOption):
    """Option 20, ``navdata_games_t``."""

    double_tap_counter: int
    finish_line_counter: int


@_layout(
    21,
    (("up", "i", ()), ("ut", "h", ()), *_s("temperature_c", "pressure_pa", code="i")),
    {"temperature_c": 0.1},
)
@dataclass(frozen=True, slots=True)
class PressureRaw(NavdataOption):
    """Option 21, ``navdata_pressure_raw_t`` (18 bytes, unaligned).

    ``up`` / ``ut`` are the barometer's raw ADC words. ``temperature_c`` is the SDK's
    ``temperature_meas`` (0.1 deg C on the wire) and ``pressure_pa`` its
    ``pression_meas`` (Pa; about 101 kPa in the real capture).
    """

    up: int
    ut: int
    temperature_c: float
    pressure_pa: int


@_layout(
    22,
    (
        *_s("mx", "my", "mz", code="h"),
        ("magneto_raw_mgauss", "f", (3,)),
        ("magneto_rectified_mgauss", "f", (3,)),
        ("magneto_offset_mgauss", "f", (3,)),
        *_s("heading_unwrapped_rad", "heading_gyro_unwrapped_rad", "heading_fusion_unwrapped_rad"),
        # A single char: every field after it sits at an odd offset (packed struct).
        ("magneto_calibration_ok", "B", ()),
        ("magneto_state", "I", ()),
        *_s("magneto_radius", "error_mean", "error_var"),
    ),
    {
        "heading_unwrapped_rad": _DEG,
        "heading_gyro_unwrapped_rad": _DEG,
        "heading_fusion_unwrapped_rad": _DEG,
    },
)
@dataclass(frozen=True, slots=True)
class Magneto(NavdataOption):
    """Option 22, ``navdata_magneto_t`` (75 bytes, unaligned).

    ``mx/my/mz`` are raw LSB; the field vectors stay in milligauss (the SDK's unit, named
    in the field). The headings are degrees on the wire (the real capture's fusion
    heading equals the demo psi).
    """

    mx: int
    my: int
    mz: int
    magneto_raw_mgauss: Vec3
    magneto_rectified_mgauss: Vec3
    magneto_offset_mgauss: Vec3
    heading_unwrapped_rad: float
    heading_gyro_unwrapped_rad: float
    heading_fusion_unwrapped_rad: float
    magneto_calibration_ok: int
    magneto_state: int
    magneto_radius: float
    error_mean: float
    error_var: float


@_layout(
    23,
    (
        *_s("wind_speed_m_s", "wind_angle_rad", "wind_compensation_theta", "wind_compensation_phi"),
        ("state_x", "f", (6,)),
        ("magneto_debug", "f", (3,)),
    ),
)
@dataclass(frozen=True, slots=True)
class WindSpeed(NavdataOption):
    """Option 23, ``navdata_wind_speed_t`` (56 bytes).

    Speed and direction are already m/s and rad on the wire (SDK comments; the angle is
    in the North-East frame); the compensation angles and estimator states keep the SDK's
    undocumented units.
    """

    wind_speed_m_s: float
    wind_angle_rad: float
    wind_compensation_theta: float
    wind_compensation_phi: float
    state_x: tuple[float, float, float, float, float, float]
    magneto_debug: Vec3


@_layout(
    24,
    (
        *_s(
            "offset_pressure_pa",
            "est_z",
            "est_zdot",
            "est_bias_pwm",
            "est_biais_pression",
            "offset_us",
            "prediction_us",
            "cov_alt",
            "cov_pwm",
            "cov_vitesse",
        ),
        ("bool_effet_sol", "I", ()),
        ("somme_inno", "f", ()),
        ("flag_rejet_us", "I", ()),
        *_s("u_multisinus", "gaz_altitude"),
        *_s("flag_multisinus", "flag_multisinus_debut", code="I"),
    ),
)
@dataclass(frozen=True, slots=True)
class KalmanPressure(NavdataOption):
    """Option 24, ``navdata_kalman_pressure_t`` (``offset_pressure_pa``: Pa on the wire)."""

    offset_pressure_pa: float
    est_z: float
    est_zdot: float
    est_bias_pwm: float
    est_biais_pression: float
    offset_us: float
    prediction_us: float
    cov_alt: float
    cov_pwm: float
    cov_vitesse: float
    bool_effet_sol: int
    somme_inno: float
    flag_rejet_us: int
    u_multisinus: float
    gaz_altitude: float
    flag_multisinus: int
    flag_multisinus_debut: int


@_layout(
    25,
    _s(
        "hdvideo_state",
        "storage_fifo_nb_packets",
        "storage_fifo_size",
        "usbkey_size",
        "usbkey_freespace",
        "frame_number",
        "usbkey_remaining_time",
        code="I",
    ),
)
@dataclass(frozen=True, slots=True)
class HdvideoStream(NavdataOption):
    """Option 25, ``navdata_hdvideo_stream_t``."""

    hdvideo_state: int
    storage_fifo_nb_packets: int
    storage_fifo_size: int
    usbkey_size: int
    usbkey_freespace: int
    frame_number: int
    usbkey_remaining_time: int


@_layout(26, (("link_quality", "I", ()),))
@dataclass(frozen=True, slots=True)
class Wifi(NavdataOption):
    """Option 26, ``navdata_wifi_t`` (``link_quality``: the firmware's raw, unitless figure)."""

    link_quality: int


@_layout(
    27,
    (
        *_s("latitude", "longitude", "elevation", "hdop", code="d"),
        *_s("data_available", "zero_validated", "wpt_validated", code="I"),
        *_s("lat0", "long0", "lat_fused", "long_fused", code="d"),
        ("gps_state", "I", ()),
        *_s("x_traj", "x_ref", "y_traj", "y_ref"),
        *_s("theta_p", "phi_p", "theta_i", "phi_i", "theta_d", "phi_d"),
        *_s("vdop", "pdop", code="d"),
        ("speed", "f", ()),
        ("last_frame_timestamp", "I", ()),
        *_s("degree", "degree_magnetic", "ehpe", "ehve", "c_n0"),
        ("nbsat", "I", ()),
        ("channels", "B", (12, 2)),
        *_s("is_gps_plugged", "ephemeris_status", code="I"),
        *_s("vx_traj", "vy_traj"),
        ("firmware_status", "I", ()),
    ),
)
@dataclass(frozen=True, slots=True)
class Gps(NavdataOption):
    """Option 27 when 216 bytes, ``navdata_gps_t`` (firmware 2.4.8 with the flight recorder).

    ``channels`` holds 12 (satellite id, C/N0) pairs.
    """

    latitude: float
    longitude: float
    elevation: float
    hdop: float
    data_available: int
    zero_validated: int
    wpt_validated: int
    lat0: float
    long0: float
    lat_fused: float
    long_fused: float
    gps_state: int
    x_traj: float
    x_ref: float
    y_traj: float
    y_ref: float
    theta_p: float
    phi_p: float
    theta_i: float
    phi_i: float
    theta_d: float
    phi_d: float
    vdop: float
    pdop: float
    speed: float
    last_frame_timestamp: int
    degree: float
    degree_magnetic: float
    ehpe: float
    ehve: float
    c_n0: float
    nbsat: int
    channels: tuple[tuple[int, int], ...]
    is_gps_plugged: int
    ephemeris_status: int
    vx_traj: float
    vy_traj: float
    firmware_status: int


# -- demo and time: the two blocks converted to SI units ----------------------------------

_DEMO = struct.Struct("<IIfffifffI9f3fII9f3f")
_TIME = struct.Struct("<I")
_TIME_US_BITS = 21
_TIME_US_MASK = (1 << _TIME_US_BITS) - 1


# Demo's fields from the unpacked tuple: ctrl_state's high 16 bits are the major state
# (a CtrlState when known), theta/phi/psi are float millidegrees, altitude int mm,
# velocities float mm/s.
def _demo_body(base: int, suffix: str) -> tuple[list[str], dict[str, Any]]:
    f = [f"f[{base + i}]" for i in range(36)]

    def span(a: int, b: int) -> str:
        return f"f[{base + a}:{base + b}]"

    values = [
        f"_states.get({f[0]} >> 16, {f[0]} >> 16)",
        f"{f[0]} & 0xFFFF",
        f[1],
        f"_radians({f[2]} / 1000.0)",
        f"_radians({f[3]} / 1000.0)",
        f"_radians({f[4]} / 1000.0)",
        f"{f[5]} / 1000.0",
        f"{f[6]} / 1000.0",
        f"{f[7]} / 1000.0",
        f"{f[8]} / 1000.0",
        f[9],
        span(10, 19),
        span(19, 22),
        f[22],
        f[23],
        span(24, 33),
        span(33, 36),
    ]
    names = [field.name for field in fields(Demo)]
    statements = [f"o.{name} = {value}" for name, value in zip(names, values, strict=True)]
    return statements, {"_states": _CTRL_STATES, "_radians": math.radians}


def _build_demo(d: Demo) -> bytes:
    # The float32 cast on the wire makes these exact inverses of _demo_body: the
    # double-precision error of radians/degrees is far below half a float32 ulp.
    return _DEMO.pack(
        (int(d.ctrl_state) << 16) | d.ctrl_minor,
        d.battery_pct,
        math.degrees(d.theta_rad) * 1000.0,
        math.degrees(d.phi_rad) * 1000.0,
        math.degrees(d.psi_rad) * 1000.0,
        round(d.altitude_m * 1000.0),
        d.vx_m_s * 1000.0,
        d.vy_m_s * 1000.0,
        d.vz_m_s * 1000.0,
        d.num_frames,
        *d.detection_camera_rot,
        *d.detection_camera_trans,
        d.detection_tag_index,
        d.detection_camera_type,
        *d.drone_camera_rot,
        *d.drone_camera_trans,
    )


def _parse_time_from(data: bytes, offset: int) -> NavdataOption | None:
    (raw,) = _TIME.unpack_from(data, offset)
    seconds, micros = raw >> _TIME_US_BITS, raw & _TIME_US_MASK
    if micros >= 1_000_000:
        # 21 bits can hold up to 2.1 s of microseconds; such a value has no unique float
        # form, so keep the block raw rather than lose its exact bits on a rebuild.
        return None
    return _make_time(seconds + micros / 1e6)


def _build_time(t: Time) -> bytes:
    if not math.isfinite(t.time_s) or t.time_s < 0:
        raise NavdataError(f"Time.time_s must be finite and >= 0, got {t.time_s!r}")
    seconds = math.floor(t.time_s)
    micros = round((t.time_s - seconds) * 1e6)
    if micros == 1_000_000:
        seconds, micros = seconds + 1, 0
    if seconds >= 1 << (32 - _TIME_US_BITS):
        raise NavdataError(f"Time.time_s {t.time_s} exceeds the 11-bit seconds field")
    return _TIME.pack((seconds << _TIME_US_BITS) | micros)


_CTRL_STATES: dict[int, CtrlState] = {int(s): s for s in CtrlState}
_parse_demo_from = _compile_parse(Demo, _DEMO, _demo_body)
_make_time = slots_function(Time, "time_s", [], ["time_s"])
_register(
    _Codec(
        Demo,
        _DEMO.size,
        _build_demo,
        _parse_demo_from,
        _DEMO.format[1:],
        36,
        _demo_body,
    )
)
_register(_Codec(Time, _TIME.size, _build_time, _parse_time_from))

OPTION_TYPES: Mapping[int, type[NavdataOption]] = MappingProxyType(
    {tag: codec.cls for tag, codec in sorted(_CODECS.items())}
)
"""Option id -> typed class, for ids 0..27."""


# -- the packet ---------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class Navdata:
    """One navdata datagram: header fields and its option blocks in wire order.

    The checksum is not stored: :func:`parse_navdata` verifies it and
    :func:`build_navdata` computes it. A parsed packet decodes its option blocks on
    first use (``options`` all at once, ``demo`` / :meth:`option` only the block asked
    for): most callers read the demo block of a 28-block packet.
    """

    state: DroneState
    sequence: int
    vision_flag: int = 0
    options: tuple[NavdataOption, ...] = ()

    @property
    def demo(self) -> Demo | None:
        """The demo block, or None (bootstrap packets have none)."""
        return self.option(Demo)

    def option(self, cls: type[_Opt]) -> _Opt | None:
        """The first option block of type ``cls``, or None."""
        for opt in self.options:
            if isinstance(opt, cls):
                return opt
        return None

    @classmethod
    def bootstrap(cls, state: DroneState, sequence: int, vision_flag: int = 0) -> Navdata:
        """A header-only packet, as the drone sends before ``general:navdata_demo`` is set."""
        return cls(state | DroneState.NAVDATA_BOOTSTRAP, sequence, vision_flag, ())

    @classmethod
    def with_demo(
        cls, state: DroneState, sequence: int, demo: Demo, *, vision_flag: int = 0
    ) -> Navdata:
        """A demo-mode packet (what the drone streams at 15 Hz after navdata_demo=TRUE)."""
        return cls(state | DroneState.NAVDATA_DEMO, sequence, vision_flag, (demo,))


def checksum(data: bytes) -> int:
    """The navdata checksum: the 32-bit unsigned sum of every byte."""
    return _byte_sum(data, len(data)) & _U32


# sum() takes one Python int per byte; zlib's adler32 adds the bytes in C, and the low
# half of an adler32 started at 0 is their sum mod 65521: exact for up to 256 bytes
# (256 * 255 < 65521), so a packet is summed 256 bytes at a time.
_ADLER_CHUNK = 256


def _byte_sum(data: bytes, end: int) -> int:
    """The sum of the bytes of ``data[:end]``."""
    if end <= _ADLER_CHUNK:
        return _adler32(data[:end], 0) & 0xFFFF
    total = 0
    last = end - _ADLER_CHUNK
    for start in range(0, last, _ADLER_CHUNK):
        total += _adler32(data[start : start + _ADLER_CHUNK], 0) & 0xFFFF
    # The last chunk ends at `end` and starts where the loop stopped (it may be short);
    # no min() per chunk in the loop: that cost 5 % of a full packet's decode.
    tail = (last + _ADLER_CHUNK - 1) // _ADLER_CHUNK * _ADLER_CHUNK
    return total + (_adler32(data[tail:end], 0) & 0xFFFF)


def _decode_block(data: bytes, tag: int, start: int, end: int) -> NavdataOption:
    """The value of the block whose payload is ``data[start:end]``."""
    entry = _PARSERS.get(tag)
    if entry is not None and end - start == entry[0]:
        value = entry[1](data, start)
        if value is not None:
            return value
    return RawOption(tag, data[start:end])


def _decode_blocks(
    data: bytes, tags: tuple[int, ...], starts: tuple[int, ...], ends: tuple[int, ...]
) -> tuple[NavdataOption, ...]:
    return tuple([_decode_block(data, *block) for block in zip(tags, starts, ends, strict=True)])


# tag -> (payload size, parse in place), so the per-block decode does one lookup.
_PARSERS: dict[int, tuple[int, Callable[[bytes, int], NavdataOption | None]]] = {
    tag: (codec.size, codec.parse_from) for tag, codec in _CODECS.items()
}
# Typed class -> the tags whose typed value is an instance of it, for option(cls) on a
# packet not yet decoded. Option decoding cannot fail (every check that raises happens
# in the walk), so decoding late changes no value and no error.
_TAGS_OF_CLASS: dict[type, frozenset[int]] = {
    cls: frozenset(t for t, c in _CODECS.items() if issubclass(c.cls, cls))
    for cls in _CODECS_BY_CLASS
}
_OPTIONS_SLOT = Navdata.__dict__["options"]  # the member descriptor of the dataclass slot


class _ParsedNavdata(Navdata):
    """What :func:`parse_navdata` returns: a :class:`Navdata` whose option blocks are
    decoded on first use (``options`` all at once; ``demo`` / ``option(cls)`` just the
    block asked for). Equal to, hashed, printed and pickled as the eager ``Navdata``."""

    # The packet, each block's tag and payload bounds, and the layout's own decoder of
    # every block at once (None for a layout not in the cache).
    __slots__ = ("_data", "_decode_all", "_ends", "_starts", "_tags")
    _data: bytes
    _tags: tuple[int, ...]
    _starts: tuple[int, ...]
    _ends: tuple[int, ...]
    _decode_all: Callable[[bytes], tuple[NavdataOption, ...]] | None

    @property
    def options(self) -> tuple[NavdataOption, ...]:
        try:
            opts: tuple[NavdataOption, ...] = _OPTIONS_SLOT.__get__(self, Navdata)
        except AttributeError:
            decode_all = self._decode_all
            if decode_all is not None:
                opts = decode_all(self._data)
            else:
                opts = _decode_blocks(self._data, self._tags, self._starts, self._ends)
            _OPTIONS_SLOT.__set__(self, opts)
        return opts

    @options.setter
    def options(self, value: tuple[NavdataOption, ...]) -> None:
        # Only reached through object.__setattr__ (dataclasses.replace, unpickling): the
        # class stays frozen because Navdata.__setattr__ refuses plain assignment.
        _OPTIONS_SLOT.__set__(self, value)

    def option(self, cls: type[_Opt]) -> _Opt | None:
        tags = _TAGS_OF_CLASS.get(cls)
        if tags is not None:
            try:
                _OPTIONS_SLOT.__get__(self, Navdata)
            except AttributeError:  # not decoded yet: decode only the candidate blocks
                data = self._data
                for tag, start, end in zip(self._tags, self._starts, self._ends, strict=True):
                    if tag in tags:
                        opt = _decode_block(data, tag, start, end)
                        if isinstance(opt, cls):
                            return opt
                return None
        return super().option(cls)

    def __eq__(self, other: object) -> bool:
        if type(other) is Navdata or type(other) is _ParsedNavdata:
            assert isinstance(other, Navdata)
            return (self.state, self.sequence, self.vision_flag, self.options) == (
                other.state,
                other.sequence,
                other.vision_flag,
                other.options,
            )
        return NotImplemented

    def __hash__(self) -> int:
        return hash((self.state, self.sequence, self.vision_flag, self.options))

    def __repr__(self) -> str:
        return (
            f"Navdata(state={self.state!r}, sequence={self.sequence!r}, "
            f"vision_flag={self.vision_flag!r}, options={self.options!r})"
        )

    def __reduce__(self) -> tuple[Any, ...]:
        return (Navdata, (self.state, self.sequence, self.vision_flag, self.options))


_SET_STATE = Navdata.__dict__["state"].__set__
_SET_SEQUENCE = Navdata.__dict__["sequence"].__set__
_SET_VISION_FLAG = Navdata.__dict__["vision_flag"].__set__
_SET_DATA = _ParsedNavdata.__dict__["_data"].__set__
_SET_TAGS = _ParsedNavdata.__dict__["_tags"].__set__
_SET_STARTS = _ParsedNavdata.__dict__["_starts"].__set__
_SET_ENDS = _ParsedNavdata.__dict__["_ends"].__set__
_SET_DECODE_ALL = _ParsedNavdata.__dict__["_decode_all"].__set__
# DroneState(x) costs a microsecond (enum flag machinery); a drone repeats a handful of
# state words, so remember them (bounded: random input cannot grow it without limit).
_STATES: dict[int, DroneState] = {}
_MAX_STATES = 1024


@dataclass(frozen=True, slots=True)
class _Layout:
    """The block layout of the packets of one length, as the walk found it: a packet of
    that length whose every tag/size prefix reads the same takes the same walk, so one
    unpack and one compare replace it."""

    prefixes: Callable[[bytes, int], tuple[Any, ...]]  # unpack_from(packet, 16)
    expected: tuple[int, ...]  # tag, size of each block, then CHECKSUM_TAG, 8
    checksum_at: int
    tags: tuple[int, ...]
    starts: tuple[int, ...]
    ends: tuple[int, ...]
    decode_all: Callable[[bytes], tuple[NavdataOption, ...]]


# Packet length -> the layout first seen at that length. A drone sends a few lengths
# (bootstrap, demo, full); bounded, so random input cannot grow it without limit.
_LAYOUTS: dict[int, _Layout] = {}
_MAX_LAYOUTS = 64


def _compile_layout(
    tags: tuple[int, ...], starts: tuple[int, ...], ends: tuple[int, ...], checksum_at: int
) -> _Layout:
    prefixes = ["<"]
    expected: list[int] = []
    # decode_all: one unpack of every typed block's payload (the prefixes and the other
    # blocks skipped as pad bytes), then each value built from its part of the tuple.
    values = ["<"]
    count = 0
    lines: list[str] = []
    env: dict[str, Any] = {"_decode_block": _decode_block}
    for i, (tag, start, end) in enumerate(zip(tags, starts, ends, strict=True)):
        prefixes.append(f"HH{end - start}x")
        expected += (tag, end - start + 4)
        codec = _CODECS.get(tag)
        if codec is not None and end - start == codec.size and codec.body is not None:
            values.append(f"4x{codec.fmt}")
            statements, constants = codec.body(count, f"_{i}")
            assigned = [f.name for f in fields(codec.cls)]  # type: ignore[arg-type]
            built, scope = slots_lines(codec.cls, statements, assigned, f"_{i}")
            env.update(constants, **scope)
            lines += [*built, f"r{i} = o"]
            count += codec.count
        else:
            values.append(f"{end - start + 4}x")
            lines.append(f"r{i} = _decode_block(data, {tag}, {start}, {end})")
    prefixes.append("HH4x")
    expected += (CHECKSUM_TAG, _CHECKSUM_BLOCK.size)
    env["_unpack_from"] = struct.Struct("".join(values)).unpack_from
    results = "".join(f"r{i}, " for i in range(len(tags)))
    body = ["f = _unpack_from(data, 16)", *lines, f"return ({results})"]
    exec("def decode_all(data):\n" + "".join(f"    {line}\n" for line in body), env)
    return _Layout(
        struct.Struct("".join(prefixes)).unpack_from,
        tuple(expected),
        checksum_at,
        tags,
        starts,
        ends,
        env["decode_all"],
    )


def parse_navdata(data: bytes) -> Navdata:
    """Parse one navdata datagram; any rule broken raises ``NavdataError``.

    The header, every block's size and the checksum are checked here; the option values
    are decoded when first used (see :class:`Navdata`), which cannot fail.
    """
    if type(data) is not bytes:
        data = bytes(data)  # decoded later: from a copy the caller cannot change
    n = len(data)
    if n < BOOTSTRAP_SIZE:
        raise NavdataError(
            f"navdata packet of {n} bytes is shorter than the {BOOTSTRAP_SIZE}-byte minimum"
        )
    magic, state, sequence, vision_flag = _HEADER.unpack_from(data, 0)
    if magic != NAVDATA_MAGIC:
        raise NavdataError(f"bad navdata magic 0x{magic:08x}, expected 0x{NAVDATA_MAGIC:08x}")
    layout = _LAYOUTS.get(n)
    if layout is not None and layout.prefixes(data, 16) == layout.expected:
        offset = layout.checksum_at
        _check_sum(data, offset)
        tags, starts, ends = layout.tags, layout.starts, layout.ends
        decode_all: Callable[[bytes], tuple[NavdataOption, ...]] | None = layout.decode_all
    else:
        tags, starts, ends, offset = _walk(data, n)
        decode_all = None
        if layout is None and len(_LAYOUTS) < _MAX_LAYOUTS:
            layout = _LAYOUTS[n] = _compile_layout(tags, starts, ends, offset)
            decode_all = layout.decode_all
    flags = _STATES.get(state)
    if flags is None:
        flags = DroneState(state)
        if len(_STATES) < _MAX_STATES:
            _STATES[state] = flags
    nav = _NEW(_ParsedNavdata)
    _SET_STATE(nav, flags)
    _SET_SEQUENCE(nav, sequence)
    _SET_VISION_FLAG(nav, vision_flag)
    _SET_DATA(nav, data)
    _SET_TAGS(nav, tags)
    _SET_STARTS(nav, starts)
    _SET_ENDS(nav, ends)
    _SET_DECODE_ALL(nav, decode_all)
    return nav


def _walk(data: bytes, n: int) -> tuple[tuple[int, ...], tuple[int, ...], tuple[int, ...], int]:
    """Walk the option blocks by their size fields and check the checksum block: each
    block's tag and payload bounds, and the checksum block's offset."""
    tags: list[int] = []
    starts: list[int] = []
    ends: list[int] = []
    unpack_prefix = _PREFIX.unpack_from
    offset = 16  # _HEADER.size
    while True:
        if offset + 4 > n:
            raise NavdataError(f"navdata truncated at byte {offset} of {n}: no checksum block")
        tag, size = unpack_prefix(data, offset)
        if size < 4:
            raise NavdataError(f"navdata option {tag} at byte {offset} has size {size} < 4")
        end = offset + size
        if end > n:
            raise NavdataError(
                f"navdata option {tag} at byte {offset} has size {size}, "
                f"only {n - offset} bytes left"
            )
        if tag == CHECKSUM_TAG:
            if size != _CHECKSUM_BLOCK.size:
                raise NavdataError(f"navdata checksum block has size {size}, expected 8")
            _check_sum(data, offset)
            if end != n:
                raise NavdataError(f"{n - end} bytes after the navdata checksum block")
            break
        tags.append(tag)
        starts.append(offset + 4)
        ends.append(end)
        offset = end
    return tuple(tags), tuple(starts), tuple(ends), offset


def _check_sum(data: bytes, offset: int) -> None:
    """Check the checksum block at ``offset`` against the bytes before it."""
    (expected,) = _U32_LE.unpack_from(data, offset + 4)
    computed = _byte_sum(data, offset) & _U32
    if expected != computed:
        raise NavdataError(
            f"navdata checksum mismatch: packet says {expected}, computed {computed}"
        )


_NEW = object.__new__
_U32_LE = struct.Struct("<I")
_adler32 = zlib.adler32


def _build_option(option: NavdataOption) -> bytes:
    if isinstance(option, RawOption):
        tag, payload = option.tag, option.data
    else:
        codec = _CODECS_BY_CLASS.get(type(option))
        if codec is None:
            raise NavdataError(f"not a navdata option: {option!r}")
        tag, payload = codec.cls.TAG, codec.build(option)
    if tag == CHECKSUM_TAG or not 0 <= tag < CHECKSUM_TAG:
        raise NavdataError(f"invalid navdata option tag {tag}")
    if len(payload) + _PREFIX.size > 0xFFFF:
        raise NavdataError(f"navdata option {tag} payload of {len(payload)} bytes is too large")
    return _PREFIX.pack(tag, len(payload) + _PREFIX.size) + payload


def build_navdata(navdata: Navdata) -> bytes:
    """Serialise ``navdata`` with a correct checksum: the inverse of ``parse_navdata``."""
    try:
        parts = [
            _HEADER.pack(NAVDATA_MAGIC, int(navdata.state), navdata.sequence, navdata.vision_flag)
        ]
        parts.extend(_build_option(opt) for opt in navdata.options)
    except (struct.error, TypeError, ValueError, OverflowError) as exc:
        raise NavdataError(f"cannot build navdata: {exc}") from exc
    body = b"".join(parts)
    return body + _CHECKSUM_BLOCK.pack(CHECKSUM_TAG, _CHECKSUM_BLOCK.size, checksum(body))
