"""parse_navdata decodes option blocks on first use: the values, types and errors must be
those of decoding every block up front (the real capture and random packets)."""

from __future__ import annotations

import copy
import dataclasses
import math
import pickle
import struct
from pathlib import Path
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ardrone_autoland.protocol import navdata as nd
from ardrone_autoland.protocol.navdata import (
    Demo,
    Navdata,
    NavdataOption,
    RawOption,
    build_navdata,
    parse_navdata,
)

# Every class a caller may ask for: the 28 typed ones, the raw one, the base.
ASKABLE: list[type[NavdataOption]] = [*nd.OPTION_TYPES.values(), RawOption, NavdataOption]


@pytest.fixture
def capture(fixtures_dir: Path) -> bytes:
    return (fixtures_dir / "real" / "navdata.bin").read_bytes()


def _eager(nav: Navdata) -> Navdata:
    """The same packet with every block decoded, as a plain Navdata."""
    return Navdata(nav.state, nav.sequence, nav.vision_flag, tuple(nav.options))


def _first(options: tuple[NavdataOption, ...], cls: type[NavdataOption]) -> Any:
    return next((o for o in options if isinstance(o, cls)), None)


def _bits(value: Any) -> Any:
    """A value with floats replaced by their bit patterns (NaN payloads compare too)."""
    if isinstance(value, float):
        return struct.pack("<d", value)
    if isinstance(value, tuple):
        return tuple(_bits(v) for v in value)
    return value


def _fields_bits(option: NavdataOption) -> tuple[Any, ...]:
    names = [f.name for f in dataclasses.fields(option)]  # type: ignore[arg-type]
    return (type(option), *(_bits(getattr(option, n)) for n in names))


def test_option_on_an_undecoded_capture_is_the_eager_answer(capture: bytes) -> None:
    eager = parse_navdata(capture).options
    for cls in ASKABLE:
        # A fresh parse each time, so option() runs on blocks not yet decoded.
        assert parse_navdata(capture).option(cls) == _first(eager, cls), cls.__name__
    demo = parse_navdata(capture).demo
    assert isinstance(demo, Demo) and demo == eager[0]


def test_a_parsed_packet_behaves_as_a_plain_navdata(capture: bytes) -> None:
    lazy = parse_navdata(capture)
    plain = _eager(parse_navdata(capture))
    assert type(plain) is Navdata
    assert lazy == plain and plain == lazy and (lazy != plain) is False
    assert parse_navdata(capture) == parse_navdata(capture)
    assert hash(parse_navdata(capture)) == hash(plain)
    assert repr(parse_navdata(capture)) == repr(plain)
    assert isinstance(lazy, Navdata)
    for clone in (pickle.loads(pickle.dumps(parse_navdata(capture))), copy.copy(lazy)):
        assert type(clone) is Navdata and clone == plain
    changed = dataclasses.replace(parse_navdata(capture), sequence=7)
    assert changed == dataclasses.replace(plain, sequence=7)
    assert changed.demo == plain.demo
    with pytest.raises(dataclasses.FrozenInstanceError):
        lazy.options = ()  # type: ignore[misc]
    with pytest.raises(dataclasses.FrozenInstanceError):
        lazy.sequence = 1  # type: ignore[misc]
    assert build_navdata(parse_navdata(capture)) == capture


def test_decoded_values_are_bit_identical_to_the_capture_rebuild(capture: bytes) -> None:
    # option(cls) decodes a block on its own; options decodes them all: same bits.
    every = parse_navdata(capture).options
    for option in every:
        alone = parse_navdata(capture).option(type(option))
        assert alone is not None and _fields_bits(alone) == _fields_bits(option)


# Blocks for random packets: a known id with its exact typed size (decoded to a typed
# value, NaN and inf floats included), or any id with any size (kept raw).
@st.composite
def _blocks(draw: st.DrawFn) -> bytes:
    tag = draw(st.integers(0, 30))
    size = nd._CODECS[tag].size if tag in nd._CODECS and draw(st.booleans()) else None
    if size is None:
        payload = draw(st.binary(max_size=120))
    else:
        payload = draw(st.binary(min_size=size, max_size=size))
    return struct.pack("<HH", tag, len(payload) + 4) + payload


@settings(max_examples=300, deadline=None)
@given(st.lists(_blocks(), max_size=12), st.integers(0, 0xFFFFFFFF), st.data())
def test_random_packets_decode_lazily_as_eagerly(
    blocks: list[bytes], state: int, data: st.DataObject
) -> None:
    body = struct.pack("<IIII", nd.NAVDATA_MAGIC, state, 3, 0) + b"".join(blocks)
    packet = body + struct.pack("<HHI", nd.CHECKSUM_TAG, 8, nd.checksum(body))
    eager = parse_navdata(packet).options
    assert len(eager) == len(blocks)
    cls = data.draw(st.sampled_from(ASKABLE))
    lazy = parse_navdata(packet).option(cls)
    expected = _first(eager, cls)
    assert (lazy is None) == (expected is None)
    if lazy is not None:
        assert _fields_bits(lazy) == _fields_bits(expected)
    # Not `== packet`: a float32 signalling NaN comes back quiet through Python's struct
    # (before this change too), so only the two decodings are compared.
    assert build_navdata(parse_navdata(packet)) == build_navdata(_eager(parse_navdata(packet)))


def test_scaled_values_that_overflow_keep_the_old_rules() -> None:
    # A scaled scalar whose product overflows keeps its wire value; a scaled tuple
    # element becomes inf (the rules the table-driven parser had, kept byte for byte).
    big = 3.0e38
    payload = struct.pack("<fH3f3f3I", big, 1, big, 0.0, 0.0, big, 0.0, 0.0, 1, 2, 3)
    phys = nd._CODECS[3].parse_from(payload, 0)
    assert isinstance(phys, nd.PhysMeasures)
    assert phys.accs_temp_c == pytest.approx(big, rel=1e-6)  # unscaled field
    assert phys.phys_accs_m_s2[0] == pytest.approx(big * 9.80665e-3, rel=1e-6)
    assert phys.phys_gyros_rad_s[0] == pytest.approx(math.radians(big), rel=1e-6)
    nan_payload = struct.pack("<2i", 0, 0)
    euler = nd._CODECS[5].parse_from(nan_payload, 0)
    assert euler == nd.EulerAngles(0.0, 0.0)
