"""Monte Carlo landings: trials on a process pool, each one a :func:`run_trial`."""

from __future__ import annotations

import multiprocessing
import sys
from collections import Counter
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any

import click
import numpy as np

from ardrone_autoland import clock
from ardrone_autoland.bench.trial import (
    TrialConfig,
    TrialResult,
    believed_target_m,
    run_trial,
    trial_position_error,
    trial_scenario,
)
from ardrone_autoland.bench.world import config_for_scenario, with_video_latency
from ardrone_autoland.config import config_from_dict
from ardrone_autoland.sim.scenario import Scenario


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
    landing: dict[str, Any] = field(default_factory=dict)
    """The ground station's config as the tables of a landing TOML (what ``autoland fly
    --config`` reads; ``config_from_dict`` builds it in each worker process)."""
    assume_video_latency: bool = True
    """Tell the ground station the scenario's video latency (as ``fly --sim`` does unless
    the config sets ``[mission] video_latency_s``)."""
    processing_latency_s: float = 0.03


def trial_seed(seed: int, index: int) -> int:
    return int(np.random.SeedSequence([seed, index]).generate_state(1)[0])


def trial_setup(spec: BenchSpec, seed: int, index: int) -> tuple[Scenario, TrialConfig]:
    """The scenario and ground-station config of trial ``index`` of a run with ``seed``."""
    s = trial_seed(seed, index)
    scenario = trial_scenario(
        spec.base,
        s,
        max_offset_m=spec.max_offset_m,
        height_range_m=spec.height_range_m,
        wind_m_s=spec.wind_m_s,
    )
    landing = config_from_dict(
        {
            "controller": {"strategy": spec.controller},
            "mission": {
                "target_m": list(
                    believed_target_m(scenario, trial_position_error(s, spec.marker_error_m))
                )
            },
        },
        base=config_from_dict(spec.landing),
    )
    landing = config_for_scenario(landing, scenario)
    if spec.assume_video_latency:
        landing = with_video_latency(landing, scenario.video_latency_s)
    config = TrialConfig(
        landing=landing,
        max_time_s=spec.max_time_s,
        processing_latency_s=spec.processing_latency_s,
    )
    return scenario, config


def run_one(spec: BenchSpec, seed: int, index: int) -> TrialResult:
    """Trial ``index`` of a bench run with ``seed``."""
    return run_trial(*trial_setup(spec, seed, index))


def one_thread() -> None:
    """Worker set-up: one OpenCV thread per process (the cores are shared)."""
    import cv2

    cv2.setNumThreads(1)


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
    spec: BenchSpec,
    trials: int,
    seed: int,
    workers: int,
    *,
    progress: bool = True,
    worker_init: Callable[[], None] = one_thread,
) -> dict[str, Any]:
    """Run ``trials`` trials on ``workers`` processes; the JSON-ready report.

    ``worker_init`` runs once in each worker process (and here, for one worker): a
    picklable top-level function, e.g. the CLI's, which also sets the log level.
    """
    from ardrone_autoland.recorder import to_jsonable

    start = clock.monotonic_s()
    jobs = [(spec, seed, i) for i in range(trials)]
    results: dict[int, dict[str, Any]] = {}
    pool = None
    it: Iterator[tuple[int, dict[str, Any]]]
    if workers <= 1:
        worker_init()
        it = map(_work, jobs)
    else:
        pool = multiprocessing.get_context("spawn").Pool(workers, initializer=worker_init)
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
    sim_time = sum(float(r["sim_time_s"]) for r in ordered)
    return {
        "controller": spec.controller,
        "seed": seed,
        "workers": workers,
        **summarize(ordered),
        "wall_time_s": wall,
        "sim_time_s": sim_time,
        # Every knob of the base scenario and the ground station's whole config, so that
        # a report can be re-run exactly.
        "scenario": to_jsonable(spec.base),
        "spec": to_jsonable(spec),
        "per_trial": [
            {"index": i, "seed": trial_seed(seed, i), **r} for i, r in enumerate(ordered)
        ],
    }
