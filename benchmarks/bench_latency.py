"""Latency benchmark: `python benchmarks/bench_latency.py [--trials N] [--workers W]`.

The ground station assumes a base video latency (``[mission] video_latency_s``, 0.1 s for a
real drone over Wi-Fi) unless it measures it in flight (``[mission]
measure_video_latency``), and it measures its command latency from its own commands and
the attitude that follows (``[mission] measure_command_latency``, on by default). This runs
the bench (the same core as ``autoland fly``) over a grid of true command latency
(50-300 ms) and true video latency (0-200 ms), with the assumption fixed at 0.1 s, once
without and once with the video-latency measurement, on the same seeded trials, and prints
success, final error and what was measured (medians over the cell's trials: the command
delay fitted, which includes the attitude's own lag partly, and the video latency used at
the end). The figures are deterministic (virtual time); only the wall time depends on the
machine.
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from typing import Any

from ardrone_autoland.bench import BenchSpec, run_bench
from ardrone_autoland.sim.scenario import Scenario


def _cm(v: float | None) -> str:
    return "-" if v is None else f"{100 * v:.2f}"


def _median_ms(trials: list[dict[str, Any]], key: str) -> str:
    values = sorted(1000 * t[key] for t in trials if t.get(key) is not None)
    return f"{values[len(values) // 2]:.0f} ms" if values else "-"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--trials", type=int, default=10)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seed", type=int, default=500)
    ap.add_argument(
        "--command-latency-ms", type=float, nargs="+", default=[50.0, 100.0, 200.0, 300.0]
    )
    ap.add_argument("--video-latency-ms", type=float, nargs="+", default=[0.0, 100.0, 200.0])
    args = ap.parse_args()
    print(
        "| command latency | video latency | video latency measured | success |"
        " error mean / p95 (cm) | command delay fitted | video latency used at the end |"
    )
    print("|---:|---:|---|---:|---:|---:|---:|")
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
                trials = report["per_trial"]
                print(
                    f"| {command_ms:.0f} ms | {video_ms:.0f} ms | {'yes' if measure else 'no'} |"
                    f" {report['successes']}/{report['trials']} |"
                    f" {_cm(err['mean'])} / {_cm(err['p95'])} |"
                    f" {_median_ms(trials, 'command_latency_s')} |"
                    f" {_median_ms(trials, 'video_latency_s')} |",
                    flush=True,
                )


if __name__ == "__main__":
    main()
