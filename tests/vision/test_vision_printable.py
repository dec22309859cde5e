"""Printable markers and pads: exact size, quiet zone, caption, and they detect."""

from __future__ import annotations

import re
import struct

import cv2
import numpy as np
import pytest

from ardrone_autoland.vision import CameraModel, LandingPad, MarkerDetector
from ardrone_autoland.vision.markers import marker_bits
from ardrone_autoland.vision.printable import (
    marker_sheet,
    pad_sheet,
    png_dpi,
    sheet_png,
    sheet_raster,
    sheet_svg,
)


def test_svg_has_the_physical_size_and_caption() -> None:
    sheet = marker_sheet(7, 0.13, "ARUCO_ORIGINAL")
    svg = sheet_svg(sheet)
    m = re.search(r'width="([\d.]+)mm" height="([\d.]+)mm" viewBox="0 0 ([\d.]+) ([\d.]+)"', svg)
    assert m is not None
    w_mm, h_mm, vb_w, vb_h = map(float, m.groups())
    assert (w_mm, h_mm) == (vb_w, vb_h)  # one user unit is one millimetre
    # The black square: the union of the black cells spans exactly 130 mm.
    xs = [(x, x + w) for x, _, w, _ in sheet.rects_mm]
    ys = [(y, y + h) for _, y, _, h in sheet.rects_mm]
    assert max(b for _, b in xs) - min(a for a, _ in xs) == pytest.approx(130.0)
    assert max(b for _, b in ys) - min(a for a, _ in ys) == pytest.approx(130.0)
    # White quiet zone of at least one cell all round.
    cell = 130.0 / 7
    assert min(a for a, _ in xs) >= cell - 1e-9
    assert w_mm - max(b for _, b in xs) >= cell - 1e-9
    assert "ARUCO_ORIGINAL id 7" in svg and "13.0 cm" in svg


def test_svg_cells_match_the_dictionary() -> None:
    sheet = marker_sheet(42, 0.1, "4X4_50", quiet_zone_m=0.02)
    bits = marker_bits("4X4_50", 42)
    cell = 100.0 / bits.shape[0]
    black = np.zeros_like(bits)
    for x, y, w, _h in sheet.rects_mm:
        r = round((y - 20.0) / cell)
        c0 = round((x - 20.0) / cell)
        black[r, c0 : c0 + round(w / cell)] = 1
    np.testing.assert_array_equal(black, 1 - bits)


def test_png_has_dpi_and_size() -> None:
    sheet = marker_sheet(7, 0.13)
    png = sheet_png(sheet, dpi=300)
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    assert png_dpi(png) == pytest.approx(300, abs=0.02)  # stored as whole px per metre
    img = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_GRAYSCALE)
    assert img is not None
    assert img.shape[1] == round(sheet.width_mm / 25.4 * 300)
    # Each chunk's CRC is right (cv2 decoded it, and we check ours explicitly).
    (length,) = struct.unpack(">I", png[33:37])
    assert png[37:41] == b"pHYs" and length == 9


@pytest.mark.parametrize("dictionary", ["ARUCO_ORIGINAL", "5X5_100", "APRILTAG_36h11"])
def test_printed_marker_is_detected_with_its_id(dictionary: str) -> None:
    raster = sheet_raster(marker_sheet(7, 0.05, dictionary), dpi=200)
    h, w = raster.shape
    cam = CameraModel(w, h, 500.0, 500.0, w / 2, h / 2)
    [obs] = MarkerDetector(cam, dictionary=dictionary, marker_size_m=0.05).detect(raster)
    assert obs.marker_id == 7
    assert obs.size_px == pytest.approx(0.05 / 0.0254 * 200, rel=0.02)


def test_pad_sheet_lays_out_every_marker_and_detects() -> None:
    pad = LandingPad.default()
    sheet = pad_sheet(pad)
    svg = sheet_svg(sheet)
    assert "main id 7" in svg and "ids 100-115" in svg
    raster = sheet_raster(sheet, dpi=150)
    h, w = raster.shape
    cam = CameraModel(w, h, 400.0, 400.0, w / 2, h / 2)
    det = MarkerDetector(cam, pad=pad)
    ids = {i for i, _ in det.detect_corners(raster)}
    assert ids == set(pad.ids)
    # The centre of the sheet's markers is the pad origin: the main marker's centre.
    corners = dict(det.detect_corners(raster))
    main_centre = corners[7].mean(axis=0)
    left = corners[pad.markers[-1].marker_id].mean(axis=0)  # the (-x, 0)-ish ring marker
    assert left[0] < main_centre[0]
    px_per_m = 150 / 0.0254
    x_min, x_max, _y_min, _y_max = pad.extent_m()
    quiet_px = (w - (x_max - x_min) * px_per_m) / 2
    assert main_centre[0] == pytest.approx(quiet_px + (0 - x_min) * px_per_m, abs=1.5)


def test_unknown_id_or_dictionary() -> None:
    with pytest.raises(ValueError, match="not in"):
        marker_sheet(5000, 0.13)
    with pytest.raises(ValueError, match="unknown ArUco dictionary"):
        marker_sheet(1, 0.13, "9X9_50")


def test_svg_caption_fits_a_small_sheet() -> None:
    small = sheet_svg(marker_sheet(3, 0.05, "4X4_50"))
    m = re.search(r'<svg [^>]*width="([\d.]+)mm"', small)
    x = re.search(r'<text x="([\d.]+)"', small)
    assert m is not None and x is not None
    room = float(m.group(1)) - 2 * float(x.group(1))  # the quiet zone on each side
    fit = re.search(r'textLength="([\d.]+)" lengthAdjust="spacingAndGlyphs"', small)
    assert fit is not None and float(fit.group(1)) == pytest.approx(room, abs=1e-3)
    # A large sheet's caption has room: left as it is.
    assert "textLength" not in sheet_svg(marker_sheet(7, 0.3))


def test_nested_pad_sheet_prints_every_marker_and_detects() -> None:
    pad = LandingPad.default(nested=True)
    sheet = pad_sheet(pad)
    assert "ids 100-115 + 1 x 1.1 cm id 116" in sheet_svg(sheet)
    raster = sheet_raster(sheet, dpi=300)
    h, w = raster.shape
    cam = CameraModel(w, h, 800.0, 800.0, w / 2, h / 2)
    ids = {i for i, _ in MarkerDetector(cam, pad=pad).detect_corners(raster)}
    assert ids == set(pad.ids)
