"""Calibration on OpenCV's real sample photos, and the live-stream view selection."""

from __future__ import annotations

import itertools
from pathlib import Path
from typing import cast

import cv2
import numpy as np
import pytest

from ardrone_autoland.errors import CalibrationError
from ardrone_autoland.images import Image
from ardrone_autoland.vision.calibration import (
    ViewSelector,
    calibrate_chessboard,
    find_chessboard,
    format_report,
    sharpness,
)

# OpenCV's own sample calibration of these 13 views (calibration.cpp -w=9 -h=6 -s=0.025
# -a=1, 11 px corner half-window): fx = fy ~ 536.1, cx ~ 342.4, cy ~ 235.6, RMS ~ 0.4 px.
SAMPLE = {"fx": 536.1, "cx": 342.4, "cy": 235.6}

Photos = list[tuple[str, Image]]


@pytest.fixture(scope="module")
def photos(fixtures_dir: Path) -> Photos:
    files = sorted((fixtures_dir / "chessboard").glob("left*.jpg"))
    assert len(files) == 13
    out: Photos = []
    for f in files:
        img = cv2.imread(str(f), cv2.IMREAD_GRAYSCALE)
        assert img is not None, f
        out.append((f.stem, cast(Image, img)))  # IMREAD_GRAYSCALE: 8-bit
    return out


def test_sample_settings_reproduce_opencvs_calibration(photos: Photos) -> None:
    result = calibrate_chessboard(photos, (9, 6), 0.025, window_px=11, fix_aspect_ratio=True)
    cam = result.camera
    assert (cam.width_px, cam.height_px) == (640, 480)
    assert len(result.views) == 13 and result.not_found == ()
    assert cam.fx_px == pytest.approx(SAMPLE["fx"], rel=0.003)
    assert cam.fy_px == pytest.approx(cam.fx_px, rel=1e-9)  # aspect ratio fixed
    assert cam.cx_px == pytest.approx(SAMPLE["cx"], abs=1.5)
    assert cam.cy_px == pytest.approx(SAMPLE["cy"], abs=1.5)
    assert cam.distortion[0] == pytest.approx(-0.265, abs=0.02)
    assert 0.3 < result.rms_px < 0.5
    # left02 is the outlier, for the right reason: its squares against the 11 px window.
    assert [v.name for v in result.outliers] == ["left02"]
    [left02] = result.outliers
    assert left02.error_px > 3 * np.median([v.error_px for v in result.views])
    assert left02.reason is not None and "window" in left02.reason
    assert left02.min_square_px == min(v.min_square_px for v in result.views)


def test_smaller_window_does_better_and_has_no_outlier(photos: Photos) -> None:
    result = calibrate_chessboard(photos, (9, 6), 0.025, window_px=5)
    assert result.rms_px < 0.25
    assert result.outliers == ()
    cam = result.camera
    assert cam.fx_px == pytest.approx(SAMPLE["fx"], rel=0.01)
    assert cam.fy_px == pytest.approx(SAMPLE["fx"], rel=0.01)
    assert cam.cx_px == pytest.approx(SAMPLE["cx"], abs=2.0)
    assert cam.cy_px == pytest.approx(SAMPLE["cy"], abs=3.0)
    # Standard deviations are reported and plausible (well under a pixel here).
    assert 0 < result.std.fx_px < 2.0 and 0 < result.std.cx_px < 2.0
    assert len(result.std.distortion) == 5
    # Coverage: these photos leave the left edge of the image empty.
    assert 0.5 < result.coverage_fraction < 0.9
    assert not result.coverage_grid[:, 0].any()
    assert result.coverage_grid[2:4, 3:6].all()


def test_report_lists_views_outliers_coverage_and_std(photos: Photos) -> None:
    result = calibrate_chessboard(photos, (9, 6), 0.025, window_px=11)
    text = format_report(result)
    for needle in (
        "RMS reprojection error",
        "left02",
        "OUTLIER",
        "likely reason",
        "coverage",
        "fx =",
        "±",
        "distortion",
    ):
        assert needle in text


def test_board_not_found_and_too_few_views(photos: Photos) -> None:
    blank = np.full((480, 640), 200, np.uint8)
    result = calibrate_chessboard([*photos[:5], ("blank", blank)], window_px=5)
    assert result.not_found == ("blank",)
    with pytest.raises(CalibrationError, match="at least 3"):
        calibrate_chessboard([photos[0], ("blank", blank)])
    with pytest.raises(CalibrationError, match="640x480"):
        calibrate_chessboard([photos[0], ("small", np.zeros((240, 320), np.uint8))])
    assert find_chessboard(blank) is None


def test_view_selector_keeps_sharp_diverse_views(photos: Photos) -> None:
    sel = ViewSelector((9, 6))
    kept = [name for name, img in photos if sel.consider(img).accepted]
    assert len(kept) >= 11  # the sample photos are all different views
    # The same view again (moved by a pixel) is not new.
    _name, img = photos[3]
    shifted = np.roll(img, 1, axis=1)
    decision = sel.consider(shifted)
    assert not decision.accepted and "similar" in decision.reason
    # A defocused version of a new-ish view is refused as blurred.
    fresh = ViewSelector((9, 6))
    for _, im in photos[:4]:
        fresh.consider(im)
    blurred = cast(Image, cv2.GaussianBlur(photos[6][1], (0, 0), 2.5))
    decision = fresh.consider(blurred)
    assert not decision.accepted and "blurred" in decision.reason
    # No board at all.
    assert fresh.consider(np.full((480, 640), 128, np.uint8)).reason == "no board"
    # And the kept views calibrate.
    result = calibrate_chessboard([(f"v{i}", v) for i, v in enumerate(sel.views)])
    assert result.camera.fx_px == pytest.approx(SAMPLE["fx"], rel=0.02)


def test_sharpness_falls_with_blur(photos: Photos) -> None:
    img = photos[0][1]
    corners = find_chessboard(img)
    assert corners is not None
    values = [
        sharpness(cast(Image, cv2.GaussianBlur(img, (0, 0), s)) if s else img, corners)
        for s in (0, 1, 2, 3)
    ]
    assert all(a > b for a, b in itertools.pairwise(values))
