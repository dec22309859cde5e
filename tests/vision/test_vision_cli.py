"""`autoland marker` and `autoland calibrate` through click."""

from __future__ import annotations

import asyncio
import re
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


def _run_calibrate(fixtures_dir: Path, out: Path, *extra: str) -> str:
    images = sorted(str(p) for p in (fixtures_dir / "chessboard").glob("left*.jpg"))
    assert len(images) == 13
    res = CliRunner().invoke(
        main,
        ["calibrate", *images, "--board", "9x6", "--square-m", "0.025", "-o", str(out), *extra],
    )
    assert res.exit_code == 0, res.output
    return res.output


def test_calibrate_photos_end_to_end(tmp_path: Path, fixtures_dir: Path) -> None:
    # OpenCV's sample settings (11 px half-window, fixed aspect ratio) on its 13 photos.
    out_cv = tmp_path / "camera.yaml"
    text = _run_calibrate(fixtures_dir, out_cv, "--window", "11", "--fix-aspect-ratio")
    rms = re.search(r"RMS reprojection error: ([\d.]+) px", text)
    assert rms is not None and 0.3 < float(rms.group(1)) < 0.5
    # One per-view line for each of the 13 photos, with its error; only left02 flagged.
    views = dict(re.findall(r"^  (left\d\d\.jpg) +([\d.]+) px", text, re.MULTILINE))
    assert len(views) == 13
    flagged = re.findall(r"^  (left\d\d\.jpg) .*OUTLIER$", text, re.MULTILINE)
    assert flagged == ["left02.jpg"]
    assert float(views["left02.jpg"]) > 3 * sorted(map(float, views.values()))[6]
    lines = text.splitlines()
    at = next(i for i, line in enumerate(lines) if line.startswith("  left02.jpg "))
    reason = lines[at + 1]
    assert "likely reason" in reason and "window" in reason and "23 px" in reason
    # Coverage as a percentage and a grid of 6 rows of 8 cells.
    cov = re.search(r"coverage: (\d+)% of the image\n((?:  [.#]{8}\n){6})", text)
    assert cov is not None and 50 < int(cov.group(1)) < 90
    # Intrinsics with standard deviations, all of them non-zero (fx too, aspect fixed).
    m = re.search(
        r"fx = ([\d.]+) ± ([\d.]+) px +fy = ([\d.]+) ± ([\d.]+) px\n"
        r"cx = ([\d.]+) ± ([\d.]+) px +cy = ([\d.]+) ± ([\d.]+) px",
        text,
    )
    assert m is not None
    fx, sfx, fy, sfy, _cx, scx, cy, scy = map(float, m.groups())
    assert fx == pytest.approx(536.1, rel=0.003) and fy == pytest.approx(fx, abs=0.01)
    assert 0 < sfx < 3 and sfx == pytest.approx(sfy, rel=0.01) and 0 < scx < 3 and 0 < scy < 3
    assert re.search(r"distortion \(k1, k2, p1, p2, k3\): -0\.2\d+ ± 0\.\d+", text)
    # The OpenCV file loads back to what was printed.
    cam = load_camera(out_cv)
    assert (cam.width_px, cam.height_px) == (640, 480)
    assert cam.fx_px == pytest.approx(fx, abs=0.006) and cam.cy_px == pytest.approx(cy, abs=0.006)
    assert f"wrote {out_cv} (opencv)" in text
    fs = cv2.FileStorage(str(out_cv), cv2.FILE_STORAGE_READ)
    assert fs.getNode("avg_reprojection_error").real() == pytest.approx(
        float(rms.group(1)), abs=5e-4
    )
    fs.release()
    # The ROS file of the same run loads back to the same camera.
    out_ros = tmp_path / "camera_info.yaml"
    text_ros = _run_calibrate(
        fixtures_dir, out_ros, "--window", "11", "--fix-aspect-ratio", "--format", "ros"
    )
    assert f"wrote {out_ros} (ros)" in text_ros
    assert "camera_name: ardrone_bottom" in out_ros.read_text()
    ros = load_camera(out_ros)
    assert ros.size_px == cam.size_px
    np.testing.assert_allclose(ros.matrix, cam.matrix, rtol=1e-9)
    np.testing.assert_allclose(ros.dist_coeffs, cam.dist_coeffs, rtol=1e-9, atol=1e-15)


def test_calibrate_default_window_has_no_outlier(tmp_path: Path, fixtures_dir: Path) -> None:
    text = _run_calibrate(fixtures_dir, tmp_path / "c.yaml")
    assert "OUTLIER" not in text and "likely reason" not in text
    rms = re.search(r"RMS reprojection error: ([\d.]+) px  \(corner half-window 5 px\)", text)
    assert rms is not None and float(rms.group(1)) < 0.25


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


def _read_gray(path: Path) -> np.ndarray:
    img = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    assert img is not None, path
    return np.asarray(img, np.uint8)


def _decode_gray(png: bytes) -> np.ndarray:
    img = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_GRAYSCALE)
    assert img is not None
    return np.asarray(img, np.uint8)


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
    images = [_read_gray(f) for f in files]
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


def _svg_size_mm(text: str) -> tuple[float, float]:
    m = re.search(
        r'<svg [^>]*width="([\d.]+)mm" height="([\d.]+)mm" viewBox="0 0 ([\d.]+) ([\d.]+)"', text
    )
    assert m is not None, text[:300]
    w, h, vb_w, vb_h = map(float, m.groups())
    assert (vb_w, vb_h) == (w, h)  # one user unit = 1 mm, so the rects are in mm too
    return w, h


def _black_extent_mm(text: str) -> tuple[float, float, float, float]:
    rects = [
        tuple(map(float, r))
        for r in re.findall(
            r'<rect x="([\d.]+)" y="([\d.]+)" width="([\d.]+)" height="([\d.]+)" fill="#000000"',
            text,
        )
    ]
    assert rects
    return (
        min(x for x, _, _, _ in rects),
        max(x + w for x, _, w, _ in rects),
        min(y for _, y, _, _ in rects),
        max(y + h for _, y, _, h in rects),
    )


@pytest.mark.parametrize(("size_m", "marker_id"), [(0.13, 7), (0.05, 3), (0.2, 511)])
def test_marker_cli_writes_the_exact_physical_size(
    tmp_path: Path, size_m: float, marker_id: int
) -> None:
    runner = CliRunner()
    svg = tmp_path / "m.svg"
    args = ["marker", "--id", str(marker_id), "--size-m", str(size_m)]
    res = runner.invoke(main, [*args, "-o", str(svg)])
    assert res.exit_code == 0, res.output
    text = svg.read_text()
    w_mm, h_mm = _svg_size_mm(text)
    x0, x1, y0, y1 = _black_extent_mm(text)
    side_mm = 1000 * size_m
    # The black square is exactly the size asked for, centred in a quiet zone of two
    # cells (at least 10 mm) on each side; the caption goes below it.
    assert (x1 - x0, y1 - y0) == pytest.approx((side_mm, side_mm), abs=1e-3)
    quiet = max(2 * side_mm / 7, 10.0)
    assert x0 == pytest.approx(quiet, abs=1e-3) and w_mm - x1 == pytest.approx(quiet, abs=1e-3)
    assert y0 == pytest.approx(quiet, abs=1e-3) and h_mm > y1 + quiet
    assert w_mm == pytest.approx(side_mm + 2 * quiet, abs=1e-3)
    assert f"{w_mm:.1f} x {h_mm:.1f} mm" in res.output
    # PNG at 300 and 96 dpi: the DPI is stored, the pixel size matches it, and the black
    # square measured in pixels is the physical size at that DPI (to a pixel).
    for dpi in (300, 96):
        png = tmp_path / f"m{dpi}.png"
        res = runner.invoke(main, [*args, "-o", str(png), "--dpi", str(dpi)])
        assert res.exit_code == 0, res.output
        data = png.read_bytes()
        assert png_dpi(data) == pytest.approx(dpi, abs=0.02)
        img = _decode_gray(data)
        assert img.shape == (round(h_mm / 25.4 * dpi), round(w_mm / 25.4 * dpi))
        body = img[: round((y1 + quiet / 2) / 25.4 * dpi)]  # above the caption
        cols = np.flatnonzero((body < 128).any(axis=0))
        rows = np.flatnonzero((body < 128).any(axis=1))
        expect_px = side_mm / 25.4 * dpi
        assert cols[-1] - cols[0] + 1 == pytest.approx(expect_px, abs=1.0)
        assert rows[-1] - rows[0] + 1 == pytest.approx(expect_px, abs=1.0)


def test_pad_cli_writes_the_exact_physical_size(tmp_path: Path) -> None:
    from ardrone_autoland.vision import LandingPad

    pad = LandingPad.default(main_size_m=0.15, small_size_m=0.025)
    x_min, x_max, y_min, y_max = pad.extent_m()
    svg = tmp_path / "pad.svg"
    args = ["marker", "--pad", "--size-m", "0.15", "--small-size-m", "0.025"]
    res = CliRunner().invoke(main, [*args, "-o", str(svg)])
    assert res.exit_code == 0, res.output
    text = svg.read_text()
    w_mm, _h_mm = _svg_size_mm(text)
    x0, x1, y0, y1 = _black_extent_mm(text)
    assert x1 - x0 == pytest.approx(1000 * (x_max - x_min), abs=1e-3)
    assert y1 - y0 == pytest.approx(1000 * (y_max - y_min), abs=1e-3)
    assert x0 == pytest.approx(w_mm - x1, abs=1e-3)  # centred
    png = tmp_path / "pad.png"
    res = CliRunner().invoke(main, [*args, "-o", str(png), "--dpi", "200"])
    assert res.exit_code == 0, res.output
    assert png_dpi(png.read_bytes()) == pytest.approx(200, abs=0.02)
    img = _decode_gray(png.read_bytes())
    assert img.shape[1] == round(w_mm / 25.4 * 200)


def test_marker_nested_pad(tmp_path: Path) -> None:
    from ardrone_autoland.vision import LandingPad
    from ardrone_autoland.vision.printable import pad_sheet, sheet_svg

    out = tmp_path / "pad.svg"
    res = CliRunner().invoke(main, ["marker", "--pad", "--nested", "-o", str(out)])
    assert res.exit_code == 0, res.output
    assert out.read_text() == sheet_svg(pad_sheet(LandingPad.default(nested=True)))
    res = CliRunner().invoke(main, ["marker", "--nested", "-o", str(tmp_path / "m.svg")])
    assert res.exit_code == 2 and "--pad" in res.output
