"""The video channel against a loopback TCP server replaying the real 2.0 capture."""

from __future__ import annotations

import asyncio
import time
from pathlib import Path

import numpy as np
import pytest

from ardrone_autoland.clock import monotonic_s
from ardrone_autoland.protocol.pave import PaveFrame, PaveFramer
from ardrone_autoland.transport.video import VideoChannel, VideoFrame


class ReplayServer:
    """Serves `payloads[i]` on the i-th connection (the last one repeats), then hangs up."""

    def __init__(self, payloads: list[bytes], hold_s: float = 0.2) -> None:
        self.payloads = payloads
        self.hold_s = hold_s
        self.accepted_s: list[float] = []
        self.port = 0

    async def __aenter__(self) -> ReplayServer:
        self._server = await asyncio.start_server(self._serve, "127.0.0.1", 0)
        self.port = self._server.sockets[0].getsockname()[1]
        return self

    async def __aexit__(self, *exc: object) -> None:
        self._server.close()
        await self._server.wait_closed()

    async def _serve(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        index = len(self.accepted_s)
        self.accepted_s.append(monotonic_s())
        data = self.payloads[min(index, len(self.payloads) - 1)]
        try:
            # Paced in chunks so frames arrive over time, as from a real socket.
            for i in range(0, len(data), 4096):
                writer.write(data[i : i + 4096])
                await writer.drain()
                await asyncio.sleep(0.002)
            await asyncio.sleep(self.hold_s)
        except (asyncio.CancelledError, ConnectionError):
            pass  # the test is over or the client left: nothing to report
        finally:
            writer.close()  # the "drone" drops the connection


@pytest.fixture
def pave68(fixtures_dir: Path) -> bytes:
    return (fixtures_dir / "real" / "pave-68.bin").read_bytes()


async def _collect(channel: VideoChannel, until: float) -> list[VideoFrame]:
    frames: list[VideoFrame] = []
    stream = channel.stream()
    try:
        while monotonic_s() < until:
            try:
                frames.append(await stream.receive(timeout_s=max(0.01, until - monotonic_s())))
            except TimeoutError:
                break
    finally:
        await stream.aclose()
    return frames


async def test_frames_decoded_and_resume_after_server_drops_connection(pave68: bytes) -> None:
    numbers = [f.frame_number for f in PaveFramer().feed(pave68)]
    assert len(numbers) == 5
    async with ReplayServer([pave68]) as server:
        channel = VideoChannel("127.0.0.1", server.port, reconnect_min_s=0.05)
        channel.start()
        try:
            frames = await _collect(channel, monotonic_s() + 1.2)
        finally:
            await channel.close()
    assert len(server.accepted_s) >= 2, "client did not reconnect"
    assert channel.stats.connections >= 2
    second = server.accepted_s[1]
    late = [f for f in frames if f.received_s > second]
    assert late, "no frames after the reconnect"
    for f in frames:
        assert f.image.shape == (360, 640, 3) and f.image.dtype == np.uint8
        assert f.frame_number in numbers
    # Every frame of the capture decodes (all five, on every connection: the reconnect
    # starts a fresh decoder at the capture's IDR).
    n = channel.stats.connections
    assert 5 * (n - 1) <= channel.stats.frames_decoded <= 5 * n  # the last may be cut by close
    assert channel.stats.frames_skipped == 0


async def test_mid_stream_start_skips_to_next_frame_and_decodes(pave68: bytes) -> None:
    # A connection that starts in the middle of a frame (what raw captures show): the
    # framer resyncs at the next signature; frames 1..4 of the capture are P frames that
    # need frame 0, so they are skipped until the IDR of the next copy.
    frames_all = PaveFramer().feed(pave68)
    assert frames_all[0].is_idr and not any(f.is_idr for f in frames_all[1:])
    async with ReplayServer([pave68[1000:] + pave68], hold_s=1.0) as server:
        channel = VideoChannel("127.0.0.1", server.port)
        channel.start()
        try:
            frames = await _collect(channel, monotonic_s() + 0.6)
        finally:
            await channel.close()
    assert channel.stats.pave_resyncs >= 1
    assert channel.stats.frames_received == 9
    assert channel.stats.frames_skipped == 4
    assert channel.stats.frames_decoded == 5
    assert frames and frames[-1].frame_number == frames_all[-1].frame_number


async def test_frames_before_first_idr_skipped_quietly(fixtures_dir: Path) -> None:
    # pave.bin (64-byte headers): IDR frames at indices 3 and 18, so 3 frames are skipped
    # and 17 decode.
    data = (fixtures_dir / "real" / "pave.bin").read_bytes()
    async with ReplayServer([data], hold_s=1.0) as server:
        channel = VideoChannel("127.0.0.1", server.port)
        channel.start()
        try:
            frames = await _collect(channel, monotonic_s() + 0.8)
        finally:
            await channel.close()
    assert channel.stats.frames_received == 20
    assert channel.stats.frames_skipped == 3
    assert channel.stats.frames_decoded == 17
    assert frames and all(f.image.shape == (360, 640, 3) for f in frames)


async def test_connect_failures_back_off(unused_tcp_port: int) -> None:
    channel = VideoChannel("127.0.0.1", unused_tcp_port, reconnect_min_s=0.02, reconnect_max_s=0.16)
    channel.start()
    await asyncio.sleep(0.6)
    await channel.close()
    # 0.02 + 0.04 + 0.08 + 0.16 + 0.16 ... ~ 5-6 tries in 0.6 s; without backoff ~30.
    assert 3 <= channel.stats.connect_failures <= 9
    assert channel.stats.connections == 0


async def test_close_stops_tasks_and_ends_streams(pave68: bytes) -> None:
    async with ReplayServer([pave68], hold_s=5.0) as server:
        channel = VideoChannel("127.0.0.1", server.port)
        channel.start()
        stream = channel.stream()
        await stream.receive(timeout_s=2.0)
        await channel.close()
        with pytest.raises(StopAsyncIteration):
            await stream.__anext__()
    names = {t.get_name() for t in asyncio.all_tasks() if not t.done()}
    assert not any(n.startswith("ardrone-video") for n in names)


class SlowDecoder:
    """Stands in for H264Decoder: records what it is fed, takes 20 ms per frame."""

    def __init__(self) -> None:
        self.fed: list[PaveFrame] = []
        self.resets = 0

    def decode(self, frame: PaveFrame) -> list[np.ndarray]:
        time.sleep(0.02)  # in the worker thread: the event loop must not notice
        self.fed.append(frame)
        return [np.zeros((2, 2, 3), np.uint8)]

    def reset(self) -> None:
        self.resets += 1


async def test_decoder_behind_drops_queue_and_restarts_at_idr(fixtures_dir: Path) -> None:
    data = (fixtures_dir / "real" / "pave.bin").read_bytes()
    frames_all = PaveFramer().feed(data)
    idr_numbers = {f.frame_number for f in frames_all if f.is_idr}
    decoders: list[SlowDecoder] = []

    def factory(gray: bool) -> SlowDecoder:
        decoders.append(SlowDecoder())
        return decoders[-1]

    # The whole capture arrives at once; the queue holds 3 frames.
    async with ReplayServer([data], hold_s=2.0) as server:
        channel = VideoChannel("127.0.0.1", server.port, max_pending=3, decoder_factory=factory)
        channel.start()
        ticks = 0
        t_end = monotonic_s() + 0.7
        while monotonic_s() < t_end:
            await asyncio.sleep(0.01)
            ticks += 1
        await channel.close()
    (decoder,) = decoders
    assert channel.stats.frames_dropped > 0
    fed = [f.frame_number for f in decoder.fed]
    assert fed and fed[0] in idr_numbers  # decoding starts at an IDR
    # After the drop, what was fed again starts at the next IDR (index 18), in order.
    assert fed == sorted(fed)
    assert frames_all[18].frame_number in fed
    # Decoding ran in the worker thread: the loop kept ticking at ~10 ms.
    assert ticks > 35
