"""Where a landing's final error comes from: `python benchmarks/trace_misses.py REPORT.json
[--index I ...] [--all] [--workers N] [--config TOML] [--timeline I]`.

Re-flies trials of an `autoland bench --json` report (the same spec, seed and index, so
the same flight) with a per-tick trace, and splits each one's error along the descent:

* at the commit (the gate opening): the true distance to the centre, the estimate's
  error, the true speed;
* at the entry to the blind band (the true height below `blind_altitude_m`, committed
  or not): the same;
* at the cut (the pilot's last tick): the same, and the height;
* on the floor: the final error, which the report must agree with (the tree that flies
  must be the one that wrote the report);
* and the lowest height the marker was seen from.

Without `--index` it traces the report's failures; `--all` traces every trial and also
prints the medians and 95th percentiles of the failures and of the successes, so that a
miss's column can be read against a landing's. `--config` re-flies them with a landing
TOML's tables merged into the report's config (a what-if: the report's errors are shown
beside the new ones). `--timeline I` prints trial I's trace. docs/tuning.md uses it.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import multiprocessing
import sys
import tomllib
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from ardrone_autoland.bench.runner import one_thread, spec_from_jsonable, trial_setup_drawn
from ardrone_autoland.bench.trial import TraceSample, run_trial
from ardrone_autoland.cli._logging import configure_logging

CM = 100.0


@dataclass(frozen=True, slots=True)
class Split:
    index: int
    success: bool
    final_cm: float
    command_latency_ms: float | None  # the drawn one (None: not drawn)
    measured_latency_ms: float | None  # what the core's response fit said at the end
    descend_s: float | None  # from the first DESCEND tick to the commit
    commit: tuple[float, float, float] | None  # true cm, estimate error cm, true speed cm/s
    blind: tuple[float, float, float] | None
    cut: tuple[float, float, float] | None
    cut_height_cm: float | None
    lowest_fix_cm: float | None  # the lowest camera height the marker was seen from


def _at(sample: TraceSample) -> tuple[float, float, float]:
    tx, ty, _ = sample.true_position_m
    ex, ey, _ = sample.est_position_m
    vx, vy, _ = sample.true_velocity_m_s
    return (
        math.hypot(tx, ty) * CM,
        math.hypot(ex - tx, ey - ty) * CM,
        math.hypot(vx, vy) * CM,
    )


def split(
    report: dict[str, Any],
    index: int,
    timeline: bool = False,
    every: int = 5,
    changes: dict[str, Any] | None = None,
) -> Split:
    """Trial ``index`` of ``report`` flown again, with the ground station's config tables
    ``changes`` merged into the report's (a what-if: the report is then not checked)."""
    spec = spec_from_jsonable(report["spec"])
    if changes:
        landing = {k: dict(v) for k, v in spec.landing.items()}
        for table, values in changes.items():
            landing.setdefault(table, {}).update(values)
        spec = replace(spec, landing=landing)
    scenario, config, drawn = trial_setup_drawn(spec, int(report["seed"]), index)
    result = run_trial(scenario, replace(config, record=True))
    if timeline:
        for sample in result.trace[::every]:
            print(timeline_row(sample))
        print(timeline_row(result.trace[-1]))
    expected = report["per_trial"][index]["final_error_m"]
    if not changes and abs(result.final_error_m - expected) > 1e-9:
        raise SystemExit(
            f"trial {index} landed {result.final_error_m:.6f} m off, the report says "
            f"{expected:.6f}: not the tree that wrote the report"
        )
    blind_m = config.landing.controller.blind_altitude_m
    trace = result.trace
    commit = next((s for s in trace if s.committed), None)
    descend = next((s for s in trace if s.phase == "descend"), None)
    blind = next(
        (s for s in trace if s.phase == "descend" and s.true_position_m[2] < blind_m), None
    )
    # The pilot stops ticking at the cut: its last tick, before the sample on the floor.
    cut = trace[-2] if len(trace) >= 2 else None
    latency = drawn.get("dynamics.command_latency_s")
    return Split(
        index=index,
        success=result.success,
        final_cm=result.final_error_m * CM,
        command_latency_ms=None if latency is None else float(latency) * 1000.0,
        measured_latency_ms=(
            None if result.command_latency_s is None else result.command_latency_s * 1000.0
        ),
        descend_s=(None if commit is None or descend is None else commit.time_s - descend.time_s),
        commit=None if commit is None else _at(commit),
        blind=None if blind is None else _at(blind),
        cut=None if cut is None else _at(cut),
        cut_height_cm=None if cut is None else cut.true_position_m[2] * CM,
        lowest_fix_cm=(
            None if result.main_marker_lowest_m is None else result.main_marker_lowest_m * CM
        ),
    )


def timeline_row(s: TraceSample) -> str:
    tx, ty, tz = s.true_position_m
    ex, ey, ez = s.est_position_m
    vx, vy, vz = s.true_velocity_m_s
    wx, wy, _ = s.est_velocity_m_s
    c = s.command
    return (
        f"{s.time_s:6.2f} {s.phase:9s}{'*' if s.committed else ' '} z {tz * CM:5.1f} "
        f"est.z {ez * CM:5.1f} vz {vz * CM:5.1f} | true {tx * CM:5.1f} {ty * CM:5.1f} "
        f"est {ex * CM:5.1f} {ey * CM:5.1f} | v {vx * CM:5.1f} {vy * CM:5.1f} "
        f"est.v {wx * CM:5.1f} {wy * CM:5.1f} | "
        + ("hover" if c.hover else f"cmd {c.roll:5.2f} {c.pitch:5.2f} {c.gaz:5.2f}")
    )


def _init() -> None:
    one_thread()
    configure_logging(level=logging.WARNING)  # the simulator's events are not the table


def _job(job: tuple[dict[str, Any], int, dict[str, Any]]) -> Split:
    report, index, changes = job
    return split(report, index, changes=changes)


def _f(value: float | None, width: int = 5) -> str:
    return " " * (width - 1) + "-" if value is None else f"{value:{width}.1f}"


HEADER = (
    "trial  final | cmd  meas. desc | commit: true est.e speed | blind: true est.e speed"
    " | cut: true est.e speed height | seen to"
)


def row(s: Split) -> str:
    parts = [f"{s.index:5d} {s.final_cm:5.1f}"]
    parts.append(
        f"{_f(s.command_latency_ms, 4)} {_f(s.measured_latency_ms, 4)} {_f(s.descend_s, 4)}"
    )
    for point in (s.commit, s.blind, s.cut):
        parts.append("    -     -     -" if point is None else " ".join(f"{v:5.1f}" for v in point))
    parts[-1] += f" {_f(s.cut_height_cm)} | {_f(s.lowest_fix_cm)}"
    return " | ".join(parts)


def _pct(values: list[float | None], q: float) -> float | None:
    kept = [v for v in values if v is not None]
    return float(np.percentile(kept, q)) if kept else None


def _point_pct(splits: list[Split], attr: str, q: float) -> str:
    points = [p for p in (getattr(s, attr) for s in splits) if p is not None]
    if not points:
        return "    -     -     -"
    return " ".join(_f(_pct([p[k] for p in points], q)) for k in range(3))


def spread(splits: list[Split], label: str) -> list[str]:
    """The median and 95th percentile of each column over ``splits``."""
    return [
        f"{label} {name} (n={len(splits)}) final {_f(_pct([s.final_cm for s in splits], q))}"
        f" desc {_f(_pct([s.descend_s for s in splits], q), 4)}"
        f" | commit {_point_pct(splits, 'commit', q)} | blind {_point_pct(splits, 'blind', q)}"
        f" | cut {_point_pct(splits, 'cut', q)}"
        f" height {_f(_pct([s.cut_height_cm for s in splits], q))}"
        f" seen to {_f(_pct([s.lowest_fix_cm for s in splits], q))}"
        for q, name in ((50, "median"), (95, "p95"))
    ]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("report", type=Path, help="an `autoland bench --json` report")
    parser.add_argument("--index", type=int, nargs="*", help="trials to trace")
    parser.add_argument("--all", action="store_true", help="every trial, with the spreads")
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument(
        "--config",
        type=Path,
        help="a landing TOML whose tables change the report's ground-station config",
    )
    parser.add_argument(
        "--timeline", type=int, metavar="I", help="print trial I's trace, every 5th tick"
    )
    args = parser.parse_args(argv)
    report = json.loads(args.report.read_text())
    trials = report["per_trial"]
    changes = tomllib.loads(args.config.read_text()) if args.config else {}
    if args.timeline is not None:
        _init()
        print(HEADER)
        print(row(split(report, args.timeline, timeline=True, changes=changes)))
        return 0
    if args.all:
        indices = list(range(len(trials)))
    elif args.index:
        indices = args.index
    else:
        indices = [t["index"] for t in trials if not t["success"]]
    bad = [i for i in indices if not 0 <= i < len(trials)]
    if bad:
        parser.error(f"the report has trials 0-{len(trials) - 1}, not {bad}")
    jobs = [(report, i, changes) for i in indices]
    if args.workers > 1:
        with multiprocessing.get_context("spawn").Pool(args.workers, _init) as pool:
            splits = pool.map(_job, jobs, chunksize=1)
    else:
        _init()
        splits = [_job(j) for j in jobs]
    print(
        "errors in cm, speeds in cm/s, latencies in ms (drawn, measured), desc: from the"
        " first DESCEND tick to the commit, s"
    )
    print(HEADER)
    for s in splits:
        if not s.success or not args.all:
            was = trials[s.index]["final_error_m"] * CM
            print(row(s) + (f" | report {was:5.1f}" if changes else ""))
    if args.all:
        for label, group in (
            ("failures", [s for s in splits if not s.success]),
            ("landings", [s for s in splits if s.success]),
        ):
            if group:
                print("\n".join(spread(group, label)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
