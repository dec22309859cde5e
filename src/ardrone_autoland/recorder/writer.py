"""Writing a flight folder: the JSON-lines log, the video and the summary."""

from __future__ import annotations

import datetime as dt
import json
import math
import os
import typing
from pathlib import Path
from typing import TYPE_CHECKING, Any

import structlog

from ardrone_autoland.recorder.codec import (
    FLIGHT_FILE,
    FORMAT,
    FORMAT_VERSION,
    SUMMARY_FILE,
    VIDEO_FILE,
    json_line,
    to_jsonable,
)
from ardrone_autoland.recorder.video import VideoWriter

if TYPE_CHECKING:
    from ardrone_autoland.images import Image
    from ardrone_autoland.vision import MarkerObservation

log = structlog.get_logger(__name__)


def default_flight_dir(root: str | Path = "flights", now: dt.datetime | None = None) -> Path:
    """``root/<YYYY-MM-DD_HH-MM-SS>``, unique even for two flights in one second."""
    stamp = (now or dt.datetime.now()).strftime("%Y-%m-%d_%H-%M-%S")
    base = Path(root) / stamp
    candidate, n = base, 1
    while candidate.exists():
        n += 1
        candidate = base.with_name(f"{stamp}_{n}")
    return candidate


class FlightRecorder:
    """Writes a flight folder. Use as a context manager, or ``open()`` / ``close()``.

    ``record`` is cheap and runs on the event loop (a line write, handed to the OS at
    once, or every ``flush_every_s`` of flight time: a killed process loses nothing it
    recorded); video frames go to a worker thread through a short queue, and frames are
    dropped (and counted) rather than delaying the mission when the encoder falls behind.
    """

    def __init__(
        self,
        directory: str | Path,
        *,
        video: bool = True,
        draw_detection: bool = True,
        fps: int = 30,
        flush_every_s: float = 0.0,
    ) -> None:
        self.directory = Path(directory)
        self.video = video
        self.draw_detection = draw_detection
        self.fps = fps
        self.flush_every_s = flush_every_s
        self.records_written = 0
        self.frames_written = 0
        self.frames_dropped = 0
        self._file: typing.TextIO | None = None
        self._last_flush_s = -math.inf
        self._video: VideoWriter | None = None

    def open(self, header: dict[str, Any] | None = None) -> FlightRecorder:
        self.directory.mkdir(parents=True, exist_ok=True)
        self._file = (self.directory / FLIGHT_FILE).open("w", encoding="utf-8")
        started = dt.datetime.now(dt.UTC).isoformat()
        self._write(
            {
                "kind": "header",
                "t_s": None,
                "format": FORMAT,
                "version": FORMAT_VERSION,
                "started_utc": started,
                **(header or {}),
            }
        )
        self._file.flush()  # a flight killed while connecting still has its header
        if self.video:
            self._video = VideoWriter(self.directory / VIDEO_FILE, self.fps, self.draw_detection)
        log.info("recording", directory=str(self.directory))
        return self

    def __enter__(self) -> FlightRecorder:
        if self._file is None:
            self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def record(self, kind: str, t_s: float | None, **fields: object) -> None:
        """Append one record; values may be dataclasses, enums or numpy arrays."""
        self._write({"kind": kind, "t_s": t_s, **fields})
        if t_s is not None and t_s - self._last_flush_s >= self.flush_every_s and self._file:
            # A crash keeps everything up to the last flush.
            self._file.flush()
            self._last_flush_s = t_s

    def add_frame(
        self, image: Image, t_s: float, observation: MarkerObservation | None = None
    ) -> None:
        """Queue a BGR (or gray) frame for video.mp4 with the detection to draw, if any."""
        if self._video is None:
            return
        if self._video.put(image, t_s, observation):
            self.frames_written += 1
        else:
            self.frames_dropped += 1

    def write_summary(self, summary: dict[str, Any]) -> None:
        """Write summary.json atomically: a crash while writing leaves none, never half."""
        if self._file is not None:
            self._file.flush()
        payload = {
            **summary,
            "records": self.records_written,
            "video_frames": self.frames_written,
            "video_frames_dropped": self.frames_dropped,
        }
        path = self.directory / SUMMARY_FILE
        partial = path.with_name(path.name + ".partial")
        partial.write_text(
            json.dumps(to_jsonable(payload), indent=2, allow_nan=False) + "\n", encoding="utf-8"
        )
        os.replace(partial, path)

    def close(self) -> None:
        if self._video is not None:
            self._video.close()
            self.frames_written = self._video.written
            self._video = None
        if self._file is not None:
            self._file.close()
            self._file = None

    def _write(self, record: dict[str, Any]) -> None:
        if self._file is None:
            raise RuntimeError("the flight recorder is not open")
        self._file.write(json_line(record) + "\n")
        self.records_written += 1
