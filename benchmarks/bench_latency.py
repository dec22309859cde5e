"""Latency benchmark: `python benchmarks/bench_latency.py [--trials N] [--workers W]`.

The ground station assumes a base video latency (``[mission] video_latency_s``, 0.1 s for a
real drone over Wi-Fi) unless it measures it in flight (``[mission]
measure_video_latency``). This runs the bench (the same core as ``autoland fly``) over a
grid of true command latency (50-300 ms) and true video latency (0-200 ms), with the
assumption fixed at 0.1 s, once without and once with the in-flight measurement, on the
same seeded trials, and prints success and final error per cell. The figures are
deterministic (virtual time); only the wall time depends on the machine.
"""

from __future__ import annotations

import argparse
from dataclasses import replace

from ardrone_autoland.bench import BenchSpec, run_bench
from ardrone_autoland.sim.scenario import Scenario


def _cm(v: float | None) -> str:
    return "-" if v is None else f"{100 * v:.2f}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--trials", type=int, default=10)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seed", type=int, default=500)
    ap.add_argument("--command-latency-ms", type=float, nargs="+", default=[50.0, 300.0])
    ap.add_argument("--video-latency-ms", type=float, nargs="+", default=[0.0, 100.0, 200.0])
    args = ap.parse_args()
    print(
        "| command latency | video latency | measured | success | error mean / p95 (cm) |"
        " latency used at the end |"
    )
    print("|---:|---:|---|---:|---:|---:|")
    for command_ms in args.command_latency_ms:
        for video_ms in args.video_latency_ms:
            base = Scenario(video_latency_s=video_ms / 1000.0)
            dyn = replace(base.dynamics, command_latency_s=command_ms / 1000.0)
            base = replace(base, dynamics=dyn)
            for measure in (False, True):
                landing = {"mission": {"video_latency_s": 0.1, "measure_video_latency": measure}}
                spec = BenchSpec(base=base, landing=landing, assume_video_latency=False)
                report = run_bench(spec, args.trials, args.seed, args.workers, progress=False)
                err = report["final_error_m"]
                used = [t.get("video_latency_s") for t in report["per_trial"]]
                used_ms = sorted(1000 * u for u in used if u is not None)
                median = f"{used_ms[len(used_ms) // 2]:.0f} ms" if used_ms else "-"
                print(
                    f"| {command_ms:.0f} ms | {video_ms:.0f} ms | {'yes' if measure else 'no'} |"
                    f" {report['successes']}/{report['trials']} |"
                    f" {_cm(err['mean'])} / {_cm(err['p95'])} | {median} |",
                    flush=True,
                )


if __name__ == "__main__":
    main()
