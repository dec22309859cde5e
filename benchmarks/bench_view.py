"""What the live view costs a landing: `python benchmarks/bench_view.py [--repeats N]`.

A script, not a test. It flies `autoland fly --sim` (the code path users run, over
loopback sockets, the fake drone in the same process) in three set-ups, interleaved so
each sees the same machine load, ``--repeats`` times each with the same seed:

* ``no view``: plain `fly --sim`;
* ``view, 0 browsers``: `fly --sim --view`, nobody watching (the encoder idles);
* ``view, 2 ws clients``: two plain websocket clients (one child process, aiohttp) that
  read every message and draw nothing: the server's own cost, without a browser's;
* ``view, 2 browsers``: the same with two headless Chromium browsers (Debian's package,
  separate processes, driven by Playwright) showing the page from take-off to landing.
  On this 2-core machine the browsers compete for the same cores as the fake drone,
  which renders and encodes its camera inside the fly process.

Reported (medians over the repeats, and ratios against ``no view`` of the same run):

* the landing figures: distance from the marker centre (simulator ground truth) and the
  landing time, the exit code; the tick period's 99th percentile and the largest
  navdata age the mission saw (from flight.jsonl), to show that its loop kept time;
* the fly process's CPU time (user + system, sampled from /proc every 50 ms) from the
  start record to the landing_finished event, per video frame the mission processed in
  that span, and the view's added CPU per frame against ``no view`` (the whole process's
  CPU from wait4 is printed per flight too; it includes the view's ~0.4 s of imports);
* the CPU the two browsers (Chromium and Playwright's driver) used from opening the page
  to the end of the flight, per frame;
* the delay from a frame's capture (the mission's capture time) to the moment the page
  drew it (median and 95th percentile over every frame both browsers drew): the frame's
  age when encoded plus the wall-clock time from encoding to drawing, same machine.
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import platform
import re
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager, suppress
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
    "--disable-quic",
]
SETUPS = ("no view", "view, 0 browsers", "view, 2 ws clients", "view, 2 browsers")
_LANDED = re.compile(r"landed ([0-9.]+) cm from the marker centre in ([0-9.]+) s")
_URL = re.compile(r"^view: (http://\S+)$")


@dataclass
class Flight:
    setup: str
    code: int
    cpu_s: float
    landing_cpu_s: float
    landing_frames: int
    frames: int
    distance_cm: float | None
    landing_s: float | None
    tick_p99_ms: float
    max_nav_age_ms: float
    delays_s: list[float] = field(default_factory=list)
    browser_cpu_s: float = 0.0


class _CpuSampler:
    """(monotonic time, CPU seconds) of a child every 50 ms, from /proc/<pid>/stat; the
    child's records are on the same CLOCK_MONOTONIC."""

    def __init__(self, pid: int) -> None:
        self.pid = pid
        self.samples: list[tuple[float, float]] = []
        self._tick = os.sysconf("SC_CLK_TCK")
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        path = f"/proc/{self.pid}/stat"
        while not self._stop.is_set():
            try:
                with open(path, encoding="ascii") as f:
                    fields = f.read().rsplit(")", 1)[1].split()
            except (OSError, IndexError):
                return
            # utime, stime: fields 14 and 15 of stat, 12 and 13 after the ")".
            cpu = (int(fields[11]) + int(fields[12])) / self._tick
            self.samples.append((time.monotonic(), cpu))
            self._stop.wait(0.05)

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=1.0)

    def cpu_between(self, t0: float, t1: float) -> float:
        def at(t: float) -> float:
            before = [c for s, c in self.samples if s <= t]
            return before[-1] if before else (self.samples[0][1] if self.samples else 0.0)

        return at(t1) - at(t0)


def _browser_cpu_s(exclude: int) -> float:
    """CPU seconds so far of this script's descendants (Playwright's driver and the
    Chromium processes), except the fly child: what the browsers cost the machine."""
    tick = os.sysconf("SC_CLK_TCK")
    parents: dict[int, int] = {}
    cpu: dict[int, float] = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat", encoding="ascii", errors="replace") as f:
                fields = f.read().rsplit(")", 1)[1].split()
        except (OSError, IndexError):
            continue
        parents[int(entry)] = int(fields[1])
        cpu[int(entry)] = (int(fields[11]) + int(fields[12])) / tick
    me, total = os.getpid(), 0.0
    for pid, seconds in cpu.items():
        p, seen = pid, 0
        while p not in (0, 1, me, exclude) and seen < 64:
            p, seen = parents.get(p, 0), seen + 1
        if p == me and pid != exclude:
            total += seconds
    return total


def _ws_clients(url: str) -> subprocess.Popen[str]:
    """Two websocket readers in one child process, until the server closes them."""
    code = f"""
import asyncio, aiohttp
async def one(http):
    async with http.ws_connect({url!r} + "ws") as ws:
        async for msg in ws:
            pass
async def main():
    async with aiohttp.ClientSession() as http:
        await asyncio.wait_for(asyncio.gather(one(http), one(http)), 120)
asyncio.run(main())
"""
    return subprocess.Popen([sys.executable, "-c", code], text=True)


def _percentile(values: list[float], q: float) -> float:
    if not values:
        return float("nan")
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(q * len(ordered)))]


class _Fly:
    """One `autoland fly --sim` child, its output read in threads, reaped with wait4."""

    def __init__(self, record: Path, seed: int, view: bool) -> None:
        args = ["fly", "--sim", "--seed", str(seed), "--record", str(record), "--log-json"]
        if view:
            args += ["--view", "--view-port", "0"]
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "ardrone_autoland", *args],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env={**os.environ, "PYTHONUNBUFFERED": "1"},
        )
        self.out: list[str] = []
        self.err: list[str] = []
        self.url: str | None = None
        self._url_seen = threading.Event()
        self._threads = [
            threading.Thread(target=self._read, args=(self.proc.stdout, self.out), daemon=True),
            threading.Thread(target=self._read, args=(self.proc.stderr, self.err), daemon=True),
        ]
        for t in self._threads:
            t.start()

    def _read(self, stream: Any, sink: list[str]) -> None:
        for line in stream:
            sink.append(line)
            match = _URL.match(line.strip())
            if match:
                self.url = match.group(1)
                self._url_seen.set()

    def wait_url(self, timeout_s: float = 60.0) -> str:
        if not self._url_seen.wait(timeout_s) or self.url is None:
            raise RuntimeError("no view URL:\n" + "".join(self.err[-20:]))
        return self.url

    def reap(self) -> tuple[int, float]:
        """(exit code, CPU seconds of the child, user + system)."""
        _, status, usage = os.wait4(self.proc.pid, 0)
        self.proc.returncode = os.waitstatus_to_exitcode(status)
        for t in self._threads:
            t.join(timeout=5.0)
        return self.proc.returncode, usage.ru_utime + usage.ru_stime


@contextmanager
def _browsers(n: int) -> Iterator[list[Any]]:
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        browsers = [
            p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS) for _ in range(n)
        ]
        try:
            yield browsers
        finally:
            for b in browsers:
                b.close()


def _records(record: Path) -> list[dict[str, Any]]:
    with (record / "flight.jsonl").open(encoding="utf-8") as f:
        return [json.loads(line) for line in f if line.strip()]


def fly_once(setup: str, seed: int, browsers: list[Any]) -> Flight:
    with tempfile.TemporaryDirectory(prefix="bench_view_") as tmp:
        record = Path(tmp) / "flight"
        fly = _Fly(record, seed, view=setup != "no view")
        sampler = _CpuSampler(fly.proc.pid)
        pages = []
        clients = None
        delays: list[float] = []
        if setup == "view, 2 ws clients":
            clients = _ws_clients(fly.wait_url())
        browser_cpu0 = _browser_cpu_s(fly.proc.pid)
        if setup == "view, 2 browsers":
            url = fly.wait_url()
            for b in browsers:
                page = b.new_page(viewport={"width": 1000, "height": 900})
                page.goto(url)
                pages.append(page)
        # The pages keep what they measured (the last 5000 delays; a landing has fewer
        # frames) after the flight ends; read it then.
        code, cpu_s = fly.reap()
        browser_cpu = _browser_cpu_s(fly.proc.pid) - browser_cpu0
        if code != 0:
            print(f"  {setup}: exit {code}: {''.join(fly.out).strip()}", file=sys.stderr)
        sampler.stop()
        if clients is not None:
            clients.wait(timeout=30)
        for page in pages:
            with suppress(Exception):
                delays += page.evaluate("() => __view.delays_s.slice()")
            page.close()
        records = _records(record)
    ticks = [r["t_s"] for r in records if r["kind"] == "tick"]
    periods_ms = [(b - a) * 1000.0 for a, b in itertools.pairwise(ticks)]
    nav_ages = [r["nav_age_s"] for r in records if r["kind"] == "tick" and r.get("nav_age_s")]
    match = _LANDED.search("".join(fly.out))
    start = next(r["t_s"] for r in records if r["kind"] == "start")
    end = next(
        (r["t_s"] for r in records if r.get("event") == "landing_finished"), records[-1]["t_s"]
    )
    return Flight(
        setup=setup,
        code=code,
        cpu_s=cpu_s,
        landing_cpu_s=sampler.cpu_between(start, end),
        landing_frames=sum(
            1 for r in records if r["kind"] == "detection" and start <= r["t_s"] <= end
        ),
        frames=sum(1 for r in records if r["kind"] == "detection"),
        distance_cm=float(match.group(1)) if match else None,
        landing_s=float(match.group(2)) if match else None,
        tick_p99_ms=_percentile(periods_ms, 0.99),
        max_nav_age_ms=max(nav_ages, default=float("nan")) * 1000.0,
        delays_s=delays,
        browser_cpu_s=browser_cpu,
    )


def _median(values: list[float | None]) -> float:
    clean = [v for v in values if v is not None]
    return statistics.median(clean) if clean else float("nan")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=3, help="flights per set-up")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--only", choices=SETUPS, help="fly this set-up only")
    args = parser.parse_args()
    if not Path(CHROMIUM).exists():
        sys.exit(f"{CHROMIUM} is missing: apt-get install -y chromium")
    flights: list[Flight] = []
    with _browsers(2) as browsers:
        for i in range(args.repeats):
            for setup in [args.only] if args.only else SETUPS:
                f = fly_once(setup, args.seed, browsers)
                flights.append(f)
                print(
                    f"  run {i + 1} {setup:<17} exit {f.code} {f.distance_cm} cm "
                    f"{f.landing_s} s, cpu {f.cpu_s:.2f} s / {f.frames} frames, landing "
                    f"{f.landing_cpu_s:.2f} s / {f.landing_frames} frames, browsers "
                    f"{f.browser_cpu_s:.2f} s",
                    file=sys.stderr,
                )
    print(f"bench_view: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"{args.repeats} flights per set-up, seed {args.seed}")  # fmt: skip
    print()
    header = (
        "| set-up | exit codes | distance (cm) | landing (s) | tick p99 (ms) | max navdata age"
        " (ms) | CPU per frame (ms) | added CPU per frame (ms) | capture-to-display median"
        " / p95 (ms) | browsers' CPU per frame (ms) |"
    )
    print(header)
    print("|" + " --- |" * 10)  # one column per figure
    base_cpu = None
    for setup in SETUPS:
        group = [f for f in flights if f.setup == setup]
        cpu_per_frame = _median(
            [f.landing_cpu_s / f.landing_frames * 1000.0 for f in group if f.landing_frames]
        )
        if base_cpu is None:
            base_cpu = cpu_per_frame
        added = cpu_per_frame - base_cpu
        delays = [d for f in group for d in f.delays_s]
        delay = (
            f"{statistics.median(delays) * 1000:.0f} / {_percentile(delays, 0.95) * 1000:.0f}"
            f" ({len(delays)} frames)"
            if delays
            else "-"
        )
        ratio = cpu_per_frame / base_cpu if base_cpu else float("nan")
        browsers = (
            f"{_median([f.browser_cpu_s / f.frames * 1000.0 for f in group if f.frames]):.1f}"
            if setup == "view, 2 browsers"
            else "-"
        )
        print(
            f"| {setup} | {' '.join(str(f.code) for f in group)} "
            f"| {_median([f.distance_cm for f in group]):.2f} "
            f"| {_median([f.landing_s for f in group]):.2f} "
            f"| {_median([f.tick_p99_ms for f in group]):.1f} "
            f"| {_median([f.max_nav_age_ms for f in group]):.0f} "
            f"| {cpu_per_frame:.2f} (x{ratio:.2f}) | {added:+.2f} | {delay} | {browsers} |"
        )


if __name__ == "__main__":
    main()
