"""Transport timing on loopback: `python benchmarks/bench_transport.py [--repeats N]`.

A script, not a test: the figures depend on the machine and its load. Each figure is the
median over `--repeats` runs, printed with its spread and a same-run baseline:

* AT keepalive: gaps between datagrams the drone would see (median, p99, max) with the
  configured 30 ms period as the baseline; the drone's link watchdog fires at 2 s.
* navdata: demo packets per second through the channel's accept path (foreign-host
  check, parse, sequence filter, listeners, publish) against `parse_navdata` alone.
* video: PaVE frames of the real capture served over TCP at 30 fps; decoded frames per
  second and receive -> publish latency (last byte in -> decoded image in the stream),
  against the H.264 decode time alone for the same frames.
"""

from __future__ import annotations

import argparse
import asyncio
import logging
import os
import platform
import statistics
import sys
import time
from pathlib import Path

import structlog

from ardrone_autoland.clock import monotonic_s
from ardrone_autoland.h264 import H264Decoder
from ardrone_autoland.protocol.navdata import (
    Demo,
    DroneState,
    Navdata,
    build_navdata,
    parse_navdata,
)
from ardrone_autoland.protocol.pave import PaveFramer, pave_bytes
from ardrone_autoland.transport.at import AtChannel
from ardrone_autoland.transport.navdata import NavdataChannel
from ardrone_autoland.transport.video import VideoChannel

ROOT = Path(__file__).resolve().parents[1]
FIXTURES = ROOT.parent / "shared" / "fixtures" / "real"


class _Sink(asyncio.DatagramProtocol):
    def __init__(self) -> None:
        self.times: list[float] = []

    def datagram_received(self, data: bytes, addr: tuple[str | object, ...]) -> None:
        self.times.append(monotonic_s())


def _pct(values: list[float], q: float) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(q * len(ordered)))]


async def keepalive_run(duration_s: float, period_s: float) -> tuple[float, float, float]:
    """(median, p99, max) gap in ms between AT datagrams, keepalive only."""
    loop = asyncio.get_running_loop()
    transport, sink = await loop.create_datagram_endpoint(_Sink, local_addr=("127.0.0.1", 0))
    port = transport.get_extra_info("sockname")[1]
    channel = AtChannel("127.0.0.1", port, keepalive_period_s=period_s, pcmd_hold_s=None)
    await channel.start()
    try:
        await asyncio.sleep(duration_s)
    finally:
        await channel.close()
        transport.close()
    gaps = [(b - a) * 1e3 for a, b in zip(sink.times, sink.times[1:], strict=False)]
    return statistics.median(gaps), _pct(gaps, 0.99), max(gaps)


def navdata_run(n: int) -> tuple[float, float]:
    """(parse_navdata alone, channel accept path) in packets per second."""
    packets = [
        build_navdata(Navdata(DroneState.NAVDATA_DEMO, i, 0, (Demo(altitude_m=1.0),)))
        for i in range(1, n + 1)
    ]
    channel = NavdataChannel("127.0.0.1", 1)
    t0 = time.perf_counter()
    for p in packets:
        parse_navdata(p)
    t1 = time.perf_counter()
    for p in packets:
        channel._datagram(p, "127.0.0.1")
    t2 = time.perf_counter()
    assert channel.stats.received == n, "every packet must be accepted"
    return n / (t1 - t0), n / (t2 - t1)


async def video_run(data: bytes, frames_wanted: int) -> tuple[float, float, float]:
    """(decoded fps, median latency ms, p90 latency ms) with the capture paced at 30 fps."""
    frames = PaveFramer().feed(data)
    period_s = 1 / 30

    async def serve(_: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        try:
            next_s = monotonic_s()
            while True:
                for frame in frames:
                    writer.write(pave_bytes(frame))
                    await writer.drain()
                    next_s += period_s
                    await asyncio.sleep(max(0.0, next_s - monotonic_s()))
        except (ConnectionError, asyncio.CancelledError):
            pass
        finally:
            writer.close()

    server = await asyncio.start_server(serve, "127.0.0.1", 0)
    port = server.sockets[0].getsockname()[1]
    channel = VideoChannel("127.0.0.1", port)
    channel.start()
    stream = channel.stream()
    latencies: list[float] = []
    t0 = time.perf_counter()
    try:
        while len(latencies) < frames_wanted:
            frame = await stream.receive(timeout_s=5.0)
            latencies.append((monotonic_s() - frame.received_s) * 1e3)
        elapsed = time.perf_counter() - t0
        decoded = channel.stats.frames_decoded
    finally:
        await channel.close()
        server.close()
        await server.wait_closed()
    return decoded / elapsed, statistics.median(latencies), _pct(latencies, 0.9)


def decode_alone_ms(data: bytes) -> float:
    """Median H.264 decode + colour conversion time per frame (the latency floor)."""
    frames = PaveFramer().feed(data)
    decoder = H264Decoder()
    times = []
    for frame in frames:
        t0 = time.perf_counter()
        images = decoder.decode(frame)
        if images:
            times.append((time.perf_counter() - t0) * 1e3)
    return statistics.median(times)


def _summary(values: list[float]) -> tuple[float, float]:
    med = statistics.median(values)
    spread = (max(values) - min(values)) / med if med else 0.0
    return med, spread


async def main(repeats: int, keepalive_s: float, navdata_n: int, video_frames: int) -> None:
    data = (FIXTURES / "pave.bin").read_bytes()
    ka = [await keepalive_run(keepalive_s, 0.03) for _ in range(repeats)]
    nd = [navdata_run(navdata_n) for _ in range(repeats)]
    vr = [await video_run(data, video_frames) for _ in range(repeats)]
    dec = [decode_alone_ms(data) for _ in range(repeats)]

    rows: list[tuple[str, str, list[float], str, float]] = [
        ("AT keepalive gap, median", "ms", [r[0] for r in ka], "period", 30.0),
        ("AT keepalive gap, p99", "ms", [r[1] for r in ka], "watchdog", 2000.0),
        ("AT keepalive gap, max", "ms", [r[2] for r in ka], "watchdog", 2000.0),
        ("navdata demo, channel accept", "pkt/s", [r[1] for r in nd], "parse alone", 0.0),
        ("video decoded at 30 fps in", "fps", [r[0] for r in vr], "input", 30.0),
        ("video recv->publish, median", "ms", [r[1] for r in vr], "decode alone", 0.0),
        ("video recv->publish, p90", "ms", [r[2] for r in vr], "decode alone", 0.0),
    ]
    parse_med, _ = _summary([r[0] for r in nd])
    dec_med, _ = _summary(dec)
    print(f"# {platform.machine()} {os.cpu_count()} cpus, {platform.python_version()}")
    print(f"# medians over {repeats} runs; shared, noisy machine: compare with the baseline")
    print(f"{'measure':32} {'median':>10} {'unit':6} {'spread':>7}  baseline")
    for name, unit, values, base_name, base in rows:
        med, spread = _summary(values)
        if base_name == "parse alone":
            base = parse_med
        elif base_name == "decode alone":
            base = dec_med
        print(f"{name:32} {med:10.1f} {unit:6} {spread:6.0%}  {base_name} {base:.1f}")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--keepalive-s", type=float, default=3.0)
    parser.add_argument("--navdata-packets", type=int, default=20000)
    parser.add_argument("--video-frames", type=int, default=60)
    args = parser.parse_args()
    # The channels log at debug/info; keep the table readable.
    structlog.configure(wrapper_class=structlog.make_filtering_bound_logger(logging.WARNING))
    if not FIXTURES.is_dir():
        sys.exit(f"fixtures not found: {FIXTURES}")
    asyncio.run(main(args.repeats, args.keepalive_s, args.navdata_packets, args.video_frames))
