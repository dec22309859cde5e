"""``autoland calibrate``: chessboard camera calibration from photos or the live stream."""

from __future__ import annotations

import asyncio
import contextlib
import sys
from pathlib import Path
from typing import Literal

import click
import cv2
import numpy as np
import structlog
from numpy.typing import NDArray

from ardrone_autoland.cli._logging import configure_logging
from ardrone_autoland.cli.options import PORT, POSITIVE, check_output_path
from ardrone_autoland.errors import ArdroneError, CalibrationError, CameraFileError
from ardrone_autoland.vision.calibration import (
    ViewSelector,
    calibrate_chessboard,
    format_report,
)
from ardrone_autoland.vision.camera import save_camera

log = structlog.get_logger(__name__)

# Pixels per chessboard square below which no corner can be found.
_MIN_SQUARE_PX = 4


def _board(text: str) -> tuple[int, int]:
    try:
        cols, rows = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise click.BadParameter("expected COLSxROWS inner corners, e.g. 9x6") from None
    if cols < 2 or rows < 2:
        raise click.BadParameter("a board needs at least 2x2 inner corners")
    return cols, rows


async def grab_views(
    drone: object,
    selector: ViewSelector,
    *,
    views: int,
    timeout_s: float,
    echo: object = None,
) -> list[NDArray[np.uint8]]:
    """Feed ``drone.frames()`` to ``selector`` until it kept ``views`` views or time is up.

    Detection runs in a worker thread so the video stream keeps flowing.
    """
    say = echo if callable(echo) else (lambda _msg: None)
    stream = drone.frames()  # type: ignore[attr-defined]
    seen = 0
    try:
        async with asyncio.timeout(timeout_s):
            while len(selector.views) < views:
                frame = await stream.__anext__()
                seen += 1
                decision = await asyncio.to_thread(selector.consider, frame.image)
                if decision.accepted or seen % 15 == 0:
                    bar = "#" * len(selector.views) + "." * (views - len(selector.views))
                    say(f"[{bar}] {len(selector.views)}/{views} views  ({decision.reason})")
    except TimeoutError:
        say(f"time is up after {timeout_s:g} s with {len(selector.views)} views")
    finally:
        with contextlib.suppress(Exception):
            await stream.aclose()
    return selector.views


async def _from_drone(
    host: str,
    board: tuple[int, int],
    window: int,
    views: int,
    timeout_s: float,
    camera: Literal["bottom", "front"],
    ports: tuple[int, int, int],
    echo: object = None,
) -> list[NDArray[np.uint8]]:
    from ardrone_autoland.drone import Drone  # the CLI is the only layer that may

    selector = ViewSelector(board, window_px=window)
    at_port, navdata_port, video_port = ports
    async with Drone(
        host, at_port=at_port, navdata_port=navdata_port, video_port=video_port
    ) as drone:
        await drone.use_camera(camera)
        return await grab_views(
            drone,
            selector,
            views=views,
            timeout_s=timeout_s,
            echo=echo if echo is not None else (lambda m: click.echo(m, err=True)),
        )


@click.command("calibrate")
@click.argument("images", nargs=-1, type=click.Path(exists=True, dir_okay=False, path_type=Path))
@click.option(
    "--board", "board_text", default="9x6", show_default=True, help="Inner corners COLSxROWS."
)
@click.option(
    "--square-m",
    type=POSITIVE,
    default=0.025,
    show_default=True,
    help="Side of one square in metres.",
)
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False, path_type=Path))
@click.option(
    "--format",
    "file_format",
    type=click.Choice(["opencv", "ros"]),
    default="opencv",
    show_default=True,
    help="OpenCV FileStorage YAML or ROS camera_info YAML.",
)
@click.option(
    "--window",
    type=click.IntRange(1, 100),
    default=5,
    show_default=True,
    help="cornerSubPix half-window in px (OpenCV's sample uses 11).",
)
@click.option("--fix-aspect-ratio", is_flag=True, help="Keep fx/fy fixed (OpenCV sample's -a).")
@click.option("--from-drone", is_flag=True, help="Grab views from the drone's video stream.")
@click.option("--host", default="192.168.1.1", show_default=True)
@click.option("--at-port", type=PORT, default=5556, show_default=True)
@click.option("--navdata-port", type=PORT, default=5554, show_default=True)
@click.option("--video-port", type=PORT, default=5555, show_default=True)
@click.option(
    "--camera", type=click.Choice(["bottom", "front"]), default="bottom", show_default=True
)
@click.option(
    "--views",
    type=click.IntRange(3),
    default=15,
    show_default=True,
    help="With --from-drone: views to collect.",
)
@click.option("--timeout-s", type=POSITIVE, default=180.0, show_default=True)
@click.option("--camera-name", default="ardrone_bottom", show_default=True)
def command(
    images: tuple[Path, ...],
    board_text: str,
    square_m: float,
    output: Path,
    file_format: Literal["opencv", "ros"],
    window: int,
    fix_aspect_ratio: bool,
    from_drone: bool,
    host: str,
    at_port: int,
    navdata_port: int,
    video_port: int,
    camera: Literal["bottom", "front"],
    views: int,
    timeout_s: float,
    camera_name: str,
) -> None:
    """Calibrate a camera from chessboard IMAGES (or --from-drone) and write its file."""
    configure_logging()
    board = _board(board_text)
    # Before the work: a finished calibration must not be lost to a bad output path.
    check_output_path(output)
    named: list[tuple[str, NDArray[np.uint8]]] = []
    for path in images:
        img = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
        if img is None:
            raise click.BadParameter(f"{path}: not an image OpenCV can read")
        small = _too_small(img.shape, board)
        if small:
            raise click.BadParameter(f"{path}: {small}", param_hint="IMAGES")
        named.append((path.name, np.asarray(img, dtype=np.uint8)))
    if from_drone:
        try:
            grabbed = asyncio.run(
                _from_drone(
                    host,
                    board,
                    window,
                    views,
                    timeout_s,
                    camera,
                    (at_port, navdata_port, video_port),
                )
            )
        except ArdroneError as exc:
            click.echo(f"error: {exc}", err=True)
            sys.exit(1)
        named += [(f"drone-{i:02d}", g) for i, g in enumerate(grabbed)]
    if not named:
        raise click.UsageError("give IMAGES or --from-drone")
    try:
        result = calibrate_chessboard(
            named, board, square_m, window_px=window, fix_aspect_ratio=fix_aspect_ratio
        )
    except CalibrationError as exc:
        click.echo(f"error: {exc}", err=True)
        sys.exit(1)
    except cv2.error as exc:  # an input OpenCV refuses that the checks above let through
        click.echo(f"error: OpenCV could not calibrate from these images: {exc.err}", err=True)
        sys.exit(1)
    click.echo(format_report(result))
    try:
        save_camera(
            result.camera,
            output,
            file_format=file_format,
            avg_reprojection_error_px=result.rms_px,
            camera_name=camera_name,
        )
    except (OSError, CameraFileError) as exc:  # the disk filled up, the folder went away
        click.echo(f"error: cannot write {output}: {exc}", err=True)
        sys.exit(1)
    click.echo(f"wrote {output} ({file_format})")


def _too_small(shape: tuple[int, ...], board: tuple[int, int]) -> str | None:
    # A COLSxROWS board has (COLS+1)x(ROWS+1) squares; below a few pixels per square no
    # corner can be found, and OpenCV's thresholding asserts on tiny images.
    height, width = shape[:2]
    need = (_MIN_SQUARE_PX * (min(board) + 1), _MIN_SQUARE_PX * (max(board) + 1))
    if min(width, height) < need[0] or max(width, height) < need[1]:
        return (
            f"{width}x{height} px is too small for a {board[0]}x{board[1]} board "
            f"(at least {need[1]}x{need[0]} px)"
        )
    return None
