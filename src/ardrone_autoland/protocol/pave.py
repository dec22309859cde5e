"""PaVE (Parrot Video Encapsulation): the framing of the H.264 stream on TCP 5555.

Sans-IO: `PaveFramer.feed(bytes) -> list[PaveFrame]` and `build_pave(...) -> bytes`; no
sockets, no clocks. Stdlib and `ardrone_autoland.errors` only.

Every frame on the video socket is a little-endian header followed by `payload_size` bytes
of H.264 (one access unit per frame on the 2.0). The first 64 bytes of the header have the
layout of `parrot_video_encapsulation_t` in Parrot's `video_encapsulation.h`
(ARDroneLib/Soft/Common), and the field names here follow it, Parrot's spellings
(`total_chuncks`, `chunck_index`) included, so they can be matched against the SDK:

    off size field                      off size field
     0   4  signature "PaVE"             30   1  frame_type (FrameType)
     4   1  version                      31   1  control
     5   1  video_codec (4 = H.264)      32   4  stream_byte_position_lw
     6   2  header_size                  36   4  stream_byte_position_uw
     8   4  payload_size                 40   2  stream_id
    12   2  encoded_stream_width         42   1  total_slices
    14   2  encoded_stream_height        43   1  slice_index
    16   2  display_width                44   1  header1_size (SPS bytes, start code incl.)
    18   2  display_height               45   1  header2_size (PPS bytes, start code incl.)
    20   4  frame_number                 46   2  reserved2
    24   4  timestamp (ms)               48   4  advertised_size
    28   1  total_chuncks                52  12  reserved3
    29   1  chunck_index

Headers longer than 64 bytes exist (68 bytes from the 2.0 firmware, 76 bytes in version 3
streams); their extra bytes are undocumented, so they are kept raw in `header_extra` and the
framer always trusts `header_size` to find the payload. Two names are shortened to match
the module contracts: `encoded_width` / `encoded_height`, and the timestamp is
`timestamp_ms` (its wire unit).
"""

from __future__ import annotations

import re
import struct
from dataclasses import dataclass, fields
from enum import IntEnum
from typing import Any

from ardrone_autoland.errors import PaveError
from ardrone_autoland.protocol._slots import slots_unpacker

__all__ = [
    "CODEC_H264",
    "MAX_HEADER_SIZE",
    "MAX_PAYLOAD_SIZE",
    "MIN_HEADER_SIZE",
    "SIGNATURE",
    "FrameType",
    "PaveFrame",
    "PaveFramer",
    "build_pave",
    "h264_parameter_set_sizes",
    "parse_pave",
    "pave_bytes",
]

SIGNATURE = b"PaVE"
MIN_HEADER_SIZE = 64
# header_size is a uint16, but real headers are 64, 68 or 76 bytes; anything far larger is a
# corrupted field, and accepting it would make the framer swallow the following frames.
MAX_HEADER_SIZE = 256
# A 640x368 H.264 frame is tens of kB and a 720p IDR a few hundred; 4 MiB means the field is
# corrupt, and honouring it would buffer megabytes of good frames into one bad one.
MAX_PAYLOAD_SIZE = 4 * 1024 * 1024

CODEC_H264 = 4  # CODEC_MPEG4_AVC in parrot_video_encapsulation_codecs_t

_FIXED = struct.Struct("<4sBBHIHHHHIIBBBBIIHBBBB2sI12s")
assert _FIXED.size == MIN_HEADER_SIZE
# Indices into the unpacked fixed header, for the checks that compare two headers.
_F_HEADER_SIZE, _F_WIDTH, _F_HEIGHT, _F_FRAME_NUMBER = 3, 5, 6, 9
_F_STREAM_ID, _F_SLICE_INDEX = 17, 19
# The drone skips frame numbers when its encoder drops frames (the real pave.bin jumps by
# 195), so "a later frame" allows a wide window.
_MAX_FRAME_NUMBER_STEP = 10_000


class FrameType(IntEnum):
    """parrot_video_encapsulation_frametypes_t."""

    UNKNOWN = 0
    IDR = 1  # SPS + PPS followed by an IDR picture: where decoding can start
    I = 2  # noqa: E741 (Parrot's name)
    P = 3
    HEADERS = 4


_FRAME_TYPES = tuple(FrameType)
_FRAME_TYPES_COUNT = len(_FRAME_TYPES)

# Scanning every payload byte for a signature is most of the framer's work (60 % of its
# instructions on a real capture): re's literal search is the fastest in CPython 3.11,
# 0.43 ns a byte against 0.7 for bytes.find (rfind: as re; ctypes memmem: 1.4 us a call).
_find_signature = re.compile(re.escape(SIGNATURE)).search
# A signature split across two segments makes the second start with one of these.
_SPLIT_SIGNATURE_ENDS = frozenset(SIGNATURE[1:])


@dataclass(frozen=True, slots=True)
class PaveFrame:
    """One PaVE frame: the header fields and the H.264 payload."""

    version: int
    video_codec: int
    header_size: int
    payload_size: int
    encoded_width: int
    encoded_height: int
    display_width: int
    display_height: int
    frame_number: int
    timestamp_ms: int
    total_chuncks: int
    chunck_index: int
    frame_type: FrameType
    control: int
    stream_byte_position_lw: int
    stream_byte_position_uw: int
    stream_id: int
    total_slices: int
    slice_index: int
    header1_size: int
    header2_size: int
    reserved2: bytes
    advertised_size: int
    reserved3: bytes
    header_extra: bytes  # bytes header_size - 64 .. header_size, undocumented, kept raw
    payload: bytes

    @property
    def is_idr(self) -> bool:
        return self.frame_type is FrameType.IDR

    @property
    def stream_byte_position(self) -> int:
        return (self.stream_byte_position_uw << 32) | self.stream_byte_position_lw

    def __repr__(self) -> str:
        # The payload is tens of kB: a dataclass repr of it floods logs and test output.
        return (
            f"PaveFrame(frame_number={self.frame_number}, timestamp_ms={self.timestamp_ms}, "
            f"frame_type={self.frame_type.name}, header_size={self.header_size}, "
            f"payload_size={self.payload_size}, "
            f"encoded={self.encoded_width}x{self.encoded_height}, "
            f"display={self.display_width}x{self.display_height})"
        )


def _check_header(fields: tuple[Any, ...]) -> str | None:
    """Why these unpacked fixed-header fields cannot be a real header, or None."""
    header_size: int = fields[3]
    payload_size: int = fields[4]
    frame_type: int = fields[13]
    if fields[0] != SIGNATURE:
        return "bad signature"
    if not MIN_HEADER_SIZE <= header_size <= MAX_HEADER_SIZE:
        return f"header_size {header_size} outside {MIN_HEADER_SIZE}..{MAX_HEADER_SIZE}"
    if payload_size > MAX_PAYLOAD_SIZE:
        return f"payload_size {payload_size} above {MAX_PAYLOAD_SIZE}"
    if frame_type >= len(_FRAME_TYPES):
        # Only five values exist; anything else is a corrupted header, and rejecting it makes
        # a false "PaVE" inside garbage much less likely to be taken for a frame.
        return f"frame_type {frame_type} unknown"
    return None


def _is_later_header(current: tuple[Any, ...], candidate: tuple[Any, ...]) -> bool:
    """Whether `candidate` is a valid header of a later frame (or slice) of the same stream.

    Used to spot the next frame inside the claimed payload of `current`: that means
    `current`'s payload_size is corrupt. Several fields must agree, so H.264 bytes that
    happen to spell "PaVE" are not taken for a header.
    """
    if _check_header(candidate) is not None:
        return False
    for i in (_F_HEADER_SIZE, _F_WIDTH, _F_HEIGHT, _F_STREAM_ID):
        if candidate[i] != current[i]:
            return False
    step = (candidate[_F_FRAME_NUMBER] - current[_F_FRAME_NUMBER]) % (1 << 32)
    if step == 0:
        return bool(candidate[_F_SLICE_INDEX] > current[_F_SLICE_INDEX])
    return bool(step <= _MAX_FRAME_NUMBER_STEP)


# (fixed-header fields, header_extra, payload) -> PaveFrame, straight from the unpacked
# tuple (its first item is the signature; the frame type is made a FrameType).
_FIELD_NAMES = [f.name for f in fields(PaveFrame)]
_make_frame = slots_unpacker(
    PaveFrame,
    "f, header_extra, payload",
    "f",
    ["_signature", *_FIELD_NAMES[:12], "_frame_type", *_FIELD_NAMES[13:24]],
    {"frame_type": "_types[_frame_type]", "header_extra": "header_extra", "payload": "payload"},
    {"_types": _FRAME_TYPES},
)


def parse_pave(data: bytes) -> PaveFrame:
    """Parse exactly one complete PaVE frame (header + payload, nothing after it).

    Raises `PaveError` naming what is wrong. For a byte stream use `PaveFramer`.
    """
    if len(data) < MIN_HEADER_SIZE:
        raise PaveError(f"PaVE frame too short: {len(data)} bytes, header needs 64")
    fields = _FIXED.unpack_from(data)
    problem = _check_header(fields)
    if problem is not None:
        raise PaveError(f"invalid PaVE header: {problem}")
    header_size: int = fields[3]
    payload_size: int = fields[4]
    total = header_size + payload_size
    if len(data) != total:
        raise PaveError(
            f"PaVE frame is {len(data)} bytes, header says {header_size} + {payload_size}"
        )
    return _make_frame(fields, bytes(data[MIN_HEADER_SIZE:header_size]), bytes(data[header_size:]))


def h264_parameter_set_sizes(payload: bytes) -> tuple[int, int]:
    """Sizes of a leading SPS and PPS NAL unit, start codes included, as the firmware fills
    header1_size / header2_size; (0, 0) when the payload does not start with an SPS."""
    sizes = []
    pos = 0
    for nal_type in (7, 8):  # SPS, then PPS
        if payload.startswith(b"\x00\x00\x00\x01", pos):
            start_len = 4
        elif payload.startswith(b"\x00\x00\x01", pos):
            start_len = 3
        else:
            break
        if len(payload) <= pos + start_len or payload[pos + start_len] & 0x1F != nal_type:
            break
        nxt = payload.find(b"\x00\x00\x01", pos + start_len + 1)
        if nxt < 0:
            break
        if payload[nxt - 1] == 0:  # 4-byte start code of the next NAL unit
            nxt -= 1
        sizes.append(nxt - pos)
        pos = nxt
    if len(sizes) != 2:
        return (0, 0)
    return (sizes[0], sizes[1])


def build_pave(
    payload: bytes,
    *,
    frame_number: int,
    timestamp_ms: int,
    frame_type: FrameType | int,
    encoded_width: int = 640,
    encoded_height: int = 368,
    display_width: int = 640,
    display_height: int = 360,
    header_size: int = 68,
    version: int = 2,
    video_codec: int = CODEC_H264,
    stream_id: int = 1,
    total_chuncks: int = 1,
    chunck_index: int = 0,
    control: int = 0,
    stream_byte_position: int = 0,
    total_slices: int = 1,
    slice_index: int = 0,
    header1_size: int | None = None,
    header2_size: int | None = None,
    reserved2: bytes = b"\x00\x00",
    advertised_size: int | None = None,
    reserved3: bytes = bytes(12),
    header_extra: bytes | None = None,
) -> bytes:
    """One PaVE frame as the AR.Drone 2.0 firmware writes it (68-byte header by default).

    `header1_size` / `header2_size` default to the SPS / PPS sizes found at the start of an
    IDR payload (0 otherwise), `advertised_size` to the payload size, `header_extra` to
    zeros filling the header past 64 bytes. Raises `PaveError` for values that do not fit
    their wire fields, so the fake drone cannot send a stream the framer would reject.
    """
    ftype = int(frame_type)
    if not MIN_HEADER_SIZE <= header_size <= MAX_HEADER_SIZE:
        raise PaveError(f"header_size {header_size} outside {MIN_HEADER_SIZE}..{MAX_HEADER_SIZE}")
    if len(payload) > MAX_PAYLOAD_SIZE:
        raise PaveError(f"payload of {len(payload)} bytes above {MAX_PAYLOAD_SIZE}")
    if not 0 <= ftype < len(_FRAME_TYPES):
        raise PaveError(f"frame_type {ftype} unknown")
    if not 0 <= stream_byte_position < 1 << 64:
        raise PaveError(f"stream_byte_position {stream_byte_position} does not fit 64 bits")
    extra_len = header_size - MIN_HEADER_SIZE
    if header_extra is None:
        header_extra = bytes(extra_len)
    if len(header_extra) != extra_len:
        raise PaveError(f"header_extra is {len(header_extra)} bytes, header_size needs {extra_len}")
    if len(reserved2) != 2 or len(reserved3) != 12:
        raise PaveError("reserved2 must be 2 bytes and reserved3 12 bytes")
    if header1_size is None or header2_size is None:
        sps, pps = h264_parameter_set_sizes(payload) if ftype == FrameType.IDR else (0, 0)
        header1_size = sps if header1_size is None else header1_size
        header2_size = pps if header2_size is None else header2_size
    try:
        header = _FIXED.pack(
            SIGNATURE,
            version,
            video_codec,
            header_size,
            len(payload),
            encoded_width,
            encoded_height,
            display_width,
            display_height,
            frame_number,
            timestamp_ms,
            total_chuncks,
            chunck_index,
            ftype,
            control,
            stream_byte_position & 0xFFFFFFFF,
            stream_byte_position >> 32,
            stream_id,
            total_slices,
            slice_index,
            header1_size,
            header2_size,
            reserved2,
            len(payload) if advertised_size is None else advertised_size,
            reserved3,
        )
    except struct.error as exc:
        raise PaveError(f"PaVE field out of range: {exc}") from exc
    return b"".join((header, header_extra, payload))


def pave_bytes(frame: PaveFrame) -> bytes:
    """The exact wire bytes of a parsed frame (`parse_pave(pave_bytes(f)) == f`)."""
    if frame.payload_size != len(frame.payload):
        raise PaveError(
            f"payload_size {frame.payload_size} but payload has {len(frame.payload)} bytes"
        )
    return build_pave(
        frame.payload,
        frame_number=frame.frame_number,
        timestamp_ms=frame.timestamp_ms,
        frame_type=frame.frame_type,
        encoded_width=frame.encoded_width,
        encoded_height=frame.encoded_height,
        display_width=frame.display_width,
        display_height=frame.display_height,
        header_size=frame.header_size,
        version=frame.version,
        video_codec=frame.video_codec,
        stream_id=frame.stream_id,
        total_chuncks=frame.total_chuncks,
        chunck_index=frame.chunck_index,
        control=frame.control,
        stream_byte_position=frame.stream_byte_position,
        total_slices=frame.total_slices,
        slice_index=frame.slice_index,
        header1_size=frame.header1_size,
        header2_size=frame.header2_size,
        reserved2=frame.reserved2,
        advertised_size=frame.advertised_size,
        reserved3=frame.reserved3,
        header_extra=frame.header_extra,
    )


class PaveFramer:
    """Incremental PaVE framer with resynchronisation.

    `feed(data)` returns the frames completed by `data`. The output depends only on the
    bytes fed, never on how they were chunked. Garbage, a stream joined mid-frame, or a
    corrupted header (bad sizes or frame type) makes the framer scan forward to the next
    b"PaVE" and go on; `resyncs` counts those losses of sync and `skipped_bytes` the bytes
    thrown away. A payload_size that is corrupt but below the bound is caught too: while a
    payload arrives it is scanned for the header of a later frame of the same stream, and
    finding one ends the bad frame there, so one corrupt field costs one frame instead of
    stalling the video for megabytes. A truncated frame at the end of the stream simply
    waits: `pending_bytes` tells how much is held. Memory is bounded by one header plus
    `max_payload_size`.
    """

    __slots__ = (
        "_extra",
        "_fields",
        "_have",
        "_max_payload_size",
        "_need",
        "_parts",
        "_scan",
        "_synced",
        "_tail",
        "frames",
        "resyncs",
        "skipped_bytes",
    )

    def __init__(self, *, max_payload_size: int = MAX_PAYLOAD_SIZE) -> None:
        # A header is refused above either bound: one compare for both.
        self._max_payload_size = min(max_payload_size, MAX_PAYLOAD_SIZE)
        # Between calls the framer holds either `_tail`, bytes that may begin a frame (a
        # split signature, a header not complete yet), or the frame being completed: its
        # validated header fields and extra header bytes, and its payload so far as the
        # segments came (`_parts`, `_have` of `_need` bytes), joined once when complete.
        self._tail = b""
        self._fields: tuple[Any, ...] | None = None
        self._extra = b""
        self._parts: list[bytes] = []
        self._have = 0
        self._need = 0
        self._scan = 0  # payload offset where the embedded-header scan resumes
        self._synced = True  # False while scanning, so one loss of sync counts once
        self.frames = 0
        self.resyncs = 0
        self.skipped_bytes = 0

    @property
    def pending_bytes(self) -> int:
        """Bytes held for a frame not yet complete (or a possible signature start)."""
        if self._fields is None:
            return len(self._tail)
        return int(self._fields[3]) + self._have

    def reset(self) -> None:
        """Forget buffered bytes (after a reconnect); the counters are kept."""
        self._tail = b""
        self._fields = None
        self._parts = []
        self._synced = True

    def _skip(self, n: int) -> None:
        if self._synced:
            self.resyncs += 1
            self._synced = False
        self.skipped_bytes += n

    def feed(self, data: bytes) -> list[PaveFrame]:
        if type(data) is not bytes:
            data = bytes(data)
        fields = self._fields
        if fields is None:
            tail = self._tail
            if tail:
                self._tail = b""
                return self._frames(tail + data, 0)
            return self._frames(data, 0) if data else []
        # A frame is being completed. Most segments bring only more of its payload: no
        # signature in them, none split across the last segment (data[0] would go on
        # with it) and no candidate header waiting for its bytes. Then the scan for an
        # embedded header is one search of `data`, and the segment is kept as it came.
        have = self._have
        n = len(data)
        if n and self._scan >= have - 3 and data[0] not in _SPLIT_SIGNATURE_ENDS:
            total = have + n
            k = self._need - have  # the bytes of data that end the payload
            if total < self._need:
                if _find_signature(data) is None:
                    self._parts.append(data)
                    self._have = total
                    if self._scan < total - 3:
                        self._scan = total - 3
                    return []
            elif _find_signature(data, 0, k) is None:
                parts = self._parts
                if parts:
                    parts.append(data[:k])
                    payload = b"".join(parts)
                else:
                    payload = data[:k]
                out = [_make_frame(fields, self._extra, payload)]
                self._synced = True
                self.frames += 1
                # The next frame usually starts right here and ends in a later segment,
                # with no signature in the first part of its payload: held at once.
                if n - k >= MIN_HEADER_SIZE and data.startswith(SIGNATURE, k):
                    header = _FIXED.unpack_from(data, k)
                    start = k + header[3]
                    if (
                        header[4] <= self._max_payload_size
                        and MIN_HEADER_SIZE <= header[3] <= MAX_HEADER_SIZE
                        and header[13] < _FRAME_TYPES_COUNT
                        and start <= n < start + header[4]
                        and _find_signature(data, start) is None
                    ):
                        self._fields = header
                        self._extra = data[k + MIN_HEADER_SIZE : start]
                        self._have = n - start
                        self._parts = [data[start:]] if n > start else []
                        self._need = header[4]
                        self._scan = n - start - 3 if n - start > 3 else 0
                        return out
                self._fields = None
                self._parts = []
                if k < n:
                    out += self._frames(data, k)
                return out
        return self._continue(fields, data) if n else []

    def _keep(self, src: bytes, pos: int, header: tuple[Any, ...], scan: int) -> None:
        """Hold the frame whose valid header is at ``pos`` and whose payload goes past
        the end of ``src``; ``scan`` is the payload offset where the scan resumes."""
        start = pos + header[3]
        self._fields = header
        self._extra = src[pos + MIN_HEADER_SIZE : start]
        self._have = len(src) - start
        self._parts = [src[start:]] if self._have else []
        self._need = header[4]
        self._scan = scan

    def _continue(self, fields: tuple[Any, ...], data: bytes) -> list[PaveFrame]:
        """`data` for the frame being completed, in general: the embedded-header scan of
        _frame_at, in payload offsets, on `data` plus the held bytes where a signature
        may still start."""
        have = self._have
        need = self._need
        scan = self._scan
        total = have + len(data)
        limit = total if total < need else need
        if scan < have - 3 or (scan < have and data[0] in _SPLIT_SIGNATURE_ENDS):
            # A candidate header waits for its bytes (fewer than 64 of them are held),
            # or a signature may be split across the segments.
            base = scan
            window = self._held_tail(have - base) + data
        else:
            # No signature can start in the held bytes any more (a split one would go
            # on with data[0]): scan `data` only.
            base = have
            window = data
        start = scan - base if scan > base else 0
        end = limit - base
        while True:
            match = _find_signature(window, start, end)
            if match is None:
                # A signature may straddle `limit`: resume 3 bytes back next time.
                scan = base + (start if start > end - 3 else end - 3)
                break
            q = base + match.start()
            if q + MIN_HEADER_SIZE > need:
                scan = need  # no room for a header from here on
                break
            if q + MIN_HEADER_SIZE > total:
                scan = q  # decide when the candidate header has arrived
                break
            if _is_later_header(fields, _FIXED.unpack_from(window, q - base)):
                # payload_size was corrupt: the next frame starts inside this one.
                self._skip(fields[3] + q)
                self._fields = None
                self._parts = []
                return self._frames(window, q - base)
            start = q - base + 1
        if total < need:
            self._parts.append(data)
            self._have = total
            self._scan = scan
            return []
        k = need - have  # the bytes of data that end the payload
        self._parts.append(data[:k])
        frame = _make_frame(fields, self._extra, b"".join(self._parts))
        self._fields = None
        self._parts = []
        self._synced = True
        self.frames += 1
        out = self._frames(data, k)
        out.insert(0, frame)
        return out

    def _held_tail(self, n: int) -> bytes:
        """The last ``n`` payload bytes held (n < 64: a few segments at most)."""
        parts = self._parts
        piece = parts[-1]
        if len(piece) >= n:
            return piece[len(piece) - n :]
        pieces = []
        got = 0
        i = len(parts)
        while got < n:
            i -= 1
            pieces.append(parts[i])
            got += len(parts[i])
        pieces.reverse()
        return b"".join(pieces)[got - n :]

    def _frames(self, src: bytes, pos: int) -> list[PaveFrame]:
        """Frame ``src`` from ``pos`` while nothing is held; what is left unframed is
        kept (in `_tail`, or as the frame being completed)."""
        max_payload_size = self._max_payload_size
        out: list[PaveFrame] = []
        end = len(src)
        while True:
            if src.startswith(SIGNATURE, pos) and end - pos >= MIN_HEADER_SIZE:
                header = _FIXED.unpack_from(src, pos)
                header_size: int = header[3]
                payload_size: int = header[4]
                if (
                    payload_size <= max_payload_size
                    and MIN_HEADER_SIZE <= header_size <= MAX_HEADER_SIZE
                    and header[13] < _FRAME_TYPES_COUNT
                ):
                    start = pos + header_size
                    frame_end = start + payload_size
                    if frame_end <= end and _find_signature(src, start, frame_end) is None:
                        # The common case: a whole frame, no signature in its payload.
                        out.append(
                            _make_frame(
                                header, src[pos + MIN_HEADER_SIZE : start], src[start:frame_end]
                            )
                        )
                        self._synced = True
                        pos = frame_end
                        continue
                    pos = self._frame_at(src, pos, header, out)
                    if pos < 0:
                        break
                    continue
                # Not a header (the rules of _check_header): step past this "PaVE"
                # and scan for the next one.
                self._skip(1)
                pos += 1
                continue
            if end - pos < 4:
                break
            if not src.startswith(SIGNATURE, pos):
                found = src.find(SIGNATURE, pos + 1)
                if found < 0:
                    # Keep 3 bytes: they may be the start of a signature split by the
                    # chunking.
                    keep_from = max(pos, end - 3)
                    self._skip(keep_from - pos)
                    pos = keep_from
                    break
                self._skip(found - pos)
                pos = found
            if end - pos < MIN_HEADER_SIZE:
                break
        self.frames += len(out)
        if 0 <= pos < end:
            # A signature split by the chunking, or a header not complete yet (checked
            # again, from the same bytes, when the rest has come).
            self._tail = src[pos:] if pos else src
        return out

    def _frame_at(self, src: bytes, pos: int, header: tuple[Any, ...], out: list[PaveFrame]) -> int:
        """The frame whose valid header is at ``pos``, when the fast path cannot take
        it (not complete yet, or a signature inside): where to go on, or -1 once what
        is left is held."""
        end = len(src)
        header_size: int = header[3]
        payload_size: int = header[4]
        need = header_size + payload_size
        frame_end = pos + need
        # Look for the header of a later frame inside the claimed payload. Each byte is
        # scanned once across calls, and only headers lying wholly inside the claimed
        # frame count, so the answer depends on the bytes, not on the chunking; `scan`
        # (from the frame start) is where the next call resumes.
        limit = end if end < frame_end else frame_end
        start = pos + header_size
        while True:
            match = _find_signature(src, start, limit)
            if match is None:
                # A signature may straddle `limit`: resume 3 bytes back next time.
                scan = max(start, limit - 3) - pos
                break
            q = match.start()
            if q + MIN_HEADER_SIZE > frame_end:
                scan = need  # no room for a header from here on
                break
            if q + MIN_HEADER_SIZE > end:
                scan = q - pos  # decide when the candidate header has arrived
                break
            if _is_later_header(header, _FIXED.unpack_from(src, q)):
                # payload_size was corrupt: the next frame starts inside this one.
                self._skip(q - pos)
                return q
            start = q + 1
        if frame_end <= end:
            out.append(
                _make_frame(
                    header,
                    src[pos + MIN_HEADER_SIZE : pos + header_size],
                    src[pos + header_size : frame_end],
                )
            )
            self._synced = True
            return frame_end
        if end - pos < header_size:
            # The header's extra bytes are still missing: held as a tail, checked
            # again, from the same bytes, when the rest has come.
            self._tail = src[pos:] if pos else src
        else:
            self._keep(src, pos, header, scan - header_size)
        return -1
