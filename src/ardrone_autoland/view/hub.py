"""The live side of the view: a recorder tee, the newest frame, and what clients are sent.

:class:`ViewSink` is a ``RecorderLike`` (and an ``on_update`` callback) for
:func:`ardrone_autoland.mission.run_landing`: it passes every record to the real flight
recorder first, then folds it into the :class:`~ardrone_autoland.view.model.ViewModel`.
Nothing here waits: a record is a few dictionary updates, a frame replaces the previous
one in a one-slot buffer. The encoder task JPEG-encodes the newest frame in a worker
thread, once, and every client is sent those same bytes; frames that arrive while one is
being encoded replace each other (newest wins). A view bug is logged once and never
reaches the landing.
"""

from __future__ import annotations

import asyncio
import json
import struct
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import structlog

from ardrone_autoland import clock
from ardrone_autoland.recorder import to_jsonable
from ardrone_autoland.view.model import ViewModel

if TYPE_CHECKING:
    from ardrone_autoland.images import Image
    from ardrone_autoland.mission import MissionUpdate, RecorderLike
    from ardrone_autoland.vision import MarkerObservation

log = structlog.get_logger(__name__)

# The kinds the page uses; others (none today) go to the file only.
_VIEW_KINDS = frozenset({"start", "tick", "detection", "navdata", "phase", "event"})

FRAME_MAGIC = b"AVF1"


def frame_message(header: dict[str, Any], jpeg: bytes) -> bytes:
    """One binary websocket message: magic, header length, JSON header, JPEG bytes."""
    head = json.dumps(header, separators=(",", ":")).encode()
    return FRAME_MAGIC + struct.pack("<I", len(head)) + head + jpeg


def encode_jpeg(image: Image, quality: int) -> bytes:
    """Worker thread: the image as JPEG (cv2 releases the GIL while it encodes)."""
    import cv2

    ok, buf = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, quality])
    if not ok:
        raise ValueError("JPEG encoding failed")
    return bytes(buf)


class LiveHub:
    """The shared state of the live view: the model, the newest frame, a version number.

    Clients never get a queue of their own: they look at the hub's newest state and
    frame when they are ready to send, so a slow client only ever skips ahead.
    """

    def __init__(
        self,
        model: ViewModel,
        *,
        jpeg_quality: int = 75,
        state_hz: float = 10.0,
        on_error: Callable[[Exception], None] | None = None,
    ) -> None:
        self.model = model
        self.jpeg_quality = jpeg_quality
        self.state_period_s = 1.0 / state_hz
        self.version = 0  # bumped by every record the page shows
        self.clients = 0  # open websockets; the encoder idles when there are none
        self.frame_seq = 0
        self._frame: tuple[Image, float, dict[str, Any], float] | None = None
        self._frame_ready = asyncio.Event()
        self.jpeg: bytes | None = None  # the newest frame message, shared by all clients
        self.jpeg_seq = -1
        self.frames_encoded = 0
        self.frames_skipped = 0  # replaced before they were encoded
        self.encode_s_total = 0.0
        self._wake = asyncio.Event()
        self._state: tuple[int, str] | None = None
        self._tasks: list[asyncio.Task[None]] = []
        self.closed = False
        self.final: dict[str, Any] | None = None
        self.errors = 0
        self._on_error = on_error
        self._capture_by_received: dict[float, float] = {}

    # -- fed by the mission (on the loop, never awaits) ---------------------------------

    def feed(self, kind: str, t_s: float | None, fields: dict[str, Any]) -> None:
        if kind not in _VIEW_KINDS:
            return
        try:
            data = to_jsonable(fields)
            self.model.feed(kind, t_s, data)
            if kind == "detection":
                # add_frame gets the receive time only; the capture time is in this record.
                self._capture_by_received = {float(data["received_s"]): float(data["capture_s"])}
            self.version += 1
        except Exception as exc:
            self._failed(exc)

    def feed_update(self, update: MissionUpdate) -> None:
        try:
            u = update
            self.model.feed_update(
                {"fps": u.fps, "link_pct": u.link_pct, "video_stalled": u.video_stalled}
            )
        except Exception as exc:
            self._failed(exc)

    def add_frame(self, image: Image, t_s: float, observation: MarkerObservation | None) -> None:
        try:
            self.frame_seq += 1
            if self.clients == 0:
                return  # nobody watches: no encoding, no overlay
            if self._frame is not None:
                self.frames_skipped += 1
            overlay = self.model.frame_overlay(
                to_jsonable(observation) if observation is not None else None
            )
            capture_s = self._capture_by_received.get(float(t_s), float(t_s))
            self._frame = (image, capture_s, overlay, float(t_s))
            self._frame_ready.set()
        except Exception as exc:
            self._failed(exc)

    def _failed(self, exc: Exception) -> None:
        self.errors += 1
        if self.errors == 1:
            log.warning("view_error", error=repr(exc))
        if self._on_error is not None:
            self._on_error(exc)

    # -- tasks --------------------------------------------------------------------------

    def start(self) -> None:
        self._tasks = [
            asyncio.create_task(self._encode_loop(), name="view-encoder"),
            asyncio.create_task(self._publish_loop(), name="view-publisher"),
        ]

    async def close(self, final: dict[str, Any] | None = None) -> None:
        self.final = final
        self.closed = True
        self.version += 1
        self._notify()
        for task in self._tasks:
            task.cancel()
        await asyncio.gather(*self._tasks, return_exceptions=True)

    def _notify(self) -> None:
        wake, self._wake = self._wake, asyncio.Event()
        wake.set()

    async def wait_change(self) -> None:
        await self._wake.wait()

    async def _publish_loop(self) -> None:
        # Clients are woken at most state_hz times a second for state, whatever the
        # record rate (ticks, navdata and detections come at ~60 a second).
        while True:
            await asyncio.sleep(self.state_period_s)
            if self.clients:
                self._notify()

    async def _encode_loop(self) -> None:
        while True:
            await self._frame_ready.wait()
            self._frame_ready.clear()
            item, self._frame = self._frame, None
            if item is None or self.clients == 0:
                continue
            image, capture_s, overlay, received_s = item
            started = clock.monotonic_s()
            try:
                jpeg = await asyncio.to_thread(encode_jpeg, image, self.jpeg_quality)
            except Exception as exc:
                self._failed(exc)
                continue
            self.encode_s_total += clock.monotonic_s() - started
            self.frames_encoded += 1
            rel = self.model.rel(capture_s)
            header = {
                "seq": self.frame_seq,
                "t_rel_s": round(rel, 4),
                "capture_s": capture_s,
                "received_s": received_s,
                "overlay": overlay,
                # For the capture-to-display delay: the page adds its Date.now() minus
                # encoded_unix_s (same machine, same wall clock) to age_at_encode_s.
                "age_at_encode_s": round(clock.monotonic_s() - capture_s, 6),
                "encoded_unix_s": clock.unix_s(),
                "width": int(image.shape[1]),
                "height": int(image.shape[0]),
            }
            self.jpeg = frame_message(header, jpeg)
            self.jpeg_seq = self.frame_seq
            self._notify()

    # -- what a client is sent ----------------------------------------------------------

    def state_json(self) -> str:
        """The snapshot as JSON, built once per version for all clients."""
        if self._state is None or self._state[0] != self.version:
            snap = self.model.snapshot()
            if self.final is not None:
                snap["final"] = self.final
            self._state = (self.version, json.dumps(to_jsonable(snap), separators=(",", ":")))
        return self._state[1]

    def state_message(self, cursors: dict[str, int]) -> str:
        series = self.model.series_since(cursors)
        for name, (start, points) in series.items():
            cursors[name] = start + len(points)
        delta = json.dumps(series, separators=(",", ":"))
        return f'{{"type":"state","snapshot":{self.state_json()},"series":{delta}}}'


class ViewSink:
    """``RecorderLike`` + ``on_update`` for :func:`run_landing`, teeing to ``inner``.

    The inner recorder (the flight's ``FlightRecorder``) always gets the record first,
    so the file is the same with and without the view.
    """

    def __init__(
        self,
        hub: LiveHub,
        inner: RecorderLike | None = None,
        on_update: Callable[[MissionUpdate], object] | None = None,
    ) -> None:
        self.hub = hub
        self.inner = inner
        self.on_update_inner = on_update

    def record(self, kind: str, t_s: float | None, **fields: object) -> None:
        if self.inner is not None:
            self.inner.record(kind, t_s, **fields)
        self.hub.feed(kind, t_s, fields)

    def add_frame(
        self, image: Image, t_s: float, observation: MarkerObservation | None = None
    ) -> None:
        if self.inner is not None:
            self.inner.add_frame(image, t_s, observation)
        self.hub.add_frame(image, t_s, observation)

    def on_update(self, update: MissionUpdate) -> None:
        if self.on_update_inner is not None:
            self.on_update_inner(update)
        self.hub.feed_update(update)
