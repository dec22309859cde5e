"""``autoland replay DIR``: feed a recorded flight back through estimator and controller.

A regression tool for tuning: with the recorded config the recomputed commands must match
the recorded ones exactly (the core is pure); with ``--config`` it shows where and how much
other settings would have steered differently on the same inputs.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import TYPE_CHECKING

import click

from ardrone_autoland.cli.options import NON_NEGATIVE
from ardrone_autoland.errors import ConfigError

if TYPE_CHECKING:
    from ardrone_autoland.recorder import ReplayReport


@click.command("replay")
@click.argument("directory", type=click.Path(exists=True, file_okay=False, path_type=Path))
@click.option(
    "--config",
    "config_path",
    type=click.Path(exists=True, dir_okay=False, path_type=Path),
    help="replay with this landing TOML instead of the recorded config",
)
@click.option("--tolerance", type=NON_NEGATIVE, default=1e-9, show_default=True, help="per axis")
@click.option(
    "--show", type=click.IntRange(0), default=10, show_default=True, help="differences to list"
)
@click.option("--json", "as_json", is_flag=True, help="print the report as JSON")
@click.option("--strict", is_flag=True, help="exit 1 when any command differs")
def command(
    directory: Path,
    config_path: Path | None,
    tolerance: float,
    show: int,
    as_json: bool,
    strict: bool,
) -> None:
    """Recompute the commands of the flight in DIRECTORY and report where they differ."""
    from ardrone_autoland.config import load_config
    from ardrone_autoland.recorder import read_flight, replay_flight, to_jsonable

    try:
        flight = read_flight(directory)
    except (OSError, ValueError) as exc:
        raise click.ClickException(str(exc)) from exc
    for warning in flight.warnings:
        click.echo(f"warning: {warning}", err=True)
    try:
        config = load_config(config_path) if config_path is not None else None
        report = replay_flight(flight, config, tolerance=tolerance)
    except ConfigError as exc:
        raise click.ClickException(f"config error: {exc}") from exc
    if as_json:
        click.echo(json.dumps(to_jsonable(report), indent=2))
    else:
        _print_report(report, flight.truncated, show, config_path)
    if strict and not report.identical:
        sys.exit(1)


def _print_report(
    report: ReplayReport, truncated: bool, show: int, config_path: Path | None
) -> None:
    source = f"config {config_path}" if config_path else "the recorded config"
    click.echo(
        f"replayed {report.ticks} ticks, {report.navdata_samples} navdata samples and "
        f"{report.frames} frames ({report.detections} with the marker) with {source}"
    )
    if truncated:
        click.echo("note: the log's last line was cut short (the flight ended abruptly)")
    if report.skipped_records:
        click.echo(f"note: {report.skipped_records} damaged records could not be replayed")
    same = report.ticks - len(report.differences)
    click.echo(f"commands identical in {same} of {report.ticks} ticks")
    axes = "  ".join(f"{k} {v:.3g}" for k, v in report.max_abs_diff.items())
    click.echo(f"largest difference per axis: {axes}")
    if report.differences:
        click.echo(f"first differences (of {len(report.differences)}):")
        click.echo("      t_s  phase rec/replay         recorded (r p g y)        replayed")
        for d in report.differences[:show]:
            click.echo(
                f"  {d.t_s:8.3f}  {d.recorded_phase:>9}/{d.replayed_phase:<9}  "
                f"{_fmt(d.recorded)}  {_fmt(d.replayed)}"
            )
    rec = " -> ".join(p for _, p in report.phase_changes_recorded)
    rep = " -> ".join(p for _, p in report.phase_changes_replayed)
    click.echo(f"phases recorded: {rec or '-'}")
    if rep != rec:
        click.echo(f"phases replayed: {rep or '-'}")


def _fmt(command: dict[str, object]) -> str:
    for flag in ("emergency", "land", "hover"):
        if command.get(flag):
            return f"{flag:<24}"
    values = [command.get(a) for a in ("roll", "pitch", "gaz", "yaw")]
    return " ".join(f"{float(v):+.3f}" if isinstance(v, int | float) else "  ?   " for v in values)
