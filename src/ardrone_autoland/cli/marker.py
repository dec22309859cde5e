"""``autoland marker``: a printable marker (or the multi-marker landing pad) at exact size."""

from __future__ import annotations

from pathlib import Path

import click

from ardrone_autoland.vision.markers import LandingPad
from ardrone_autoland.vision.printable import marker_sheet, pad_sheet, sheet_png, sheet_svg


@click.command("marker")
@click.option("--id", "marker_id", type=int, default=7, show_default=True, help="Marker id.")
@click.option(
    "--size-m",
    type=float,
    default=0.13,
    show_default=True,
    help="Side of the black square in metres (the main marker's, with --pad).",
)
@click.option(
    "--dictionary",
    default="ARUCO_ORIGINAL",
    show_default=True,
    help="OpenCV predefined dictionary (ARUCO_ORIGINAL, 4X4_50, APRILTAG_36h11, ...).",
)
@click.option(
    "--pad",
    is_flag=True,
    help="The landing pad: the marker ringed by 16 small ones (LandingPad.default()).",
)
@click.option(
    "--small-size-m",
    type=float,
    default=0.02,
    show_default=True,
    help="With --pad: side of the small markers.",
)
@click.option(
    "--first-small-id",
    type=int,
    default=100,
    show_default=True,
    help="With --pad: id of the first small marker (the others follow).",
)
@click.option(
    "--nested",
    is_flag=True,
    help="With --pad: one more marker inside the main marker's white cells, for a pose "
    "at 0.16-0.2 m at any yaw (LandingPad.default(nested=True); detect with the same pad).",
)
@click.option(
    "-o",
    "--output",
    required=True,
    type=click.Path(dir_okay=False, path_type=Path),
    help="marker.svg or marker.png",
)
@click.option("--dpi", type=float, default=300.0, show_default=True, help="PNG resolution.")
def command(
    marker_id: int,
    size_m: float,
    dictionary: str,
    pad: bool,
    small_size_m: float,
    first_small_id: int,
    nested: bool,
    output: Path,
    dpi: float,
) -> None:
    """Write a printable ArUco marker (SVG at physical size, or PNG at --dpi)."""
    suffix = output.suffix.lower()
    if suffix not in (".svg", ".png"):
        raise click.BadParameter("the output must end in .svg or .png", param_hint="-o")
    if size_m <= 0 or small_size_m <= 0 or dpi <= 0:
        raise click.BadParameter("sizes and --dpi must be positive")
    try:
        if pad:
            layout = LandingPad.default(
                main_id=marker_id,
                main_size_m=size_m,
                small_size_m=small_size_m,
                first_small_id=first_small_id,
                nested=nested,
                dictionary=dictionary,
            )
            sheet = pad_sheet(layout, dictionary)
        else:
            if nested:
                raise click.BadParameter("--nested needs --pad", param_hint="--nested")
            sheet = marker_sheet(marker_id, size_m, dictionary)
    except ValueError as exc:
        raise click.BadParameter(str(exc)) from exc
    if suffix == ".svg":
        output.write_text(sheet_svg(sheet), encoding="utf-8")
    else:
        output.write_bytes(sheet_png(sheet, dpi))
    click.echo(
        f"wrote {output} ({sheet.width_mm:.1f} x {sheet.height_mm:.1f} mm"
        + (f", {dpi:g} dpi" if suffix == ".png" else "")
        + "); print at 100 % and check the black square with a ruler"
    )
