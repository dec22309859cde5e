"""``autoland plot DIR -o landing.png``: the paper's Fig. 20 for a recorded flight.

Left: position from the IMU-driven estimate and from vision over time (x, y, height),
and the velocity commands beside the measured velocity, with the landing phases as
coloured bands. Right: the ground track over the marker. matplotlib is an optional extra.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import click

if TYPE_CHECKING:
    from matplotlib.figure import Figure

MISSING_MATPLOTLIB = (
    "autoland plot needs matplotlib, an optional extra: pip install 'ardrone-autoland[plot]'"
)

PHASE_COLOURS = {
    "APPROACH": "#d9e8fb",
    "SEARCH": "#fde2c8",
    "CENTER": "#d8f0d2",
    "ALIGN": "#eadcf5",
    "DESCEND": "#fff3b8",
    "TOUCHDOWN": "#cfe9ea",
    "ABORT": "#f7c6c6",
}


@click.command("plot")
@click.argument("directory", type=click.Path(exists=True, file_okay=False, path_type=Path))
@click.option(
    "-o",
    "--output",
    type=click.Path(dir_okay=False, path_type=Path),
    default=Path("landing.png"),
    show_default=True,
    help="image file (png, pdf, svg: by extension)",
)
@click.option("--dpi", type=int, default=120, show_default=True)
def command(directory: Path, output: Path, dpi: int) -> None:
    """Plot the flight recorded in DIRECTORY (positions, commands, phases, ground track)."""
    from ardrone_autoland.recorder import read_flight

    try:
        import matplotlib
    except ImportError:
        raise click.ClickException(MISSING_MATPLOTLIB) from None
    matplotlib.use("Agg")  # files only; never needs a display
    try:
        flight = read_flight(directory)
    except (OSError, ValueError) as exc:
        raise click.ClickException(str(exc)) from exc
    for warning in flight.warnings:
        click.echo(f"warning: {warning}", err=True)
    series = flight_series(flight.records, flight.header)
    if series["skipped"]:
        click.echo(f"warning: {series['skipped']} damaged records were left out", err=True)
    if not series["tick_t"]:
        raise click.ClickException(f"{directory}: the flight has no controller ticks to plot")
    figure = plot_landing(series, title=str(directory))
    figure.savefig(output, dpi=dpi)
    click.echo(f"wrote {output}")


def flight_series(records: Sequence[dict[str, Any]], header: dict[str, Any]) -> dict[str, Any]:
    """The time series of a flight log, times relative to the pilot's start."""
    times = [(r.get("kind"), r.get("t_s")) for r in records]
    numbers = [(k, float(t)) for k, t in times if isinstance(t, int | float)]
    start = next((t for k, t in numbers if k == "start"), None)
    if start is None:
        start = numbers[0][1] if numbers else 0.0
    s: dict[str, Any] = {
        k: []
        for k in (
            "tick_t",
            "est_x",
            "est_y",
            "est_z",
            "cmd_roll",
            "cmd_pitch",
            "cmd_gaz",
            "cmd_yaw",
            "vis_t",
            "vis_x",
            "vis_y",
            "vis_z",
            "nav_t",
            "nav_alt",
            "nav_vx",
            "nav_vy",
            "phases",
        )
    }
    last_t = 0.0
    s["skipped"] = 0
    for r in records:
        try:
            row = _series_row(r, start)
        except (KeyError, TypeError, ValueError, IndexError, AttributeError):
            s["skipped"] += 1  # a damaged record (wrong types): plot the rest
            continue
        if row is None:
            continue
        t, values = row
        last_t = max(last_t, t)
        for key, value in values.items():
            s[key].append(value)
    s["end_t"] = last_t
    config = header.get("config") or {}
    config = config if isinstance(config, dict) else {}
    marker = config.get("marker") or {}
    size = marker.get("marker_size_m") if isinstance(marker, dict) else None
    s["marker_size_m"] = float(size) if isinstance(size, int | float) and size > 0 else 0.13
    try:
        s["start_xy"], s["start_source"] = _known_start(records, config)
    except (KeyError, TypeError, ValueError, IndexError, AttributeError):
        s["start_xy"], s["start_source"] = None, None  # damaged records: no start dot
    return s


def _known_start(
    records: Sequence[dict[str, Any]], config: dict[str, Any]
) -> tuple[tuple[float, float] | None, str | None]:
    """Where the flight started, as far as the estimate really knew it.

    Before the first marker fix the filter holds the position the user gave with
    ``--target-m``, or (0, 0), the marker centre, when none was given: that is not a
    position anyone knew. So: the given position if there was one, else the first fix,
    else None (the marker was never seen).
    """
    target = (config.get("mission") or {}).get("target_m") or (0.0, 0.0)
    if any(float(v) != 0.0 for v in target):
        start = next((r for r in records if r.get("kind") == "start"), None)
        if start is not None and start.get("position_m"):
            x, y = start["position_m"][:2]
            return (float(x), float(y)), "--target-m"
    fix = next((r for r in records if r.get("kind") == "detection" and r.get("observation")), None)
    if fix is not None:
        x, y = fix["observation"]["camera_position_m"][:2]
        return (float(x), float(y)), "first marker fix"
    return None, None


def _series_row(r: dict[str, Any], start: float) -> tuple[float, dict[str, Any]] | None:
    """One record's points, all or nothing (a series must not get half a record)."""
    if r.get("t_s") is None:
        return None
    t = float(r["t_s"]) - start
    kind = r.get("kind")
    if kind == "tick" and r.get("estimate"):
        x, y, z = (float(v) for v in r["estimate"]["position_m"])
        cmd = r.get("command") or {}
        moving = not (cmd.get("hover") or cmd.get("land") or cmd.get("emergency"))
        values: dict[str, Any] = {"tick_t": t, "est_x": x, "est_y": y, "est_z": z}
        for axis in ("roll", "pitch", "gaz", "yaw"):
            value = cmd.get(axis) if moving else 0.0
            values[f"cmd_{axis}"] = math.nan if value is None else float(value)
        return t, values
    if kind == "detection" and r.get("observation"):
        x, y, z = (float(v) for v in r["observation"]["camera_position_m"])
        return t, {"vis_t": float(r["capture_s"]) - start, "vis_x": x, "vis_y": y, "vis_z": z}
    if kind == "navdata":
        reading = r["reading"]
        return t, {
            "nav_t": t,
            "nav_alt": float(reading["altitude_m"]),
            "nav_vx": float(reading["vx_m_s"]),
            "nav_vy": float(reading["vy_m_s"]),
        }
    if kind == "phase":
        return t, {"phases": (t, str(r["phase"]))}
    return t, {}


def plot_landing(s: dict[str, Any], *, title: str = "") -> Figure:
    """A matplotlib Figure in the style of the paper's Fig. 20, plus the ground track."""
    from matplotlib import pyplot as plt
    from matplotlib.patches import Rectangle

    fig = plt.figure(figsize=(13, 9), layout="constrained")
    grid = fig.add_gridspec(4, 2, width_ratios=(2.2, 1.0))
    axes = [fig.add_subplot(grid[0, 0])]
    axes += [fig.add_subplot(grid[i, 0], sharex=axes[0]) for i in range(1, 4)]
    track = fig.add_subplot(grid[:, 1])

    cm = 100.0
    for ax, key, label in ((axes[0], "x", "x (cm)"), (axes[1], "y", "y (cm)")):
        ax.plot(s["tick_t"], [v * cm for v in s[f"est_{key}"]], label="IMU + Kalman estimate")
        ax.plot(s["vis_t"], [v * cm for v in s[f"vis_{key}"]], ".", ms=3, label="vision (marker)")
        ax.axhline(0.0, color="k", lw=0.6)
        ax.set_ylabel(label)
    axes[0].legend(loc="upper right", fontsize=8)

    ax = axes[2]
    ax.plot(s["tick_t"], s["est_z"], label="estimate")
    ax.plot(s["vis_t"], s["vis_z"], ".", ms=3, label="vision")
    ax.plot(s["nav_t"], s["nav_alt"], lw=0.8, alpha=0.7, label="sonar (navdata)")
    ax.set_ylabel("height (m)")
    ax.legend(loc="upper right", fontsize=8)

    ax = axes[3]
    ax.step(s["tick_t"], s["cmd_roll"], where="post", label="roll command")
    ax.step(s["tick_t"], s["cmd_pitch"], where="post", label="pitch command")
    ax.set_ylabel("command (-1..1)")
    ax.set_xlabel("time (s)")
    speed = ax.twinx()
    speed.plot(s["nav_t"], s["nav_vy"], "--", lw=0.8, color="tab:blue", label="measured vy (right)")
    speed.plot(
        s["nav_t"],
        [-v for v in s["nav_vx"]],
        "--",
        lw=0.8,
        color="tab:orange",
        label="measured -vx (back)",
    )
    speed.set_ylabel("body velocity (m/s)")
    lines = ax.get_legend_handles_labels()
    more = speed.get_legend_handles_labels()
    ax.legend(lines[0] + more[0], lines[1] + more[1], loc="upper right", fontsize=7)

    bands = _phase_bands(s["phases"], s["end_t"])
    for a in axes:
        for t0, t1, phase in bands:
            a.axvspan(t0, t1, color=PHASE_COLOURS.get(phase, "#eeeeee"), lw=0, zorder=-1)
    for t0, t1, phase in bands:
        if t1 - t0 > 0.03 * max(s["end_t"], 1e-9):
            axes[0].text(
                (t0 + t1) / 2,
                1.02,
                phase.lower(),
                transform=axes[0].get_xaxis_transform(),
                ha="center",
                va="bottom",
                fontsize=7,
            )

    half = s["marker_size_m"] / 2.0 * cm
    track.add_patch(Rectangle((-half, -half), 2 * half, 2 * half, fill=False, lw=1.5, color="k"))
    track.plot([v * cm for v in s["est_x"]], [v * cm for v in s["est_y"]], label="estimate")
    track.plot(
        [v * cm for v in s["vis_x"]], [v * cm for v in s["vis_y"]], ".", ms=3, label="vision"
    )
    if s.get("start_xy") is not None:
        x, y = s["start_xy"]
        track.plot(x * cm, y * cm, "go", label=f"start ({s['start_source']})")
    else:
        track.plot([], [], " ", label="no start: the marker was never seen")
    if s["est_x"]:
        track.plot(s["est_x"][-1] * cm, s["est_y"][-1] * cm, "rx", ms=9, label="end")
    track.set_aspect("equal", adjustable="datalim")
    track.set_xlabel("x (cm, marker frame)")
    track.set_ylabel("y (cm)")
    track.set_title("ground track over the marker", fontsize=10)
    track.legend(loc="upper right", fontsize=8)
    track.grid(True, lw=0.3)
    if title:
        fig.suptitle(title, fontsize=10)
    return fig


def _phase_bands(phases: list[tuple[float, str]], end_t: float) -> list[tuple[float, float, str]]:
    bands = []
    for i, (t0, phase) in enumerate(phases):
        t1 = phases[i + 1][0] if i + 1 < len(phases) else end_t
        bands.append((t0, t1, phase))
    return bands
