"""``autoland marker``: a printable marker (or the multi-marker landing pad) at exact size."""

from __future__ import annotations

from pathlib import Path

import click

from ardrone_autoland.vision.markers import LandingPad
from ardrone_autoland.vision.printable import (
    Sheet,
    marker_sheet,
    pad_sheet,
    sheet_png,
    sheet_svg,
)

# A PNG is rasterised in memory, one byte per pixel: A0 at 300 dpi is 139 megapixels.
MAX_PNG_MEGAPIXELS = 200.0


class MarkerError(click.ClickException):
    """A one-line ``Error: ...`` and exit status 2 (bad options), before anything is written."""

    exit_code = 2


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
    help="OpenCV predefined dictionary (ARUCO_ORIGINAL, 4X4_50, APRILTAG_36h11, ...) or an "
    "OpenCV dictionary YAML file (nmarkers, markersize, marker_0, ...).",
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
        raise MarkerError("the output (-o) must end in .svg or .png")
    parent = output.parent
    if not parent.is_dir():
        raise MarkerError(f"the output folder {str(parent)!r} does not exist")
    if output.is_dir():
        raise MarkerError(f"the output {str(output)!r} is a folder")
    if not (size_m > 0 and small_size_m > 0 and dpi > 0):
        raise MarkerError("--size-m, --small-size-m and --dpi must be positive")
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
            ids = layout.ids
            if len(set(ids)) != len(ids):
                small = [m.marker_id for m in layout.markers[1:]]
                raise MarkerError(
                    f"--id {marker_id} is also one of the pad's small marker ids "
                    f"({min(small)}-{max(small)}): choose another --id or --first-small-id"
                )
            sheet = pad_sheet(layout, dictionary)
        else:
            if nested:
                raise MarkerError("--nested needs --pad")
            sheet = marker_sheet(marker_id, size_m, dictionary)
    except ValueError as exc:
        raise MarkerError(str(exc)) from exc
    if suffix == ".png":
        _check_png_size(sheet, dpi)
    try:
        if suffix == ".svg":
            output.write_text(sheet_svg(sheet), encoding="utf-8")
        else:
            output.write_bytes(sheet_png(sheet, dpi))
    except OSError as exc:
        raise MarkerError(f"cannot write {str(output)!r}: {exc.strerror}") from exc
    click.echo(
        f"wrote {output} ({sheet.width_mm:.1f} x {sheet.height_mm:.1f} mm"
        + (f", {dpi:g} dpi" if suffix == ".png" else "")
        + "); print at 100 % and check the black square with a ruler"
    )


def _check_png_size(sheet: Sheet, dpi: float) -> None:
    """Refuse a raster that would not fit in memory, naming the DPI that would fit."""
    w_px = sheet.width_mm * dpi / 25.4
    h_px = sheet.height_mm * dpi / 25.4
    megapixels = w_px * h_px / 1e6
    if megapixels > MAX_PNG_MEGAPIXELS:
        fit = dpi * (MAX_PNG_MEGAPIXELS / megapixels) ** 0.5
        raise MarkerError(
            f"a {sheet.width_mm / 1000:.2f} x {sheet.height_mm / 1000:.2f} m sheet at {dpi:g} "
            f"dpi is {w_px:.0f} x {h_px:.0f} px ({megapixels:.0f} megapixels, limit "
            f"{MAX_PNG_MEGAPIXELS:.0f}): use --dpi {int(fit)} or less, or write an SVG"
        )
