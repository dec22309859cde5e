"""`autoland fly --host` against a separate `autoland sim`, over loopback, in real time.

`python benchmarks/bench_fly_host.py [--seeds 1 2 3] [--at-latency-ms 0 300]`

This is the path a user takes with a real drone: the ground station knows nothing of the
simulator, assumes a real drone's 100 ms video latency (the fake's is a few ms over
loopback), and has to cope with whatever the link does; `--at-latency-s` delays every AT
datagram on top of the simulated firmware's 100 ms command latency. The simulator logs
where the drone touched the floor (`sim_touchdown`, its ground truth); the table gives that
distance to the marker, fly's exit code, and what the ground station measured in flight
(`command_latency_measured`, `video_latency_measured` events). Each flight takes about
15-25 s of wall time; the figures depend a little on the machine's load (real time).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

HOST = "127.0.0.1"
START = ["--start-airborne", "--start-position-m", "0.3", "-0.2", "1.2"]
START += ["--start-altitude-m", "1.2", "--start-yaw-rad", "0.5"]


def _ports(base: int) -> dict[str, int]:
    return {"at": base, "navdata": base + 1, "video": base + 2}


def _fly_once(seed: int, at_latency_s: float, base_port: int, extra: list[str]) -> dict[str, Any]:
    ports = _ports(base_port)
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    sim_cmd = [
        sys.executable, "-m", "ardrone_autoland", "sim", "--host", HOST,
        "--at-port", str(ports["at"]), "--navdata-port", str(ports["navdata"]),
        "--video-port", str(ports["video"]), "--control-port", "0",
        "--seed", str(seed), "--at-latency-s", str(at_latency_s), "--duration-s", "120", *START,
    ]  # fmt: skip
    with tempfile.TemporaryDirectory() as tmp:
        log_path = Path(tmp) / "sim.log"
        with log_path.open("w") as log:
            sim = subprocess.Popen(sim_cmd, stdout=log, stderr=subprocess.STDOUT, env=env)
            try:
                deadline = time.monotonic() + 30
                while "ready on" not in log_path.read_text():
                    if time.monotonic() > deadline or sim.poll() is not None:
                        raise RuntimeError(f"autoland sim did not start: {log_path.read_text()}")
                    time.sleep(0.1)
                record = Path(tmp) / "flight"
                fly_cmd = [
                    sys.executable, "-m", "ardrone_autoland", "fly", "--host", HOST,
                    "--at-port", str(ports["at"]), "--navdata-port", str(ports["navdata"]),
                    "--video-port", str(ports["video"]), "--marker-id", "0",
                    "--target-m", "0.3,0.0", "--log-json", "--record", str(record), *extra,
                ]  # fmt: skip
                t0 = time.monotonic()
                fly = subprocess.run(fly_cmd, capture_output=True, text=True, timeout=150, env=env)
                wall_s = time.monotonic() - t0
                time.sleep(0.5)  # the sim logs the touchdown after the drop
            finally:
                sim.terminate()  # our own child, by its handle
                sim.wait(timeout=10)
        distance = None
        for line in log_path.read_text().splitlines():
            if line.startswith("{") and "sim_touchdown" in line:
                distance = float(json.loads(line)["marker_distance_m"])
        events = []
        flight = record / "flight.jsonl"
        if flight.exists():
            for line in flight.read_text().splitlines():
                entry = json.loads(line)
                if entry.get("kind") == "event" and "latency" in str(entry.get("event", "")):
                    events.append(entry)
    return {
        "seed": seed,
        "at_latency_s": at_latency_s,
        "exit": fly.returncode,
        "distance_m": distance,
        "wall_s": wall_s,
        "events": events,
    }


def _last(events: list[dict[str, Any]], name: str, key: str) -> str:
    found = [e for e in events if e.get("event") == name]
    if not found:
        return "-"
    value = found[-1].get(key)
    return "-" if value is None else f"{1000 * float(value):.0f} ms"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    ap.add_argument("--at-latency-ms", type=float, nargs="+", default=[0.0, 300.0])
    ap.add_argument("--base-port", type=int, default=47100)
    ap.add_argument(
        "--config", type=Path, default=None, help="a landing TOML given to fly (--config)"
    )
    args = ap.parse_args()
    extra = [] if args.config is None else ["--config", str(args.config)]
    print(
        "| AT latency | seed | fly exit | touchdown from the marker | command delay measured |"
        " video latency used |"
    )
    print("|---:|---:|---:|---:|---:|---:|")
    port = args.base_port
    for latency_ms in args.at_latency_ms:
        for seed in args.seeds:
            r = _fly_once(seed, latency_ms / 1000.0, port, extra)
            port += 3
            d = "-" if r["distance_m"] is None else f"{100 * r['distance_m']:.1f} cm"
            print(
                f"| {latency_ms:.0f} ms | {seed} | {r['exit']} | {d} |"
                f" {_last(r['events'], 'command_latency_measured', 'latency_s')} |"
                f" {_last(r['events'], 'video_latency_measured', 'latency_s')} |",
                flush=True,
            )


if __name__ == "__main__":
    main()
