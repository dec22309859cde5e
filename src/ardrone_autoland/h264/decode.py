"""H.264 decoding of PaVE frames with PyAV (libavcodec).

Synchronous and CPU-bound: the Drone's video channel and the fake-drone tests call
`H264Decoder.decode` from a worker thread, never on the event loop. One decoder per
stream, used by one thread at a time (libavcodec contexts are not thread-safe).

Corrupt data never raises out of `decode`: the frame is counted in `errors`, logged, and
the decoder waits for the next IDR frame, because P frames predicted from a broken picture
would only smear the damage over the following images (the 2.0 sends an IDR every 15
frames, so at most half a second is lost at 30 fps).
"""

from __future__ import annotations

import av
import av.video.codeccontext
import numpy as np
import structlog

from ardrone_autoland.errors import VideoDecodeError
from ardrone_autoland.images import Image
from ardrone_autoland.protocol.pave import CODEC_H264, PaveFrame

__all__ = ["H264Decoder", "Image"]

log = structlog.get_logger(__name__)


class H264Decoder:
    """Decode PaVE frames to BGR (or gray) numpy images at the display size.

    `decode(frame)` returns the images the frame completes (one per frame on the 2.0's
    baseline stream, which has no reordering delay), or `[]`: before the first IDR frame,
    for a frame that is not H.264, and after a decoding error until the next IDR.
    Counters: `decoded` images, `skipped` frames not fed to the decoder, `errors`.
    """

    __slots__ = ("_codec", "_gray", "_synced", "decoded", "errors", "skipped")

    def __init__(self, *, gray: bool = False) -> None:
        self._gray = gray
        self._codec = self._open()
        self._synced = False  # True once an IDR frame has been decoded
        self.decoded = 0
        self.errors = 0
        self.skipped = 0

    @staticmethod
    def _open() -> av.video.codeccontext.VideoCodecContext:
        try:
            codec = av.CodecContext.create("h264", "r")
        except (av.FFmpegError, ValueError) as exc:
            raise VideoDecodeError(f"PyAV has no H.264 decoder: {exc}") from exc
        # Slice threads add no latency; frame threads would hold back one frame per thread,
        # and the 2.0 sends single-slice frames so one thread is all slices can use.
        codec.thread_type = "SLICE"
        codec.thread_count = 1
        return codec

    @property
    def gray(self) -> bool:
        return self._gray

    def reset(self) -> None:
        """Start over (after a reconnect): drop decoder state and wait for an IDR again."""
        self._codec = self._open()
        self._synced = False

    def decode(self, frame: PaveFrame) -> list[Image]:
        if frame.video_codec != CODEC_H264:
            self.skipped += 1
            log.debug("video_frame_not_h264", video_codec=frame.video_codec)
            return []
        if not self._synced:
            if not frame.is_idr:
                # Nothing before an IDR can be decoded (no SPS/PPS, no reference picture).
                self.skipped += 1
                return []
            self._synced = True
        if not frame.payload:
            # An empty packet would tell libavcodec the stream ended (drain mode), after
            # which it refuses all data; PaVE advertisement frames carry no payload.
            self.skipped += 1
            return []
        try:
            pictures = self._codec.decode(av.Packet(frame.payload))
        except (av.FFmpegError, ValueError) as exc:
            self.errors += 1
            # A fresh context costs well under a millisecond and cannot be left wedged in a
            # state the error put it in; the next IDR carries SPS and PPS again anyway.
            self.reset()
            log.warning(
                "video_decode_error",
                frame_number=frame.frame_number,
                frame_type=frame.frame_type.name,
                payload_size=frame.payload_size,
                error=str(exc),
            )
            return []
        images = [self._to_image(picture, frame) for picture in pictures]
        self.decoded += len(images)
        return images

    def _to_image(self, picture: av.VideoFrame, frame: PaveFrame) -> Image:
        # The stream is encoded at 640x368 (whole macroblocks) for a 640x360 display; the
        # SPS usually carries the cropping, but crop here too in case it does not.
        height = picture.height
        width = picture.width
        if 0 < frame.display_height < height:
            height = frame.display_height
        if 0 < frame.display_width < width:
            width = frame.display_width
        if self._gray and picture.format.name in ("yuv420p", "yuvj420p", "gray"):
            # The luma plane is the gray image: no colour conversion at all.
            plane = picture.planes[0]
            rows = np.frombuffer(memoryview(plane), np.uint8).reshape(-1, plane.line_size)
            return rows[:height, :width].copy()
        image: Image = picture.to_ndarray(format="gray" if self._gray else "bgr24")  # type: ignore[assignment]
        if image.shape[0] != height or image.shape[1] != width:
            image = np.ascontiguousarray(image[:height, :width])
        return image
