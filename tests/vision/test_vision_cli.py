"""`autoland marker` and `autoland calibrate` through click."""

from __future__ import annotations

import asyncio
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import pytest
from click.testing import CliRunner

from ardrone_autoland.cli import main
from ardrone_autoland.cli.calibrate import grab_views
from ardrone_autoland.vision import load_camera
from ardrone_autoland.vision.calibration import ViewSelector
from ardrone_autoland.vision.printable import png_dpi


def test_marker_svg_and_png(tmp_path: Path) -> None:
    runner = CliRunner()
    svg = tmp_path / "marker.svg"
    res = runner.invoke(main, ["marker", "--id", "7", "--size-m", "0.13", "-o", str(svg)])
    assert res.exit_code == 0, res.output
    assert 'width="' in svg.read_text() and "ARUCO_ORIGINAL id 7" in svg.read_text()
    png = tmp_path / "marker.png"
    res = runner.invoke(
        main,
        [
            "marker",
            "--id",
            "3",
            "--dictionary",
            "4X4_50",
            "--size-m",
            "0.05",
            "-o",
            str(png),
            "--dpi",
            "150",
        ],
    )
    assert res.exit_code == 0, res.output
    assert png_dpi(png.read_bytes()) == pytest.approx(150, abs=0.02)  # stored as px/m
    pad = tmp_path / "pad.svg"
    res = runner.invoke(main, ["marker", "--pad", "-o", str(pad)])
    assert res.exit_code == 0, res.output
    assert "landing pad" in pad.read_text()


def test_marker_bad_options(tmp_path: Path) -> None:
    runner = CliRunner()
    res = runner.invoke(main, ["marker", "-o", str(tmp_path / "m.jpg")])
    assert res.exit_code == 2 and ".svg or .png" in res.output
    res = runner.invoke(main, ["marker", "--id", "99999", "-o", str(tmp_path / "m.svg")])
    assert res.exit_code == 2 and "not in" in res.output


@pytest.mark.parametrize("file_format", ["opencv", "ros"])
def test_calibrate_photos(tmp_path: Path, fixtures_dir: Path, file_format: str) -> None:
    images = sorted(str(p) for p in (fixtures_dir / "chessboard").glob("left*.jpg"))
    out = tmp_path / "camera.yaml"
    res = CliRunner().invoke(
        main,
        [
            "calibrate",
            *images,
            "--board",
            "9x6",
            "--square-m",
            "0.025",
            "-o",
            str(out),
            "--format",
            file_format,
            "--window",
            "11",
            "--fix-aspect-ratio",
        ],
    )
    assert res.exit_code == 0, res.output
    assert "left02.jpg" in res.output and "OUTLIER" in res.output
    cam = load_camera(out)
    assert cam.fx_px == pytest.approx(536.1, rel=0.003)
    assert (cam.width_px, cam.height_px) == (640, 480)


def test_calibrate_usage_errors(tmp_path: Path) -> None:
    runner = CliRunner()
    res = runner.invoke(main, ["calibrate", "-o", str(tmp_path / "c.yaml")])
    assert res.exit_code == 2 and "IMAGES or --from-drone" in res.output
    bad = tmp_path / "bad.jpg"
    bad.write_bytes(b"not a jpeg")
    res = runner.invoke(main, ["calibrate", str(bad), "-o", str(tmp_path / "c.yaml")])
    assert res.exit_code == 2
    res = runner.invoke(main, ["calibrate", str(bad), "--board", "9by6", "-o", "x.yaml"])
    assert res.exit_code == 2 and "COLSxROWS" in res.output


@dataclass
class _Frame:
    image: np.ndarray
    frame_number: int
    timestamp_ms: int
    received_s: float


class _Stream:
    """Stands in for drone.frames() (the Drone contract): __anext__ and aclose."""

    def __init__(self, images: list[np.ndarray]) -> None:
        self._images = images
        self._i = 0
        self.closed = False

    async def __anext__(self) -> _Frame:
        await asyncio.sleep(0)
        img = self._images[self._i % len(self._images)]
        self._i += 1
        return _Frame(cv2.cvtColor(img, cv2.COLOR_GRAY2BGR), self._i, 33 * self._i, 0.0)

    async def aclose(self) -> None:
        self.closed = True


class _DroneStub:
    def __init__(self, images: list[np.ndarray]) -> None:
        self.stream = _Stream(images)

    def frames(self) -> _Stream:
        return self.stream


async def test_grab_views_keeps_distinct_views_and_closes_the_stream(fixtures_dir: Path) -> None:
    files = sorted((fixtures_dir / "chessboard").glob("left*.jpg"))[:6]
    images = [cv2.imread(str(f), cv2.IMREAD_GRAYSCALE) for f in files]
    # Each photo repeated: the selector must keep one of each, not the repeats.
    drone = _DroneStub([im for im in images for _ in range(3)])
    messages: list[str] = []
    views = await grab_views(
        drone, ViewSelector((9, 6)), views=5, timeout_s=30.0, echo=messages.append
    )
    assert len(views) == 5
    assert drone.stream.closed
    assert any("5/5" in m for m in messages)


async def test_grab_views_times_out(fixtures_dir: Path) -> None:
    blank = np.full((360, 640), 128, np.uint8)
    drone = _DroneStub([blank])
    views = await grab_views(drone, ViewSelector((9, 6)), views=3, timeout_s=0.2)
    assert views == []
    assert drone.stream.closed


def test_marker_pad_defaults_match_the_detectors_default_pad(tmp_path: Path) -> None:
    from ardrone_autoland.vision import LandingPad
    from ardrone_autoland.vision.printable import pad_sheet, sheet_svg

    out = tmp_path / "pad.svg"
    res = CliRunner().invoke(main, ["marker", "--pad", "-o", str(out)])
    assert res.exit_code == 0, res.output
    assert out.read_text() == sheet_svg(pad_sheet(LandingPad.default()))


async def test_from_drone_reads_the_fake_drones_video() -> None:
    # The fake drone films a marker, not a chessboard: frames flow, no view is kept, and
    # the grab ends at its timeout with the stream closed.
    from ardrone_autoland.cli.calibrate import _from_drone
    from ardrone_autoland.sim.fake_drone import FakeDrone

    messages: list[str] = []
    async with FakeDrone("127.0.0.1") as fake:
        views = await _from_drone(
            "127.0.0.1",
            (9, 6),
            5,
            3,
            2.0,
            "bottom",
            (fake.at_port, fake.navdata_port, fake.video_port),
            echo=messages.append,
        )
    assert views == []
    assert any("no board" in m for m in messages), messages
    assert "time is up" in messages[-1]
