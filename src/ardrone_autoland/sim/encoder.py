"""The fake drone's video encoder: H.264 like the AR.Drone 2.0 firmware, wrapped in PaVE.

The 2.0 streams baseline H.264 at 640x360 (encoded as 640x368 macroblocks), 30 fps by
default, no B-frames, an IDR frame every 15 frames (``video:codec_fps`` / the firmware's
fixed GOP), one slice per frame; every IDR carries its SPS and PPS in-band, and the
68-byte PaVE header states their sizes in ``header1_size`` / ``header2_size``. This module
reproduces that with PyAV's libx264 in zero-latency mode (one packet out per image in,
no look-ahead), so a decoder sees what it would see from a real drone.

Blocking, CPU-bound code: the server calls it from a worker thread (or from the
virtual-time harness directly).
"""

from __future__ import annotations

from ardrone_autoland.h264.encode import H264Encoder
from ardrone_autoland.images import Image
from ardrone_autoland.protocol.pave import FrameType, build_pave, h264_parameter_set_sizes


class PaveVideoSource:
    """Images in, PaVE-framed H.264 out, numbered and timestamped like the 2.0's stream.

    ``encode(image, timestamp_ms=None) -> list[bytes]``: one PaVE frame (68-byte header +
    payload) per encoded access unit, ready to write to the video TCP socket.
    ``frame_number`` counts from ``first_frame_number``; ``timestamp_ms`` defaults to
    ``frame_number * 1000 / fps`` from the first frame (the server may pass its virtual
    clock instead). IDR frames have ``frame_type`` 1 and their SPS / PPS sizes in
    ``header1_size`` / ``header2_size``; the others are P frames (3) with 0 there.
    """

    def __init__(
        self,
        width: int = 640,
        height: int = 360,
        fps: float = 30,
        gop: int = 15,
        *,
        first_frame_number: int = 0,
        encoder: H264Encoder | None = None,
    ) -> None:
        self.encoder = encoder if encoder is not None else H264Encoder(width, height, fps, gop)
        self.width = width
        self.height = height
        self.fps = fps
        self.frame_number = first_frame_number
        self._first = first_frame_number
        self.bytes_sent = 0  # the firmware's stream_byte_position: payload bytes so far

    def force_idr(self) -> None:
        self.encoder.force_idr()

    def encode(self, image: Image, *, timestamp_ms: int | None = None) -> list[bytes]:
        out = []
        for payload, is_idr in self.encoder.encode(image):
            ts = (
                timestamp_ms
                if timestamp_ms is not None
                else int((self.frame_number - self._first) * 1000 / self.fps)
            )
            sps, pps = h264_parameter_set_sizes(payload) if is_idr else (0, 0)
            out.append(
                build_pave(
                    payload,
                    frame_number=self.frame_number,
                    timestamp_ms=ts,
                    frame_type=FrameType.IDR if is_idr else FrameType.P,
                    encoded_width=(self.width + 15) // 16 * 16,
                    encoded_height=(self.height + 15) // 16 * 16,
                    display_width=self.width,
                    display_height=self.height,
                    header_size=68,
                    stream_byte_position=self.bytes_sent,
                    header1_size=sps,
                    header2_size=pps,
                )
            )
            self.frame_number += 1
            self.bytes_sent += len(payload)
        return out
