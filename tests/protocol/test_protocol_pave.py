"""PaVE framing against the real captures in ../shared/fixtures/real (ground truth)."""

from __future__ import annotations

import struct
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ardrone_autoland.errors import PaveError, ProtocolError
from ardrone_autoland.protocol.pave import (
    MAX_PAYLOAD_SIZE,
    FrameType,
    PaveFrame,
    PaveFramer,
    build_pave,
    h264_parameter_set_sizes,
    parse_pave,
    pave_bytes,
)

# Byte offsets of the fixed header (video_encapsulation.h), used to corrupt captures.
PAYLOAD_SIZE_AT = 8
HEADER_SIZE_AT = 6
FRAME_TYPE_AT = 30

_CAPTURES: dict[str, bytes] = {}


def _capture(fixtures_dir: Path, name: str) -> bytes:
    if name not in _CAPTURES:
        _CAPTURES[name] = (fixtures_dir / "real" / name).read_bytes()
    return _CAPTURES[name]


@pytest.fixture
def pave64(fixtures_dir: Path) -> bytes:
    return _capture(fixtures_dir, "pave.bin")


@pytest.fixture
def pave68(fixtures_dir: Path) -> bytes:
    return _capture(fixtures_dir, "pave-68.bin")


def frame_offsets(data: bytes) -> list[int]:
    """Independent walk of a clean capture using only header_size / payload_size."""
    offsets = []
    pos = 0
    while pos < len(data):
        offsets.append(pos)
        header_size, payload_size = struct.unpack_from("<HI", data, pos + HEADER_SIZE_AT)
        pos += header_size + payload_size
    assert pos == len(data)
    return offsets


def feed_all(framer: PaveFramer, data: bytes, chunks: list[int] | None = None) -> list[PaveFrame]:
    frames: list[PaveFrame] = []
    if chunks is None:
        return framer.feed(data)
    pos = 0
    for size in chunks:
        frames += framer.feed(data[pos : pos + size])
        pos += size
    frames += framer.feed(data[pos:])
    return frames


def test_pave_bin_known_values(pave64: bytes) -> None:
    framer = PaveFramer()
    frames = framer.feed(pave64)
    assert len(frames) == 20
    first = frames[0]
    assert first.version == 2
    assert first.video_codec == 4
    assert first.header_size == 64
    assert first.payload_size == 2632
    assert len(first.payload) == 2632
    assert (first.encoded_width, first.encoded_height) == (640, 368)
    assert (first.display_width, first.display_height) == (640, 360)
    assert first.frame_number == 17368
    assert first.timestamp_ms == 1792570814
    assert first.frame_type is FrameType.P
    assert first.stream_id == 5
    # Further values of the same capture, as node-ar-drone's own test lists them.
    assert (first.total_chuncks, first.chunck_index, first.control) == (1, 0, 0)
    assert first.stream_byte_position_lw == 72366960
    assert first.stream_byte_position_uw == 0
    assert (first.total_slices, first.slice_index) == (1, 0)
    assert (first.header1_size, first.header2_size) == (0, 0)
    assert first.advertised_size == 2632
    assert first.header_extra == b""
    assert [i for i, f in enumerate(frames) if f.is_idr] == [3, 18]
    assert all(f.frame_type is FrameType.P for i, f in enumerate(frames) if i not in (3, 18))
    # The IDR frames carry SPS + PPS, and their sizes agree with the payload.
    for i in (3, 18):
        assert (frames[i].header1_size, frames[i].header2_size) == (14, 10)
        assert h264_parameter_set_sizes(frames[i].payload) == (14, 10)
    assert framer.resyncs == 0
    assert framer.skipped_bytes == 0
    assert framer.pending_bytes == 0
    assert framer.frames == 20


def test_pave_68_known_values(pave68: bytes) -> None:
    framer = PaveFramer()
    frames = framer.feed(pave68)
    assert len(frames) == 5
    first = frames[0]
    assert first.header_size == 68
    assert first.payload_size == 10180
    assert first.frame_number == 245401
    assert first.timestamp_ms == 8015353
    assert first.frame_type is FrameType.IDR
    assert first.is_idr
    assert (first.header1_size, first.header2_size) == (14, 10)
    assert len(first.header_extra) == 4
    # trusting header_size: the payload starts with the SPS start code, not header bytes
    assert first.payload.startswith(b"\x00\x00\x00\x01\x67")
    assert [f.frame_number for f in frames] == list(range(245401, 245406))
    assert all(not f.is_idr for f in frames[1:])
    assert (framer.resyncs, framer.skipped_bytes, framer.pending_bytes) == (0, 0, 0)


def test_frames_match_an_independent_walk(pave64: bytes, pave68: bytes) -> None:
    for data in (pave64, pave68):
        frames = PaveFramer().feed(data)
        offsets = frame_offsets(data)
        assert len(frames) == len(offsets)
        for frame, start in zip(frames, offsets, strict=True):
            end = start + frame.header_size + frame.payload_size
            assert frame.payload == data[start + frame.header_size : end]


@pytest.mark.parametrize("name", ["pave.bin", "pave-68.bin"])
def test_one_byte_at_a_time_gives_the_same_frames(fixtures_dir: Path, name: str) -> None:
    data = _capture(fixtures_dir, name)
    whole = PaveFramer().feed(data)
    framer = PaveFramer()
    bytewise: list[PaveFrame] = []
    for i in range(len(data)):
        bytewise += framer.feed(data[i : i + 1])
    assert bytewise == whole
    assert (framer.resyncs, framer.skipped_bytes, framer.pending_bytes) == (0, 0, 0)


@pytest.mark.parametrize("name", ["pave.bin", "pave-68.bin"])
def test_wire_bytes_round_trip_exactly(fixtures_dir: Path, name: str) -> None:
    data = _capture(fixtures_dir, name)
    frames = PaveFramer().feed(data)
    assert b"".join(pave_bytes(f) for f in frames) == data
    for frame in frames:
        assert parse_pave(pave_bytes(frame)) == frame


def test_build_pave_defaults_reproduce_the_2_0_firmware_header(pave68: bytes) -> None:
    real = PaveFramer().feed(pave68)[0]
    built = build_pave(
        real.payload,
        frame_number=real.frame_number,
        timestamp_ms=real.timestamp_ms,
        frame_type=FrameType.IDR,
        stream_byte_position=real.stream_byte_position,
        # undocumented bytes the firmware fills in; everything else comes from defaults
        reserved3=real.reserved3,
        header_extra=real.header_extra,
    )
    assert built == pave68[: 68 + 10180]
    zeros = parse_pave(
        build_pave(b"\x00\x00\x00\x01\x41", frame_number=7, timestamp_ms=8, frame_type=3)
    )
    assert zeros.header_size == 68
    assert zeros.header_extra == bytes(4)
    assert (zeros.header1_size, zeros.header2_size) == (0, 0)
    assert zeros.advertised_size == 5


def test_garbage_prefix_resyncs_at_the_first_signature(pave64: bytes) -> None:
    garbage = bytes(range(256)) * 3 + b"PaV"  # ends with a near-signature
    framer = PaveFramer()
    frames = framer.feed(garbage + pave64)
    assert frames == PaveFramer().feed(pave64)
    assert framer.skipped_bytes == len(garbage)
    assert framer.resyncs == 1


def test_stream_joined_mid_frame(pave64: bytes) -> None:
    """Real TCP captures start inside a frame: the partial frame is skipped."""
    offsets = frame_offsets(pave64)
    cut = offsets[1] - 1000
    framer = PaveFramer()
    frames = framer.feed(pave64[cut:])
    assert [f.frame_number for f in frames] == [
        f.frame_number for f in PaveFramer().feed(pave64)[1:]
    ]
    assert framer.skipped_bytes == 1000
    assert framer.resyncs == 1


@pytest.mark.parametrize("bad_size", [0xFFFFFFFF, MAX_PAYLOAD_SIZE + 1, 1 << 30])
def test_corrupted_payload_size_loses_only_that_frame(pave64: bytes, bad_size: int) -> None:
    offsets = frame_offsets(pave64)
    k = 7
    corrupted = bytearray(pave64)
    struct.pack_into("<I", corrupted, offsets[k] + PAYLOAD_SIZE_AT, bad_size)
    good = PaveFramer().feed(pave64)
    for chunks in (None, [1] * 20000, [4096] * 30):
        framer = PaveFramer()
        frames = feed_all(framer, bytes(corrupted), chunks)
        assert frames == good[:k] + good[k + 1 :]
        assert len(good) - len(frames) == 1
        assert framer.resyncs == 1
        assert framer.skipped_bytes == offsets[k + 1] - offsets[k]
        assert framer.pending_bytes == 0


@pytest.mark.parametrize("bad_size", [200_000, 3_000_000, MAX_PAYLOAD_SIZE])
def test_plausible_but_wrong_payload_size_loses_only_that_frame(
    pave64: bytes, bad_size: int
) -> None:
    # Below the sanity bound: without a look inside the claimed payload the framer would
    # swallow the following frames (200 kB is seconds of 2.0 video) into one bad frame.
    offsets = frame_offsets(pave64)
    k = 4
    corrupted = bytearray(pave64)
    struct.pack_into("<I", corrupted, offsets[k] + PAYLOAD_SIZE_AT, bad_size)
    good = PaveFramer().feed(pave64)
    for chunks in (None, [1] * 20000, [1460] * 80, [7, 64, 3] * 4000):
        framer = PaveFramer()
        frames = feed_all(framer, bytes(corrupted), chunks)
        assert frames == good[:k] + good[k + 1 :]
        assert framer.resyncs == 1
        assert framer.skipped_bytes == offsets[k + 1] - offsets[k]
        assert framer.pending_bytes == 0


def test_signature_bytes_inside_a_payload_do_not_cut_the_frame(pave68: bytes) -> None:
    # "PaVE" in H.264 data, even followed by a copy of the frame's own header, is not a
    # later frame: the frame stays whole.
    good = PaveFramer().feed(pave68)
    own_header = pave68[:68]
    payload = b"xxPaVEyy" + own_header + good[1].payload
    data = build_pave(
        payload, frame_number=good[0].frame_number, timestamp_ms=1, frame_type=FrameType.P
    )
    for chunks in (None, [1] * len(data)):
        frames = feed_all(PaveFramer(), data, chunks)
        assert len(frames) == 1 and frames[0].payload == payload


def test_too_small_payload_size_truncates_only_that_frame(pave64: bytes) -> None:
    offsets = frame_offsets(pave64)
    k = 5
    corrupted = bytearray(pave64)
    struct.pack_into("<I", corrupted, offsets[k] + PAYLOAD_SIZE_AT, 100)
    good = PaveFramer().feed(pave64)
    framer = PaveFramer()
    frames = framer.feed(bytes(corrupted))
    assert len(frames) == 20
    assert frames[k].payload == good[k].payload[:100]
    assert frames[:k] + frames[k + 1 :] == good[:k] + good[k + 1 :]
    assert framer.skipped_bytes == offsets[k + 1] - offsets[k] - 64 - 100
    assert framer.resyncs == 1


@pytest.mark.parametrize(
    ("offset", "fmt", "value"),
    [(HEADER_SIZE_AT, "<H", 12), (HEADER_SIZE_AT, "<H", 60000), (FRAME_TYPE_AT, "<B", 9)],
)
def test_other_corrupted_header_fields_resync(
    pave68: bytes, offset: int, fmt: str, value: int
) -> None:
    offsets = frame_offsets(pave68)
    corrupted = bytearray(pave68)
    struct.pack_into(fmt, corrupted, offsets[2] + offset, value)
    good = PaveFramer().feed(pave68)
    framer = PaveFramer()
    assert framer.feed(bytes(corrupted)) == good[:2] + good[3:]
    assert framer.resyncs == 1


def test_truncated_final_frame_waits(pave68: bytes) -> None:
    offsets = frame_offsets(pave68)
    cut = offsets[4] + 68 + 50
    framer = PaveFramer()
    frames = framer.feed(pave68[:cut])
    assert len(frames) == 4
    assert framer.pending_bytes == 68 + 50
    assert framer.feed(pave68[cut:])[0] == PaveFramer().feed(pave68)[4]
    assert framer.pending_bytes == 0


def test_garbage_alone_is_never_buffered() -> None:
    framer = PaveFramer()
    for _ in range(100):
        assert framer.feed(b"\x00" * 10_000 + b"xyz") == []
        assert framer.pending_bytes <= 3
    assert framer.skipped_bytes == 100 * 10_003 - framer.pending_bytes
    assert framer.resyncs == 1


def test_payload_bound_caps_the_buffer() -> None:
    framer = PaveFramer(max_payload_size=1000)
    too_big = build_pave(bytes(1001), frame_number=1, timestamp_ms=1, frame_type=FrameType.P)
    fine = build_pave(bytes(1000), frame_number=2, timestamp_ms=2, frame_type=FrameType.P)
    frames = framer.feed(too_big + fine)
    assert [f.frame_number for f in frames] == [2]
    assert framer.resyncs == 1


def test_version_3_header_76_bytes_parses() -> None:
    extra = bytes(range(100, 112))
    payload = b"\x00\x00\x00\x01\x65" + bytes(range(200))
    data = build_pave(
        payload,
        frame_number=42,
        timestamp_ms=123456,
        frame_type=FrameType.I,
        version=3,
        header_size=76,
        encoded_width=1280,
        encoded_height=720,
        display_width=1280,
        display_height=720,
        stream_id=2,
        header_extra=extra,
        stream_byte_position=(5 << 32) + 17,
    )
    assert len(data) == 76 + len(payload)
    assert data[6:8] == struct.pack("<H", 76)
    framer = PaveFramer()
    (frame,) = framer.feed(data + data[:10])
    assert frame.version == 3
    assert frame.header_size == 76
    assert frame.header_extra == extra
    assert frame.payload == payload
    assert (frame.frame_number, frame.timestamp_ms) == (42, 123456)
    assert frame.frame_type is FrameType.I
    assert (frame.encoded_width, frame.display_height) == (1280, 720)
    assert (frame.stream_byte_position_uw, frame.stream_byte_position_lw) == (5, 17)
    assert frame.stream_byte_position == (5 << 32) + 17
    assert framer.pending_bytes == 10


def test_parse_pave_errors_are_pave_errors(pave68: bytes) -> None:
    one = pave68[: 68 + 10180]
    with pytest.raises(PaveError, match="too short"):
        parse_pave(one[:10])
    with pytest.raises(PaveError, match="header says"):
        parse_pave(one[:-1])
    with pytest.raises(PaveError, match="header says"):
        parse_pave(one + b"\x00")
    with pytest.raises(PaveError, match="signature"):
        parse_pave(b"PaVX" + one[4:])


def test_build_pave_rejects_what_the_framer_would_reject() -> None:
    with pytest.raises(PaveError):
        build_pave(b"", frame_number=1, timestamp_ms=1, frame_type=7)
    with pytest.raises(PaveError):
        build_pave(b"", frame_number=-1, timestamp_ms=1, frame_type=3)
    with pytest.raises(PaveError):
        build_pave(b"", frame_number=1, timestamp_ms=1 << 32, frame_type=3)
    with pytest.raises(PaveError):
        build_pave(b"", frame_number=1, timestamp_ms=1, frame_type=3, header_size=63)
    with pytest.raises(PaveError):
        build_pave(b"", frame_number=1, timestamp_ms=1, frame_type=3, header_extra=b"x")


# --- hypothesis -----------------------------------------------------------------------

FAST = settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)


@given(st.binary(max_size=4000), st.lists(st.integers(1, 600), max_size=20))
@settings(max_examples=200, deadline=None)
def test_random_bytes_never_break_the_framer(data: bytes, chunks: list[int]) -> None:
    framer = PaveFramer()
    try:
        whole = framer.feed(data)
        chunked = feed_all(PaveFramer(), data, chunks)
    except ProtocolError:
        return
    assert chunked == whole
    assert framer.pending_bytes + framer.skipped_bytes + sum(
        f.header_size + f.payload_size for f in whole
    ) == len(data)


@given(st.binary(max_size=300))
@settings(max_examples=200, deadline=None)
def test_random_bytes_into_parse_raise_only_pave_error(data: bytes) -> None:
    for blob in (data, b"PaVE" + data):
        try:
            parse_pave(blob)
        except ProtocolError as exc:
            assert isinstance(exc, PaveError)


@given(st.data())
@FAST
def test_any_chunking_of_the_real_captures(fixtures_dir: Path, data: st.DataObject) -> None:
    name = data.draw(st.sampled_from(["pave.bin", "pave-68.bin"]))
    capture = _capture(fixtures_dir, name)
    chunks = data.draw(st.lists(st.integers(1, 9000), min_size=1, max_size=60))
    assert feed_all(PaveFramer(), capture, chunks) == PaveFramer().feed(capture)


@given(st.data())
@FAST
def test_garbage_between_real_frames_is_skipped(fixtures_dir: Path, data: st.DataObject) -> None:
    capture = _capture(fixtures_dir, "pave-68.bin")
    offsets = frame_offsets(capture)
    pieces = [capture[a:b] for a, b in zip(offsets, [*offsets[1:], len(capture)], strict=True)]
    garbage = [
        data.draw(st.binary(max_size=300).filter(lambda g: b"PaVE" not in g)) for _ in pieces
    ]
    stream = b"".join(g + p for g, p in zip(garbage, pieces, strict=True))
    chunks = data.draw(st.lists(st.integers(1, 5000), max_size=30))
    framer = PaveFramer()
    assert feed_all(framer, stream, chunks) == PaveFramer().feed(capture)
    assert framer.skipped_bytes == sum(len(g) for g in garbage)
    assert framer.resyncs == sum(1 for g in garbage if g)


frame_fields = st.fixed_dictionaries(
    {
        "frame_number": st.integers(0, 2**32 - 1),
        "timestamp_ms": st.integers(0, 2**32 - 1),
        "frame_type": st.sampled_from(list(FrameType)),
        "encoded_width": st.integers(0, 2**16 - 1),
        "encoded_height": st.integers(0, 2**16 - 1),
        "display_width": st.integers(0, 2**16 - 1),
        "display_height": st.integers(0, 2**16 - 1),
        "header_size": st.sampled_from([64, 68, 76]),
        "version": st.integers(0, 255),
        "video_codec": st.integers(0, 255),
        "stream_id": st.integers(0, 2**16 - 1),
        "stream_byte_position": st.integers(0, 2**64 - 1),
        "total_slices": st.integers(0, 255),
        "slice_index": st.integers(0, 255),
        "header1_size": st.integers(0, 255),
        "header2_size": st.integers(0, 255),
        "control": st.integers(0, 255),
    }
)


@given(frame_fields, st.binary(max_size=2000))
@settings(max_examples=150, deadline=None)
def test_build_parse_round_trip(fields: dict[str, int], payload: bytes) -> None:
    wire = build_pave(payload, **fields)  # type: ignore[arg-type]
    frame = parse_pave(wire)
    assert frame.payload == payload
    assert frame.payload_size == len(payload)
    assert frame.stream_byte_position == fields["stream_byte_position"]
    for key, value in fields.items():
        if key != "stream_byte_position":
            assert getattr(frame, key) == value, key
    assert pave_bytes(frame) == wire
    assert PaveFramer().feed(wire) == [frame]


@given(st.data())
@FAST
def test_bytes_bytearray_and_memoryview_input_frame_alike(
    fixtures_dir: Path, data: st.DataObject
) -> None:
    # bytes fed while nothing is held are framed in place; anything else goes through
    # the buffer: the frames and counters must not depend on which path ran.
    capture = _capture(fixtures_dir, data.draw(st.sampled_from(["pave.bin", "pave-68.bin"])))
    stream = (
        data.draw(st.binary(max_size=200)) + capture + capture[: data.draw(st.integers(0, 900))]
    )
    chunks = data.draw(st.lists(st.integers(1, 9000), min_size=1, max_size=40))
    kinds = data.draw(st.lists(st.sampled_from([bytes, bytearray, memoryview]), min_size=1))
    reference = PaveFramer()
    expected = reference.feed(stream)
    framer = PaveFramer()
    frames: list[PaveFrame] = []
    pos = 0
    for i, size in enumerate([*chunks, len(stream)]):
        frames += framer.feed(kinds[i % len(kinds)](stream[pos : pos + size]))
        pos += size
    assert frames == expected
    assert all(type(f.payload) is bytes and type(f.header_extra) is bytes for f in frames)
    assert (framer.pending_bytes, framer.resyncs, framer.skipped_bytes, framer.frames) == (
        reference.pending_bytes,
        reference.resyncs,
        reference.skipped_bytes,
        reference.frames,
    )
