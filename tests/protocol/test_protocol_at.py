"""AT command encode / decode / pack: SDK known values, validation, hypothesis."""

from __future__ import annotations

import contextlib
import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ardrone_autoland.errors import AtCommandError, ProtocolError
from ardrone_autoland.protocol import at
from ardrone_autoland.protocol.at import (
    HOVER,
    Anim,
    AtCommand,
    Calib,
    Comwdg,
    Config,
    ConfigIds,
    Ctrl,
    Ftrim,
    Led,
    Pcmd,
    PcmdMag,
    Ref,
    decode,
    encode,
    float_to_int32,
    int32_to_float,
    pack,
)

# float -> int32 of its IEEE-754 single-precision bits. The first two are the SDK
# developer guide's own examples; the rest are the textbook bit patterns.
FLOAT_TABLE = [
    (-0.8, -1085485875),
    (0.5, 1056964608),
    (0.0, 0),
    (1.0, 1065353216),  # 0x3F800000
    (-1.0, -1082130432),  # 0xBF800000
    (0.25, 1048576000),  # 0x3E800000
    (-0.5, -1090519040),  # 0xBF000000
    (0.1, 1036831949),  # 0x3DCCCCCD
    (2.0, 1073741824),  # 0x40000000
    (-0.0, -(2**31)),  # sign bit only
]


@pytest.mark.parametrize(("value", "bits"), FLOAT_TABLE)
def test_float_table(value: float, bits: int) -> None:
    assert float_to_int32(value) == bits
    back = int32_to_float(bits)
    assert back == pytest.approx(value, rel=1e-7)
    assert math.copysign(1.0, back) == math.copysign(1.0, value)


def test_ref_values() -> None:
    assert at.REF_BASE == 290717696
    assert encode(Ref(takeoff=True), 1) == b"AT*REF=1,290718208\r"
    assert encode(Ref(), 2) == b"AT*REF=2,290717696\r"
    assert encode(Ref(emergency=True), 3) == b"AT*REF=3,290717952\r"
    assert at.TAKEOFF.value == 290718208
    assert at.LAND.value == 290717696
    assert at.EMERGENCY.value == 290717952


def test_encode_every_command() -> None:
    cases: list[tuple[AtCommand, bytes]] = [
        (Pcmd(roll=-0.8, pitch=0.5), b"AT*PCMD=5,1,-1085485875,1056964608,0,0\r"),
        (Pcmd(gaz=1.0, yaw=-1.0), b"AT*PCMD=5,1,0,0,1065353216,-1082130432\r"),
        (HOVER, b"AT*PCMD=5,0,0,0,0,0\r"),
        (Pcmd(combined_yaw=True), b"AT*PCMD=5,3,0,0,0,0\r"),
        (Pcmd(absolute_control=True), b"AT*PCMD=5,5,0,0,0,0\r"),
        (
            PcmdMag(roll=0.5, psi=-0.5, psi_accuracy=0.25),
            b"AT*PCMD_MAG=5,1,1056964608,0,0,0,-1090519040,1048576000\r",
        ),
        (Ftrim(), b"AT*FTRIM=5\r"),
        (Calib(), b"AT*CALIB=5,0\r"),
        (Config("general:navdata_demo", "TRUE"), b'AT*CONFIG=5,"general:navdata_demo","TRUE"\r'),
        (
            ConfigIds("ad1efdac", "2ef0ed1a", "9c06a7a2"),
            b'AT*CONFIG_IDS=5,"ad1efdac","2ef0ed1a","9c06a7a2"\r',
        ),
        (Ctrl(at.CTRL_MODE_ACK), b"AT*CTRL=5,5,0\r"),
        (Ctrl(at.CTRL_MODE_GET_CONFIG), b"AT*CTRL=5,4,0\r"),
        (Comwdg(), b"AT*COMWDG=5\r"),
        (Led(3, 2.0, 4), b"AT*LED=5,3,1073741824,4\r"),
        (Anim(16, 15), b"AT*ANIM=5,16,15\r"),
    ]
    for command, wire in cases:
        assert encode(command, 5) == wire, command
        # Decoded floats are the float32 values that were sent (-0.8 -> -0.800000011...).
        [(seq, decoded)] = decode(wire)
        assert seq == 5 and type(decoded) is type(command)
        assert encode(decoded, 5) == wire


def test_ports() -> None:
    assert (at.AT_PORT, at.NAVDATA_PORT, at.VIDEO_PORT) == (5556, 5554, 5555)


@pytest.mark.parametrize(
    "build",
    [
        lambda: Pcmd(roll=1.5),
        lambda: Pcmd(pitch=-1.0001),
        lambda: Pcmd(gaz=math.nan),
        lambda: Pcmd(yaw=math.inf),
        lambda: PcmdMag(psi=2.0),
        lambda: PcmdMag(psi_accuracy=math.nan),
        lambda: PcmdMag(psi_accuracy=-0.1),
        lambda: Led(1, math.nan, 1),
        lambda: Led(1, 1e39, 1),  # overflows float32
        lambda: Led(-1, 1.0, 1),
        lambda: Anim(1, -5),
        lambda: Calib(-1),
        lambda: Ctrl(2**31),
        lambda: Config("general:navdata_demo", 'TRUE"\r'),
        lambda: Config("", "x"),
        lambda: Config("a:b", "line\nbreak"),
        lambda: ConfigIds("a", 'b"', "c"),
        lambda: Pcmd(roll="0.5"),  # type: ignore[arg-type]
    ],
)
def test_invalid_arguments_never_reach_the_wire(build: object) -> None:
    with pytest.raises(AtCommandError):
        build()  # type: ignore[operator]


@pytest.mark.parametrize("seq", [-1, 2**32, 1.0, True])
def test_bad_sequence_numbers(seq: object) -> None:
    with pytest.raises(AtCommandError):
        encode(Ftrim(), seq)  # type: ignore[arg-type]


def test_bare_ref_bits_decode_as_the_drone_reads_them() -> None:
    assert decode(b"AT*REF=1,512\r") == [(1, Ref(takeoff=True))]
    assert decode(b"AT*REF=2,256\r") == [(2, Ref(emergency=True))]
    assert decode(b"AT*REF=3,0\r") == [(3, Ref())]
    assert decode(b"AT*REF=4,290718208\r") == [(4, Ref(takeoff=True))]


def test_decode_several_commands_and_commas_in_strings() -> None:
    wire = encode(Ref(), 1) + encode(Config("custom:session_desc", "a,b c"), 2) + encode(HOVER, 3)
    assert decode(wire) == [(1, Ref()), (2, Config("custom:session_desc", "a,b c")), (3, HOVER)]
    assert decode(b"") == []


@pytest.mark.parametrize(
    "wire",
    [
        b"AT*REF=1,290718208",  # no trailing CR
        b"AT*NOPE=1\r",
        b"AT*REF=1\r",  # missing argument
        b"AT*REF=1,2,3\r",
        b"AT*FTRIM=\r",
        b"AT*FTRIM=x\r",
        b"AT*REF=-1,0\r",
        b"AT*REF=1, 512\r",
        b"AT*PCMD=1,8,0,0,0,0\r",  # unknown flag bit
        b"AT*PCMD=1,1,1065353217,0,0,0\r",  # roll just above 1.0
        b"AT*PCMD=1,1,2147483648,0,0,0\r",  # not an int32
        b"AT*PCMD=1,1,2143289344,0,0,0\r",  # NaN bits
        b'AT*CONFIG=1,"a:b",3\r',
        b'AT*CONFIG=1,"a:b,"x"\r',
        b"AT*CTRL=1,99999999999,0\r",
        b"at*ref=1,0\r",
        b"\xff\xfe\r",
        b"\r",
        b"AT*REF=1,0\r\r",
    ],
)
def test_malformed_text_raises(wire: bytes) -> None:
    with pytest.raises(AtCommandError):
        decode(wire)


def test_pack_respects_the_limit_and_keeps_commands_whole() -> None:
    encoded = [encode(Pcmd(roll=0.1 * (i % 10)), i) for i in range(200)]
    datagrams = pack(encoded)
    assert len(datagrams) > 1
    assert all(len(d) <= at.MAX_DATAGRAM_BYTES for d in datagrams)
    assert b"".join(datagrams) == b"".join(encoded)
    assert [seq for d in datagrams for seq, _ in decode(d)] == list(range(200))
    assert pack([]) == []


def test_pack_rejects_a_command_longer_than_a_datagram() -> None:
    with pytest.raises(AtCommandError):
        pack([encode(Config("a:b", "x" * 1100), 1)])


# -- hypothesis ---------------------------------------------------------------------------

unit = st.floats(-1.0, 1.0, width=32)
i32 = st.integers(-(2**31), 2**31 - 1)
u31 = st.integers(0, 2**31 - 1)
text = st.text(
    st.characters(min_codepoint=0x20, max_codepoint=0x2FF, blacklist_characters='"\x7f'),
    max_size=30,
)
commands: st.SearchStrategy[AtCommand] = st.one_of(
    st.builds(Ref, st.booleans(), st.booleans()),
    st.builds(Pcmd, unit, unit, unit, unit, st.booleans(), st.booleans(), st.booleans()),
    st.builds(
        PcmdMag,
        unit,
        unit,
        unit,
        unit,
        st.booleans(),
        st.booleans(),
        st.booleans(),
        unit,
        st.floats(0.0, 1e6, width=32),
    ),
    st.just(Ftrim()),
    st.builds(Calib, u31),
    st.builds(Config, text.filter(bool), text),
    st.builds(ConfigIds, text, text, text),
    st.builds(Ctrl, i32, i32),
    st.just(Comwdg()),
    st.builds(Led, u31, st.floats(0.0, 1e6, width=32), u31),
    st.builds(Anim, u31, u31),
)
seqs = st.integers(0, 2**32 - 1)


@settings(max_examples=300, deadline=None)
@given(st.lists(st.tuples(seqs, commands), max_size=8))
def test_encode_decode_round_trip(items: list[tuple[int, AtCommand]]) -> None:
    wire = b"".join(encode(c, s) for s, c in items)
    assert decode(wire) == items


@settings(max_examples=300, deadline=None)
@given(st.lists(st.tuples(seqs, commands), max_size=80))
def test_pack_bound(items: list[tuple[int, AtCommand]]) -> None:
    encoded = [encode(c, s) for s, c in items]
    datagrams = pack(encoded)
    assert all(0 < len(d) <= at.MAX_DATAGRAM_BYTES for d in datagrams)
    assert [x for d in datagrams for x in decode(d)] == items
    # Greedy: a datagram is closed only when the next command would not fit.
    sizes = [len(d) for d in datagrams]
    firsts = [decode(d)[0] for d in datagrams[1:]]
    for size, (s, c) in zip(sizes, firsts, strict=False):
        assert size + len(encode(c, s)) > at.MAX_DATAGRAM_BYTES


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=200))
def test_random_bytes_raise_only_protocol_errors(data: bytes) -> None:
    with contextlib.suppress(ProtocolError):
        decode(data)


at_alphabet = st.sampled_from(
    ["AT*", "REF", "PCMD", "PCMD_MAG", "CONFIG", "LED", "=", ",", '"', "\r", "-", "1", "0", "9"]
)


@settings(max_examples=500, deadline=None)
@given(st.lists(at_alphabet, max_size=30).map("".join))
def test_random_at_like_text_raises_only_protocol_errors(text_: str) -> None:
    with contextlib.suppress(ProtocolError):
        for seq, command in decode(text_.encode()):
            # Whatever decodes must re-encode to a datagram that decodes the same.
            assert decode(encode(command, seq)) == [(seq, command)]
