"""The video half of the recorder: H.264 in a worker thread, into a fragmented MP4.

A plain MP4 is only readable once its ``moov`` index is written at the end, so a killed
process left an unreadable file. Here the index comes first (``empty_moov``) and each
frame is written out as its own fragment (``frag_every_frame``, ``flush_packets``): after
a SIGKILL or a power cut the file plays up to the frame before the last one encoded (the
muxer closes a fragment when the next frame arrives).
``tune=zerolatency`` keeps x264 from holding frames back in its lookahead.
"""

from __future__ import annotations

import contextlib
import math
import queue
import threading
from fractions import Fraction
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import structlog

if TYPE_CHECKING:
    from ardrone_autoland.images import Image
    from ardrone_autoland.vision import MarkerObservation

    # (image, receive time, detection to draw or None) on its way to the encoder thread.
    _QueuedFrame = tuple[Image, float, MarkerObservation | None]

log = structlog.get_logger(__name__)

# Container options of the crash-safe MP4 (libavformat's mov muxer).
MP4_OPTIONS = {
    "movflags": "empty_moov+default_base_moof+frag_every_frame",
    "flush_packets": "1",
}
# x264: fast enough for 30 fps on a shared core, an IDR frame every second to seek to.
X264_OPTIONS = {"preset": "ultrafast", "tune": "zerolatency", "crf": "23"}


class VideoWriter:
    """H.264 into an MP4 in a worker thread, with pts from the receive time."""

    def __init__(self, path: Path, fps: int, draw: bool) -> None:
        self.path = path
        self.fps = fps
        self.draw = draw
        self.written = 0
        self._queue: queue.Queue[_QueuedFrame | None] = queue.Queue(maxsize=8)
        self._thread = threading.Thread(target=self._run, name="video-recorder", daemon=True)
        self._thread.start()

    def put(self, image: Image, t_s: float, observation: MarkerObservation | None) -> bool:
        try:
            self._queue.put_nowait((image, t_s, observation))
        except queue.Full:
            return False
        return True

    def close(self) -> None:
        # The worker may have died (a broken file) and left the queue full: never block.
        with contextlib.suppress(queue.Full):
            self._queue.put(None, timeout=2.0)
        self._thread.join(timeout=10.0)

    def _run(self) -> None:
        import av

        container = None
        stream = None
        t0_s: float | None = None
        last_pts = -1
        try:
            while True:
                item = self._queue.get()
                if item is None:
                    break
                image, t_s, observation = item
                if image.ndim == 2:
                    import cv2

                    # asarray (no copy) narrows cv2's MatLike result back to the uint8 image it is.
                    image = np.asarray(cv2.cvtColor(image, cv2.COLOR_GRAY2BGR), dtype=np.uint8)
                if self.draw and observation is not None:
                    image = draw_observation(image, observation)
                if container is None:
                    container = av.open(str(self.path), mode="w", format="mp4", options=MP4_OPTIONS)
                    stream = container.add_stream("libx264", rate=self.fps)
                    stream.width = image.shape[1] - image.shape[1] % 2
                    stream.height = image.shape[0] - image.shape[0] % 2
                    stream.pix_fmt = "yuv420p"
                    stream.codec_context.time_base = Fraction(1, 1000)
                    stream.options = {**X264_OPTIONS, "g": str(self.fps)}
                    t0_s = t_s
                assert stream is not None and t0_s is not None
                h, w = stream.height, stream.width
                frame = av.VideoFrame.from_ndarray(
                    np.ascontiguousarray(image[:h, :w]), format="bgr24"
                )
                # Presentation times follow the receive times, so gaps (stalls) show.
                pts = max(last_pts + 1, round((t_s - t0_s) * 1000.0))
                frame.pts = pts
                frame.time_base = Fraction(1, 1000)
                last_pts = pts
                for packet in stream.encode(frame):
                    container.mux(packet)
                self.written += 1
            if container is not None and stream is not None:
                for packet in stream.encode():
                    container.mux(packet)
        except Exception as exc:  # a broken video file must never break a landing
            log.warning("video_recording_failed", error=str(exc))
        finally:
            if container is not None:
                container.close()


def draw_observation(image: Image, observation: MarkerObservation) -> Image:
    """A copy of ``image`` with the marker outline, its centre and the pose written on it."""
    import cv2

    out = image.copy()
    corners = np.asarray(observation.corners_px, dtype=np.float64)
    if corners.size >= 8:
        pts = corners.reshape(-1, 1, 2).round().astype(np.int32)
        cv2.polylines(out, [pts], isClosed=True, color=(0, 255, 0), thickness=2)
        # The first OpenCV corner (top left of the printed marker) marks the orientation.
        c0 = tuple(int(v) for v in pts[0, 0])
        cv2.circle(out, c0, 4, (0, 0, 255), -1)
    x, y, z = (float(v) for v in observation.camera_position_m)
    yaw = float(observation.yaw_rad)
    text = f"x {x * 100:+.1f} y {y * 100:+.1f} z {z * 100:.1f} cm  yaw {math.degrees(yaw):+.1f} deg"
    cv2.putText(out, text, (8, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 255, 0), 1, cv2.LINE_AA)
    return out
