"""Landing benchmark: `python benchmarks/bench_landing.py [--trials N] [--repeats R] [--workers W]`.

A thin wrapper around ``autoland bench`` (cli/bench.py) that runs the paper's motion
slicing and the plain PID side by side on the same seeded trials, ``--repeats`` times
with different seeds, and prints one table: the landing figures per strategy (over all
repeats) and the wall time per trial as a median with its spread, since the machine is
shared and noisy. The landing figures themselves do not depend on the machine: trials
run in virtual time and repeat exactly for a seed.
"""

from __future__ import annotations

import argparse
import statistics
from dataclasses import replace

from ardrone_autoland.bench import BenchSpec, run_bench
from ardrone_autoland.sim.scenario import Scenario


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--trials", type=int, default=10)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--command-latency-ms", type=float, default=100.0)
    ap.add_argument("--video-latency-ms", type=float, default=100.0)
    args = ap.parse_args()
    base = Scenario(video_latency_s=args.video_latency_ms / 1000.0)
    latency_s = args.command_latency_ms / 1000.0
    base = replace(base, dynamics=replace(base.dynamics, command_latency_s=latency_s))
    print(
        f"{'strategy':8} {'trials':>6} {'success':>8} {'err mean':>9} {'err p95':>8} "
        f"{'t mean':>7} {'t p95':>6} {'crossings':>9} {'wall/trial (median, spread)':>28}"
    )
    for strategy in ("slicing", "pid"):
        reports = [
            run_bench(
                BenchSpec(base=base, controller=strategy),
                args.trials,
                seed,
                args.workers,
                progress=False,
            )
            for seed in range(args.repeats)
        ]
        trials = [t for r in reports for t in r["per_trial"]]
        ok = [t for t in trials if t["success"]]
        errs = sorted(t["final_error_m"] for t in trials if t["landed"])
        times = sorted(t["landing_time_s"] for t in ok)
        walls = [r["wall_time_s"] / r["trials"] for r in reports]
        med = statistics.median(walls)
        p95 = lambda v: v[min(len(v) - 1, int(0.95 * len(v)))] if v else float("nan")  # noqa: E731
        print(
            f"{strategy:8} {len(trials):>6} {100 * len(ok) / len(trials):>7.1f}% "
            f"{100 * statistics.fmean(errs):>7.2f}cm {100 * p95(errs):>6.2f}cm "
            f"{statistics.fmean(times) if times else float('nan'):>6.2f}s {p95(times):>5.2f}s "
            f"{statistics.fmean(t['center_crossings'] for t in trials):>9.2f} "
            f"{med:>18.2f} s ({(max(walls) - min(walls)) / med:.0%})"
        )


if __name__ == "__main__":
    main()
