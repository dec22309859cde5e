"""PaveFramer holds a frame's payload as the segments came and scans each segment once:
after every feed, what it returned so far and its counters must be those of a framer fed
the same bytes in one piece, on real captures with corrupt sizes, garbage and signature
bytes inside payloads."""

from __future__ import annotations

import struct
from pathlib import Path

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ardrone_autoland.protocol.pave import FrameType, PaveFrame, PaveFramer, build_pave

PAYLOAD_SIZE_AT = 8


def _offsets(data: bytes) -> list[int]:
    offsets, pos = [], 0
    while pos < len(data):
        offsets.append(pos)
        header_size, payload_size = struct.unpack_from("<HI", data, pos + 6)
        pos += header_size + payload_size
    return offsets


def _state(framer: PaveFramer) -> tuple[int, int, int, int]:
    return (framer.pending_bytes, framer.resyncs, framer.skipped_bytes, framer.frames)


@given(st.data())
@settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
def test_every_prefix_frames_as_if_fed_whole(fixtures_dir: Path, data: st.DataObject) -> None:
    capture = (fixtures_dir / "real" / "pave-68.bin").read_bytes()
    offsets = _offsets(capture)
    corrupted = bytearray(capture)
    # A plausible but wrong payload_size (the next frames lie inside its claim), a frame
    # whose payload holds "PaVE" and a copy of its own header, and some garbage.
    k = data.draw(st.integers(0, len(offsets) - 2))
    struct.pack_into("<I", corrupted, offsets[k] + PAYLOAD_SIZE_AT, 200_000)
    decoy = build_pave(
        b"xxPaVEyy" + capture[:68] + bytes(300),
        frame_number=1,
        timestamp_ms=1,
        frame_type=FrameType.P,
    )
    garbage = data.draw(st.binary(max_size=200))
    stream = garbage + decoy + bytes(corrupted)
    cuts = sorted(data.draw(st.lists(st.integers(1, len(stream) - 1), max_size=25, unique=True)))
    framer = PaveFramer()
    frames: list[PaveFrame] = []
    for a, b in zip([0, *cuts], [*cuts, len(stream)], strict=True):
        frames += framer.feed(stream[a:b])
        whole = PaveFramer()
        assert frames == whole.feed(stream[:b])
        assert _state(framer) == _state(whole)
