"""Protocol and video throughput: `python benchmarks/bench_protocol.py [--repeats N]`.

A script, not a test: speed figures depend on the machine and its load. Every figure is
the median over several repeats, and each comes with a baseline measured in the same run
(the least work that could do the job: a bare struct / bytes.find / % formatting loop, or
PyAV without colour conversion), so the ratio survives a noisy, shared machine better
than the absolute number does.

Inputs are the real captures in ../shared/fixtures/real (navdata.bin, pave.bin,
pave-68.bin).

The codecs are also timed against node-ar-drone 0.3.3 (npm ``ar-drone``, the JavaScript
client most AR.Drone users run), its own ``parseNavdata`` and ``PaVEParser`` on the same
captures, in the same run: ``benchmarks/node/bench.js`` (``npm install`` there once; done
here on first use when npm is present). Without node the comparison is skipped with a
message.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import statistics
import struct
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
FIXTURES = ROOT.parent / "shared" / "fixtures" / "real"
NODE_DIR = ROOT / "benchmarks" / "node"

_PREFIX = struct.Struct("<HH")

# Wall time by default; --clock cpu times CPU seconds (this process, and node's with all
# its threads), steadier than wall time on a shared, overloaded machine.
CLOCK = "wall"


def clock() -> float:
    return time.process_time() if CLOCK == "cpu" else time.perf_counter()


@dataclass(frozen=True, slots=True)
class Row:
    name: str
    unit: str
    value: float  # median rate, in `unit`
    spread: float  # (max - min) / median over the repeats
    baseline_name: str
    baseline: float


def rate(work: Callable[[], int], repeats: int, min_time_s: float) -> tuple[float, float]:
    """Median and relative spread of work-units per second; `work` returns its units."""
    # Calibrate: enough calls per repeat to fill min_time_s.
    calls = 1
    while True:
        start = clock()
        for _ in range(calls):
            work()
        elapsed = clock() - start
        if elapsed >= min_time_s / 4:
            break
        calls *= 4
    calls = max(1, int(calls * min_time_s / elapsed))
    rates = []
    for _ in range(repeats):
        units = 0
        start = clock()
        for _ in range(calls):
            units += work()
        rates.append(units / (clock() - start))
    median = statistics.median(rates)
    return median, (max(rates) - min(rates)) / median


# --- navdata ----------------------------------------------------------------------------


def demo_only_packet(full: bytes) -> bytes:
    """A navdata_demo=TRUE packet from the real capture's own bytes: header, demo block,
    checksum block (what the drone streams at 15 Hz once out of bootstrap mode)."""
    tag, size = _PREFIX.unpack_from(full, 16)
    assert tag == 0, "option 0 (demo) comes first in navdata.bin"
    body = full[: 16 + size]
    return body + struct.pack("<HHI", 0xFFFF, 8, sum(body) & 0xFFFFFFFF)


def bare_navdata_walk(data: bytes) -> int:
    """Baseline: header unpack, option walk by size fields, checksum sum; no values."""
    magic, _state, _seq, _vision = struct.unpack_from("<IIII", data)
    pos = 16
    end = len(data)
    while pos < end:
        tag, size = _PREFIX.unpack_from(data, pos)
        if tag == 0xFFFF:
            (expected,) = struct.unpack_from("<I", data, pos + 4)
            if sum(data[:pos]) & 0xFFFFFFFF != expected:
                raise ValueError("checksum")
            break
        if tag == 0:
            struct.unpack_from("<IIfffifff", data, pos + 4)
        pos += size
    return magic


def bench_navdata(repeats: int, min_time_s: float) -> list[Row]:
    try:
        from ardrone_autoland.protocol.navdata import parse_navdata
    except ImportError as exc:
        print(f"navdata: skipped, ardrone_autoland.protocol.navdata not importable ({exc})")
        return []
    full = (FIXTURES / "navdata.bin").read_bytes()
    demo = demo_only_packet(full)
    rows = []
    for label, packet in (("demo-only 188 B", demo), (f"full {len(full)} B", full)):
        parse_navdata(packet)  # fail loudly before timing if it does not parse

        def parse(packet: bytes = packet) -> int:
            parse_navdata(packet)
            return 1

        def parse_all(packet: bytes = packet) -> int:
            # What node-ar-drone does: every option block decoded into values.
            parse_navdata(packet).options  # noqa: B018 (decoding is the point)
            return 1

        def bare(packet: bytes = packet) -> int:
            bare_navdata_walk(packet)
            return 1

        base, _ = rate(bare, repeats, min_time_s)
        for what, work in (("", parse), (" + every option", parse_all)):
            value, spread = rate(work, repeats, min_time_s)
            rows.append(
                Row(
                    f"parse_navdata{what}, {label}",
                    "packets/s",
                    value,
                    spread,
                    "struct walk + checksum",
                    base,
                )
            )
    return rows


# --- PaVE -------------------------------------------------------------------------------


def bare_pave_walk(data: bytes) -> int:
    """Baseline: find each signature, read the two sizes, slice the payload."""
    pos = data.find(b"PaVE")
    while pos >= 0:
        header_size, payload_size = struct.unpack_from("<HI", data, pos + 6)
        _payload = data[pos + header_size : pos + header_size + payload_size]
        pos = data.find(b"PaVE", pos + header_size + payload_size)
    return len(data)


def bench_pave(repeats: int, min_time_s: float) -> list[Row]:
    from ardrone_autoland.protocol.pave import PaveFramer

    data = (FIXTURES / "pave.bin").read_bytes()
    mb = 1e6
    rows = []

    def bare() -> int:
        return bare_pave_walk(data)

    base, _ = rate(bare, repeats, min_time_s)
    for label, chunk in (("whole capture", len(data)), ("1460 B TCP segments", 1460)):
        pieces = [data[i : i + chunk] for i in range(0, len(data), chunk)]

        def frame(pieces: list[bytes] = pieces) -> int:
            framer = PaveFramer()
            n = 0
            for piece in pieces:
                n += len(framer.feed(piece))
            assert n == 20
            return len(data)

        value, spread = rate(frame, repeats, min_time_s)
        rows.append(
            Row(
                f"PaveFramer.feed, {label}",
                "MB/s",
                value / mb,
                spread,
                "bytes.find + unpack walk",
                base / mb,
            )
        )
    return rows


# --- node-ar-drone, same run -----------------------------------------------------------

# Our row name -> the key bench.js prints for the same work on the same bytes.
NODE_PAIRS = (
    ("parse_navdata, full 2120 B", "navdata_full", "parseNavdata, full packet"),
    ("parse_navdata + every option, full 2120 B", "navdata_full", "parseNavdata, full packet"),
    ("parse_navdata, demo-only 188 B", "navdata_demo", "parseNavdata, demo-only packet"),
    ("PaveFramer.feed, whole capture", "pave_whole", "PaVEParser.write, whole capture"),
    ("PaveFramer.feed, 1460 B TCP segments", "pave_1460", "PaVEParser.write, 1460 B"),
)


NODE_KEYS = ("navdata_full", "navdata_demo", "pave_whole", "pave_1460")


def bench_node(repeats: int, min_time_s: float) -> dict[str, Any] | None:
    """node-ar-drone 0.3.3's own parsers on the same captures (median rates), or None."""
    node = shutil.which("node")
    if node is None:
        print("node-ar-drone: skipped, node is not installed")
        return None
    if not (NODE_DIR / "node_modules" / "ar-drone").is_dir():
        npm = shutil.which("npm")
        if npm is None:
            print("node-ar-drone: skipped, npm is not installed (npm install in benchmarks/node)")
            return None
        if _run_or_say([npm, "install", "--no-audit", "--no-fund"], "npm install") is None:
            return None
    out = _run_or_say(
        [node, str(NODE_DIR / "bench.js"), str(FIXTURES), str(repeats), str(min_time_s), CLOCK],
        "bench.js",
    )
    if out is None:
        return None
    result: dict[str, Any] = json.loads(out)
    return result


def _run_or_say(cmd: list[str], what: str) -> str | None:
    """stdout of ``cmd`` run in benchmarks/node, or None after saying why it failed."""
    done = subprocess.run(cmd, cwd=NODE_DIR, capture_output=True, text=True, check=False)
    if done.returncode != 0:
        print(f"node-ar-drone: skipped, {what} failed:\n{done.stderr.strip()}")
        return None
    return done.stdout


def print_node_table(rows: list[Row], node: dict[str, Any]) -> None:
    ours = {r.name: r for r in rows}
    print(
        f"\nsame run against node-ar-drone 0.3.3 (node {node['node']}), medians over "
        f"{node['rounds']} alternating rounds:"
    )
    print(f"{'this project':<42}  {'median':>11}  {'node-ar-drone':<32}  {'median':>11}  ratio")
    for name, key, node_name in NODE_PAIRS:
        if name not in ours:
            continue
        r = ours[name]
        theirs = node[key]
        print(
            f"{name:<42}  {r.value:>11,.1f}  {node_name:<32}  {theirs:>11,.1f}  "
            f"{r.value / theirs:>5.2f}  ({r.unit})"
        )
    print("ratio = this project / node-ar-drone (>= 1.00: at least as fast)")


# --- AT commands ------------------------------------------------------------------------


def bench_at(repeats: int, min_time_s: float) -> list[Row]:
    try:
        from ardrone_autoland.protocol.at import AtCommand, Pcmd, Ref, encode
    except ImportError as exc:
        print(f"AT: skipped, ardrone_autoland.protocol.at not importable ({exc})")
        return []
    pcmd = Pcmd(roll=0.1, pitch=-0.8, gaz=0.5, yaw=-0.25)
    ref = Ref(takeoff=True)
    f2i = struct.Struct("<f")
    i32 = struct.Struct("<i")

    def bare_pcmd(seq: int) -> bytes:
        ints = [i32.unpack(f2i.pack(v))[0] for v in (0.1, -0.8, 0.5, -0.25)]
        return b"AT*PCMD=%d,1,%d,%d,%d,%d\r" % (seq, *ints)

    def bare_ref(seq: int) -> bytes:
        return b"AT*REF=%d,%d\r" % (seq, 290718208)

    # The baselines must produce the very bytes the encoder does, or the ratio is unfair.
    assert encode(pcmd, 7) == bare_pcmd(7), (encode(pcmd, 7), bare_pcmd(7))
    assert encode(ref, 7) == bare_ref(7), (encode(ref, 7), bare_ref(7))
    batch = 1000
    rows = []
    for label, command, baseline in (("PCMD", pcmd, bare_pcmd), ("REF", ref, bare_ref)):

        def ours(command: AtCommand = command) -> int:
            for seq in range(batch):
                encode(command, seq)
            return batch

        def bare(baseline: Callable[[int], bytes] = baseline) -> int:
            for seq in range(batch):
                baseline(seq)
            return batch

        value, spread = rate(ours, repeats, min_time_s)
        base, _ = rate(bare, repeats, min_time_s)
        rows.append(Row(f"at.encode, {label}", "cmds/s", value, spread, f"% format {label}", base))
    return rows


# --- H.264 ------------------------------------------------------------------------------


def bench_decode(repeats: int, min_time_s: float) -> list[Row]:
    import av

    from ardrone_autoland.h264 import H264Decoder
    from ardrone_autoland.protocol.pave import PaveFrame, PaveFramer

    rows = []
    for name in ("pave-68.bin", "pave.bin"):
        frames = PaveFramer().feed((FIXTURES / name).read_bytes())
        first_idr = next(i for i, f in enumerate(frames) if f.is_idr)
        # Start at the IDR so every frame of every pass decodes; a pass ends just before
        # the next pass's IDR, so the stream stays valid when repeated.
        frames = frames[first_idr:]
        payloads = [f.payload for f in frames]

        def bare(payloads: list[bytes] = payloads) -> int:
            codec = av.CodecContext.create("h264", "r")
            codec.thread_type = "SLICE"
            codec.thread_count = 1
            n = 0
            for payload in payloads:
                n += len(codec.decode(av.Packet(payload)))
            return n

        base, _ = rate(bare, repeats, min_time_s)
        for gray in (False, True):

            def ours(frames: list[PaveFrame] = frames, gray: bool = gray) -> int:
                decoder = H264Decoder(gray=gray)
                n = 0
                for frame in frames:
                    n += len(decoder.decode(frame))
                assert n == len(frames)
                return n

            value, spread = rate(ours, repeats, min_time_s)
            label = "gray" if gray else "BGR"
            rows.append(
                Row(
                    f"H264Decoder {label}, {name} ({len(frames)} fr)",
                    "frames/s",
                    value,
                    spread,
                    "PyAV decode, no conversion",
                    base,
                )
            )
    return rows


def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=7, help="repeats per figure (median)")
    parser.add_argument("--min-time", type=float, default=0.2, help="seconds per repeat")
    parser.add_argument(
        "--rounds",
        type=int,
        default=3,
        help="alternating rounds of the codec figures and node-ar-drone's (median)",
    )
    parser.add_argument(
        "--codecs-only",
        action="store_true",
        help="only navdata and PaVE (with the node-ar-drone comparison), no AT / H.264",
    )
    parser.add_argument("--clock", choices=("wall", "cpu"), default="wall", help="what is timed")
    args = parser.parse_args()
    global CLOCK
    CLOCK = args.clock
    sys.path.insert(0, str(ROOT / "src"))
    print(f"machine: {os.cpu_count()} CPUs, {cpu_model()}; Python {platform.python_version()}")
    print(f"medians over {args.repeats} repeats of >= {args.min_time} s each, {CLOCK} clock\n")
    # The codec figures and node-ar-drone's alternate for --rounds rounds, so a load
    # change on the shared machine hits both sides; each figure is the median over rounds.
    ours: list[list[Row]] = []
    theirs: list[dict[str, float]] = []
    for _ in range(args.rounds):
        ours.append(
            bench_navdata(args.repeats, args.min_time) + bench_pave(args.repeats, args.min_time)
        )
        node_round = bench_node(args.repeats, args.min_time)
        if node_round is None:
            break
        theirs.append(node_round)
    parser_rows = [
        replace(
            first,
            value=statistics.median(r[i].value for r in ours),
            spread=max(r[i].spread for r in ours),
            baseline=statistics.median(r[i].baseline for r in ours),
        )
        for i, first in enumerate(ours[0])
    ]
    node: dict[str, Any] | None = None
    if theirs:
        node = {k: statistics.median(t[k] for t in theirs) for k in NODE_KEYS}
        node["node"] = theirs[0]["node"]
        node["rounds"] = len(theirs)
    rows = list(parser_rows)
    if not args.codecs_only:
        for bench in (bench_at, bench_decode):
            rows += bench(args.repeats, args.min_time)
    width = max(len(r.name) for r in rows)
    bwidth = max(len(r.baseline_name) for r in rows)
    print(
        f"{'measurement':<{width}}  {'median':>11} {'unit':<9} {'spread':>6}  "
        f"{'baseline':<{bwidth}}  {'baseline':>11}  {'ratio':>5}"
    )
    for r in rows:
        print(
            f"{r.name:<{width}}  {r.value:>11,.1f} {r.unit:<9} {r.spread:>6.0%}  "
            f"{r.baseline_name:<{bwidth}}  {r.baseline:>11,.1f}  {r.value / r.baseline:>5.2f}"
        )
    print("\nratio = measurement / baseline (1.00 = as fast as the bare loop)")
    if node is not None:
        print_node_table(parser_rows, node)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
