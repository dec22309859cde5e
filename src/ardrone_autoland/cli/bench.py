"""`autoland bench`: Monte Carlo landings in virtual time (:mod:`ardrone_autoland.bench`).

Each trial starts airborne at a random offset (up to ``--max-offset-m``) from the marker,
at a random height and yaw, and the controller is told the marker position with an error
of up to ``--marker-error-m``. Trials run in a process pool; trial ``i`` of seed ``S`` is
the same flight whatever the number of workers, so a run repeats exactly.

Every option acts, or is refused: a start option (``--start-position-m``, ``--start-yaw-rad``,
``--start-airborne``, ``--start-altitude-m``) that the user sets replaces the random draw
(and refuses ``--max-offset-m`` / ``--min-height-m`` / ``--max-height-m`` that would then
draw nothing); two options for one knob (``--command-latency-ms`` and
``--dynamics-command-latency-s``) must agree. ``--rerun report.json`` repeats a report,
``--scheduler`` runs on a Dask cluster, ``--sweep`` runs a grid, ``--randomize`` draws each
trial's drone from docs/envelope.md.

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

from ardrone_autoland.bench.envelope import ENVELOPE, ENVELOPES
from ardrone_autoland.bench.runner import BenchSpec, one_thread, run_bench, spec_from_jsonable
from ardrone_autoland.bench.sweep import (
    SWEEP_SPEC_KEYS,
    format_sweep,
    parse_sweeps,
    plot_sweep,
    sweep_spec,
)
from ardrone_autoland.bench.trial import START_FIELDS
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
@click.option(
    "--navdata-full/--navdata-demo",
    default=False,
    show_default=True,
    help="full navdata at --navdata-full-rate-hz instead of the demo rate (fly uses demo)",
)
@click.option(
    "--randomize",
    type=click.Choice(ENVELOPES),
    default=None,
    help="draw each trial's drone from a named distribution (docs/envelope.md)",
)
@click.option(
    "--rerun",
    "rerun_path",
    type=click.Path(exists=True, dir_okay=False, path_type=Path),
    default=None,
    help="re-run the trials of a --json report exactly (only --workers, --scheduler, --json"
    " and --progress may be given with it)",
)
@click.option(
    "--scheduler",
    default=None,
    help="run the trials on this Dask scheduler (tcp://host:8786; the [cluster] extra)",
)
@click.option(
    "--sweep",
    "sweeps",
    multiple=True,
    help="KEY=V1,V2,... (a Scenario path such as dynamics.command_latency_s, or one of "
    + ", ".join(SWEEP_SPEC_KEYS)
    + ") or a TOML file with a [sweep] table; at most two: a grid",
)
@click.option(
    "--plot",
    "plot_path",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="with --sweep: save a plot of success and error per grid point (the plot extra)",
)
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
    navdata_full: bool,
    randomize: str | None,
    rerun_path: Path | None,
    scheduler: str | None,
    sweeps: tuple[str, ...],
    plot_path: Path | None,
) -> None:
    """Monte Carlo landings in virtual time: success rate, final error, landing time."""
    configure_logging(level=logging.WARNING)
    if json_path is not None:
        check_output_path(json_path, "--json")  # before the trials, not after them
    if rerun_path is not None:
        given = sorted(
            "--" + name.replace("_", "-")
            for name in ctx.params
            if name not in RERUN_OPTIONS
            and ctx.get_parameter_source(name) is ParameterSource.COMMANDLINE
        )
        if given:
            raise click.UsageError(f"--rerun takes its options from the report, not {given}")
        try:
            report_in = json.loads(rerun_path.read_text(encoding="utf-8"))
            spec = spec_from_jsonable(report_in["spec"])
            trials, seed = int(report_in["trials"]), int(report_in["seed"])
        except (OSError, ValueError, KeyError, TypeError) as exc:
            if isinstance(exc, KeyError) and "sweep" in report_in:
                raise click.UsageError(
                    f"{rerun_path} is a sweep: re-run it with its --sweep options"
                ) from exc
            raise click.UsageError(f"{rerun_path} is not a bench report: {exc!r}") from exc
    else:
        spec = spec_from_options(
            ctx,
            scenario,
            controller=controller,
            command_latency_ms=command_latency_ms,
            video_latency_ms=video_latency_ms,
            wind_mps=wind_mps,
            gust_mps=gust_mps,
            max_offset_m=max_offset_m,
            height_range_m=(min_height_m, max_height_m),
            marker_error_m=marker_error_m,
            max_time_s=max_time_s,
            config_path=config_path,
            processing_latency_ms=processing_latency_ms,
            navdata_full=navdata_full,
            randomize=randomize,
        )
    if plot_path is not None and not sweeps:
        raise click.UsageError("--plot draws a --sweep: give one")

    def run(one: BenchSpec) -> dict[str, Any]:
        return run_bench(
            one,
            trials,
            seed,
            workers,
            progress=progress,
            worker_init=_worker_init,
            scheduler=scheduler,
        )

    if sweeps:
        points = [{"point": p, **run(sweep_spec(spec, p))} for p in parse_sweeps(sweeps, spec)]
        click.echo(format_sweep(points))
        out: dict[str, Any] = {"sweep": points}
        if plot_path is not None:
            plot_sweep(points, plot_path)
            click.echo(f"plot written to {plot_path}", err=True)
    else:
        out = run(spec)
        click.echo(format_table(out))
    if json_path is not None:
        json_path.write_text(json.dumps(out, indent=2, default=_json_default) + "\n")
        click.echo(f"report written to {json_path}", err=True)


# Options that say how to run a report, not what it measures.
RERUN_OPTIONS = {"rerun_path", "workers", "scheduler", "json_path", "progress"}


def _given(ctx: click.Context, name: str) -> bool:
    return ctx.get_parameter_source(name) is ParameterSource.COMMANDLINE


def _same(a: float, b: float) -> bool:
    return math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-12)


def spec_from_options(
    ctx: click.Context,
    scenario: Scenario,
    *,
    controller: str,
    command_latency_ms: float | None,
    video_latency_ms: float | None,
    wind_mps: float,
    gust_mps: float | None,
    max_offset_m: float,
    height_range_m: tuple[float, float],
    marker_error_m: float,
    max_time_s: float,
    config_path: Path | None,
    processing_latency_ms: float,
    navdata_full: bool,
    randomize: str | None,
) -> BenchSpec:
    """The :class:`BenchSpec` the options describe; a combination that would leave an option
    without effect is refused (click.UsageError) before any trial runs."""
    dyn = scenario.dynamics
    # One meaning per knob: the bench's ms options are the scenario's, in other units.
    if command_latency_ms is not None:
        if _given(ctx, "scenario__dynamics__command_latency_s") and not _same(
            dyn.command_latency_s, command_latency_ms / 1000.0
        ):
            raise click.UsageError(
                "--command-latency-ms and --dynamics-command-latency-s are the same knob:"
                " give one (or the same value)"
            )
        dyn = replace(dyn, command_latency_s=command_latency_ms / 1000.0)
    if gust_mps is not None:
        if _given(ctx, "scenario__dynamics__gust_std_m_s") and not _same(
            dyn.gust_std_m_s, gust_mps
        ):
            raise click.UsageError("--gust-mps and --dynamics-gust-std-m-s are the same knob")
        dyn = replace(dyn, gust_std_m_s=gust_mps)
    if wind_mps > 0.0 and _given(ctx, "scenario__dynamics__wind_m_s"):
        raise click.UsageError(
            "--wind-mps (random direction per trial) would replace --dynamics-wind-m-s"
        )
    if video_latency_ms is not None:
        if _given(ctx, "scenario__video_latency_s") and not _same(
            scenario.video_latency_s, video_latency_ms / 1000.0
        ):
            raise click.UsageError("--video-latency-ms and --video-latency-s are the same knob")
        video_latency_s = video_latency_ms / 1000.0
    elif _given(ctx, "scenario__video_latency_s"):
        video_latency_s = scenario.video_latency_s
    else:  # the fake drone's default is no extra delay; a real 2.0 link has about 100 ms
        video_latency_s = DEFAULT_VIDEO_LATENCY_S
    base = replace(scenario, dynamics=dyn, video_latency_s=video_latency_s)
    min_height_m, max_height_m = height_range_m
    if not min_height_m <= max_height_m:  # both positive by their option types
        raise click.BadParameter(
            f"must not exceed --max-height-m ({max_height_m:g})", param_hint="--min-height-m"
        )
    keep = tuple(f for f in START_FIELDS if _given(ctx, "scenario__" + f))
    for fixed, drawn in (
        ("start_position_m", ("max_offset_m",)),
        ("start_altitude_m", ("min_height_m", "max_height_m")),
    ):
        clash = [d for d in drawn if _given(ctx, d)]
        if fixed in keep and clash:
            raise click.UsageError(
                f"--{fixed.replace('_', '-')} fixes what --{clash[0].replace('_', '-')} draws"
            )
    if navdata_full and _given(ctx, "scenario__navdata_demo_rate_hz"):
        raise click.UsageError("--navdata-demo-rate-hz does nothing with --navdata-full")
    if not navdata_full and _given(ctx, "scenario__navdata_full_rate_hz"):
        raise click.UsageError("--navdata-full-rate-hz needs --navdata-full")
    if randomize is not None:
        clash = sorted(
            p
            for p in (r.path for r in ENVELOPE)
            if _given(ctx, "scenario__" + p.replace(".", "__"))
        )
        if clash:
            raise click.UsageError(f"--randomize {randomize} draws {clash}: do not set them")
    landing: dict[str, Any] = {}
    if config_path is not None:
        try:
            load_config(config_path)  # every key checked here, before any trial
            landing = tomllib.loads(config_path.read_text(encoding="utf-8"))
        except (ConfigError, OSError, ValueError) as exc:
            click.echo(f"config error: {exc}", err=True)
            sys.exit(2)
    return BenchSpec(
        base=base,
        landing=landing,
        assume_video_latency="video_latency_s" not in landing.get("mission", {}),
        processing_latency_s=processing_latency_ms / 1000.0,
        controller=controller,
        max_offset_m=max_offset_m,
        height_range_m=height_range_m,
        marker_error_m=marker_error_m,
        wind_m_s=wind_mps,
        max_time_s=max_time_s,
        keep_start=keep,
        navdata_full=navdata_full,
        randomize=randomize,
    )


def _json_default(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if hasattr(value, "__dataclass_fields__"):
        return asdict(value)
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")


# The bench derives every trial's scenario seed from --seed; the scenario's own --seed
# option would collide with it (same flag), so it is removed here.
command.params = [p for p in command.params if p.name != "scenario__seed"]
