"""The video channel: TCP 5555 with reconnect, PaVE framing, H.264 decode off the loop.

`PaveFramer` (sans-IO) cuts the byte stream into frames; `H264Decoder` (PyAV, blocking)
turns them into images in one worker thread, because libavcodec contexts are not
thread-safe and a decode on the event loop would delay the 30 ms AT keepalive. Decoding
must see every frame from an IDR on (P frames predict from the previous picture), so frames
queue for the worker in order; if the worker falls behind by more than `max_pending`
frames the queue is dropped and decoding restarts at the next IDR, which bounds both memory
and latency. Consumers see latest-frame semantics on top of that.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import structlog

from ardrone_autoland.clock import monotonic_s
from ardrone_autoland.images import Image
from ardrone_autoland.protocol import at as at_codec
from ardrone_autoland.protocol.pave import PaveFrame, PaveFramer
from ardrone_autoland.transport.streams import Latest, LatestStream, cancel_and_wait

log = structlog.get_logger(__name__)

__all__ = ["FrameDecoder", "VideoChannel", "VideoFrame", "VideoStats"]


class FrameDecoder(Protocol):
    """What the channel needs of a decoder (`ardrone_autoland.video.H264Decoder`)."""

    def decode(self, frame: PaveFrame) -> list[Any]: ...

    def reset(self) -> None: ...


@dataclass(frozen=True, slots=True)
class VideoFrame:
    """A decoded camera image (BGR, or gray if asked) with its PaVE identity.

    `received_s` is when the last byte of the PaVE frame arrived (local monotonic clock),
    not when decoding finished, so it is the right time to pair with navdata.
    """

    image: Image
    frame_number: int
    timestamp_ms: int
    received_s: float


class VideoStats:
    """Mutable counters of the video channel (snapshotted into `DroneStats`)."""

    __slots__ = (
        "bytes_received",
        "connect_failures",
        "connections",
        "frames_decoded",
        "frames_dropped",
        "frames_received",
        "frames_skipped",
        "pave_resyncs",
        "pave_skipped_bytes",
    )

    def __init__(self) -> None:
        self.connections = 0
        self.connect_failures = 0
        self.bytes_received = 0
        self.frames_received = 0
        self.frames_decoded = 0
        self.frames_skipped = 0  # not decodable: before the first IDR of a connection
        self.frames_dropped = 0  # the decoder fell behind; dropped up to the next IDR
        self.pave_resyncs = 0
        self.pave_skipped_bytes = 0


def _default_decoder(gray: bool) -> FrameDecoder:
    # Imported here so that a client that never asks for video never loads PyAV.
    from ardrone_autoland.h264 import H264Decoder

    return H264Decoder(gray=gray)


_Item = tuple[int, PaveFrame, float]  # (connection number, frame, received_s)


class VideoChannel:
    """Owns the video TCP connection and the decoder thread; publishes `VideoFrame`s."""

    def __init__(
        self,
        host: str,
        port: int = at_codec.VIDEO_PORT,
        *,
        gray: bool = False,
        reconnect_min_s: float = 0.1,
        reconnect_max_s: float = 2.0,
        connect_timeout_s: float = 2.0,
        read_timeout_s: float = 2.0,
        max_pending: int = 30,
        decoder_factory: Callable[[bool], FrameDecoder] = _default_decoder,
    ) -> None:
        if not 0 < reconnect_min_s <= reconnect_max_s:
            raise ValueError("need 0 < reconnect_min_s <= reconnect_max_s")
        self._addr = (host, port)
        self._gray = gray
        self._reconnect_min_s = reconnect_min_s
        self._reconnect_max_s = reconnect_max_s
        self._connect_timeout_s = connect_timeout_s
        self._read_timeout_s = read_timeout_s
        self._decoder_factory = decoder_factory
        self.latest: Latest[VideoFrame] = Latest()
        self.stats = VideoStats()
        self._queue: asyncio.Queue[_Item] = asyncio.Queue(maxsize=max_pending)
        self._executor: concurrent.futures.ThreadPoolExecutor | None = None
        self._tasks: list[asyncio.Task[None]] = []
        self._need_idr = True

    @property
    def started(self) -> bool:
        return bool(self._tasks)

    def start(self) -> None:
        """Start connecting and decoding (needs a running loop; never waits)."""
        if self._tasks:
            return
        self._executor = concurrent.futures.ThreadPoolExecutor(
            max_workers=1, thread_name_prefix="ardrone-video-decode"
        )
        self._tasks = [
            asyncio.create_task(self._receive_loop(), name="ardrone-video-receive"),
            asyncio.create_task(self._decode_loop(), name="ardrone-video-decode"),
        ]

    def stream(self) -> LatestStream[VideoFrame]:
        return LatestStream(self.latest)

    # -- receiving -------------------------------------------------------------------------

    async def _receive_loop(self) -> None:
        delay_s = self._reconnect_min_s
        connection = 0
        while True:
            try:
                # asyncio.timeout, not wait_for: on 3.11 wait_for can swallow a cancel that
                # races with completion, and close() then waits forever.
                async with asyncio.timeout(self._connect_timeout_s):
                    reader, writer = await asyncio.open_connection(*self._addr)
            except (OSError, TimeoutError) as exc:
                self.stats.connect_failures += 1
                log.debug("video_connect_failed", error=str(exc), retry_s=delay_s)
                await asyncio.sleep(delay_s)
                delay_s = min(delay_s * 2, self._reconnect_max_s)
                continue
            connection += 1
            self.stats.connections += 1
            log.info("video_connected", host=self._addr[0], port=self._addr[1], n=connection)
            try:
                frames = await self._read_connection(reader, connection)
            finally:
                writer.close()
            if frames:
                # The link worked; a fresh drop deserves a quick retry, not the long wait
                # a drone that is still booting gets.
                delay_s = self._reconnect_min_s
            log.info("video_disconnected", frames=frames, retry_s=delay_s)
            await asyncio.sleep(delay_s)
            delay_s = min(delay_s * 2, self._reconnect_max_s)

    async def _read_connection(self, reader: asyncio.StreamReader, connection: int) -> int:
        # A new connection starts mid-stream with no decoder state: fresh framer, and
        # nothing is decoded before its first IDR.
        framer = PaveFramer()
        self._need_idr = True
        frames = 0
        try:
            while True:
                async with asyncio.timeout(self._read_timeout_s):
                    data = await reader.read(65536)
                if not data:
                    return frames
                self.stats.bytes_received += len(data)
                received_s = monotonic_s()
                for frame in framer.feed(data):
                    frames += 1
                    self._accept(connection, frame, received_s)
        except (OSError, TimeoutError) as exc:
            # A silent socket is as dead as a reset one: the drone sends 15-30 frames/s.
            log.info("video_read_failed", error=repr(exc), frames=frames)
            return frames
        finally:
            self.stats.pave_resyncs += framer.resyncs
            self.stats.pave_skipped_bytes += framer.skipped_bytes

    def _accept(self, connection: int, frame: PaveFrame, received_s: float) -> None:
        self.stats.frames_received += 1
        if self._need_idr:
            if not frame.is_idr:
                self.stats.frames_skipped += 1
                return
            self._need_idr = False
        try:
            self._queue.put_nowait((connection, frame, received_s))
        except asyncio.QueueFull:
            dropped = self._queue.qsize() + 1
            while not self._queue.empty():
                self._queue.get_nowait()
            self.stats.frames_dropped += dropped
            log.warning("video_decoder_behind", dropped=dropped)
            if frame.is_idr:
                self._queue.put_nowait((connection, frame, received_s))
            else:
                self._need_idr = True

    # -- decoding --------------------------------------------------------------------------

    async def _decode_loop(self) -> None:
        loop = asyncio.get_running_loop()
        executor = self._executor
        assert executor is not None
        decoder: FrameDecoder | None = None
        decoder_connection = 0
        while True:
            connection, frame, received_s = await self._queue.get()
            if decoder is None:
                decoder = await loop.run_in_executor(executor, self._decoder_factory, self._gray)
                decoder_connection = connection
            elif connection != decoder_connection:
                await loop.run_in_executor(executor, decoder.reset)
                decoder_connection = connection
            images = await loop.run_in_executor(executor, decoder.decode, frame)
            if not images:
                continue
            self.stats.frames_decoded += 1
            self.latest.publish(
                VideoFrame(
                    image=images[-1],
                    frame_number=frame.frame_number,
                    timestamp_ms=frame.timestamp_ms,
                    received_s=received_s,
                )
            )

    async def close(self) -> None:
        tasks, self._tasks = self._tasks, []
        try:
            for task in tasks:
                await cancel_and_wait(task)
        finally:
            if self._executor is not None:
                # Do not block the loop on an in-flight decode (milliseconds); the worker
                # thread ends by itself after it.
                self._executor.shutdown(wait=False, cancel_futures=True)
                self._executor = None
            self.latest.close()
