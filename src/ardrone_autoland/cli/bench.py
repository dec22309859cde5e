"""`autoland bench`: Monte Carlo landings in the socket-free harness (sim/harness.py).

Each trial starts airborne at a random offset (up to ``--max-offset-m``) from the marker,
at a random height and yaw, and the controller is told the marker position with an error
of up to ``--marker-error-m``. Trials run in a process pool; trial ``i`` of seed ``S`` is
the same flight whatever the number of workers, so a run repeats exactly.

Success = landed with the camera centre within 5 cm of the marker centre, upright, within
the time limit (60 s), and not by an abort. ``final_error_m`` is taken over the trials
that landed, ``landing_time_s`` over the successful ones (the paper's Table 1 reports the
mean time of its successful landings).
"""

from __future__ import annotations

import json
import logging
import math
import multiprocessing
import sys
from collections import Counter
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import click
import numpy as np

from ardrone_autoland import clock
from ardrone_autoland.cli._logging import configure_logging
from ardrone_autoland.cli.options import (
    NON_NEGATIVE,
    POSITIVE,
    check_output_path,
    scenario_options,
)
from ardrone_autoland.control import STRATEGIES, ControllerConfig
from ardrone_autoland.control.pilot import PilotConfig
from ardrone_autoland.sim.harness import (
    HarnessConfig,
    TrialResult,
    run_trial,
    trial_position_error,
    trial_scenario,
)
from ardrone_autoland.sim.scenario import Scenario

DEFAULT_VIDEO_LATENCY_S = 0.1


@dataclass(frozen=True, slots=True)
class BenchSpec:
    """Everything one trial needs (sent to the worker processes)."""

    base: Scenario
    controller: str = "slicing"
    max_offset_m: float = 1.0
    height_range_m: tuple[float, float] = (1.0, 1.5)
    marker_error_m: float = 0.3
    wind_m_s: float = 0.0
    max_time_s: float = 60.0


def trial_seed(seed: int, index: int) -> int:
    return int(np.random.SeedSequence([seed, index]).generate_state(1)[0])


def run_one(spec: BenchSpec, seed: int, index: int) -> TrialResult:
    """Trial ``index`` of a bench run with ``seed``."""
    s = trial_seed(seed, index)
    scenario = trial_scenario(
        spec.base,
        s,
        max_offset_m=spec.max_offset_m,
        height_range_m=spec.height_range_m,
        wind_m_s=spec.wind_m_s,
    )
    controller = ControllerConfig(strategy=spec.controller)  # type: ignore[arg-type]
    config = HarnessConfig(
        pilot=PilotConfig(controller=controller),
        max_time_s=spec.max_time_s,
        position_error_m=trial_position_error(s, spec.marker_error_m),
    )
    return run_trial(scenario, config)


def _worker_init() -> None:
    # Two cores are shared: one OpenCV / libav thread per worker process.
    import cv2

    cv2.setNumThreads(1)
    configure_logging(level=logging.WARNING)


def _work(job: tuple[BenchSpec, int, int]) -> tuple[int, dict[str, Any]]:
    spec, seed, index = job
    return index, run_one(spec, seed, index).summary()


def _percentile(values: list[float], q: float) -> float | None:
    return float(np.percentile(values, q)) if values else None


def _mean(values: list[float]) -> float | None:
    return float(np.mean(values)) if values else None


def summarize(results: list[dict[str, Any]]) -> dict[str, Any]:
    n = len(results)
    ok = [r for r in results if r["success"]]
    landed = [r for r in results if r["landed"]]
    errors = [r["final_error_m"] for r in landed]
    times = [r["landing_time_s"] for r in ok if r["landing_time_s"] is not None]
    center = [r["phase_time_s"].get("center", 0.0) for r in results]
    return {
        "trials": n,
        "successes": len(ok),
        "success_rate": len(ok) / n if n else 0.0,
        "final_error_m": {
            "mean": _mean(errors),
            "p95": _percentile(errors, 95),
            "max": max(errors) if errors else None,
        },
        "landing_time_s": {"mean": _mean(times), "p95": _percentile(times, 95)},
        "center_time_s": {"mean": _mean(center), "p95": _percentile(center, 95)},
        "center_crossings": {"mean": _mean([float(r["center_crossings"]) for r in results])},
        "failures": dict(Counter(r["failure"] for r in results if r["failure"])),
    }


def run_bench(
    spec: BenchSpec, trials: int, seed: int, workers: int, *, progress: bool = True
) -> dict[str, Any]:
    """Run ``trials`` trials on ``workers`` processes; the JSON-ready report."""
    start = clock.monotonic_s()
    jobs = [(spec, seed, i) for i in range(trials)]
    results: dict[int, dict[str, Any]] = {}
    if workers <= 1:
        _worker_init()
        it: Any = map(_work, jobs)
        pool = None
    else:
        pool = multiprocessing.get_context("spawn").Pool(workers, initializer=_worker_init)
        it = pool.imap_unordered(_work, jobs, chunksize=1)
    try:
        with click.progressbar(
            it,
            length=trials,
            label=f"{spec.controller} trials",
            file=sys.stderr,
            hidden=not progress,
        ) as bar:
            for index, summary in bar:
                results[index] = summary
    finally:
        if pool is not None:
            pool.close()
            pool.join()
    wall = clock.monotonic_s() - start
    ordered = [results[i] for i in range(trials)]
    report = {
        "controller": spec.controller,
        "seed": seed,
        "workers": workers,
        **summarize(ordered),
        "wall_time_s": wall,
        "scenario": {
            "command_latency_s": spec.base.dynamics.command_latency_s,
            "video_latency_s": spec.base.video_latency_s,
            "navdata_loss": spec.base.navdata_loss,
            "wind_m_s": spec.wind_m_s,
            "gust_std_m_s": spec.base.dynamics.gust_std_m_s,
            "max_offset_m": spec.max_offset_m,
            "height_range_m": list(spec.height_range_m),
            "marker_error_m": spec.marker_error_m,
        },
        "per_trial": [
            {"index": i, "seed": trial_seed(seed, i), **r} for i, r in enumerate(ordered)
        ],
    }
    return report


def _cm(v: float | None) -> str:
    return "-" if v is None else f"{100 * v:.2f} cm"


def _s(v: float | None) -> str:
    return "-" if v is None else f"{v:.2f} s"


def format_table(report: dict[str, Any]) -> str:
    fe, lt = report["final_error_m"], report["landing_time_s"]
    wall = report["wall_time_s"]
    failures = ", ".join(f"{k}: {v}" for k, v in sorted(report["failures"].items())) or "none"
    rows = [
        ("controller", report["controller"]),
        ("trials", f"{report['trials']} (seed {report['seed']}, {report['workers']} workers)"),
        (
            "success rate",
            f"{100 * report['success_rate']:.1f} % ({report['successes']}/{report['trials']})",
        ),
        ("final error", f"mean {_cm(fe['mean'])}, p95 {_cm(fe['p95'])}, max {_cm(fe['max'])}"),
        ("landing time", f"mean {_s(lt['mean'])}, p95 {_s(lt['p95'])}"),
        (
            "centring time",
            f"mean {_s(report['center_time_s']['mean'])}, p95 {_s(report['center_time_s']['p95'])}",
        ),
        ("centre crossings", f"mean {report['center_crossings']['mean'] or 0.0:.2f} per trial"),
        ("failures", failures),
        (
            "wall time",
            f"{wall:.1f} s ({wall / max(1, report['trials']):.2f} s per trial)",
        ),
    ]
    width = max(len(k) for k, _ in rows)
    return "\n".join(f"{k:<{width}}  {v}" for k, v in rows)


@click.command()
@click.option("--trials", type=click.IntRange(1), default=20, show_default=True)
@click.option("--seed", type=click.IntRange(0), default=0, show_default=True)
@click.option(
    "--workers",
    type=click.IntRange(1, 64),
    default=1,
    show_default=True,
    help="processes (the machine's cores are shared: keep it small)",
)
@click.option("--controller", type=click.Choice(STRATEGIES), default="slicing", show_default=True)
@click.option(
    "--json",
    "json_path",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="write the report (with every trial) to this file",
)
@click.option(
    "--command-latency-ms",
    type=NON_NEGATIVE,
    default=None,
    help="command latency of the flight model [default: the scenario's, 100 ms]",
)
@click.option(
    "--video-latency-ms",
    type=NON_NEGATIVE,
    default=None,
    help="video latency (capture to delivery) before the ground station's processing"
    " [default: 100 ms, or --video-latency-s]",
)
@click.option(
    "--wind-mps",
    type=NON_NEGATIVE,
    default=0.0,
    show_default=True,
    help="constant wind speed, random direction per trial",
)
@click.option("--gust-mps", type=NON_NEGATIVE, default=None, help="gust std per axis (m/s)")
@click.option("--max-offset-m", type=NON_NEGATIVE, default=1.0, show_default=True)
@click.option("--min-height-m", type=POSITIVE, default=1.0, show_default=True)
@click.option("--max-height-m", type=POSITIVE, default=1.5, show_default=True)
@click.option(
    "--marker-error-m",
    type=NON_NEGATIVE,
    default=0.3,
    show_default=True,
    help="error of the approximate marker position given to the controller",
)
@click.option("--max-time-s", type=POSITIVE, default=60.0, show_default=True)
@click.option("--progress/--no-progress", default=True, show_default=True)
@scenario_options
def command(
    scenario: Scenario,
    trials: int,
    seed: int,
    workers: int,
    controller: str,
    json_path: Path | None,
    command_latency_ms: float | None,
    video_latency_ms: float | None,
    wind_mps: float,
    gust_mps: float | None,
    max_offset_m: float,
    min_height_m: float,
    max_height_m: float,
    marker_error_m: float,
    max_time_s: float,
    progress: bool,
) -> None:
    """Monte Carlo landings in virtual time: success rate, final error, landing time."""
    configure_logging(level=logging.WARNING)
    if json_path is not None:
        check_output_path(json_path, "--json")  # before the trials, not after them
    dyn = scenario.dynamics
    if command_latency_ms is not None:
        dyn = replace(dyn, command_latency_s=command_latency_ms / 1000.0)
    if gust_mps is not None:
        dyn = replace(dyn, gust_std_m_s=gust_mps)
    if video_latency_ms is not None:
        video_latency_s = video_latency_ms / 1000.0
    else:  # the Scenario's 0 means "no extra delay"; a real 2.0 link has about 100 ms
        video_latency_s = scenario.video_latency_s or DEFAULT_VIDEO_LATENCY_S
    base = replace(scenario, dynamics=dyn, video_latency_s=video_latency_s)
    if not min_height_m <= max_height_m:
        raise click.BadParameter(
            f"must not exceed --max-height-m ({max_height_m:g})", param_hint="--min-height-m"
        )
    spec = BenchSpec(
        base=base,
        controller=controller,
        max_offset_m=max_offset_m,
        height_range_m=(min_height_m, max_height_m),
        marker_error_m=marker_error_m,
        wind_m_s=wind_mps,
        max_time_s=max_time_s,
    )
    report = run_bench(spec, trials, seed, workers, progress=progress)
    click.echo(format_table(report))
    if json_path is not None:
        json_path.write_text(json.dumps(report, indent=2, default=_json_default) + "\n")
        click.echo(f"report written to {json_path}", err=True)


def _json_default(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if hasattr(value, "__dataclass_fields__"):
        return asdict(value)
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")


# The bench derives every trial's scenario seed from --seed; the scenario's own --seed
# option would collide with it (same flag), so it is removed here.
command.params = [p for p in command.params if p.name != "scenario__seed"]
