"""Navdata parse/build against the real capture (fixtures/real/navdata.bin) and hypothesis."""

from __future__ import annotations

import contextlib
import dataclasses
import math
import struct
from pathlib import Path
from typing import Any, cast

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ardrone_autoland.errors import NavdataError, ProtocolError
from ardrone_autoland.protocol import navdata as nd
from ardrone_autoland.protocol.navdata import (
    CtrlState,
    Demo,
    DroneState,
    Navdata,
    RawOption,
    Time,
    build_navdata,
    checksum,
    parse_navdata,
)

# Option ids in the capture's order, with the block sizes (4-byte prefix included) that
# the capture itself holds; the README lists demo 148, time 8, raw_measures 52,
# phys_measures 46, vision_detect 328, magneto 75, gps 216, checksum 8.
CAPTURE_BLOCKS = [
    (0, nd.Demo, 148),
    (1, nd.Time, 8),
    (2, nd.RawMeasures, 52),
    (3, nd.PhysMeasures, 46),
    (4, nd.GyrosOffsets, 16),
    (5, nd.EulerAngles, 12),
    (6, nd.References, 88),
    (7, nd.Trims, 16),
    (8, nd.RcReferences, 24),
    (9, nd.Pwm, 76),
    (10, nd.Altitude, 56),
    (11, nd.VisionRaw, 16),
    (12, nd.VisionOf, 44),
    (13, nd.Vision, 92),
    (14, nd.VisionPerf, 108),
    (15, nd.TrackersSend, 364),
    (16, nd.VisionDetect, 328),
    (17, nd.Watchdog, 8),
    (18, nd.AdcDataFrame, 40),
    (19, nd.VideoStream, 65),
    (20, nd.Games, 12),
    (21, nd.PressureRaw, 18),
    (22, nd.Magneto, 75),
    (23, nd.WindSpeed, 56),
    (24, nd.KalmanPressure, 72),
    (25, nd.HdvideoStream, 32),
    (26, nd.Wifi, 8),
    (27, nd.Gps, 216),
]


@pytest.fixture(scope="module")
def capture(fixtures_dir: Path) -> bytes:
    data = (fixtures_dir / "real" / "navdata.bin").read_bytes()
    assert len(data) == 2120
    return data


@pytest.fixture(scope="module")
def packet(capture: bytes) -> Navdata:
    return parse_navdata(capture)


def _block_offsets(data: bytes) -> list[tuple[int, int, int]]:
    """(offset, tag, size) of every block, walked independently of the parser."""
    out, offset = [], 16
    while offset < len(data):
        tag, size = struct.unpack_from("<HH", data, offset)
        out.append((offset, tag, size))
        offset += size
    return out


# -- the real capture ---------------------------------------------------------------------


def test_header_values(capture: bytes, packet: Navdata) -> None:
    assert struct.unpack_from("<I", capture)[0] == nd.NAVDATA_MAGIC == 0x55667788
    assert packet.state == 0x4F8000D0
    assert isinstance(packet.state, DroneState)
    assert packet.sequence == 300711
    assert packet.vision_flag == 1


def test_every_block_typed_in_order_with_the_capture_sizes(packet: Navdata) -> None:
    assert len(packet.options) == 28
    for option, (tag, cls, size) in zip(packet.options, CAPTURE_BLOCKS, strict=True):
        assert type(option) is cls, f"block {tag} parsed as {type(option).__name__}"
        assert tag == option.TAG
        assert nd.OPTION_TYPES[tag] is cls
        # Rebuilt alone, the block takes exactly its wire size (24 = header + checksum).
        alone = build_navdata(Navdata(DroneState(0), 0, 0, (option,)))
        assert len(alone) - nd.BOOTSTRAP_SIZE == size


def test_blocks_walk_and_checksum(capture: bytes) -> None:
    blocks = _block_offsets(capture)
    assert [t for _, t, _ in blocks] == [*range(28), 0xFFFF]
    off, tag, size = blocks[-1]
    assert (tag, size, off + size) == (nd.CHECKSUM_TAG, 8, 2120)
    stored = struct.unpack_from("<I", capture, off + 4)[0]
    assert stored == 46179
    assert checksum(capture[:off]) == 46179


def test_demo_values(packet: Navdata) -> None:
    demo = packet.demo
    assert demo is not None
    assert demo is packet.option(Demo)
    assert demo.ctrl_state is CtrlState.LANDED
    assert demo.ctrl_minor == 0
    assert demo.battery_pct == 50
    assert demo.theta_rad == pytest.approx(math.radians(2.974), rel=1e-12)
    assert demo.phi_rad == pytest.approx(math.radians(0.550), rel=1e-12)
    assert demo.psi_rad == pytest.approx(math.radians(1.933), rel=1e-12)
    assert demo.altitude_m == 0.0
    assert demo.vx_m_s == pytest.approx(0.0585307739675045e-3, rel=1e-12)
    assert demo.vy_m_s == pytest.approx(-0.8817979097366333e-3, rel=1e-12)
    assert demo.vz_m_s == 0.0


def test_time_value(packet: Navdata) -> None:
    t = packet.option(Time)
    assert t is not None
    assert t.time_s == pytest.approx(362.979125, abs=1e-9)


def test_state_bits(packet: Navdata) -> None:
    s = packet.state
    assert DroneState.COMMAND_ACK in s
    assert DroneState.CAMERA_READY in s
    assert DroneState.FLYING not in s
    assert DroneState.COM_WATCHDOG in s
    assert DroneState.EMERGENCY not in s


def test_magneto_unaligned_fields_match_raw_offsets(capture: bytes, packet: Navdata) -> None:
    # After the 1-byte calibration flag every field sits at an odd offset.
    off = next(o for o, t, _ in _block_offsets(capture) if t == 22) + 4
    mag = packet.option(nd.Magneto)
    assert mag is not None
    assert (mag.mx, mag.my, mag.mz) == struct.unpack_from("<3h", capture, off)
    flag_at = off + 6 + 36 + 12
    assert mag.magneto_calibration_ok == capture[flag_at]
    assert mag.magneto_state == struct.unpack_from("<I", capture, flag_at + 1)[0]
    radius, mean, var = struct.unpack_from("<3f", capture, flag_at + 5)
    assert (mag.magneto_radius, mag.error_mean, mag.error_var) == (radius, mean, var)
    assert flag_at + 5 + 12 == off + 71  # the block ends right after error_var


def test_gps_block_tail_is_where_the_sdk_puts_it(capture: bytes, packet: Navdata) -> None:
    off = next(o for o, t, _ in _block_offsets(capture) if t == 27) + 4
    gps = packet.option(nd.Gps)
    assert gps is not None
    assert gps.firmware_status == struct.unpack_from("<I", capture, off + 208)[0]
    assert gps.latitude == struct.unpack_from("<d", capture, off)[0]
    assert len(gps.channels) == 12 and all(len(c) == 2 for c in gps.channels)


def test_si_values_of_the_other_blocks(capture: bytes, packet: Navdata) -> None:
    # Raw wire values read straight from the capture, then the SI value parse must give.
    offsets = {t: o + 4 for o, t, _ in _block_offsets(capture)}

    def wire(tag: int, fmt: str, at: int) -> Any:
        return struct.unpack_from("<" + fmt, capture, offsets[tag] + at)[0]

    raw = packet.option(nd.RawMeasures)
    assert raw is not None
    assert raw.vbat_v == pytest.approx(11.686)  # 11686 mV: a 3-cell LiPo at 50 %
    assert raw.alt_temp_m == pytest.approx(0.243)
    phys = packet.option(nd.PhysMeasures)
    assert phys is not None
    assert phys.accs_temp_c == pytest.approx(45.3093, abs=1e-4)
    # Landed: about -0.96 g on z, in m/s^2.
    assert phys.phys_accs_m_s2[2] == pytest.approx(wire(3, "f", 14) * 9.80665e-3, rel=1e-12)
    assert phys.phys_accs_m_s2[2] == pytest.approx(-9.243, abs=1e-3)
    assert phys.phys_gyros_rad_s[0] == pytest.approx(math.radians(wire(3, "f", 18)), rel=1e-12)
    euler = packet.option(nd.EulerAngles)
    assert euler is not None
    assert euler.theta_a_rad == pytest.approx(math.radians(4.866), rel=1e-12)
    assert euler.phi_a_rad == pytest.approx(math.radians(2.024), rel=1e-12)
    alt = packet.option(nd.Altitude)
    assert alt is not None
    assert (alt.altitude_vision_m, alt.altitude_raw_m) == (0.243, 0.243)
    assert alt.altitude_ref_m == 0.0 and alt.altitude_vz_m_s == 0.0
    pres = packet.option(nd.PressureRaw)
    assert pres is not None
    assert pres.temperature_c == pytest.approx(43.5) and pres.pressure_pa == 101586
    mag = packet.option(nd.Magneto)
    assert mag is not None
    # Degrees on the wire: the fusion heading is within 0.001 deg of the demo psi (1.933).
    assert packet.demo is not None
    assert mag.heading_fusion_unwrapped_rad == pytest.approx(packet.demo.psi_rad, abs=2e-5)
    assert mag.magneto_raw_mgauss[0] == 189.0
    wind = packet.option(nd.WindSpeed)
    assert wind is not None and wind.wind_speed_m_s == 0.0
    kal = packet.option(nd.KalmanPressure)
    assert kal is not None and kal.offset_pressure_pa == 101580.0


def test_scaled_fields_rebuild_exactly_from_si_values() -> None:
    # A value set in SI goes back to the nearest wire value.
    alt = nd.Altitude(1.5, -0.25, 0.0, 1.499, 0.0, 0.0, (0.0, 0.0, 0.0), 0, (0.0, 0.0), 0)
    data = build_navdata(Navdata(DroneState(0), 1, 0, (alt,)))
    assert struct.unpack_from("<ifii", data, 20) == (1500, -250.0, 0, 1499)
    assert parse_navdata(data).options == (alt,)
    # A quiet NaN with a payload (Python quiets signalling NaNs in struct, scaled or not).
    nan_bits = struct.pack("<I", 0x7FC00123)
    payload = nan_bits + struct.pack("<f", 1000.0)
    data = build_navdata(Navdata(DroneState(0), 1, 0, (RawOption(5, payload),)))
    euler = parse_navdata(data).options[0]
    assert isinstance(euler, nd.EulerAngles) and math.isnan(euler.theta_a_rad)
    assert build_navdata(parse_navdata(data)) == data


def test_payload_size_is_the_typed_size() -> None:
    sizes = {tag: size - 4 for tag, _, size in CAPTURE_BLOCKS}
    for tag, cls in nd.OPTION_TYPES.items():
        assert nd.payload_size(cls) == sizes[tag], cls.__name__
    with pytest.raises(NavdataError):
        nd.payload_size(RawOption)


def test_rebuild_is_byte_exact(capture: bytes, packet: Navdata) -> None:
    assert build_navdata(packet) == capture
    assert parse_navdata(build_navdata(packet)) == packet


# -- bad input ----------------------------------------------------------------------------


def test_corrupted_byte_fails_checksum_naming_both_values(capture: bytes) -> None:
    bad = bytearray(capture)
    bad[23] = (bad[23] + 1) % 256
    with pytest.raises(NavdataError, match="checksum") as info:
        parse_navdata(bytes(bad))
    assert "46179" in str(info.value)
    assert str(checksum(bytes(bad[:2112]))) in str(info.value)


@pytest.mark.parametrize(
    "cut", [lambda b: b[:-8], lambda b: b[:4], lambda b: b[:-1], lambda b: b""]
)
def test_truncated_packets_raise_navdata_error(capture: bytes, cut: Any) -> None:
    with pytest.raises(NavdataError):
        parse_navdata(cut(capture))


def test_bad_magic(capture: bytes) -> None:
    with pytest.raises(NavdataError, match="magic"):
        parse_navdata(b"\x89" + capture[1:])


def _with_checksum(body: bytes) -> bytes:
    return body + struct.pack("<HHI", 0xFFFF, 8, checksum(body))


def test_option_size_below_prefix_is_an_error_not_a_hang() -> None:
    body = struct.pack("<IIII", nd.NAVDATA_MAGIC, 0, 1, 0) + struct.pack("<HH", 5, 0)
    with pytest.raises(NavdataError, match="size 0"):
        parse_navdata(_with_checksum(body))


def test_option_running_past_the_end() -> None:
    body = struct.pack("<IIII", nd.NAVDATA_MAGIC, 0, 1, 0) + struct.pack("<HH", 5, 200)
    with pytest.raises(NavdataError, match="left"):
        parse_navdata(_with_checksum(body))


def test_trailing_bytes_after_checksum(capture: bytes) -> None:
    with pytest.raises(NavdataError, match="after"):
        parse_navdata(capture + b"\x00")


# -- construction helpers, raw blocks -----------------------------------------------------


def test_bootstrap_packet_is_24_bytes_and_parses() -> None:
    nav = Navdata.bootstrap(DroneState.COM_WATCHDOG, 7)
    data = build_navdata(nav)
    assert len(data) == nd.BOOTSTRAP_SIZE == 24
    back = parse_navdata(data)
    assert back == nav
    assert back.options == () and back.demo is None
    assert DroneState.NAVDATA_BOOTSTRAP in back.state


def test_demo_packet_round_trip() -> None:
    demo = Demo(ctrl_state=CtrlState.HOVERING, ctrl_minor=3, battery_pct=87, altitude_m=1.234)
    nav = Navdata.with_demo(DroneState.FLYING, 42, demo)
    back = parse_navdata(build_navdata(nav))
    assert DroneState.NAVDATA_DEMO in back.state
    assert back.demo is not None
    assert back.demo.ctrl_state is CtrlState.HOVERING
    assert (back.demo.ctrl_minor, back.demo.battery_pct) == (3, 87)
    assert back.demo.altitude_m == 1.234
    assert back == nav


def test_unknown_major_ctrl_state_survives_as_int() -> None:
    demo = Demo(ctrl_state=12, ctrl_minor=1)
    back = parse_navdata(build_navdata(Navdata(DroneState(0), 1, 0, (demo,))))
    assert back.demo is not None
    assert back.demo.ctrl_state == 12 and not isinstance(back.demo.ctrl_state, CtrlState)


def test_unknown_ids_and_sizes_are_kept_raw() -> None:
    options = (
        RawOption(99, b"abc"),
        RawOption(0, b"\x00" * 10),  # demo id with a size that is not the demo layout
        RawOption(27, b"\x01" * 20),  # option 27 that is not the 216-byte GPS block
        RawOption(5, b""),
    )
    data = build_navdata(Navdata(DroneState(0), 3, 0, options))
    back = parse_navdata(data)
    assert back.options == options
    assert back.demo is None
    assert build_navdata(back) == data


def test_time_with_overflowing_microseconds_kept_raw_and_exact() -> None:
    raw = struct.pack("<I", (5 << 21) | 1_500_000)
    data = build_navdata(Navdata(DroneState(0), 1, 0, (RawOption(1, raw),)))
    back = parse_navdata(data)
    assert back.options == (RawOption(1, raw),)
    assert build_navdata(back) == data


def test_time_packing() -> None:
    (word,) = struct.unpack("<I", build_navdata(Navdata(DroneState(0), 1, 0, (Time(3.25),)))[20:24])
    assert (word >> 21, word & 0x1FFFFF) == (3, 250000)


def test_build_rejects_unencodable_values() -> None:
    with pytest.raises(NavdataError):
        build_navdata(Navdata(DroneState(0), -1))
    with pytest.raises(NavdataError):
        build_navdata(Navdata(DroneState(0), 1, 0, (Demo(battery_pct=2**32),)))
    with pytest.raises(NavdataError):
        build_navdata(Navdata(DroneState(0), 1, 0, (Time(5000.0),)))
    with pytest.raises(NavdataError):
        build_navdata(Navdata(DroneState(0), 1, 0, (RawOption(0xFFFF, b"1234"),)))


def test_drone_state_has_the_32_sdk_bits() -> None:
    members = list(DroneState)
    assert len(members) == 32
    assert sorted(int(m) for m in members) == [1 << i for i in range(32)]
    expected = {
        "FLYING": 0,
        "COMMAND_ACK": 6,
        "CAMERA_READY": 7,
        "NAVDATA_DEMO": 10,
        "NAVDATA_BOOTSTRAP": 11,
        "BATTERY_LOW": 15,
        "COM_WATCHDOG": 30,
        "EMERGENCY": 31,
    }
    for name, bit in expected.items():
        assert DroneState[name] == 1 << bit


def test_ctrl_state_values() -> None:
    names = [
        "DEFAULT",
        "INIT",
        "LANDED",
        "FLYING",
        "HOVERING",
        "TEST",
        "TRANS_TAKEOFF",
        "TRANS_GOTOFIX",
        "TRANS_LANDING",
        "TRANS_LOOPING",
    ]
    assert [(s.name, s.value) for s in CtrlState] == [(n, i) for i, n in enumerate(names)]


# -- hypothesis ---------------------------------------------------------------------------

f32 = st.floats(width=32, allow_nan=False)
_INTS = {
    "B": st.integers(0, 0xFF),
    "H": st.integers(0, 0xFFFF),
    "h": st.integers(-0x8000, 0x7FFF),
    "I": st.integers(0, 0xFFFFFFFF),
    "i": st.integers(-(2**31), 2**31 - 1),
}


def _field(code: str, shape: tuple[int, ...]) -> st.SearchStrategy[Any]:
    if code.endswith("s"):
        n = int(code[:-1])
        return st.binary(min_size=n, max_size=n)
    base = {"f": f32, "d": st.floats(allow_nan=False), **_INTS}[code]
    if not shape:
        return base
    if len(shape) == 1:
        return st.tuples(*[base] * shape[0])
    return st.tuples(*[st.tuples(*[base] * shape[1])] * shape[0])


def _si(value: Any, scale: float) -> Any:
    # Wire value -> the SI value parse gives (non-finite floats pass through unscaled).
    if isinstance(value, tuple):
        return tuple(_si(v, scale) for v in value)
    return value * scale if math.isfinite(value) else value


def _generic(cls: type[nd.NavdataOption]) -> st.SearchStrategy[Any]:
    # Values the wire carries exactly: generated in wire units, scaled as parse scales.
    def field(name: str, code: str, shape: tuple[int, ...]) -> st.SearchStrategy[Any]:
        scale = cls.SI_SCALES.get(name)
        base = _field(code, shape)
        return base if scale is None else base.map(lambda v: _si(v, scale))

    return st.builds(cls, **{name: field(name, code, shape) for name, code, shape in cls.LAYOUT})


# Demo values the wire can carry exactly: float32 millidegrees and mm/s, int mm.
demos = st.builds(
    lambda cs, minor, bat, angles, alt_mm, vel, frames, rest: Demo(
        ctrl_state=cs,
        ctrl_minor=minor,
        battery_pct=bat,
        theta_rad=math.radians(angles[0] / 1000.0),
        phi_rad=math.radians(angles[1] / 1000.0),
        psi_rad=math.radians(angles[2] / 1000.0),
        altitude_m=alt_mm / 1000.0,
        vx_m_s=vel[0] / 1000.0,
        vy_m_s=vel[1] / 1000.0,
        vz_m_s=vel[2] / 1000.0,
        num_frames=frames,
        drone_camera_rot=rest[:9],
        drone_camera_trans=rest[9:12],
        detection_camera_type=3,
    ),
    st.one_of(st.sampled_from(CtrlState), st.integers(10, 0xFFFF)),
    st.integers(0, 0xFFFF),
    st.integers(0, 100),
    st.tuples(f32, f32, f32),
    st.integers(-(2**31), 2**31 - 1),
    st.tuples(f32, f32, f32),
    st.integers(0, 0xFFFFFFFF),
    st.tuples(*[f32] * 12),
)
times = st.builds(lambda s, us: Time(s + us / 1e6), st.integers(0, 2047), st.integers(0, 999_999))
raws = st.builds(RawOption, st.integers(28, 0xFFFE), st.binary(max_size=64))
generic_options = st.one_of(*[_generic(c) for t, c in nd.OPTION_TYPES.items() if t >= 2])

navdatas = st.builds(
    Navdata,
    st.integers(0, 0xFFFFFFFF).map(DroneState),
    st.integers(0, 0xFFFFFFFF),
    st.integers(0, 0xFFFFFFFF),
    st.tuples(demos, times, st.lists(st.one_of(generic_options, raws), max_size=4)).map(
        lambda t: (t[0], t[1], *t[2])
    ),
)


@settings(max_examples=200, deadline=None)
@given(navdatas)
def test_parse_build_round_trip(nav: Navdata) -> None:
    data = build_navdata(nav)
    back = parse_navdata(data)
    assert back == nav
    assert build_navdata(back) == data


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=600))
def test_random_bytes_raise_only_protocol_errors(data: bytes) -> None:
    with contextlib.suppress(ProtocolError):
        parse_navdata(data)


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=600), st.integers(0, 0xFFFFFFFF))
def test_random_bodies_with_valid_header_and_checksum(body: bytes, state: int) -> None:
    # Gets past magic and checksum so the option walker sees arbitrary blocks.
    data = _with_checksum(struct.pack("<IIII", nd.NAVDATA_MAGIC, state, 1, 0) + body)
    try:
        nav = parse_navdata(data)
    except NavdataError:
        return
    assert build_navdata(nav) == data


@settings(max_examples=100, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 27), st.binary(max_size=80)), max_size=6))
def test_known_ids_with_any_payload_rebuild_exactly(blocks: list[tuple[int, bytes]]) -> None:
    body = struct.pack("<IIII", nd.NAVDATA_MAGIC, 0, 1, 0) + b"".join(
        struct.pack("<HH", tag, len(p) + 4) + p for tag, p in blocks
    )
    data = _with_checksum(body)
    nav = parse_navdata(data)
    assert len(nav.options) == len(blocks)
    assert build_navdata(nav) == data


def test_generic_layouts_cover_their_fields() -> None:
    # The layout table drives both parse and build: it must name every dataclass field.
    for tag, cls in nd.OPTION_TYPES.items():
        if tag < 2:
            continue
        assert [f.name for f in dataclasses.fields(cast(Any, cls))] == [n for n, _, _ in cls.LAYOUT]
