"""H.264 encoding with PyAV (libx264), as the AR.Drone 2.0 firmware streams it: baseline
profile, no B-frames, an IDR every ``gop`` frames, SEI stripped. Used by the simulator's
camera; decoding is :mod:`ardrone_autoland.h264.decode`.
"""

from __future__ import annotations

from fractions import Fraction

import av
import av.video.codeccontext
import cv2
import numpy as np
import structlog

from ardrone_autoland.images import Image

log = structlog.get_logger(__name__)


def split_nal_units(payload: bytes) -> list[bytes]:
    """Annex-B access unit -> NAL units, each with its own start code (3 or 4 bytes)."""
    starts = []
    pos = payload.find(b"\x00\x00\x01")
    while pos >= 0:
        begin = pos - 1 if pos > 0 and payload[pos - 1] == 0 else pos
        starts.append(begin)
        pos = payload.find(b"\x00\x00\x01", pos + 3)
    if not starts:
        return [payload] if payload else []
    ends = [*starts[1:], len(payload)]
    return [payload[a:b] for a, b in zip(starts, ends, strict=True)]


def _nal_type(nal: bytes) -> int:
    off = 4 if nal.startswith(b"\x00\x00\x00\x01") else 3
    return nal[off] & 0x1F if len(nal) > off else -1


def strip_sei(payload: bytes) -> bytes:
    """Drop SEI NAL units (type 6): x264 writes its version banner there, the 2.0 does not."""
    return b"".join(n for n in split_nal_units(payload) if _nal_type(n) != 6)


def _frame_rate(fps: float) -> Fraction:
    """``fps`` as the rational libav needs (30 -> 30/1, 29.97 -> 2997/100, 12.5 -> 25/2)."""
    if not fps > 0:
        raise ValueError(f"fps must be positive, got {fps}")
    return Fraction(fps).limit_denominator(1001)


class H264Encoder:
    """libx264 in the 2.0's configuration: ``encode(image) -> [(payload, is_idr), ...]``.

    ``image`` is a BGR uint8 array of ``height`` x ``width``. With zero-latency settings
    every call returns exactly one Annex-B access unit (start codes included); an IDR's
    payload starts with the SPS and PPS. ``force_idr()`` makes the next frame an IDR
    (the fake drone uses it when a new video client connects, so the client does not wait
    up to half a second; the real firmware does not, so it is optional).
    """

    def __init__(
        self,
        width: int = 640,
        height: int = 360,
        fps: float = 30,
        gop: int = 15,
        *,
        bitrate_kbps: int | None = None,
        crf: int = 23,
    ) -> None:
        self.width = width
        self.height = height
        # A Scenario's video_fps is a float (29.97 too): libav wants a rational rate.
        self.rate = _frame_rate(fps)
        self.fps = fps
        self.gop = gop
        self._pts = 0
        self._force_idr = False
        codec = av.CodecContext.create("libx264", "w")
        assert isinstance(codec, av.video.codeccontext.VideoCodecContext)
        codec.width = width
        codec.height = height
        codec.pix_fmt = "yuv420p"
        codec.time_base = 1 / self.rate
        codec.framerate = self.rate
        codec.gop_size = gop
        codec.max_b_frames = 0
        # One thread: x264's sliced threads would cut each frame into several slices,
        # and frame threads add latency; the 2.0 sends single-slice frames.
        codec.thread_count = 1
        options = {
            "preset": "ultrafast",
            "tune": "zerolatency",
            "profile": "baseline",
            "forced-idr": "1",
            # Fixed GOP like the firmware: no scene-cut IDRs, keyint = min-keyint = gop.
            "x264-params": f"keyint={gop}:min-keyint={gop}:scenecut=0:bframes=0:"
            "repeat-headers=1:aud=0:sliced-threads=0",
        }
        if bitrate_kbps is None:
            options["crf"] = str(crf)
        else:
            codec.bit_rate = bitrate_kbps * 1000
        codec.options = options
        codec.open()
        self._codec = codec

    def force_idr(self) -> None:
        """Make the next encoded frame an IDR (with SPS/PPS)."""
        self._force_idr = True

    def encode(self, image: Image) -> list[tuple[bytes, bool]]:
        """Encode one BGR image; returns ``[(annex_b_payload, is_idr)]`` (one entry)."""
        if image.shape[:2] != (self.height, self.width) or image.dtype != np.uint8:
            raise ValueError(
                f"expected a {self.height}x{self.width} uint8 BGR image, got "
                f"{image.shape} {image.dtype}"
            )
        if self.width % 2 == 0 and self.height % 2 == 0:
            # OpenCV's BGR -> I420 (BT.601, studio range like swscale's default) costs a
            # quarter of PyAV's reformat; luma matches it to +-1, chroma (averaged per
            # 2x2 block differently) to a few levels.
            yuv = np.asarray(cv2.cvtColor(image, cv2.COLOR_BGR2YUV_I420), np.uint8)
            frame = av.VideoFrame.from_ndarray(yuv, format="yuv420p")
        else:
            frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(image), format="bgr24")
            frame = frame.reformat(format="yuv420p")
        frame.pts = self._pts
        frame.time_base = 1 / self.rate
        if self._force_idr:
            frame.pict_type = av.video.frame.PictureType.I
            self._force_idr = False
        self._pts += 1
        return self._packets(self._codec.encode(frame))

    def flush(self) -> list[tuple[bytes, bool]]:
        """Drain the encoder (nothing is held back with zero-latency settings)."""
        return self._packets(self._codec.encode(None))

    @staticmethod
    def _packets(packets: list[av.Packet]) -> list[tuple[bytes, bool]]:  # type: ignore[type-arg]
        return [(strip_sei(bytes(p)), bool(p.is_keyframe)) for p in packets]
