"""`autoland bench`: Monte Carlo landings in virtual time (:mod:`ardrone_autoland.bench`).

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
import sys
import tomllib
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

import click
from click.core import ParameterSource

from ardrone_autoland.bench.runner import BenchSpec, one_thread, run_bench
from ardrone_autoland.cli._logging import configure_logging
from ardrone_autoland.cli.options import (
    NON_NEGATIVE,
    POSITIVE,
    check_output_path,
    scenario_options,
)
from ardrone_autoland.config import load_config
from ardrone_autoland.control import STRATEGIES
from ardrone_autoland.errors import ConfigError
from ardrone_autoland.sim.scenario import Scenario

DEFAULT_VIDEO_LATENCY_S = 0.1


def _worker_init() -> None:
    one_thread()
    configure_logging(level=logging.WARNING)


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
@click.option(
    "--config",
    "config_path",
    type=click.Path(exists=True, dir_okay=False, path_type=Path),
    default=None,
    help="the ground station's config, as `autoland fly --config` takes it (the bench sets"
    " the controller strategy, [mission] target_m and the marker from its own options)",
)
@click.option(
    "--processing-latency-ms",
    type=NON_NEGATIVE,
    default=30.0,
    show_default=True,
    help="decode + detection time on the ground station, in virtual time",
)
@click.option("--progress/--no-progress", default=True, show_default=True)
@scenario_options
@click.pass_context
def command(
    ctx: click.Context,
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
    config_path: Path | None,
    processing_latency_ms: float,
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
    elif ctx.get_parameter_source("scenario__video_latency_s") is ParameterSource.COMMANDLINE:
        video_latency_s = scenario.video_latency_s
    else:  # the fake drone's default is no extra delay; a real 2.0 link has about 100 ms
        video_latency_s = DEFAULT_VIDEO_LATENCY_S
    base = replace(scenario, dynamics=dyn, video_latency_s=video_latency_s)
    if not min_height_m <= max_height_m:
        raise click.BadParameter(
            f"must not exceed --max-height-m ({max_height_m:g})", param_hint="--min-height-m"
        )
    landing: dict[str, Any] = {}
    if config_path is not None:
        try:
            load_config(config_path)  # every key checked here, before any trial
            landing = tomllib.loads(config_path.read_text(encoding="utf-8"))
        except (ConfigError, OSError, ValueError) as exc:
            click.echo(f"config error: {exc}", err=True)
            sys.exit(2)
    assume_latency = "video_latency_s" not in landing.get("mission", {})
    spec = BenchSpec(
        base=base,
        landing=landing,
        assume_video_latency=assume_latency,
        processing_latency_s=processing_latency_ms / 1000.0,
        controller=controller,
        max_offset_m=max_offset_m,
        height_range_m=(min_height_m, max_height_m),
        marker_error_m=marker_error_m,
        wind_m_s=wind_mps,
        max_time_s=max_time_s,
    )
    report = run_bench(spec, trials, seed, workers, progress=progress, worker_init=_worker_init)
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
