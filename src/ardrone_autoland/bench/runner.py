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
from ardrone_autoland.bench.envelope import draw_envelope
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
    keep_start: tuple[str, ...] = ()
    """Start fields (``trial.START_FIELDS``) the user set: they are not drawn per trial."""
    navdata_full: bool = False
    """Full navdata at ``navdata_full_rate_hz`` instead of the demo rate."""
    randomize: str | None = None
    """A named envelope (bench.envelope.ENVELOPES): each trial draws its drone from it."""


def trial_seed(seed: int, index: int) -> int:
    return int(np.random.SeedSequence([seed, index]).generate_state(1)[0])


def trial_setup(spec: BenchSpec, seed: int, index: int) -> tuple[Scenario, TrialConfig]:
    """The scenario and ground-station config of trial ``index`` of a run with ``seed``."""
    scenario, config, _ = trial_setup_drawn(spec, seed, index)
    return scenario, config


def trial_setup_drawn(
    spec: BenchSpec, seed: int, index: int
) -> tuple[Scenario, TrialConfig, dict[str, Any]]:
    """:func:`trial_setup` and the parameters the envelope drew ({} without one)."""
    s = trial_seed(seed, index)
    base: Scenario = spec.base
    drawn: dict[str, Any] = {}
    if spec.randomize is not None:
        base, drawn = draw_envelope(spec.randomize, base, s)
    scenario = trial_scenario(
        base,
        s,
        max_offset_m=spec.max_offset_m,
        height_range_m=spec.height_range_m,
        wind_m_s=spec.wind_m_s,
        keep=spec.keep_start,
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
        # Under an envelope the ground station is told the nominal latency, not the draw:
        # a user knows what the link usually does, not what it does in this flight.
        assumed_s = spec.base.video_latency_s if drawn else scenario.video_latency_s
        landing = with_video_latency(landing, assumed_s)
    config = TrialConfig(
        landing=landing,
        max_time_s=spec.max_time_s,
        processing_latency_s=spec.processing_latency_s,
        navdata_full=spec.navdata_full,
    )
    return scenario, config, drawn


def run_one(spec: BenchSpec, seed: int, index: int) -> TrialResult:
    """Trial ``index`` of a bench run with ``seed``."""
    return run_trial(*trial_setup(spec, seed, index))


def one_thread() -> None:
    """Worker set-up: one OpenCV thread per process (the cores are shared)."""
    import cv2

    cv2.setNumThreads(1)


def _work(job: tuple[BenchSpec, int, int]) -> tuple[int, dict[str, Any]]:
    spec, seed, index = job
    scenario, config, drawn = trial_setup_drawn(spec, seed, index)
    summary = run_trial(scenario, config).summary()
    if spec.randomize is not None:
        summary["drawn"] = drawn
    return index, summary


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
    scheduler: str | None = None,
) -> dict[str, Any]:
    """Run ``trials`` trials on ``workers`` processes; the JSON-ready report.

    With ``scheduler`` (a Dask scheduler address, ``tcp://host:8786``) the trials run on
    that cluster instead (``workers`` is then only recorded). Each trial depends on its
    seed and index only, so the results are the same whatever runs them.

    ``worker_init`` runs once in each worker process (and here, for one worker): a
    picklable top-level function, e.g. the CLI's, which also sets the log level.
    """
    from ardrone_autoland.recorder import to_jsonable

    start = clock.monotonic_s()
    jobs = [(spec, seed, i) for i in range(trials)]
    results: dict[int, dict[str, Any]] = {}
    pool = None
    client: Any = None
    it: Iterator[tuple[int, dict[str, Any]]]
    if scheduler is not None:
        client, it = _dask_results(scheduler, jobs, worker_init)
    elif workers <= 1:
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
        if client is not None:
            client.close()
    wall = clock.monotonic_s() - start
    ordered = [results[i] for i in range(trials)]
    sim_time = sum(float(r["sim_time_s"]) for r in ordered)
    return {
        "controller": spec.controller,
        "seed": seed,
        "workers": workers,
        "scheduler": scheduler,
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


def _dask_results(
    scheduler: str, jobs: list[tuple[BenchSpec, int, int]], worker_init: Callable[[], None]
) -> tuple[Any, Iterator[tuple[int, dict[str, Any]]]]:
    """Submit the jobs to a Dask cluster; its client and the results as they finish."""
    try:
        from dask.distributed import Client, as_completed
    except ImportError as exc:  # the optional [cluster] extra
        raise click.UsageError(
            "--scheduler needs dask.distributed: pip install 'ardrone-autoland[cluster]'"
        ) from exc
    client = Client(scheduler)  # type: ignore[no-untyped-call]
    client.run(worker_init)  # once per worker process, like the pool's initializer
    futures = client.map(_work, jobs, pure=False)
    return client, (future.result() for future in as_completed(futures))  # type: ignore[no-untyped-call]


def spec_from_jsonable(data: dict[str, Any]) -> BenchSpec:
    """The :class:`BenchSpec` of a report's ``spec`` block (``to_jsonable``'s inverse)."""
    spec: BenchSpec = _from_jsonable(BenchSpec, data)
    return spec


def _from_jsonable(cls: Any, data: Any) -> Any:
    import dataclasses
    import typing

    hints = typing.get_type_hints(cls)
    kwargs: dict[str, Any] = {}
    for f in dataclasses.fields(cls):
        if f.name not in data:
            continue  # a report older than the field: keep the default
        tp, value = hints[f.name], data[f.name]
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if len(args) == 1 and typing.get_origin(tp) is not tuple:
            tp = args[0]  # X | None
        if dataclasses.is_dataclass(tp) and isinstance(value, dict):
            value = _from_jsonable(tp, value)
        elif typing.get_origin(tp) is tuple and isinstance(value, list):
            value = tuple(tuple(v) if isinstance(v, list) else v for v in value)
        kwargs[f.name] = value
    return cls(**kwargs)
