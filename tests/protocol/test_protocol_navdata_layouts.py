"""parse_navdata's shortcuts: the checksum summed by adler32 chunks, and the layout cache
(one prefix compare instead of the walk). Both must give exactly what the plain rules
give: sum() of the bytes, and the walk's values and errors."""

from __future__ import annotations

import dataclasses
import struct
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ardrone_autoland.errors import NavdataError
from ardrone_autoland.protocol import navdata as nd
from ardrone_autoland.protocol.navdata import RawOption, parse_navdata


@pytest.fixture
def capture(fixtures_dir: Path) -> bytes:
    return (fixtures_dir / "real" / "navdata.bin").read_bytes()


@pytest.fixture(autouse=True)
def fresh_layouts(monkeypatch: pytest.MonkeyPatch) -> None:
    # An empty cache per test: other tests' random packets may have filled the real one.
    monkeypatch.setattr(nd, "_LAYOUTS", {})


def _packet(blocks: list[tuple[int, bytes]], sequence: int = 1) -> bytes:
    body = struct.pack("<IIII", nd.NAVDATA_MAGIC, 0, sequence, 0) + b"".join(
        struct.pack("<HH", tag, len(p) + 4) + p for tag, p in blocks
    )
    return body + struct.pack("<HHI", nd.CHECKSUM_TAG, 8, sum(body) & 0xFFFFFFFF)


@given(st.binary(max_size=3000))
@settings(max_examples=300, deadline=None)
def test_checksum_is_the_byte_sum(data: bytes) -> None:
    assert nd.checksum(data) == sum(data) & 0xFFFFFFFF


@pytest.mark.parametrize("n", [0, 1, 255, 256, 257, 511, 512, 513, 2112, 65_536])
def test_checksum_of_all_ones_bytes_is_exact(n: int) -> None:
    # 0xFF bytes are the largest sum per chunk: where a wrap mod 65521 would show.
    assert nd.checksum(b"\xff" * n) == 255 * n


def test_same_length_other_layout_is_walked() -> None:
    # Two layouts of one length: the first is cached, the other parses as the walk says.
    a = _packet([(26, bytes(4)), (17, b"\x07\x00\x00\x00")], sequence=40_001)
    b = _packet([(26, bytes(12))], sequence=40_002)
    assert len(a) == len(b)
    options = {a: (nd.Wifi(0), nd.Watchdog(7)), b: (RawOption(26, bytes(12)),)}
    for packet in (a, b, a, b):
        nav = parse_navdata(packet)
        assert nav.options == options[packet]
        assert parse_navdata(packet).option(nd.Watchdog) == nav.option(nd.Watchdog)
    assert nd._LAYOUTS[len(a)].tags == (26, 17)  # a was cached, b walked every time


def test_cached_layout_keeps_the_checksum_error(capture: bytes) -> None:
    parse_navdata(capture)
    assert len(capture) in nd._LAYOUTS  # the layout of this length is known now
    bad = bytearray(capture)
    bad[100] ^= 0x01
    with pytest.raises(NavdataError, match="checksum mismatch") as info:
        parse_navdata(bytes(bad))
    assert str(nd.checksum(bytes(bad[:2112]))) in str(info.value)


def test_cached_layout_with_one_size_changed_raises_as_the_walk(capture: bytes) -> None:
    parse_navdata(capture)
    assert len(capture) in nd._LAYOUTS
    bad = bytearray(capture)
    struct.pack_into("<H", bad, 18, 3)  # the demo block's size field: below 4
    with pytest.raises(NavdataError, match="has size 3 < 4"):
        parse_navdata(bytes(bad))


@pytest.mark.parametrize("kind", [bytearray, memoryview])
def test_other_buffers_parse_as_bytes(capture: bytes, kind: type) -> None:
    source = bytearray(capture)
    nav = parse_navdata(kind(source))
    source[20:40] = bytes(20)  # the caller reuses its buffer before the options are read
    assert nav == parse_navdata(capture)
    raw = parse_navdata(kind(bytearray(_packet([(99, b"abc")])))).options
    assert raw == (RawOption(99, b"abc"),) and type(raw[0].data) is bytes


def _bits(value: object) -> object:
    if isinstance(value, float):
        return struct.pack("<d", value)  # NaN payloads compare too
    if isinstance(value, tuple):
        return tuple(_bits(v) for v in value)
    return value


@given(st.lists(st.integers(0, 30), max_size=10), st.data())
@settings(max_examples=150, deadline=None)
def test_a_cached_layout_decodes_every_block_as_one_at_a_time(
    tags: list[int], data: st.DataObject
) -> None:
    # The cached layout decodes all blocks from one unpack of the packet; option(cls)
    # decodes one block alone: bit for bit the same values (NaN and inf included).
    blocks = []
    for tag in tags:
        codec = nd._CODECS.get(tag)
        size = codec.size if codec is not None and data.draw(st.booleans()) else None
        blocks.append((tag, data.draw(st.binary(min_size=size or 0, max_size=size or 40))))
    packet = _packet(blocks)
    nd._LAYOUTS.clear()
    every = parse_navdata(packet).options
    assert len(packet) in nd._LAYOUTS
    assert len(every) == len(blocks)
    for option in every:
        alone = parse_navdata(packet).option(type(option))
        assert alone is not None
        first = next(o for o in every if isinstance(o, type(option)))
        assert _bits(dataclasses.astuple(alone)) == _bits(dataclasses.astuple(first))  # type: ignore[call-overload]
